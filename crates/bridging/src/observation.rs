//! What each node observes: its one-hop neighborhood, structure and features.
//!
//! Feature layout per node (the paper's Table "Example of nodes' features"), in this order:
//!
//! | index | feature | agents | targets |
//! |---|---|---|---|
//! | 0 | node type | 0 | 1 |
//! | 1 | id | 1..=N | N+1 (T1), N+2 (T2) |
//! | 2, 3 | x, y | position | position |
//! | 4 | last action | 0..=8 (hold, 4, before the first decision) | always 0 |
//! | 5, 6 | T1 x, y | | |
//! | 7, 8 | T2 x, y | | |
//!
//! Raw values, unnormalized: a learned policy's bundle manifest states the normalization it
//! was trained with. A neighborhood lists the node itself first, then its neighbors in
//! ascending node order.

use crate::env::World;
use crate::graph::Graph;

pub const NODE_FEATURES: usize = 9;

pub type NodeFeatures = [f32; NODE_FEATURES];

/// Names of the feature columns, as written in policy manifests.
pub const FEATURE_NAMES: [&str; NODE_FEATURES] =
    ["node_type", "id", "x", "y", "last_action", "t1_x", "t1_y", "t2_x", "t2_y"];

/// Node `v`'s one-hop neighborhood: `members[0] == v`, then its neighbors ascending.
#[derive(Debug, Clone, PartialEq)]
pub struct Neighborhood {
    pub members: Vec<usize>,
}

impl Neighborhood {
    pub fn of(graph: &Graph, v: usize) -> Neighborhood {
        let mut members = Vec::with_capacity(graph.neighbors(v).len() + 1);
        members.push(v);
        members.extend(graph.neighbors(v).iter().map(|&u| u as usize));
        Neighborhood { members }
    }

    pub fn center(&self) -> usize {
        self.members[0]
    }
}

impl Neighborhood {
    /// Node `v`'s neighborhood truncated to at most `k` members (a learned policy's fixed
    /// slot count): itself, then its `k - 1` nearest neighbors (ties by lower node index),
    /// listed in ascending node order. Training (the Python bindings) and flight (the policy
    /// runtime) both use this rule, so they always agree on what a node sees.
    pub fn bounded(world: &World, graph: &Graph, v: usize, k: usize) -> Neighborhood {
        let mut members = Neighborhood::of(graph, v).members;
        if members.len() > k {
            let pos = world.node_positions();
            let mut others: Vec<usize> = members[1..].to_vec();
            others.sort_by(|&a, &b| pos[v].dist(pos[a]).total_cmp(&pos[v].dist(pos[b])).then(a.cmp(&b)));
            others.truncate(k.saturating_sub(1));
            others.sort_unstable();
            members.truncate(1);
            members.extend(others);
        }
        Neighborhood { members }
    }
}

/// The feature vector of node `v` (agents `0..n`, then T1, T2).
pub fn node_features(world: &World, v: usize) -> NodeFeatures {
    let n = world.agents.len();
    let [t1, t2] = world.targets;
    let (kind, pos, action) = if v < n {
        (0.0, world.agents[v], world.last_actions[v].index() as f32)
    } else {
        (1.0, world.targets[v - n], 0.0)
    };
    [
        kind,
        (v + 1) as f32,
        pos.x as f32,
        pos.y as f32,
        action,
        t1.x as f32,
        t1.y as f32,
        t2.x as f32,
        t2.y as f32,
    ]
}

/// Features of every node, in node order.
pub fn all_node_features(world: &World) -> Vec<NodeFeatures> {
    (0..world.node_count()).map(|v| node_features(world, v)).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Action, Point};

    #[test]
    fn features_follow_the_papers_table() {
        let world = World {
            agents: vec![Point::new(0.1, 0.2), Point::new(0.3, 0.4), Point::new(0.5, 0.6)],
            last_actions: vec![Action::from_index(2).unwrap(), Action::HOLD, Action::from_index(7).unwrap()],
            active: vec![true; 3],
            targets: [Point::new(0.7, 0.8), Point::new(0.9, 1.0)],
            t: 0,
        };
        let t = node_features(&world, 3);
        assert_eq!(t[0], 1.0);
        assert_eq!(t[1], 4.0);
        assert_eq!(t[4], 0.0);
        let a = node_features(&world, 0);
        assert_eq!(&a[..5], &[0.0, 1.0, 0.1, 0.2, 2.0]);
        assert_eq!(&a[5..], &[0.7, 0.8, 0.9, 1.0]);
    }
}

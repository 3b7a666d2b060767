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
//!
//! Two versions of the layout exist ([`ObservationVersion`]); a bundle's manifest names the
//! one it was trained on:
//!
//! - **v1** (above): column 1 is the node id `1..=N+2`. Its scale depends on the number of
//!   agents, so a policy trained on one swarm size sees out-of-range values on another.
//! - **v2** (size-free): column 1 is the node's *degree*, its number of one-hop neighbors,
//!   capped at [`DEGREE_CAP`]. Every other column is unchanged. No v2 feature depends on the
//!   number of agents (positions, actions and the targets' positions are all on the map's
//!   fixed scale); which target a target node is follows from its own position being T1's
//!   or T2's.
//! - **v3** (size-free, symmetric swarms told apart): column 1 is the node's *tie-break*, a
//!   number in `[0, 1)` fixed for the whole flight ([`tiebreak`]: a hash of the agent's node
//!   index; 0 for a target). Every other column is v2's. Two agents at one point see exactly
//!   the same v2 neighborhood, so a policy shared by all agents gives them the same action and
//!   they can never part; v3's column tells them apart (random node features, the standard
//!   remedy for a graph network's symmetric nodes). Training draws the agents' tie-breaks
//!   afresh each episode, so no value means anything but its order among the neighbors.

use crate::geometry::Point;
use crate::graph::Graph;
use crate::world::World;

pub const NODE_FEATURES: usize = 9;

pub type NodeFeatures = [f32; NODE_FEATURES];

/// Names of the feature columns of observation v1, as written in policy manifests.
pub const FEATURE_NAMES: [&str; NODE_FEATURES] =
    ["node_type", "id", "x", "y", "last_action", "t1_x", "t1_y", "t2_x", "t2_y"];

/// Names of the feature columns of observation v2 (size-free).
pub const FEATURE_NAMES_V2: [&str; NODE_FEATURES] =
    ["node_type", "degree", "x", "y", "last_action", "t1_x", "t1_y", "t2_x", "t2_y"];

/// Names of the feature columns of observation v3 (size-free, with a tie-break).
pub const FEATURE_NAMES_V3: [&str; NODE_FEATURES] =
    ["node_type", "tiebreak", "x", "y", "last_action", "t1_x", "t1_y", "t2_x", "t2_y"];

/// The v2 degree feature counts at most this many neighbors (a dense swarm saturates it).
pub const DEGREE_CAP: usize = 16;

/// Which node-feature layout a policy observes (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum ObservationVersion {
    /// Node id in column 1 (scale depends on the swarm size).
    #[default]
    V1,
    /// Capped degree in column 1: no feature depends on the swarm size.
    V2,
    /// A per-agent tie-break in column 1 (see the module docs).
    V3,
}

impl ObservationVersion {
    /// The name written in manifests: `"v1"` or `"v2"`.
    pub fn name(self) -> &'static str {
        match self {
            ObservationVersion::V1 => "v1",
            ObservationVersion::V2 => "v2",
            ObservationVersion::V3 => "v3",
        }
    }

    pub fn parse(s: &str) -> Option<ObservationVersion> {
        match s {
            "v1" => Some(ObservationVersion::V1),
            "v2" => Some(ObservationVersion::V2),
            "v3" => Some(ObservationVersion::V3),
            _ => None,
        }
    }

    pub fn feature_names(self) -> [&'static str; NODE_FEATURES] {
        match self {
            ObservationVersion::V1 => FEATURE_NAMES,
            ObservationVersion::V2 => FEATURE_NAMES_V2,
            ObservationVersion::V3 => FEATURE_NAMES_V3,
        }
    }

    /// The names `parse` accepts, for error messages.
    pub const NAMES: [&'static str; 3] = ["v1", "v2", "v3"];
}

/// Agent `node`'s v3 tie-break: a number in `[0, 1)` from a hash of its node index (its place
/// in the mission's agent list), so the ground station and every onboard agent compute the
/// same value for it. The values look random and are distinct in practice (24 bits); a
/// policy trained on fresh random tie-breaks each episode reads only their order.
pub fn tiebreak(node: usize) -> f32 {
    // splitmix64's finalizer.
    let mut z = (node as u64).wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32
}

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
        let keep = k.saturating_sub(1);
        if members.len() > k {
            // Each distance computed once; (distance, index) is a strict order, so selecting
            // the `keep` smallest gives exactly the first `keep` of the sorted list, in
            // O(degree) rather than O(degree log degree) distance computations: at 1000
            // agents on the paper's map a node has about 200 neighbours.
            let at = world.node_position(v);
            let mut others: Vec<(f64, usize)> = members[1..].iter().map(|&u| (at.dist(world.node_position(u)), u)).collect();
            let order = |a: &(f64, usize), b: &(f64, usize)| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1));
            if keep > 0 {
                others.select_nth_unstable_by(keep - 1, order);
            }
            others.truncate(keep);
            members.truncate(1);
            members.extend(others.iter().map(|&(_, u)| u));
            members[1..].sort_unstable();
        }
        Neighborhood { members }
    }
}

/// The two targets whose positions fill columns 5-8 for a node at `at` (module docs).
fn observed_targets(targets: &[Point], at: Point) -> (Point, Point) {
    if targets.len() <= 2 {
        return (targets[0], targets[targets.len() - 1]);
    }
    let mut order: Vec<usize> = (0..targets.len()).collect();
    order.sort_by(|&a, &b| at.dist(targets[a]).total_cmp(&at.dist(targets[b])).then(a.cmp(&b)));
    let (a, b) = (order[0].min(order[1]), order[0].max(order[1]));
    (targets[a], targets[b])
}

/// The feature vector of node `v` (agents `0..n`, then T1, T2, ...).
pub fn node_features(world: &World, v: usize) -> NodeFeatures {
    let n = world.agents.len();
    let targets = world.target_positions();
    let (kind, pos, action) = if v < n {
        (0.0, world.agents[v], world.last_actions[v].index() as f32)
    } else {
        (1.0, targets[v - n], 0.0)
    };
    let (t1, t2) = observed_targets(targets, pos);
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

/// The feature vector of node `v` in layout `version` (`graph` is the world's graph: v2
/// reads the node's degree from it).
pub fn node_features_versioned(world: &World, graph: &Graph, v: usize, version: ObservationVersion) -> NodeFeatures {
    let mut f = node_features(world, v);
    match version {
        ObservationVersion::V1 => {}
        ObservationVersion::V2 => f[1] = graph.neighbors(v).len().min(DEGREE_CAP) as f32,
        ObservationVersion::V3 => f[1] = if v < world.agents.len() { tiebreak(v) } else { 0.0 },
    }
    f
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
            targets: vec![Point::new(0.7, 0.8), Point::new(0.9, 1.0)],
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

    #[test]
    fn with_k_targets_ids_run_on_and_a_node_sees_its_two_nearest_targets() {
        let world = World {
            agents: vec![Point::new(0.1, 0.1)],
            last_actions: vec![Action::HOLD],
            active: vec![true],
            targets: vec![Point::new(0.9, 0.9), Point::new(0.2, 0.1), Point::new(0.1, 0.3)],
            t: 0,
        };
        let a = node_features(&world, 0);
        // Nearest: target 1 (0.1 away), then target 2 (0.2 away); listed by index.
        assert_eq!(&a[5..], &[0.2, 0.1, 0.1, 0.3]);
        let t3 = node_features(&world, 3);
        assert_eq!((t3[0], t3[1]), (1.0, 4.0));
        assert_eq!(&t3[5..], &[0.2, 0.1, 0.1, 0.3]);
        let pair = World { agents: world.agents.clone(), last_actions: vec![Action::HOLD], active: vec![true], targets: vec![Point::new(0.9, 0.9), Point::new(0.2, 0.1)], t: 0 };
        assert_eq!(&node_features(&pair, 0)[5..], &[0.9, 0.9, 0.2, 0.1]);
    }

    fn line_world(n: usize, spacing: f64) -> World {
        World {
            agents: (0..n).map(|i| Point::new(0.1 + spacing * i as f64, 0.5)).collect(),
            last_actions: vec![Action::HOLD; n],
            active: vec![true; n],
            targets: vec![Point::new(0.05, 0.5), Point::new(0.95, 0.5)],
            t: 0,
        }
    }

    #[test]
    fn v2_replaces_the_id_by_the_degree_and_keeps_the_rest() {
        let world = line_world(3, 0.2);
        let graph = world.graph(0.25);
        for v in 0..world.node_count() {
            let f1 = node_features_versioned(&world, &graph, v, ObservationVersion::V1);
            let f2 = node_features_versioned(&world, &graph, v, ObservationVersion::V2);
            assert_eq!(f1, node_features(&world, v));
            assert_eq!(f2[1], graph.neighbors(v).len() as f32);
            assert_eq!((&f1[..1], &f1[2..]), (&f2[..1], &f2[2..]));
        }
        assert_eq!(ObservationVersion::parse("v2"), Some(ObservationVersion::V2));
        assert_eq!(ObservationVersion::V2.feature_names()[1], "degree");
    }

    #[test]
    fn v2_features_do_not_depend_on_the_swarm_size() {
        // The same local picture (agent 0 and its neighbors) inside a swarm of 3 and of 40:
        // v1's id column is the same here, but T1's id (N+1) changes with N; v2's never does.
        let small = line_world(3, 0.2);
        let mut big = line_world(3, 0.2);
        big.agents.extend((0..37).map(|i| Point::new(0.9, 0.02 + 0.001 * i as f64)));
        big.last_actions.resize(40, Action::HOLD);
        big.active.resize(40, true);
        let (gs, gb) = (small.graph(0.25), big.graph(0.25));
        let t1_small = node_features_versioned(&small, &gs, small.target_node(0), ObservationVersion::V2);
        let t1_big = node_features_versioned(&big, &gb, big.target_node(0), ObservationVersion::V2);
        assert_eq!(t1_small, t1_big);
        assert_ne!(node_features(&small, small.target_node(0))[1], node_features(&big, big.target_node(0))[1]);
        let a_small = node_features_versioned(&small, &gs, 0, ObservationVersion::V2);
        let a_big = node_features_versioned(&big, &gb, 0, ObservationVersion::V2);
        assert_eq!(a_small, a_big);
        // The degree is capped.
        let crowd = line_world(40, 0.001);
        let g = crowd.graph(0.25);
        assert_eq!(node_features_versioned(&crowd, &g, 0, ObservationVersion::V2)[1], DEGREE_CAP as f32);
    }

    #[test]
    fn v3_tells_co_located_agents_apart_and_keeps_v2s_other_columns() {
        let mut world = line_world(3, 0.2);
        world.agents[1] = world.agents[0];
        let graph = world.graph(0.25);
        let (a, b) = (
            node_features_versioned(&world, &graph, 0, ObservationVersion::V3),
            node_features_versioned(&world, &graph, 1, ObservationVersion::V3),
        );
        assert_eq!(node_features_versioned(&world, &graph, 0, ObservationVersion::V2)[1..], node_features_versioned(&world, &graph, 1, ObservationVersion::V2)[1..]);
        assert_ne!(a[1], b[1]);
        assert_eq!((&a[..1], &a[2..]), (&b[..1], &b[2..]));
        for v in 0..world.node_count() {
            let (f2, f3) = (
                node_features_versioned(&world, &graph, v, ObservationVersion::V2),
                node_features_versioned(&world, &graph, v, ObservationVersion::V3),
            );
            assert_eq!((&f2[..1], &f2[2..]), (&f3[..1], &f3[2..]));
            assert_eq!(f3[1], if v < 3 { tiebreak(v) } else { 0.0 });
        }
        assert_eq!(ObservationVersion::parse("v3"), Some(ObservationVersion::V3));
        assert_eq!(ObservationVersion::V3.feature_names()[1], "tiebreak");
    }

    #[test]
    fn tiebreaks_are_in_the_unit_interval_and_distinct_over_a_large_swarm() {
        let mut seen: Vec<f32> = (0..1000).map(tiebreak).collect();
        assert!(seen.iter().all(|&u| (0.0..1.0).contains(&u)));
        seen.sort_by(f32::total_cmp);
        seen.dedup();
        assert_eq!(seen.len(), 1000);
        // Spread over the interval, not bunched: every tenth holds some.
        for d in 0..10 {
            assert!(seen.iter().any(|&u| (u * 10.0) as usize == d), "no tie-break in tenth {d}");
        }
    }
}

//! The paper's overall reward (its equation "final_reward") and its components.
//!
//! ```text
//! R(s, a) = B_path                   if a path T1 - T2 exists
//!         = R_base(s) - P_cent(s)    otherwise
//! R_base  = |C_max(s)| / |V|         (largest connected component over all nodes)
//! P_cent  = || centroid(agents) - centroid(targets) ||
//! ```
//!
//! `P_cent` is "the Euclidean distance between the centroid of the agents' and targets'
//! positions": read as the distance between the agents' centroid and the targets' centroid
//! (the only reading that is a distance between two things). Only active agents count in the
//! agents' centroid; `|V|` counts every node, lost vehicles included, since they are still
//! entities of the task.
//!
//! **K targets** (interpretation 12): "linked" means every target is connected to every
//! other (all in one component), and the unlinked case adds a share of the bonus for the
//! pairs of targets already connected:
//!
//! ```text
//! R = B_path                                       if all K targets are connected
//!   = B_path * pairs(s) + R_base(s) - P_cent(s)    otherwise
//! pairs   = connected pairs of targets / (K (K - 1) / 2)
//! P_cent  = || centroid(agents) - centroid(targets) ||
//! ```
//!
//! With K = 2, `pairs` is 0 whenever the targets are not linked, so this is the paper's
//! reward exactly (and computed with the same operations, so bit for bit).

use crate::geometry::Point;
use crate::graph::Graph;
use crate::world::World;
use serde::Serialize;

/// One step's reward, with every component the paper names.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Reward {
    /// `R_base = |C_max| / |V|`, computed on every step.
    pub base: f64,
    /// `P_cent`, computed on every step.
    pub centroid_penalty: f64,
    /// `B_path` if linked, else 0.
    pub path_bonus: f64,
    /// Whether a T1-T2 path exists (with K targets: whether all are connected).
    pub linked: bool,
    /// The share of pairs of targets that are connected (K = 2: 1 if linked, else 0).
    pub pairs_linked: f64,
    /// The overall reward.
    pub total: f64,
}

pub fn reward(world: &World, graph: &Graph, path_bonus: f64) -> Reward {
    let n = world.agents.len();
    let (linked, pairs_linked) = graph.targets_joined(n, world.target_count());
    let base = graph.largest_component() as f64 / graph.node_count() as f64;
    let centroid_penalty = agents_centroid(world).map(|c| c.dist(targets_centroid(world.target_positions()))).unwrap_or(0.0);
    let bonus = if linked { path_bonus } else { 0.0 };
    let total = if linked {
        bonus
    } else if pairs_linked > 0.0 {
        path_bonus * pairs_linked + (base - centroid_penalty)
    } else {
        base - centroid_penalty
    };
    Reward { base, centroid_penalty, path_bonus: bonus, linked, pairs_linked, total }
}

/// The targets' centroid; for two, the midpoint as the paper's reward always computed it.
pub fn targets_centroid(targets: &[Point]) -> Point {
    match targets {
        [a, b] => a.lerp(*b, 0.5),
        _ => targets.iter().fold(Point::default(), |s, p| s + *p) * (1.0 / targets.len().max(1) as f64),
    }
}

fn agents_centroid(world: &World) -> Option<Point> {
    let mut sum = Point::default();
    let mut k = 0usize;
    for (p, &on) in world.agents.iter().zip(&world.active) {
        if on {
            sum = sum + *p;
            k += 1;
        }
    }
    (k > 0).then(|| sum * (1.0 / k as f64))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Action;

    fn world(agents: Vec<Point>, targets: [Point; 2]) -> World {
        let n = agents.len();
        World { agents, last_actions: vec![Action::HOLD; n], active: vec![true; n], targets: targets.to_vec(), t: 0 }
    }

    #[test]
    fn linked_state_earns_exactly_the_bonus() {
        let w = world(vec![Point::new(0.5, 0.5)], [Point::new(0.3, 0.5), Point::new(0.7, 0.5)]);
        let g = w.graph(0.25);
        let r = reward(&w, &g, 100.0);
        assert!(r.linked);
        assert_eq!(r.total, 100.0);
        assert_eq!(r.base, 1.0);
    }

    #[test]
    fn with_three_targets_the_connected_pairs_earn_their_share_of_the_bonus() {
        // T1-T2 joined through the agent at 0.5; T3 far away: 1 of 3 pairs.
        let w = World {
            agents: vec![Point::new(0.5, 0.5)],
            last_actions: vec![Action::HOLD],
            active: vec![true],
            targets: vec![Point::new(0.3, 0.5), Point::new(0.7, 0.5), Point::new(0.5, 0.0)],
            t: 0,
        };
        let g = w.graph(0.25);
        let r = reward(&w, &g, 100.0);
        assert!(!r.linked);
        assert!((r.pairs_linked - 1.0 / 3.0).abs() < 1e-12);
        let centroid = Point::new(0.5, 1.0 / 3.0);
        assert!((r.centroid_penalty - Point::new(0.5, 0.5).dist(centroid)).abs() < 1e-12);
        assert!((r.total - (100.0 / 3.0 + 0.75 - r.centroid_penalty)).abs() < 1e-9);
    }

    #[test]
    fn unlinked_state_is_base_minus_centroid_distance() {
        let w = world(vec![Point::new(0.1, 0.5)], [Point::new(0.5, 0.5), Point::new(0.9, 0.5)]);
        let g = w.graph(0.25);
        let r = reward(&w, &g, 100.0);
        assert!(!r.linked);
        assert!((r.base - 1.0 / 3.0).abs() < 1e-12);
        assert!((r.centroid_penalty - 0.6).abs() < 1e-12);
        assert!((r.total - (1.0 / 3.0 - 0.6)).abs() < 1e-12);
    }
}

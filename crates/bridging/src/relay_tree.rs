//! The relay heuristic for K targets: relay slots along a minimum spanning tree of the
//! targets, and a slot assignment that stays fast at thousands of agents.
//!
//! What lives here: the targets' minimum spanning tree ([`minimum_spanning_tree`]), how many
//! relays each tree edge gets and where they sit ([`relay_slots`]), the assignment of agents
//! to slots for large swarms ([`assign_slots_sparse`]), and the policy that ties them
//! together ([`TreeRelayHeuristic`], `heuristic-tree`). What does not: the two-target
//! baselines and the exact small assignment ([`crate::heuristic`], whose `assign_slots` is
//! reused here). Centralized, like [`crate::heuristic::RelayHeuristic`]: it reads every
//! position. Called through [`crate::Policy`] by the evaluation, the benches and the
//! controller.
//!
//! **Slots.** The tree joins the K targets with K - 1 edges (Prim's algorithm from T1, ties
//! to the lower index). An edge of length `d` needs `ceil(d / range) - 1` relays for every
//! gap to be at most the range (none when `d <= range`). Edges are completed cheapest first
//! while agents remain (a completed edge joins two parts of the network; a half-built one
//! joins nothing), then every agent left is added, one at a time, to the edge whose gap is
//! the widest (ties: the earlier edge), so that every agent has a slot and spare agents
//! shorten the longest hops. The relays of an edge are evenly spaced strictly between its
//! ends. With K = 2 this is one edge holding all N agents: exactly the slots of
//! [`crate::heuristic::RelayHeuristic`].
//!
//! **Assignment.** Up to [`EXACT_ASSIGNMENT_MAX`] agents, the two-target heuristic's own
//! exact assignment (bottleneck over all permutations up to 8 agents, Hungarian beyond), so
//! with K = 2 and up to 64 agents this policy *is* `heuristic`, decision for decision (a
//! test checks it). Above, a sparse greedy with repair: each agent's [`CANDIDATES`] nearest
//! slots (found through a grid over the slots), all candidate pairs taken shortest first
//! when both ends are free, the few agents left over given the nearest free slot, then
//! passes of pairwise swaps that lower the longer of two agents' trips. O(N·c log(N·c)) per
//! tick instead of the Hungarian's O(N^3).

use crate::action::Action;
use crate::config::TaskConfig;
use crate::env::{World, WorldK};
use crate::geometry::Point;
use crate::graph::Graph;
use crate::heuristic::{assign_slots, best_action_towards, line_points, PaperReading};
use crate::policy::{Decision, Policy};

/// Up to this many agents the exact assignment runs (the two-target heuristic's).
pub const EXACT_ASSIGNMENT_MAX: usize = 64;

/// Candidate slots per agent in the sparse assignment.
pub const CANDIDATES: usize = 8;

/// Swap passes of the sparse assignment's repair.
const REPAIR_PASSES: usize = 3;

/// The minimum spanning tree of `points` as `(parent, child)` edges in the order Prim's
/// algorithm adds them from point 0 (ties to the lower index). Empty for fewer than 2.
pub fn minimum_spanning_tree(points: &[Point]) -> Vec<(usize, usize)> {
    let k = points.len();
    if k < 2 {
        return Vec::new();
    }
    let mut in_tree = vec![false; k];
    let mut best = vec![(f64::INFINITY, 0usize); k];
    in_tree[0] = true;
    for j in 1..k {
        best[j] = (points[0].dist(points[j]), 0);
    }
    let mut edges = Vec::with_capacity(k - 1);
    for _ in 1..k {
        let mut next = usize::MAX;
        for j in 0..k {
            if !in_tree[j] && (next == usize::MAX || best[j].0 < best[next].0) {
                next = j;
            }
        }
        in_tree[next] = true;
        edges.push((best[next].1, next));
        for j in 0..k {
            if !in_tree[j] {
                let d = points[next].dist(points[j]);
                if d < best[j].0 {
                    best[j] = (d, next);
                }
            }
        }
    }
    edges
}

/// How many relays each edge of `lengths` gets from `agents` at `range` (module docs).
pub fn relays_per_edge(lengths: &[f64], agents: usize, range: f64) -> Vec<usize> {
    let need: Vec<usize> =
        lengths.iter().map(|&d| if d <= range { 0 } else { ((d / range).ceil() as usize).saturating_sub(1).max(1) }).collect();
    let mut count = vec![0usize; lengths.len()];
    let mut left = agents;
    let mut cheapest: Vec<usize> = (0..lengths.len()).collect();
    cheapest.sort_by_key(|&e| (need[e], e));
    for e in cheapest {
        if need[e] <= left {
            count[e] = need[e];
            left -= need[e];
        }
    }
    if lengths.is_empty() {
        return count;
    }
    // Water-filling: each spare agent to the widest gap. A heap would make this
    // O(agents log K); K is small (at most 255 edges), so a scan per agent is as fast here.
    for _ in 0..left {
        let mut widest = 0;
        for e in 1..lengths.len() {
            if lengths[e] / (count[e] + 1) as f64 > lengths[widest] / (count[widest] + 1) as f64 {
                widest = e;
            }
        }
        count[widest] += 1;
    }
    count
}

/// The relay slots for `agents` agents joining `targets` at `range`: along the targets'
/// minimum spanning tree, edge by edge in tree order, each edge's relays evenly spaced
/// strictly between its ends. Exactly `agents` slots when there are at least two targets.
pub fn relay_slots(targets: &[Point], agents: usize, range: f64) -> Vec<Point> {
    let edges = minimum_spanning_tree(targets);
    let lengths: Vec<f64> = edges.iter().map(|&(a, b)| targets[a].dist(targets[b])).collect();
    let counts = relays_per_edge(&lengths, agents, range);
    let mut slots = Vec::with_capacity(agents);
    for (&(a, b), &m) in edges.iter().zip(&counts) {
        slots.extend(line_points(targets[a], targets[b], m, PaperReading::Interior));
    }
    slots
}

/// Assigns `agents[i]` to `slots[assign[i]]` (as many slots as agents), quickly: the sparse
/// greedy with repair of the module docs. Deterministic (ties by agent, then slot index).
pub fn assign_slots_sparse(agents: &[Point], slots: &[Point]) -> Vec<usize> {
    let n = agents.len();
    assert_eq!(n, slots.len());
    if n == 0 {
        return Vec::new();
    }
    let grid = SlotGrid::new(slots);
    let candidates: Vec<Vec<u32>> = agents.iter().map(|&a| grid.nearest(a, slots, CANDIDATES)).collect();
    let mut pairs: Vec<(f64, u32, u32)> = Vec::with_capacity(n * CANDIDATES);
    for (i, cands) in candidates.iter().enumerate() {
        for &s in cands {
            pairs.push((agents[i].dist(slots[s as usize]), i as u32, s));
        }
    }
    pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    const FREE: usize = usize::MAX;
    let mut slot_of = vec![FREE; n];
    let mut owner = vec![FREE; n];
    for &(_, i, s) in &pairs {
        let (i, s) = (i as usize, s as usize);
        if slot_of[i] == FREE && owner[s] == FREE {
            slot_of[i] = s;
            owner[s] = i;
        }
    }
    // Agents whose candidates were all taken: the nearest free slot.
    let mut free: Vec<usize> = (0..n).filter(|&s| owner[s] == FREE).collect();
    for i in 0..n {
        if slot_of[i] != FREE {
            continue;
        }
        let (k, _) = free
            .iter()
            .enumerate()
            .min_by(|a, b| agents[i].dist(slots[*a.1]).total_cmp(&agents[i].dist(slots[*b.1])))
            .expect("as many slots as agents");
        let s = free.swap_remove(k);
        slot_of[i] = s;
        owner[s] = i;
    }
    // Repair: swap with the owner of a candidate slot when that shortens the longer trip.
    let cost = |i: usize, s: usize| agents[i].dist(slots[s]);
    for _ in 0..REPAIR_PASSES {
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| cost(b, slot_of[b]).total_cmp(&cost(a, slot_of[a])).then(a.cmp(&b)));
        let mut swapped = false;
        for &a in &order {
            for &s in &candidates[a] {
                let s = s as usize;
                let (mine, b) = (slot_of[a], owner[s]);
                if b == a {
                    continue;
                }
                let before = cost(a, mine).max(cost(b, s));
                let after = cost(a, s).max(cost(b, mine));
                if after < before - 1e-12 {
                    slot_of[a] = s;
                    owner[s] = a;
                    slot_of[b] = mine;
                    owner[mine] = b;
                    swapped = true;
                }
            }
        }
        if !swapped {
            break;
        }
    }
    slot_of
}

/// A uniform grid over the slots, for nearest-slot queries.
struct SlotGrid {
    lo: Point,
    cell: f64,
    side: i64,
    /// Slot indices by cell (row-major), and where each cell's run starts.
    order: Vec<u32>,
    starts: Vec<usize>,
}

impl SlotGrid {
    fn new(slots: &[Point]) -> SlotGrid {
        let (mut lo, mut hi) = (slots[0], slots[0]);
        for p in slots {
            lo = Point::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        // About two slots per cell.
        let side = ((slots.len() as f64 / 2.0).sqrt().ceil() as i64).max(1);
        let extent = (hi.x - lo.x).max(hi.y - lo.y).max(1e-9);
        let cell = extent / side as f64 * (1.0 + 1e-9);
        let mut grid = SlotGrid { lo, cell, side, order: Vec::new(), starts: Vec::new() };
        let mut keyed: Vec<(usize, u32)> = slots.iter().enumerate().map(|(s, &p)| (grid.index(grid.cell_of(p)), s as u32)).collect();
        keyed.sort_unstable();
        let cells = (side * side) as usize;
        grid.starts = vec![0; cells + 1];
        for &(c, _) in &keyed {
            grid.starts[c + 1] += 1;
        }
        for c in 0..cells {
            grid.starts[c + 1] += grid.starts[c];
        }
        grid.order = keyed.into_iter().map(|(_, s)| s).collect();
        grid
    }

    fn cell_of(&self, p: Point) -> (i64, i64) {
        let c = |v: f64, lo: f64| (((v - lo) / self.cell).floor() as i64).clamp(0, self.side - 1);
        (c(p.x, self.lo.x), c(p.y, self.lo.y))
    }

    fn index(&self, (cx, cy): (i64, i64)) -> usize {
        (cy * self.side + cx) as usize
    }

    /// The `k` slots nearest `p` among those found by growing square rings of cells until
    /// `k` are found, plus one more ring (so that slots just across a ring's edge compete).
    fn nearest(&self, p: Point, slots: &[Point], k: usize) -> Vec<u32> {
        let (cx, cy) = self.cell_of(p);
        let mut found: Vec<u32> = Vec::new();
        let mut extra_ring = false;
        for r in 0..=self.side {
            for y in (cy - r)..=(cy + r) {
                for x in (cx - r)..=(cx + r) {
                    let on_ring = (x - cx).abs() == r || (y - cy).abs() == r;
                    if on_ring && (0..self.side).contains(&x) && (0..self.side).contains(&y) {
                        let c = self.index((x, y));
                        found.extend_from_slice(&self.order[self.starts[c]..self.starts[c + 1]]);
                    }
                }
            }
            if extra_ring {
                break;
            }
            if found.len() >= k {
                extra_ring = true;
            }
        }
        found.sort_by(|&a, &b| p.dist(slots[a as usize]).total_cmp(&p.dist(slots[b as usize])).then(a.cmp(&b)));
        found.truncate(k);
        found
    }
}

/// The K-target relay heuristic (`heuristic-tree`; module docs).
#[derive(Debug, Clone, Default)]
pub struct TreeRelayHeuristic;

impl Policy for TreeRelayHeuristic {
    fn name(&self) -> String {
        "heuristic-tree".into()
    }

    fn decide(&mut self, cfg: &TaskConfig, world: &World, graph: &Graph, out: &mut [Decision]) {
        self.decide_k(cfg, &world.to_k(), graph, out);
    }

    fn decide_k(&mut self, cfg: &TaskConfig, world: &WorldK, _graph: &Graph, out: &mut [Decision]) {
        out.fill(Ok(Action::HOLD));
        let agents: Vec<usize> = (0..world.agents.len()).filter(|&i| world.active[i]).collect();
        let positions: Vec<Point> = agents.iter().map(|&i| world.agents[i]).collect();
        let slots = relay_slots(&world.targets, positions.len(), cfg.comm_range);
        if slots.len() != positions.len() {
            return; // fewer than two targets: nothing to relay
        }
        let assign = if positions.len() <= EXACT_ASSIGNMENT_MAX {
            assign_slots(&positions, &slots, cfg.step)
        } else {
            assign_slots_sparse(&positions, &slots)
        };
        for (k, &i) in agents.iter().enumerate() {
            out[i] = Ok(best_action_towards(cfg, positions[k], slots[assign[k]]));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tree_of_three_targets_on_a_line_joins_neighbours() {
        let t = [Point::new(0.1, 0.5), Point::new(0.9, 0.5), Point::new(0.5, 0.5)];
        assert_eq!(minimum_spanning_tree(&t), vec![(0, 2), (2, 1)]);
    }

    #[test]
    fn cheap_edges_are_completed_first_and_spare_agents_shorten_the_widest_gap() {
        // Edge 0 needs 3 relays at range 0.25 (length 0.9), edge 1 needs 1 (length 0.4).
        assert_eq!(relays_per_edge(&[0.9, 0.4], 2, 0.25), vec![1, 1]);
        assert_eq!(relays_per_edge(&[0.9, 0.4], 4, 0.25), vec![3, 1]);
        assert_eq!(relays_per_edge(&[0.9, 0.4], 6, 0.25), vec![4, 2]);
        // An edge within range needs none.
        assert_eq!(relays_per_edge(&[0.2, 0.9], 3, 0.25), vec![0, 3]);
    }

    #[test]
    fn with_two_targets_the_slots_are_the_two_target_heuristics() {
        let (a, b) = (Point::new(0.2, 0.3), Point::new(0.8, 0.6));
        for n in 0..12 {
            assert_eq!(relay_slots(&[a, b], n, 0.25), line_points(a, b, n, PaperReading::Interior));
        }
    }

    #[test]
    fn the_sparse_assignment_is_a_permutation_and_close_to_the_optimum() {
        let mut rng = crate::rng::TaskRng::new(3);
        let n = 300;
        let agents: Vec<Point> = (0..n).map(|_| Point::new(rng.unit(), rng.unit())).collect();
        let slots: Vec<Point> = (0..n).map(|_| Point::new(rng.unit(), rng.unit())).collect();
        let a = assign_slots_sparse(&agents, &slots);
        let mut seen = vec![false; n];
        for &s in &a {
            assert!(!seen[s]);
            seen[s] = true;
        }
        // Against the exact min-sum-of-squares assignment: total distance within 30 %.
        let exact = crate::heuristic::hungarian(&agents.iter().map(|p| slots.iter().map(|s| p.dist(*s).powi(2)).collect()).collect::<Vec<_>>());
        let total = |x: &[usize]| x.iter().enumerate().map(|(i, &s)| agents[i].dist(slots[s])).sum::<f64>();
        assert!(total(&a) <= 1.3 * total(&exact), "sparse {} exact {}", total(&a), total(&exact));
    }
}

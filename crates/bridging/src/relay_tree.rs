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
//! joins nothing). The relays of an edge are evenly spaced strictly between its ends. What
//! happens to the agents left over depends on the swarm's size:
//! - up to [`EXACT_ASSIGNMENT_MAX`] agents, every one is added, one at a time, to the edge
//!   whose gap is the widest (ties: the earlier edge), so that every agent has a slot and
//!   spare agents shorten the longest hops ([`relay_slots`]). With K = 2 this is one edge
//!   holding all N agents: exactly the slots of [`crate::heuristic::RelayHeuristic`].
//! - above, spare agents go to the widest gap of a completed edge only until its gaps are at
//!   most [`SPACING`] times the range (a margin that keeps a line linked while its targets
//!   drift and its relays catch up), and every agent beyond holds where it is
//!   ([`needed_slots`]). Pulling all of a large swarm onto the tree sends most agents on
//!   trips longer than the episode, slots of a line wait for agents still far away, and the
//!   agents stop linking where they stand (on `missions/swarm-1000.yaml` the agents' bases
//!   form rows within range of each other): 74.3 % coverage over 3 episodes, against 95.0 %
//!   with the needed slots only (bound 96.0 %).
//!
//! **Assignment.** Up to [`EXACT_ASSIGNMENT_MAX`] agents, the two-target heuristic's own
//! exact assignment (bottleneck over all permutations up to 8 agents, Hungarian beyond), so
//! with K = 2 and up to 64 agents this policy *is* `heuristic`, decision for decision (a
//! test checks it). Above, a sparse greedy with repair ([`assign_slots_sparse`]): each
//! slot's [`CANDIDATES`] nearest agents (found through a grid over the agents), all
//! candidate pairs taken shortest first when both ends are free, the few slots left over
//! given the nearest free agent, then passes that hand a slot to one of its candidates (free,
//! or swapped with the candidate's slot) when that lowers the longer trip. O(S·c log(S·c))
//! for S slots after the O(N) grid, instead of the Hungarian's O(N^3).

use crate::action::Action;
use crate::config::TaskConfig;
use crate::geometry::Point;
use crate::graph::Graph;
use crate::heuristic::{assign_slots, best_action_towards, line_points, PaperReading};
use crate::policy::{Decision, Policy};
use crate::world::World;

/// Up to this many agents the exact assignment runs (the two-target heuristic's).
pub const EXACT_ASSIGNMENT_MAX: usize = 64;

/// Candidate slots per agent in the sparse assignment.
pub const CANDIDATES: usize = 8;

/// Large swarms space their relays at most this share of the range apart (module docs).
pub const SPACING: f64 = 0.35;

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

/// How many relays each edge of `lengths` gets in a large swarm of `agents` at `range`
/// (module docs): edges completed cheapest first (as [`relays_per_edge`]), then spare agents,
/// one at a time, to the widest gap of a completed edge until every completed edge's gaps
/// are at most [`SPACING`] times the range. The agents beyond that get no slot.
pub fn needed_relays_per_edge(lengths: &[f64], agents: usize, range: f64) -> Vec<usize> {
    let relays = |d: f64, gap: f64| if d <= gap { 0 } else { ((d / gap).ceil() as usize).saturating_sub(1).max(1) };
    let need: Vec<usize> = lengths.iter().map(|&d| relays(d, range)).collect();
    let cap: Vec<usize> = lengths.iter().map(|&d| relays(d, SPACING * range)).collect();
    let mut cheapest: Vec<usize> = (0..lengths.len()).collect();
    cheapest.sort_by_key(|&e| (need[e], e));
    let mut count = vec![0usize; lengths.len()];
    let mut left = agents;
    for e in cheapest {
        if need[e] <= left {
            count[e] = need[e];
            left -= need[e];
        }
    }
    let completed: Vec<bool> = (0..lengths.len()).map(|e| count[e] == need[e]).collect();
    while left > 0 {
        let mut widest: Option<usize> = None;
        for e in 0..lengths.len() {
            let open = completed[e] && count[e] < cap[e];
            if open && widest.is_none_or(|w| lengths[e] / (count[e] + 1) as f64 > lengths[w] / (count[w] + 1) as f64) {
                widest = Some(e);
            }
        }
        let Some(e) = widest else { break };
        count[e] += 1;
        left -= 1;
    }
    count
}

/// The relay slots a large swarm fills (`agents` agents joining `targets` at `range`): along
/// the targets' minimum spanning tree, edge by edge in tree order, the relays of
/// [`needed_relays_per_edge`] evenly spaced strictly between each edge's ends. At most
/// `agents` slots; the agents left over hold where they are (module docs).
pub fn needed_slots(targets: &[Point], agents: usize, range: f64) -> Vec<Point> {
    let edges = minimum_spanning_tree(targets);
    let lengths: Vec<f64> = edges.iter().map(|&(a, b)| targets[a].dist(targets[b])).collect();
    let counts = needed_relays_per_edge(&lengths, agents, range);
    let mut slots = Vec::new();
    for (&(a, b), &m) in edges.iter().zip(&counts) {
        slots.extend(line_points(targets[a], targets[b], m, PaperReading::Interior));
    }
    slots
}

/// Assigns an agent to every slot (at most as many slots as agents), quickly: the sparse
/// greedy with repair of the module docs. Returns `agent[s]`, the agent (index into
/// `agents`) of `slots[s]`, all distinct. Deterministic (ties by distance, then slot, then
/// agent index).
pub fn assign_slots_sparse(agents: &[Point], slots: &[Point]) -> Vec<usize> {
    let (n, m) = (agents.len(), slots.len());
    assert!(m <= n, "more slots than agents");
    if m == 0 {
        return Vec::new();
    }
    let grid = PointGrid::new(agents);
    let candidates: Vec<Vec<u32>> = slots.iter().map(|&s| grid.nearest(s, agents, CANDIDATES)).collect();
    let mut pairs: Vec<(f64, u32, u32)> = Vec::with_capacity(m * CANDIDATES);
    for (s, cands) in candidates.iter().enumerate() {
        for &i in cands {
            pairs.push((slots[s].dist(agents[i as usize]), s as u32, i));
        }
    }
    pairs.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
    const FREE: usize = usize::MAX;
    let mut agent_of = vec![FREE; m];
    let mut slot_of = vec![FREE; n];
    for &(_, s, i) in &pairs {
        let (s, i) = (s as usize, i as usize);
        if agent_of[s] == FREE && slot_of[i] == FREE {
            agent_of[s] = i;
            slot_of[i] = s;
        }
    }
    // Slots whose candidates were all taken: the nearest free agent.
    for s in 0..m {
        if agent_of[s] != FREE {
            continue;
        }
        let i = (0..n)
            .filter(|&i| slot_of[i] == FREE)
            .min_by(|&a, &b| slots[s].dist(agents[a]).total_cmp(&slots[s].dist(agents[b])))
            .expect("at least as many agents as slots");
        agent_of[s] = i;
        slot_of[i] = s;
    }
    // Repair: give a slot a candidate agent (free, or swapped with the candidate's slot) when
    // that shortens the longer trip.
    let cost = |s: usize, i: usize| slots[s].dist(agents[i]);
    for _ in 0..REPAIR_PASSES {
        let mut order: Vec<usize> = (0..m).collect();
        order.sort_by(|&a, &b| cost(b, agent_of[b]).total_cmp(&cost(a, agent_of[a])).then(a.cmp(&b)));
        let mut changed = false;
        for &s in &order {
            for &b in &candidates[s] {
                let (b, mine) = (b as usize, agent_of[s]);
                if b == mine {
                    continue;
                }
                let other = slot_of[b];
                let (before, after) = if other == FREE {
                    (cost(s, mine), cost(s, b))
                } else {
                    (cost(s, mine).max(cost(other, b)), cost(s, b).max(cost(other, mine)))
                };
                if after < before - 1e-12 {
                    agent_of[s] = b;
                    slot_of[b] = s;
                    slot_of[mine] = other;
                    if other != FREE {
                        agent_of[other] = mine;
                    }
                    changed = true;
                }
            }
        }
        if !changed {
            break;
        }
    }
    agent_of
}

/// A uniform grid over points, for nearest-point queries.
struct PointGrid {
    lo: Point,
    cell: f64,
    side: i64,
    /// Point indices by cell (row-major), and where each cell's run starts.
    order: Vec<u32>,
    starts: Vec<usize>,
}

impl PointGrid {
    fn new(points: &[Point]) -> PointGrid {
        let (mut lo, mut hi) = (points[0], points[0]);
        for p in points {
            lo = Point::new(lo.x.min(p.x), lo.y.min(p.y));
            hi = Point::new(hi.x.max(p.x), hi.y.max(p.y));
        }
        // About two points per cell.
        let side = ((points.len() as f64 / 2.0).sqrt().ceil() as i64).max(1);
        let extent = (hi.x - lo.x).max(hi.y - lo.y).max(1e-9);
        let cell = extent / side as f64 * (1.0 + 1e-9);
        let mut grid = PointGrid { lo, cell, side, order: Vec::new(), starts: Vec::new() };
        let mut keyed: Vec<(usize, u32)> = points.iter().enumerate().map(|(s, &p)| (grid.index(grid.cell_of(p)), s as u32)).collect();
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

    /// The `k` points nearest `p` among those found by growing square rings of cells until
    /// `k` are found, plus one more ring (so that points just across a ring's edge compete).
    fn nearest(&self, p: Point, points: &[Point], k: usize) -> Vec<u32> {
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
        found.sort_by(|&a, &b| p.dist(points[a as usize]).total_cmp(&p.dist(points[b as usize])).then(a.cmp(&b)));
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

    fn decide(&mut self, cfg: &TaskConfig, world: &World, _graph: &Graph, out: &mut [Decision]) {
        out.fill(Ok(Action::HOLD));
        let agents: Vec<usize> = (0..world.agents.len()).filter(|&i| world.active[i]).collect();
        let positions: Vec<Point> = agents.iter().map(|&i| world.agents[i]).collect();
        if positions.len() <= EXACT_ASSIGNMENT_MAX {
            let slots = relay_slots(&world.targets, positions.len(), cfg.comm_range);
            if slots.len() != positions.len() {
                return; // fewer than two targets: nothing to relay
            }
            let assign = assign_slots(&positions, &slots, cfg.step);
            for (k, &i) in agents.iter().enumerate() {
                out[i] = Ok(best_action_towards(cfg, positions[k], slots[assign[k]]));
            }
        } else {
            let slots = needed_slots(&world.targets, positions.len(), cfg.comm_range);
            for (s, k) in assign_slots_sparse(&positions, &slots).into_iter().enumerate() {
                out[agents[k]] = Ok(best_action_towards(cfg, positions[k], slots[s]));
            }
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
    fn a_large_swarm_fills_the_needed_relays_and_a_margin_only() {
        // Range 0.05: an edge of 0.12 needs 2 relays, 6 for gaps of at most 0.35 x range.
        assert_eq!(needed_relays_per_edge(&[0.12], 200, 0.05), vec![6]);
        assert_eq!(needed_relays_per_edge(&[0.12], 4, 0.05), vec![4]);
        // The cheap edge is completed first; the long one (5 needed) cannot be with 6 agents
        // and gets no spare agent; a within-range edge gets its margin.
        assert_eq!(needed_relays_per_edge(&[0.3, 0.12, 0.04], 6, 0.05), vec![0, 5, 1]);
        assert_eq!(needed_relays_per_edge(&[0.3, 0.12, 0.04], 1000, 0.05), vec![17, 6, 2]);
        let (a, b) = (Point::new(0.2, 0.3), Point::new(0.32, 0.3));
        assert_eq!(needed_slots(&[a, b], 200, 0.05), line_points(a, b, 6, PaperReading::Interior));
    }

    #[test]
    fn spare_agents_of_a_large_swarm_hold() {
        let mut rng = crate::rng::TaskRng::new(5);
        let n = 200;
        let cfg = TaskConfig { comm_range: 0.05, step: 0.005, ..TaskConfig::paper_with_targets(n, 2) };
        let world = World {
            agents: (0..n).map(|_| Point::new(rng.unit(), rng.unit())).collect(),
            last_actions: vec![Action::HOLD; n],
            active: vec![true; n],
            targets: vec![Point::new(0.2, 0.3), Point::new(0.32, 0.3)],
            t: 0,
        };
        let mut out = vec![Ok(Action::HOLD); n];
        TreeRelayHeuristic.decide(&cfg, &world, &world.graph(cfg.comm_range), &mut out);
        let moving = out.iter().filter(|d| **d != Ok(Action::HOLD)).count();
        assert!((1..=6).contains(&moving), "{moving} agents move");
    }

    #[test]
    fn the_sparse_assignment_gives_distinct_agents_and_is_close_to_the_optimum() {
        let mut rng = crate::rng::TaskRng::new(3);
        let n = 300;
        let agents: Vec<Point> = (0..n).map(|_| Point::new(rng.unit(), rng.unit())).collect();
        let slots: Vec<Point> = (0..n).map(|_| Point::new(rng.unit(), rng.unit())).collect();
        let a = assign_slots_sparse(&agents, &slots);
        let mut seen = vec![false; n];
        for &i in &a {
            assert!(!seen[i]);
            seen[i] = true;
        }
        // Against the exact min-sum-of-squares assignment: total distance within 30 %.
        let exact = crate::heuristic::hungarian(&slots.iter().map(|s| agents.iter().map(|p| p.dist(*s).powi(2)).collect()).collect::<Vec<_>>());
        let total = |x: &[usize]| x.iter().enumerate().map(|(s, &i)| slots[s].dist(agents[i])).sum::<f64>();
        assert!(total(&a) <= 1.3 * total(&exact), "sparse {} exact {}", total(&a), total(&exact));
        // Fewer slots than agents: each slot gets an agent near it, all distinct.
        let few = &slots[..20];
        let a = assign_slots_sparse(&agents, few);
        assert_eq!(a.len(), 20);
        let mut b = a.clone();
        b.sort_unstable();
        b.dedup();
        assert_eq!(b.len(), 20);
        for (s, &i) in a.iter().enumerate() {
            assert!(few[s].dist(agents[i]) < 0.15, "slot {s} got an agent {} away", few[s].dist(agents[i]));
        }
    }
}

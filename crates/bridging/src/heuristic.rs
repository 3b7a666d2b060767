//! The centralized, non-learning baselines.
//!
//! * [`PaperHeuristic`] is the paper's Algorithm 1 "Centralized Heuristic (Baseline)": evenly
//!   spaced points on the T1-T2 line, each agent in turn takes the closest free point, then
//!   moves in the discretized direction of its point unless it is within 0.1 of it. Read
//!   literally (`|I|` points spaced between `x1` and `x2`, endpoints included) the points sit
//!   on the targets themselves, and for targets 0.5-0.7 apart with range 0.25 the middle
//!   gaps (0.25-0.35) can never all close: [`PaperReading::Literal`]. The reading we judge
//!   the authors meant spaces the `|I|` points strictly between the targets (fractions
//!   `j / (|I| + 1)`), gaps of at most 0.175: [`PaperReading::Interior`], the default of
//!   `heuristic-paper`. Spacing x-values on the line is the same as spacing points along the
//!   segment, which also covers a vertical T1-T2 line where the slope is undefined.
//! * [`RelayHeuristic`] is the strongest baseline we built: the same interior relay slots,
//!   but the agents are assigned to them *jointly* so that the slowest agent arrives as early
//!   as possible (bottleneck assignment on the per-axis travel time, ties broken by total
//!   distance), re-solved every tick as the targets move, and each agent takes the exact
//!   action that brings it closest to its slot (no 0.1 dead band, so slots are held
//!   precisely). It is centralized: it reads every position.
//!
//! Both decide for the paper's two targets only, and refuse other counts
//! ([`crate::policy::two_targets`]); the K-target baseline is [`crate::relay_tree`], which
//! reuses the slot assignment written here. Called through [`Policy`] by the evaluation, the
//! controller, the Python bindings (demonstrations for training) and the benches.

use crate::action::Action;
use crate::config::TaskConfig;
use crate::geometry::Point;
use crate::graph::Graph;
use crate::policy::{two_targets, Decision, Policy};
use crate::world::{apply_action, World};

/// Which reading of Algorithm 1's point spacing to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PaperReading {
    /// `|I|` points strictly between the targets (default).
    Interior,
    /// `|I|` points from T1 to T2, both targets' positions included (as written).
    Literal,
}

/// The relay points: `count` points on the segment `a - b`.
pub fn line_points(a: Point, b: Point, count: usize, reading: PaperReading) -> Vec<Point> {
    match (reading, count) {
        (_, 0) => Vec::new(),
        (PaperReading::Literal, 1) => vec![a.lerp(b, 0.5)],
        (PaperReading::Literal, n) => (0..n).map(|j| a.lerp(b, j as f64 / (n - 1) as f64)).collect(),
        (PaperReading::Interior, n) => (1..=n).map(|j| a.lerp(b, j as f64 / (n + 1) as f64)).collect(),
    }
}

fn active_agents(world: &World) -> Vec<usize> {
    (0..world.agents.len()).filter(|&i| world.active[i]).collect()
}

/// Algorithm 1 of the paper.
#[derive(Debug, Clone)]
pub struct PaperHeuristic {
    pub reading: PaperReading,
    /// "If d(i, e_i) <= 0.1: maintain current position."
    pub hold_radius: f64,
}

impl PaperHeuristic {
    pub fn new(reading: PaperReading) -> Self {
        PaperHeuristic { reading, hold_radius: 0.1 }
    }
}

/// The action whose direction is closest to the angle of `to - from` (8 sectors of 45°).
pub fn discretized_direction(from: Point, to: Point) -> Action {
    let alpha = (to.y - from.y).atan2(to.x - from.x);
    let sector = (alpha / std::f64::consts::FRAC_PI_4).round() as i32;
    let angle = sector as f64 * std::f64::consts::FRAC_PI_4;
    let sign = |v: f64| if v > 0.5 { 1 } else if v < -0.5 { -1 } else { 0 };
    Action::from_signs(sign(angle.cos()), sign(angle.sin()))
}

impl Policy for PaperHeuristic {
    fn name(&self) -> String {
        match self.reading {
            PaperReading::Interior => "heuristic-paper".into(),
            PaperReading::Literal => "heuristic-paper-literal".into(),
        }
    }

    fn decide(&mut self, _cfg: &TaskConfig, world: &World, _graph: &Graph, out: &mut [Decision]) {
        let Some([t1, t2]) = two_targets(&*self, world, out) else { return };
        out.fill(Ok(Action::HOLD));
        let agents = active_agents(world);
        let mut free = line_points(t1, t2, agents.len(), self.reading);
        for &i in &agents {
            let p = world.agents[i];
            let Some((k, _)) = free
                .iter()
                .enumerate()
                .min_by(|a, b| p.dist(*a.1).total_cmp(&p.dist(*b.1)))
            else {
                break;
            };
            let e = free.remove(k);
            if p.dist(e) > self.hold_radius {
                out[i] = Ok(discretized_direction(p, e));
            }
        }
    }
}

/// The strongest centralized baseline: bottleneck-optimal assignment to interior relay slots.
#[derive(Debug, Clone, Default)]
pub struct RelayHeuristic;

/// The action that brings `p` closest (Euclidean) to `goal`; hold wins ties.
pub fn best_action_towards(cfg: &TaskConfig, p: Point, goal: Point) -> Action {
    let mut best = (Action::HOLD, p.dist(goal));
    for a in Action::all() {
        let d = apply_action(cfg, p, a).dist(goal);
        if d < best.1 - 1e-12 {
            best = (a, d);
        }
    }
    best.0
}

/// Assigns `agents[i]` to `slots[assign[i]]` minimizing first the largest per-axis travel
/// (in whole steps), then the total Euclidean distance. Exact for up to 8 agents (all
/// permutations); past that, an exact min-sum assignment of squared distances (Hungarian).
pub fn assign_slots(agents: &[Point], slots: &[Point], step: f64) -> Vec<usize> {
    let n = agents.len();
    assert_eq!(n, slots.len());
    if n <= 8 {
        let steps = |a: Point, s: Point| (a.chebyshev(s) / step - 1e-9).ceil().max(0.0);
        let mut perm: Vec<usize> = (0..n).collect();
        let mut best = perm.clone();
        let mut best_key = (f64::INFINITY, f64::INFINITY);
        permute(&mut perm, 0, &mut |p| {
            let mut worst: f64 = 0.0;
            let mut total = 0.0;
            for (i, &s) in p.iter().enumerate() {
                worst = worst.max(steps(agents[i], slots[s]));
                total += agents[i].dist(slots[s]);
            }
            if worst < best_key.0 || (worst == best_key.0 && total < best_key.1 - 1e-12) {
                best_key = (worst, total);
                best.copy_from_slice(p);
            }
        });
        best
    } else {
        let cost: Vec<Vec<f64>> =
            agents.iter().map(|a| slots.iter().map(|s| a.dist(*s).powi(2)).collect()).collect();
        hungarian(&cost)
    }
}

fn permute(p: &mut [usize], k: usize, f: &mut impl FnMut(&[usize])) {
    if k == p.len() {
        f(p);
        return;
    }
    for i in k..p.len() {
        p.swap(k, i);
        permute(p, k + 1, f);
        p.swap(k, i);
    }
}

/// Minimum-cost perfect assignment of a square cost matrix (rows to columns), O(n^3).
pub fn hungarian(cost: &[Vec<f64>]) -> Vec<usize> {
    let n = cost.len();
    let (mut u, mut v) = (vec![0.0; n + 1], vec![0.0; n + 1]);
    let (mut p, mut way) = (vec![0usize; n + 1], vec![0usize; n + 1]);
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0;
        let mut minv = vec![f64::INFINITY; n + 1];
        let mut used = vec![false; n + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=n {
                if !used[j] {
                    let cur = cost[i0 - 1][j - 1] - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=n {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut assign = vec![0; n];
    for j in 1..=n {
        if p[j] > 0 {
            assign[p[j] - 1] = j - 1;
        }
    }
    assign
}

impl Policy for RelayHeuristic {
    fn name(&self) -> String {
        "heuristic".into()
    }

    fn decide(&mut self, cfg: &TaskConfig, world: &World, _graph: &Graph, out: &mut [Decision]) {
        let Some([t1, t2]) = two_targets(&*self, world, out) else { return };
        out.fill(Ok(Action::HOLD));
        let agents = active_agents(world);
        let slots = line_points(t1, t2, agents.len(), PaperReading::Interior);
        let positions: Vec<Point> = agents.iter().map(|&i| world.agents[i]).collect();
        let assign = assign_slots(&positions, &slots, cfg.step);
        for (k, &i) in agents.iter().enumerate() {
            out[i] = Ok(best_action_towards(cfg, positions[k], slots[assign[k]]));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn literal_points_include_the_targets_and_interior_points_do_not() {
        let a = Point::new(0.2, 0.5);
        let b = Point::new(0.8, 0.5);
        let lit = line_points(a, b, 3, PaperReading::Literal);
        assert_eq!(lit[0], a);
        assert_eq!(lit[2], b);
        let int = line_points(a, b, 3, PaperReading::Interior);
        assert!((int[0].x - 0.35).abs() < 1e-12 && (int[2].x - 0.65).abs() < 1e-12);
    }

    #[test]
    fn direction_is_discretized_into_eight_sectors() {
        let o = Point::new(0.5, 0.5);
        assert_eq!(discretized_direction(o, Point::new(0.9, 0.52)).signs(), (1, 0));
        assert_eq!(discretized_direction(o, Point::new(0.9, 0.9)).signs(), (1, 1));
        assert_eq!(discretized_direction(o, Point::new(0.1, 0.45)).signs(), (-1, 0));
        assert_eq!(discretized_direction(o, Point::new(0.48, 0.1)).signs(), (0, -1));
    }

    #[test]
    fn bottleneck_assignment_beats_greedy_nearest() {
        // Greedy nearest-first gives agent 0 the slot at 0.2 (0.1 away) and sends agent 1 all
        // the way to 0.5 (10 steps); the joint assignment needs only 4 steps for both.
        let agents = [Point::new(0.3, 0.0), Point::new(0.0, 0.0)];
        let slots = [Point::new(0.2, 0.0), Point::new(0.5, 0.0)];
        let a = assign_slots(&agents, &slots, 0.05);
        assert_eq!(a, vec![1, 0]);
        let h = hungarian(&[vec![4.0, 1.0], vec![2.0, 8.0]]);
        assert_eq!(h, vec![1, 0]);
    }
}

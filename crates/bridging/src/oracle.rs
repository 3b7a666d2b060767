//! The oracle: a provable upper bound on the coverage any policy can reach in a scenario.
//!
//! Targets ignore the agents, so a scenario fixes the targets' whole trajectory. At step `t`
//! agent `i` can only be within `t * step` of its start along each axis (one action moves at
//! most `step` per axis, in either diagonal mode) and inside the map: the box `B_i(t)`. That
//! box contains every position the agent can really reach (the real set is a finite lattice
//! inside it), so if no placement of the agents in their boxes links T1 and T2 at step `t`,
//! no policy links them at step `t`. The bound counts the steps where such a placement
//! exists; it relaxes only the requirement that consecutive placements be one move apart.
//!
//! Deciding "a placement exists" is exact, not sampled. The targets are linked iff some
//! ordered chain of distinct agents `T1 - a_1 - ... - a_k - T2` has every link within the
//! range. For one ordered chain, the places relay `j` can be are the convex set
//! `S_j = B_j ∩ (S_{j-1} ⊕ D_r)`, and the chain works iff T2 lies in `S_k ⊕ D_r`
//! ([`chain_feasible`]). Computed with convex polygons (exact Minkowski sums and clipping),
//! once with a 256-gon containing the range disk (a refusal is then certain) and once with
//! one inside it (an acceptance is then certain). Only a chain whose answer changes within
//! that sliver (a relative range difference of 7.5e-5: 2 cm on a 300 m map) is left
//! undecided; it counts as feasible, which keeps the bound an upper bound, and is reported
//! in [`Bound::undecided`].
//!
//! Chains are enumerated by depth-first search over the "box graph" (two agents can be
//! adjacent only if their boxes are within range), which also gives a quick exact refusal
//! when T2 is not reachable from T1 at all.
//!
//! **K targets** ([`coverage_bound`] with more than two targets at a step; with two it is the
//! exact test above, [`link_feasible`]). A step counts only if three necessary conditions of
//! "all K targets connected" hold, each sound on its own (every condition is implied by any
//! real placement that connects the targets):
//!
//! 1. *Reach*: all targets lie in one component of the box graph (targets as points, each
//!    agent as its box `B_i(t)`, an edge when the two are within range). A real network's
//!    every edge is an edge of the box graph, since each agent stands in its box. Once boxes
//!    are more than 1.5 ranges wide (late in an episode), boxes whose centres share or
//!    neighbour a grid cell are joined without the exact test: extra edges only, so still
//!    necessary, in O(N).
//! 2. *Enough relays*: a connected network of the K targets and `m` relays whose links are
//!    at most `r` long contains a spanning tree of `K + m` nodes, so `K + m - 1` links of
//!    total length at most `(K + m - 1) r`; that tree is a network joining the targets, so
//!    it is at least as long as their Steiner minimal tree `L_S`. Hence
//!    `m >= L_S / r - K + 1`, where `m` counts only agents of the targets' box-graph
//!    component. `L_S` is bounded below by the largest distance between two targets (a path
//!    joins them) and by `0.824 L_MST` (Chung and Graham, "A new bound for Euclidean Steiner
//!    minimal trees", Ann. N.Y. Acad. Sci. 440, 1985: the Steiner ratio is at least 0.824;
//!    the constant used is 0.82).
//! 3. *Every pair linkable* (swarms of at most [`PAIRWISE_MAX_AGENTS`] agents): each pair of
//!    targets passes the exact two-target test above, with the agents' boxes and the other
//!    targets as relays too (a box of a point, a hair wide, each: a pair may well be joined through a
//!    third target); connecting all targets connects each pair.
//!
//! The result is an upper bound, not the exact optimum: condition 3 lets different pairs use
//! the same agent at different places, and condition 2 ignores where the relays can be.

use crate::config::TaskConfig;
use crate::geometry::{Point, Rect};
use serde::Serialize;

/// The oracle's verdict on one scenario.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Bound {
    /// Scored steps (`episode_steps`).
    pub steps: usize,
    /// Steps at which some placement of the agents within reach links the targets.
    pub feasible_steps: usize,
    /// The earliest such step, if any.
    pub first_feasible: Option<usize>,
    /// Steps counted feasible without a certificate (0 in every run we have seen).
    pub undecided: usize,
}

impl Bound {
    /// The bound as a coverage percentage.
    pub fn coverage_pct(&self) -> f64 {
        100.0 * self.feasible_steps as f64 / self.steps as f64
    }
}

/// Verdict on one ordered chain or one step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    Feasible,
    Infeasible,
    Undecided,
}

/// The coverage bound for agents starting at `cfg.agent_starts` against the target
/// trajectory `targets` (`targets[t]` holds the K positions at step `t`, for
/// `t = 0..=episode_steps`, as [`crate::env::target_trajectory`] returns them); module docs.
/// A step of two targets is decided by the exact two-target test ([`link_feasible`]), one of
/// more by the K-target conditions ([`join_feasible`]).
pub fn coverage_bound(cfg: &TaskConfig, targets: &[Vec<Point>]) -> Bound {
    let steps = cfg.episode_steps.min(targets.len().saturating_sub(1));
    let mut bound = Bound { steps, feasible_steps: 0, first_feasible: None, undecided: 0 };
    for (t, ts) in targets.iter().enumerate().take(steps + 1).skip(1) {
        let half = t as f64 * cfg.step;
        let boxes: Vec<Rect> = cfg.agent_starts.iter().map(|&s| Rect::around_clipped(s, half)).collect();
        let verdict = match ts[..] {
            [t1, t2] => link_feasible(t1, t2, &boxes, cfg.comm_range),
            _ => join_feasible(ts, &cfg.agent_starts, half, &boxes, cfg.comm_range),
        };
        match verdict {
            Verdict::Infeasible => {}
            v => {
                bound.feasible_steps += 1;
                bound.first_feasible.get_or_insert(t);
                if v == Verdict::Undecided {
                    bound.undecided += 1;
                }
            }
        }
    }
    bound
}

/// Swarms up to this size also get the per-pair exact test (condition 3 of the module docs).
pub const PAIRWISE_MAX_AGENTS: usize = 12;

/// A lower bound on the Steiner ratio (Chung and Graham 1985 proved 0.824; module docs).
const STEINER_RATIO_LOWER: f64 = 0.82;

/// Whether agents in `boxes` (box `i` is `centres[i]` grown by `half`, clipped to the map)
/// can possibly connect all of `targets` at range `r`: the three conditions of the module
/// docs. `Feasible` means none of them rules the placement out.
pub fn join_feasible(targets: &[Point], centres: &[Point], half: f64, boxes: &[Rect], r: f64) -> Verdict {
    let (k, n) = (targets.len(), boxes.len());
    if k < 2 {
        return Verdict::Feasible;
    }
    // 1. Reach: union-find over targets (0..k) and boxes (k..k + n).
    let mut parent: Vec<usize> = (0..k + n).collect();
    fn find(parent: &mut [usize], mut v: usize) -> usize {
        while parent[v] != v {
            parent[v] = parent[parent[v]];
            v = parent[v];
        }
        v
    }
    let union = |parent: &mut Vec<usize>, a: usize, b: usize| {
        let (ra, rb) = (find(parent, a), find(parent, b));
        if ra != rb {
            parent[ra.max(rb)] = ra.min(rb);
        }
    };
    for i in 0..k {
        for j in (i + 1)..k {
            if targets[i].dist(targets[j]) <= r {
                union(&mut parent, i, j);
            }
        }
        for b in 0..n {
            if boxes[b].dist_point(targets[i]) <= r {
                union(&mut parent, i, k + b);
            }
        }
    }
    // Two boxes within range have centres within r + 2 * half of each other on each axis.
    let members: Vec<u32> = (0..n as u32).filter(|&b| centres[b as usize].is_finite()).collect();
    let reach = r + 2.0 * half;
    if half <= 1.5 * r {
        crate::graph::near_pairs(centres, &members, reach, |a, b| {
            if boxes[a].dist_rect(&boxes[b]) <= r {
                union(&mut parent, k + a, k + b);
            }
        });
    } else {
        // Boxes much wider than the range: every pair in the same or adjacent cells of side
        // `reach` is joined without the exact test. That only adds edges to the box graph
        // (every real edge is among them), so the condition stays necessary, and it costs
        // O(N) where the exact pairs would be nearly all N^2 of them.
        let cell = |p: Point| ((p.x / reach).floor() as i64, (p.y / reach).floor() as i64);
        let mut first_in: std::collections::BTreeMap<(i64, i64), usize> = std::collections::BTreeMap::new();
        for &b in &members {
            let b = b as usize;
            match first_in.get(&cell(centres[b])) {
                Some(&f) => union(&mut parent, k + f, k + b),
                None => {
                    first_in.insert(cell(centres[b]), b);
                }
            }
        }
        for (&(cx, cy), &f) in &first_in {
            for (dx, dy) in [(0i64, 1i64), (1, -1), (1, 0), (1, 1)] {
                if let Some(&g) = first_in.get(&(cx + dx, cy + dy)) {
                    union(&mut parent, k + f, k + g);
                }
            }
        }
    }
    let root = find(&mut parent, 0);
    if (1..k).any(|i| find(&mut parent, i) != root) {
        return Verdict::Infeasible;
    }
    // 2. Enough relays among the agents that can reach the targets' component.
    let reachable = (0..n).filter(|&b| find(&mut parent, k + b) == root).count();
    let mst: f64 = crate::relay_tree::minimum_spanning_tree(targets).iter().map(|&(a, b)| targets[a].dist(targets[b])).sum();
    let mut farthest: f64 = 0.0;
    for i in 0..k {
        for j in (i + 1)..k {
            farthest = farthest.max(targets[i].dist(targets[j]));
        }
    }
    let steiner = farthest.max(STEINER_RATIO_LOWER * mst);
    // A hair of slack for rounding: the bound must never refuse a step a placement links.
    if (reachable as f64) < steiner / r - (k as f64 - 1.0) - 1e-9 {
        return Verdict::Infeasible;
    }
    // 3. Every pair linkable, for small swarms.
    let mut verdict = Verdict::Feasible;
    if n <= PAIRWISE_MAX_AGENTS {
        for i in 0..k {
            for j in (i + 1)..k {
                let mut relays = boxes.to_vec();
                // A hair wider than a point, so that the inner polygon test can certify chains
                // through it (a larger box only relaxes the test).
                relays.extend(targets.iter().enumerate().filter(|&(m, _)| m != i && m != j).map(|(_, &p)| Rect::around_clipped(p, 1e-9)));
                match link_feasible(targets[i], targets[j], &relays, r) {
                    Verdict::Infeasible => return Verdict::Infeasible,
                    Verdict::Undecided => verdict = Verdict::Undecided,
                    Verdict::Feasible => {}
                }
            }
        }
    }
    verdict
}

/// Whether agents placed anywhere in `boxes` can link `t1` and `t2` at range `r`.
pub fn link_feasible(t1: Point, t2: Point, boxes: &[Rect], r: f64) -> Verdict {
    if t1.dist(t2) <= r {
        return Verdict::Feasible;
    }
    let n = boxes.len();
    // Quick exact refusal: T2 must be reachable from T1 in the box graph.
    let mut seen = vec![false; n];
    let mut stack: Vec<usize> = (0..n).filter(|&i| boxes[i].dist_point(t1) <= r).collect();
    for &i in &stack {
        seen[i] = true;
    }
    let mut reaches_t2 = false;
    while let Some(i) = stack.pop() {
        if boxes[i].dist_point(t2) <= r {
            reaches_t2 = true;
        }
        for j in 0..n {
            if !seen[j] && boxes[i].dist_rect(&boxes[j]) <= r {
                seen[j] = true;
                stack.push(j);
            }
        }
    }
    if !reaches_t2 {
        return Verdict::Infeasible;
    }
    let mut search = ChainSearch { t1, t2, boxes, r, chain: Vec::new(), used: vec![false; n], budget: 20_000, undecided: false };
    if search.extend() {
        return Verdict::Feasible;
    }
    if search.undecided || search.budget == 0 {
        Verdict::Undecided
    } else {
        Verdict::Infeasible
    }
}

struct ChainSearch<'a> {
    t1: Point,
    t2: Point,
    boxes: &'a [Rect],
    r: f64,
    chain: Vec<usize>,
    used: Vec<bool>,
    budget: usize,
    undecided: bool,
}

impl ChainSearch<'_> {
    /// Depth-first over ordered chains; true as soon as one is feasible.
    fn extend(&mut self) -> bool {
        for j in 0..self.boxes.len() {
            if self.used[j] || self.budget == 0 {
                continue;
            }
            let near = match self.chain.last() {
                None => self.boxes[j].dist_point(self.t1) <= self.r,
                Some(&i) => self.boxes[i].dist_rect(&self.boxes[j]) <= self.r,
            };
            if !near {
                continue;
            }
            self.budget -= 1;
            self.chain.push(j);
            self.used[j] = true;
            let k = self.chain.len();
            if self.boxes[j].dist_point(self.t2) <= self.r && self.t1.dist(self.t2) <= (k + 1) as f64 * self.r {
                let boxes: Vec<Rect> = self.chain.iter().map(|&c| self.boxes[c]).collect();
                match chain_feasible(self.t1, self.t2, &boxes, self.r) {
                    Verdict::Feasible => return true,
                    Verdict::Undecided => self.undecided = true,
                    Verdict::Infeasible => {}
                }
            }
            if self.extend() {
                return true;
            }
            self.chain.pop();
            self.used[j] = false;
        }
        false
    }
}

/// Sides of the polygons that stand in for the range disk.
const SIDES: usize = 256;

/// Exact verdict for the ordered chain `a - B_1 - ... - B_k - b`, up to the polygon slack.
///
/// The set of places relay `j` can occupy given the relays before it is
/// `S_j = B_j ∩ (S_{j-1} ⊕ D_r)` with `S_0 = {a}`; the chain works iff `b ∈ S_k ⊕ D_r`. Every
/// `S_j` is convex. With the disk replaced by a regular polygon *containing* it, the sets
/// can only grow (so "infeasible" is certain); with one *inside* it they can only shrink (so
/// "feasible" is certain). Polygon Minkowski sums and box clipping are exact operations.
pub fn chain_feasible(a: Point, b: Point, boxes: &[Rect], r: f64) -> Verdict {
    let k = boxes.len();
    // Quick certificate: relays evenly spaced on the segment, projected into their boxes.
    let p: Vec<Point> = (0..k).map(|j| boxes[j].project(a.lerp(b, (j + 1) as f64 / (k + 1) as f64))).collect();
    let mut longest = a.dist(p[0]).max(b.dist(p[k - 1]));
    for w in p.windows(2) {
        longest = longest.max(w[0].dist(w[1]));
    }
    if longest <= r {
        return Verdict::Feasible;
    }
    let outer = regular_polygon(r / (std::f64::consts::PI / SIDES as f64).cos());
    if !chain_reaches(a, b, boxes, &outer, 1e-12) {
        return Verdict::Infeasible;
    }
    let inner = regular_polygon(r);
    if chain_reaches(a, b, boxes, &inner, -1e-12) {
        Verdict::Feasible
    } else {
        Verdict::Undecided
    }
}

/// Whether `b ∈ S_k ⊕ disk` when the disk is the convex polygon `disk` (centred at 0); the
/// boxes are grown by `grow` (a hair outwards for the outer test, inwards for the inner).
fn chain_reaches(a: Point, b: Point, boxes: &[Rect], disk: &[Point], grow: f64) -> bool {
    let mut set: Vec<Point> = disk.iter().map(|&q| q + a).collect();
    for bx in boxes {
        let grown = Rect { lo: bx.lo - Point::new(grow, grow), hi: bx.hi + Point::new(grow, grow) };
        let clipped = clip_to_rect(&set, &grown);
        if clipped.is_empty() {
            return false;
        }
        set = if clipped.len() < 3 {
            // A point or a segment (a tangency): its sum with the disk is the hull of the
            // translated disks, which the segment's ends span.
            let (lo, hi) = bounds(&clipped);
            let d: Vec<Point> = if grow >= 0.0 {
                vec![lo, Point::new(hi.x, lo.y), hi, Point::new(lo.x, hi.y)]
            } else {
                vec![lo.lerp(hi, 0.5)]
            };
            minkowski_points(&d, disk)
        } else {
            minkowski(&clipped, disk)
        };
    }
    contains(&set, b)
}

fn regular_polygon(circumradius: f64) -> Vec<Point> {
    (0..SIDES)
        .map(|i| {
            let t = std::f64::consts::TAU * (i as f64 + 0.5) / SIDES as f64;
            Point::new(circumradius * t.cos(), circumradius * t.sin())
        })
        .collect()
}

fn cross(o: Point, a: Point, b: Point) -> f64 {
    (a.x - o.x) * (b.y - o.y) - (a.y - o.y) * (b.x - o.x)
}

fn bounds(ps: &[Point]) -> (Point, Point) {
    let mut lo = ps[0];
    let mut hi = ps[0];
    for p in ps {
        lo = Point::new(lo.x.min(p.x), lo.y.min(p.y));
        hi = Point::new(hi.x.max(p.x), hi.y.max(p.y));
    }
    (lo, hi)
}

/// Sutherland-Hodgman clipping of a convex CCW polygon to a box.
fn clip_to_rect(poly: &[Point], r: &Rect) -> Vec<Point> {
    let mut out = poly.to_vec();
    // (normal axis, sign, bound): keep points with sign * coord <= sign * bound.
    let planes = [(0, -1.0, r.lo.x), (0, 1.0, r.hi.x), (1, -1.0, r.lo.y), (1, 1.0, r.hi.y)];
    for (axis, sign, bound) in planes {
        if out.is_empty() {
            break;
        }
        let coord = |p: &Point| if axis == 0 { p.x } else { p.y };
        let inside = |p: &Point| sign * coord(p) <= sign * bound;
        let input = std::mem::take(&mut out);
        for i in 0..input.len() {
            let cur = input[i];
            let prev = input[(i + input.len() - 1) % input.len()];
            let (ci, pi) = (inside(&cur), inside(&prev));
            if ci != pi {
                let f = (bound - coord(&prev)) / (coord(&cur) - coord(&prev));
                out.push(prev.lerp(cur, f));
            }
            if ci {
                out.push(cur);
            }
        }
    }
    out
}

/// Minkowski sum of two convex CCW polygons (edge merge, O(n + m)).
fn minkowski(p: &[Point], q: &[Point]) -> Vec<Point> {
    let start = |v: &[Point]| {
        (0..v.len())
            .min_by(|&i, &j| v[i].y.total_cmp(&v[j].y).then(v[i].x.total_cmp(&v[j].x)))
            .unwrap_or(0)
    };
    let rot = |v: &[Point]| {
        let s = start(v);
        let mut r: Vec<Point> = v[s..].iter().chain(&v[..s]).copied().collect();
        r.push(r[0]);
        r.push(r[1]);
        r
    };
    let (p, q) = (rot(p), rot(q));
    let (mut i, mut j) = (0, 0);
    let mut out = Vec::with_capacity(p.len() + q.len());
    while i < p.len() - 2 || j < q.len() - 2 {
        out.push(p[i] + q[j]);
        let c = cross(Point::default(), p[i + 1] - p[i], q[j + 1] - q[j]);
        if c >= 0.0 && i < p.len() - 2 {
            i += 1;
        }
        if c <= 0.0 && j < q.len() - 2 {
            j += 1;
        }
    }
    out
}

/// Minkowski sum of a small point set's hull with a convex polygon.
fn minkowski_points(points: &[Point], q: &[Point]) -> Vec<Point> {
    if points.len() == 1 {
        return q.iter().map(|&v| v + points[0]).collect();
    }
    minkowski(points, q)
}

fn contains(poly: &[Point], p: Point) -> bool {
    (0..poly.len()).all(|i| cross(poly[i], poly[(i + 1) % poly.len()], p) >= -1e-15)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(x0: f64, y0: f64, x1: f64, y1: f64) -> Rect {
        Rect { lo: Point::new(x0, y0), hi: Point::new(x1, y1) }
    }

    #[test]
    fn one_relay_in_the_middle_links_targets_half_a_range_apart_each_side() {
        let v = link_feasible(Point::new(0.32, 0.5), Point::new(0.78, 0.5), &[r(0.5, 0.4, 0.6, 0.6)], 0.25);
        assert_eq!(v, Verdict::Feasible);
    }

    #[test]
    fn one_big_box_cannot_relay_when_no_single_point_sees_both_targets() {
        // The box touches both targets' disks but no point of it is within 0.25 of both.
        let v = chain_feasible(Point::new(0.2, 0.5), Point::new(0.8, 0.5), &[r(0.0, 0.0, 1.0, 1.0)], 0.25);
        assert_eq!(v, Verdict::Infeasible);
    }

    #[test]
    fn two_relays_bridge_what_one_cannot() {
        let b = r(0.0, 0.0, 1.0, 1.0);
        let v = link_feasible(Point::new(0.2, 0.5), Point::new(0.8, 0.5), &[b, b], 0.25);
        assert_eq!(v, Verdict::Feasible);
    }

    #[test]
    fn three_targets_need_as_many_relays_as_their_tree_is_long() {
        // Targets on a line 0.45 apart at range 0.25: the Steiner tree is the segment, 0.9
        // long, so at least 0.9 / 0.25 - 2 = 1.6, i.e. 2 relays. One agent anywhere cannot.
        let t = [Point::new(0.05, 0.5), Point::new(0.5, 0.5), Point::new(0.95, 0.5)];
        let everywhere = r(0.0, 0.0, 1.0, 1.0);
        let c = [Point::new(0.5, 0.5)];
        assert_eq!(join_feasible(&t, &c, 1.0, &[everywhere], 0.25), Verdict::Infeasible);
        let c2 = [Point::new(0.5, 0.5); 2];
        assert_ne!(join_feasible(&t, &c2, 1.0, &[everywhere, everywhere], 0.25), Verdict::Infeasible);
        // Two agents stuck far away cannot reach.
        let far = [r(0.0, 0.0, 0.05, 0.05), r(0.0, 0.0, 0.05, 0.05)];
        let fc = [Point::new(0.025, 0.025); 2];
        assert_eq!(join_feasible(&t, &fc, 0.025, &far, 0.25), Verdict::Infeasible);
    }

    #[test]
    fn boxes_out_of_reach_are_refused() {
        let v = link_feasible(Point::new(0.6, 0.5), Point::new(0.95, 0.95), &[r(0.0, 0.0, 0.1, 0.1)], 0.25);
        assert_eq!(v, Verdict::Infeasible);
    }
}

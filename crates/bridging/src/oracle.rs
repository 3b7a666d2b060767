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
//! range. For one ordered chain this is a convex feasibility problem
//! (`p_j in B_j`, `|p_j - p_{j-1}| <= r`), and we settle it either way with a certificate:
//!
//! * **feasible**: alternating projections onto the boxes and the link constraints find
//!   points, which are then checked directly (links within `r + 1e-7`);
//! * **infeasible**: a dual vector `v_1..v_{k+1}` with
//!   `min_{p in boxes} sum_l v_l . (p_l - p_{l-1}) - r * sum_l |v_l| > 0`, which no feasible
//!   placement can satisfy (each `v_l . (p_l - p_{l-1}) <= |v_l| r`); the minimum over boxes
//!   is closed-form, so the certificate is checked exactly. Supergradient ascent finds it.
//!
//! Chains are enumerated by depth-first search over the "box graph" (two agents can be
//! adjacent only if their boxes are within range), which also gives a quick exact refusal
//! when T2 is not reachable from T1 at all. A chain neither method settles within its
//! iteration budget counts as feasible, which keeps the bound an upper bound, and is
//! reported in [`Bound::undecided`].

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
/// trajectory `targets` (`targets[t]` for `t = 0..=episode_steps`, as
/// [`crate::env::target_trajectory`] returns it).
pub fn coverage_bound(cfg: &TaskConfig, targets: &[[Point; 2]]) -> Bound {
    let steps = cfg.episode_steps.min(targets.len().saturating_sub(1));
    let mut bound = Bound { steps, feasible_steps: 0, first_feasible: None, undecided: 0 };
    for (t, &[t1, t2]) in targets.iter().enumerate().take(steps + 1).skip(1) {
        let half = t as f64 * cfg.step;
        let boxes: Vec<Rect> = cfg.agent_starts.iter().map(|&s| Rect::around_clipped(s, half)).collect();
        match link_feasible(t1, t2, &boxes, cfg.comm_range) {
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

const LINK_TOL: f64 = 1e-7;

/// Exact verdict for the ordered chain `a - B_1 - ... - B_k - b`.
pub fn chain_feasible(a: Point, b: Point, boxes: &[Rect], r: f64) -> Verdict {
    let k = boxes.len();
    // 1. Even spacing on the segment, projected into the boxes.
    let mut p: Vec<Point> = (0..k).map(|j| boxes[j].project(a.lerp(b, (j + 1) as f64 / (k + 1) as f64))).collect();
    if max_link(a, b, &p) <= r + LINK_TOL {
        return Verdict::Feasible;
    }
    // 2. Alternating projections.
    for sweep in 0..400 {
        for l in 0..=k {
            match (l, k) {
                (0, _) => p[0] = pull_within(a, p[0], r),
                (l, k) if l == k => p[k - 1] = pull_within(b, p[k - 1], r),
                (l, _) => {
                    let (q, s) = shrink_pair(p[l - 1], p[l], r);
                    p[l - 1] = q;
                    p[l] = s;
                }
            }
        }
        for (pj, bj) in p.iter_mut().zip(boxes) {
            *pj = bj.project(*pj);
        }
        if sweep % 8 == 0 && max_link(a, b, &p) <= r + LINK_TOL {
            return Verdict::Feasible;
        }
    }
    if max_link(a, b, &p) <= r + LINK_TOL {
        return Verdict::Feasible;
    }
    // 3. Dual certificate of infeasibility.
    if infeasibility_certificate(a, b, boxes, r, &p) {
        Verdict::Infeasible
    } else {
        Verdict::Undecided
    }
}

fn max_link(a: Point, b: Point, p: &[Point]) -> f64 {
    let mut m = a.dist(p[0]).max(b.dist(p[p.len() - 1]));
    for w in p.windows(2) {
        m = m.max(w[0].dist(w[1]));
    }
    m
}

/// Moves `p` to within `r` of the fixed point `anchor` (projection onto the disk).
fn pull_within(anchor: Point, p: Point, r: f64) -> Point {
    let d = anchor.dist(p);
    if d <= r {
        p
    } else {
        anchor.lerp(p, r / d)
    }
}

/// Projects the pair `(p, q)` onto `{|p - q| <= r}`.
fn shrink_pair(p: Point, q: Point, r: f64) -> (Point, Point) {
    let d = p.dist(q);
    if d <= r {
        return (p, q);
    }
    let m = p.lerp(q, 0.5);
    let f = r / d;
    (m + (p - m) * f, m + (q - m) * f)
}

/// The dual function `phi(v) = min_{p in boxes} sum_l v_l . (p_l - p_{l-1}) - r sum_l |v_l|`
/// with `p_0 = a`, `p_{k+1} = b`, and its supergradient.
fn dual(a: Point, b: Point, boxes: &[Rect], r: f64, v: &[Point]) -> (f64, Vec<Point>) {
    let k = boxes.len();
    let mut pts = Vec::with_capacity(k + 2);
    pts.push(a);
    let mut value = v[k].x * b.x + v[k].y * b.y - (v[0].x * a.x + v[0].y * a.y);
    for j in 0..k {
        let w = v[j] - v[j + 1];
        value += boxes[j].min_dot(w);
        pts.push(boxes[j].argmin_dot(w));
    }
    pts.push(b);
    let mut grad = Vec::with_capacity(k + 1);
    for l in 0..=k {
        let norm = v[l].x.hypot(v[l].y);
        value -= r * norm;
        let unit = if norm > 0.0 { v[l] * (1.0 / norm) } else { Point::default() };
        grad.push((pts[l + 1] - pts[l]) - unit * r);
    }
    (value, grad)
}

fn infeasibility_certificate(a: Point, b: Point, boxes: &[Rect], r: f64, hint: &[Point]) -> bool {
    let k = boxes.len();
    // Start from the directions of the stuck projection iterate (or along a -> b).
    let mut v: Vec<Point> = Vec::with_capacity(k + 1);
    let mut prev = a;
    for l in 0..=k {
        let next = if l == k { b } else { hint[l] };
        let d = next - prev;
        let n = d.x.hypot(d.y);
        v.push(if n > 1e-12 { d * (1.0 / n) } else { (b - a) * (1.0 / a.dist(b).max(1e-12)) });
        prev = next;
    }
    normalize(&mut v);
    let mut step = 0.5;
    for it in 0..3000 {
        let (value, grad) = dual(a, b, boxes, r, &v);
        if value > 1e-9 {
            return true;
        }
        for (vl, g) in v.iter_mut().zip(&grad) {
            *vl = *vl + *g * step;
        }
        normalize(&mut v);
        if it % 100 == 99 {
            step *= 0.7;
        }
    }
    false
}

fn normalize(v: &mut [Point]) {
    let s: f64 = v.iter().map(|p| p.x.hypot(p.y)).sum();
    if s > 0.0 {
        for p in v.iter_mut() {
            *p = *p * (1.0 / s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(x0: f64, y0: f64, x1: f64, y1: f64) -> Rect {
        Rect { lo: Point::new(x0, y0), hi: Point::new(x1, y1) }
    }

    #[test]
    fn one_relay_in_the_middle_links_targets_half_a_range_apart_each_side() {
        let v = link_feasible(Point::new(0.3, 0.5), Point::new(0.8, 0.5), &[r(0.5, 0.4, 0.6, 0.6)], 0.25);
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
    fn boxes_out_of_reach_are_refused() {
        let v = link_feasible(Point::new(0.6, 0.5), Point::new(0.95, 0.95), &[r(0.0, 0.0, 0.1, 0.1)], 0.25);
        assert_eq!(v, Verdict::Infeasible);
    }
}

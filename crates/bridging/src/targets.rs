//! `U_T`, the moving-target update function: how the targets move.
//!
//! The paper's targets follow "a seeded random number generator" that keeps them between 0.5
//! and 0.7 apart; that is [`TargetMotionSpec::RandomWalk`]. The motion is pluggable: scripted
//! waypoint lists, a static set and an orbit are built in ([`TargetMotionSpec::build`] makes
//! one for a scenario), and anything implementing [`TargetMotion`] can be handed to
//! [`crate::Env::with_motion`]. Targets never react to the agents, so a scenario's whole
//! target trajectory is fixed by its seed; that is what lets every policy face the very same
//! scenarios and what the oracle bound relies on. What does not live here: the models as
//! written in configs and mission files ([`TargetMotionSpec`], with the rest of the task's
//! configuration in [`crate::config`]). Called by the environment and by the SITL, which
//! flies the targets of a mission along the same trajectories.
//!
//! **K targets.** Every model is written for K targets (`cfg.target_count`; the paper's task
//! has two). The separation rules hold per pair: no two targets come closer than
//! `target_min_sep`, and target `k >= 1` stays within `target_max_sep` of its *partner*,
//! target `k - 1` (a chain: with K = 2 the one pair T1-T2, exactly the paper's rule). Targets
//! move one after the other, T1 first, each against the others' latest positions, as T2 moved
//! against T1's new position in the paper's two-target walk; so K = 2 draws exactly the
//! numbers the paper's walk drew.

use crate::action::Action;
use crate::config::{TargetMotionSpec, TaskConfig};
use crate::geometry::Point;
use crate::rng::TaskRng;

/// A motion model of the K targets, stepped once per decision. `Sync` so that environments
/// can be read from several threads at once (batched training observes them so).
pub trait TargetMotion: Send + Sync {
    /// Positions at `t = 0` (K of them, T1 first).
    fn initial(&mut self) -> Vec<Point>;
    /// Positions at `t + 1`, given those at `t`.
    fn advance(&mut self, t: usize, current: &[Point]) -> Vec<Point>;
}

impl TargetMotionSpec {
    /// The motion model of `cfg.target_count` targets for one scenario, seeded by `seed`.
    pub fn build(&self, cfg: &TaskConfig, seed: u64) -> Box<dyn TargetMotion> {
        let k = cfg.target_count.max(2);
        match self {
            TargetMotionSpec::RandomWalk => Box::new(RandomWalk::new(cfg, seed)),
            TargetMotionSpec::Static { positions } => {
                let at = match positions {
                    Some(ps) if ps.len() == k => ps.clone(),
                    _ => RandomWalk::new(cfg, seed).draw_initial(),
                };
                Box::new(Static(at))
            }
            TargetMotionSpec::Scripted { t1, t2, more, repeat } => {
                let mut paths = vec![t1.clone(), t2.clone()];
                paths.extend(more.iter().cloned());
                paths.truncate(k);
                Box::new(Scripted { next: vec![0; paths.len()], paths, repeat: *repeat, step: cfg.step })
            }
            TargetMotionSpec::Orbit { centre, radius, period_steps } => {
                Box::new(Orbit { centre: *centre, radius: *radius, period: *period_steps, count: k })
            }
        }
    }
}

/// The paper's seeded random walk under the separation rules.
#[derive(Debug, Clone)]
pub struct RandomWalk {
    rng: TaskRng,
    moves: Vec<Point>,
    min_sep: f64,
    max_sep: f64,
    count: usize,
}

impl RandomWalk {
    pub fn new(cfg: &TaskConfig, seed: u64) -> Self {
        RandomWalk {
            rng: TaskRng::new(seed),
            moves: Action::all().filter(|a| !a.is_hold()).map(|a| cfg.displacement(a)).collect(),
            min_sep: cfg.target_min_sep,
            max_sep: cfg.target_max_sep,
            count: cfg.target_count.max(2),
        }
    }

    /// The rule between targets `i` and `j` at `a` and `b`: at least `min_sep` apart, and at
    /// most `max_sep` when one is the other's partner.
    fn pair_ok(&self, i: usize, j: usize, a: Point, b: Point) -> bool {
        let d = a.dist(b);
        d >= self.min_sep && (i.abs_diff(j) != 1 || d <= self.max_sep)
    }

    /// Whether target `k` at `p` keeps its rules with every other target of `at`.
    fn rules_ok(&self, k: usize, p: Point, at: &[Point]) -> bool {
        at.iter().enumerate().all(|(j, &q)| j == k || self.pair_ok(k, j, p, q))
    }

    fn draw_initial(&mut self) -> Vec<Point> {
        // Rejection sampling; the acceptance rate for the paper's range is about 1 in 4, and a
        // hard cap keeps an (unvalidated) impossible range from looping forever: the last
        // draw is then kept, and the walk holds whichever target has no legal move.
        let mut at = vec![Point::new(0.25, 0.5), Point::new(0.75, 0.5)];
        for _ in 0..100_000 {
            let a = Point::new(self.rng.unit(), self.rng.unit());
            let b = Point::new(self.rng.unit(), self.rng.unit());
            at = vec![a, b];
            if self.pair_ok(0, 1, a, b) {
                break;
            }
        }
        for k in 2..self.count {
            let mut p = Point::default();
            for _ in 0..100_000 {
                p = Point::new(self.rng.unit(), self.rng.unit());
                if self.rules_ok(k, p, &at) {
                    break;
                }
            }
            at.push(p);
        }
        at
    }

    fn move_one(&mut self, k: usize, at: &[Point]) -> Point {
        let me = at[k];
        let mut legal = [Point::default(); 8];
        let mut n = 0;
        for &d in &self.moves {
            let p = me + d;
            if p.in_unit_square() && self.rules_ok(k, p, at) {
                legal[n] = p;
                n += 1;
            }
        }
        if n == 0 {
            me
        } else {
            legal[self.rng.below(n as u32) as usize]
        }
    }
}

impl TargetMotion for RandomWalk {
    fn initial(&mut self) -> Vec<Point> {
        self.draw_initial()
    }

    fn advance(&mut self, _t: usize, current: &[Point]) -> Vec<Point> {
        let mut at = current.to_vec();
        for k in 0..at.len() {
            at[k] = self.move_one(k, &at);
        }
        at
    }
}

struct Static(Vec<Point>);

impl TargetMotion for Static {
    fn initial(&mut self) -> Vec<Point> {
        self.0.clone()
    }
    fn advance(&mut self, _t: usize, current: &[Point]) -> Vec<Point> {
        current.to_vec()
    }
}

struct Scripted {
    paths: Vec<Vec<Point>>,
    next: Vec<usize>,
    repeat: bool,
    step: f64,
}

impl TargetMotion for Scripted {
    fn initial(&mut self) -> Vec<Point> {
        self.next.fill(1);
        self.paths.iter().map(|p| p[0]).collect()
    }

    fn advance(&mut self, _t: usize, current: &[Point]) -> Vec<Point> {
        let mut out = current.to_vec();
        for k in 0..self.paths.len() {
            let path = &self.paths[k];
            if self.next[k] >= path.len() {
                if !self.repeat || path.len() < 2 {
                    continue;
                }
                self.next[k] = 0;
            }
            let goal = path[self.next[k]];
            let d = current[k].dist(goal);
            if d <= self.step {
                out[k] = goal;
                self.next[k] += 1;
            } else {
                out[k] = current[k].lerp(goal, self.step / d);
            }
        }
        out
    }
}

struct Orbit {
    centre: Point,
    radius: f64,
    period: usize,
    count: usize,
}

impl Orbit {
    fn at(&self, t: usize) -> Vec<Point> {
        let a = std::f64::consts::TAU * (t % self.period) as f64 / self.period as f64;
        if self.count == 2 {
            // The two-target form, kept as it was written so that K = 2 is bit for bit the same.
            let off = Point::new(a.cos(), a.sin()) * self.radius;
            return vec![self.centre + off, self.centre - off];
        }
        (0..self.count)
            .map(|j| {
                let b = a + std::f64::consts::TAU * j as f64 / self.count as f64;
                self.centre + Point::new(b.cos(), b.sin()) * self.radius
            })
            .collect()
    }
}

impl TargetMotion for Orbit {
    fn initial(&mut self) -> Vec<Point> {
        self.at(0)
    }
    fn advance(&mut self, t: usize, _current: &[Point]) -> Vec<Point> {
        self.at(t + 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scripted_targets_walk_their_waypoints_one_step_at_a_time() {
        let cfg = TaskConfig::paper(3);
        let spec = TargetMotionSpec::Scripted {
            t1: vec![Point::new(0.2, 0.2), Point::new(0.3, 0.2)],
            t2: vec![Point::new(0.8, 0.8)],
            more: Vec::new(),
            repeat: false,
        };
        let mut m = spec.build(&cfg, 0);
        let p0 = m.initial();
        let p1 = m.advance(0, &p0);
        assert!((p1[0].x - 0.25).abs() < 1e-12 && p1[1] == p0[1]);
        let p2 = m.advance(1, &p1);
        let p3 = m.advance(2, &p2);
        assert_eq!(p2[0], Point::new(0.3, 0.2));
        assert_eq!(p3[0], p2[0]);
    }

    #[test]
    fn orbit_keeps_its_separation() {
        let cfg = TaskConfig::paper(3);
        let spec = TargetMotionSpec::Orbit { centre: Point::new(0.5, 0.5), radius: 0.3, period_steps: 40 };
        let mut m = spec.build(&cfg, 0);
        let mut p = m.initial();
        for t in 0..100 {
            p = m.advance(t, &p);
            assert!((p[0].dist(p[1]) - 0.6).abs() < 1e-9);
        }
    }

    #[test]
    fn k_targets_keep_the_minimum_separation_per_pair_and_partners_within_the_maximum() {
        let cfg = TaskConfig { target_min_sep: 0.1, target_max_sep: 0.3, ..TaskConfig::paper_with_targets(3, 6) };
        for seed in 0..20 {
            let mut m = TargetMotionSpec::RandomWalk.build(&cfg, seed);
            let mut p = m.initial();
            for t in 0..100 {
                assert_eq!(p.len(), 6);
                for i in 0..6 {
                    assert!(p[i].in_unit_square());
                    for j in 0..i {
                        let d = p[i].dist(p[j]);
                        assert!(d >= 0.1, "seed {seed} t {t}: targets {j} and {i} {d} apart");
                        if i == j + 1 {
                            assert!(d <= 0.3, "seed {seed} t {t}: partners {j} and {i} {d} apart");
                        }
                    }
                }
                p = m.advance(t, &p);
            }
        }
    }

    #[test]
    fn an_orbit_of_k_targets_spaces_them_evenly() {
        let cfg = TaskConfig::paper_with_targets(3, 4);
        let spec = TargetMotionSpec::Orbit { centre: Point::new(0.5, 0.5), radius: 0.3, period_steps: 40 };
        let p = spec.build(&cfg, 0).initial();
        assert_eq!(p.len(), 4);
        for j in 0..4 {
            assert!((p[j].dist(p[(j + 1) % 4]) - 0.3 * std::f64::consts::SQRT_2).abs() < 1e-9);
        }
    }
}

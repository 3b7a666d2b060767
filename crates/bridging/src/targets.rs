//! `U_T`, the moving-target update function: how the targets move.
//!
//! The paper's targets follow "a seeded random number generator" that keeps them between 0.5
//! and 0.7 apart; that is [`TargetMotionSpec::RandomWalk`]. The motion is pluggable: scripted
//! waypoint lists, a static set and an orbit are built in, and anything implementing
//! [`TargetMotion`] (two targets) or [`TargetMotionK`] (any number) can be handed to
//! [`crate::Env::with_motion`] / [`crate::env::EnvK::with_motion`]. Targets never react to the
//! agents, so a scenario's whole target trajectory is fixed by its seed; that is what lets
//! every policy face the very same scenarios and what the oracle bound relies on.
//!
//! **K targets.** Every model is written once, for K targets ([`TargetMotionK`]);
//! [`TargetMotionSpec::build`] wraps it for the two-target callers (the controller, the SITL).
//! The separation rules hold per pair: no two targets come closer than `target_min_sep`, and
//! target `k >= 1` stays within `target_max_sep` of its *partner*, target `k - 1` (a chain:
//! with K = 2 the one pair T1-T2, exactly the paper's rule). Targets move one after the
//! other, T1 first, each against the others' latest positions, as T2 moved against T1's new
//! position in the paper's two-target walk; so K = 2 draws exactly the numbers it drew before.

use crate::action::Action;
use crate::config::{ConfigError, TaskConfig};
use crate::geometry::Point;
use crate::rng::TaskRng;
use serde::{Deserialize, Serialize};

/// A motion model of the two targets T1 and T2, stepped once per decision. `Sync` so that
/// environments can be read from several threads at once (batched training observes them so).
pub trait TargetMotion: Send + Sync {
    /// Positions at `t = 0`.
    fn initial(&mut self) -> [Point; 2];
    /// Positions at `t + 1`, given those at `t`.
    fn advance(&mut self, t: usize, current: [Point; 2]) -> [Point; 2];
}

/// A motion model of K targets, stepped once per decision (`Sync` as [`TargetMotion`]).
pub trait TargetMotionK: Send + Sync {
    /// Positions at `t = 0` (K of them).
    fn initial(&mut self) -> Vec<Point>;
    /// Positions at `t + 1`, given those at `t`.
    fn advance(&mut self, t: usize, current: &[Point]) -> Vec<Point>;
}

/// The built-in motion models, as written in configs and mission files (`kind: ...`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TargetMotionSpec {
    /// The paper's `U_T`: each decision T1, then T2 (then T3, ...) takes one uniformly
    /// chosen move of one step (the agents' 8 non-hold moves) among those that keep it inside
    /// the map and keep the separation rules (see the module docs); a target with no such
    /// move holds. Initial positions: T1 and T2 uniform over the map, redrawn together until
    /// their separation is in range; then each further target uniform, redrawn until its
    /// rules with the targets before it hold.
    RandomWalk,
    /// Targets that stay put: at `positions` (one per target), or drawn as for the random
    /// walk.
    Static {
        #[serde(default)]
        positions: Option<Vec<Point>>,
    },
    /// Each target flies its waypoint list at one step per decision, in a straight line to
    /// the next waypoint; at the end it holds, or starts over when `repeat`. `t1` and `t2`
    /// are T1's and T2's lists, `more` those of T3, T4, ... (absent with two targets).
    Scripted {
        t1: Vec<Point>,
        t2: Vec<Point>,
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        more: Vec<Vec<Point>>,
        #[serde(default)]
        repeat: bool,
    },
    /// The targets evenly spaced on a circle (T1 and T2 diametrically opposite), turning one
    /// revolution per `period_steps` decisions.
    Orbit { centre: Point, radius: f64, period_steps: usize },
}

impl TargetMotionSpec {
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |message: String| Err(ConfigError::Invalid { field: "target_motion", message });
        match self {
            TargetMotionSpec::RandomWalk => Ok(()),
            TargetMotionSpec::Static { positions } => match positions {
                Some(ps) if ps.iter().any(|p| !p.is_finite() || !p.in_unit_square()) => {
                    bad("static positions must lie inside the map [0,1]^2".into())
                }
                _ => Ok(()),
            },
            TargetMotionSpec::Scripted { t1, t2, more, .. } => {
                if t1.is_empty() || t2.is_empty() || more.iter().any(Vec::is_empty) {
                    return bad("scripted motion needs at least one waypoint for every target".into());
                }
                if t1.iter().chain(t2).chain(more.iter().flatten()).any(|p| !p.is_finite() || !p.in_unit_square()) {
                    return bad("scripted waypoints must lie inside the map [0,1]^2".into());
                }
                Ok(())
            }
            TargetMotionSpec::Orbit { centre, radius, period_steps } => {
                let ok = centre.is_finite()
                    && radius.is_finite()
                    && *radius > 0.0
                    && centre.x - radius >= 0.0
                    && centre.x + radius <= 1.0
                    && centre.y - radius >= 0.0
                    && centre.y + radius <= 1.0;
                if !ok {
                    return bad(format!(
                        "orbit of radius {radius} around ({}, {}) leaves the map; the circle must fit in [0,1]^2",
                        centre.x, centre.y
                    ));
                }
                if *period_steps == 0 {
                    return bad("orbit period_steps must be at least 1".into());
                }
                Ok(())
            }
        }
    }

    /// Whether the model describes `k` targets (static positions and scripted paths are
    /// given per target).
    pub fn validate_count(&self, k: usize) -> Result<(), ConfigError> {
        let given = match self {
            TargetMotionSpec::Static { positions: Some(ps) } => ps.len(),
            TargetMotionSpec::Scripted { more, .. } => 2 + more.len(),
            _ => return Ok(()),
        };
        if given == k {
            Ok(())
        } else {
            let what = if matches!(self, TargetMotionSpec::Static { .. }) {
                "static positions"
            } else {
                "scripted paths (t1, t2, then `more`)"
            };
            Err(ConfigError::Invalid { field: "target_motion", message: format!("{given} {what} given for {k} targets: one per target is needed") })
        }
    }

    /// The two-target motion model for one scenario, seeded by `seed` (`cfg.target_count`
    /// must be 2; any other count is treated as 2).
    pub fn build(&self, cfg: &TaskConfig, seed: u64) -> Box<dyn TargetMotion> {
        let two = TaskConfig { target_count: 2, ..cfg.clone() };
        Box::new(Pair(self.build_k(&two, seed)))
    }

    /// The motion model of `cfg.target_count` targets for one scenario, seeded by `seed`.
    pub fn build_k(&self, cfg: &TaskConfig, seed: u64) -> Box<dyn TargetMotionK> {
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

/// A K-target model seen as the two-target trait.
struct Pair(Box<dyn TargetMotionK>);

impl Pair {
    fn two(v: Vec<Point>) -> [Point; 2] {
        [v[0], v[1]]
    }
}

impl TargetMotion for Pair {
    fn initial(&mut self) -> [Point; 2] {
        Pair::two(self.0.initial())
    }
    fn advance(&mut self, t: usize, current: [Point; 2]) -> [Point; 2] {
        Pair::two(self.0.advance(t, &current))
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

impl TargetMotionK for RandomWalk {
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

impl TargetMotionK for Static {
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

impl TargetMotionK for Scripted {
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

impl TargetMotionK for Orbit {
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
        let p1 = m.advance(0, p0);
        assert!((p1[0].x - 0.25).abs() < 1e-12 && p1[1] == p0[1]);
        let p2 = m.advance(1, p1);
        let p3 = m.advance(2, p2);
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
            p = m.advance(t, p);
            assert!((p[0].dist(p[1]) - 0.6).abs() < 1e-9);
        }
    }

    #[test]
    fn k_targets_keep_the_minimum_separation_per_pair_and_partners_within_the_maximum() {
        let cfg = TaskConfig { target_min_sep: 0.1, target_max_sep: 0.3, ..TaskConfig::paper_with_targets(3, 6) };
        for seed in 0..20 {
            let mut m = TargetMotionSpec::RandomWalk.build_k(&cfg, seed);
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
    fn the_two_target_walk_is_the_k_target_walk_at_k_two() {
        let cfg = TaskConfig::paper(3);
        let mut pair = TargetMotionSpec::RandomWalk.build(&cfg, 11);
        let mut many = TargetMotionSpec::RandomWalk.build_k(&cfg, 11);
        let (mut a, mut b) = (pair.initial(), many.initial());
        for t in 0..100 {
            assert_eq!(a.to_vec(), b);
            a = pair.advance(t, a);
            b = many.advance(t, &b);
        }
    }

    #[test]
    fn an_orbit_of_k_targets_spaces_them_evenly() {
        let cfg = TaskConfig::paper_with_targets(3, 4);
        let spec = TargetMotionSpec::Orbit { centre: Point::new(0.5, 0.5), radius: 0.3, period_steps: 40 };
        let p = spec.build_k(&cfg, 0).initial();
        assert_eq!(p.len(), 4);
        for j in 0..4 {
            assert!((p[j].dist(p[(j + 1) % 4]) - 0.3 * std::f64::consts::SQRT_2).abs() < 1e-9);
        }
    }

    #[test]
    fn static_positions_must_number_the_targets() {
        let spec = TargetMotionSpec::Static { positions: Some(vec![Point::new(0.1, 0.1), Point::new(0.9, 0.9)]) };
        assert!(spec.validate_count(2).is_ok());
        let e = spec.validate_count(3).unwrap_err().to_string();
        assert!(e.contains("2 static positions given for 3 targets"), "{e}");
    }
}

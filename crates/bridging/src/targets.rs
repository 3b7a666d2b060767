//! `U_T`, the moving-target update function: how T1 and T2 move.
//!
//! The paper's targets follow "a seeded random number generator" that keeps them between 0.5
//! and 0.7 apart; that is [`TargetMotionSpec::RandomWalk`]. The motion is pluggable: scripted
//! waypoint lists, a static pair and an orbit are built in, and anything implementing
//! [`TargetMotion`] can be handed to [`crate::Env::with_motion`]. Targets never react to the
//! agents, so a scenario's whole target trajectory is fixed by its seed; that is what lets
//! every policy face the very same scenarios and what the oracle bound relies on.

use crate::action::Action;
use crate::config::{ConfigError, TaskConfig};
use crate::geometry::Point;
use crate::rng::TaskRng;
use serde::{Deserialize, Serialize};

/// A target motion model, stepped once per decision.
pub trait TargetMotion: Send {
    /// Positions at `t = 0`.
    fn initial(&mut self) -> [Point; 2];
    /// Positions at `t + 1`, given those at `t`.
    fn advance(&mut self, t: usize, current: [Point; 2]) -> [Point; 2];
}

/// The built-in motion models, as written in configs and mission files (`kind: ...`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TargetMotionSpec {
    /// The paper's `U_T`: each decision T1 then T2 takes one uniformly chosen move of one
    /// step (the agents' 8 non-hold moves) among those that keep it inside the map and keep
    /// the pair's separation within `[target_min_sep, target_max_sep]`; a target with no such
    /// move holds. Initial positions: uniform over the map, redrawn until the separation is
    /// inside the same range.
    RandomWalk,
    /// Targets that stay put: at `positions`, or drawn as for the random walk.
    Static {
        #[serde(default)]
        positions: Option<[Point; 2]>,
    },
    /// Each target flies its waypoint list at one step per decision, in a straight line to
    /// the next waypoint; at the end it holds, or starts over when `repeat`.
    Scripted {
        t1: Vec<Point>,
        t2: Vec<Point>,
        #[serde(default)]
        repeat: bool,
    },
    /// T1 and T2 diametrically opposite on a circle, turning one revolution per
    /// `period_steps` decisions (separation `2 * radius`, constant).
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
            TargetMotionSpec::Scripted { t1, t2, .. } => {
                if t1.is_empty() || t2.is_empty() {
                    return bad("scripted motion needs at least one waypoint for each of t1 and t2".into());
                }
                if t1.iter().chain(t2).any(|p| !p.is_finite() || !p.in_unit_square()) {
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

    /// The motion model for one scenario, seeded by `seed`.
    pub fn build(&self, cfg: &TaskConfig, seed: u64) -> Box<dyn TargetMotion> {
        match self {
            TargetMotionSpec::RandomWalk => Box::new(RandomWalk::new(cfg, seed)),
            TargetMotionSpec::Static { positions } => {
                let at = positions.unwrap_or_else(|| RandomWalk::new(cfg, seed).draw_initial());
                Box::new(Static(at))
            }
            TargetMotionSpec::Scripted { t1, t2, repeat } => Box::new(Scripted {
                paths: [t1.clone(), t2.clone()],
                next: [0, 0],
                repeat: *repeat,
                step: cfg.step,
            }),
            TargetMotionSpec::Orbit { centre, radius, period_steps } => {
                Box::new(Orbit { centre: *centre, radius: *radius, period: *period_steps })
            }
        }
    }
}

/// The paper's seeded random walk under the separation constraint.
#[derive(Debug, Clone)]
pub struct RandomWalk {
    rng: TaskRng,
    moves: Vec<Point>,
    min_sep: f64,
    max_sep: f64,
}

impl RandomWalk {
    pub fn new(cfg: &TaskConfig, seed: u64) -> Self {
        RandomWalk {
            rng: TaskRng::new(seed),
            moves: Action::all().filter(|a| !a.is_hold()).map(|a| cfg.displacement(a)).collect(),
            min_sep: cfg.target_min_sep,
            max_sep: cfg.target_max_sep,
        }
    }

    fn separation_ok(&self, a: Point, b: Point) -> bool {
        let d = a.dist(b);
        d >= self.min_sep && d <= self.max_sep
    }

    fn draw_initial(&mut self) -> [Point; 2] {
        // Rejection sampling; the acceptance rate for the paper's range is about 1 in 4, and a
        // hard cap keeps an (unvalidated) impossible range from looping forever.
        let mut best = [Point::new(0.25, 0.5), Point::new(0.75, 0.5)];
        for _ in 0..100_000 {
            let a = Point::new(self.rng.unit(), self.rng.unit());
            let b = Point::new(self.rng.unit(), self.rng.unit());
            if self.separation_ok(a, b) {
                return [a, b];
            }
            best = [a, b];
        }
        best
    }

    fn move_one(&mut self, me: Point, other: Point) -> Point {
        let mut legal = [Point::default(); 8];
        let mut n = 0;
        for &d in &self.moves {
            let p = me + d;
            if p.in_unit_square() && self.separation_ok(p, other) {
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
    fn initial(&mut self) -> [Point; 2] {
        self.draw_initial()
    }

    fn advance(&mut self, _t: usize, [t1, t2]: [Point; 2]) -> [Point; 2] {
        let t1 = self.move_one(t1, t2);
        let t2 = self.move_one(t2, t1);
        [t1, t2]
    }
}

struct Static([Point; 2]);

impl TargetMotion for Static {
    fn initial(&mut self) -> [Point; 2] {
        self.0
    }
    fn advance(&mut self, _t: usize, current: [Point; 2]) -> [Point; 2] {
        current
    }
}

struct Scripted {
    paths: [Vec<Point>; 2],
    next: [usize; 2],
    repeat: bool,
    step: f64,
}

impl TargetMotion for Scripted {
    fn initial(&mut self) -> [Point; 2] {
        self.next = [1, 1];
        [self.paths[0][0], self.paths[1][0]]
    }

    fn advance(&mut self, _t: usize, current: [Point; 2]) -> [Point; 2] {
        let mut out = current;
        for k in 0..2 {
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
}

impl Orbit {
    fn at(&self, t: usize) -> [Point; 2] {
        let a = std::f64::consts::TAU * (t % self.period) as f64 / self.period as f64;
        let off = Point::new(a.cos(), a.sin()) * self.radius;
        [self.centre + off, self.centre - off]
    }
}

impl TargetMotion for Orbit {
    fn initial(&mut self) -> [Point; 2] {
        self.at(0)
    }
    fn advance(&mut self, t: usize, _current: [Point; 2]) -> [Point; 2] {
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
}

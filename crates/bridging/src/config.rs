//! The task's parameters, validated once.
//!
//! [`TaskConfig::paper`] is the paper's experimental setup; every field can be varied and
//! [`TaskConfig::validate`] says what is wrong with a combination before any episode runs.
//! What lives here: the task as written in configs and mission files, the choice of target
//! motion included ([`TargetMotionSpec`], checked with the rest). What does not: the motion
//! models themselves, which [`TargetMotionSpec::build`] makes in [`crate::targets`]. Read by
//! every part of the crate, by the mission loader, the controller and the Python bindings.

use crate::action::Action;
use crate::geometry::Point;
use serde::{Deserialize, Serialize};

/// How a diagonal action moves an agent (the paper does not say).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum DiagonalMode {
    /// `step` along each moving axis: a diagonal move covers `step * sqrt(2)` (default; the
    /// paper encodes the two axes independently).
    #[default]
    PerAxis,
    /// Every non-hold move covers exactly `step`.
    Normalized,
}

/// Everything that defines one bridging task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TaskConfig {
    /// Agents' start positions ("base stations"); their count is N.
    pub agent_starts: Vec<Point>,
    /// Communication range of every node (paper: 0.25).
    pub comm_range: f64,
    /// Move length of agents and targets per decision (paper: 0.05).
    pub step: f64,
    /// Decisions per episode (paper: 100).
    pub episode_steps: usize,
    /// How many targets K must be joined (paper: 2, T1 and T2). Written `target_count` in
    /// configs; absent means 2.
    #[serde(default = "two_targets", skip_serializing_if = "is_two")]
    pub target_count: usize,
    /// Targets are kept between these two distances apart (paper: 0.5 and 0.7). With K > 2
    /// targets, no two targets come closer than `target_min_sep` and each target stays
    /// within `target_max_sep` of its partner, the target before it (see [`crate::targets`]).
    pub target_min_sep: f64,
    pub target_max_sep: f64,
    pub diagonal: DiagonalMode,
    /// The bonus awarded on every step with a T1-T2 path (paper: 100); with K targets, on
    /// every step at which all targets are connected (see [`crate::reward`]).
    pub path_bonus: f64,
    /// `U_T`, how the targets move.
    pub target_motion: TargetMotionSpec,
}

/// A configuration that cannot define a task, with what would be accepted.
/// (Display and Error are written by hand to keep this crate's dependencies to the random
/// generator and serde.)
#[derive(Debug, Clone, PartialEq)]
pub enum ConfigError {
    Invalid { field: &'static str, message: String },
}

impl std::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ConfigError::Invalid { field, message } => write!(f, "{field}: {message}"),
        }
    }
}

impl std::error::Error for ConfigError {}

/// Most targets a task may have.
pub const MAX_TARGETS: usize = 256;

fn two_targets() -> usize {
    2
}

// K = 2 is left out of the serialized form, so that the paper's configs (and every manifest
// or report that embeds one) read exactly as before K existed.
fn is_two(k: &usize) -> bool {
    *k == 2
}

fn invalid(field: &'static str, message: impl Into<String>) -> ConfigError {
    ConfigError::Invalid { field, message: message.into() }
}

impl TaskConfig {
    /// The paper's setup for `n` agents: N=3 starts at (0.1,0.42), (0.1,0.52), (0.1,0.62).
    pub fn paper(n: usize) -> TaskConfig {
        TaskConfig {
            agent_starts: default_starts(n),
            target_count: 2,
            comm_range: 0.25,
            step: 0.05,
            episode_steps: 100,
            target_min_sep: 0.5,
            target_max_sep: 0.7,
            diagonal: DiagonalMode::PerAxis,
            path_bonus: 100.0,
            target_motion: TargetMotionSpec::RandomWalk,
        }
    }

    pub fn n_agents(&self) -> usize {
        self.agent_starts.len()
    }

    /// The paper's setup for `n` agents and `k` targets.
    pub fn paper_with_targets(n: usize, k: usize) -> TaskConfig {
        TaskConfig { target_count: k, ..TaskConfig::paper(n) }
    }

    /// Checks every field; a config that passes can run episodes without further checks.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.agent_starts.is_empty() {
            return Err(invalid("agents", "at least one agent is needed"));
        }
        if self.agent_starts.len() > 4096 {
            return Err(invalid("agents", format!("{} agents: at most 4096 are supported", self.agent_starts.len())));
        }
        for p in &self.agent_starts {
            if !p.is_finite() || !p.in_unit_square() {
                return Err(invalid("agent_starts", format!("({}, {}) is outside the map [0,1]^2", p.x, p.y)));
            }
        }
        if !(2..=MAX_TARGETS).contains(&self.target_count) {
            return Err(invalid("target_count", format!("{} targets: expected 2..={MAX_TARGETS}", self.target_count)));
        }
        if !(self.comm_range.is_finite() && self.comm_range > 0.0 && self.comm_range <= 1.5) {
            return Err(invalid("comm_range", format!("{} is not in (0, 1.5]", self.comm_range)));
        }
        if !(self.step.is_finite() && self.step > 0.0 && self.step <= 0.5) {
            return Err(invalid("step", format!("{} is not in (0, 0.5]", self.step)));
        }
        if self.episode_steps == 0 || self.episode_steps > 1_000_000 {
            return Err(invalid("episode_steps", format!("{} is not in 1..=1000000", self.episode_steps)));
        }
        let (lo, hi) = (self.target_min_sep, self.target_max_sep);
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= std::f64::consts::SQRT_2) {
            return Err(invalid(
                "target_separation",
                format!("[{lo}, {hi}] is not a range with 0 <= min <= max <= sqrt(2)"),
            ));
        }
        if !self.path_bonus.is_finite() {
            return Err(invalid("path_bonus", "must be a finite number"));
        }
        self.target_motion.validate()?;
        self.target_motion.validate_count(self.target_count)
    }

    /// The displacement of `action` for an agent (or a target moving on the same grid).
    pub fn displacement(&self, action: Action) -> Point {
        let (dx, dy) = action.signs();
        let mut d = Point::new(dx as f64 * self.step, dy as f64 * self.step);
        if self.diagonal == DiagonalMode::Normalized && dx != 0 && dy != 0 {
            d = d * std::f64::consts::FRAC_1_SQRT_2;
        }
        d
    }
}

/// The built-in motion models, as written in configs and mission files (`kind: ...`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum TargetMotionSpec {
    /// The paper's `U_T`: each decision T1, then T2 (then T3, ...) takes one uniformly
    /// chosen move of one step (the agents' 8 non-hold moves) among those that keep it inside
    /// the map and keep the separation rules (see [`crate::targets`]); a target with no such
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
}

/// Start positions for `n` agents: the paper's three for `n = 3`; otherwise the same column
/// x = 0.1, spaced 0.1 apart in y and centred on the paper's middle agent (y = 0.52), which
/// reproduces the paper's layout for n = 3 and stays inside the map up to n = 10. Past that
/// the column is compressed to fit in y in [0.02, 0.98].
pub fn default_starts(n: usize) -> Vec<Point> {
    if n == 0 {
        return Vec::new();
    }
    let mut spacing = 0.1;
    if (n - 1) as f64 * spacing > 0.96 {
        spacing = 0.96 / (n - 1) as f64;
    }
    let half = (n - 1) as f64 * spacing / 2.0;
    let lo = 0.02 + half;
    let centre = 0.52_f64.clamp(lo, (0.98 - half).max(lo));
    (0..n)
        .map(|i| Point::new(0.1, round6(centre - half + i as f64 * spacing)))
        .collect()
}

fn round6(v: f64) -> f64 {
    (v * 1e6).round() / 1e6
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn three_agents_start_where_the_paper_puts_them() {
        let s = default_starts(3);
        assert_eq!(s, vec![Point::new(0.1, 0.42), Point::new(0.1, 0.52), Point::new(0.1, 0.62)]);
    }

    #[test]
    fn starts_stay_inside_the_map_for_any_count() {
        for n in 1..300 {
            let s = default_starts(n);
            assert_eq!(s.len(), n);
            assert!(s.iter().all(|p| p.in_unit_square()), "n={n}");
        }
    }

    #[test]
    fn paper_config_is_valid_and_bad_range_is_refused() {
        assert!(TaskConfig::paper(3).validate().is_ok());
        let mut c = TaskConfig::paper(3);
        c.comm_range = -1.0;
        let e = c.validate().unwrap_err().to_string();
        assert!(e.contains("comm_range"), "{e}");
    }

    #[test]
    fn static_positions_must_number_the_targets() {
        let spec = TargetMotionSpec::Static { positions: Some(vec![Point::new(0.1, 0.1), Point::new(0.9, 0.9)]) };
        assert!(spec.validate_count(2).is_ok());
        let e = spec.validate_count(3).unwrap_err().to_string();
        assert!(e.contains("2 static positions given for 3 targets"), "{e}");
    }
}

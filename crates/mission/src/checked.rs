//! The checked mission: built once from [`crate::raw::RawMission`], trusted afterwards.

use crate::frame::{Geo, MapFrame};
use crate::link::Link;
use crate::locate::{Locations, Pos};
use crate::raw::RawMission;
use bridging::{Point, TargetMotionSpec, TaskConfig};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The policies built into swarmctl, by name.
pub const BUILTIN_POLICIES: [&str; 5] = ["heuristic", "heuristic-paper", "heuristic-paper-literal", "hold", "random"];

/// A mission that cannot be flown: where and why. Displays as `FILE:LINE:COLUMN: message`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{}:{}: {}{message}", file.display(), pos.line, pos.column, if path.is_empty() { String::new() } else { format!("{path}: ") })]
pub struct MissionError {
    pub file: PathBuf,
    pub pos: Pos,
    /// The YAML path of the offending value (`agents[1].sysid`), empty for syntax errors.
    pub path: String,
    pub message: String,
}

/// A vehicle's identity: its MAVLink network and system id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VehicleId {
    pub network: u16,
    pub sysid: u8,
}

impl std::fmt::Display for VehicleId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.network == 0 {
            write!(f, "sysid {}", self.sysid)
        } else {
            write!(f, "net {} sysid {}", self.network, self.sysid)
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Agent {
    pub id: VehicleId,
    pub link: Link,
    pub base: Point,
    pub altitude_m: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TargetNode {
    pub id: VehicleId,
    pub link: Link,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EndAction {
    Rtl,
    Land,
}

/// A policy reference: a built-in name or a bundle directory (resolved against the mission).
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PolicyRef {
    Builtin(String),
    Bundle(PathBuf),
}

impl std::fmt::Display for PolicyRef {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PolicyRef::Builtin(name) => write!(f, "{name}"),
            PolicyRef::Bundle(path) => write!(f, "{}", path.display()),
        }
    }
}

impl PolicyRef {
    /// Parses `s`; relative bundle paths are taken relative to `base_dir`.
    pub fn parse(s: &str, base_dir: &Path) -> Result<PolicyRef, String> {
        if BUILTIN_POLICIES.contains(&s) {
            return Ok(PolicyRef::Builtin(s.to_string()));
        }
        let p = if Path::new(s).is_absolute() { PathBuf::from(s) } else { base_dir.join(s) };
        if p.is_dir() {
            Ok(PolicyRef::Bundle(p))
        } else {
            Err(format!(
                "`{s}` is neither a built-in policy ({}) nor a policy bundle directory ({} does not exist)",
                BUILTIN_POLICIES.join(", "),
                p.display()
            ))
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct Geofence {
    pub min: Point,
    pub max: Point,
    pub min_altitude_m: f64,
    pub max_altitude_m: f64,
}

impl Geofence {
    pub fn contains(&self, p: Point) -> bool {
        p.x >= self.min.x && p.x <= self.max.x && p.y >= self.min.y && p.y <= self.max.y
    }

    /// The closest point inside the fence.
    pub fn clamp(&self, p: Point) -> Point {
        Point::new(p.x.clamp(self.min.x, self.max.x), p.y.clamp(self.min.y, self.max.y))
    }
}

/// A validated mission.
#[derive(Debug, Clone)]
pub struct Mission {
    pub name: String,
    /// The file it came from.
    pub source: PathBuf,
    pub frame: MapFrame,
    /// The task: agents' starts are their bases.
    pub task: TaskConfig,
    pub decision_period: Duration,
    pub agents: Vec<Agent>,
    pub targets: [TargetNode; 2],
    pub target_seed: u64,
    pub policy: PolicyRef,
    pub fallback: Option<PolicyRef>,
    pub geofence: Geofence,
    pub end_action: EndAction,
    pub gcs_sysid: u8,
    pub gcs_compid: u8,
    pub supervision: Supervision,
}

/// What the controller does when a vehicle stops doing what it was asked (mission
/// `supervision:`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Supervision {
    /// Take back an agent that a failsafe sent home during a link outage, if it is still
    /// airborne when heard again.
    pub resume_after_failsafe: bool,
    /// The swarm ends (every vehicle gets its end action) below this many agents.
    pub min_agents: usize,
    /// Preflight refuses (instead of warning) when a vehicle's GCS failsafe would not see
    /// this controller.
    pub refuse_unseen_gcs: bool,
}

impl Default for Supervision {
    fn default() -> Self {
        Supervision { resume_after_failsafe: false, min_agents: 1, refuse_unseen_gcs: false }
    }
}

impl Mission {
    /// Reads, parses and checks the mission file at `path`.
    pub fn load(path: impl AsRef<Path>) -> Result<Mission, MissionError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| MissionError {
            file: path.to_path_buf(),
            pos: Pos { line: 1, column: 1 },
            path: String::new(),
            message: format!("cannot read the mission file ({e}); expected a readable YAML mission such as missions/paper-3-agents.yaml"),
        })?;
        Mission::parse(&text, path)
    }

    /// Parses and checks mission `text`, reporting errors against `file`.
    pub fn parse(text: &str, file: &Path) -> Result<Mission, MissionError> {
        let raw: RawMission = serde_yaml::from_str(text).map_err(|e| {
            let pos = e.location().map(|l| Pos { line: l.line(), column: l.column() }).unwrap_or(Pos { line: 1, column: 1 });
            let mut message = e.to_string();
            if let Some(i) = message.rfind(" at line ") {
                message.truncate(i);
            }
            MissionError { file: file.to_path_buf(), pos, path: String::new(), message }
        })?;
        let locations = Locations::of(text);
        Mission::from_raw(raw, file).map_err(|(path, message)| MissionError {
            file: file.to_path_buf(),
            pos: locations.find(&path),
            path,
            message,
        })
    }

    /// The checks. Errors are `(yaml path, message)`.
    pub fn from_raw(raw: RawMission, file: &Path) -> Result<Mission, (String, String)> {
        let fail = |path: &str, msg: String| Err((path.to_string(), msg));
        let base_dir = file.parent().unwrap_or(Path::new("."));

        let o = raw.map.origin;
        if !(o.lat.is_finite() && (-90.0..=90.0).contains(&o.lat)) {
            return fail("map.origin.lat", format!("latitude {} is not in -90..=90 degrees", o.lat));
        }
        if !(o.lon.is_finite() && (-180.0..=180.0).contains(&o.lon)) {
            return fail("map.origin.lon", format!("longitude {} is not in -180..=180 degrees", o.lon));
        }
        if !(o.alt.is_finite() && (-500.0..=9000.0).contains(&o.alt)) {
            return fail("map.origin.alt", format!("altitude {} m is not in -500..=9000 m AMSL", o.alt));
        }
        for (i, s) in raw.map.size_m.iter().enumerate() {
            if !(s.is_finite() && *s >= 1.0 && *s <= 100_000.0) {
                return fail(&format!("map.size_m[{i}]"), format!("map size {s} m is not in 1..=100000 m"));
            }
        }

        let t = &raw.task;
        if !(t.decision_period_s.is_finite() && t.decision_period_s > 0.0 && t.decision_period_s <= 3600.0) {
            return fail("task.decision_period_s", format!("{} s is not in (0, 3600] seconds", t.decision_period_s));
        }

        let g = &raw.geofence;
        let fence_ok = g.min.is_finite()
            && g.max.is_finite()
            && g.min.in_unit_square()
            && g.max.in_unit_square()
            && g.min.x < g.max.x
            && g.min.y < g.max.y;
        if !fence_ok {
            return fail("geofence", "geofence min and max must be points of [0,1]^2 with min < max on both axes".into());
        }
        if !(g.min_altitude_m.is_finite() && g.min_altitude_m >= 0.0) {
            return fail("geofence.min_altitude_m", format!("{} m: expected a non-negative altitude", g.min_altitude_m));
        }
        if !(g.max_altitude_m.is_finite() && g.max_altitude_m > g.min_altitude_m && g.max_altitude_m <= 10_000.0) {
            return fail(
                "geofence.max_altitude_m",
                format!("{} m: expected more than min_altitude_m ({} m) and at most 10000 m", g.max_altitude_m, g.min_altitude_m),
            );
        }
        if !(g.layer_separation_m.is_finite() && g.layer_separation_m >= 0.0) {
            return fail("geofence.layer_separation_m", format!("{}: expected metres >= 0", g.layer_separation_m));
        }
        let geofence = Geofence { min: g.min, max: g.max, min_altitude_m: g.min_altitude_m, max_altitude_m: g.max_altitude_m };

        if raw.agents.is_empty() {
            return fail("agents", "no agents: a mission needs at least one agent".into());
        }
        let mut seen: HashMap<VehicleId, String> = HashMap::new();
        let mut vehicle_id = |path: String, sysid: u32, network: u32| -> Result<VehicleId, (String, String)> {
            if !(1..=254).contains(&sysid) {
                return Err((format!("{path}.sysid"), format!("sysid {sysid} is not in 1..=254 (0 is broadcast, 255 the GCS)")));
            }
            if network > u16::MAX as u32 {
                return Err((format!("{path}.network"), format!("network {network} is not in 0..=65535")));
            }
            let id = VehicleId { network: network as u16, sysid: sysid as u8 };
            if let Some(first) = seen.insert(id, path.clone()) {
                return Err((format!("{path}.sysid"), format!("duplicate {id}: {first} already uses it; every vehicle needs its own sysid in a network")));
            }
            Ok(id)
        };
        let mut agents = Vec::with_capacity(raw.agents.len());
        for (i, a) in raw.agents.iter().enumerate() {
            let path = format!("agents[{i}]");
            let id = vehicle_id(path.clone(), a.sysid, a.network)?;
            let link = Link::parse(&a.link).map_err(|e| (format!("{path}.link"), e.to_string()))?;
            if !a.base.is_finite() || !geofence.contains(a.base) {
                return Err((
                    format!("{path}.base"),
                    format!(
                        "base ({}, {}) is outside the geofence [{}, {}] x [{}, {}]",
                        a.base.x, a.base.y, geofence.min.x, geofence.max.x, geofence.min.y, geofence.max.y
                    ),
                ));
            }
            if !(a.altitude_m.is_finite() && a.altitude_m >= geofence.min_altitude_m && a.altitude_m <= geofence.max_altitude_m) {
                return Err((
                    format!("{path}.altitude_m"),
                    format!("altitude {} m is outside the geofence's {}..={} m", a.altitude_m, geofence.min_altitude_m, geofence.max_altitude_m),
                ));
            }
            agents.push(Agent { id, link, base: a.base, altitude_m: a.altitude_m });
        }
        if g.layer_separation_m > 0.0 {
            for i in 0..agents.len() {
                for j in 0..i {
                    if (agents[i].altitude_m - agents[j].altitude_m).abs() < g.layer_separation_m {
                        return Err((
                            format!("agents[{i}].altitude_m"),
                            format!(
                                "altitude {} m is within {} m of agents[{j}] ({} m); flight layers must be separated by geofence.layer_separation_m",
                                agents[i].altitude_m, g.layer_separation_m, agents[j].altitude_m
                            ),
                        ));
                    }
                }
            }
        }

        if raw.targets.nodes.len() != 2 {
            return fail("targets.nodes", format!("{} targets given: exactly two (T1, T2) are needed", raw.targets.nodes.len()));
        }
        let mut targets = Vec::with_capacity(2);
        for (i, tn) in raw.targets.nodes.iter().enumerate() {
            let path = format!("targets.nodes[{i}]");
            let id = vehicle_id(path.clone(), tn.sysid, tn.network)?;
            let link = Link::parse(&tn.link).map_err(|e| (format!("{path}.link"), e.to_string()))?;
            targets.push(TargetNode { id, link });
        }
        let targets: [TargetNode; 2] = targets.try_into().expect("two targets");
        raw.targets.motion.validate().map_err(|e| ("targets.motion".to_string(), e.to_string()))?;

        let mut task = TaskConfig::paper(agents.len());
        task.agent_starts = agents.iter().map(|a| a.base).collect();
        task.comm_range = t.comm_range;
        task.step = t.step;
        task.episode_steps = t.episode_steps;
        task.target_min_sep = t.target_separation[0];
        task.target_max_sep = t.target_separation[1];
        task.diagonal = t.diagonal;
        task.target_motion = raw.targets.motion.clone();
        if let Err(bridging::ConfigError::Invalid { field, message }) = task.validate() {
            let path = match field {
                "comm_range" => "task.comm_range",
                "step" => "task.step",
                "episode_steps" => "task.episode_steps",
                "target_separation" => "task.target_separation",
                "target_motion" => "targets.motion",
                _ => "agents",
            };
            return fail(path, message);
        }

        let policy = PolicyRef::parse(&raw.policy, base_dir).map_err(|m| ("policy".to_string(), m))?;
        let fallback = match &raw.fallback {
            None => None,
            Some(f) => Some(PolicyRef::parse(f, base_dir).map_err(|m| ("fallback".to_string(), m))?),
        };
        let end_action = match raw.end_action.to_ascii_lowercase().as_str() {
            "rtl" => EndAction::Rtl,
            "land" => EndAction::Land,
            other => return fail("end_action", format!("`{other}` is not an end action; expected rtl or land")),
        };
        if !(1..=255).contains(&raw.gcs.sysid) {
            return fail("gcs.sysid", format!("{} is not in 1..=255", raw.gcs.sysid));
        }
        if raw.gcs.compid > 255 {
            return fail("gcs.compid", format!("{} is not in 0..=255", raw.gcs.compid));
        }
        let sv = &raw.supervision;
        let resume_after_failsafe = match sv.on_failsafe.to_ascii_lowercase().as_str() {
            "release" => false,
            "resume" => true,
            other => return fail("supervision.on_failsafe", format!("`{other}` is not accepted; expected release or resume")),
        };
        if sv.min_agents < 1 || sv.min_agents > agents.len() {
            return fail(
                "supervision.min_agents",
                format!("{} is not in 1..={} (the mission's agent count)", sv.min_agents, agents.len()),
            );
        }
        let refuse_unseen_gcs = match sv.gcs_failsafe_check.to_ascii_lowercase().as_str() {
            "warn" => false,
            "refuse" => true,
            other => return fail("supervision.gcs_failsafe_check", format!("`{other}` is not accepted; expected warn or refuse")),
        };
        let supervision = Supervision { resume_after_failsafe, min_agents: sv.min_agents, refuse_unseen_gcs };
        let name = raw.name.clone().unwrap_or_else(|| {
            file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "mission".into())
        });
        if name.is_empty() || name.contains(['/', '\\']) {
            return fail("name", "expected a non-empty name without path separators".into());
        }
        let origin = Geo { lat: o.lat, lon: o.lon, alt: o.alt };
        Ok(Mission {
            name,
            source: file.to_path_buf(),
            frame: MapFrame::new(origin, raw.map.size_m),
            task,
            decision_period: Duration::from_secs_f64(t.decision_period_s),
            agents,
            targets,
            target_seed: raw.targets.seed,
            policy,
            fallback,
            geofence,
            end_action,
            gcs_sysid: raw.gcs.sysid as u8,
            gcs_compid: raw.gcs.compid as u8,
            supervision,
        })
    }

    /// Where the simulated targets start and how they move, for the SITL.
    pub fn target_motion(&self) -> &TargetMotionSpec {
        &self.task.target_motion
    }

    /// WGS84 position of agent `i`'s base at ground level (its home).
    pub fn home_of(&self, i: usize) -> Geo {
        self.frame.map_to_geo(self.agents[i].base, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../missions").join(name)
    }

    #[test]
    fn shipped_missions_are_valid() {
        for m in ["paper-3-agents.yaml", "paper-5-agents.yaml", "field-deployment.yaml"] {
            let mission = Mission::load(shipped(m)).unwrap_or_else(|e| panic!("{e}"));
            assert!(mission.task.validate().is_ok());
        }
        let m = Mission::load(shipped("paper-3-agents.yaml")).unwrap();
        assert_eq!(m.task.agent_starts, bridging::TaskConfig::paper(3).agent_starts);
        assert_eq!(m.agents[2].id, VehicleId { network: 0, sysid: 3 });
    }
}

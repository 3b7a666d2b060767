//! The checked mission: built once from [`crate::raw::RawMission`], trusted afterwards.
//!
//! Here are the types the rest of the program flies by ([`Mission`], [`Agent`], [`Bands`],
//! [`Geofence`], ...), the loading of a mission file with its bounds on hostile input
//! ([`Mission::load`], [`Mission::parse`]) and the errors a user reads ([`MissionError`]:
//! FILE:LINE:COLUMN, YAML path, message). The checks themselves, one per section of the
//! file, live in its submodule `checks`; [`Mission::from_raw`] runs them in order.

mod checks;

use checks::*;
pub use checks::FieldError;
use crate::frame::{Geo, MapFrame};
use crate::link::Link;
use crate::locate::{Locations, Pos};
use crate::raw::RawMission;
use bridging::{Point, TargetMotionSpec, TaskConfig};
use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::Duration;

pub use crate::locate::MAX_NESTING_DEPTH;

/// Largest mission file read, in bytes (1 MiB; the shipped missions are about 3 KB, and a
/// 4096-agent swarm written one agent a line fits in a quarter of it).
pub const MAX_MISSION_BYTES: usize = 1 << 20;

/// Longest mission `name`, in bytes of UTF-8 (the name becomes part of run directory names).
pub const MAX_NAME_BYTES: usize = 64;

/// Most agents a mission may have (the task model's own limit).
pub const MAX_AGENTS: usize = 4096;

/// Accepted `task.decision_period_s`, seconds. Below 0.1 s a vehicle has not even reported
/// its position (10 Hz telemetry) before the next decision, and the SITL's target clock
/// counts in microseconds.
pub const DECISION_PERIOD_RANGE_S: (f64, f64) = (0.1, 3600.0);

/// Smallest normalized length accepted for `task.comm_range`, `task.step`, an orbit's radius,
/// the geofence's sides and the width of `task.target_separation`: a thousandth of the map.
/// Smaller values are not meaningful distances (`5e-324` passed before) and make the
/// decision loop and the simulated targets degenerate.
pub const MIN_MAP_FRACTION: f64 = 1e-3;

/// Largest accepted `geofence.layer_separation_m`, metres (the highest accepted fence).
pub const MAX_LAYER_SEPARATION_M: f64 = 10_000.0;

/// Most targets a mission may have (the task model's own limit).
pub const MAX_TARGETS: usize = bridging::config::MAX_TARGETS;

/// Accepted `bands.min_horizontal_separation_m`, metres.
pub const HORIZONTAL_SEPARATION_RANGE_M: (f64, f64) = (0.1, 10_000.0);

/// Error messages echo parts of the file (unknown keys, names); longer ones are cut.
const MAX_MESSAGE_CHARS: usize = 1000;

/// The policies built into swarmctl, by name.
pub const BUILTIN_POLICIES: [&str; 6] = ["heuristic", "heuristic-paper", "heuristic-paper-literal", "heuristic-tree", "hold", "random"];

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

impl MissionError {
    /// An error whose message is made safe to print: control characters (which a file can
    /// smuggle into an echoed key or name) are escaped, and a very long message is cut in the
    /// middle, keeping its end (where serde lists what is accepted).
    pub fn new(file: &Path, pos: Pos, path: String, message: String) -> MissionError {
        MissionError { file: file.to_path_buf(), pos, path, message: printable(&message) }
    }
}

fn printable(s: &str) -> String {
    let escaped: String = s.chars().map(|c| if c.is_control() { c.escape_default().collect() } else { c.to_string() }).collect();
    let n = escaped.chars().count();
    if n <= MAX_MESSAGE_CHARS {
        return escaped;
    }
    let head: String = escaped.chars().take(MAX_MESSAGE_CHARS / 2).collect();
    let tail: String = escaped.chars().skip(n - MAX_MESSAGE_CHARS / 2 + 10).collect();
    format!("{head} [...] {tail}")
}

/// A number as a message shows it: tiny and huge values in exponent form (`5e-324`, not
/// 324 digits).
pub(crate) struct N(pub(crate) f64);

impl std::fmt::Display for N {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = self.0;
        if v != 0.0 && v.is_finite() && (v.abs() < 1e-4 || v.abs() >= 1e9) {
            write!(f, "{v:e}")
        } else {
            write!(f, "{v}")
        }
    }
}

fn too_large() -> String {
    format!("the mission file is larger than {MAX_MISSION_BYTES} bytes (1 MiB), the most a mission file may be")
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
    /// Flight altitude: its own layer's, or its band's.
    pub altitude_m: f64,
    /// Its band (an index into [`Mission::bands`]), when the mission has bands.
    pub band: Option<usize>,
    /// The autopilot the mission pins it to (`autopilot:`); `None`: whichever it runs.
    pub autopilot: Option<Autopilot>,
}

/// An autopilot a mission may pin an agent to (`autopilot: px4`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Autopilot {
    /// ArduPilot (ArduCopter): HEARTBEAT.autopilot MAV_AUTOPILOT_ARDUPILOTMEGA (3).
    ArduPilot,
    /// PX4: HEARTBEAT.autopilot MAV_AUTOPILOT_PX4 (12).
    Px4,
}

impl Autopilot {
    /// The names `autopilot:` accepts.
    pub const ACCEPTED: &'static str = "ardupilot or px4";

    /// `ardupilot` (or `arducopter`) or `px4`, any case.
    pub fn parse(s: &str) -> Option<Autopilot> {
        match s.trim().to_ascii_lowercase().as_str() {
            "ardupilot" | "arducopter" => Some(Autopilot::ArduPilot),
            "px4" => Some(Autopilot::Px4),
            _ => None,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Autopilot::ArduPilot => "ardupilot",
            Autopilot::Px4 => "px4",
        }
    }
}

impl std::fmt::Display for Autopilot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Altitude bands: layers shared by agents that keep a horizontal distance (mission `bands:`).
#[derive(Debug, Clone, PartialEq)]
pub struct Bands {
    pub altitudes_m: Vec<f64>,
    /// Agents of one band are kept at least this far apart horizontally, metres.
    pub min_horizontal_separation_m: f64,
    /// At most this many agents fit in one band inside the geofence at that separation
    /// (Oler's bound, see [`band_capacity`]).
    pub capacity: usize,
}

/// How an entry of `agents:` expanded: agents `first..first + count` of [`Mission::agents`].
#[derive(Debug, Clone, PartialEq)]
pub struct AgentGroup {
    /// `agents[i]`.
    pub path: String,
    pub first: usize,
    pub count: usize,
    /// Made by a `grid:` generator (else one agent written out).
    pub generated: bool,
}

/// The most points at least `sep` apart in a `w` x `h` rectangle (metres): Oler's inequality
/// for a convex region of area A and perimeter P,
/// `N <= 2 A / (sqrt(3) sep^2) + P / (2 sep) + 1` (N. Oler, "An inequality in the geometry
/// of numbers", Acta Math. 105, 1961). A band holding more agents than this cannot keep them
/// apart, wherever they go.
pub fn band_capacity(w: f64, h: f64, sep: f64) -> usize {
    let n = 2.0 * w * h / (3f64.sqrt() * sep * sep) + (w + h) / sep + 1.0;
    if n >= MAX_AGENTS as f64 {
        MAX_AGENTS
    } else {
        n.floor() as usize
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct TargetNode {
    pub id: VehicleId,
    pub link: Link,
    /// `last_known`: where the ground radio stands at launch (a point of the map), as the
    /// operator briefed it. The onboard agents believe it until they hear the radio; the
    /// ground station, which has the radio's own link, does not use it.
    pub last_known: Option<Point>,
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
    /// How `agents:` was written: one group per entry.
    pub agent_groups: Vec<AgentGroup>,
    /// T1, T2, ... (2..=[`MAX_TARGETS`]).
    pub targets: Vec<TargetNode>,
    pub bands: Option<Bands>,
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
    /// Reads, parses and checks the mission file at `path`. Reads at most
    /// [`MAX_MISSION_BYTES`] (plus one, to tell a larger file), whatever the file is.
    pub fn load(path: impl AsRef<Path>) -> Result<Mission, MissionError> {
        let path = path.as_ref();
        let at_start = |message: String| MissionError::new(path, Pos { line: 1, column: 1 }, String::new(), message);
        let cannot_read = |e: std::io::Error| {
            at_start(format!(
                "cannot read the mission file ({e}); expected a readable YAML mission such as missions/paper-3-agents.yaml"
            ))
        };
        let mut bytes = Vec::new();
        std::fs::File::open(path)
            .and_then(|f| f.take(MAX_MISSION_BYTES as u64 + 1).read_to_end(&mut bytes))
            .map_err(cannot_read)?;
        if bytes.len() > MAX_MISSION_BYTES {
            return Err(at_start(too_large()));
        }
        let text = String::from_utf8(bytes).map_err(|e| {
            let good = &e.as_bytes()[..e.utf8_error().valid_up_to()];
            let bad = e.as_bytes()[good.len()];
            // The valid prefix is UTF-8: count its lines and the characters of the last one.
            let prefix = std::str::from_utf8(good).unwrap_or_default();
            let line = prefix.matches('\n').count() + 1;
            let column = prefix.rsplit('\n').next().unwrap_or("").chars().count() + 1;
            MissionError::new(
                path,
                Pos { line, column },
                String::new(),
                format!("byte 0x{bad:02x} is not UTF-8 text; a mission file is UTF-8 encoded YAML"),
            )
        })?;
        Mission::parse(&text, path)
    }

    /// Parses and checks mission `text`, reporting errors against `file`.
    ///
    /// Hostile input is bounded: more than [`MAX_MISSION_BYTES`] is refused unread, and the
    /// YAML is scanned once event by event before serde reads it, refusing any node nested
    /// deeper than [`MAX_NESTING_DEPTH`] as soon as it starts, so the time taken is linear
    /// in the size of the text.
    pub fn parse(text: &str, file: &Path) -> Result<Mission, MissionError> {
        if text.len() > MAX_MISSION_BYTES {
            return Err(MissionError::new(file, Pos { line: 1, column: 1 }, String::new(), too_large()));
        }
        let locations = Locations::scan(text).map_err(|e| MissionError::new(file, e.pos, e.path, e.message))?;
        let raw: RawMission = serde_yaml::from_str(text).map_err(|e| {
            let pos = e.location().map(|l| Pos { line: l.line(), column: l.column() }).unwrap_or(Pos { line: 1, column: 1 });
            let mut message = e.to_string();
            if let Some(i) = message.rfind(" at line ") {
                message.truncate(i);
            }
            MissionError::new(file, pos, String::new(), message)
        })?;
        Mission::from_raw(raw, file).map_err(|e| MissionError::new(file, locations.find(&e.path), e.path, e.message))
    }

    /// The checks, one a section of the file in order; an error is the first refused
    /// value, as its YAML path and message.
    pub fn from_raw(raw: RawMission, file: &Path) -> Result<Mission, FieldError> {
        let name = check_name(raw.name.as_deref(), file)?;
        let frame = check_map(&raw.map)?;
        let decision_period = check_task(&raw.task, frame.size_m)?;
        let geofence = check_geofence(&raw.geofence)?;
        let layer_separation_m = raw.geofence.layer_separation_m;
        let total = count_agents(&raw.agents)?;
        let bands = match &raw.bands {
            None => None,
            Some(b) => Some(check_bands(b, &geofence, layer_separation_m, frame.size_m, total)?),
        };
        let mut ids = VehicleIds::default();
        let air = Airspace { geofence: &geofence, bands: bands.as_ref(), layer_separation_m, size_m: frame.size_m };
        let (agents, agent_groups) = check_agents(&raw.agents, total, &air, &mut ids)?;
        let (targets, motion) = check_targets(&raw.targets, frame.size_m, &mut ids)?;
        let task = check_task_model(&raw.task, &agents, targets.len(), motion)?;
        let base_dir = file.parent().unwrap_or(Path::new("."));
        let (policy, fallback) = check_policies(&raw.policy, raw.fallback.as_deref(), base_dir)?;
        let end_action = check_end_action(&raw.end_action)?;
        let (gcs_sysid, gcs_compid) = check_gcs(&raw.gcs)?;
        let supervision = check_supervision(&raw.supervision, agents.len())?;
        Ok(Mission {
            name,
            source: file.to_path_buf(),
            frame,
            task,
            decision_period,
            agents,
            agent_groups,
            targets,
            bands,
            target_seed: raw.targets.seed,
            policy,
            fallback,
            geofence,
            end_action,
            gcs_sysid,
            gcs_compid,
            supervision,
        })
    }

    /// Where the simulated targets start and how they move, for the SITL.
    pub fn target_motion(&self) -> &TargetMotionSpec {
        &self.task.target_motion
    }

    /// What `mission check` shows: how the agents were declared and what they expanded to,
    /// the networks, the bands and the targets, one line each.
    pub fn summary(&self) -> Vec<String> {
        let mut lines = Vec::new();
        for g in &self.agent_groups {
            let a = &self.agents[g.first..g.first + g.count];
            if g.generated {
                let (lo, hi) = a.iter().fold((a[0].base, a[0].base), |(lo, hi), x| {
                    (Point::new(lo.x.min(x.base.x), lo.y.min(x.base.y)), Point::new(hi.x.max(x.base.x), hi.y.max(x.base.y)))
                });
                lines.push(format!(
                    "{}: grid of {} agents, {} to {}, bases ({:.5}, {:.5}) to ({:.5}, {:.5})",
                    g.path,
                    g.count,
                    a[0].id,
                    a[a.len() - 1].id,
                    lo.x,
                    lo.y,
                    hi.x,
                    hi.y
                ));
            } else {
                lines.push(format!("{}: agent {} at ({}, {}), {} m", g.path, a[0].id, N(a[0].base.x), N(a[0].base.y), N(a[0].altitude_m)));
            }
        }
        let mut networks: Vec<u16> = self.agents.iter().map(|a| a.id.network).chain(self.targets.iter().map(|t| t.id.network)).collect();
        networks.sort_unstable();
        networks.dedup();
        lines.push(format!("{} agents, {} targets, {} MAVLink network(s)", self.agents.len(), self.targets.len(), networks.len()));
        if let Some(b) = &self.bands {
            let mut per = vec![0usize; b.altitudes_m.len()];
            for a in &self.agents {
                per[a.band.expect("agents of a banded mission have a band")] += 1;
            }
            let each: Vec<String> = b.altitudes_m.iter().zip(&per).map(|(alt, n)| format!("{} m: {n}", N(*alt))).collect();
            let room = if b.capacity < MAX_AGENTS { format!("; room for at most {} agents a band", b.capacity) } else { String::new() };
            lines.push(format!("bands ({} m apart horizontally{room}): {}", N(b.min_horizontal_separation_m), each.join(", ")));
        }
        lines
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
        assert!(m.agents.iter().all(|a| a.autopilot.is_none()));
        let px4 = Mission::load(shipped("paper-3-agents-px4.yaml")).unwrap_or_else(|e| panic!("{e}"));
        assert!(px4.agents.iter().all(|a| a.autopilot == Some(Autopilot::Px4)));
        let mixed = Mission::load(shipped("paper-3-agents-mixed.yaml")).unwrap_or_else(|e| panic!("{e}"));
        let aps: Vec<_> = mixed.agents.iter().map(|a| a.autopilot).collect();
        assert_eq!(aps, [Some(Autopilot::ArduPilot), Some(Autopilot::Px4), Some(Autopilot::ArduPilot)]);
    }

    #[test]
    fn an_unknown_autopilot_is_refused_at_its_line_naming_the_accepted_ones() {
        let good = include_str!("../../../missions/paper-3-agents.yaml");
        let text = good.replacen("altitude_m: 25}", "altitude_m: 25, autopilot: inav}", 1);
        let e = Mission::parse(&text, Path::new("m.yaml")).unwrap_err().to_string();
        let line = text.lines().position(|l| l.contains("inav")).unwrap() + 1;
        assert!(e.starts_with(&format!("m.yaml:{line}:")), "{e}");
        assert!(e.contains("agents[1].autopilot") && e.contains("`inav` is not an autopilot; expected ardupilot or px4"), "{e}");
        // Any case is fine.
        let text = good.replacen("altitude_m: 25}", "altitude_m: 25, autopilot: PX4}", 1);
        assert_eq!(Mission::parse(&text, Path::new("m.yaml")).unwrap().agents[1].autopilot, Some(Autopilot::Px4));
    }

    #[test]
    fn a_targets_last_known_position_is_a_point_of_the_map() {
        let good = include_str!("../../../missions/paper-3-agents.yaml");
        let text = good.replacen("{sysid: 102, link: sim}", "{sysid: 102, link: sim, last_known: [0.8, 0.45]}", 1);
        let m = Mission::parse(&text, Path::new("m.yaml")).unwrap();
        assert_eq!(m.targets.iter().map(|t| t.last_known).collect::<Vec<_>>(), [None, Some(Point::new(0.8, 0.45))]);
        let text = good.replacen("{sysid: 102, link: sim}", "{sysid: 102, link: sim, last_known: [1.3, 0.45]}", 1);
        let e = Mission::parse(&text, Path::new("m.yaml")).unwrap_err().to_string();
        assert!(e.contains("targets.nodes[1].last_known") && e.contains("(1.3, 0.45) is not a point of the map: expected [x, y] in [0, 1]^2"), "{e}");
    }
}

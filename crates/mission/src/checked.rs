//! The checked mission: built once from [`crate::raw::RawMission`], trusted afterwards.

use crate::frame::{Geo, MapFrame};
use crate::link::Link;
use crate::locate::{Locations, Pos};
use crate::raw::{RawAgentEntry, RawGrid, RawMission};
use bridging::{Point, TargetMotionSpec, TaskConfig};
use std::collections::HashMap;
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
struct N(f64);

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

/// `s` quoted for an error message, cut to 80 characters.
fn quoted(s: &str) -> String {
    let cut: String = s.chars().take(80).collect();
    if cut.len() < s.len() {
        format!("`{cut}`... ({} bytes)", s.len())
    } else {
        format!("`{cut}`")
    }
}

/// Why `name` cannot name a mission, if it cannot.
fn name_problem(name: &str) -> Option<String> {
    if name.is_empty() {
        return Some("the name is empty".into());
    }
    if name.len() > MAX_NAME_BYTES {
        return Some(format!("the name is {} bytes long", name.len()));
    }
    if let Some(c) = name.chars().find(|c| c.is_control()) {
        return Some(format!("the name contains the control character {}", c.escape_default()));
    }
    if name.contains(['/', '\\']) {
        return Some("the name contains a path separator".into());
    }
    if name == "." || name == ".." || name.trim() != name {
        return Some("the name is `.`, `..` or starts or ends with white space".into());
    }
    None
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
/// for a convex region of area A and perimeter P, `N <= 2 A / (sqrt(3) sep^2) + P / (2 sep)
/// + 1` (N. Oler, "An inequality in the geometry of numbers", Acta Math. 105, 1961). A band
/// holding more agents than this cannot keep them apart, wherever they go.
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
        Mission::from_raw(raw, file).map_err(|(path, message)| MissionError::new(file, locations.find(&path), path, message))
    }

    /// The checks. Errors are `(yaml path, message)`.
    pub fn from_raw(raw: RawMission, file: &Path) -> Result<Mission, (String, String)> {
        let fail = |path: &str, msg: String| Err((path.to_string(), msg));
        let base_dir = file.parent().unwrap_or(Path::new("."));

        let name = match &raw.name {
            Some(n) => n.clone(),
            None => file.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_else(|| "mission".into()),
        };
        if let Some(problem) = name_problem(&name) {
            let whose = if raw.name.is_some() { "" } else { " (taken from the file name, as `name` is not set)" };
            return fail(
                "name",
                format!(
                    "{}{whose}: {problem}; expected 1 to {MAX_NAME_BYTES} bytes without control characters or path separators (`/`, `\\`), not `.` or `..`",
                    quoted(&name)
                ),
            );
        }

        let o = raw.map.origin;
        if !(o.lat.is_finite() && (-90.0..=90.0).contains(&o.lat)) {
            return fail("map.origin.lat", format!("latitude {} is not in -90..=90 degrees", N(o.lat)));
        }
        if !(o.lon.is_finite() && (-180.0..=180.0).contains(&o.lon)) {
            return fail("map.origin.lon", format!("longitude {} is not in -180..=180 degrees", N(o.lon)));
        }
        if !(o.alt.is_finite() && (-500.0..=9000.0).contains(&o.alt)) {
            return fail("map.origin.alt", format!("altitude {} m is not in -500..=9000 m AMSL", N(o.alt)));
        }
        for (i, s) in raw.map.size_m.iter().enumerate() {
            if !(s.is_finite() && *s >= 1.0 && *s <= 100_000.0) {
                return fail(&format!("map.size_m[{i}]"), format!("map size {} m is not in 1..=100000 m", N(*s)));
            }
        }
        let [east, north] = raw.map.size_m;
        // A normalized length on this map, in metres east and north, for messages.
        let metres = |v: f64| format!("{:.3} m east, {:.3} m north on this {east} m x {north} m map", v * east, v * north);

        let t = &raw.task;
        let (lo, hi) = DECISION_PERIOD_RANGE_S;
        if !(t.decision_period_s.is_finite() && t.decision_period_s >= lo && t.decision_period_s <= hi) {
            return fail("task.decision_period_s", format!("{} s is not in {lo}..={hi} seconds", N(t.decision_period_s)));
        }
        // The upper bounds are the task model's, checked (with its message) below.
        for (path, v, max) in [("task.comm_range", t.comm_range, 1.5), ("task.step", t.step, 0.5)] {
            if v.is_finite() && v < MIN_MAP_FRACTION {
                return fail(
                    path,
                    format!(
                        "{} is too small: expected {MIN_MAP_FRACTION}..={max} in normalized map units (at least {})",
                        N(v),
                        metres(MIN_MAP_FRACTION)
                    ),
                );
            }
        }
        let [sep_lo, sep_hi] = t.target_separation;
        if sep_lo.is_finite() && sep_hi.is_finite() && sep_lo <= sep_hi && sep_hi - sep_lo < MIN_MAP_FRACTION {
            return fail(
                "task.target_separation",
                format!(
                    "[{}, {}] is narrower than {MIN_MAP_FRACTION}: simulated targets could neither be placed nor move; expected [min, max] with 0 <= min, min + {MIN_MAP_FRACTION} <= max <= sqrt(2)",
                    N(sep_lo),
                    N(sep_hi)
                ),
            );
        }

        let g = &raw.geofence;
        let (gmin, gmax): (Point, Point) = (g.min.into(), g.max.into());
        for (path, p) in [("geofence.min", gmin), ("geofence.max", gmax)] {
            if !(p.is_finite() && p.in_unit_square()) {
                return fail(path, format!("({}, {}) is not a point of the map [0,1]^2", N(p.x), N(p.y)));
            }
        }
        if gmax.x - gmin.x < MIN_MAP_FRACTION || gmax.y - gmin.y < MIN_MAP_FRACTION {
            return fail(
                "geofence.max",
                format!(
                    "max ({}, {}) must be at least {MIN_MAP_FRACTION} above min ({}, {}) on both axes",
                    N(gmax.x),
                    N(gmax.y),
                    N(gmin.x),
                    N(gmin.y)
                ),
            );
        }
        if !(g.min_altitude_m.is_finite() && g.min_altitude_m >= 0.0) {
            return fail("geofence.min_altitude_m", format!("{} m: expected a non-negative altitude", N(g.min_altitude_m)));
        }
        if !(g.max_altitude_m.is_finite() && g.max_altitude_m > g.min_altitude_m && g.max_altitude_m <= 10_000.0) {
            return fail(
                "geofence.max_altitude_m",
                format!("{} m: expected more than min_altitude_m ({} m) and at most 10000 m", N(g.max_altitude_m), N(g.min_altitude_m)),
            );
        }
        if !(g.layer_separation_m.is_finite() && g.layer_separation_m >= 0.0 && g.layer_separation_m <= MAX_LAYER_SEPARATION_M) {
            return fail(
                "geofence.layer_separation_m",
                format!("{}: expected metres in 0..={MAX_LAYER_SEPARATION_M} (0 disables the check)", N(g.layer_separation_m)),
            );
        }
        let geofence = Geofence { min: gmin, max: gmax, min_altitude_m: g.min_altitude_m, max_altitude_m: g.max_altitude_m };

        let total = raw.agents.iter().fold(0usize, |n, e| n.saturating_add(match e {
            RawAgentEntry::One(_) => 1,
            RawAgentEntry::Grid(g) => g.count,
        }));
        if total == 0 {
            return fail("agents", "no agents: a mission needs at least one agent".into());
        }
        if total > MAX_AGENTS {
            return fail("agents", format!("{total} agents: at most {MAX_AGENTS} are supported"));
        }
        let (east_m, north_m) = (east, north);
        let bands = match &raw.bands {
            None => None,
            Some(b) => {
                if b.altitudes_m.is_empty() {
                    return fail("bands.altitudes_m", "no bands: expected at least one altitude in metres".into());
                }
                let (lo, hi) = HORIZONTAL_SEPARATION_RANGE_M;
                let sep = b.min_horizontal_separation_m;
                if !(sep.is_finite() && (lo..=hi).contains(&sep)) {
                    return fail("bands.min_horizontal_separation_m", format!("{} m is not in {lo}..={hi} m", N(sep)));
                }
                for (i, &alt) in b.altitudes_m.iter().enumerate() {
                    if !(alt.is_finite() && alt >= geofence.min_altitude_m && alt <= geofence.max_altitude_m) {
                        return fail(
                            &format!("bands.altitudes_m[{i}]"),
                            format!("altitude {} m is outside the geofence's {}..={} m", N(alt), N(geofence.min_altitude_m), N(geofence.max_altitude_m)),
                        );
                    }
                    for (j, &other) in b.altitudes_m[..i].iter().enumerate() {
                        if g.layer_separation_m > 0.0 && (alt - other).abs() < g.layer_separation_m {
                            return fail(
                                &format!("bands.altitudes_m[{i}]"),
                                format!(
                                    "band at {} m is within {} m of band {j} ({} m); bands must be separated by geofence.layer_separation_m",
                                    N(alt),
                                    N(g.layer_separation_m),
                                    N(other)
                                ),
                            );
                        }
                    }
                }
                let (w, h) = ((geofence.max.x - geofence.min.x) * east_m, (geofence.max.y - geofence.min.y) * north_m);
                let capacity = band_capacity(w, h, sep);
                if total > capacity.saturating_mul(b.altitudes_m.len()) {
                    return fail(
                        "bands",
                        format!(
                            "{total} agents cannot fit: {} band(s) hold at most {capacity} agents each {} m apart inside the {:.0} m x {:.0} m geofence; add bands or lower min_horizontal_separation_m",
                            b.altitudes_m.len(),
                            N(sep),
                            w,
                            h
                        ),
                    );
                }
                Some(Bands { altitudes_m: b.altitudes_m.clone(), min_horizontal_separation_m: sep, capacity })
            }
        };
        let mut seen: HashMap<VehicleId, String> = HashMap::new();
        // `at` is the path errors point at, `who` names the vehicle in messages.
        let mut vehicle_id = |at: String, who: String, sysid: u32, network: u32| -> Result<VehicleId, (String, String)> {
            if !(1..=254).contains(&sysid) {
                return Err((format!("{at}.sysid"), format!("sysid {sysid} is not in 1..=254 (0 is broadcast, 255 the GCS)")));
            }
            if network > u16::MAX as u32 {
                return Err((format!("{at}.network"), format!("network {network} is not in 0..=65535")));
            }
            let id = VehicleId { network: network as u16, sysid: sysid as u8 };
            if let Some(first) = seen.insert(id, who.clone()) {
                let whose = if who == at { String::new() } else { format!("{who}: ") };
                return Err((format!("{at}.sysid"), format!("{whose}duplicate {id}: {first} already uses it; every vehicle needs its own sysid in a network")));
            }
            Ok(id)
        };
        let outside = |base: Point| {
            format!(
                "base ({}, {}) is outside the geofence [{}, {}] x [{}, {}]",
                N(base.x),
                N(base.y),
                N(geofence.min.x),
                N(geofence.max.x),
                N(geofence.min.y),
                N(geofence.max.y)
            )
        };
        let mut agents = Vec::with_capacity(total);
        let mut agent_groups = Vec::with_capacity(raw.agents.len());
        // Explicit band choices, checked once every agent is known.
        let mut chosen_band: Vec<Option<usize>> = Vec::with_capacity(total);
        for (i, entry) in raw.agents.iter().enumerate() {
            let path = format!("agents[{i}]");
            let first = agents.len();
            match entry {
                RawAgentEntry::One(a) => {
                    let id = vehicle_id(path.clone(), path.clone(), a.sysid, a.network)?;
                    let link = Link::parse(&a.link).map_err(|e| (format!("{path}.link"), e.to_string()))?;
                    let base: Point = a.base.into();
                    if !base.is_finite() || !geofence.contains(base) {
                        return Err((format!("{path}.base"), outside(base)));
                    }
                    let altitude_m = match (&bands, a.altitude_m) {
                        (None, None) => return fail(&path, "missing field `altitude_m`: an agent needs its flight altitude in metres (or the mission's `bands`)".into()),
                        (Some(_), Some(_)) => {
                            return fail(
                                &format!("{path}.altitude_m"),
                                "with `bands` an agent flies at its band's altitude: remove altitude_m (or give `band: N`)".into(),
                            )
                        }
                        (Some(_), None) => f64::NAN, // set by the band assignment below
                        (None, Some(alt)) => {
                            if !(alt.is_finite() && alt >= geofence.min_altitude_m && alt <= geofence.max_altitude_m) {
                                return Err((
                                    format!("{path}.altitude_m"),
                                    format!("altitude {} m is outside the geofence's {}..={} m", N(alt), N(geofence.min_altitude_m), N(geofence.max_altitude_m)),
                                ));
                            }
                            alt
                        }
                    };
                    match (&bands, a.band) {
                        (None, Some(_)) => return fail(&format!("{path}.band"), "`band` needs the mission's `bands`; without them give altitude_m".into()),
                        (Some(b), Some(k)) if k >= b.altitudes_m.len() => {
                            return fail(&format!("{path}.band"), format!("band {k} does not exist: expected 0..={}", b.altitudes_m.len() - 1))
                        }
                        _ => {}
                    }
                    chosen_band.push(a.band);
                    agents.push(Agent { id, link, base, altitude_m, band: None });
                }
                RawAgentEntry::Grid(grid) => {
                    if bands.is_none() {
                        return fail(
                            &format!("{path}.grid"),
                            "a grid of agents flies in the mission's altitude bands: add `bands: {altitudes_m: [..], min_horizontal_separation_m: ..}`".into(),
                        );
                    }
                    for (j, (id, base)) in expand_grid(grid, &format!("{path}.grid"))?.into_iter().enumerate() {
                        let who = format!("{path}.grid agent {j}");
                        let id = vehicle_id(format!("{path}.grid.first_sysid"), who.clone(), id.sysid as u32, id.network as u32)?;
                        if !base.is_finite() || !geofence.contains(base) {
                            return Err((format!("{path}.grid"), format!("{who} (column {}, row {}): {}; expected first_base + spacing x (columns - 1, rows - 1) inside it", j % grid.columns, j / grid.columns, outside(base))));
                        }
                        chosen_band.push(None);
                        agents.push(Agent { id, link: Link::parse(&grid.link).map_err(|e| (format!("{path}.grid.link"), e.to_string()))?, base, altitude_m: f64::NAN, band: None });
                    }
                }
            }
            agent_groups.push(AgentGroup { path, first, count: agents.len() - first, generated: matches!(entry, RawAgentEntry::Grid(_)) });
        }
        let group_path = |a: usize| {
            let g = agent_groups.iter().find(|g| (g.first..g.first + g.count).contains(&a)).expect("every agent is in a group");
            if g.generated {
                (format!("{}.grid", g.path), format!("{}.grid agent {}", g.path, a - g.first))
            } else {
                (g.path.clone(), g.path.clone())
            }
        };
        match &bands {
            Some(b) => assign_bands(&mut agents, &chosen_band, b, [east_m, north_m]).map_err(|(a, other, band)| {
                let (at, who) = group_path(a);
                let message = match other {
                    Some(o) => format!(
                        "{who}: its base is within {} m of {} in band {band} ({} m); agents of a band keep bands.min_horizontal_separation_m apart",
                        N(b.min_horizontal_separation_m),
                        group_path(o).1,
                        N(b.altitudes_m[band])
                    ),
                    None => format!(
                        "{who}: no band can take it: its base is within {} m of an agent in each of the {} bands; add bands, space the bases further apart or lower bands.min_horizontal_separation_m",
                        N(b.min_horizontal_separation_m),
                        b.altitudes_m.len()
                    ),
                };
                (at, message)
            })?,
            None if g.layer_separation_m > 0.0 => {
                for i in 0..agents.len() {
                    for j in 0..i {
                        if (agents[i].altitude_m - agents[j].altitude_m).abs() < g.layer_separation_m {
                            return Err((
                                format!("agents[{i}].altitude_m"),
                                format!(
                                    "altitude {} m is within {} m of agents[{j}] ({} m); flight layers must be separated by geofence.layer_separation_m",
                                    N(agents[i].altitude_m),
                                    N(g.layer_separation_m),
                                    N(agents[j].altitude_m)
                                ),
                            ));
                        }
                    }
                }
            }
            None => {}
        }

        let k = raw.targets.nodes.len();
        if !(2..=MAX_TARGETS).contains(&k) {
            return fail("targets.nodes", format!("{k} targets given: expected 2..={MAX_TARGETS} (T1, T2, ...)"));
        }
        let mut targets = Vec::with_capacity(k);
        for (i, tn) in raw.targets.nodes.iter().enumerate() {
            let path = format!("targets.nodes[{i}]");
            let id = vehicle_id(path.clone(), path.clone(), tn.sysid, tn.network)?;
            let link = Link::parse(&tn.link).map_err(|e| (format!("{path}.link"), e.to_string()))?;
            targets.push(TargetNode { id, link });
        }
        let motion: TargetMotionSpec = raw.targets.motion.clone().into();
        motion.validate().map_err(|e| ("targets.motion".to_string(), e.to_string()))?;
        if let TargetMotionSpec::Orbit { radius, .. } = motion {
            if radius < MIN_MAP_FRACTION {
                return fail(
                    "targets.motion.radius",
                    format!("orbit radius {} is too small: expected at least {MIN_MAP_FRACTION} ({})", N(radius), metres(MIN_MAP_FRACTION)),
                );
            }
        }

        let mut task = TaskConfig::paper(agents.len());
        task.target_count = targets.len();
        task.agent_starts = agents.iter().map(|a| a.base).collect();
        task.comm_range = t.comm_range;
        task.step = t.step;
        task.episode_steps = t.episode_steps;
        task.target_min_sep = t.target_separation[0];
        task.target_max_sep = t.target_separation[1];
        task.diagonal = t.diagonal;
        task.target_motion = motion;
        if let Err(bridging::ConfigError::Invalid { field, message }) = task.validate() {
            let path = match field {
                "comm_range" => "task.comm_range",
                "step" => "task.step",
                "episode_steps" => "task.episode_steps",
                "target_separation" => "task.target_separation",
                "target_motion" => "targets.motion",
                "target_count" => "targets.nodes",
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
            _ => return fail("end_action", format!("{} is not an end action; expected rtl or land", quoted(&raw.end_action))),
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
            _ => return fail("supervision.on_failsafe", format!("{} is not accepted; expected release or resume", quoted(&sv.on_failsafe))),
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
            _ => return fail("supervision.gcs_failsafe_check", format!("{} is not accepted; expected warn or refuse", quoted(&sv.gcs_failsafe_check))),
        };
        let supervision = Supervision { resume_after_failsafe, min_agents: sv.min_agents, refuse_unseen_gcs };
        let origin = Geo { lat: o.lat, lon: o.lon, alt: o.alt };
        Ok(Mission {
            name,
            source: file.to_path_buf(),
            frame: MapFrame::new(origin, raw.map.size_m),
            task,
            decision_period: Duration::from_secs_f64(t.decision_period_s),
            agents,
            agent_groups,
            targets,
            bands,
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

/// The `(id, base)` of every agent of `grid` (errors at `path`'s fields).
fn expand_grid(grid: &RawGrid, path: &str) -> Result<Vec<(VehicleId, Point)>, (String, String)> {
    let fail = |field: &str, msg: String| Err((format!("{path}.{field}"), msg));
    if grid.count == 0 || grid.count > MAX_AGENTS {
        return fail("count", format!("{}: a grid makes 1..={MAX_AGENTS} agents", grid.count));
    }
    if grid.columns == 0 {
        return fail("columns", "0: expected at least one base a row".into());
    }
    let (b, d) = (grid.first_base, grid.spacing);
    if !(b.x.is_finite() && b.y.is_finite()) {
        return fail("first_base", format!("({}, {}) is not a point of the map", N(b.x), N(b.y)));
    }
    if !(d.x.is_finite() && d.y.is_finite() && d.x >= 0.0 && d.y >= 0.0 && d.x <= 1.0 && d.y <= 1.0) {
        return fail("spacing", format!("[{}, {}]: expected [dx, dy] with each in 0..=1 (normalized map units)", N(d.x), N(d.y)));
    }
    if !(1..=254).contains(&grid.first_sysid) {
        return fail("first_sysid", format!("{} is not in 1..=254", grid.first_sysid));
    }
    let room = 255 - grid.first_sysid;
    let per = grid.per_network.unwrap_or(room);
    if per == 0 || per > room {
        return fail("per_network", format!("{per}: expected 1..={room} (system ids {}..=254 in each network)", grid.first_sysid));
    }
    let last_network = grid.first_network as u64 + (grid.count as u64 - 1) / per as u64;
    if last_network > u16::MAX as u64 {
        return fail("first_network", format!("the grid would need networks up to {last_network}: expected at most 65535"));
    }
    Ok((0..grid.count)
        .map(|j| {
            let id = VehicleId { network: (grid.first_network as u64 + (j as u64) / per as u64) as u16, sysid: (grid.first_sysid + (j as u32) % per) as u8 };
            let base = Point::new(b.x + (j % grid.columns) as f64 * d.x, b.y + (j / grid.columns) as f64 * d.y);
            (id, base)
        })
        .collect())
}

/// Puts every agent in a band: its chosen one, or the first where its base is at least the
/// separation from every agent already there. Err `(agent, Some(other), band)` when a chosen
/// band is too close to `other`, `(agent, None, 0)` when no band can take it. Linear in the
/// agents (a hash grid of cells of the separation per band).
fn assign_bands(agents: &mut [Agent], chosen: &[Option<usize>], bands: &Bands, size_m: [f64; 2]) -> Result<(), (usize, Option<usize>, usize)> {
    let sep = bands.min_horizontal_separation_m;
    let metres = |p: Point| (p.x * size_m[0], p.y * size_m[1]);
    let cell = |(x, y): (f64, f64)| ((x / sep).floor() as i64, (y / sep).floor() as i64);
    let mut occupied: Vec<HashMap<(i64, i64), Vec<usize>>> = vec![HashMap::new(); bands.altitudes_m.len()];
    let too_close = |occupied: &HashMap<(i64, i64), Vec<usize>>, agents: &[Agent], at: (f64, f64)| -> Option<usize> {
        let (cx, cy) = cell(at);
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &o in occupied.get(&(cx + dx, cy + dy)).map(Vec::as_slice).unwrap_or(&[]) {
                    let (ox, oy) = metres(agents[o].base);
                    if (ox - at.0).hypot(oy - at.1) < sep {
                        return Some(o);
                    }
                }
            }
        }
        None
    };
    for a in 0..agents.len() {
        let at = metres(agents[a].base);
        let band = match chosen[a] {
            Some(k) => {
                if let Some(o) = too_close(&occupied[k], agents, at) {
                    return Err((a, Some(o), k));
                }
                k
            }
            None => (0..bands.altitudes_m.len()).find(|&k| too_close(&occupied[k], agents, at).is_none()).ok_or((a, None, 0))?,
        };
        occupied[band].entry(cell(at)).or_default().push(a);
        agents[a].band = Some(band);
        agents[a].altitude_m = bands.altitudes_m[band];
    }
    Ok(())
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

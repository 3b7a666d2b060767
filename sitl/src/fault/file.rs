//! The fault file: its format and its checks. [`FaultConfig`] is the YAML section
//! (`faults:`) and what the command-line flags build; [`FaultConfig::load`] and
//! [`FaultConfig::parse`] read a fault file as `swarmctl mission check` reads a mission:
//! bounded against hostile input, unknown fields, values out of range and bad vehicle
//! references refused with `FILE:LINE:COLUMN: path.to.field: what is wrong; what is
//! accepted` ([`FaultFileError`]). The checks run one section of the file at a time, each
//! giving the first refused value as a [`FieldError`]. What the faults do during a run
//! (link shaping, scheduled events) is not here but beside it in `shaping` and `schedule`.

use crate::mode::CopterMode;
use crate::vehicle::{BatteryLevel, Failure};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};
use swarm_mission::locate::{Locations, Pos};
use swarm_mission::{FieldError, VehicleId};

/// What a vehicle reference accepts, for error messages.
const VEHICLE_FORMS: &str = "expected a system id 1..=254 (network 0) or \"NETWORK:SYSID\" such as \"1:3\"";

/// A vehicle named in a fault: `3` (network 0, sysid 3) or `"1:3"` (network 1, sysid 3).
/// System ids are 1..=254 (0 is broadcast, 255 the GCS).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(into = "String")]
pub struct VehicleRef(pub VehicleId);

fn sysid_ok(s: u64) -> Option<u8> {
    (1..=254).contains(&s).then_some(s as u8)
}

/// Reads a vehicle reference from an integer or a string.
struct RefVisitor;

impl serde::de::Visitor<'_> for RefVisitor {
    type Value = VehicleRef;
    fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        f.write_str(VEHICLE_FORMS)
    }
    fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<VehicleRef, E> {
        sysid_ok(v)
            .map(|sysid| VehicleRef(VehicleId { network: 0, sysid }))
            .ok_or_else(|| E::custom(format!("`{v}` is not a vehicle; {VEHICLE_FORMS}")))
    }
    fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<VehicleRef, E> {
        match u64::try_from(v) {
            Ok(u) => self.visit_u64(u),
            Err(_) => Err(E::custom(format!("`{v}` is not a vehicle; {VEHICLE_FORMS}"))),
        }
    }
    fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<VehicleRef, E> {
        Err(E::custom(format!("`{v}` is not a vehicle; {VEHICLE_FORMS}")))
    }
    fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<VehicleRef, E> {
        v.parse().map_err(E::custom)
    }
}

impl<'de> Deserialize<'de> for VehicleRef {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(RefVisitor)
    }
}

impl From<VehicleRef> for String {
    fn from(v: VehicleRef) -> String {
        format!("{}:{}", v.0.network, v.0.sysid)
    }
}

impl std::str::FromStr for VehicleRef {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("`{s}` is not a vehicle; {VEHICLE_FORMS}");
        let (net, sys) = match s.split_once(':') {
            Some((n, s)) => (n.trim().parse::<u16>().map_err(|_| bad())?, s),
            None => (0, s),
        };
        let sysid = sys.trim().parse::<u64>().ok().and_then(sysid_ok).ok_or_else(bad)?;
        Ok(VehicleRef(VehicleId { network: net, sysid }))
    }
}

/// Which vehicles a fault applies to: `all` (the default), one vehicle, or a list.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum Selector {
    #[default]
    All,
    Some(Vec<VehicleRef>),
}

impl Serialize for Selector {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Selector::All => s.serialize_str("all"),
            Selector::Some(v) => v.serialize(s),
        }
    }
}

impl<'de> Deserialize<'de> for Selector {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = Selector;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "`all`, a vehicle or a list of vehicles ({VEHICLE_FORMS})")
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Selector, E> {
                serde::de::Visitor::visit_u64(RefVisitor, v).map(|r| Selector::Some(vec![r]))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Selector, E> {
                serde::de::Visitor::visit_i64(RefVisitor, v).map(|r| Selector::Some(vec![r]))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<Selector, E> {
                if v == "all" {
                    return Ok(Selector::All);
                }
                v.parse::<VehicleRef>()
                    .map(|r| Selector::Some(vec![r]))
                    .map_err(|e| E::custom(format!("{e}, or `all`")))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(self, mut seq: A) -> Result<Selector, A::Error> {
                let mut v = Vec::new();
                while let Some(r) = seq.next_element::<VehicleRef>()? {
                    v.push(r);
                }
                if v.is_empty() {
                    return Err(serde::de::Error::custom("an empty list names no vehicle; expected `all`, a vehicle or a non-empty list of vehicles"));
                }
                Ok(Selector::Some(v))
            }
        }
        d.deserialize_any(V)
    }
}

impl Selector {
    pub fn matches(&self, id: VehicleId) -> bool {
        match self {
            Selector::All => true,
            Selector::Some(list) => list.iter().any(|r| r.0 == id),
        }
    }
}

/// A flight mode in a fault file: its ArduCopter name (`LOITER`, any case) or number; only
/// the modes the SITL flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(into = "String")]
pub struct ModeRef(pub CopterMode);

impl From<ModeRef> for String {
    fn from(m: ModeRef) -> String {
        m.0.name().to_string()
    }
}

fn simulated_modes() -> String {
    ["STABILIZE", "ALT_HOLD", "GUIDED", "LOITER", "RTL", "LAND", "POSHOLD", "BRAKE"].join(", ")
}

impl<'de> Deserialize<'de> for ModeRef {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl serde::de::Visitor<'_> for V {
            type Value = ModeRef;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "a flight mode: one of {} (or its ArduCopter number)", simulated_modes())
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<ModeRef, E> {
                self.visit_str(&v.to_string())
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<ModeRef, E> {
                self.visit_str(&v.to_string())
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<ModeRef, E> {
                match CopterMode::parse(v.trim()) {
                    Some(m) if m.is_simulated() => Ok(ModeRef(m)),
                    Some(m) => Err(E::custom(format!("`{v}` ({}) is not a mode the SITL flies; expected one of {}", m.name(), simulated_modes()))),
                    None => Err(E::custom(format!("`{v}` is not an ArduCopter mode; expected one of {} (or its number)", simulated_modes()))),
                }
            }
        }
        d.deserialize_any(V)
    }
}

/// Loss, latency and jitter on the links of some vehicles (both directions).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkFault {
    #[serde(default)]
    pub vehicles: Selector,
    #[serde(default)]
    pub loss_pct: f64,
    #[serde(default)]
    pub latency_ms: f64,
    /// Extra delay drawn uniformly from `[0, jitter_ms)` per frame (frames may reorder).
    #[serde(default)]
    pub jitter_ms: f64,
}

/// A link cut at `at_s` and restored at `restore_s` (never, if absent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkCut {
    #[serde(default)]
    pub vehicles: Selector,
    pub at_s: f64,
    #[serde(default)]
    pub restore_s: Option<f64>,
}

/// A vehicle that fails at `at_s`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VehicleFailure {
    pub vehicle: VehicleRef,
    pub at_s: f64,
    pub kind: Failure,
}

/// GPS lost at `at_s`, back at `restore_s` (never, if absent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpsLoss {
    #[serde(default)]
    pub vehicles: Selector,
    pub at_s: f64,
    #[serde(default)]
    pub restore_s: Option<f64>,
}

/// A pilot's RC mode switch at `at_s`: the vehicle changes to `mode` itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModeChange {
    pub vehicle: VehicleRef,
    pub at_s: f64,
    pub mode: ModeRef,
}

/// The battery drops to `level` (default `low`) at `at_s`: the battery failsafe.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatteryFault {
    pub vehicle: VehicleRef,
    pub at_s: f64,
    #[serde(default = "default_battery_level")]
    pub level: BatteryLevel,
}

fn default_battery_level() -> BatteryLevel {
    BatteryLevel::Low
}

/// The autopilot reboots at `at_s`, down (silent, links dropped, motors stopped) for
/// `down_s` seconds (default [`DEFAULT_REBOOT_DOWN_S`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Reboot {
    pub vehicle: VehicleRef,
    pub at_s: f64,
    #[serde(default = "default_down_s")]
    pub down_s: f64,
}

/// How long a rebooting autopilot is down by default, simulated seconds.
pub const DEFAULT_REBOOT_DOWN_S: f64 = 2.0;
/// The longest reboot a fault file may ask for.
pub const MAX_REBOOT_DOWN_S: f64 = 600.0;

fn default_down_s() -> f64 {
    DEFAULT_REBOOT_DOWN_S
}

/// The vehicle stops its telemetry streams at `at_s` (HEARTBEAT goes on), as when its
/// stream rates are lost; a new SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM restarts them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TelemetryStop {
    pub vehicle: VehicleRef,
    pub at_s: f64,
}

/// The `faults:` section.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FaultConfig {
    #[serde(default)]
    pub links: Vec<LinkFault>,
    #[serde(default)]
    pub cuts: Vec<LinkCut>,
    #[serde(default)]
    pub failures: Vec<VehicleFailure>,
    #[serde(default)]
    pub gps_loss: Vec<GpsLoss>,
    #[serde(default)]
    pub mode_changes: Vec<ModeChange>,
    #[serde(default)]
    pub battery: Vec<BatteryFault>,
    #[serde(default)]
    pub reboots: Vec<Reboot>,
    #[serde(default)]
    pub telemetry_stops: Vec<TelemetryStop>,
    /// Loss, latency and jitter on the mesh radio, per receiving vehicle (`swarmctl sim
    /// --onboard`: [`crate::mesh`]).
    #[serde(default)]
    pub mesh: Vec<LinkFault>,
    /// Mesh radio outages of the selected vehicles (they hear nothing meanwhile).
    #[serde(default)]
    pub mesh_cuts: Vec<LinkCut>,
}

/// A fault file that cannot be used: where and why. Displays as
/// `FILE:LINE:COLUMN: path.to.field: what is wrong; what is accepted`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}:{}:{}: {}{message}", file.display(), pos.line, pos.column, if path.is_empty() { String::new() } else { format!("{path}: ") })]
pub struct FaultFileError {
    pub file: PathBuf,
    pub pos: Pos,
    /// The YAML path of the offending value (`faults.cuts[0].restore_s`), empty for syntax
    /// errors.
    pub path: String,
    pub message: String,
}

#[derive(Debug, thiserror::Error)]
pub enum FaultError {
    /// From [`FaultConfig::from_yaml`]: the text, positioned (file name `faults`).
    #[error("{0}")]
    File(#[from] FaultFileError),
    /// From [`FaultConfig::validate`] on a config built in code.
    #[error("faults: {path}: {message}")]
    Invalid { path: String, message: String },
}

/// Whether `text` (already scanned: bounded depth) is a mapping with a top-level `faults` key.
fn has_faults_key(text: &str) -> bool {
    matches!(serde_yaml::from_str::<serde_yaml::Value>(text), Ok(serde_yaml::Value::Mapping(m)) if m.contains_key("faults"))
}

/// Splits serde_yaml's `path.to.field: message at line L column C` into path and message.
fn split_serde_message(e: &serde_yaml::Error) -> (String, String) {
    let mut message = e.to_string();
    if let Some(i) = message.rfind(" at line ") {
        message.truncate(i);
    }
    if let Some((path, rest)) = message.split_once(": ") {
        if !path.is_empty() && !path.contains(char::is_whitespace) && !path.contains('`') {
            return (path.to_string(), rest.to_string());
        }
    }
    (String::new(), message)
}

impl FaultConfig {
    /// Whether `text` is a fault file: a YAML mapping with a top-level `faults` key (block or
    /// flow style, `{"faults": {...}}` too). Bounded like a mission: text over the size limit,
    /// or that does not scan (syntax, nesting deeper than a mission allows), is not one, and
    /// is refused as a mission; the scan is linear in the text.
    pub fn is_fault_document(text: &str) -> bool {
        text.len() <= swarm_mission::MAX_MISSION_BYTES && Locations::scan(text).is_ok() && has_faults_key(text)
    }

    /// Reads and checks the fault file at `path` (the section under a `faults:` key, or
    /// the section itself).
    pub fn load(path: impl AsRef<Path>) -> Result<FaultConfig, FaultFileError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| FaultFileError {
            file: path.to_path_buf(),
            pos: Pos { line: 1, column: 1 },
            path: String::new(),
            message: format!("cannot read the fault file ({e}); expected a readable YAML file with a `faults:` section such as missions/faults/lossy-with-outages.yaml"),
        })?;
        FaultConfig::parse(&text, path)
    }

    /// Parses and checks fault-file `text`, reporting errors against `file`.
    pub fn parse(text: &str, file: &Path) -> Result<FaultConfig, FaultFileError> {
        #[derive(Deserialize)]
        #[serde(deny_unknown_fields)]
        struct Wrapped {
            #[serde(default)]
            faults: Option<FaultConfig>,
        }
        let fail = |e: serde_yaml::Error| {
            let pos = e.location().map(|l| Pos { line: l.line(), column: l.column() }).unwrap_or(Pos { line: 1, column: 1 });
            let (path, message) = split_serde_message(&e);
            FaultFileError { file: file.to_path_buf(), pos, path, message }
        };
        let refuse = |pos: Pos, message: String| FaultFileError { file: file.to_path_buf(), pos, path: String::new(), message };
        // Hostile input is bounded as missions are: a size limit, then one event-by-event scan
        // that refuses deep nesting at once, before serde reads anything.
        if text.len() > swarm_mission::MAX_MISSION_BYTES {
            return Err(refuse(
                Pos { line: 1, column: 1 },
                format!("the file is {} bytes; a fault file is at most {} bytes", text.len(), swarm_mission::MAX_MISSION_BYTES),
            ));
        }
        let locations = Locations::scan(text).map_err(|e| refuse(e.pos, e.message.replace("a mission needs", "a fault file needs")))?;
        let wrapped = has_faults_key(text);
        let (cfg, prefix) = if wrapped {
            (serde_yaml::from_str::<Wrapped>(text).map_err(fail)?.faults.unwrap_or_default(), "faults.")
        } else if text.trim().is_empty() {
            (FaultConfig::default(), "")
        } else {
            (serde_yaml::from_str::<FaultConfig>(text).map_err(fail)?, "")
        };
        cfg.check().map_err(|e| {
            let path = format!("{prefix}{}", e.path);
            FaultFileError { file: file.to_path_buf(), pos: locations.find(&path), path, message: e.message }
        })?;
        Ok(cfg)
    }

    /// Parses a YAML document that is either the section itself or has a `faults:` key;
    /// errors are positioned in a file called `faults`.
    pub fn from_yaml(text: &str) -> Result<FaultConfig, FaultError> {
        Ok(FaultConfig::parse(text, Path::new("faults"))?)
    }

    /// Checks every value once (a config built in code, or by the flags).
    pub fn validate(&self) -> Result<(), FaultError> {
        self.check().map_err(|e| FaultError::Invalid { path: e.path, message: e.message })
    }

    /// The checks, one section at a time in the file's order; an error's path is within
    /// the section.
    fn check(&self) -> Result<(), FieldError> {
        check_link_faults("links", &self.links)?;
        check_link_faults("mesh", &self.mesh)?;
        check_windows("cuts", self.cuts.iter().map(|c| (c.at_s, c.restore_s)))?;
        check_windows("mesh_cuts", self.mesh_cuts.iter().map(|c| (c.at_s, c.restore_s)))?;
        check_times("failures", self.failures.iter().map(|f| f.at_s))?;
        check_windows("gps_loss", self.gps_loss.iter().map(|g| (g.at_s, g.restore_s)))?;
        check_times("mode_changes", self.mode_changes.iter().map(|m| m.at_s))?;
        check_battery(&self.battery)?;
        check_reboots(&self.reboots)?;
        check_times("telemetry_stops", self.telemetry_stops.iter().map(|t| t.at_s))?;
        Ok(())
    }

    /// Vehicles the faults name that are not among `ids`, with the path of the first
    /// mention of each (a fault for a vehicle that is not simulated never happens).
    pub fn unknown_vehicles(&self, ids: &[VehicleId]) -> Vec<(String, VehicleRef)> {
        let mut out: Vec<(String, VehicleRef)> = Vec::new();
        let mut note = |path: String, r: VehicleRef| {
            if !ids.contains(&r.0) && !out.iter().any(|(_, x)| *x == r) {
                out.push((path, r));
            }
        };
        let sel = |s: &Selector| match s {
            Selector::All => Vec::new(),
            Selector::Some(v) => v.clone(),
        };
        for (i, l) in self.links.iter().enumerate() {
            sel(&l.vehicles).into_iter().for_each(|r| note(format!("links[{i}].vehicles"), r));
        }
        for (i, c) in self.cuts.iter().enumerate() {
            sel(&c.vehicles).into_iter().for_each(|r| note(format!("cuts[{i}].vehicles"), r));
        }
        for (i, l) in self.mesh.iter().enumerate() {
            sel(&l.vehicles).into_iter().for_each(|r| note(format!("mesh[{i}].vehicles"), r));
        }
        for (i, c) in self.mesh_cuts.iter().enumerate() {
            sel(&c.vehicles).into_iter().for_each(|r| note(format!("mesh_cuts[{i}].vehicles"), r));
        }
        for (i, g) in self.gps_loss.iter().enumerate() {
            sel(&g.vehicles).into_iter().for_each(|r| note(format!("gps_loss[{i}].vehicles"), r));
        }
        for (i, f) in self.failures.iter().enumerate() {
            note(format!("failures[{i}].vehicle"), f.vehicle);
        }
        for (i, m) in self.mode_changes.iter().enumerate() {
            note(format!("mode_changes[{i}].vehicle"), m.vehicle);
        }
        for (i, b) in self.battery.iter().enumerate() {
            note(format!("battery[{i}].vehicle"), b.vehicle);
        }
        for (i, r) in self.reboots.iter().enumerate() {
            note(format!("reboots[{i}].vehicle"), r.vehicle);
        }
        for (i, t) in self.telemetry_stops.iter().enumerate() {
            note(format!("telemetry_stops[{i}].vehicle"), t.vehicle);
        }
        out
    }

    pub fn is_empty(&self) -> bool {
        self.links.is_empty()
            && self.cuts.is_empty()
            && self.failures.is_empty()
            && self.gps_loss.is_empty()
            && self.mode_changes.is_empty()
            && self.battery.is_empty()
            && self.reboots.is_empty()
            && self.telemetry_stops.is_empty()
            && self.mesh.is_empty()
            && self.mesh_cuts.is_empty()
    }

    /// One line saying what the file holds, e.g. `2 links, 1 cut, 1 reboot`.
    pub fn summary(&self) -> String {
        let parts: Vec<String> = [
            (self.links.len(), "link fault", "link faults"),
            (self.cuts.len(), "cut", "cuts"),
            (self.failures.len(), "failure", "failures"),
            (self.gps_loss.len(), "GPS loss", "GPS losses"),
            (self.mode_changes.len(), "mode change", "mode changes"),
            (self.battery.len(), "battery fault", "battery faults"),
            (self.reboots.len(), "reboot", "reboots"),
            (self.telemetry_stops.len(), "telemetry stop", "telemetry stops"),
            (self.mesh.len(), "mesh fault", "mesh faults"),
            (self.mesh_cuts.len(), "mesh cut", "mesh cuts"),
        ]
        .iter()
        .filter(|(n, _, _)| *n > 0)
        .map(|(n, one, many)| format!("{n} {}", if *n == 1 { one } else { many }))
        .collect();
        if parts.is_empty() {
            "no faults".into()
        } else {
            parts.join(", ")
        }
    }
}

type Checked = Result<(), FieldError>;

/// A fault's start `at_s` (of the entry at `path`): a time of the run.
fn check_at(path: &str, at_s: f64) -> Checked {
    if !at_s.is_finite() || at_s < 0.0 {
        return Err(FieldError::new(format!("{path}.at_s"), format!("`{at_s}` is not a time of the run; expected simulated seconds >= 0 from the start")));
    }
    Ok(())
}

/// A fault from `at_s` until `restore_s` (for ever if absent), of the entry at `path`.
fn check_window(path: &str, at_s: f64, restore_s: Option<f64>) -> Checked {
    check_at(path, at_s)?;
    if let Some(r) = restore_s {
        if !(r.is_finite() && r > at_s) {
            return Err(FieldError::new(
                format!("{path}.restore_s"),
                format!("restore at {r} s is not after at_s {at_s} s; expected a restore time later than at_s, or no restore_s for a fault that lasts"),
            ));
        }
    }
    Ok(())
}

/// The start times of a section of one-off faults (`failures`, `mode_changes`, ...).
fn check_times(section: &str, times: impl Iterator<Item = f64>) -> Checked {
    times.enumerate().try_for_each(|(i, at_s)| check_at(&format!("{section}[{i}]"), at_s))
}

/// The `(at_s, restore_s)` of a section of faults that may be restored (`cuts`, `gps_loss`, ...).
fn check_windows(section: &str, windows: impl Iterator<Item = (f64, Option<f64>)>) -> Checked {
    windows.enumerate().try_for_each(|(i, (at_s, restore_s))| check_window(&format!("{section}[{i}]"), at_s, restore_s))
}

/// `links` or `mesh`: loss a percentage, delays bounded milliseconds.
fn check_link_faults(section: &str, links: &[LinkFault]) -> Checked {
    for (i, l) in links.iter().enumerate() {
        let p = format!("{section}[{i}]");
        if !(0.0..=100.0).contains(&l.loss_pct) {
            return Err(FieldError::new(format!("{p}.loss_pct"), format!("`{}` is not a percentage; expected a loss in [0, 100]", l.loss_pct)));
        }
        for (name, v) in [("latency_ms", l.latency_ms), ("jitter_ms", l.jitter_ms)] {
            if !(v.is_finite() && (0.0..=60_000.0).contains(&v)) {
                return Err(FieldError::new(format!("{p}.{name}"), format!("`{v}` is not a delay; expected milliseconds in [0, 60000]")));
            }
        }
    }
    Ok(())
}

/// `battery`: a time and a level that is a fault.
fn check_battery(battery: &[BatteryFault]) -> Checked {
    for (i, b) in battery.iter().enumerate() {
        check_at(&format!("battery[{i}]"), b.at_s)?;
        if b.level == BatteryLevel::Ok {
            return Err(FieldError::new(format!("battery[{i}].level"), "`ok` is no fault; expected `low` or `critical`"));
        }
    }
    Ok(())
}

/// `reboots`: a time and how long the autopilot is down.
fn check_reboots(reboots: &[Reboot]) -> Checked {
    for (i, r) in reboots.iter().enumerate() {
        check_at(&format!("reboots[{i}]"), r.at_s)?;
        if !(r.down_s.is_finite() && (0.0..=MAX_REBOOT_DOWN_S).contains(&r.down_s)) {
            return Err(FieldError::new(format!("reboots[{i}].down_s"), format!("`{}` is not a reboot time; expected seconds in [0, {MAX_REBOOT_DOWN_S}]", r.down_s)));
        }
    }
    Ok(())
}


#[cfg(test)]
mod tests {
    use super::*;
    use crate::fault::scheduled_events;

    #[test]
    fn the_yaml_section_reads_with_or_without_its_key() {
        let text = "faults:\n  links:\n    - {vehicles: all, loss_pct: 10, latency_ms: 50, jitter_ms: 20}\n  cuts:\n    - {vehicles: [2, \"1:7\"], at_s: 10, restore_s: 20}\n  failures:\n    - {vehicle: 3, at_s: 30, kind: fall}\n  gps_loss:\n    - {vehicles: [1], at_s: 5}\n";
        let f = FaultConfig::from_yaml(text).unwrap();
        assert_eq!(f.links[0].vehicles, Selector::All);
        assert!(f.cuts[0].vehicles.matches(VehicleId { network: 1, sysid: 7 }));
        assert_eq!(f.failures[0].kind, Failure::Fall);
        let bare = FaultConfig::from_yaml("links: [{loss_pct: 5}]").unwrap();
        assert_eq!(bare.links[0].loss_pct, 5.0);
        assert!(FaultConfig::from_yaml("links: [{loss_pct: 500}]").is_err());
    }

    fn err(text: &str) -> FaultFileError {
        FaultConfig::parse(text, Path::new("f.yaml")).expect_err("refused")
    }

    /// 1-based line and column of `needle` in `text`.
    fn pos_of(text: &str, needle: &str) -> (usize, usize) {
        let (i, line) = text.lines().enumerate().find(|(_, l)| l.contains(needle)).expect("needle");
        (i + 1, line.find(needle).unwrap() + 1)
    }

    #[test]
    fn the_shipped_fault_files_are_valid() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions/faults");
        let mut n = 0;
        for e in std::fs::read_dir(&dir).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "yaml") {
                let text = std::fs::read_to_string(&p).unwrap();
                assert!(FaultConfig::is_fault_document(&text), "{}", p.display());
                FaultConfig::load(&p).unwrap_or_else(|e| panic!("{e}"));
                n += 1;
            }
        }
        assert!(n >= 2);
    }

    #[test]
    fn every_new_fault_reads_with_its_defaults() {
        let text = "faults:\n  mode_changes:\n    - {vehicle: 2, at_s: 60, mode: loiter}\n  battery:\n    - {vehicle: 2, at_s: 80}\n    - {vehicle: \"1:3\", at_s: 85, level: critical}\n  reboots:\n    - {vehicle: 2, at_s: 90}\n  telemetry_stops:\n    - {vehicle: 2, at_s: 70}\n";
        let f = FaultConfig::parse(text, Path::new("f.yaml")).unwrap();
        assert_eq!(f.mode_changes[0].mode, ModeRef(CopterMode::Loiter));
        assert_eq!(f.battery[0].level, BatteryLevel::Low);
        assert_eq!(f.battery[1].level, BatteryLevel::Critical);
        assert_eq!(f.reboots[0].down_s, DEFAULT_REBOOT_DOWN_S);
        assert_eq!(f.telemetry_stops[0].at_s, 70.0);
        assert_eq!(f.summary(), "1 mode change, 2 battery faults, 1 reboot, 1 telemetry stop");
        let ids = [VehicleId { network: 0, sysid: 2 }];
        let ev = scheduled_events(&f, &ids);
        assert_eq!(ev.iter().map(|e| e.0 / 1_000_000).collect::<Vec<_>>(), vec![60, 70, 80, 90], "the 1:3 fault names no simulated vehicle");
        assert_eq!(f.unknown_vehicles(&ids), vec![("battery[1].vehicle".to_string(), VehicleRef(VehicleId { network: 1, sysid: 3 }))]);
    }

    #[test]
    fn an_unknown_field_is_refused_at_its_line_with_the_known_ones() {
        let text = "faults:\n  cuts:\n    - vehicles: [2]\n      at_s: 10\n      restor_s: 20\n";
        let e = err(text);
        assert_eq!(e.pos.line, 5, "{e}");
        assert_eq!(e.path, "faults.cuts[0]");
        assert!(e.message.contains("unknown field `restor_s`") && e.message.contains("restore_s"), "{e}");
        assert!(e.to_string().starts_with("f.yaml:5:"), "{e}");
        let e = err("faults:\n  reboot:\n    - {vehicle: 2, at_s: 1}\n");
        assert!(e.message.contains("unknown field `reboot`") && e.message.contains("reboots"), "{e}");
        let e = err("faults: {}\nlinks: []\n");
        assert!(e.message.contains("unknown field `links`"), "{e}");
    }

    #[test]
    fn a_bad_vehicle_reference_is_refused_with_the_accepted_forms() {
        for (text, bad) in [
            ("faults:\n  reboots:\n    - {vehicle: 300, at_s: 1}\n", "`300`"),
            ("faults:\n  reboots:\n    - {vehicle: 0, at_s: 1}\n", "`0`"),
            ("faults:\n  cuts:\n    - {vehicles: [2, \"x:3\"], at_s: 1}\n", "`x:3`"),
            ("faults:\n  battery:\n    - {vehicle: \"1:255\", at_s: 1}\n", "`1:255`"),
        ] {
            let e = err(text);
            assert_eq!(e.pos.line, 3, "{e}");
            assert!(e.message.contains(bad) && e.message.contains("1..=254") && e.message.contains("NETWORK:SYSID"), "{e}");
            assert!(e.path.starts_with("faults."), "{e}");
        }
        let e = err("faults:\n  cuts:\n    - {vehicles: [], at_s: 1}\n");
        assert!(e.message.contains("empty list"), "{e}");
    }

    #[test]
    fn a_negative_time_is_refused_at_its_value() {
        let text = "faults:\n  telemetry_stops:\n    - {vehicle: 2, at_s: 5}\n  reboots:\n    - {vehicle: 2, at_s: -5}\n";
        let e = err(text);
        assert_eq!(e.path, "faults.reboots[0].at_s");
        assert_eq!((e.pos.line, e.pos.column), pos_of(text, "-5"));
        assert!(e.message.contains(">= 0"), "{e}");
        assert_eq!(e.to_string(), format!("f.yaml:5:{}: faults.reboots[0].at_s: {}", pos_of(text, "-5").1, e.message));
    }

    #[test]
    fn a_restore_before_the_fault_is_refused() {
        let text = "cuts:\n  - {vehicles: [2], at_s: 30, restore_s: 20}\n";
        let e = err(text);
        assert_eq!(e.path, "cuts[0].restore_s");
        assert_eq!((e.pos.line, e.pos.column), pos_of(text, "20}"));
        assert!(e.message.contains("not after at_s 30") && e.message.contains("later than at_s"), "{e}");
    }

    #[test]
    fn other_bad_values_are_refused_with_what_is_accepted() {
        let e = err("faults:\n  mode_changes:\n    - {vehicle: 2, at_s: 1, mode: AUTO}\n");
        assert!(e.message.contains("not a mode the SITL flies") && e.message.contains("LOITER"), "{e}");
        let e = err("faults:\n  mode_changes:\n    - {vehicle: 2, at_s: 1, mode: WARP}\n");
        assert!(e.message.contains("not an ArduCopter mode"), "{e}");
        let e = err("faults:\n  battery:\n    - {vehicle: 2, at_s: 1, level: empty}\n");
        assert!(e.message.contains("`low`") && e.message.contains("`critical`"), "{e}");
        let e = err("faults:\n  reboots:\n    - {vehicle: 2, at_s: 1, down_s: 9000}\n");
        assert_eq!(e.path, "faults.reboots[0].down_s");
        let e = err("faults:\n  links:\n    - {loss_pct: 101}\n");
        assert_eq!(e.path, "faults.links[0].loss_pct");
        let e = err("faults:\n  cuts: [\n");
        assert!(e.path.is_empty() && e.pos.line >= 2, "a syntax error has a position: {e}");
        let e = err("faults: 3\n");
        assert!(e.message.contains("FaultConfig"), "{e}");
    }

    #[test]
    fn hostile_nesting_is_refused_at_once() {
        let deep = format!("faults:\n  links: {}{}\n", "[".repeat(100_000), "]".repeat(100_000));
        let t = std::time::Instant::now();
        let e = err(&deep);
        assert!(e.message.contains("nested more than") && e.message.contains("a fault file"), "{e}");
        assert!(t.elapsed() < std::time::Duration::from_secs(5), "{:?}", t.elapsed());
        assert!(FaultConfig::is_fault_document("# x\nfaults:\n  cuts: []\n") && FaultConfig::is_fault_document("{\"faults\": {\"reboots\": []}}"));
        assert!(!FaultConfig::is_fault_document("map:\n  faults: 1\nagents: []\n"));
        let t = std::time::Instant::now();
        assert!(!FaultConfig::is_fault_document(&format!("seed: {}{}", "[".repeat(100_000), "]".repeat(100_000))));
        assert!(t.elapsed() < std::time::Duration::from_secs(5), "{:?}", t.elapsed());
        let f = FaultConfig::parse("{\"faults\": {\"reboots\": [{\"vehicle\": 3, \"at_s\": 100}]}}", Path::new("f.json")).unwrap();
        assert_eq!(f.reboots[0].at_s, 100.0);
    }
}

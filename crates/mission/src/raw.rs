//! The mission file exactly as written: the serde mirror of the YAML, before any check.
//!
//! Field docs here are the reference for mission authors (see also `missions/*.yaml`).

use bridging::{DiagonalMode, Point, TargetMotionSpec};
use serde::de::{self, Deserializer, MapAccess, SeqAccess, Visitor};
use serde::Deserialize;
use std::fmt;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMission {
    /// A name for logs and run directories; defaults to the file's stem. 1 to 64 bytes, no
    /// control characters or path separators, not `.` or `..`.
    #[serde(default)]
    pub name: Option<String>,
    pub map: RawMap,
    #[serde(default)]
    pub task: RawTask,
    /// Agents one by one, or many at once with a generator (`- grid: {...}`).
    pub agents: Vec<RawAgentEntry>,
    pub targets: RawTargets,
    /// Altitude bands shared by agents that stay horizontally apart; without it every agent
    /// gives its own `altitude_m` in its own layer.
    #[serde(default)]
    pub bands: Option<RawBands>,
    /// `heuristic`, `heuristic-paper`, `hold`, `random`, or a policy bundle directory
    /// (relative to the mission file).
    #[serde(default = "default_policy")]
    pub policy: String,
    /// Decides for an agent whose policy output is unusable; none by default.
    #[serde(default)]
    pub fallback: Option<String>,
    pub geofence: RawGeofence,
    /// `rtl` or `land`.
    #[serde(default = "default_end_action")]
    pub end_action: String,
    #[serde(default)]
    pub gcs: RawGcs,
    /// How the controller supervises vehicles that stop doing what it asked.
    #[serde(default)]
    pub supervision: RawSupervision,
}

fn default_policy() -> String {
    "heuristic".into()
}

fn default_end_action() -> String {
    "rtl".into()
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMap {
    /// WGS84 position of the map's (0, 0) corner (south-west); `alt` in metres AMSL.
    pub origin: RawGeo,
    /// East and north extent of the map in metres.
    pub size_m: [f64; 2],
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGeo {
    pub lat: f64,
    pub lon: f64,
    pub alt: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawTask {
    /// Communication range, normalized map units: 0.001..=1.5.
    pub comm_range: f64,
    /// Distance moved per decision, normalized map units: 0.001..=0.5.
    pub step: f64,
    /// Decisions per episode: 1..=1000000.
    pub episode_steps: usize,
    /// Seconds between two decisions: 0.1..=3600.
    pub decision_period_s: f64,
    /// [min, max] distance kept between simulated targets: 0 <= min, min + 0.001 <= max <=
    /// sqrt(2).
    pub target_separation: [f64; 2],
    pub diagonal: DiagonalMode,
}

impl Default for RawTask {
    fn default() -> Self {
        RawTask {
            comm_range: 0.25,
            step: 0.05,
            episode_steps: 100,
            decision_period_s: 2.0,
            target_separation: [0.5, 0.7],
            diagonal: DiagonalMode::PerAxis,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAgent {
    /// MAVLink system id, 1..=254 (unique within its network).
    pub sysid: u32,
    /// MAVLink network index (each network is its own port and sysid space); default 0.
    #[serde(default)]
    pub network: u32,
    /// `sim` or a link address (see `swarm_mission::link`).
    pub link: String,
    /// Start ("base station") on the normalized map; also where RTL brings it back.
    pub base: RawPoint,
    /// Flight altitude above the origin, metres: required without `bands`, refused with
    /// them (the band gives the altitude).
    #[serde(default)]
    pub altitude_m: Option<f64>,
    /// With `bands`: the index of this agent's band (default: the first band where its base
    /// keeps the separation from the agents already in it).
    #[serde(default)]
    pub band: Option<usize>,
    /// The autopilot it must run: `ardupilot` or `px4` (default: whichever its HEARTBEAT
    /// says; the SITL simulates ArduPilot then).
    #[serde(default)]
    pub autopilot: Option<String>,
}

/// One entry of `agents:`: an agent, or a generator of many.
#[derive(Debug, Clone)]
pub enum RawAgentEntry {
    One(RawAgent),
    Grid(RawGrid),
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawGridEntry {
    grid: RawGrid,
}

/// `- grid: {...}`: `count` agents with bases on a grid, row by row (`columns` bases a row,
/// `spacing` apart), system ids counted from `first_sysid` in each network and networks
/// from `first_network`, `per_network` agents a network. Needs the mission's `bands`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGrid {
    /// Agents the grid makes: 1..=4096 (with the mission's other agents, at most 4096).
    pub count: usize,
    /// Bases per row: at least 1.
    pub columns: usize,
    /// The first base (the row's first column, the first row), normalized map.
    pub first_base: RawPoint,
    /// `[dx, dy]` between columns and between rows, normalized map units, each >= 0.
    pub spacing: RawPoint,
    /// `sim` or a link address, the same for every agent of the grid.
    pub link: String,
    #[serde(default = "first_sysid")]
    pub first_sysid: u32,
    #[serde(default)]
    pub first_network: u32,
    /// Agents per network before the next network starts (default: as many as system ids
    /// fit from `first_sysid` to 254).
    #[serde(default)]
    pub per_network: Option<u32>,
    /// The autopilot every agent of the grid must run: `ardupilot` or `px4`.
    #[serde(default)]
    pub autopilot: Option<String>,
}

fn first_sysid() -> u32 {
    1
}

impl<'de> Deserialize<'de> for RawAgentEntry {
    /// Through a YAML value, as `targets.motion` is read: a mapping with a `grid` key is a
    /// generator, anything else one agent; each with its own unknown-field refusals.
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<RawAgentEntry, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = RawAgentEntry;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("an agent {sysid: .., link: .., base: [x, y], altitude_m: ..} or a generator {grid: {..}}")
            }
            fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<RawAgentEntry, A::Error> {
                let value = serde_yaml::Value::deserialize(de::value::MapAccessDeserializer::new(map))?;
                if value.get("grid").is_some() {
                    RawGridEntry::deserialize(value).map(|g| RawAgentEntry::Grid(g.grid)).map_err(de::Error::custom)
                } else {
                    RawAgent::deserialize(value).map(RawAgentEntry::One).map_err(de::Error::custom)
                }
            }
        }
        d.deserialize_map(V)
    }
}

/// `bands:`: flight altitudes that agents share when horizontally apart.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBands {
    /// The bands' altitudes above the origin, metres, inside the geofence's altitudes and at
    /// least `geofence.layer_separation_m` apart.
    pub altitudes_m: Vec<f64>,
    /// Agents of one band keep at least this horizontal distance, metres (0.1..=10000): at
    /// their bases (checked here) and in flight (the controller holds a waypoint back).
    pub min_horizontal_separation_m: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTargets {
    /// T1, T2, ...: 2..=256 targets.
    pub nodes: Vec<RawTargetNode>,
    /// How simulated targets move (`U_T`); default the paper's random walk.
    #[serde(default, deserialize_with = "motion_at_its_mapping")]
    pub motion: RawMotion,
    /// Seed of the simulated targets' motion.
    #[serde(default)]
    pub seed: u64,
}

/// `targets.motion`: the mission's mirror of [`TargetMotionSpec`], written `{kind: ..}`.
///
/// A mirror rather than the task model's type because serde ignores unknown keys beside the
/// tag of a variant without fields (`{kind: random-walk, sed: 5}` would pass): here every
/// variant has named fields, so unknown keys are refused as everywhere else in the file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum RawMotion {
    /// The paper's seeded random walk (`target_separation` applies).
    RandomWalk {},
    /// Targets that stay put: at `positions` (one per target), or drawn as for the random
    /// walk.
    Static {
        #[serde(default)]
        positions: Option<Vec<RawPoint>>,
    },
    /// Waypoint lists flown at one step per decision; `repeat` starts over at the end.
    /// `more` lists the paths of T3, T4, ... (with more than two targets).
    Scripted {
        t1: Vec<RawPoint>,
        t2: Vec<RawPoint>,
        #[serde(default)]
        more: Vec<Vec<RawPoint>>,
        #[serde(default)]
        repeat: bool,
    },
    /// The targets evenly spaced on a circle (T1 and T2 opposite), one revolution per
    /// `period_steps` decisions.
    Orbit { centre: RawPoint, radius: f64, period_steps: usize },
}

/// Reads `targets.motion` through a YAML value inside the mapping's own visit, so that an
/// error (an unknown key, a missing field) is positioned at the motion's mapping: the derived
/// reader of a tagged enum reports its errors after serde_yaml has left the mapping, and they
/// would point at the enclosing `targets` instead.
fn motion_at_its_mapping<'de, D: Deserializer<'de>>(d: D) -> Result<RawMotion, D::Error> {
    struct V;
    impl<'de> Visitor<'de> for V {
        type Value = RawMotion;
        fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
            f.write_str("a target motion such as {kind: random-walk}")
        }
        fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<RawMotion, A::Error> {
            let value = serde_yaml::Value::deserialize(de::value::MapAccessDeserializer::new(map))?;
            RawMotion::deserialize(value).map_err(de::Error::custom)
        }
    }
    d.deserialize_map(V)
}

impl Default for RawMotion {
    fn default() -> Self {
        RawMotion::RandomWalk {}
    }
}

impl From<RawMotion> for TargetMotionSpec {
    fn from(m: RawMotion) -> TargetMotionSpec {
        let pts = |v: Vec<RawPoint>| v.into_iter().map(Point::from).collect();
        match m {
            RawMotion::RandomWalk {} => TargetMotionSpec::RandomWalk,
            RawMotion::Static { positions } => TargetMotionSpec::Static { positions: positions.map(pts) },
            RawMotion::Scripted { t1, t2, more, repeat } => {
                TargetMotionSpec::Scripted { t1: pts(t1), t2: pts(t2), more: more.into_iter().map(pts).collect(), repeat }
            }
            RawMotion::Orbit { centre, radius, period_steps } => TargetMotionSpec::Orbit { centre: centre.into(), radius, period_steps },
        }
    }
}

/// A point of the normalized map as written: `[x, y]` or `{x: .., y: ..}`. Unlike the task
/// model's own reader, any other key, or a list of other than two numbers, is refused.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RawPoint {
    pub x: f64,
    pub y: f64,
}

impl From<RawPoint> for Point {
    fn from(p: RawPoint) -> Point {
        Point::new(p.x, p.y)
    }
}

impl<'de> Deserialize<'de> for RawPoint {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<RawPoint, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = RawPoint;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a point [x, y] or {x: .., y: ..}")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<RawPoint, A::Error> {
                let x = seq.next_element()?.ok_or_else(|| de::Error::invalid_length(0, &self))?;
                let y = seq.next_element()?.ok_or_else(|| de::Error::invalid_length(1, &self))?;
                if seq.next_element::<de::IgnoredAny>()?.is_some() {
                    return Err(de::Error::invalid_length(3, &self));
                }
                Ok(RawPoint { x, y })
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<RawPoint, A::Error> {
                let (mut x, mut y) = (None, None);
                while let Some(k) = map.next_key::<String>()? {
                    let slot = match k.as_str() {
                        "x" => &mut x,
                        "y" => &mut y,
                        _ => return Err(de::Error::unknown_field(&k, &["x", "y"])),
                    };
                    if slot.is_some() {
                        return Err(de::Error::custom(format_args!("duplicate field `{k}`")));
                    }
                    *slot = Some(map.next_value()?);
                }
                Ok(RawPoint { x: x.ok_or_else(|| de::Error::missing_field("x"))?, y: y.ok_or_else(|| de::Error::missing_field("y"))? })
            }
        }
        d.deserialize_any(V)
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTargetNode {
    pub sysid: u32,
    #[serde(default)]
    pub network: u32,
    /// `sim` (moved by the SITL with `motion`) or the link its telemetry arrives on.
    pub link: String,
    /// Where the ground radio stands at launch, on the normalized map (the operator's
    /// briefing): onboard agents start from it until they hear the radio itself.
    #[serde(default)]
    pub last_known: Option<RawPoint>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGeofence {
    /// Corners of the allowed box on the normalized map (max at least 0.001 above min on
    /// both axes).
    #[serde(default = "zero_point")]
    pub min: RawPoint,
    #[serde(default = "one_point")]
    pub max: RawPoint,
    #[serde(default = "default_min_alt")]
    pub min_altitude_m: f64,
    pub max_altitude_m: f64,
    /// Minimum vertical spacing between agents' flight altitudes, 0..=10000 m (0 disables the
    /// check).
    #[serde(default = "default_layer_sep")]
    pub layer_separation_m: f64,
}

fn zero_point() -> RawPoint {
    RawPoint { x: 0.0, y: 0.0 }
}
fn one_point() -> RawPoint {
    RawPoint { x: 1.0, y: 1.0 }
}
fn default_min_alt() -> f64 {
    5.0
}
fn default_layer_sep() -> f64 {
    2.0
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawGcs {
    pub sysid: u32,
    pub compid: u32,
}

impl Default for RawGcs {
    fn default() -> Self {
        // MAVProxy's and QGroundControl's defaults.
        RawGcs { sysid: 255, compid: 190 }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RawSupervision {
    /// What to do with an agent that a failsafe took out of GUIDED while its link was down,
    /// once it is heard again and still airborne: `release` (leave it to its failsafe, the
    /// default) or `resume` (put it back in GUIDED and back to work). A pilot's mode change
    /// while the link was up is never taken back, whatever this says.
    pub on_failsafe: String,
    /// Fewer agents than this in the swarm after the launch (or at any time during the
    /// episode): every vehicle gets its end action. Default 1.
    pub min_agents: usize,
    /// When a vehicle's GCS failsafe would not see this controller (its `MAV_GCS_SYSID` /
    /// `SYSID_MYGCS` is not `gcs.sysid` while `FS_GCS_ENABLE` is on): `warn` (default) or
    /// `refuse` (preflight refuses to fly).
    pub gcs_failsafe_check: String,
}

impl Default for RawSupervision {
    fn default() -> Self {
        RawSupervision { on_failsafe: "release".into(), min_agents: 1, gcs_failsafe_check: "warn".into() }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_motion_mirror_reads_every_variant_of_the_task_model_as_written() {
        let p = |x, y| Point::new(x, y);
        let all = [
            TargetMotionSpec::RandomWalk,
            TargetMotionSpec::Static { positions: None },
            TargetMotionSpec::Static { positions: Some(vec![p(0.2, 0.3), p(0.7, 0.8)]) },
            TargetMotionSpec::Scripted { t1: vec![p(0.1, 0.1), p(0.2, 0.2)], t2: vec![p(0.9, 0.9)], more: Vec::new(), repeat: true },
            TargetMotionSpec::Scripted { t1: vec![p(0.1, 0.1)], t2: vec![p(0.9, 0.9)], more: vec![vec![p(0.5, 0.5)]], repeat: false },
            TargetMotionSpec::Orbit { centre: p(0.5, 0.5), radius: 0.25, period_steps: 40 },
        ];
        for spec in all {
            // Exhaustive on purpose: a variant added to the task model fails to compile here
            // until `RawMotion` mirrors it.
            match &spec {
                TargetMotionSpec::RandomWalk
                | TargetMotionSpec::Static { .. }
                | TargetMotionSpec::Scripted { .. }
                | TargetMotionSpec::Orbit { .. } => {}
            }
            let yaml = serde_yaml::to_string(&spec).unwrap();
            let raw: RawMotion = serde_yaml::from_str(&yaml).unwrap_or_else(|e| panic!("{yaml}: {e}"));
            assert_eq!(TargetMotionSpec::from(raw), spec, "{yaml}");
        }
    }
}

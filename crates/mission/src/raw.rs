//! The mission file exactly as written: the serde mirror of the YAML, before any check.
//!
//! Field docs here are the reference for mission authors (see also `missions/*.yaml`).

use bridging::{DiagonalMode, Point, TargetMotionSpec};
use serde::Deserialize;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMission {
    /// A name for logs and run directories; defaults to the file's stem.
    #[serde(default)]
    pub name: Option<String>,
    pub map: RawMap,
    #[serde(default)]
    pub task: RawTask,
    pub agents: Vec<RawAgent>,
    pub targets: RawTargets,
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
    pub comm_range: f64,
    pub step: f64,
    pub episode_steps: usize,
    /// Seconds between two decisions.
    pub decision_period_s: f64,
    /// [min, max] distance kept between simulated targets.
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
    pub base: Point,
    /// Flight altitude above the origin, metres.
    pub altitude_m: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTargets {
    /// Exactly two: T1 then T2.
    pub nodes: Vec<RawTargetNode>,
    /// How simulated targets move (`U_T`); default the paper's random walk.
    #[serde(default = "default_motion")]
    pub motion: TargetMotionSpec,
    /// Seed of the simulated targets' motion.
    #[serde(default)]
    pub seed: u64,
}

fn default_motion() -> TargetMotionSpec {
    TargetMotionSpec::RandomWalk
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTargetNode {
    pub sysid: u32,
    #[serde(default)]
    pub network: u32,
    /// `sim` (moved by the SITL with `motion`) or the link its telemetry arrives on.
    pub link: String,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawGeofence {
    /// Corners of the allowed box on the normalized map.
    #[serde(default = "zero_point")]
    pub min: Point,
    #[serde(default = "one_point")]
    pub max: Point,
    #[serde(default = "default_min_alt")]
    pub min_altitude_m: f64,
    pub max_altitude_m: f64,
    /// Minimum vertical spacing between agents' flight altitudes (0 disables the check).
    #[serde(default = "default_layer_sep")]
    pub layer_separation_m: f64,
}

fn zero_point() -> Point {
    Point::new(0.0, 0.0)
}
fn one_point() -> Point {
    Point::new(1.0, 1.0)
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

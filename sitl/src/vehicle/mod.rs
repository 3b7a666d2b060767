//! One simulated vehicle: its state machine (modes, arming, failsafes), its point-mass
//! kinematics, its answers to MAVLink messages and its telemetry.
//!
//! A [`Vehicle`] is plain data stepped by [`crate::world::World`]: it never touches a
//! socket or a clock. Time comes in as the simulated time in microseconds; messages come in
//! as checked [`Frame`]s; what it sends goes into its [`Outbox`] as encoded MAVLink 2
//! frames, which the world passes through the link's faults to the transports.
//!
//! Copters fly a point mass whose horizontal speed is limited by WPNAV_SPEED, acceleration
//! by WPNAV_ACCEL, climb and descent by WPNAV_SPEED_UP / WPNAV_SPEED_DN; the ground is flat
//! at the altitude of the vehicle's start, which is also its EKF origin (the origin of
//! LOCAL_NED) and, once the EKF uses the GPS, its home. Targets are ground rovers whose
//! position the world sets from the task model's `U_T` ([`crate::target`]); they answer the
//! parameter and stream protocol but refuse flight commands. Positions are converted to WGS84
//! through the tangent plane at the vehicle's origin ([`swarm_mission::MapFrame`],
//! ECEF-exact).
//!
//! The logic is split by concern, one submodule each, all `impl Vehicle`:
//!
//! * this module: the state, its accessors, the output helpers, the per-step update;
//! * `boot`: boot and reboot, GPS lock and EKF readiness, home;
//! * `arming`: pre-arm checks, arming and disarming;
//! * `messages`: every incoming frame that is not a command;
//! * `commands`: COMMAND_LONG / COMMAND_INT, mode changes;
//! * `guided`: takeoff and SET_POSITION_TARGET_*;
//! * `failsafe`: GCS, battery and EKF (GPS loss) failsafes, auto-disarm;
//! * `physics`: point-mass kinematics, ground contact, yaw;
//! * `report`: the telemetry messages.

mod arming;
mod boot;
mod commands;
mod failsafe;
mod guided;
mod messages;
mod physics;
mod px4;
mod report;

use crate::autopilot::Autopilot;
use crate::codec::{self, Ack, Command, Frame, Payload, Sender};
use crate::mode::{rover, CopterMode};
use crate::params::{self, id as pid, Params};
use crate::telemetry::{Schedule, Telemetry};
use mavlink::dialects::ardupilotmega::*;
use nalgebra::Vector3;
use swarm_mission::{Geo, MapFrame, VehicleId};

/// MAV_RESULT values.
pub mod result {
    pub const ACCEPTED: u8 = 0;
    pub const TEMPORARILY_REJECTED: u8 = 1;
    pub const DENIED: u8 = 2;
    pub const UNSUPPORTED: u8 = 3;
    pub const FAILED: u8 = 4;
}

/// MAV_CMD ids the vehicles answer.
mod cmd {
    pub const NAV_RETURN_TO_LAUNCH: u16 = 20;
    pub const NAV_LAND: u16 = 21;
    pub const NAV_TAKEOFF: u16 = 22;
    pub const CONDITION_YAW: u16 = 115;
    pub const DO_SET_MODE: u16 = 176;
    pub const DO_CHANGE_SPEED: u16 = 178;
    pub const DO_SET_HOME: u16 = 179;
    pub const DO_REPOSITION: u16 = 192;
    pub const COMPONENT_ARM_DISARM: u16 = 400;
    pub const GET_HOME_POSITION: u16 = 410;
    pub const GET_MESSAGE_INTERVAL: u16 = 510;
    pub const SET_MESSAGE_INTERVAL: u16 = 511;
    pub const REQUEST_MESSAGE: u16 = 512;
    pub const REQUEST_AUTOPILOT_CAPABILITIES: u16 = 520;
}

const GRAVITY: f64 = 9.80665;
const ARM_MAGIC_FORCE: f32 = 2989.0;
const DISARM_MAGIC_FORCE: f32 = 21196.0;
/// ArduCopter stops a velocity-only GUIDED target that is not refreshed within 3 s.
const GUIDED_VELOCITY_TIMEOUT_US: u64 = 3_000_000;
/// Below this height LAND descends at LAND_SPEED instead of WPNAV_SPEED_DN.
const LAND_SLOW_HEIGHT_M: f64 = 10.0;
const YAW_RATE_MAX: f64 = 1.5; // rad/s

/// What a vehicle is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum VehicleKind {
    /// An ArduCopter quadrotor.
    Copter,
    /// A ground target (MAV_TYPE_GROUND_ROVER) moved by the task model.
    Target,
}

/// How a failed vehicle behaves (fault injection).
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Failure {
    /// The autopilot stops: no telemetry, no answers, the vehicle stays where it is.
    Silent,
    /// The motors stop: the vehicle falls, hits the ground, disarms and keeps reporting.
    Fall,
}

/// How low the battery is (the battery fault sets it; ArduPilot's BattMonitor levels).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum BatteryLevel {
    Ok,
    /// Under BATT_LOW_VOLT: BATT_FS_LOW_ACT.
    Low,
    /// Under BATT_CRT_VOLT: BATT_FS_CRT_ACT.
    Critical,
}

/// Encoded frames waiting to leave a vehicle, one after the other, with their boundaries.
#[derive(Debug, Default, Clone)]
pub struct Outbox {
    pub bytes: Vec<u8>,
    /// End offset of each frame in `bytes`.
    pub ends: Vec<usize>,
}

impl Outbox {
    pub fn clear(&mut self) {
        self.bytes.clear();
        self.ends.clear();
    }

    pub fn is_empty(&self) -> bool {
        self.ends.is_empty()
    }

    /// The frames, one slice each.
    pub fn frames(&self) -> impl Iterator<Item = &[u8]> {
        let mut start = 0;
        self.ends.iter().map(move |&end| {
            let f = &self.bytes[start..end];
            start = end;
            f
        })
    }
}

/// What GUIDED (and the automatic modes) steer to.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Guidance {
    /// Hold this NED position.
    Hold(Vector3<f64>),
    /// Fly to a position, with an optional feed-forward velocity.
    Position { at: Vector3<f64>, ff: Vector3<f64> },
    /// Fly a velocity until `until_us`.
    Velocity { v: Vector3<f64>, until_us: u64 },
    /// Climb vertically to this NED down coordinate, then hold.
    Takeoff { down: f64, at: Vector3<f64> },
    /// Descend and land where we are (LAND, the end of RTL).
    Land,
    /// RTL's climb, then return, then land.
    RtlClimb { down: f64 },
    RtlReturn { down: f64 },
    /// No thrust (STABILIZE with the throttle at zero, a fallen vehicle): sink or fall.
    Idle,
}

/// The last NED point converted to WGS84, with the result. A step's telemetry converts the
/// same position several times (GLOBAL_POSITION_INT, GPS_RAW_INT, the ground truth, the mesh
/// radio) and home with each GLOBAL_POSITION_INT, and each conversion is an iteration of
/// trigonometry; the memo gives the very same bits as converting again.
#[derive(Debug, Clone, Default)]
struct GeoMemo(std::cell::Cell<Option<([u64; 3], Geo)>>);

impl GeoMemo {
    fn get(&self, p: Vector3<f64>, convert: impl FnOnce(Vector3<f64>) -> Geo) -> Geo {
        let key = [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()];
        if let Some((k, g)) = self.0.get() {
            if k == key {
                return g;
            }
        }
        let g = convert(p);
        self.0.set(Some((key, g)));
        g
    }
}

/// One simulated vehicle.
#[derive(Debug, Clone)]
pub struct Vehicle {
    pub id: VehicleId,
    pub kind: VehicleKind,
    /// Which autopilot it answers as (a target is always ArduRover-like).
    autopilot: Autopilot,
    /// The PX4 personality's state (unused by an ArduPilot vehicle).
    px4: px4::State,
    /// The start position: ground level, EKF origin, initial home.
    pub origin: Geo,
    frame: MapFrame,
    home: Vector3<f64>,
    /// The last WGS84 conversions of the position and of home ([`Vehicle::geo`]).
    geo_memo: GeoMemo,
    home_geo_memo: GeoMemo,
    /// NED metres from the origin, and NED m/s.
    pos: Vector3<f64>,
    vel: Vector3<f64>,
    accel: Vector3<f64>,
    yaw: f64,
    yaw_target: Option<f64>,
    yaw_rate: f64,
    armed: bool,
    landed: bool,
    mode: u32,
    guidance: Guidance,
    speed_override: Option<f64>,
    pub params: Params,
    /// Simulated time of the last (re)boot, µs; boot-relative times count from it.
    boot_us: u64,
    /// While rebooting: the autopilot is down (no telemetry, no answers, motors stopped)
    /// until this time, then boots.
    down_until_us: Option<u64>,
    /// Set when the autopilot went down for a reboot; the transports drop its connections.
    link_reset: bool,
    /// Time from boot until the GPS gets its first lock (simulated warm-up), µs.
    gps_lock_us: u64,
    gps_lost: bool,
    /// Home is set (by the EKF once it uses the GPS, or at arming); HOME_POSITION is sent
    /// only then.
    home_set: bool,
    /// "EKF3 IMU0 is using GPS" was announced for the current GPS fix.
    ekf_using_gps: bool,
    arming_report: arming::Report,
    battery: BatteryLevel,
    /// The battery level whose failsafe has fired since boot.
    battery_failsafe: BatteryLevel,
    phase_us: u64,
    failure: Option<Failure>,
    crashed: bool,
    last_gcs_heartbeat_us: Option<u64>,
    gcs_failsafe: bool,
    landed_armed_since_us: Option<u64>,
    schedule: Schedule,
    sequence: u8,
    pub outbox: Outbox,
}

/// Everything needed to create a vehicle.
#[derive(Debug, Clone)]
pub struct VehicleInit {
    pub id: VehicleId,
    pub kind: VehicleKind,
    pub autopilot: Autopilot,
    pub origin: Geo,
    pub params: Params,
    pub gps_lock_us: u64,
    /// Telemetry phase, to spread many vehicles' messages over time.
    pub phase_us: u64,
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn wrap_pi(a: f64) -> f64 {
    let mut a = a % std::f64::consts::TAU;
    if a > std::f64::consts::PI {
        a -= std::f64::consts::TAU;
    } else if a < -std::f64::consts::PI {
        a += std::f64::consts::TAU;
    }
    a
}

impl Vehicle {
    pub fn new(init: VehicleInit) -> Vehicle {
        let target = init.kind == VehicleKind::Target;
        let mut params = init.params;
        let autopilot = if target { Autopilot::ArduPilot } else { init.autopilot };
        // PX4's defaults go into the shared table only for a PX4 vehicle.
        let mut px4 = match autopilot {
            Autopilot::Px4 => px4::State::new(&mut params),
            Autopilot::ArduPilot => px4::State::new(&mut params.clone()),
        };
        px4.next_check_us = 1_000_000;
        Vehicle {
            id: init.id,
            kind: init.kind,
            autopilot,
            px4,
            origin: init.origin,
            frame: MapFrame::new(init.origin, [1.0, 1.0]),
            home: Vector3::zeros(),
            geo_memo: GeoMemo::default(),
            home_geo_memo: GeoMemo::default(),
            pos: Vector3::zeros(),
            vel: Vector3::zeros(),
            accel: Vector3::zeros(),
            yaw: 0.0,
            yaw_target: None,
            yaw_rate: 0.0,
            armed: target,
            landed: true,
            mode: match (target, autopilot) {
                (true, _) => rover::AUTO,
                (false, Autopilot::ArduPilot) => CopterMode::Stabilize.number(),
                // PX4 boots in POSCTL (Commander's default user intention), held still.
                (false, Autopilot::Px4) => CopterMode::PosHold.number(),
            },
            guidance: Guidance::Idle,
            speed_override: None,
            params,
            boot_us: 0,
            down_until_us: None,
            link_reset: false,
            gps_lock_us: init.gps_lock_us,
            gps_lost: false,
            home_set: target,
            ekf_using_gps: false,
            arming_report: arming::Report::at_boot(0),
            battery: BatteryLevel::Ok,
            battery_failsafe: BatteryLevel::Ok,
            phase_us: init.phase_us,
            failure: None,
            crashed: false,
            last_gcs_heartbeat_us: None,
            gcs_failsafe: false,
            landed_armed_since_us: None,
            schedule: Schedule::for_autopilot(autopilot, 0, init.phase_us),
            sequence: 0,
            outbox: Outbox::default(),
        }
    }

    // ---- State, for the world, the tests and the in-process controller ----

    pub fn is_armed(&self) -> bool {
        self.armed
    }
    pub fn is_landed(&self) -> bool {
        self.landed
    }
    pub fn custom_mode(&self) -> u32 {
        self.mode
    }
    pub fn copter_mode(&self) -> Option<CopterMode> {
        (self.kind == VehicleKind::Copter).then(|| CopterMode::from_number(self.mode)).flatten()
    }
    pub fn failure(&self) -> Option<Failure> {
        self.failure
    }
    pub fn in_gcs_failsafe(&self) -> bool {
        self.gcs_failsafe
    }
    /// Whether the battery failsafe has fired (since the last boot).
    pub fn in_battery_failsafe(&self) -> bool {
        self.battery_failsafe != BatteryLevel::Ok
    }
    pub fn battery_level(&self) -> BatteryLevel {
        self.battery
    }
    /// Down for a reboot (silent until it boots again).
    pub fn is_rebooting(&self) -> bool {
        self.down_until_us.is_some()
    }
    /// Simulated time of the last boot, µs.
    pub fn boot_time_us(&self) -> u64 {
        self.boot_us
    }
    pub fn home_is_set(&self) -> bool {
        self.home_set
    }
    /// NED position from the origin, metres.
    pub fn position_ned(&self) -> [f64; 3] {
        [self.pos.x, self.pos.y, self.pos.z]
    }
    pub fn velocity_ned(&self) -> [f64; 3] {
        [self.vel.x, self.vel.y, self.vel.z]
    }
    /// WGS84 position (altitude AMSL).
    pub fn geo(&self) -> Geo {
        self.geo_memo.get(self.pos, |p| self.ned_to_geo(p))
    }
    pub fn home_geo(&self) -> Geo {
        self.home_geo_memo.get(self.home, |p| self.ned_to_geo(p))
    }

    fn ned_to_geo(&self, p: Vector3<f64>) -> Geo {
        self.frame.enu_to_geo(Vector3::new(p.y, p.x, -p.z))
    }
    fn geo_to_ned(&self, g: Geo) -> Vector3<f64> {
        let e = self.frame.geo_to_enu(g);
        Vector3::new(e.y, e.x, -e.z)
    }

    // ---- Faults, applied by the world ----

    pub fn fail(&mut self, failure: Failure, now_us: u64) {
        if self.failure.is_some() {
            return;
        }
        self.failure = Some(failure);
        if failure == Failure::Fall {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Motors failed");
            self.guidance = Guidance::Idle;
            if !self.landed {
                self.crashed = true;
            }
        }
    }

    pub fn set_gps_lost(&mut self, lost: bool, now_us: u64) {
        if lost == self.gps_lost {
            return;
        }
        self.gps_lost = lost;
        if lost && self.autopilot == Autopilot::Px4 {
            if self.kind == VehicleKind::Copter {
                self.px4_gps_lost(now_us);
            }
        } else if lost {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "GPS 1: lost fix");
            if self.kind == VehicleKind::Copter && self.armed && !self.landed {
                if let Some(m) = self.copter_mode() {
                    if m.requires_position() {
                        self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "EKF Failsafe: changed to LAND Mode");
                        self.enter_mode(CopterMode::Land, now_us);
                    }
                }
            }
        } else if self.autopilot == Autopilot::ArduPilot {
            self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "GPS 1: detected as u-blox");
        }
    }

    /// A pilot's RC mode switch: the vehicle changes mode itself, as ArduCopter does (no
    /// STATUSTEXT when it succeeds; "Mode change to X failed: ..." when it cannot).
    pub fn pilot_mode_change(&mut self, mode: CopterMode, now_us: u64) {
        if self.kind != VehicleKind::Copter || self.is_down() {
            return;
        }
        tracing::info!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, mode = mode.name(), "pilot mode switch");
        match self.autopilot {
            Autopilot::ArduPilot => {
                let _ = self.set_mode_number(mode.number(), now_us);
            }
            Autopilot::Px4 => {
                let m = crate::mode::px4::Px4Mode::from_behaviour(mode);
                let _ = self.px4_set_mode(Some(m), false, now_us);
            }
        }
    }

    /// The battery drops to `level` (voltage and remaining capacity fall at once); the
    /// failsafe acts at the next step if the vehicle is armed.
    pub fn battery_fault(&mut self, level: BatteryLevel, now_us: u64) {
        if self.kind != VehicleKind::Copter || level <= self.battery {
            return;
        }
        let _ = now_us;
        self.battery = level;
    }

    /// Every telemetry stream but HEARTBEAT stops (a lost stream-rate setting); a new
    /// SET_MESSAGE_INTERVAL or REQUEST_DATA_STREAM starts what it asks for again.
    pub fn stop_telemetry(&mut self, now_us: u64) {
        if self.is_down() {
            return;
        }
        tracing::info!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, "telemetry streams stopped");
        self.schedule.stop_streams();
    }

    /// Whether the autopilot went down for a reboot since the last call (the transports then
    /// drop its TCP connections and forget its UDP peers, as a restarting SITL process does).
    pub fn take_link_reset(&mut self) -> bool {
        std::mem::take(&mut self.link_reset)
    }

    /// Sets a target's position and velocity (the world does it from `U_T`).
    pub fn place(&mut self, at: Geo, vel_ned: [f64; 3]) {
        let mut p = self.geo_to_ned(at);
        p.z = 0.0;
        self.pos = p;
        self.vel = Vector3::new(vel_ned[0], vel_ned[1], 0.0);
        if self.vel.xy().norm() > 0.05 {
            self.yaw = self.vel.y.atan2(self.vel.x);
        }
    }

    // ---- Output helpers ----

    fn sender(&self) -> Sender {
        Sender { system_id: self.id.sysid, component_id: 1 }
    }

    fn send(&mut self, msg: &MavMessage) {
        let s = self.sender();
        codec::encode(&mut self.outbox.bytes, s, self.sequence, msg);
        self.sequence = self.sequence.wrapping_add(1);
        self.outbox.ends.push(self.outbox.bytes.len());
    }

    fn ack(&mut self, frame: &Frame, command: u16, result: u8) {
        let s = self.sender();
        let ack = Ack { command, result, target_system: frame.system_id, target_component: frame.component_id };
        codec::encode_ack(&mut self.outbox.bytes, s, self.sequence, &ack);
        self.sequence = self.sequence.wrapping_add(1);
        self.outbox.ends.push(self.outbox.bytes.len());
    }

    fn text(&mut self, now_us: u64, severity: MavSeverity, text: &str) {
        tracing::info!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, ?severity, "{text}");
        self.send(&MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity, text: text.into(), id: 0, chunk_seq: 0 }));
    }

    // ---- Time ----

    /// Advances the vehicle by `dt_us` ending at `now_us`: failsafes, guidance, kinematics.
    pub fn update(&mut self, now_us: u64, dt_us: u64) {
        if self.kind == VehicleKind::Target || self.failure == Some(Failure::Silent) {
            return;
        }
        let dt = dt_us as f64 * 1e-6;
        if let Some(until) = self.down_until_us {
            // Rebooting: the motors are stopped, an airborne copter falls.
            self.integrate(None, dt, now_us);
            if now_us >= until {
                self.boot(now_us);
            }
            return;
        }
        self.update_estimator(now_us);
        match self.autopilot {
            Autopilot::ArduPilot => {
                self.check_gcs_failsafe(now_us);
                self.check_battery_failsafe(now_us);
                let desired = self.desired_velocity(now_us);
                self.integrate(desired, dt, now_us);
                self.check_auto_disarm(now_us);
                self.update_arming_report(now_us);
            }
            Autopilot::Px4 => {
                let desired = self.desired_velocity(now_us);
                self.integrate(desired, dt, now_us);
                self.px4_update(now_us);
            }
        }
    }

}

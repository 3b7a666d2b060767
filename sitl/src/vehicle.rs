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
//! at the altitude of the vehicle's start, which is also its home and its EKF origin (the
//! origin of LOCAL_NED). Targets are ground rovers whose position the world sets from the
//! task model's `U_T` ([`crate::target`]); they answer the parameter and stream protocol but
//! refuse flight commands. Positions are converted to WGS84 through the tangent plane at
//! the vehicle's origin ([`swarm_mission::MapFrame`], ECEF-exact).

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
/// ArduCopter 4.5.7, official release, as AUTOPILOT_VERSION encodes it.
const FLIGHT_SW_VERSION: u32 = (4 << 24) | (5 << 16) | (7 << 8) | 255;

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

/// One simulated vehicle.
#[derive(Debug, Clone)]
pub struct Vehicle {
    pub id: VehicleId,
    pub kind: VehicleKind,
    /// The start position: ground level, EKF origin, initial home.
    pub origin: Geo,
    frame: MapFrame,
    home: Vector3<f64>,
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
    /// When the GPS gets its first lock (simulated warm-up), µs.
    gps_lock_us: u64,
    gps_lost: bool,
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
        Vehicle {
            id: init.id,
            kind: init.kind,
            origin: init.origin,
            frame: MapFrame::new(init.origin, [1.0, 1.0]),
            home: Vector3::zeros(),
            pos: Vector3::zeros(),
            vel: Vector3::zeros(),
            accel: Vector3::zeros(),
            yaw: 0.0,
            yaw_target: None,
            yaw_rate: 0.0,
            armed: target,
            landed: true,
            mode: if target { rover::AUTO } else { CopterMode::Stabilize.number() },
            guidance: Guidance::Idle,
            speed_override: None,
            params: init.params,
            gps_lock_us: init.gps_lock_us,
            gps_lost: false,
            failure: None,
            crashed: false,
            last_gcs_heartbeat_us: None,
            gcs_failsafe: false,
            landed_armed_since_us: None,
            schedule: Schedule::new(init.phase_us),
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
    /// NED position from the origin, metres.
    pub fn position_ned(&self) -> [f64; 3] {
        [self.pos.x, self.pos.y, self.pos.z]
    }
    pub fn velocity_ned(&self) -> [f64; 3] {
        [self.vel.x, self.vel.y, self.vel.z]
    }
    /// WGS84 position (altitude AMSL).
    pub fn geo(&self) -> Geo {
        self.ned_to_geo(self.pos)
    }
    pub fn home_geo(&self) -> Geo {
        self.ned_to_geo(self.home)
    }
    fn gps_ok(&self, now_us: u64) -> bool {
        !self.gps_lost && now_us >= self.gps_lock_us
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
        if lost {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "GPS 1: lost fix");
            if self.kind == VehicleKind::Copter && self.armed && !self.landed {
                if let Some(m) = self.copter_mode() {
                    if m.requires_position() {
                        self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "EKF Failsafe: changed to LAND Mode");
                        self.enter_mode(CopterMode::Land, now_us);
                    }
                }
            }
        } else {
            self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "GPS 1: detected as u-blox");
        }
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

    // ---- Input ----

    /// Whether a frame is for this vehicle: addressed to it or to everyone, or not
    /// addressed at all.
    pub fn accepts(&self, frame: &Frame) -> bool {
        match frame.target_system() {
            None | Some(0) => true,
            Some(s) => s == self.id.sysid,
        }
    }

    /// Handles one incoming frame at `now_us`.
    pub fn handle(&mut self, frame: &Frame, now_us: u64) {
        if self.failure == Some(Failure::Silent) || !self.accepts(frame) {
            return;
        }
        if let Payload::Command(c) = &frame.payload {
            if !matches!(c.target_component, 0 | 1) {
                return;
            }
            let result = self.command(frame, c, now_us);
            tracing::debug!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, from = frame.system_id, command = c.command, ?result, "command answered");
            if let Some(r) = result {
                self.ack(frame, c.command, r);
            }
            self.after_command(c, result, now_us);
            return;
        }
        let Payload::Message(msg) = &frame.payload else { return };
        match msg {
            MavMessage::HEARTBEAT(hb) => {
                let my_gcs = self.params.get(pid::SYSID_MYGCS) as u32;
                if hb.mavtype == MavType::MAV_TYPE_GCS || frame.system_id as u32 == my_gcs {
                    self.last_gcs_heartbeat_us = Some(now_us);
                    if self.gcs_failsafe {
                        self.gcs_failsafe = false;
                        self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "GCS Failsafe Cleared");
                    }
                }
            }
            MavMessage::SET_MODE(m) => {
                let r = if m.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) {
                    self.set_mode_number(m.custom_mode, now_us)
                } else {
                    result::FAILED
                };
                self.ack(frame, cmd::DO_SET_MODE, r);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..params::COUNT {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|i| *i < params::COUNT)
                } else {
                    r.param_id.to_str().ok().and_then(params::index_of)
                };
                if let Some(i) = index {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_SET(s) => {
                if let Some(i) = s.param_id.to_str().ok().and_then(params::index_of) {
                    if self.params.set(i, s.param_value).is_some() {
                        self.send_param(i);
                    }
                }
            }
            MavMessage::REQUEST_DATA_STREAM(r) => {
                self.schedule.request_data_stream(r.req_stream_id, r.req_message_rate, r.start_stop != 0, now_us);
            }
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                // A time-sync request: answer with our clock (ns), echoing theirs.
                self.send(&MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: (now_us as i64) * 1000,
                    ts1: t.ts1,
                    target_system: frame.system_id,
                    target_component: frame.component_id,
                }));
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
                // MAVLink FTP is not simulated: NAK every request with FileNotFound, so that a
                // GCS (MAVProxy fetches parameters over FTP first) falls back at once.
                let req = &f.payload;
                let seq = u16::from_le_bytes([req[0], req[1]]).wrapping_add(1);
                let mut p = [0u8; 251];
                p[0..2].copy_from_slice(&seq.to_le_bytes());
                p[2] = req[2]; // session
                p[3] = 129; // NAK
                p[4] = 1; // size
                p[5] = req[3]; // the request's opcode
                p[12] = 10; // FileNotFound
                self.send(&MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                    target_network: 0,
                    target_system: frame.system_id,
                    target_component: frame.component_id,
                    payload: p,
                }));
            }
            MavMessage::MISSION_ITEM_INT(m) => {
                let at = (m.x as f64 / 1e7, m.y as f64 / 1e7);
                self.mission_item(frame, m.current, m.frame, at, m.z, m.mission_type, now_us);
            }
            MavMessage::MISSION_ITEM(m) => {
                let at = (m.x as f64, m.y as f64);
                self.mission_item(frame, m.current, m.frame, at, m.z, m.mission_type, now_us);
            }
            MavMessage::MISSION_REQUEST_LIST(r) => {
                // No stored missions, fences or rally points: an empty list.
                self.send(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 0,
                    target_system: frame.system_id,
                    target_component: frame.component_id,
                    mission_type: r.mission_type,
                    opaque_id: 0,
                }));
            }
            MavMessage::MISSION_COUNT(c) => {
                let result = if c.count == 0 { MavMissionResult::MAV_MISSION_ACCEPTED } else { MavMissionResult::MAV_MISSION_UNSUPPORTED };
                self.mission_ack(frame, result, c.mission_type);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => self.position_target_local(t, now_us),
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(t) => self.position_target_global(t, now_us),
            _ => {}
        }
    }

    fn mission_ack(&mut self, frame: &Frame, result: MavMissionResult, mission_type: MavMissionType) {
        self.send(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: frame.system_id,
            target_component: frame.component_id,
            mavtype: result,
            mission_type,
            opaque_id: 0,
        }));
    }

    /// ArduPilot's "guided goto": a mission item with `current == 2` flies to its position
    /// in GUIDED (MAVProxy's `guided LAT LON ALT`, Mission Planner's "fly to here").
    /// Missions themselves are not simulated.
    #[allow(clippy::too_many_arguments)]
    fn mission_item(&mut self, frame: &Frame, current: u8, mframe: MavFrame, (lat, lon): (f64, f64), z: f32, mt: MavMissionType, now_us: u64) {
        if current != 2 {
            self.mission_ack(frame, MavMissionResult::MAV_MISSION_UNSUPPORTED, mt);
            return;
        }
        let alt = match mframe {
            MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => z as f64,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => self.home_geo().alt + z as f64,
            _ => {
                self.mission_ack(frame, MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME, mt);
                return;
            }
        };
        let ok = lat.is_finite() && lon.is_finite() && alt.is_finite() && lat.abs() <= 90.0 && lon.abs() <= 180.0;
        if !ok {
            self.mission_ack(frame, MavMissionResult::MAV_MISSION_INVALID, mt);
            return;
        }
        if !self.guided_accepts_targets() {
            self.mission_ack(frame, MavMissionResult::MAV_MISSION_ERROR, mt);
            return;
        }
        let mut at = self.geo_to_ned(Geo { lat, lon, alt });
        at.z = at.z.min(0.0);
        self.guidance = Guidance::Position { at, ff: Vector3::zeros() };
        self.yaw_target = None;
        let _ = now_us;
        self.mission_ack(frame, MavMissionResult::MAV_MISSION_ACCEPTED, mt);
    }

    fn send_param(&mut self, i: usize) {
        let d = &params::DEFS[i];
        let msg = MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.params.get(i),
            param_count: params::COUNT as u16,
            param_index: i as u16,
            param_id: d.name.into(),
            param_type: d.kind,
        });
        self.send(&msg);
    }

    /// Messages that follow an ACK (REQUEST_MESSAGE's answer comes after the ACCEPTED).
    fn after_command(&mut self, c: &Command, result: Option<u8>, now_us: u64) {
        if result != Some(result::ACCEPTED) {
            return;
        }
        match c.command {
            cmd::REQUEST_MESSAGE => {
                let id = c.params[0] as u32;
                self.send_requested(id, now_us);
            }
            cmd::REQUEST_AUTOPILOT_CAPABILITIES => self.send_requested(148, now_us),
            cmd::GET_HOME_POSITION => self.send_requested(242, now_us),
            cmd::GET_MESSAGE_INTERVAL => {
                let id = c.params[0] as u32;
                let iv = match self.schedule.message_interval(id) {
                    Some(Some(us)) => us.min(i32::MAX as u64) as i32,
                    Some(None) => -1,
                    None => 0,
                };
                self.send(&MavMessage::MESSAGE_INTERVAL(MESSAGE_INTERVAL_DATA { interval_us: iv, message_id: id as u16 }));
            }
            _ => {}
        }
    }

    fn can_send_on_request(id: u32) -> bool {
        Telemetry::from_message_id(id).is_some() || matches!(id, 148 | 49)
    }

    fn send_requested(&mut self, id: u32, now_us: u64) {
        match id {
            148 => {
                let caps = MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MAVLINK2
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
                    | MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_MISSION_INT;
                let mut uid2 = [0u8; 18];
                uid2[0] = self.id.sysid;
                uid2[1..3].copy_from_slice(&self.id.network.to_le_bytes());
                self.send(&MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                    capabilities: caps,
                    uid: ((self.id.network as u64) << 8) | self.id.sysid as u64,
                    flight_sw_version: FLIGHT_SW_VERSION,
                    middleware_sw_version: 0,
                    os_sw_version: 0,
                    board_version: 0,
                    vendor_id: 0,
                    product_id: 0,
                    flight_custom_version: *b"swarmsit",
                    middleware_custom_version: [0; 8],
                    os_custom_version: [0; 8],
                    uid2,
                }));
            }
            49 => {
                let o = self.origin;
                self.send(&MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude: (o.lat * 1e7).round() as i32,
                    longitude: (o.lon * 1e7).round() as i32,
                    altitude: (o.alt * 1000.0).round() as i32,
                    time_usec: now_us,
                }));
            }
            id => {
                if let Some(t) = Telemetry::from_message_id(id) {
                    self.emit(t, now_us);
                }
            }
        }
    }

    /// Executes a command; `None` means send no ACK (never used for valid commands).
    fn command(&mut self, frame: &Frame, c: &Command, now_us: u64) -> Option<u8> {
        let p = c.params;
        // Commands every vehicle answers the same way.
        match c.command {
            cmd::SET_MESSAGE_INTERVAL => {
                if !p[0].is_finite() || !p[1].is_finite() {
                    return Some(result::DENIED);
                }
                let ok = self.schedule.set_message_interval(p[0] as u32, p[1] as i64, now_us);
                return Some(if ok { result::ACCEPTED } else { result::FAILED });
            }
            cmd::GET_MESSAGE_INTERVAL => {
                return Some(if self.schedule.message_interval(p[0] as u32).is_some() { result::ACCEPTED } else { result::FAILED });
            }
            cmd::REQUEST_MESSAGE => {
                let ok = p[0].is_finite() && p[0] >= 0.0 && Self::can_send_on_request(p[0] as u32);
                return Some(if ok { result::ACCEPTED } else { result::FAILED });
            }
            cmd::REQUEST_AUTOPILOT_CAPABILITIES | cmd::GET_HOME_POSITION => return Some(result::ACCEPTED),
            _ => {}
        }
        if self.kind == VehicleKind::Target {
            // Targets are driven by the task model, not by a GCS.
            return Some(match c.command {
                cmd::DO_SET_MODE | cmd::COMPONENT_ARM_DISARM | cmd::NAV_TAKEOFF | cmd::NAV_LAND | cmd::NAV_RETURN_TO_LAUNCH => {
                    result::DENIED
                }
                _ => result::UNSUPPORTED,
            });
        }
        let _ = frame;
        Some(match c.command {
            cmd::DO_SET_MODE => {
                if !finite(&p[..2]) {
                    result::DENIED
                } else if (p[0] as u32) & 1 != 0 {
                    self.set_mode_number(p[1] as u32, now_us)
                } else {
                    result::FAILED
                }
            }
            cmd::COMPONENT_ARM_DISARM => {
                if p[0] == 1.0 {
                    self.arm(p[1] == ARM_MAGIC_FORCE, now_us)
                } else if p[0] == 0.0 {
                    self.disarm(p[1] == DISARM_MAGIC_FORCE, now_us)
                } else {
                    result::UNSUPPORTED
                }
            }
            cmd::NAV_TAKEOFF => self.takeoff(p[6] as f64, now_us),
            cmd::NAV_LAND => self.set_mode_number(CopterMode::Land.number(), now_us),
            cmd::NAV_RETURN_TO_LAUNCH => self.set_mode_number(CopterMode::Rtl.number(), now_us),
            cmd::DO_CHANGE_SPEED => {
                if p[1].is_finite() && p[1] > 0.0 {
                    self.speed_override = Some((p[1] as f64).min(20.0));
                    result::ACCEPTED
                } else if p[1] == -1.0 {
                    self.speed_override = None;
                    result::ACCEPTED
                } else {
                    result::FAILED
                }
            }
            cmd::CONDITION_YAW => {
                if self.copter_mode() != Some(CopterMode::Guided) || !finite(&p[..4]) {
                    result::FAILED
                } else {
                    let a = (p[0] as f64).to_radians();
                    let target = if p[3] != 0.0 {
                        let dir = if p[2] < 0.0 { -1.0 } else { 1.0 };
                        self.yaw + dir * a
                    } else {
                        a
                    };
                    self.yaw_target = Some(wrap_pi(target));
                    result::ACCEPTED
                }
            }
            cmd::DO_SET_HOME => {
                if p[0] == 1.0 {
                    self.home = self.pos;
                    result::ACCEPTED
                } else if let Some(g) = self.command_geo(c) {
                    self.home = self.geo_to_ned(g);
                    result::ACCEPTED
                } else {
                    result::DENIED
                }
            }
            cmd::DO_REPOSITION => {
                // COMMAND_INT only: x, y are lat, lon * 1e7; z the altitude in its frame.
                match (c.int_xy, self.command_geo(c)) {
                    (Some(_), Some(g)) if self.armed && !self.landed && self.gps_ok(now_us) => {
                        if self.copter_mode() != Some(CopterMode::Guided) {
                            self.enter_mode(CopterMode::Guided, now_us);
                        }
                        self.guidance = Guidance::Position { at: self.geo_to_ned(g), ff: Vector3::zeros() };
                        result::ACCEPTED
                    }
                    (Some(_), Some(_)) => result::FAILED,
                    _ => result::DENIED,
                }
            }
            _ => result::UNSUPPORTED,
        })
    }

    /// The WGS84 point of a DO_SET_HOME / DO_REPOSITION command: COMMAND_INT's integer
    /// x/y and its frame, or COMMAND_LONG's params 5-7 (absolute altitude).
    fn command_geo(&self, c: &Command) -> Option<Geo> {
        let alt = c.params[6] as f64;
        let (lat, lon, frame) = match c.int_xy {
            Some((x, y, frame)) => (x as f64 / 1e7, y as f64 / 1e7, frame),
            None => (c.params[4] as f64, c.params[5] as f64, 0),
        };
        if !(lat.is_finite() && lon.is_finite() && alt.is_finite()) || lat.abs() > 90.0 || lon.abs() > 180.0 {
            return None;
        }
        if lat == 0.0 && lon == 0.0 {
            return None;
        }
        let alt = match frame {
            0 | 5 => alt,
            3 | 6 | 10 | 11 => self.origin.alt + alt,
            _ => return None,
        };
        Some(Geo { lat, lon, alt })
    }

    fn set_mode_number(&mut self, n: u32, now_us: u64) -> u8 {
        match CopterMode::from_number(n) {
            Some(m) if m.is_simulated() => {
                if m.requires_position() && !self.gps_ok(now_us) {
                    self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, &format!("Mode change to {} failed: requires position", m.name()));
                    return result::FAILED;
                }
                if self.crashed && m != CopterMode::Stabilize {
                    return result::FAILED;
                }
                self.enter_mode(m, now_us);
                result::ACCEPTED
            }
            Some(m) => {
                self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, &format!("Mode change to {} failed: not simulated", m.name()));
                result::FAILED
            }
            None => result::FAILED,
        }
    }

    fn enter_mode(&mut self, m: CopterMode, now_us: u64) {
        if self.mode != m.number() {
            tracing::info!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, mode = m.name(), "mode changed");
        }
        self.mode = m.number();
        self.yaw_target = None;
        self.guidance = match m {
            CopterMode::Land => Guidance::Land,
            CopterMode::Rtl => {
                let rtl_alt = self.params.get(pid::RTL_ALT) as f64 / 100.0;
                let down = (self.home.z - rtl_alt).min(self.pos.z);
                Guidance::RtlClimb { down }
            }
            CopterMode::Stabilize => Guidance::Idle,
            CopterMode::AltHold | CopterMode::Loiter | CopterMode::PosHold | CopterMode::Brake | CopterMode::Guided => {
                Guidance::Hold(self.pos)
            }
            _ => Guidance::Hold(self.pos),
        };
    }

    fn arm(&mut self, force: bool, now_us: u64) -> u8 {
        if self.armed {
            return result::ACCEPTED;
        }
        let Some(mode) = self.copter_mode() else { return result::FAILED };
        if self.crashed || self.failure == Some(Failure::Fall) {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Arm: motors failed");
            return result::FAILED;
        }
        if !force {
            if !mode.allows_arming() {
                self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("Arm: Mode not armable ({})", mode.name()));
                return result::FAILED;
            }
            let checks = self.params.get(pid::ARMING_CHECK) != 0.0;
            if (checks || mode.requires_position()) && !self.gps_ok(now_us) {
                self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "PreArm: GPS 1: Bad fix");
                return result::FAILED;
            }
        }
        self.armed = true;
        self.landed_armed_since_us = Some(now_us);
        self.home = self.pos; // ArduPilot sets home at arming
        self.guidance = match mode {
            CopterMode::Stabilize => Guidance::Idle,
            _ => Guidance::Hold(self.pos),
        };
        self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Arming motors");
        result::ACCEPTED
    }

    fn disarm(&mut self, force: bool, now_us: u64) -> u8 {
        if !self.armed {
            return result::ACCEPTED;
        }
        if !self.landed && !force {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Disarm: vehicle is flying");
            return result::FAILED;
        }
        self.do_disarm(now_us);
        result::ACCEPTED
    }

    fn do_disarm(&mut self, now_us: u64) {
        self.armed = false;
        self.landed_armed_since_us = None;
        self.guidance = Guidance::Idle;
        self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Disarming motors");
    }

    fn takeoff(&mut self, alt_m: f64, now_us: u64) -> u8 {
        if self.copter_mode() != Some(CopterMode::Guided) || !self.armed || !self.landed || !alt_m.is_finite() || alt_m <= 0.0 {
            if !self.armed {
                self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, "Takeoff: not armed");
            }
            return result::FAILED;
        }
        let down = self.home.z - alt_m.min(1000.0);
        self.guidance = Guidance::Takeoff { down, at: self.pos };
        self.landed = false;
        self.landed_armed_since_us = None;
        result::ACCEPTED
    }

    fn guided_accepts_targets(&self) -> bool {
        self.kind == VehicleKind::Copter && self.copter_mode() == Some(CopterMode::Guided) && self.armed && !self.landed
    }

    fn position_target_local(&mut self, t: &SET_POSITION_TARGET_LOCAL_NED_DATA, now_us: u64) {
        if !self.guided_accepts_targets() || !finite(&[t.x, t.y, t.z, t.vx, t.vy, t.vz, t.yaw]) {
            return;
        }
        let (p, v) = (Vector3::new(t.x as f64, t.y as f64, t.z as f64), Vector3::new(t.vx as f64, t.vy as f64, t.vz as f64));
        let c = self.yaw.cos();
        let s = self.yaw.sin();
        let body = |v: Vector3<f64>| Vector3::new(v.x * c - v.y * s, v.x * s + v.y * c, v.z);
        let (pos, vel) = match t.coordinate_frame {
            MavFrame::MAV_FRAME_LOCAL_NED => (p, v),
            MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => (self.pos + p, v),
            MavFrame::MAV_FRAME_BODY_NED | MavFrame::MAV_FRAME_BODY_OFFSET_NED => (self.pos + body(p), body(v)),
            _ => return,
        };
        self.apply_target(t.type_mask, pos, vel, t.yaw, now_us);
    }

    fn position_target_global(&mut self, t: &SET_POSITION_TARGET_GLOBAL_INT_DATA, now_us: u64) {
        if !self.guided_accepts_targets() || !finite(&[t.alt, t.vx, t.vy, t.vz, t.yaw]) {
            return;
        }
        let pos_ignored = t.type_mask.bits() & 0b111 != 0;
        let pos = if pos_ignored {
            self.pos
        } else {
            let (lat, lon) = (t.lat_int as f64 / 1e7, t.lon_int as f64 / 1e7);
            if lat.abs() > 90.0 || lon.abs() > 180.0 {
                return;
            }
            let alt = match t.coordinate_frame {
                MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => t.alt as f64,
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
                | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
                | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
                | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => self.origin.alt + t.alt as f64,
                _ => return,
            };
            let p = self.geo_to_ned(Geo { lat, lon, alt });
            // Relative altitudes are relative to home, which may have moved.
            match t.coordinate_frame {
                MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT => {
                    Vector3::new(p.x, p.y, self.home.z - t.alt as f64)
                }
                _ => p,
            }
        };
        let vel = Vector3::new(t.vx as f64, t.vy as f64, t.vz as f64);
        self.apply_target(t.type_mask, pos, vel, t.yaw, now_us);
    }

    /// ArduCopter's GUIDED type_mask rules: any position bit set ignores the position, any
    /// velocity bit the velocity; position, velocity, or both; acceleration-only targets
    /// are not simulated.
    fn apply_target(&mut self, mask: PositionTargetTypemask, pos: Vector3<f64>, vel: Vector3<f64>, yaw: f32, now_us: u64) {
        let bits = mask.bits();
        let pos_ignore = bits & 0b111 != 0;
        let vel_ignore = bits & 0b111000 != 0;
        let yaw_ignore = bits & 1024 != 0;
        // Stay above the ground: a target below it lands at it.
        let clamp = |mut p: Vector3<f64>| {
            p.z = p.z.min(0.0);
            p
        };
        self.guidance = match (pos_ignore, vel_ignore) {
            (false, false) => Guidance::Position { at: clamp(pos), ff: vel },
            (false, true) => Guidance::Position { at: clamp(pos), ff: Vector3::zeros() },
            (true, false) => Guidance::Velocity { v: vel, until_us: now_us + GUIDED_VELOCITY_TIMEOUT_US },
            (true, true) => return,
        };
        if !yaw_ignore {
            self.yaw_target = Some(wrap_pi(yaw as f64));
        } else {
            self.yaw_target = None;
        }
    }

    // ---- Time ----

    /// Advances the vehicle by `dt_us` ending at `now_us`: failsafes, guidance, kinematics.
    pub fn update(&mut self, now_us: u64, dt_us: u64) {
        if self.kind == VehicleKind::Target || self.failure == Some(Failure::Silent) {
            return;
        }
        let dt = dt_us as f64 * 1e-6;
        self.check_gcs_failsafe(now_us);
        let desired = self.desired_velocity(now_us);
        self.integrate(desired, dt, now_us);
        self.check_auto_disarm(now_us);
    }

    fn check_gcs_failsafe(&mut self, now_us: u64) {
        let enable = self.params.get(pid::FS_GCS_ENABLE) as u32;
        let Some(last) = self.last_gcs_heartbeat_us else { return };
        if enable == 0 || self.gcs_failsafe || !self.armed {
            return;
        }
        let timeout_us = (self.params.get(pid::FS_GCS_TIMEOUT) as f64 * 1e6) as u64;
        if now_us.saturating_sub(last) <= timeout_us {
            return;
        }
        self.gcs_failsafe = true;
        tracing::warn!(
            net = self.id.network,
            sysid = self.id.sysid,
            t_ms = now_us / 1000,
            silent_ms = now_us.saturating_sub(last) / 1000,
            "no GCS heartbeat for longer than FS_GCS_TIMEOUT: GCS failsafe"
        );
        if self.landed {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "GCS Failsafe");
            self.do_disarm(now_us);
            return;
        }
        let want = if enable == 5 { CopterMode::Land } else { CopterMode::Rtl };
        let mode = if want == CopterMode::Rtl && !self.gps_ok(now_us) { CopterMode::Land } else { want };
        self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("GCS Failsafe: changed to {} Mode", mode.name()));
        if matches!(self.copter_mode(), Some(CopterMode::Rtl | CopterMode::Land)) {
            return;
        }
        self.enter_mode(mode, now_us);
    }

    fn check_auto_disarm(&mut self, now_us: u64) {
        if !self.armed || !self.landed {
            return;
        }
        let delay = self.params.get(pid::DISARM_DELAY) as u64 * 1_000_000;
        if delay == 0 {
            return;
        }
        let since = *self.landed_armed_since_us.get_or_insert(now_us);
        if now_us.saturating_sub(since) >= delay {
            self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Disarming: landed");
            self.do_disarm(now_us);
        }
    }

    fn horizontal_speed(&self) -> f64 {
        let rtl = self.params.get(pid::RTL_SPEED) as f64 / 100.0;
        if matches!(self.guidance, Guidance::RtlReturn { .. }) && rtl > 0.0 {
            return rtl;
        }
        self.speed_override.unwrap_or_else(|| self.params.m(pid::WPNAV_SPEED))
    }

    /// Velocity toward `at`, braking so as to stop there within the acceleration limits.
    fn approach(&self, at: Vector3<f64>, ff: Vector3<f64>) -> Vector3<f64> {
        let e = at - self.pos;
        let eh = Vector3::new(e.x, e.y, 0.0);
        let dh = eh.norm();
        let ah = self.params.m(pid::WPNAV_ACCEL);
        let vh = if dh > 1e-6 {
            let s = self.horizontal_speed().min((2.0 * ah * dh).sqrt()).min(1.5 * dh);
            eh * (s / dh)
        } else {
            Vector3::zeros()
        };
        let az = self.params.m(pid::WPNAV_ACCEL_Z);
        let dz = e.z.abs();
        let sz = (2.0 * az * dz).sqrt().min(1.5 * dz);
        let vz = if e.z < 0.0 { -sz } else { sz };
        Vector3::new(vh.x + ff.x, vh.y + ff.y, vz + ff.z)
    }

    fn land_speed(&self) -> f64 {
        let height = -self.pos.z; // above the ground, flat at z = 0
        if height > LAND_SLOW_HEIGHT_M {
            self.params.m(pid::WPNAV_SPEED_DN)
        } else {
            self.params.get(pid::LAND_SPEED) as f64 / 100.0
        }
    }

    fn desired_velocity(&mut self, now_us: u64) -> Option<Vector3<f64>> {
        if self.failure == Some(Failure::Fall) || !self.armed {
            return None; // no thrust
        }
        if self.landed && !matches!(self.guidance, Guidance::Takeoff { .. }) {
            return Some(Vector3::zeros());
        }
        Some(match self.guidance {
            Guidance::Hold(at) => self.approach(at, Vector3::zeros()),
            Guidance::Position { at, ff } => self.approach(at, ff),
            Guidance::Velocity { v, until_us } => {
                if now_us > until_us {
                    self.guidance = Guidance::Hold(self.pos);
                    Vector3::zeros()
                } else {
                    v
                }
            }
            Guidance::Takeoff { down, at } => {
                if (self.pos.z - down).abs() < 0.1 {
                    self.guidance = Guidance::Hold(Vector3::new(at.x, at.y, down));
                }
                self.approach(Vector3::new(at.x, at.y, down), Vector3::zeros())
            }
            Guidance::Land => Vector3::new(0.0, 0.0, self.land_speed()),
            Guidance::RtlClimb { down } => {
                if (self.pos.z - down).abs() < 0.1 {
                    self.guidance = Guidance::RtlReturn { down };
                }
                let here = self.pos;
                self.approach(Vector3::new(here.x, here.y, down), Vector3::zeros())
            }
            Guidance::RtlReturn { down } => {
                let goal = Vector3::new(self.home.x, self.home.y, down);
                if (goal - self.pos).xy().norm() < 0.5 && self.vel.xy().norm() < 0.3 {
                    self.guidance = Guidance::Land;
                }
                self.approach(goal, Vector3::zeros())
            }
            Guidance::Idle => {
                // STABILIZE with no pilot: throttle at zero, sink at the landing speed.
                Vector3::new(0.0, 0.0, self.params.get(pid::LAND_SPEED) as f64 / 100.0)
            }
        })
    }

    fn integrate(&mut self, desired: Option<Vector3<f64>>, dt: f64, now_us: u64) {
        let prev = self.vel;
        match desired {
            None => {
                // Free fall (motors off) until the ground.
                if !self.landed {
                    self.vel.z += GRAVITY * dt;
                    self.vel.x *= 1.0 - (0.2 * dt).min(1.0);
                    self.vel.y *= 1.0 - (0.2 * dt).min(1.0);
                }
            }
            Some(mut want) => {
                let sh = self.horizontal_speed().max(self.vel.xy().norm().min(20.0));
                let wh = want.xy().norm();
                if wh > sh {
                    want.x *= sh / wh;
                    want.y *= sh / wh;
                }
                want.z = want.z.clamp(-self.params.m(pid::WPNAV_SPEED_UP), self.params.m(pid::WPNAV_SPEED_DN).max(self.land_speed()));
                let ah = self.params.m(pid::WPNAV_ACCEL) * dt;
                let az = self.params.m(pid::WPNAV_ACCEL_Z).max(2.5) * dt;
                let mut dv = want - self.vel;
                let dvh = dv.xy().norm();
                if dvh > ah {
                    dv.x *= ah / dvh;
                    dv.y *= ah / dvh;
                }
                dv.z = dv.z.clamp(-az, az);
                self.vel += dv;
            }
        }
        self.pos += self.vel * dt;
        self.accel = (self.vel - prev) / dt.max(1e-6);
        // The ground.
        if self.pos.z >= 0.0 {
            self.pos.z = 0.0;
            if !self.landed && self.vel.z >= 0.0 {
                self.touch_down(now_us);
            }
        }
        self.update_yaw(dt);
    }

    fn touch_down(&mut self, now_us: u64) {
        let hard = self.vel.z > 3.0;
        self.landed = true;
        self.vel = Vector3::zeros();
        if self.failure == Some(Failure::Fall) || hard {
            self.crashed = true;
            if self.armed {
                self.text(now_us, MavSeverity::MAV_SEVERITY_EMERGENCY, "Crash: Disarming");
                self.do_disarm(now_us);
            }
            return;
        }
        if !self.armed {
            return;
        }
        match self.copter_mode() {
            Some(CopterMode::Land | CopterMode::Rtl) => {
                self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Land complete");
                self.do_disarm(now_us);
            }
            _ => {
                self.landed_armed_since_us = Some(now_us);
                self.guidance = Guidance::Hold(self.pos);
            }
        }
    }

    fn update_yaw(&mut self, dt: f64) {
        let want = match self.yaw_target {
            Some(y) => Some(y),
            None if self.vel.xy().norm() > 1.0 => Some(self.vel.y.atan2(self.vel.x)),
            None => None,
        };
        let Some(want) = want else {
            self.yaw_rate = 0.0;
            return;
        };
        let err = wrap_pi(want - self.yaw);
        let step = err.clamp(-YAW_RATE_MAX * dt, YAW_RATE_MAX * dt);
        self.yaw = wrap_pi(self.yaw + step);
        self.yaw_rate = step / dt.max(1e-6);
    }

    // ---- Telemetry ----

    /// Sends whatever telemetry is due at `now_us`.
    pub fn emit_due(&mut self, now_us: u64) {
        if self.failure == Some(Failure::Silent) {
            return;
        }
        let mut due = [None; crate::telemetry::ALL.len()];
        let mut n = 0;
        self.schedule.take_due(now_us, |t| {
            due[n] = Some(t);
            n += 1;
        });
        for t in due.iter().flatten() {
            self.emit(*t, now_us);
        }
    }

    fn landed_state(&self) -> MavLandedState {
        match (self.landed, self.guidance) {
            (true, _) => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            (false, Guidance::Takeoff { .. }) => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            (false, Guidance::Land) => MavLandedState::MAV_LANDED_STATE_LANDING,
            _ => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        }
    }

    fn emit(&mut self, t: Telemetry, now_us: u64) {
        let ms = (now_us / 1000) as u32;
        let msg = match t {
            Telemetry::Heartbeat => {
                let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
                let (mavtype, autonomous) = match self.kind {
                    VehicleKind::Copter => {
                        base |= MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED | MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED;
                        (MavType::MAV_TYPE_QUADROTOR, self.copter_mode().is_some_and(|m| m.is_autonomous()))
                    }
                    VehicleKind::Target => (MavType::MAV_TYPE_GROUND_ROVER, true),
                };
                if autonomous {
                    base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED;
                }
                if self.armed {
                    base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
                }
                let status = if self.crashed || self.gcs_failsafe {
                    MavState::MAV_STATE_CRITICAL
                } else if self.armed {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                };
                MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: self.mode,
                    mavtype,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                    base_mode: base,
                    system_status: status,
                    mavlink_version: 3,
                })
            }
            Telemetry::SysStatus => {
                use self::MavSysStatusSensor as S;
                let present = S::MAV_SYS_STATUS_SENSOR_3D_GYRO
                    | S::MAV_SYS_STATUS_SENSOR_3D_ACCEL
                    | S::MAV_SYS_STATUS_SENSOR_3D_MAG
                    | S::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
                    | S::MAV_SYS_STATUS_SENSOR_GPS
                    | S::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                    | S::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                    | S::MAV_SYS_STATUS_SENSOR_YAW_POSITION
                    | S::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                    | S::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
                    | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS;
                let present = present | S::MAV_SYS_STATUS_AHRS | S::MAV_SYS_STATUS_PREARM_CHECK;
                // ArduPilot reports the fence healthy (not breached) even when it has none.
                let mut health = present | S::MAV_SYS_STATUS_GEOFENCE;
                if !self.gps_ok(now_us) {
                    health.remove(S::MAV_SYS_STATUS_SENSOR_GPS | S::MAV_SYS_STATUS_PREARM_CHECK);
                }
                if self.failure.is_some() {
                    health.remove(S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS);
                }
                let flying_s = if self.armed { 1 } else { 0 };
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: present,
                    onboard_control_sensors_enabled: present,
                    onboard_control_sensors_health: health,
                    load: 150,
                    voltage_battery: 12600,
                    current_battery: if flying_s == 1 { 1500 } else { 0 },
                    drop_rate_comm: 0,
                    errors_comm: 0,
                    errors_count1: 0,
                    errors_count2: 0,
                    errors_count3: 0,
                    errors_count4: 0,
                    battery_remaining: 100,
                    onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
                })
            }
            Telemetry::GpsRawInt => {
                let ok = self.gps_ok(now_us);
                let g = self.geo();
                let gs = self.vel.xy().norm();
                let cog = if gs > 0.2 { self.vel.y.atan2(self.vel.x) } else { self.yaw };
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: now_us,
                    lat: if ok { (g.lat * 1e7).round() as i32 } else { 0 },
                    lon: if ok { (g.lon * 1e7).round() as i32 } else { 0 },
                    alt: if ok { (g.alt * 1000.0).round() as i32 } else { 0 },
                    eph: if ok { 121 } else { u16::MAX },
                    epv: if ok { 200 } else { u16::MAX },
                    vel: (gs * 100.0).round().min(65534.0) as u16,
                    cog: (cog.to_degrees().rem_euclid(360.0) * 100.0).round() as u16 % 36000,
                    fix_type: if ok { GpsFixType::GPS_FIX_TYPE_3D_FIX } else { GpsFixType::GPS_FIX_TYPE_NO_FIX },
                    satellites_visible: if ok { 10 } else { 0 },
                    alt_ellipsoid: if ok { (g.alt * 1000.0).round() as i32 } else { 0 },
                    h_acc: if ok { 300 } else { 0 },
                    v_acc: if ok { 500 } else { 0 },
                    vel_acc: if ok { 200 } else { 0 },
                    hdg_acc: 0,
                    yaw: 0,
                })
            }
            Telemetry::GlobalPositionInt => {
                let g = self.geo();
                let home_alt = self.home_geo().alt;
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat: (g.lat * 1e7).round() as i32,
                    lon: (g.lon * 1e7).round() as i32,
                    alt: (g.alt * 1000.0).round() as i32,
                    relative_alt: ((g.alt - home_alt) * 1000.0).round() as i32,
                    vx: (self.vel.x * 100.0).round().clamp(-32767.0, 32767.0) as i16,
                    vy: (self.vel.y * 100.0).round().clamp(-32767.0, 32767.0) as i16,
                    vz: (self.vel.z * 100.0).round().clamp(-32767.0, 32767.0) as i16,
                    hdg: (self.yaw.to_degrees().rem_euclid(360.0) * 100.0).round() as u16 % 36000,
                })
            }
            Telemetry::LocalPositionNed => MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: ms,
                x: self.pos.x as f32,
                y: self.pos.y as f32,
                z: self.pos.z as f32,
                vx: self.vel.x as f32,
                vy: self.vel.y as f32,
                vz: self.vel.z as f32,
            }),
            Telemetry::Attitude => {
                // Tilt from the horizontal acceleration, in the body frame.
                let (c, s) = (self.yaw.cos(), self.yaw.sin());
                let fwd = self.accel.x * c + self.accel.y * s;
                let right = -self.accel.x * s + self.accel.y * c;
                let max = (self.params.get(pid::ANGLE_MAX) as f64 / 100.0).to_radians();
                MavMessage::ATTITUDE(ATTITUDE_DATA {
                    time_boot_ms: ms,
                    roll: (right / GRAVITY).atan().clamp(-max, max) as f32,
                    pitch: (-fwd / GRAVITY).atan().clamp(-max, max) as f32,
                    yaw: self.yaw as f32,
                    rollspeed: 0.0,
                    pitchspeed: 0.0,
                    yawspeed: self.yaw_rate as f32,
                })
            }
            Telemetry::VfrHud => {
                let g = self.geo();
                MavMessage::VFR_HUD(VFR_HUD_DATA {
                    airspeed: self.vel.norm() as f32,
                    groundspeed: self.vel.xy().norm() as f32,
                    alt: g.alt as f32,
                    climb: -self.vel.z as f32,
                    heading: (self.yaw.to_degrees().rem_euclid(360.0)).round() as i16 % 360,
                    throttle: if self.armed && !self.landed { 40 } else { 0 },
                })
            }
            Telemetry::HomePosition => {
                let h = self.home_geo();
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude: (h.lat * 1e7).round() as i32,
                    longitude: (h.lon * 1e7).round() as i32,
                    altitude: (h.alt * 1000.0).round() as i32,
                    x: self.home.x as f32,
                    y: self.home.y as f32,
                    z: self.home.z as f32,
                    q: [1.0, 0.0, 0.0, 0.0],
                    approach_x: 0.0,
                    approach_y: 0.0,
                    approach_z: 0.0,
                    time_usec: now_us,
                })
            }
            Telemetry::ExtendedSysState => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
                landed_state: self.landed_state(),
            }),
            Telemetry::EkfStatusReport => {
                use self::EkfStatusFlags as F;
                let mut flags = F::EKF_ATTITUDE | F::EKF_VELOCITY_VERT | F::EKF_POS_VERT_ABS | F::EKF_POS_VERT_AGL;
                if self.gps_ok(now_us) {
                    flags |= F::EKF_VELOCITY_HORIZ
                        | F::EKF_POS_HORIZ_REL
                        | F::EKF_POS_HORIZ_ABS
                        | F::EKF_PRED_POS_HORIZ_REL
                        | F::EKF_PRED_POS_HORIZ_ABS;
                } else {
                    flags |= F::EKF_CONST_POS_MODE;
                }
                MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA {
                    velocity_variance: 0.02,
                    pos_horiz_variance: 0.01,
                    pos_vert_variance: 0.01,
                    compass_variance: 0.02,
                    terrain_alt_variance: 0.0,
                    flags,
                    airspeed_variance: 0.0,
                })
            }
        };
        self.send(&msg);
    }
}

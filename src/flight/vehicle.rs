//! One vehicle as the controller knows it: its single lifecycle state ([`Phase`]), what it
//! last reported ([`Telemetry`], each item with the time it arrived), its command books, and
//! its record (state history, events, ArduPilot's STATUSTEXTs).
//!
//! Telemetry is only ever *stored* here ([`Vehicle::ingest`]); deciding what it means
//! (lost, relaying, overridden by a pilot) is the supervisor's job ([`super::supervisor`]).

#![allow(deprecated)]

use super::autopilot::{Autopilot, Mode};
use super::command::Tracker;
use bridging::{Action, Point};
use mavlink::dialects::ardupilotmega::*;
use serde::{Serialize, Serializer};
use std::collections::VecDeque;
use swarm_mission::{Geo, VehicleId};
use tokio::time::Instant;

/// The most STATUSTEXTs kept per vehicle (the oldest are dropped first).
pub const MAX_STATUSTEXTS: usize = 200;
/// The most events kept per vehicle.
pub const MAX_EVENTS: usize = 500;
/// Positions implying a faster flight than this (m/s) are ignored.
pub const MAX_PLAUSIBLE_SPEED: f64 = 100.0;

/// What a vehicle is to the swarm: agent `i` (flown) or target `k` (tracked only).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    Agent(usize),
    Target(usize),
}

/// Why an agent is out of the swarm for good (or until the mission's policy takes it back).
#[derive(Debug, Clone, PartialEq)]
pub enum Release {
    /// It left the controller's mode (GUIDED, OFFBOARD) while its link was up, without being
    /// asked: a pilot's mode switch (RC or another ground station). Never fought. `mode` is
    /// the HEARTBEAT's custom_mode, in its autopilot's encoding.
    PilotOverride { mode: u32 },
    /// A failsafe took it out of the controller's mode (GCS failsafe during a link outage,
    /// PX4's offboard loss, battery, ...).
    Failsafe { mode: u32, during_outage: bool, text: Option<String> },
    /// It disarmed while flying the mission.
    Disarmed,
    /// Its autopilot rebooted (its boot clock went back).
    Rebooted,
    /// It reports being on the ground.
    Landed,
    /// It could not launch.
    LaunchFailed(String),
    /// It never got as far as its takeoff (the run ended before its launch: preflight
    /// refused, `--max-duration`; or its launch failed on the ground), and is down: not
    /// "landed", since it never took off.
    NeverTookOff,
}

impl Release {
    /// What happened, with the modes named as `ap` names them.
    pub fn describe(&self, ap: Autopilot) -> String {
        let name = |m: u32| ap.mode_name(m);
        match self {
            Release::PilotOverride { mode } => format!("left {} for {} with the link up: a pilot's override, not fought", ap.control_name(), name(*mode)),
            Release::Failsafe { mode, during_outage, text } => {
                let mut s = format!("failsafe: now in {}", name(*mode));
                if *during_outage {
                    s.push_str(" after a link outage");
                }
                if let Some(t) = text {
                    s.push_str(&format!(" ({t})"));
                }
                s
            }
            Release::Disarmed => "disarmed in flight".into(),
            Release::Rebooted => "its autopilot rebooted".into(),
            Release::Landed => "on the ground".into(),
            Release::LaunchFailed(why) => format!("could not launch: {why}"),
            Release::NeverTookOff => "never took off".into(),
        }
    }
}

/// Why an agent in the swarm is out of the graph for now; it rejoins by itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Suspension {
    /// Nothing heard for the lost timeout.
    Silent,
    /// Heartbeats arrive but positions do not (streams asked for again).
    NoPosition,
}

/// The one lifecycle state of a vehicle.
#[derive(Debug, Clone, PartialEq)]
pub enum Phase {
    /// Never heard.
    Waiting,
    /// Heard, not yet ready to fly (no 3D fix, EKF not using GPS, prearm checks failing).
    Discovered,
    /// Every preflight check passes.
    Ready,
    SettingGuided,
    Arming,
    TakingOff,
    /// In GUIDED, armed, airborne and reporting its position: a relay, in the graph.
    Relaying,
    /// In the swarm but out of the graph until it is heard (or positioned) again.
    Suspended(Suspension),
    /// Taken back after a failsafe (GUIDED requested).
    Resuming,
    /// Out of the swarm: not commanded any more, not in the graph.
    Released(Release),
    /// Its end action was sent; waiting for it to land.
    Ending,
    /// Confirmed on the ground (disarmed or landed, reported after the last command).
    Landed,
}

impl Phase {
    /// The state's name in the report, the logs and the status line.
    pub fn name(&self) -> &'static str {
        match self {
            Phase::Waiting => "waiting",
            Phase::Discovered => "discovered",
            Phase::Ready => "ready",
            Phase::SettingGuided => "setting_guided",
            Phase::Arming => "arming",
            Phase::TakingOff => "taking_off",
            Phase::Relaying => "relaying",
            Phase::Suspended(Suspension::Silent) => "lost",
            Phase::Suspended(Suspension::NoPosition) => "no_position",
            Phase::Resuming => "resuming",
            Phase::Released(Release::PilotOverride { .. }) => "pilot_control",
            Phase::Released(Release::Failsafe { .. }) => "failsafe",
            Phase::Released(Release::Disarmed) => "disarmed",
            Phase::Released(Release::Rebooted) => "rebooted",
            Phase::Released(Release::Landed) => "on_ground",
            Phase::Released(Release::LaunchFailed(_)) => "launch_failed",
            Phase::Released(Release::NeverTookOff) => "never_took_off",
            Phase::Ending => "ending",
            Phase::Landed => "landed",
        }
    }

    /// Whether the vehicle is being launched.
    pub fn launching(&self) -> bool {
        matches!(self, Phase::SettingGuided | Phase::Arming | Phase::TakingOff)
    }

    /// Whether the vehicle is in the swarm (relaying now, or about to be again).
    pub fn in_swarm(&self) -> bool {
        matches!(self, Phase::Relaying | Phase::Suspended(_) | Phase::Resuming)
    }
}

impl Serialize for Phase {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

impl std::fmt::Display for Phase {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What the vehicle last reported, each with when it arrived.
#[derive(Debug, Clone, Default)]
pub struct Telemetry {
    /// Any frame from the vehicle's autopilot.
    pub heard: Option<Instant>,
    pub heartbeat: Option<Instant>,
    /// The last streamed telemetry message (GLOBAL_POSITION_INT, GPS_RAW_INT, SYS_STATUS,
    /// EXTENDED_SYS_STATE, EKF_STATUS_REPORT, ESTIMATOR_STATUS, HOME_POSITION): whether the
    /// streams are on. Not the position alone: PX4 sends no GLOBAL_POSITION_INT before its
    /// estimator has a global position (tens of seconds after a cold boot), while its other
    /// streams go on.
    pub streamed: Option<Instant>,
    /// The autopilot its HEARTBEAT names (`None`: not heard, or one of neither kind).
    pub autopilot: Option<Autopilot>,
    /// HEARTBEAT.autopilot as sent, for the report when it is not the one pinned.
    pub autopilot_raw: Option<MavAutopilot>,
    /// HEARTBEAT.custom_mode, in its autopilot's encoding.
    pub mode: Option<u32>,
    pub armed: bool,
    /// HEARTBEAT.system_status is CRITICAL or EMERGENCY: ArduCopter reports CRITICAL while
    /// any failsafe is active (`vehicle_system_status`), on every heartbeat.
    pub failsafe_state: bool,
    pub fix_3d: bool,
    /// WGS84 position, altitude above home (m), arrival.
    pub position: Option<(Geo, f64, Instant)>,
    pub landed_state: Option<(MavLandedState, Instant)>,
    /// SYS_STATUS's prearm-check health bit, when the autopilot reports it.
    pub prearm_ok: Option<bool>,
    /// EKF_STATUS_REPORT (ArduPilot) or ESTIMATOR_STATUS (PX4): the estimator has an
    /// absolute horizontal position.
    pub ekf_ok: Option<bool>,
    /// When a HOME_POSITION last came (the autopilot sends it once home is set).
    pub home: Option<Instant>,
    /// The autopilot's boot clock (GLOBAL_POSITION_INT.time_boot_ms): a jump back is a reboot.
    pub boot_ms: Option<u32>,
    /// The same clock in ESTIMATOR_STATUS.time_usec (PX4 streams it from boot, before any
    /// position), ms.
    pub estimator_ms: Option<u32>,
    /// Parameters read back (PARAM_VALUE).
    pub params: std::collections::BTreeMap<String, f32>,
    /// The downlink's loss, from the autopilot's sequence numbers.
    pub downlink: LinkQuality,
}

/// A gap in the sequence numbers larger than this is a reboot, a reordering or a second
/// sender, not loss.
pub const MAX_SEQ_GAP: u8 = 64;

/// The share of the autopilot's frames lost on the way, estimated from the gaps in their
/// MAVLink sequence numbers: an exponential average over about the last
/// 1 / [`LinkQuality::SMOOTHING`] frames (a few seconds of telemetry).
#[derive(Debug, Clone, Default)]
pub struct LinkQuality {
    last_seq: Option<u8>,
    /// 0 (every frame came) to 1 (none did).
    pub loss: f64,
}

impl LinkQuality {
    pub const SMOOTHING: f64 = 0.02;

    /// A frame with sequence number `seq` came from the autopilot.
    pub fn observe(&mut self, seq: u8) {
        if let Some(last) = self.last_seq {
            let gap = seq.wrapping_sub(last).wrapping_sub(1);
            if gap <= MAX_SEQ_GAP {
                // `gap` frames missed, then this one received.
                let keep = (1.0 - Self::SMOOTHING).powi(gap as i32);
                self.loss = 1.0 - (1.0 - self.loss) * keep;
                self.loss *= 1.0 - Self::SMOOTHING;
            }
        }
        self.last_seq = Some(seq);
    }
}

impl Telemetry {
    /// Airborne as the autopilot says (EXTENDED_SYS_STATE), or by altitude when it does not.
    pub fn airborne(&self) -> bool {
        match self.landed_state {
            Some((s, _)) => matches!(
                s,
                MavLandedState::MAV_LANDED_STATE_IN_AIR | MavLandedState::MAV_LANDED_STATE_TAKEOFF | MavLandedState::MAV_LANDED_STATE_LANDING
            ),
            None => self.position.is_some_and(|(_, rel, _)| rel > 1.0),
        }
    }
}

/// A STATUSTEXT as the vehicle sent it.
#[derive(Debug, Clone, Serialize)]
pub struct StatusText {
    pub t: f64,
    pub severity: String,
    pub text: String,
    #[serde(skip)]
    pub at: Option<Instant>,
}

pub struct Vehicle {
    pub id: VehicleId,
    pub link: usize,
    pub role: Role,
    pub phase: Phase,
    pub phase_since: Instant,
    pub tel: Telemetry,
    pub cmd: Tracker,
    /// When the telemetry streams were last asked for.
    pub streams_requested: Option<Instant>,
    pub params_requested: bool,
    /// The waypoint the agent was last sent (map coordinates).
    pub waypoint: Option<Point>,
    pub last_action: Action,
    /// The mode the end action asks for (RTL, or LAND once RTL was refused).
    pub end_mode: Mode,
    /// The autopilot the mission pins it to (`autopilot:`), if it does.
    pub pinned: Option<Autopilot>,
    /// When the last position setpoint went to it (PX4's OFFBOARD stream).
    pub setpoint_sent: Option<Instant>,
    /// Where it launched from (its position when the launch began): the stream's setpoint
    /// until it has a waypoint.
    pub launch_point: Option<Geo>,
    pub end_action_acked: bool,
    /// When to ask again after a refused or unanswered end action or ARM.
    pub retry_at: Option<Instant>,
    /// When the current launch step's first request went out (its limit counts from here).
    pub step_started: Option<Instant>,
    /// The last PreArm/Arm STATUSTEXT (named in an arming refusal).
    pub last_prearm_text: Option<String>,
    /// Whether the vehicle was silent (lost) just before the frame being handled.
    pub was_silent: bool,
    /// Its positions stopped while its other telemetry went on (recorded once per outage).
    pub positions_stopped: bool,
    /// Whether it ever relayed (reached the swarm).
    pub reached_swarm: bool,
    pub history: Vec<(f64, Phase)>,
    pub events: Vec<String>,
    pub statustexts: VecDeque<StatusText>,
    /// Positions ignored as implausible jumps.
    pub implausible_positions: u64,
    /// Set when a reboot is seen, until the supervisor has acted on it.
    pub rebooted: bool,
}

impl Vehicle {
    pub fn new(id: VehicleId, link: usize, role: Role, now: Instant) -> Vehicle {
        Vehicle {
            id,
            link,
            role,
            phase: Phase::Waiting,
            phase_since: now,
            tel: Telemetry::default(),
            cmd: Tracker::default(),
            streams_requested: None,
            params_requested: false,
            waypoint: None,
            last_action: Action::HOLD,
            end_mode: Mode::Rtl,
            pinned: None,
            setpoint_sent: None,
            launch_point: None,
            end_action_acked: false,
            retry_at: None,
            step_started: None,
            last_prearm_text: None,
            was_silent: false,
            positions_stopped: false,
            reached_swarm: false,
            history: vec![(0.0, Phase::Waiting)],
            events: Vec::new(),
            statustexts: VecDeque::new(),
            implausible_positions: 0,
            rebooted: false,
        }
    }

    /// "agent 1", "target T2": the role as the report and the summary name it.
    pub fn role_name(&self) -> String {
        match self.role {
            Role::Agent(i) => format!("agent {}", i + 1),
            Role::Target(k) => format!("target T{}", k + 1),
        }
    }

    /// Its autopilot: the one its HEARTBEAT names, else the one the mission pins, else
    /// ArduPilot.
    pub fn ap(&self) -> Autopilot {
        self.tel.autopilot.or(self.pinned).unwrap_or_default()
    }

    /// Whether a vehicle a pilot took over in `pilot_mode` is coming down by itself: the mode
    /// the pilot chose is an RTL or LAND, or the one it flies now is (a failsafe of its own
    /// after the switch: PX4's NAV_DLL_ACT return when the link goes while the pilot holds it).
    pub fn comes_down_after_pilot(&self, pilot_mode: u32) -> bool {
        self.ap().comes_down(pilot_mode) || self.tel.mode.is_some_and(|m| self.ap().comes_down(m))
    }

    /// Whether it is in the controller's mode (GUIDED, OFFBOARD), as its HEARTBEAT says.
    pub fn in_control(&self) -> bool {
        self.ap().in_control(self.tel.mode)
    }

    /// The HEARTBEAT's autopilot when it is not the one the mission pins: the reason the
    /// preflight refuses it.
    pub fn autopilot_mismatch(&self) -> Option<String> {
        let pinned = self.pinned?;
        let raw = self.tel.autopilot_raw?;
        if self.tel.autopilot == Some(pinned) {
            return None;
        }
        let heard = self.tel.autopilot.map_or_else(|| "neither ardupilot nor px4".to_string(), |a| a.name().to_string());
        Some(format!("the mission pins `autopilot: {pinned}` but its HEARTBEAT says {raw:?} ({heard})"))
    }

    pub fn agent(&self) -> Option<usize> {
        match self.role {
            Role::Agent(i) => Some(i),
            Role::Target(_) => None,
        }
    }

    /// Records an event (bounded).
    pub fn event(&mut self, msg: String) {
        if self.events.len() < MAX_EVENTS {
            self.events.push(msg);
        }
    }

    /// Stores what a frame from this vehicle says. `t` is mission time, for the record.
    pub fn ingest(&mut self, component: u8, msg: &MavMessage, now: Instant, t: f64) {
        match msg {
            MavMessage::HEARTBEAT(hb) => {
                // The autopilot's heartbeat only (not a gimbal's, not another GCS's).
                if component != 1 || hb.mavtype == MavType::MAV_TYPE_GCS {
                    return;
                }
                self.tel.heard = Some(now);
                self.tel.heartbeat = Some(now);
                self.tel.autopilot_raw = Some(hb.autopilot);
                self.tel.autopilot = Autopilot::from_heartbeat(hb.autopilot);
                self.tel.mode = Some(hb.custom_mode);
                self.tel.armed = hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                self.tel.failsafe_state = matches!(hb.system_status, MavState::MAV_STATE_CRITICAL | MavState::MAV_STATE_EMERGENCY);
            }
            MavMessage::GLOBAL_POSITION_INT(p) => {
                self.tel.heard = Some(now);
                self.tel.streamed = Some(now);
                let geo = Geo { lat: p.lat as f64 * 1e-7, lon: p.lon as f64 * 1e-7, alt: p.alt as f64 * 1e-3 };
                if geo.lat.abs() <= 90.0 && geo.lon.abs() <= 180.0 && !(p.lat == 0 && p.lon == 0) {
                    if let Some(jump) = self.implausible_jump(geo, p.time_boot_ms) {
                        self.implausible_positions += 1;
                        if self.implausible_positions == 1 {
                            self.event(format!("t={t:.1}s: a position {jump:.0} m from the last one, faster than any copter flies: ignored (and every such one after it)"));
                        }
                        return;
                    }
                    self.tel.position = Some((geo, p.relative_alt as f64 * 1e-3, now));
                }
                self.tel.boot_ms = Some(p.time_boot_ms);
            }
            MavMessage::GPS_RAW_INT(g) => {
                self.tel.heard = Some(now);
                self.tel.streamed = Some(now);
                self.tel.fix_3d = matches!(
                    g.fix_type,
                    GpsFixType::GPS_FIX_TYPE_3D_FIX
                        | GpsFixType::GPS_FIX_TYPE_DGPS
                        | GpsFixType::GPS_FIX_TYPE_RTK_FLOAT
                        | GpsFixType::GPS_FIX_TYPE_RTK_FIXED
                        | GpsFixType::GPS_FIX_TYPE_STATIC
                        | GpsFixType::GPS_FIX_TYPE_PPP
                );
            }
            MavMessage::EXTENDED_SYS_STATE(s) => {
                self.tel.heard = Some(now);
                self.tel.streamed = Some(now);
                self.tel.landed_state = Some((s.landed_state, now));
            }
            MavMessage::SYS_STATUS(s) => {
                self.tel.heard = Some(now);
                self.tel.streamed = Some(now);
                let bit = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
                if s.onboard_control_sensors_present.contains(bit) {
                    self.tel.prearm_ok = Some(s.onboard_control_sensors_health.contains(bit));
                }
            }
            MavMessage::EKF_STATUS_REPORT(e) => {
                self.tel.heard = Some(now);
                self.tel.streamed = Some(now);
                self.tel.ekf_ok = Some(e.flags.contains(EkfStatusFlags::EKF_POS_HORIZ_ABS));
            }
            MavMessage::ESTIMATOR_STATUS(e) => {
                // PX4's estimator: an absolute horizontal position, not dead-reckoning a
                // constant one (what it does without GPS).
                self.tel.heard = Some(now);
                self.tel.streamed = Some(now);
                let f = e.flags;
                self.tel.ekf_ok = Some(f.contains(EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS) && !f.contains(EstimatorStatusFlags::ESTIMATOR_CONST_POS_MODE));
            }
            MavMessage::HOME_POSITION(_) => {
                self.tel.heard = Some(now);
                self.tel.streamed = Some(now);
                self.tel.home = Some(now);
            }
            MavMessage::PARAM_VALUE(p) => {
                let name: String = p.param_id.iter().take_while(|&&c| c != 0).map(|&c| c as char).collect();
                let value = self.ap().param_value(p.param_value, p.param_type);
                if !name.is_empty() && value.is_finite() && self.tel.params.len() < 64 {
                    self.tel.params.insert(name, value);
                }
            }
            MavMessage::STATUSTEXT(st) => {
                let text: String = st.text.iter().take_while(|&&c| c != 0).map(|&c| c as char).collect();
                let text = text.trim().to_string();
                if text.is_empty() {
                    return;
                }
                tracing::info!(vehicle = %self.id, "STATUSTEXT {:?}: {text}", st.severity);
                if self.ap().is_prearm_text(&text) {
                    self.last_prearm_text = Some(text.clone());
                }
                if self.statustexts.len() >= MAX_STATUSTEXTS {
                    self.statustexts.pop_front();
                }
                let severity = format!("{:?}", st.severity).trim_start_matches("MAV_SEVERITY_").to_string();
                self.statustexts.push_back(StatusText { t, severity, text, at: Some(now) });
            }
            _ => {}
        }
    }

    /// The distance (m) of `geo` from the last position if it implies a speed no copter
    /// reaches ([`MAX_PLAUSIBLE_SPEED`], measured on the autopilot's own boot clock), as a
    /// spoofed or corrupted frame would.
    fn implausible_jump(&self, geo: Geo, boot_ms: u32) -> Option<f64> {
        let (last, _, _) = self.tel.position?;
        let last_ms = self.tel.boot_ms?;
        if boot_ms < last_ms {
            return None; // a reboot: nothing to compare with
        }
        let dt = (boot_ms - last_ms) as f64 * 1e-3;
        let dy = (geo.lat - last.lat) * 110_540.0;
        let dx = (geo.lon - last.lon) * 111_320.0 * last.lat.to_radians().cos();
        let d = dx.hypot(dy);
        (d > 50.0 && d > MAX_PLAUSIBLE_SPEED * dt).then_some(d)
    }

    /// The most recent STATUSTEXT that announces a failsafe, if it arrived after `since`.
    pub fn failsafe_text_since(&self, since: Instant) -> Option<String> {
        self.statustexts
            .iter()
            .rev()
            .take_while(|s| s.at.is_some_and(|a| a >= since))
            .find(|s| self.ap().is_failsafe_text(&s.text))
            .map(|s| s.text.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pos(lat: f64, lon: f64, boot_ms: u32) -> MavMessage {
        MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA { lat: (lat * 1e7) as i32, lon: (lon * 1e7) as i32, time_boot_ms: boot_ms, ..Default::default() })
    }

    #[tokio::test(start_paused = true)]
    async fn a_position_jump_no_copter_can_fly_is_ignored_and_reported_once() {
        let now = Instant::now();
        let mut v = Vehicle::new(VehicleId { network: 0, sysid: 1 }, 0, Role::Agent(0), now);
        v.ingest(1, &pos(-35.0, 149.0, 10_000), now, 0.0);
        // 2 km in 100 ms (a spoofed frame), then again.
        v.ingest(1, &pos(-35.018, 149.0, 10_100), now, 0.1);
        v.ingest(1, &pos(-35.018, 149.0, 10_200), now, 0.2);
        assert_eq!(v.tel.position.unwrap().0.lat, -35.0);
        assert_eq!(v.implausible_positions, 2);
        assert_eq!(v.events.len(), 1);
        // 5 m in 1 s is flying.
        v.ingest(1, &pos(-35.000045, 149.0, 11_000), now, 1.0);
        assert!((v.tel.position.unwrap().0.lat + 35.000045).abs() < 1e-9);
    }

    #[test]
    fn downlink_loss_is_estimated_from_sequence_gaps_and_a_restart_is_not_loss() {
        let mut q = LinkQuality::default();
        let mut seq = 0u8;
        for i in 0..2000u32 {
            // Every third frame lost.
            if i % 3 != 2 {
                q.observe(seq);
            }
            seq = seq.wrapping_add(1);
        }
        assert!((q.loss - 1.0 / 3.0).abs() < 0.05, "{}", q.loss);
        let mut clean = LinkQuality::default();
        for s in 0..=255u8 {
            clean.observe(s);
        }
        // A jump of more than MAX_SEQ_GAP (a reboot restarting the count, another sender) is
        // not loss: 255 -> 150 -> 151 -> 40.
        clean.observe(150);
        clean.observe(151);
        clean.observe(40);
        assert!(clean.loss < 1e-9, "{}", clean.loss);
    }
}

//! The PX4 personality: what a copter with [`Autopilot::Px4`] does differently from
//! ArduCopter, read from PX4 v1.15's source (sitl/README.md, "The PX4 personality", names the
//! file each behaviour comes from).
//!
//! * modes: [`Px4Mode`], encoded in HEARTBEAT.custom_mode as `px4_custom_mode.h` does;
//!   DO_SET_MODE takes base mode, main mode and sub mode in params 1-3, SET_MODE the
//!   encoded custom mode; a refused switch is TEMPORARILY_REJECTED (Commander.cpp);
//! * OFFBOARD: entered only while setpoints arrive (SET_POSITION_TARGET_LOCAL_NED or
//!   _GLOBAL_INT addressed to the vehicle, one at most COM_OF_LOSS_T old: what
//!   mavlink_receiver.cpp publishes as offboard_control_mode); left, armed, when none came for
//!   COM_OF_LOSS_T, into COM_OBL_RC_ACT's action (failsafe.cpp: position, altitude and
//!   stabilized need RC, which the SITL never has, so NAV_RCL_ACT's action is taken,
//!   return by default), announced "Failsafe activated" (failsafe/framework.cpp);
//! * arming: COMPONENT_ARM_DISARM in any mode but RTL and LAND, refused
//!   (TEMPORARILY_REJECTED, "Preflight Fail: ..." texts) while the estimator warms up;
//!   "Armed by external command"; disarmed automatically COM_DISARM_LAND s after landing and
//!   COM_DISARM_PRFLT s after an arming that never took off;
//! * NAV_TAKEOFF: AUTO.TAKEOFF to param 7 (AMSL) or MIS_TAKEOFF_ALT above home, at least
//!   that; then AUTO.LOITER. Armed later in AUTO.TAKEOFF, it takes off at arming;
//! * failsafes: data-link loss (NAV_DLL_ACT after COM_DL_LOSS_T of no GCS-type heartbeat,
//!   COM_DLL_EXCEPT), battery (COM_LOW_BAT_ACT), both after COM_FAIL_ACT_T s of Hold; GPS
//!   loss lands;
//! * parameters: [`crate::params::px4`], bytewise-encoded.

use super::*;
use crate::autopilot::Autopilot;
use crate::mode::px4::Px4Mode;
use crate::params::px4::{self as p4, pid as p4id, Px4Params};

/// Seconds of Hold before a delayed failsafe action (PX4's COM_FAIL_ACT_T default).
const FAIL_ACT_T_US: u64 = 5_000_000;
/// The estimator's complaints while it warms up, as a PX4 v1.15.4 SIH SITL sent them.
const ESTIMATOR_WARMUP: [&str; 2] = ["vertical velocity unstable", "horizontal velocity unstable"];

/// PX4's failsafe actions (failsafe/framework.h's Action, reduced to what the SITL flies).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Px4Action {
    None,
    Hold,
    Rtl,
    Land,
    Terminate,
    Disarm,
}

impl Px4Action {
    /// framework.h's order of Action: a larger one overrides a smaller one.
    fn severity(self) -> u8 {
        match self {
            Px4Action::None => 0,
            Px4Action::Hold => 1,
            Px4Action::Rtl => 2,
            Px4Action::Land => 3,
            Px4Action::Disarm => 4,
            Px4Action::Terminate => 5,
        }
    }

    /// NAV_DLL_ACT / NAV_RCL_ACT (fromNavDllOrRclActParam).
    fn from_nav_dll_act(v: i32) -> Px4Action {
        match v {
            1 => Px4Action::Hold,
            2 => Px4Action::Rtl,
            3 => Px4Action::Land,
            5 => Px4Action::Terminate,
            6 => Px4Action::Disarm,
            _ => Px4Action::None,
        }
    }

    /// COM_OBL_RC_ACT without RC (fromOffboardLossActParam, then checkModeFallback: the
    /// manual modes' fallback is NAV_RCL_ACT's action, and a mode that cannot run returns).
    fn from_obl_rc_act(v: i32, nav_rcl_act: i32) -> Px4Action {
        match v {
            3 => Px4Action::Rtl,
            4 => Px4Action::Land,
            5 => Px4Action::Hold,
            6 => Px4Action::Terminate,
            7 => Px4Action::Disarm,
            _ => match Px4Action::from_nav_dll_act(nav_rcl_act) {
                Px4Action::None => Px4Action::Rtl,
                a => a,
            },
        }
    }
}

/// The PX4 personality's own state.
#[derive(Debug, Clone)]
pub(super) struct State {
    pub params: Px4Params,
    pub mode: Px4Mode,
    /// When the last offboard setpoint arrived.
    pub last_setpoint_us: Option<u64>,
    /// A failsafe took the vehicle over (HEARTBEAT CRITICAL) until a mode change or disarm.
    pub failsafe: bool,
    /// An action waiting out COM_FAIL_ACT_T in Hold.
    pub pending: Option<(Px4Action, u64)>,
    pub gcs_lost: bool,
    /// Took off since arming (COM_DISARM_LAND applies, not COM_DISARM_PRFLT).
    pub taken_off: bool,
    /// AUTO.TAKEOFF's altitude, AMSL, while it waits for arming or climbs.
    pub takeoff_alt: Option<f64>,
    /// The preflight failures last reported, and when the next check runs.
    pub reported: Vec<&'static str>,
    pub next_check_us: u64,
    pub battery_acted: BatteryLevel,
    /// A setpoint is lifting the vehicle off in OFFBOARD (between liftoff and settle).
    pub lifted: bool,
    /// The estimator has had a global position since boot: until then PX4 publishes no
    /// vehicle_global_position (EKF2.cpp's PublishGlobalPosition, only while
    /// `global_position_is_valid()`), so its GLOBAL_POSITION_INT stream sends nothing
    /// (streams/GLOBAL_POSITION_INT.hpp sends on an update of that topic only).
    pub global_position: bool,
}

impl State {
    pub(super) fn new(ap: &mut Params) -> State {
        State {
            params: Px4Params::defaults(ap),
            mode: Px4Mode::PosCtl,
            last_setpoint_us: None,
            failsafe: false,
            pending: None,
            gcs_lost: false,
            taken_off: false,
            takeoff_alt: None,
            reported: Vec::new(),
            next_check_us: 0,
            battery_acted: BatteryLevel::Ok,
            lifted: false,
            global_position: false,
        }
    }
}

/// PX4's display names of its modes (mode_util's nav_state_names), for texts.
fn display(m: Px4Mode) -> &'static str {
    match m {
        Px4Mode::Manual => "Manual",
        Px4Mode::AltCtl => "Altitude",
        Px4Mode::PosCtl => "Position",
        Px4Mode::Acro => "Acro",
        Px4Mode::Offboard => "Offboard",
        Px4Mode::Stabilized => "Stabilized",
        Px4Mode::AutoTakeoff => "Takeoff",
        Px4Mode::AutoLoiter => "Hold",
        Px4Mode::AutoMission => "Mission",
        Px4Mode::AutoRtl => "Return",
        Px4Mode::AutoLand => "Land",
    }
}

impl Vehicle {
    pub fn autopilot(&self) -> Autopilot {
        self.autopilot
    }

    /// The PX4 mode (`None` for an ArduPilot vehicle or a target).
    pub fn px4_mode(&self) -> Option<Px4Mode> {
        (self.kind == VehicleKind::Copter && self.autopilot == Autopilot::Px4).then_some(self.px4.mode)
    }

    /// Whether a PX4 failsafe has taken the vehicle over.
    pub fn in_px4_failsafe(&self) -> bool {
        self.px4.failsafe
    }

    /// A PX4 parameter's value by name.
    pub fn px4_param(&self, name: &str) -> Option<f32> {
        p4::index_of(name).map(|i| self.px4.params.get(&self.params, i))
    }

    /// Sets a PX4 parameter by name at start (the config's overrides); false when PX4 has no
    /// parameter of that name.
    pub fn set_px4_param(&mut self, name: &str, value: f32) -> bool {
        self.px4.params.set_named(&mut self.params, name, value).is_some()
    }

    fn p4(&self, index: usize) -> f32 {
        self.px4.params.get(&self.params, index)
    }

    /// HEARTBEAT.custom_mode as this vehicle's autopilot encodes it.
    pub(super) fn heartbeat_custom_mode(&self) -> u32 {
        match (self.autopilot, self.kind) {
            (Autopilot::Px4, VehicleKind::Copter) => self.px4.mode.custom_mode(),
            _ => self.mode,
        }
    }

    pub(super) fn px4_boot(&mut self, now_us: u64) {
        let params = self.px4.params.clone();
        // Fresh state, but the defaults must not overwrite the stored values.
        self.px4 = State::new(&mut self.params.clone());
        // Parameters persist across a reboot.
        self.px4.params = params;
        self.px4.next_check_us = now_us + 1_000_000;
        self.mode = CopterMode::PosHold.number();
    }

    /// Switches to `m` (its behaviour: guidance, the ArduCopter mode number it flies as).
    pub(super) fn px4_enter(&mut self, m: Px4Mode, now_us: u64) {
        if self.px4.mode != m {
            tracing::info!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, mode = m.name(), "PX4 mode changed");
        }
        self.px4.mode = m;
        self.px4.pending = None;
        if m != Px4Mode::AutoTakeoff {
            self.px4.takeoff_alt = None;
        }
        if let Some(b) = m.behaviour() {
            self.enter_mode(b, now_us);
        }
    }

    fn px4_offboard_signal(&self, now_us: u64) -> bool {
        let loss_us = (self.p4(p4id::COM_OF_LOSS_T).max(0.0) as f64 * 1e6) as u64;
        self.px4.last_setpoint_us.is_some_and(|t| now_us.saturating_sub(t) <= loss_us)
    }

    /// A mode change asked for by a GCS or a pilot (the user's intention): refused as
    /// Commander refuses it (TEMPORARILY_REJECTED), a failsafe cleared when accepted.
    pub(super) fn px4_set_mode(&mut self, m: Option<Px4Mode>, from_gcs_component_190: bool, now_us: u64) -> u8 {
        let Some(m) = m else {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Unsupported auto mode");
            return result::TEMPORARILY_REJECTED;
        };
        let can_run = m.behaviour().is_some()
            && !self.crashed
            && (!m.requires_position() || self.position_ok(now_us))
            && (m != Px4Mode::Offboard || self.px4_offboard_signal(now_us))
            && (m != Px4Mode::AutoRtl || self.home_set);
        if !can_run {
            if from_gcs_component_190 {
                self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("Switching to {} is currently not possible", display(m)));
            }
            return result::TEMPORARILY_REJECTED;
        }
        self.px4.failsafe = false;
        match m {
            Px4Mode::AutoTakeoff => return self.px4_takeoff(f32::NAN, now_us),
            Px4Mode::Offboard => {
                // Hold where it is until the next setpoint steers it.
                self.px4_enter(m, now_us);
            }
            _ => self.px4_enter(m, now_us),
        }
        result::ACCEPTED
    }

    /// MAV_CMD_NAV_TAKEOFF / a switch to AUTO.TAKEOFF: param 7 is the altitude AMSL
    /// (navigator's takeoff.cpp: never below MIS_TAKEOFF_ALT above home).
    pub(super) fn px4_takeoff(&mut self, alt_amsl: f32, now_us: u64) -> u8 {
        if !self.position_ok(now_us) || !self.home_set || self.crashed {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Switching to Takeoff is currently not possible");
            return result::TEMPORARILY_REJECTED;
        }
        let min_alt = self.home_geo().alt + self.p4(p4id::MIS_TAKEOFF_ALT) as f64;
        let alt = if alt_amsl.is_finite() {
            let a = alt_amsl as f64;
            if a < min_alt - 0.1 {
                self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("Using minimum takeoff altitude: {:.2} m", self.p4(p4id::MIS_TAKEOFF_ALT)));
            }
            a.max(min_alt)
        } else {
            self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, &format!("Using minimum takeoff altitude: {:.2} m", self.p4(p4id::MIS_TAKEOFF_ALT)));
            min_alt
        };
        self.px4.failsafe = false;
        self.px4_enter(Px4Mode::AutoTakeoff, now_us);
        self.px4.takeoff_alt = Some(alt.min(self.origin.alt + 1000.0));
        if self.armed {
            self.px4_start_takeoff(now_us);
        }
        result::ACCEPTED
    }

    fn px4_start_takeoff(&mut self, now_us: u64) {
        let Some(alt) = self.px4.takeoff_alt else { return };
        let down = self.origin.alt - alt;
        if self.landed {
            self.guidance = Guidance::Takeoff { down, at: self.pos };
            self.landed = false;
            self.landed_armed_since_us = None;
            self.px4.taken_off = true;
            tracing::info!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, alt, "PX4 takeoff");
        } else {
            self.guidance = Guidance::Position { at: Vector3::new(self.pos.x, self.pos.y, down), ff: Vector3::zeros() };
        }
    }

    /// What stops an arm now, as PX4's health and arming checks word it (after
    /// "Preflight Fail: "); empty when it may arm.
    pub fn px4_preflight_failures(&self, now_us: u64) -> Vec<&'static str> {
        let mut f = Vec::new();
        let ready_us = (self.params.get(pid::SIM_EKF_READY_S) as f64 * 1e6) as u64;
        if self.since_boot(now_us) < ready_us {
            f.extend(ESTIMATOR_WARMUP);
        } else if !self.gps_ok(now_us) {
            f.push("GPS fix too low");
        }
        if self.battery != BatteryLevel::Ok {
            f.push("low battery");
        }
        f
    }

    pub(super) fn px4_arm(&mut self, now_us: u64) -> u8 {
        if self.armed {
            return result::ACCEPTED;
        }
        if self.crashed || self.failure == Some(Failure::Fall) {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Preflight Fail: motor failure");
            return result::TEMPORARILY_REJECTED;
        }
        // Commander runs the checks for every external arm request, forced or not.
        let failures = self.px4_preflight_failures(now_us);
        if !failures.is_empty() {
            for f in failures {
                self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("Preflight Fail: {f}"));
            }
            return result::TEMPORARILY_REJECTED;
        }
        let mode = self.px4.mode;
        if !mode.allows_arming() || (mode.requires_position() && !self.position_ok(now_us)) {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("Preflight Fail: {} mode not available", display(mode)));
            return result::TEMPORARILY_REJECTED;
        }
        self.armed = true;
        self.px4.taken_off = false;
        self.px4.battery_acted = BatteryLevel::Ok;
        self.landed_armed_since_us = Some(now_us);
        if self.position_ok(now_us) {
            // COM_HOME_EN: home where it arms.
            self.home = self.pos;
            self.home_set = true;
        }
        self.guidance = match mode.behaviour() {
            Some(CopterMode::Stabilize) => Guidance::Idle,
            _ => Guidance::Hold(self.pos),
        };
        self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Armed by external command");
        if mode == Px4Mode::AutoTakeoff {
            self.px4_start_takeoff(now_us);
        }
        result::ACCEPTED
    }

    pub(super) fn px4_disarm(&mut self, forced: bool, now_us: u64) -> u8 {
        if !self.armed {
            return result::ACCEPTED;
        }
        if !self.landed && !forced {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Disarming denied: not landed");
            return result::TEMPORARILY_REJECTED;
        }
        self.px4_disarm_by("external command", now_us);
        result::ACCEPTED
    }

    pub(super) fn px4_disarm_by(&mut self, reason: &str, now_us: u64) {
        self.armed = false;
        self.landed_armed_since_us = None;
        self.guidance = Guidance::Idle;
        self.px4.failsafe = false;
        self.px4.pending = None;
        self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, &format!("Disarmed by {reason}"));
    }

    /// The commands PX4 answers differently; `None`: answered as ArduPilot does.
    pub(super) fn px4_command(&mut self, frame: &Frame, c: &Command, now_us: u64) -> Option<u8> {
        let p = c.params;
        Some(match c.command {
            cmd::DO_SET_MODE => {
                if !finite(&p[..3]) {
                    return Some(result::DENIED);
                }
                let base = p[0] as u32;
                let mode = if base & 1 != 0 {
                    Px4Mode::from_main_sub(p[1] as u8, p[2] as u8)
                } else {
                    // Base-mode only: AUTO flag -> mission, manual input + guided -> position.
                    Some(if base & 4 != 0 { Px4Mode::AutoMission } else if base & 8 != 0 { Px4Mode::PosCtl } else { Px4Mode::Manual })
                };
                self.px4_set_mode(mode, frame.component_id == 190, now_us)
            }
            cmd::COMPONENT_ARM_DISARM => match p[0].round() {
                1.0 => self.px4_arm(now_us),
                0.0 => self.px4_disarm(p[1].round() == 21196.0, now_us),
                _ => {
                    self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("Unsupported ARM_DISARM param: {:.3}", p[0]));
                    result::UNSUPPORTED
                }
            },
            cmd::NAV_TAKEOFF => self.px4_takeoff(p[6], now_us),
            cmd::NAV_LAND => {
                let r = self.px4_set_mode(Some(Px4Mode::AutoLand), true, now_us);
                if r == result::ACCEPTED {
                    self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Landing at current position");
                }
                r
            }
            cmd::NAV_RETURN_TO_LAUNCH => {
                let r = self.px4_set_mode(Some(Px4Mode::AutoRtl), true, now_us);
                if r == result::ACCEPTED {
                    self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Returning to launch");
                }
                r
            }
            cmd::DO_REPOSITION => {
                // Commander switches to AUTO.LOITER (param2 bit 0 asks for the switch);
                // navigator flies to the point.
                let switch = (p[1] as u32) & 1 != 0 && (p[1] as u32) & !1 == 0;
                match (switch, self.command_geo(c)) {
                    (false, _) => result::UNSUPPORTED,
                    (true, Some(g)) if self.armed && !self.landed && self.position_ok(now_us) => {
                        self.px4_enter(Px4Mode::AutoLoiter, now_us);
                        self.px4.failsafe = false;
                        self.guidance = Guidance::Position { at: self.geo_to_ned(g), ff: Vector3::zeros() };
                        result::ACCEPTED
                    }
                    _ => result::TEMPORARILY_REJECTED,
                }
            }
            _ => return None,
        })
    }

    /// Messages PX4 treats differently; returns false for those handled as ArduPilot does.
    pub(super) fn px4_message(&mut self, frame: &Frame, msg: &MavMessage, now_us: u64) -> bool {
        match msg {
            // PX4's data link is any GCS's heartbeat (telemetry_status' heartbeat_type_gcs).
            MavMessage::HEARTBEAT(h) => {
                if h.mavtype == MavType::MAV_TYPE_GCS {
                    self.last_gcs_heartbeat_us = Some(now_us);
                }
            }
            MavMessage::SET_MODE(m) => {
                let r = if m.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) {
                    self.px4_set_mode(Px4Mode::from_custom_mode(m.custom_mode), frame.component_id == 190, now_us)
                } else {
                    result::TEMPORARILY_REJECTED
                };
                self.ack(frame, cmd::DO_SET_MODE, r);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..p4::COUNT {
                    self.px4_send_param(i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|i| *i < p4::COUNT)
                } else {
                    r.param_id.to_str().ok().map(|s| s.trim_end_matches('\0')).and_then(p4::index_of)
                };
                if let Some(i) = index {
                    self.px4_send_param(i);
                }
            }
            MavMessage::PARAM_SET(s) => {
                if let Some(i) = s.param_id.to_str().ok().map(|s| s.trim_end_matches('\0')).and_then(p4::index_of) {
                    let v = p4::decode(p4::DEFS[i].kind, s.param_value);
                    if self.px4.params.set(&mut self.params, i, v).is_some() {
                        self.px4_send_param(i);
                    }
                }
            }
            // PX4 streams by default and does not take REQUEST_DATA_STREAM.
            MavMessage::REQUEST_DATA_STREAM(_) => {}
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => {
                if (t.target_system == 0 || t.target_system == self.id.sysid) && finite(&[t.x, t.y, t.z, t.vx, t.vy, t.vz, t.yaw]) {
                    self.px4.last_setpoint_us = Some(now_us);
                    // Outside OFFBOARD a setpoint only feeds the stream.
                    if self.px4.mode == Px4Mode::Offboard {
                        self.px4_offboard_liftoff(now_us);
                        self.position_target_local(t, now_us);
                        self.px4_offboard_settle();
                    }
                }
            }
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(t) => {
                if (t.target_system == 0 || t.target_system == self.id.sysid) && finite(&[t.alt, t.vx, t.vy, t.vz, t.yaw]) {
                    self.px4.last_setpoint_us = Some(now_us);
                    if self.px4.mode == Px4Mode::Offboard {
                        self.px4_offboard_liftoff(now_us);
                        self.position_target_global(t, now_us);
                        self.px4_offboard_settle();
                    }
                }
            }
            MavMessage::SET_ATTITUDE_TARGET(t) => {
                // Counts as an offboard setpoint (the stream is what OFFBOARD needs); the
                // attitude itself is not simulated.
                if t.target_system == 0 || t.target_system == self.id.sysid {
                    self.px4.last_setpoint_us = Some(now_us);
                }
            }
            _ => return false,
        }
        true
    }

    /// In OFFBOARD, armed on the ground, a setpoint may lift the vehicle off: let the target
    /// through, then [`Self::px4_offboard_settle`] puts it back down if it was not upward.
    fn px4_offboard_liftoff(&mut self, now_us: u64) {
        if self.px4.mode == Px4Mode::Offboard && self.armed && self.landed {
            self.landed = false;
            self.px4.taken_off = true;
            let _ = now_us;
            self.px4.takeoff_alt = None;
            self.landed_armed_since_us = None;
            self.guidance = Guidance::Hold(self.pos);
            // So that settle knows this setpoint's landing state was lifted.
            self.px4.lifted = true;
        }
    }

    fn px4_offboard_settle(&mut self) {
        if !std::mem::take(&mut self.px4.lifted) {
            return;
        }
        let up = match self.guidance {
            Guidance::Position { at, ff } => at.z < self.pos.z - 0.3 || ff.z < -0.1,
            Guidance::Velocity { v, .. } => v.z < -0.1,
            _ => false,
        };
        if !up {
            self.landed = true;
            self.guidance = Guidance::Hold(self.pos);
        }
    }

    pub(super) fn px4_send_param(&mut self, i: usize) {
        let d = &p4::DEFS[i];
        let value = self.px4.params.get(&self.params, i);
        let msg = MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: p4::encode(d.kind, value),
            param_count: p4::COUNT as u16,
            param_index: i as u16,
            param_id: d.name.into(),
            param_type: d.kind,
        });
        self.send(&msg);
    }

    /// PX4's failsafe action, now.
    fn px4_act(&mut self, action: Px4Action, now_us: u64) {
        tracing::warn!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, ?action, "PX4 failsafe action");
        self.px4.pending = None;
        match action {
            Px4Action::None => return,
            Px4Action::Hold => self.px4_enter(Px4Mode::AutoLoiter, now_us),
            Px4Action::Rtl if self.position_ok(now_us) && self.home_set => self.px4_enter(Px4Mode::AutoRtl, now_us),
            Px4Action::Rtl | Px4Action::Land => self.px4_enter(Px4Mode::AutoLand, now_us),
            Px4Action::Terminate | Px4Action::Disarm => {
                // Motors off wherever it is.
                self.px4_disarm_by("failsafe", now_us);
                return;
            }
        }
        self.px4.failsafe = true;
    }

    /// The failsafe action in force: the one waiting out its Hold, or the one flown.
    fn px4_failsafe_action(&self) -> Option<Px4Action> {
        if !self.px4.failsafe {
            return None;
        }
        if let Some((a, _)) = self.px4.pending {
            return Some(a);
        }
        match self.px4.mode {
            Px4Mode::AutoRtl => Some(Px4Action::Rtl),
            Px4Mode::AutoLand => Some(Px4Action::Land),
            Px4Mode::AutoLoiter => Some(Px4Action::Hold),
            _ => None,
        }
    }

    /// A failsafe whose action waits COM_FAIL_ACT_T in Hold (UserTakeoverAllowed::Auto).
    /// Under a failsafe already in force the more severe action wins (framework.cpp takes
    /// the largest Action, framework.h's order, of all active conditions): an action no more severe than the one
    /// flown changes nothing, a more severe one is taken at once.
    fn px4_act_delayed(&mut self, action: Px4Action, now_us: u64) {
        if action == Px4Action::None {
            return;
        }
        if let Some(current) = self.px4_failsafe_action() {
            if action.severity() > current.severity() {
                self.px4_act(action, now_us);
            }
            return;
        }
        self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("Failsafe activated: entering Hold for {} seconds", FAIL_ACT_T_US / 1_000_000));
        if self.px4.mode != Px4Mode::AutoLoiter {
            self.px4_enter(Px4Mode::AutoLoiter, now_us);
        }
        self.px4.failsafe = true;
        self.px4.pending = Some((action, now_us + FAIL_ACT_T_US));
    }

    /// Once per step, for a PX4 copter: keeps the PX4 mode in step with what the shared code
    /// did, then OFFBOARD loss, data-link loss, battery, takeoff completion, auto-disarm and the
    /// preflight report.
    pub(super) fn px4_update(&mut self, now_us: u64) {
        // A shared path (GPS loss) changed the flown behaviour: follow it.
        if self.px4.mode.behaviour() != self.copter_mode() {
            if let Some(m) = self.copter_mode() {
                self.px4.mode = Px4Mode::from_behaviour(m);
            }
        }
        // AUTO.TAKEOFF reached its altitude: AUTO.LOITER.
        if self.px4.mode == Px4Mode::AutoTakeoff && self.armed && !self.landed && matches!(self.guidance, Guidance::Hold(_)) {
            self.px4_enter(Px4Mode::AutoLoiter, now_us);
            self.guidance = Guidance::Hold(self.pos);
        }
        if let Some((action, at)) = self.px4.pending {
            if now_us >= at {
                self.px4_act(action, now_us);
            }
        }
        // OFFBOARD without setpoints for COM_OF_LOSS_T (checkModeFallback).
        if self.px4.mode == Px4Mode::Offboard && self.armed && !self.px4_offboard_signal(now_us) {
            tracing::warn!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, "no offboard setpoint for COM_OF_LOSS_T: offboard lost");
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Failsafe activated");
            let a = Px4Action::from_obl_rc_act(self.p4(p4id::COM_OBL_RC_ACT) as i32, self.p4(p4id::NAV_RCL_ACT) as i32);
            self.px4_act(a, now_us);
            if self.armed {
                self.px4.failsafe = true;
            }
        }
        self.px4_check_data_link(now_us);
        self.px4_check_battery(now_us);
        self.px4_check_auto_disarm(now_us);
        self.px4_report_preflight(now_us);
    }

    fn px4_check_data_link(&mut self, now_us: u64) {
        let Some(last) = self.last_gcs_heartbeat_us else { return };
        let timeout_us = (self.p4(p4id::COM_DL_LOSS_T).max(0.0) as u64) * 1_000_000;
        let lost = now_us.saturating_sub(last) > timeout_us;
        if lost == self.px4.gcs_lost {
            return;
        }
        self.px4.gcs_lost = lost;
        if !lost {
            self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Data link regained");
            return;
        }
        self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Connection to ground station lost");
        let act = Px4Action::from_nav_dll_act(self.p4(p4id::NAV_DLL_ACT) as i32);
        let except = self.p4(p4id::COM_DLL_EXCEPT) as i32;
        let excepted = match self.px4.mode {
            Px4Mode::AutoMission => except & 1 != 0,
            Px4Mode::AutoLoiter | Px4Mode::AutoTakeoff | Px4Mode::AutoRtl => except & 2 != 0,
            Px4Mode::Offboard => except & 4 != 0,
            Px4Mode::AutoLand => true,
            _ => false,
        };
        if !self.armed || excepted || act == Px4Action::None {
            return;
        }
        tracing::warn!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, "no GCS heartbeat for COM_DL_LOSS_T: data link lost");
        if self.landed {
            self.px4_disarm_by("failsafe", now_us);
        } else {
            self.px4_act_delayed(act, now_us);
        }
    }

    fn px4_check_battery(&mut self, now_us: u64) {
        if !self.armed || self.battery <= self.px4.battery_acted {
            return;
        }
        self.px4.battery_acted = self.battery;
        let act = self.p4(p4id::COM_LOW_BAT_ACT) as i32;
        let action = match self.battery {
            BatteryLevel::Low => {
                self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, "Low battery level, return advised");
                Px4Action::None
            }
            _ => {
                let action = match act {
                    2 => Px4Action::Land,
                    1 | 3 => Px4Action::Rtl,
                    _ => Px4Action::None,
                };
                // framework.cpp's notifyUser: "Critical battery level, land now" is the
                // warning of COM_LOW_BAT_ACT 0 (Action::Warn); an action is announced
                // "Failsafe activated: entering Hold for N seconds" (px4_act_delayed).
                if action == Px4Action::None {
                    self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Critical battery level, land now");
                }
                action
            }
        };
        if self.landed && action != Px4Action::None {
            self.px4_disarm_by("failsafe", now_us);
        } else {
            self.px4_act_delayed(action, now_us);
        }
    }

    fn px4_check_auto_disarm(&mut self, now_us: u64) {
        if !self.armed || !self.landed {
            return;
        }
        let (delay_s, reason) = if self.px4.taken_off {
            (self.p4(p4id::COM_DISARM_LAND), "landing")
        } else {
            (self.p4(p4id::COM_DISARM_PRFLT), "auto preflight disarming")
        };
        if delay_s <= 0.0 {
            return;
        }
        let since = *self.landed_armed_since_us.get_or_insert(now_us);
        if now_us.saturating_sub(since) >= (delay_s as f64 * 1e6) as u64 {
            self.px4_disarm_by(reason, now_us);
        }
    }

    /// At 1 Hz while disarmed: the health report's "Preflight Fail: ..." texts, whenever the
    /// set of failures changes (and so right after boot).
    fn px4_report_preflight(&mut self, now_us: u64) {
        if now_us < self.px4.next_check_us {
            return;
        }
        self.px4.next_check_us = now_us + 1_000_000;
        if self.armed {
            return;
        }
        let failures = self.px4_preflight_failures(now_us);
        if failures == self.px4.reported {
            return;
        }
        for f in &failures {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("Preflight Fail: {f}"));
        }
        self.px4.reported = failures;
    }

    /// The touch-down of a PX4 copter: landed, armed, the land detector's auto-disarm follows
    /// (COM_DISARM_LAND).
    pub(super) fn px4_touch_down(&mut self, now_us: u64) {
        self.landed_armed_since_us = Some(now_us);
        self.guidance = Guidance::Hold(self.pos);
    }

    /// GPS lost in flight: a position mode cannot run, the vehicle descends (checkModeFallback
    /// ends in Land/Descend without a position).
    pub(super) fn px4_gps_lost(&mut self, now_us: u64) {
        if self.armed && !self.landed && self.px4.mode.requires_position() {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Failsafe activated");
            self.px4_enter(Px4Mode::AutoLand, now_us);
            self.px4.failsafe = true;
        }
    }

    /// HEARTBEAT.base_mode for a PX4 copter (mavlink_messages' get_mavlink_navigation_mode).
    pub(super) fn px4_base_mode(&self) -> MavModeFlag {
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        let m = self.px4.mode;
        if m.is_autonomous() {
            base |= MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
        } else {
            base |= MavModeFlag::MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED;
            if m == Px4Mode::PosCtl {
                base |= MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED;
            }
        }
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        base
    }

    /// ESTIMATOR_STATUS, as PX4 streams it: flags from the estimator's state.
    pub(super) fn px4_estimator_status(&self, now_us: u64) -> MavMessage {
        use self::EstimatorStatusFlags as F;
        let mut flags = F::ESTIMATOR_ATTITUDE | F::ESTIMATOR_VELOCITY_VERT | F::ESTIMATOR_POS_VERT_ABS;
        let ok = self.position_ok(now_us);
        if ok {
            flags |= F::ESTIMATOR_VELOCITY_HORIZ
                | F::ESTIMATOR_POS_HORIZ_REL
                | F::ESTIMATOR_POS_HORIZ_ABS
                | F::ESTIMATOR_PRED_POS_HORIZ_REL
                | F::ESTIMATOR_PRED_POS_HORIZ_ABS;
        } else {
            flags |= F::ESTIMATOR_CONST_POS_MODE;
        }
        let ratio = if ok { 0.1 } else { 1.5 };
        MavMessage::ESTIMATOR_STATUS(ESTIMATOR_STATUS_DATA {
            time_usec: self.since_boot(now_us),
            vel_ratio: ratio,
            pos_horiz_ratio: ratio,
            pos_vert_ratio: 0.1,
            mag_ratio: 0.1,
            hagl_ratio: 0.0,
            tas_ratio: 0.0,
            pos_horiz_accuracy: if ok { 0.5 } else { 100.0 },
            pos_vert_accuracy: 0.5,
            flags,
        })
    }
}

//! Everything that differs between the autopilots the controller flies: [`Autopilot`], one
//! value per firmware, read from each vehicle's HEARTBEAT.autopilot (ArduPilot 3, PX4 12).
//!
//! The supervisor and the hub are autopilot-neutral: they ask for a [`Mode`] by what it
//! does (the controller's own [`Mode::Control`], [`Mode::Rtl`], [`Mode::Land`]) and this
//! module turns it into the firmware's numbers, and back; it also says how a vehicle is
//! launched, which STATUSTEXTs are its arming refusals and failsafes, which parameters the
//! GCS-failsafe check reads, and how parameter values are encoded.
//!
//! * **ArduPilot** (ArduCopter): custom modes GUIDED 4, RTL 6, LAND 9 (SMART_RTL 21 comes
//!   down too); DO_SET_MODE param 2 is the mode; NAV_TAKEOFF's param 7 is the altitude above
//!   home; refusals are "PreArm:"/"Arm:" texts; the GCS failsafe is FS_GCS_ENABLE with
//!   MAV_GCS_SYSID (4.7) or SYSID_MYGCS; parameter values are C-cast floats.
//! * **PX4**: `px4_custom_mode.h`'s encoding, main mode in byte 2 and sub mode in byte 3 of
//!   custom_mode (OFFBOARD main 6; AUTO main 4 with TAKEOFF 2, LOITER 3, RTL 5, LAND 6);
//!   DO_SET_MODE takes base mode 1 (custom mode enabled), main and sub mode in params 1-3
//!   (Commander.cpp's handle_command). The controller's mode is OFFBOARD, which PX4 enters
//!   only while a setpoint stream arrives and leaves after COM_OF_LOSS_T without one: the hub
//!   streams SET_POSITION_TARGET_GLOBAL_INT to every PX4 agent ([`Autopilot::streams_setpoints`]),
//!   and the takeoff is that stream's setpoint at the agent's altitude, flown in OFFBOARD once
//!   armed (PX4's offboard guide: stream, switch, arm), not NAV_TAKEOFF (which would switch
//!   to AUTO.TAKEOFF, out of OFFBOARD). Refusals are "Preflight Fail: ..." texts
//!   (health_and_arming_checks); the estimator's state is ESTIMATOR_STATUS; the parameters
//!   checked are NAV_DLL_ACT, COM_OF_LOSS_T, COM_OBL_RC_ACT and COM_RCL_EXCEPT; integer
//!   parameter values are sent bytewise (the integer's bits in the float).

#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavParamType};

/// The autopilot firmware of a vehicle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Autopilot {
    /// ArduCopter (and what the controller assumes of an autopilot that names neither).
    #[default]
    ArduPilot,
    Px4,
}

/// A mode the controller asks for, by what it does.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mode {
    /// The mode the controller flies the vehicle in: ArduCopter's GUIDED, PX4's OFFBOARD.
    Control,
    /// Return home and land.
    Rtl,
    /// Land where it is.
    Land,
}

/// ArduCopter's custom modes the controller uses or names.
use crate::mav::copter_mode;

/// PX4's main and sub modes (`px4_custom_mode.h`).
pub mod px4 {
    pub const MAIN_MANUAL: u8 = 1;
    pub const MAIN_ALTCTL: u8 = 2;
    pub const MAIN_POSCTL: u8 = 3;
    pub const MAIN_AUTO: u8 = 4;
    pub const MAIN_ACRO: u8 = 5;
    pub const MAIN_OFFBOARD: u8 = 6;
    pub const MAIN_STABILIZED: u8 = 7;
    pub const SUB_AUTO_READY: u8 = 1;
    pub const SUB_AUTO_TAKEOFF: u8 = 2;
    pub const SUB_AUTO_LOITER: u8 = 3;
    pub const SUB_AUTO_MISSION: u8 = 4;
    pub const SUB_AUTO_RTL: u8 = 5;
    pub const SUB_AUTO_LAND: u8 = 6;
    pub const SUB_AUTO_PRECLAND: u8 = 9;

    /// HEARTBEAT.custom_mode of (main, sub).
    pub const fn custom_mode(main: u8, sub: u8) -> u32 {
        ((main as u32) << 16) | ((sub as u32) << 24)
    }

    /// (main, sub) of a HEARTBEAT.custom_mode.
    pub const fn main_sub(custom_mode: u32) -> (u8, u8) {
        (((custom_mode >> 16) & 0xff) as u8, ((custom_mode >> 24) & 0xff) as u8)
    }
}

impl Autopilot {
    /// The autopilot a HEARTBEAT names, `None` for one the controller does not know apart
    /// (MAV_AUTOPILOT_GENERIC and the others: flown as ArduPilot unless a mission pins it).
    pub fn from_heartbeat(a: MavAutopilot) -> Option<Autopilot> {
        match a {
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => Some(Autopilot::ArduPilot),
            MavAutopilot::MAV_AUTOPILOT_PX4 => Some(Autopilot::Px4),
            _ => None,
        }
    }

    /// The autopilot a mission's `autopilot:` names.
    pub fn pinned(a: swarm_mission::Autopilot) -> Autopilot {
        match a {
            swarm_mission::Autopilot::ArduPilot => Autopilot::ArduPilot,
            swarm_mission::Autopilot::Px4 => Autopilot::Px4,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            Autopilot::ArduPilot => "ardupilot",
            Autopilot::Px4 => "px4",
        }
    }

    /// HEARTBEAT.custom_mode of `m`.
    pub fn custom_mode(self, m: Mode) -> u32 {
        match (self, m) {
            (Autopilot::ArduPilot, Mode::Control) => copter_mode::GUIDED,
            (Autopilot::ArduPilot, Mode::Rtl) => copter_mode::RTL,
            (Autopilot::ArduPilot, Mode::Land) => copter_mode::LAND,
            (Autopilot::Px4, Mode::Control) => px4::custom_mode(px4::MAIN_OFFBOARD, 0),
            (Autopilot::Px4, Mode::Rtl) => px4::custom_mode(px4::MAIN_AUTO, px4::SUB_AUTO_RTL),
            (Autopilot::Px4, Mode::Land) => px4::custom_mode(px4::MAIN_AUTO, px4::SUB_AUTO_LAND),
        }
    }

    /// Whether a HEARTBEAT's custom_mode is `m`. PX4's sub mode counts only in AUTO (the
    /// other main modes have none).
    pub fn is(self, m: Mode, custom_mode: u32) -> bool {
        match self {
            Autopilot::ArduPilot => custom_mode == self.custom_mode(m),
            Autopilot::Px4 => {
                let (main, sub) = px4::main_sub(custom_mode);
                let (want_main, want_sub) = px4::main_sub(self.custom_mode(m));
                main == want_main && (main != px4::MAIN_AUTO || sub == want_sub)
            }
        }
    }

    /// Whether the vehicle is in the controller's own mode.
    pub fn in_control(self, custom_mode: Option<u32>) -> bool {
        custom_mode.is_some_and(|c| self.is(Mode::Control, c))
    }

    /// MAV_CMD_DO_SET_MODE's params for `m`.
    pub fn set_mode_params(self, m: Mode) -> [f32; 7] {
        match self {
            Autopilot::ArduPilot => [1.0, self.custom_mode(m) as f32, 0.0, 0.0, 0.0, 0.0, 0.0],
            Autopilot::Px4 => {
                let (main, sub) = px4::main_sub(self.custom_mode(m));
                // param1: MAV_MODE_FLAG_CUSTOM_MODE_ENABLED; param2 main, param3 sub.
                [1.0, main as f32, sub as f32, 0.0, 0.0, 0.0, 0.0]
            }
        }
    }

    /// A HEARTBEAT custom_mode's name as the autopilot's GCSs show it.
    pub fn mode_name(self, custom_mode: u32) -> &'static str {
        match self {
            Autopilot::ArduPilot => copter_mode::name(custom_mode),
            Autopilot::Px4 => match px4::main_sub(custom_mode) {
                (px4::MAIN_MANUAL, _) => "MANUAL",
                (px4::MAIN_ALTCTL, _) => "ALTCTL",
                (px4::MAIN_POSCTL, _) => "POSCTL",
                (px4::MAIN_ACRO, _) => "ACRO",
                (px4::MAIN_OFFBOARD, _) => "OFFBOARD",
                (px4::MAIN_STABILIZED, _) => "STABILIZED",
                (px4::MAIN_AUTO, px4::SUB_AUTO_READY) => "AUTO.READY",
                (px4::MAIN_AUTO, px4::SUB_AUTO_TAKEOFF) => "AUTO.TAKEOFF",
                (px4::MAIN_AUTO, px4::SUB_AUTO_LOITER) => "AUTO.LOITER",
                (px4::MAIN_AUTO, px4::SUB_AUTO_MISSION) => "AUTO.MISSION",
                (px4::MAIN_AUTO, px4::SUB_AUTO_RTL) => "AUTO.RTL",
                (px4::MAIN_AUTO, px4::SUB_AUTO_LAND) => "AUTO.LAND",
                (px4::MAIN_AUTO, px4::SUB_AUTO_PRECLAND) => "AUTO.PRECLAND",
                (px4::MAIN_AUTO, _) => "AUTO",
                _ => "UNKNOWN",
            },
        }
    }

    /// The controller's own mode's name (GUIDED, OFFBOARD).
    pub fn control_name(self) -> &'static str {
        self.mode_name(self.custom_mode(Mode::Control))
    }

    /// Whether a vehicle in `custom_mode` is coming down by itself (returning or landing).
    pub fn comes_down(self, custom_mode: u32) -> bool {
        match self {
            Autopilot::ArduPilot => matches!(custom_mode, copter_mode::RTL | copter_mode::LAND | copter_mode::SMART_RTL),
            Autopilot::Px4 => matches!(
                px4::main_sub(custom_mode),
                (px4::MAIN_AUTO, px4::SUB_AUTO_RTL | px4::SUB_AUTO_LAND | px4::SUB_AUTO_PRECLAND)
            ),
        }
    }

    /// MAV_CMD_NAV_TAKEOFF's params to `alt_m` above home, when the launch takes off with it
    /// (ArduCopter, in GUIDED: param 7 above home). `None` for PX4: it takes off in OFFBOARD on
    /// the setpoint stream (a NAV_TAKEOFF would put it in AUTO.TAKEOFF).
    pub fn takeoff_params(self, alt_m: f64) -> Option<[f32; 7]> {
        match self {
            Autopilot::ArduPilot => Some([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt_m as f32]),
            Autopilot::Px4 => None,
        }
    }

    /// Whether the controller's mode needs a setpoint stream (PX4's OFFBOARD: above 2 Hz,
    /// from before the switch and for as long as it stays in it).
    pub fn streams_setpoints(self) -> bool {
        self == Autopilot::Px4
    }

    /// Whether the autopilot takes REQUEST_DATA_STREAM (PX4 ignores it: it streams its
    /// defaults unasked and takes SET_MESSAGE_INTERVAL).
    pub fn takes_request_data_stream(self) -> bool {
        self == Autopilot::ArduPilot
    }

    /// The estimator report the controller reads: EKF_STATUS_REPORT (193) or
    /// ESTIMATOR_STATUS (230).
    pub fn estimator_msg_id(self) -> u32 {
        match self {
            Autopilot::ArduPilot => 193,
            Autopilot::Px4 => 230,
        }
    }

    /// Whether a STATUSTEXT is one of the autopilot's arming refusals (named when an arming
    /// is refused or the preflight waits).
    pub fn is_prearm_text(self, text: &str) -> bool {
        match self {
            Autopilot::ArduPilot => text.starts_with("PreArm:") || text.starts_with("Arm:"),
            Autopilot::Px4 => text.starts_with("Preflight Fail:") || text.starts_with("Arming denied"),
        }
    }

    /// The parameters read from every agent for the GCS-failsafe check.
    pub fn failsafe_params(self) -> &'static [&'static str] {
        match self {
            Autopilot::ArduPilot => &["FS_GCS_ENABLE", "MAV_GCS_SYSID", "SYSID_MYGCS"],
            Autopilot::Px4 => &["NAV_DLL_ACT", "COM_DL_LOSS_T", "COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_RCL_EXCEPT"],
        }
    }

    /// A PARAM_VALUE's value: ArduPilot sends every type C-cast to a float; PX4 sends an
    /// integer's bits in the float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
    pub fn param_value(self, value: f32, kind: MavParamType) -> f32 {
        if self == Autopilot::ArduPilot {
            return value;
        }
        let b = value.to_le_bytes();
        match kind {
            MavParamType::MAV_PARAM_TYPE_UINT8 => b[0] as f32,
            MavParamType::MAV_PARAM_TYPE_INT8 => b[0] as i8 as f32,
            MavParamType::MAV_PARAM_TYPE_UINT16 => u16::from_le_bytes([b[0], b[1]]) as f32,
            MavParamType::MAV_PARAM_TYPE_INT16 => i16::from_le_bytes([b[0], b[1]]) as f32,
            MavParamType::MAV_PARAM_TYPE_UINT32 => u32::from_le_bytes(b) as f32,
            MavParamType::MAV_PARAM_TYPE_INT32 => i32::from_le_bytes(b) as f32,
            _ => value,
        }
    }
}

impl std::fmt::Display for Autopilot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl Autopilot {
    /// Whether a STATUSTEXT announces a failsafe that acts (takes the vehicle over), in this
    /// autopilot's words; a mere warning is not one.
    ///
    /// * ArduPilot: "... Failsafe", its battery failsafe's texts, "Fence Breach", "EKF
    ///   variance".
    /// * PX4: "Failsafe activated" (and "Failsafe activated: entering Hold for N seconds"),
    ///   the one STATUSTEXT `failsafe/framework.cpp`'s `notifyUser` sends for an action,
    ///   whatever its cause (battery, data link, offboard, geofence); PX4 before the failsafe
    ///   framework (v1.13's `commander_helper.cpp`, `warn_user_about_battery`) said "Critical
    ///   battery level, executing Return in N seconds" ("Dangerous battery level, executing
    ///   ..."); "Connection to ground station lost"; "Geofence ...". Not its warnings, sent
    ///   when COM_LOW_BAT_ACT's action is only a warning or at the low level, where PX4 never
    ///   acts (`failsafe.cpp`'s `fromBatteryWarningActParam`: Low is always Warn): "Low
    ///   battery level, return advised", "Critical battery level, land now", "Emergency
    ///   battery level, land immediately", v1.13's "Critical battery level, return now" and
    ///   "Dangerous battery level, land now", "Battery failure detected, ...", "Low remaining
    ///   flight time, return advised", "Failsafe warning: ...", nor a "Preflight Fail: ...
    ///   battery" refusal.
    pub fn is_failsafe_text(self, text: &str) -> bool {
        let l = text.to_ascii_lowercase();
        match self {
            Autopilot::ArduPilot => {
                l.contains("failsafe") || l.contains("battery") || l.contains("fence breach") || l.contains("geofence") || l.contains("ekf variance")
            }
            Autopilot::Px4 => {
                (l.contains("failsafe") && !l.contains("failsafe warning") && !l.contains("deactivated"))
                    || l.contains("battery level, executing")
                    || l.contains("connection to ground station lost")
                    || (l.contains("geofence") && !l.starts_with("preflight fail"))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ardupilot_modes_are_arducopters_numbers() {
        let a = Autopilot::ArduPilot;
        assert_eq!(a.custom_mode(Mode::Control), 4);
        assert_eq!(a.custom_mode(Mode::Rtl), 6);
        assert_eq!(a.custom_mode(Mode::Land), 9);
        assert_eq!(a.set_mode_params(Mode::Rtl), [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(a.in_control(Some(4)) && !a.in_control(Some(5)) && !a.in_control(None));
        assert!(a.comes_down(21) && !a.comes_down(5));
        assert_eq!(a.takeoff_params(25.0).unwrap()[6], 25.0);
    }

    #[test]
    fn px4_modes_put_main_and_sub_mode_in_the_upper_bytes() {
        let p = Autopilot::Px4;
        assert_eq!(p.custom_mode(Mode::Control), 6 << 16);
        assert_eq!(p.custom_mode(Mode::Rtl), (4 << 16) | (5 << 24));
        assert_eq!(p.custom_mode(Mode::Land), (4 << 16) | (6 << 24));
        assert_eq!(p.set_mode_params(Mode::Control), [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(p.set_mode_params(Mode::Rtl), [1.0, 4.0, 5.0, 0.0, 0.0, 0.0, 0.0]);
        assert_eq!(p.set_mode_params(Mode::Land), [1.0, 4.0, 6.0, 0.0, 0.0, 0.0, 0.0]);
        // ArduCopter's GUIDED (4) is nothing of PX4's: main mode 0.
        assert!(!p.in_control(Some(4)));
        assert!(p.in_control(Some(6 << 16)));
        let loiter = px4::custom_mode(px4::MAIN_AUTO, px4::SUB_AUTO_LOITER);
        assert_eq!(p.mode_name(loiter), "AUTO.LOITER");
        assert!(!p.is(Mode::Rtl, loiter) && !p.comes_down(loiter));
        assert!(p.comes_down(p.custom_mode(Mode::Rtl)) && p.comes_down(p.custom_mode(Mode::Land)));
        assert_eq!(p.mode_name(px4::custom_mode(px4::MAIN_POSCTL, 0)), "POSCTL");
        assert_eq!(p.takeoff_params(25.0), None);
    }

    #[test]
    fn px4_integer_parameters_are_decoded_bytewise() {
        let p = Autopilot::Px4;
        let two = f32::from_le_bytes(2i32.to_le_bytes());
        assert_eq!(p.param_value(two, MavParamType::MAV_PARAM_TYPE_INT32), 2.0);
        assert_eq!(p.param_value(f32::from_le_bytes((-1i32).to_le_bytes()), MavParamType::MAV_PARAM_TYPE_INT32), -1.0);
        assert_eq!(p.param_value(1.5, MavParamType::MAV_PARAM_TYPE_REAL32), 1.5);
        assert_eq!(Autopilot::ArduPilot.param_value(2.0, MavParamType::MAV_PARAM_TYPE_INT32), 2.0);
    }

    #[test]
    fn the_heartbeat_names_the_autopilot() {
        assert_eq!(Autopilot::from_heartbeat(MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA), Some(Autopilot::ArduPilot));
        assert_eq!(Autopilot::from_heartbeat(MavAutopilot::MAV_AUTOPILOT_PX4), Some(Autopilot::Px4));
        assert_eq!(Autopilot::from_heartbeat(MavAutopilot::MAV_AUTOPILOT_GENERIC), None);
    }

    #[test]
    fn failsafe_texts_of_both_autopilots_are_recognised() {
        let a = Autopilot::ArduPilot;
        for t in ["Radio Failsafe", "GCS Failsafe", "Battery 1 is critical 13.10V used 2500 mAh", "Fence Breach", "EKF variance"] {
            assert!(a.is_failsafe_text(t), "{t}");
        }
        assert!(!a.is_failsafe_text("Armed by external command"));
        let p = Autopilot::Px4;
        for t in ["Failsafe activated", "Failsafe activated: entering Hold for 5 seconds", "Connection to ground station lost", "Critical battery level, executing Return in 5 seconds", "Dangerous battery level, executing Land in 5 seconds", "Geofence violated"] {
            assert!(p.is_failsafe_text(t), "{t}");
        }
        assert!(!p.is_failsafe_text("Armed by external command"));
    }

    /// PX4's battery warnings (failsafe/framework.cpp's notifyUser for Action::Warn; v1.13's
    /// warn_user_about_battery without an action) say what to do; the vehicle does nothing.
    #[test]
    fn px4s_battery_warnings_are_not_failsafes() {
        for t in [
            "Low battery level, return advised",
            "Critical battery level, land now",
            "Emergency battery level, land immediately",
            "Critical battery level, return now",
            "Dangerous battery level, land now",
            "Battery failure detected, land and check battery",
            "Low remaining flight time, return advised",
            "Failsafe warning: Low battery level",
            "Preflight Fail: low battery",
        ] {
            assert!(!Autopilot::Px4.is_failsafe_text(t), "{t}");
        }
    }
}

//! Failsafes, as ArduCopter's events.cpp runs them: the GCS failsafe (FS_GCS_ENABLE,
//! FS_GCS_TIMEOUT, heartbeats from MAV_GCS_SYSID / SYSID_MYGCS only), the battery failsafe
//! (BATT_FS_LOW_ACT, BATT_FS_CRT_ACT), the EKF failsafe on GPS loss, and the automatic
//! disarm after landing (DISARM_DELAY).
//!
//! Texts are ArduCopter's: "GCS Failsafe" (WARNING), "GCS Failsafe - Disarming" when the
//! vehicle is on the ground, "GCS Failsafe Cleared"; "Battery 1 is low 10.40V used 2200 mAh"
//! then "Battery Failsafe" or "Battery Failsafe - Disarming". The action follows
//! ArduCopter's FailsafeAction numbers: RTL falls back to LAND without a position, the
//! SmartRTL and Brake variants are flown as RTL or LAND (neither mode is simulated).

use super::*;

/// ArduCopter's FailsafeAction, reduced to what the SITL flies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Action {
    None,
    Land,
    Rtl,
    Terminate,
}

impl Action {
    /// FS_GCS_ENABLE: 1 RTL, 2 RTL (continue in AUTO: no AUTO here), 3 SmartRTL or RTL,
    /// 4 SmartRTL or LAND, 5 LAND, 6 DO_LAND_START or RTL, 7 Brake or LAND; others RTL.
    fn from_fs_gcs_enable(v: u32) -> Action {
        match v {
            0 => Action::None,
            4 | 5 | 7 => Action::Land,
            _ => Action::Rtl,
        }
    }

    /// BATT_FS_*_ACT: 0 none, 1 LAND, 2 RTL, 3 SmartRTL or RTL, 4 SmartRTL or LAND,
    /// 5 terminate, 6 DO_LAND_START or RTL, 7 Brake or LAND.
    fn from_batt_fs_act(v: u32) -> Action {
        match v {
            0 => Action::None,
            1 | 4 | 7 => Action::Land,
            5 => Action::Terminate,
            _ => Action::Rtl,
        }
    }
}

/// Battery state the SYS_STATUS fields show: (millivolts, percent remaining, mAh used).
pub(super) fn battery_state(level: BatteryLevel, low_volt: f32, crt_volt: f32) -> (u16, i8, f32) {
    match level {
        BatteryLevel::Ok => (12_600, 100, 0.0),
        BatteryLevel::Low => (((low_volt - 0.1).max(0.0) * 1000.0).round() as u16, 15, 2200.0),
        BatteryLevel::Critical => (((crt_volt - 0.1).max(0.0) * 1000.0).round() as u16, 5, 2750.0),
    }
}

impl Vehicle {
    /// ArduCopter's `should_disarm_on_failsafe`: on the ground.
    fn should_disarm_on_failsafe(&self) -> bool {
        self.landed
    }

    /// ArduCopter's `do_failsafe_action`.
    fn do_failsafe_action(&mut self, action: Action, now_us: u64) {
        let want = match action {
            Action::None => return,
            Action::Terminate => {
                self.do_disarm(now_us);
                return;
            }
            Action::Land => CopterMode::Land,
            Action::Rtl if self.position_ok(now_us) => CopterMode::Rtl,
            Action::Rtl => CopterMode::Land,
        };
        if self.copter_mode() != Some(want) {
            self.enter_mode(want, now_us);
        }
    }

    pub(super) fn check_gcs_failsafe(&mut self, now_us: u64) {
        let enable = self.params.get(pid::FS_GCS_ENABLE) as u32;
        // Disabled, or no GCS ever heard: nothing to lose.
        let Some(last) = self.last_gcs_heartbeat_us.filter(|_| enable != 0) else { return };
        let timeout_us = (self.params.get(pid::FS_GCS_TIMEOUT) as f64 * 1e6) as u64;
        let silent = now_us.saturating_sub(last);
        if silent < timeout_us {
            if self.gcs_failsafe {
                self.gcs_failsafe = false;
                self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, "GCS Failsafe Cleared");
            }
            return;
        }
        if silent == timeout_us || self.gcs_failsafe {
            return;
        }
        self.gcs_failsafe = true;
        // A disarmed vehicle only says so (nothing happens to it): not worth a warning.
        if self.armed {
            tracing::warn!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, silent_ms = silent / 1000, "no GCS heartbeat for longer than FS_GCS_TIMEOUT: GCS failsafe");
        } else {
            tracing::debug!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, silent_ms = silent / 1000, "no GCS heartbeat for longer than FS_GCS_TIMEOUT, disarmed: GCS failsafe");
        }
        if !self.armed {
            self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, "GCS Failsafe");
        } else if self.should_disarm_on_failsafe() {
            self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, "GCS Failsafe - Disarming");
            self.do_disarm(now_us);
        } else {
            self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, "GCS Failsafe");
            self.do_failsafe_action(Action::from_fs_gcs_enable(enable), now_us);
        }
    }

    /// The battery failsafe fires once per level, while armed (ArduPilot checks the
    /// battery failsafes only when armed; disarmed, a low battery fails the pre-arm checks).
    pub(super) fn check_battery_failsafe(&mut self, now_us: u64) {
        if !self.armed || self.battery <= self.battery_failsafe {
            return;
        }
        self.battery_failsafe = self.battery;
        let (mv, _, used) = battery_state(self.battery, self.params.get(pid::BATT_LOW_VOLT), self.params.get(pid::BATT_CRT_VOLT));
        let (name, act) = match self.battery {
            BatteryLevel::Critical => ("critical", pid::BATT_FS_CRT_ACT),
            _ => ("low", pid::BATT_FS_LOW_ACT),
        };
        self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, &format!("Battery 1 is {name} {:.2}V used {used:.0} mAh", mv as f64 / 1000.0));
        if self.should_disarm_on_failsafe() {
            self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, "Battery Failsafe - Disarming");
            self.do_disarm(now_us);
            return;
        }
        self.text(now_us, MavSeverity::MAV_SEVERITY_WARNING, "Battery Failsafe");
        self.do_failsafe_action(Action::from_batt_fs_act(self.params.get(act) as u32), now_us);
    }

    pub(super) fn check_auto_disarm(&mut self, now_us: u64) {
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
}

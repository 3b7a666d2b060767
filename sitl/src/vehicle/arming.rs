//! Arming and disarming as ArduCopter does them: the pre-arm checks and their texts, the
//! periodic pre-arm report while disarmed, force arming.
//!
//! The checks ([`Vehicle::prearm_failures`]), in ArduCopter's words:
//!
//! * with ARMING_CHECK non-zero: "GPS 1: Bad fix" before the 3D fix; "AHRS: waiting for
//!   home" after it until the EKF uses the GPS (home set); "Battery 1 low voltage failsafe"
//!   once the battery is low;
//! * always (ArduCopter's mandatory check), in a mode that needs a position: "Need Position
//!   Estimate" until the EKF has one.
//!
//! A refused COMPONENT_ARM_DISARM is answered FAILED after one CRITICAL STATUSTEXT per
//! failing check, prefixed "Arm: " (ArduPilot runs the pre-arm checks again when asked to
//! arm, and prefixes their texts so); a mode that cannot be armed in gives "Arm: Mode not
//! armable". While disarmed the checks run at 1 Hz: SYS_STATUS's PREARM_CHECK bit is healthy
//! only when they pass, and failures are reported as "PreArm: ..." every 30 s (and within
//! 4 s of the result changing), as AP_Arming::update does. Force arming (param2 = 2989)
//! skips every check, including the mandatory one that real ArduCopter still runs.

use super::*;

/// Seconds between periodic pre-arm reports (ArduPilot's PREARM_DISPLAY_PERIOD).
const PREARM_DISPLAY_PERIOD_US: u64 = 30_000_000;
/// A changed pre-arm result is reported at most this soon after the previous report.
const PREARM_REPORT_CHANGE_US: u64 = 4_000_000;

/// The state of the periodic pre-arm report.
#[derive(Debug, Clone)]
pub(super) struct Report {
    next_tick_us: u64,
    last_display_us: u64,
    last_ok: bool,
    report_immediately: bool,
}

impl Report {
    pub(super) fn at_boot(boot_us: u64) -> Report {
        Report { next_tick_us: boot_us + 1_000_000, last_display_us: boot_us, last_ok: false, report_immediately: false }
    }
}

impl Vehicle {
    /// What stops a normal arm in the current mode, without prefix; empty when the pre-arm
    /// checks pass.
    pub fn prearm_failures(&self, now_us: u64) -> Vec<&'static str> {
        let mut f = Vec::new();
        let Some(mode) = self.copter_mode() else { return f };
        if self.params.get(pid::ARMING_CHECK) != 0.0 {
            if !self.gps_ok(now_us) {
                f.push("GPS 1: Bad fix");
            } else if !self.home_set {
                f.push("AHRS: waiting for home");
            }
            if self.battery != BatteryLevel::Ok {
                f.push("Battery 1 low voltage failsafe");
            }
        }
        if mode.requires_position() && !self.position_ok(now_us) {
            f.push("Need Position Estimate");
        }
        f
    }

    /// SYS_STATUS's PREARM_CHECK health: the checks pass (always healthy when armed, as
    /// ArduPilot's pre-arm checks return true once armed).
    pub(super) fn prearm_ok(&self, now_us: u64) -> bool {
        self.armed
            || match self.autopilot {
                Autopilot::ArduPilot => self.prearm_failures(now_us).is_empty(),
                Autopilot::Px4 => self.px4_preflight_failures(now_us).is_empty(),
            }
    }

    /// At 1 Hz while disarmed: AP_Arming::update's periodic "PreArm:" report.
    pub(super) fn update_arming_report(&mut self, now_us: u64) {
        if now_us < self.arming_report.next_tick_us {
            return;
        }
        self.arming_report.next_tick_us += 1_000_000;
        if self.armed {
            return;
        }
        let failures = self.prearm_failures(now_us);
        let ok = failures.is_empty();
        let r = &mut self.arming_report;
        if ok != r.last_ok {
            r.report_immediately = true;
            r.last_ok = ok;
        }
        let since = now_us.saturating_sub(r.last_display_us);
        let display = (r.report_immediately && since > PREARM_REPORT_CHANGE_US) || since > PREARM_DISPLAY_PERIOD_US;
        if !display {
            return;
        }
        r.report_immediately = false;
        r.last_display_us = now_us;
        for f in failures {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("PreArm: {f}"));
        }
    }

    pub(super) fn arm(&mut self, force: bool, now_us: u64) -> u8 {
        if self.armed {
            return result::ACCEPTED;
        }
        let Some(mode) = self.copter_mode() else { return result::FAILED };
        if self.crashed || self.failure == Some(Failure::Fall) {
            self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Arm: Motors failed");
            return result::FAILED;
        }
        if !force {
            let failures = self.prearm_failures(now_us);
            if !failures.is_empty() {
                for f in failures {
                    self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, &format!("Arm: {f}"));
                }
                return result::FAILED;
            }
            if !mode.allows_arming() {
                self.text(now_us, MavSeverity::MAV_SEVERITY_CRITICAL, "Arm: Mode not armable");
                return result::FAILED;
            }
        }
        self.armed = true;
        self.landed_armed_since_us = Some(now_us);
        if self.position_ok(now_us) {
            // ArduCopter sets home where it arms.
            self.home = self.pos;
            self.home_set = true;
        }
        self.guidance = match mode {
            CopterMode::Stabilize => Guidance::Idle,
            _ => Guidance::Hold(self.pos),
        };
        self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Arming motors");
        result::ACCEPTED
    }

    pub(super) fn disarm(&mut self, force: bool, now_us: u64) -> u8 {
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

    pub(super) fn do_disarm(&mut self, now_us: u64) {
        if self.autopilot == Autopilot::Px4 {
            return self.px4_disarm_by("failsafe", now_us);
        }
        self.armed = false;
        self.landed_armed_since_us = None;
        self.guidance = Guidance::Idle;
        self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "Disarming motors");
    }
}

//! Boot and reboot: when the GPS has its fix and the EKF a position, when home is set, and
//! what a reboot resets.
//!
//! Every time here counts from the last boot ([`Vehicle::boot_time_us`]): the GPS gets its
//! 3D fix `gps_lock_us` after boot (the config's `gps_lock_s`), and the EKF starts using it
//! SIM_EKF_READY_S seconds after boot (40 by default, ArduCopter's usual figure; never before
//! the fix). Until then the EKF has attitude and height but no horizontal position (constant
//! position mode), home is not set, GPS modes cannot be entered and arming fails its
//! pre-arm checks ([`super::arming`]). When the EKF takes the GPS it says "EKF3 IMU0 is using
//! GPS" (and IMU1, as a two-IMU ArduCopter does) and home is set where the vehicle stands.
//!
//! A reboot ([`Vehicle::reboot`]) takes the autopilot down for a while: no telemetry, no
//! answers, connections dropped, motors stopped, so a copter in the air falls (kinematic
//! free fall). When it boots it is on the ground where it came down, disarmed, in STABILIZE
//! (ArduCopter's boot mode), with home unset, the GPS and EKF warming up again from zero,
//! the default stream rates, a fresh MAVLink sequence and `time_boot_ms` from zero. Its
//! parameters persist (they live in EEPROM), as do a low battery and any injected fault.

use super::*;

impl Vehicle {
    pub(super) fn is_down(&self) -> bool {
        self.down_until_us.is_some()
    }

    /// Microseconds since the last boot.
    pub(super) fn since_boot(&self, now_us: u64) -> u64 {
        now_us.saturating_sub(self.boot_us)
    }

    /// The GPS has a 3D fix.
    pub(super) fn gps_ok(&self, now_us: u64) -> bool {
        !self.gps_lost && self.since_boot(now_us) >= self.gps_lock_us
    }

    /// The EKF has finished its warm-up (SIM_EKF_READY_S after boot).
    fn ekf_warm(&self, now_us: u64) -> bool {
        let ready_us = (self.params.get(pid::SIM_EKF_READY_S) as f64 * 1e6) as u64;
        self.since_boot(now_us) >= ready_us
    }

    /// ArduCopter's `position_ok()`: the EKF has a horizontal position (it uses the GPS).
    pub(super) fn position_ok(&self, now_us: u64) -> bool {
        // The targets' GPS feeds their position at once (they are not ArduCopters).
        self.gps_ok(now_us) && (self.kind == VehicleKind::Target || self.ekf_warm(now_us))
    }

    /// Once per step: the EKF starts (or stops) using the GPS; home is set when it starts.
    pub(super) fn update_estimator(&mut self, now_us: u64) {
        let using = self.position_ok(now_us);
        if using == self.ekf_using_gps {
            return;
        }
        self.ekf_using_gps = using;
        if using {
            if self.autopilot == Autopilot::Px4 {
                self.px4.global_position = true;
            }
            // ArduPilot's EKF3 says so; PX4's EKF2 says nothing (its preflight texts stop).
            if self.autopilot == Autopilot::ArduPilot {
                self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "EKF3 IMU0 is using GPS");
                self.text(now_us, MavSeverity::MAV_SEVERITY_INFO, "EKF3 IMU1 is using GPS");
            }
            if !self.home_set && !self.armed {
                // ArduCopter sets home from the EKF as soon as it has a position.
                self.home = Vector3::new(self.pos.x, self.pos.y, 0.0);
                self.home_set = true;
            }
        }
    }

    /// The autopilot reboots at `now_us`, down for `down_us` before it boots again.
    pub fn reboot(&mut self, now_us: u64, down_us: u64) {
        if self.kind != VehicleKind::Copter || self.is_down() || self.failure == Some(Failure::Silent) {
            return;
        }
        tracing::info!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, down_ms = down_us / 1000, "autopilot rebooting");
        self.armed = false;
        self.guidance = Guidance::Idle;
        self.down_until_us = Some(now_us + down_us);
        self.link_reset = true;
        if down_us == 0 {
            self.boot(now_us);
        }
    }

    /// The autopilot boots (at start, the world builds it booted; after a reboot, here).
    pub(super) fn boot(&mut self, now_us: u64) {
        tracing::info!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, "autopilot booted");
        self.down_until_us = None;
        self.boot_us = now_us;
        // On the ground below wherever it came down; the model keeps no damage.
        self.pos.z = 0.0;
        self.vel = Vector3::zeros();
        self.accel = Vector3::zeros();
        self.landed = true;
        self.crashed = false;
        self.armed = false;
        self.mode = CopterMode::Stabilize.number();
        self.guidance = Guidance::Idle;
        self.yaw_target = None;
        self.yaw_rate = 0.0;
        self.speed_override = None;
        self.home = Vector3::zeros();
        self.home_set = false;
        self.ekf_using_gps = false;
        self.last_gcs_heartbeat_us = None;
        self.gcs_failsafe = false;
        self.landed_armed_since_us = None;
        self.battery_failsafe = BatteryLevel::Ok;
        self.arming_report = arming::Report::at_boot(now_us);
        self.schedule = Schedule::for_autopilot(self.autopilot, now_us, self.phase_us);
        self.sequence = 0;
        if self.autopilot == Autopilot::Px4 {
            self.px4_boot(now_us);
        }
    }
}

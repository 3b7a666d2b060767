//! GUIDED: takeoff, and the position / velocity targets of SET_POSITION_TARGET_* with
//! ArduCopter's type_mask rules.

use super::*;

impl Vehicle {
    pub(super) fn takeoff(&mut self, alt_m: f64, now_us: u64) -> u8 {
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

    pub(super) fn guided_accepts_targets(&self) -> bool {
        // PX4 steers by targets in OFFBOARD only (AUTO.TAKEOFF flies as GUIDED but is not).
        let steerable = match self.autopilot {
            Autopilot::ArduPilot => self.copter_mode() == Some(CopterMode::Guided),
            Autopilot::Px4 => self.px4.mode == crate::mode::px4::Px4Mode::Offboard,
        };
        self.kind == VehicleKind::Copter && steerable && self.armed && !self.landed
    }

    pub(super) fn position_target_local(&mut self, t: &SET_POSITION_TARGET_LOCAL_NED_DATA, now_us: u64) {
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

    pub(super) fn position_target_global(&mut self, t: &SET_POSITION_TARGET_GLOBAL_INT_DATA, now_us: u64) {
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
    pub(super) fn apply_target(&mut self, mask: PositionTargetTypemask, pos: Vector3<f64>, vel: Vector3<f64>, yaw: f32, now_us: u64) {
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
}

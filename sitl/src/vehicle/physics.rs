//! The point-mass kinematics: the velocity each guidance asks for, acceleration and speed
//! limits, the flat ground (touchdown, crash), and yaw.

use super::*;

impl Vehicle {
    pub(super) fn horizontal_speed(&self) -> f64 {
        let rtl = self.params.get(pid::RTL_SPEED) as f64 / 100.0;
        if matches!(self.guidance, Guidance::RtlReturn { .. }) && rtl > 0.0 {
            return rtl;
        }
        self.speed_override.unwrap_or_else(|| self.params.m(pid::WPNAV_SPEED))
    }

    /// Velocity toward `at`, braking so as to stop there within the acceleration limits.
    pub(super) fn approach(&self, at: Vector3<f64>, ff: Vector3<f64>) -> Vector3<f64> {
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

    pub(super) fn land_speed(&self) -> f64 {
        let height = -self.pos.z; // above the ground, flat at z = 0
        if height > LAND_SLOW_HEIGHT_M {
            self.params.m(pid::WPNAV_SPEED_DN)
        } else {
            self.params.get(pid::LAND_SPEED) as f64 / 100.0
        }
    }

    pub(super) fn desired_velocity(&mut self, now_us: u64) -> Option<Vector3<f64>> {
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

    pub(super) fn integrate(&mut self, desired: Option<Vector3<f64>>, dt: f64, now_us: u64) {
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

    pub(super) fn touch_down(&mut self, now_us: u64) {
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
        if self.autopilot == Autopilot::Px4 {
            return self.px4_touch_down(now_us);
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

    pub(super) fn update_yaw(&mut self, dt: f64) {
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
}

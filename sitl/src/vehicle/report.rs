//! Telemetry out: the periodic messages the stream schedule says are due, built from the
//! vehicle's state (HEARTBEAT, SYS_STATUS, GPS_RAW_INT, GLOBAL_POSITION_INT, ...).

use super::*;

impl Vehicle {
    // ---- Telemetry ----

    /// Sends whatever telemetry is due at `now_us`.
    pub fn emit_due(&mut self, now_us: u64) {
        if self.failure == Some(Failure::Silent) || self.is_down() {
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

    pub(super) fn landed_state(&self) -> MavLandedState {
        match (self.landed, self.guidance) {
            (true, _) => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
            (false, Guidance::Takeoff { .. }) => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
            (false, Guidance::Land) => MavLandedState::MAV_LANDED_STATE_LANDING,
            _ => MavLandedState::MAV_LANDED_STATE_IN_AIR,
        }
    }

    pub(super) fn emit(&mut self, t: Telemetry, now_us: u64) {
        if t == Telemetry::HomePosition && !self.home_set {
            // ArduPilot sends no HOME_POSITION before home is set.
            return;
        }
        if t == Telemetry::GlobalPositionInt && self.autopilot == Autopilot::Px4 && self.kind == VehicleKind::Copter && !self.px4.global_position {
            // PX4 sends no GLOBAL_POSITION_INT before its estimator has a global position
            // (its other streams go on): vehicle_global_position is not published yet.
            return;
        }
        let ms = (self.since_boot(now_us) / 1000) as u32;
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
                if self.autopilot == Autopilot::Px4 && self.kind == VehicleKind::Copter {
                    base = self.px4_base_mode();
                }
                let status = if self.crashed || self.gcs_failsafe || self.battery_failsafe != BatteryLevel::Ok || self.px4.failsafe {
                    MavState::MAV_STATE_CRITICAL
                } else if self.armed {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                };
                MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: self.heartbeat_custom_mode(),
                    mavtype,
                    autopilot: self.autopilot.mav_autopilot(),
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
                    | S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                    | S::MAV_SYS_STATUS_SENSOR_BATTERY;
                // PREARM_CHECK is present and enabled always, healthy when the checks pass.
                let present = present | S::MAV_SYS_STATUS_AHRS | S::MAV_SYS_STATUS_PREARM_CHECK;
                // ArduPilot reports the fence healthy (not breached) even when it has none.
                let mut health = present | S::MAV_SYS_STATUS_GEOFENCE;
                if !self.gps_ok(now_us) {
                    health.remove(S::MAV_SYS_STATUS_SENSOR_GPS);
                }
                if !self.prearm_ok(now_us) {
                    health.remove(S::MAV_SYS_STATUS_PREARM_CHECK);
                }
                if self.failure.is_some() {
                    health.remove(S::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS);
                }
                if self.battery != BatteryLevel::Ok {
                    // ArduPilot: healthy only while the battery has not failsafed.
                    health.remove(S::MAV_SYS_STATUS_SENSOR_BATTERY);
                }
                let (mv, remaining, _) = failsafe::battery_state(self.battery, self.params.get(pid::BATT_LOW_VOLT), self.params.get(pid::BATT_CRT_VOLT));
                MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                    onboard_control_sensors_present: present,
                    onboard_control_sensors_enabled: present,
                    onboard_control_sensors_health: health,
                    load: 150,
                    voltage_battery: mv,
                    current_battery: if self.armed { 1500 } else { 0 },
                    drop_rate_comm: 0,
                    errors_comm: 0,
                    errors_count1: 0,
                    errors_count2: 0,
                    errors_count3: 0,
                    errors_count4: 0,
                    battery_remaining: remaining,
                    onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
                    onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
                })
            }
            Telemetry::GpsRawInt => {
                let ok = self.gps_ok(now_us);
                let [lat, lon, alt] = if ok { self.geo().e7() } else { [0; 3] };
                let gs = self.vel.xy().norm();
                let cog = if gs > 0.2 { self.vel.y.atan2(self.vel.x) } else { self.yaw };
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: now_us,
                    lat,
                    lon,
                    alt,
                    eph: if ok { 121 } else { u16::MAX },
                    epv: if ok { 200 } else { u16::MAX },
                    vel: (gs * 100.0).round().min(65534.0) as u16,
                    cog: (cog.to_degrees().rem_euclid(360.0) * 100.0).round() as u16 % 36000,
                    fix_type: if ok { GpsFixType::GPS_FIX_TYPE_3D_FIX } else { GpsFixType::GPS_FIX_TYPE_NO_FIX },
                    satellites_visible: if ok { 10 } else { 0 },
                    alt_ellipsoid: alt,
                    h_acc: if ok { 300 } else { 0 },
                    v_acc: if ok { 500 } else { 0 },
                    vel_acc: if ok { 200 } else { 0 },
                    hdg_acc: 0,
                    yaw: 0,
                })
            }
            Telemetry::GlobalPositionInt => {
                // Before the first fix ArduPilot has no location to send: zeros.
                let fix = self.gps_ok(now_us) || self.ekf_using_gps || self.home_set;
                let g = if fix { self.geo() } else { Geo { lat: 0.0, lon: 0.0, alt: self.geo().alt } };
                let home_alt = self.home_geo().alt;
                let [lat, lon, alt] = g.e7();
                MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: ms,
                    lat,
                    lon,
                    alt,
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
                let [latitude, longitude, altitude] = self.home_geo().e7();
                MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                    latitude,
                    longitude,
                    altitude,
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
            Telemetry::EstimatorStatus => self.px4_estimator_status(now_us),
            Telemetry::EkfStatusReport => {
                use self::EkfStatusFlags as F;
                let mut flags = F::EKF_ATTITUDE | F::EKF_VELOCITY_VERT | F::EKF_POS_VERT_ABS | F::EKF_POS_VERT_AGL;
                if self.position_ok(now_us) {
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

//! COMMAND_LONG / COMMAND_INT: what each command does and the MAV_RESULT it is answered
//! with, the messages that follow an ACK (REQUEST_MESSAGE and friends), and mode changes
//! (ArduCopter's refusals included).

use super::*;

impl Vehicle {
    pub(super) fn after_command(&mut self, c: &Command, result: Option<u8>, now_us: u64) {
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

    pub(super) fn can_send_on_request(&self, id: u32) -> bool {
        Telemetry::from_message_id(id).is_some_and(|t| t.streamed_by(self.autopilot)) || matches!(id, 148 | 49)
    }

    pub(super) fn send_requested(&mut self, id: u32, now_us: u64) {
        match id {
            148 => {
                let caps = self.autopilot.capabilities();
                let mut uid2 = [0u8; 18];
                uid2[0] = self.id.sysid;
                uid2[1..3].copy_from_slice(&self.id.network.to_le_bytes());
                self.send(&MavMessage::AUTOPILOT_VERSION(AUTOPILOT_VERSION_DATA {
                    capabilities: caps,
                    uid: ((self.id.network as u64) << 8) | self.id.sysid as u64,
                    flight_sw_version: self.autopilot.flight_sw_version(),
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
                let [latitude, longitude, altitude] = self.origin.e7();
                self.send(&MavMessage::GPS_GLOBAL_ORIGIN(GPS_GLOBAL_ORIGIN_DATA {
                    latitude,
                    longitude,
                    altitude,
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
    pub(super) fn command(&mut self, frame: &Frame, c: &Command, now_us: u64) -> Option<u8> {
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
                let ok = p[0].is_finite() && p[0] >= 0.0 && self.can_send_on_request(p[0] as u32);
                return Some(if ok { result::ACCEPTED } else { result::FAILED });
            }
            cmd::REQUEST_AUTOPILOT_CAPABILITIES => return Some(result::ACCEPTED),
            // ArduPilot refuses while home is not set.
            cmd::GET_HOME_POSITION => return Some(if self.home_set { result::ACCEPTED } else { result::FAILED }),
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
        if self.autopilot == Autopilot::Px4 {
            if let Some(r) = self.px4_command(frame, c, now_us) {
                return Some(r);
            }
        }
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
                if !self.position_ok(now_us) && !self.home_set {
                    // Without an EKF origin ArduPilot cannot set home.
                    result::FAILED
                } else if p[0] == 1.0 {
                    self.home = self.pos;
                    self.home_set = true;
                    result::ACCEPTED
                } else if let Some(g) = self.command_geo(c) {
                    self.home = self.geo_to_ned(g);
                    self.home_set = true;
                    result::ACCEPTED
                } else {
                    result::DENIED
                }
            }
            cmd::DO_REPOSITION => {
                // COMMAND_INT only: x, y are lat, lon * 1e7; z the altitude in its frame.
                match (c.int_xy, self.command_geo(c)) {
                    (Some(_), Some(g)) if self.armed && !self.landed && self.position_ok(now_us) => {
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
    pub(super) fn command_geo(&self, c: &Command) -> Option<Geo> {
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

    pub(super) fn set_mode_number(&mut self, n: u32, now_us: u64) -> u8 {
        match CopterMode::from_number(n) {
            Some(m) if m.is_simulated() => {
                if m.requires_position() && !self.position_ok(now_us) {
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

    pub(super) fn enter_mode(&mut self, m: CopterMode, now_us: u64) {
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
}

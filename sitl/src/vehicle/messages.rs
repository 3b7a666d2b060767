//! Answers to the messages that are not commands: heartbeats, SET_MODE, the parameter
//! protocol, stream requests, TIMESYNC, MAVLink FTP (refused), and the mission protocol as far
//! as ArduCopter's "guided goto" needs it. [`Vehicle::handle`] is the entry point for every
//! incoming frame; commands are passed on to [`super::commands`].

use super::*;

impl Vehicle {
    // ---- Input ----

    /// Whether a frame is for this vehicle: addressed to it or to everyone, or not
    /// addressed at all.
    pub fn accepts(&self, frame: &Frame) -> bool {
        match frame.target_system() {
            None | Some(0) => true,
            Some(s) => s == self.id.sysid,
        }
    }

    /// Handles one incoming frame at `now_us`.
    pub fn handle(&mut self, frame: &Frame, now_us: u64) {
        if self.failure == Some(Failure::Silent) || self.is_down() || !self.accepts(frame) {
            return;
        }
        if let Payload::Command(c) = &frame.payload {
            if !matches!(c.target_component, 0 | 1) {
                return;
            }
            let result = self.command(frame, c, now_us);
            tracing::debug!(net = self.id.network, sysid = self.id.sysid, t_ms = now_us / 1000, from = frame.system_id, command = c.command, ?result, "command answered");
            if let Some(r) = result {
                self.ack(frame, c.command, r);
            }
            self.after_command(c, result, now_us);
            return;
        }
        let Payload::Message(msg) = &frame.payload else { return };
        if self.autopilot == Autopilot::Px4 && self.kind == VehicleKind::Copter && self.px4_message(frame, msg, now_us) {
            return;
        }
        match msg {
            // ArduPilot counts heartbeats from its GCS's system id only (MAV_GCS_SYSID,
            // SYSID_MYGCS before 4.7), whatever their MAV_TYPE; the failsafe check clears a GCS
            // failsafe once they are back.
            MavMessage::HEARTBEAT(_) if self.params.is_gcs(frame.system_id) => {
                self.last_gcs_heartbeat_us = Some(now_us);
            }
            MavMessage::SET_MODE(m) => {
                let r = if m.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED) {
                    self.set_mode_number(m.custom_mode, now_us)
                } else {
                    result::FAILED
                };
                self.ack(frame, cmd::DO_SET_MODE, r);
            }
            MavMessage::PARAM_REQUEST_LIST(_) => {
                for i in 0..params::COUNT {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_REQUEST_READ(r) => {
                let index = if r.param_index >= 0 {
                    Some(r.param_index as usize).filter(|i| *i < params::COUNT)
                } else {
                    r.param_id.to_str().ok().and_then(params::index_of)
                };
                if let Some(i) = index {
                    self.send_param(i);
                }
            }
            MavMessage::PARAM_SET(s) => {
                if let Some(i) = s.param_id.to_str().ok().and_then(params::index_of) {
                    if self.params.set(i, s.param_value).is_some() {
                        self.send_param(i);
                    }
                }
            }
            MavMessage::REQUEST_DATA_STREAM(r) => {
                self.schedule.request_data_stream(r.req_stream_id, r.req_message_rate, r.start_stop != 0, now_us);
            }
            MavMessage::TIMESYNC(t) if t.tc1 == 0 => {
                // A time-sync request: answer with our clock (ns), echoing theirs.
                self.send(&MavMessage::TIMESYNC(TIMESYNC_DATA {
                    tc1: (self.since_boot(now_us) as i64) * 1000,
                    ts1: t.ts1,
                    target_system: frame.system_id,
                    target_component: frame.component_id,
                }));
            }
            MavMessage::FILE_TRANSFER_PROTOCOL(f) => {
                // MAVLink FTP is not simulated: NAK every request with FileNotFound, so that a
                // GCS (MAVProxy fetches parameters over FTP first) falls back at once.
                let req = &f.payload;
                let seq = u16::from_le_bytes([req[0], req[1]]).wrapping_add(1);
                let mut p = [0u8; 251];
                p[0..2].copy_from_slice(&seq.to_le_bytes());
                p[2] = req[2]; // session
                p[3] = 129; // NAK
                p[4] = 1; // size
                p[5] = req[3]; // the request's opcode
                p[12] = 10; // FileNotFound
                self.send(&MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                    target_network: 0,
                    target_system: frame.system_id,
                    target_component: frame.component_id,
                    payload: p,
                }));
            }
            MavMessage::MISSION_ITEM_INT(m) => {
                let at = (m.x as f64 / 1e7, m.y as f64 / 1e7);
                self.mission_item(frame, m.current, m.frame, at, m.z, m.mission_type, now_us);
            }
            MavMessage::MISSION_ITEM(m) => {
                let at = (m.x as f64, m.y as f64);
                self.mission_item(frame, m.current, m.frame, at, m.z, m.mission_type, now_us);
            }
            MavMessage::MISSION_REQUEST_LIST(r) => {
                // No stored missions, fences or rally points: an empty list.
                self.send(&MavMessage::MISSION_COUNT(MISSION_COUNT_DATA {
                    count: 0,
                    target_system: frame.system_id,
                    target_component: frame.component_id,
                    mission_type: r.mission_type,
                    opaque_id: 0,
                }));
            }
            MavMessage::MISSION_COUNT(c) => {
                let result = if c.count == 0 { MavMissionResult::MAV_MISSION_ACCEPTED } else { MavMissionResult::MAV_MISSION_UNSUPPORTED };
                self.mission_ack(frame, result, c.mission_type);
            }
            MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) => self.position_target_local(t, now_us),
            MavMessage::SET_POSITION_TARGET_GLOBAL_INT(t) => self.position_target_global(t, now_us),
            _ => {}
        }
    }

    pub(super) fn mission_ack(&mut self, frame: &Frame, result: MavMissionResult, mission_type: MavMissionType) {
        self.send(&MavMessage::MISSION_ACK(MISSION_ACK_DATA {
            target_system: frame.system_id,
            target_component: frame.component_id,
            mavtype: result,
            mission_type,
            opaque_id: 0,
        }));
    }

    /// ArduPilot's "guided goto": a mission item with `current == 2` flies to its position
    /// in GUIDED (MAVProxy's `guided LAT LON ALT`, Mission Planner's "fly to here").
    /// Missions themselves are not simulated.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn mission_item(&mut self, frame: &Frame, current: u8, mframe: MavFrame, (lat, lon): (f64, f64), z: f32, mt: MavMissionType, now_us: u64) {
        if current != 2 {
            self.mission_ack(frame, MavMissionResult::MAV_MISSION_UNSUPPORTED, mt);
            return;
        }
        let alt = match mframe {
            MavFrame::MAV_FRAME_GLOBAL | MavFrame::MAV_FRAME_GLOBAL_INT => z as f64,
            MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
            | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT
            | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT => self.home_geo().alt + z as f64,
            _ => {
                self.mission_ack(frame, MavMissionResult::MAV_MISSION_UNSUPPORTED_FRAME, mt);
                return;
            }
        };
        let ok = lat.is_finite() && lon.is_finite() && alt.is_finite() && lat.abs() <= 90.0 && lon.abs() <= 180.0;
        if !ok {
            self.mission_ack(frame, MavMissionResult::MAV_MISSION_INVALID, mt);
            return;
        }
        if !self.guided_accepts_targets() {
            self.mission_ack(frame, MavMissionResult::MAV_MISSION_ERROR, mt);
            return;
        }
        let mut at = self.geo_to_ned(Geo { lat, lon, alt });
        at.z = at.z.min(0.0);
        self.guidance = Guidance::Position { at, ff: Vector3::zeros() };
        self.yaw_target = None;
        let _ = now_us;
        self.mission_ack(frame, MavMissionResult::MAV_MISSION_ACCEPTED, mt);
    }

    pub(super) fn send_param(&mut self, i: usize) {
        let d = &params::DEFS[i];
        let msg = MavMessage::PARAM_VALUE(PARAM_VALUE_DATA {
            param_value: self.params.get(i),
            param_count: params::COUNT as u16,
            param_index: i as u16,
            param_id: d.name.into(),
            param_type: d.kind,
        });
        self.send(&msg);
    }
}

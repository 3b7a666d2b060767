//! The SITL's integration tests, one binary. Modules:
//!
//! * `gcs`: a minimal ground station for the tests (encode commands, decode replies).
//! * `flight`: GUIDED takeoff, position and velocity targets, LAND, RTL (stepped world).
//! * `refusals`: what ArduCopter refuses, with the right MAV_RESULT.
//! * `failsafe`: the GCS failsafe.
//! * `params`: the parameter protocol.
//! * `determinism`: same seed and inputs, same bytes.
//! * `malformed`: random and mutated frames never panic and never stop the vehicle.
//! * `faults`: loss, cuts, failures, GPS loss.
//! * `targets`: the ground targets follow U_T.
//! * `loopback`: the real sockets (UDP, TCP, --out, several networks).
//! * `mission`: a mission file as a SITL config.
//! * `arming`: ArduCopter's arming after boot: the EKF delay, pre-arm texts and bit.
//! * `gcs_identity`: only heartbeats from MAV_GCS_SYSID / SYSID_MYGCS count.
//! * `new_faults`: pilot mode switch, battery failsafe, reboot, telemetry stop.
//! * `reboot_links`: a reboot drops the TCP connections.
//! * `mesh` (tests/sitl/mesh.rs): the mesh radio, by range, with its faults and beacons.
//! * `px4` (tests/sitl/px4.rs): the PX4 personality (`--autopilot px4`).

// REQUEST_DATA_STREAM is deprecated in the dialect but ArduPilot honours it; so do the tests.
#![allow(deprecated)]

mod gcs {
    use mavlink::dialects::ardupilotmega::*;
    use swarm_sitl::codec::{encode, Frame, FrameReader, Payload, Sender};
    use swarm_sitl::World;

    pub const GCS: Sender = Sender { system_id: 255, component_id: 190 };

    pub fn bytes(msg: &MavMessage) -> Vec<u8> {
        let mut b = Vec::new();
        encode(&mut b, GCS, 0, msg);
        b
    }

    pub fn frame(msg: &MavMessage) -> Frame {
        frame_from(GCS, msg)
    }

    /// A frame sent by another system (e.g. a second ground station).
    pub fn frame_from(sender: Sender, msg: &MavMessage) -> Frame {
        let mut b = Vec::new();
        encode(&mut b, sender, 0, msg);
        let mut r = FrameReader::new();
        r.push(&b);
        r.next_frame().expect("a valid frame")
    }

    /// The decoded messages among `frames`.
    pub fn messages(frames: &[Frame]) -> Vec<MavMessage> {
        frames
            .iter()
            .filter_map(|f| match &f.payload {
                Payload::Message(m) => Some(m.clone()),
                _ => None,
            })
            .collect()
    }

    pub fn last_sys_status(frames: &[Frame]) -> Option<SYS_STATUS_DATA> {
        messages(frames).into_iter().rev().find_map(|m| match m {
            MavMessage::SYS_STATUS(s) => Some(s),
            _ => None,
        })
    }

    pub fn last_heartbeat(frames: &[Frame]) -> Option<HEARTBEAT_DATA> {
        messages(frames).into_iter().rev().find_map(|m| match m {
            MavMessage::HEARTBEAT(h) => Some(h),
            _ => None,
        })
    }

    pub fn last_ekf_flags(frames: &[Frame]) -> Option<EkfStatusFlags> {
        messages(frames).into_iter().rev().find_map(|m| match m {
            MavMessage::EKF_STATUS_REPORT(e) => Some(e.flags),
            _ => None,
        })
    }

    /// COMMAND_LONG with a raw command id (so that unknown ids can be sent).
    pub fn command_long_bytes(target: u8, command: u16, params: [f32; 7]) -> Vec<u8> {
        let mut p = Vec::new();
        for v in params {
            p.extend_from_slice(&v.to_le_bytes());
        }
        p.extend_from_slice(&command.to_le_bytes());
        p.extend_from_slice(&[target, 1, 0]);
        let mut out = vec![0xFD, p.len() as u8, 0, 0, 0, 255, 190, 76, 0, 0];
        out.extend_from_slice(&p);
        let crc = mavlink::calculate_crc(&out[1..], 152);
        out.extend_from_slice(&crc.to_le_bytes());
        out
    }

    pub fn command(target: u8, command: u16, params: [f32; 7]) -> Frame {
        let mut r = FrameReader::new();
        r.push(&command_long_bytes(target, command, params));
        r.next_frame().expect("a valid command")
    }

    pub fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_GCS,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        })
    }

    /// Everything the vehicle at `place` has sent since the last call.
    pub fn drain(world: &mut World, place: usize) -> Vec<Frame> {
        let out = world.take_output(place);
        let mut r = FrameReader::new();
        let mut v = Vec::new();
        for f in out.frames() {
            r.push(f);
            while let Some(f) = r.next_frame() {
                v.push(f);
            }
        }
        out.clear();
        assert_eq!(r.discards.bad_crc, 0, "the SITL must send valid frames");
        v
    }

    /// ACK results (command id, result) among frames; decoded by hand since the generated
    /// decoder refuses unknown command ids.
    pub fn acks(frames: &[Frame]) -> Vec<(u16, u8)> {
        frames
            .iter()
            .filter_map(|f| match &f.payload {
                Payload::Ack(a) => Some((a.command, a.result)),
                _ => None,
            })
            .collect()
    }

    /// Sends a command to place 0 and returns its ACK result after one step.
    pub fn ack_of(world: &mut World, place: usize, sysid: u8, cmd: u16, params: [f32; 7]) -> u8 {
        drain(world, place);
        world.deliver(place, command(sysid, cmd, params));
        world.step(10_000);
        let frames = drain(world, place);
        let a = acks(&frames);
        assert_eq!(a.len(), 1, "exactly one ACK for command {cmd}, got {a:?}");
        assert_eq!(a[0].0, cmd);
        a[0].1
    }

    pub fn texts(frames: &[Frame]) -> Vec<String> {
        frames
            .iter()
            .filter_map(|f| match &f.payload {
                Payload::Message(MavMessage::STATUSTEXT(t)) => Some(t.text.to_str().unwrap_or("").trim_end_matches('\0').to_string()),
                _ => None,
            })
            .collect()
    }
}

mod flight {
    use super::gcs::*;
    use mavlink::dialects::ardupilotmega::*;
    use swarm_sitl::mode::CopterMode;
    use swarm_sitl::{SitlConfig, World, CMAC};

    pub const ACCEPTED: u8 = 0;
    pub const GUIDED: f32 = 4.0;

    /// `n` copters whose EKF is ready as soon as the GPS has its fix (2 s), so tests can
    /// arm quickly; the realistic default (40 s) is tested in `arming`.
    pub fn quick(n: usize) -> SitlConfig {
        let mut cfg = SitlConfig::swarm(n, false, CMAC, 0);
        cfg.ekf_ready_s = 2.0;
        cfg
    }

    pub fn world(n: usize) -> World {
        World::new(&quick(n)).unwrap()
    }

    /// Waits for the GPS, sets GUIDED, arms and takes off to `alt` m.
    pub fn take_off(w: &mut World, place: usize, alt: f32) {
        let sysid = w.vehicle(place).id.sysid;
        w.advance_to(2_500_000);
        assert_eq!(ack_of(w, place, sysid, 176, [1.0, GUIDED, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(w, place, sysid, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(w, place, sysid, 22, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt]), ACCEPTED);
        w.step(20_000_000);
        let z = w.vehicle(place).position_ned()[2];
        assert!((z + alt as f64).abs() < 0.3, "at {alt} m after takeoff, z = {z}");
    }

    #[test]
    fn a_copter_takes_off_in_guided_and_flies_to_a_global_position_target() {
        let mut w = world(1);
        take_off(&mut w, 0, 10.0);
        let here = w.vehicle(0).geo();
        // 50 m north: 50 / 111_320 degrees of latitude.
        let goal_lat = here.lat + 50.0 / 111_320.0;
        let t = MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
            time_boot_ms: 0,
            lat_int: (goal_lat * 1e7) as i32,
            lon_int: (here.lon * 1e7) as i32,
            alt: 20.0,
            type_mask: PositionTargetTypemask::from_bits_retain(0b0000_1111_1111_1000),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            ..Default::default()
        });
        w.deliver(0, frame(&t));
        w.step(5_000_000);
        let mid = w.vehicle(0).velocity_ned();
        let speed = (mid[0] * mid[0] + mid[1] * mid[1]).sqrt();
        assert!(speed <= 5.0 + 1e-6, "WPNAV_SPEED 500 cm/s caps the speed, got {speed}");
        w.step(30_000_000);
        let p = w.vehicle(0).position_ned();
        assert!((p[0] - 50.0).abs() < 1.0 && p[1].abs() < 1.0 && (p[2] + 20.0).abs() < 0.5, "at the target: {p:?}");
    }

    #[test]
    fn a_velocity_target_is_flown_and_stops_after_three_seconds_without_refresh() {
        let mut w = world(1);
        take_off(&mut w, 0, 10.0);
        let t = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            vx: 0.0,
            vy: 2.0,
            vz: 0.0,
            type_mask: PositionTargetTypemask::from_bits_retain(0b0000_1111_1100_0111),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        });
        w.deliver(0, frame(&t));
        w.step(2_000_000);
        assert!((w.vehicle(0).velocity_ned()[1] - 2.0).abs() < 0.05);
        w.step(5_000_000);
        assert!(w.vehicle(0).velocity_ned()[1].abs() < 0.05, "stopped after the timeout");
    }

    #[test]
    fn a_local_ned_position_is_relative_to_the_ekf_origin() {
        let mut w = world(1);
        take_off(&mut w, 0, 10.0);
        let t = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: -20.0,
            y: 10.0,
            z: -15.0,
            type_mask: PositionTargetTypemask::from_bits_retain(0b0000_1111_1111_1000),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        });
        w.deliver(0, frame(&t));
        w.step(30_000_000);
        let p = w.vehicle(0).position_ned();
        assert!((p[0] + 20.0).abs() < 0.5 && (p[1] - 10.0).abs() < 0.5 && (p[2] + 15.0).abs() < 0.5, "{p:?}");
    }

    #[test]
    fn land_descends_and_disarms_on_touchdown() {
        let mut w = world(1);
        take_off(&mut w, 0, 10.0);
        assert_eq!(ack_of(&mut w, 0, 1, 21, [0.0; 7]), ACCEPTED);
        assert_eq!(w.vehicle(0).copter_mode(), Some(CopterMode::Land));
        w.step(40_000_000);
        assert!(w.vehicle(0).is_landed() && !w.vehicle(0).is_armed());
    }

    #[test]
    fn rtl_returns_home_climbing_to_rtl_alt_and_lands() {
        let mut w = world(1);
        take_off(&mut w, 0, 5.0);
        let t = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: 40.0,
            z: -5.0,
            type_mask: PositionTargetTypemask::from_bits_retain(0b0000_1111_1111_1000),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        });
        w.deliver(0, frame(&t));
        w.step(20_000_000);
        assert_eq!(ack_of(&mut w, 0, 1, 20, [0.0; 7]), ACCEPTED);
        let mut max_alt: f64 = 0.0;
        for _ in 0..900 {
            w.step(100_000);
            max_alt = max_alt.max(-w.vehicle(0).position_ned()[2]);
        }
        let p = w.vehicle(0).position_ned();
        assert!((max_alt - 15.0).abs() < 0.5, "RTL_ALT 1500 cm: climbed to {max_alt}");
        assert!(p[0].abs() < 1.0 && p[1].abs() < 1.0 && w.vehicle(0).is_landed() && !w.vehicle(0).is_armed(), "{p:?}");
    }

    #[test]
    fn telemetry_reports_the_mode_armed_flag_and_position_at_the_default_rates() {
        let mut w = world(1);
        take_off(&mut w, 0, 10.0);
        drain(&mut w, 0);
        w.step(1_000_000);
        let frames = drain(&mut w, 0);
        let count = |id: u32| frames.iter().filter(|f| f.message_id == id).count();
        assert_eq!(count(33), 10, "GLOBAL_POSITION_INT at 10 Hz");
        assert_eq!(count(0), 1, "HEARTBEAT at 1 Hz");
        assert_eq!(count(193), 1, "EKF_STATUS_REPORT at 1 Hz");
        let hb = frames.iter().find_map(|f| match &f.payload {
            swarm_sitl::codec::Payload::Message(MavMessage::HEARTBEAT(h)) => Some(h.clone()),
            _ => None,
        });
        let hb = hb.unwrap();
        assert_eq!(hb.custom_mode, 4);
        assert_eq!(hb.mavtype, MavType::MAV_TYPE_QUADROTOR);
        assert!(hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
        let gp = frames.iter().rev().find_map(|f| match &f.payload {
            swarm_sitl::codec::Payload::Message(MavMessage::GLOBAL_POSITION_INT(g)) => Some(g.clone()),
            _ => None,
        });
        assert!((gp.unwrap().relative_alt - 10_000).abs() < 300);
    }

    #[test]
    fn set_message_interval_changes_a_rate() {
        let mut w = world(1);
        assert_eq!(ack_of(&mut w, 0, 1, 511, [33.0, 500_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        drain(&mut w, 0);
        w.step(2_000_000);
        let n = drain(&mut w, 0).iter().filter(|f| f.message_id == 33).count();
        assert!((4..=5).contains(&n), "2 Hz for 2 s, got {n}");
    }

    /// COMMAND_INT with a raw command id, frame GLOBAL_RELATIVE_ALT.
    fn command_int(target: u8, command: u16, params: [f32; 4], x: i32, y: i32, z: f32) -> swarm_sitl::codec::Frame {
        let mut p = Vec::new();
        for v in params {
            p.extend_from_slice(&v.to_le_bytes());
        }
        p.extend_from_slice(&x.to_le_bytes());
        p.extend_from_slice(&y.to_le_bytes());
        p.extend_from_slice(&z.to_le_bytes());
        p.extend_from_slice(&command.to_le_bytes());
        p.extend_from_slice(&[target, 1, 3, 0, 0]);
        let mut out = vec![0xFD, p.len() as u8, 0, 0, 0, 255, 190, 75, 0, 0];
        out.extend_from_slice(&p);
        let crc = mavlink::calculate_crc(&out[1..], 158);
        out.extend_from_slice(&crc.to_le_bytes());
        let mut r = swarm_sitl::codec::FrameReader::new();
        r.push(&out);
        r.next_frame().unwrap()
    }

    #[test]
    fn command_int_sets_the_mode_arms_takes_off_and_repositions() {
        let mut w = world(1);
        w.advance_to(2_500_000);
        let ack = |w: &mut World, f| {
            drain(w, 0);
            w.deliver(0, f);
            w.step(10_000);
            acks(&drain(w, 0))
        };
        assert_eq!(ack(&mut w, command_int(1, 176, [1.0, 4.0, 0.0, 0.0], 0, 0, 0.0)), vec![(176, ACCEPTED)]);
        assert_eq!(ack(&mut w, command_int(1, 400, [1.0, 0.0, 0.0, 0.0], 0, 0, 0.0)), vec![(400, ACCEPTED)]);
        assert_eq!(ack(&mut w, command_int(1, 22, [0.0; 4], 0, 0, 8.0)), vec![(22, ACCEPTED)]);
        w.step(15_000_000);
        assert!((w.vehicle(0).position_ned()[2] + 8.0).abs() < 0.3);
        let here = w.vehicle(0).geo();
        let lat = ((here.lat + 30.0 / 111_320.0) * 1e7) as i32;
        assert_eq!(ack(&mut w, command_int(1, 192, [-1.0, 0.0, 0.0, f32::NAN], lat, (here.lon * 1e7) as i32, 12.0)), vec![(192, ACCEPTED)]);
        w.step(20_000_000);
        let p = w.vehicle(0).position_ned();
        assert!((p[0] - 30.0).abs() < 1.0 && (p[2] + 12.0).abs() < 0.5, "{p:?}");
    }

    #[test]
    fn a_mission_item_with_current_2_is_arducopters_guided_goto_and_is_acked() {
        let mut w = world(1);
        take_off(&mut w, 0, 10.0);
        let here = w.vehicle(0).geo();
        let item = MavMessage::MISSION_ITEM_INT(MISSION_ITEM_INT_DATA {
            x: ((here.lat - 20.0 / 111_320.0) * 1e7) as i32,
            y: (here.lon * 1e7) as i32,
            z: 10.0,
            command: MavCmd::MAV_CMD_NAV_WAYPOINT,
            target_system: 1,
            target_component: 1,
            frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT,
            current: 2,
            ..Default::default()
        });
        drain(&mut w, 0);
        w.deliver(0, frame(&item));
        w.step(20_000_000);
        let acked = drain(&mut w, 0).iter().any(|f| matches!(&f.payload,
            swarm_sitl::codec::Payload::Message(MavMessage::MISSION_ACK(a)) if a.mavtype == MavMissionResult::MAV_MISSION_ACCEPTED));
        assert!(acked);
        let p = w.vehicle(0).position_ned();
        assert!((p[0] + 20.0).abs() < 0.5, "{p:?}");
    }

    #[test]
    fn request_message_answers_autopilot_version_after_the_ack() {
        let mut w = world(1);
        drain(&mut w, 0);
        w.deliver(0, command(1, 512, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        w.step(10_000);
        let frames = drain(&mut w, 0);
        let ack = frames.iter().position(|f| f.message_id == 77).unwrap();
        let ver = frames.iter().position(|f| f.message_id == 148).unwrap();
        assert!(ack < ver);
    }
}

mod refusals {
    use super::flight::*;
    use super::gcs::*;
    use mavlink::dialects::ardupilotmega::*;

    const FAILED: u8 = 4;
    const UNSUPPORTED: u8 = 3;

    #[test]
    fn arming_before_the_gps_lock_fails() {
        let mut w = world(1);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), FAILED);
        assert!(!w.vehicle(0).is_armed());
    }

    #[test]
    fn guided_before_the_gps_lock_fails() {
        let mut w = world(1);
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, GUIDED, 0.0, 0.0, 0.0, 0.0, 0.0]), FAILED);
    }

    #[test]
    fn arming_in_land_or_rtl_fails() {
        let mut w = world(1);
        w.advance_to(3_000_000);
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, 9.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), FAILED);
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), FAILED);
    }

    #[test]
    fn takeoff_while_disarmed_or_outside_guided_fails() {
        let mut w = world(1);
        w.advance_to(3_000_000);
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, GUIDED, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 22, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0]), FAILED);
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 22, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0]), FAILED);
    }

    #[test]
    fn an_unknown_command_is_unsupported_even_one_the_dialect_does_not_know() {
        let mut w = world(1);
        assert_eq!(ack_of(&mut w, 0, 1, 31_999, [0.0; 7]), UNSUPPORTED);
        assert_eq!(ack_of(&mut w, 0, 1, 183, [0.0; 7]), UNSUPPORTED); // DO_SET_SERVO
    }

    #[test]
    fn an_unsimulated_mode_is_refused() {
        let mut w = world(1);
        w.advance_to(3_000_000);
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, 15.0, 0.0, 0.0, 0.0, 0.0, 0.0]), FAILED); // AUTOTUNE
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, 8.0, 0.0, 0.0, 0.0, 0.0, 0.0]), FAILED); // no such mode
    }

    #[test]
    fn disarming_in_flight_fails_unless_forced() {
        let mut w = world(1);
        take_off(&mut w, 0, 10.0);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [0.0; 7]), FAILED);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [0.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    }

    #[test]
    fn messages_for_another_system_are_ignored() {
        let mut w = world(2);
        w.advance_to(3_000_000);
        drain(&mut w, 0);
        w.deliver(0, command(2, 176, [1.0, GUIDED, 0.0, 0.0, 0.0, 0.0, 0.0]));
        w.step(10_000);
        assert!(acks(&drain(&mut w, 0)).is_empty());
        assert_eq!(w.vehicle(0).custom_mode(), 0);
        let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: 900.0,
            target_system: 2,
            target_component: 1,
            param_id: "WPNAV_SPEED".into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        });
        w.deliver(0, frame(&set));
        w.step(10_000);
        assert_eq!(w.vehicle(0).params.get(swarm_sitl::params::id::WPNAV_SPEED), 500.0);
    }
}

mod failsafe {
    use super::flight::*;
    use super::gcs::*;
    use swarm_sitl::mode::CopterMode;
    use swarm_sitl::World;

    #[test]
    fn losing_the_gcs_heartbeat_for_fs_gcs_timeout_triggers_rtl() {
        let mut cfg = quick(1);
        cfg.params.push(("FS_GCS_ENABLE".into(), 1.0));
        let mut w = World::new(&cfg).unwrap();
        w.advance_to(2_500_000);
        w.deliver(0, frame(&heartbeat()));
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, GUIDED, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 22, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0]), ACCEPTED);
        w.step(4_800_000);
        assert!(!w.vehicle(0).in_gcs_failsafe(), "FS_GCS_TIMEOUT is 5 s");
        w.step(400_000);
        assert!(w.vehicle(0).in_gcs_failsafe());
        assert_eq!(w.vehicle(0).copter_mode(), Some(CopterMode::Rtl));
        w.step(60_000_000);
        assert!(w.vehicle(0).is_landed() && !w.vehicle(0).is_armed(), "RTL lands and disarms");
    }

    #[test]
    fn heartbeats_keep_the_failsafe_away_and_land_is_chosen_by_fs_gcs_enable_5() {
        let mut cfg = quick(1);
        cfg.params.push(("FS_GCS_ENABLE".into(), 5.0));
        let mut w = World::new(&cfg).unwrap();
        w.advance_to(2_500_000);
        w.deliver(0, frame(&heartbeat()));
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, GUIDED, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 22, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 10.0]), ACCEPTED);
        for _ in 0..20 {
            w.deliver(0, frame(&heartbeat()));
            w.step(1_000_000);
        }
        assert!(!w.vehicle(0).in_gcs_failsafe());
        drain(&mut w, 0);
        w.step(5_100_000);
        assert!(w.vehicle(0).in_gcs_failsafe());
        assert_eq!(w.vehicle(0).copter_mode(), Some(CopterMode::Land));
        assert!(texts(&drain(&mut w, 0)).iter().any(|t| t.starts_with("GCS Failsafe")));
    }

    #[test]
    fn the_failsafe_is_off_by_default_as_on_arducopter() {
        let mut w = world(1);
        w.deliver(0, frame(&heartbeat()));
        take_off(&mut w, 0, 10.0);
        assert!(!w.vehicle(0).in_gcs_failsafe());
    }
}

mod params {
    use super::flight::*;
    use super::gcs::*;
    use mavlink::dialects::ardupilotmega::*;
    use swarm_sitl::codec::Payload;

    fn values(frames: &[swarm_sitl::codec::Frame]) -> Vec<(String, f32)> {
        frames
            .iter()
            .filter_map(|f| match &f.payload {
                Payload::Message(MavMessage::PARAM_VALUE(p)) => {
                    Some((p.param_id.to_str().unwrap().trim_end_matches('\0').to_string(), p.param_value))
                }
                _ => None,
            })
            .collect()
    }

    #[test]
    fn the_list_read_and_set_protocols_work_and_a_set_changes_the_flight() {
        let mut w = world(1);
        w.deliver(0, frame(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 })));
        w.step(10_000);
        let list = values(&drain(&mut w, 0));
        assert_eq!(list.len(), swarm_sitl::params::COUNT);
        assert!(list.contains(&("SYSID_THISMAV".to_string(), 1.0)));
        assert!(list.contains(&("MAV_SYSID".to_string(), 1.0)));
        assert!(list.contains(&("FS_GCS_TIMEOUT".to_string(), 5.0)));
        w.deliver(0, frame(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA { param_index: -1, target_system: 1, target_component: 1, param_id: "WPNAV_SPEED".into() })));
        w.step(10_000);
        assert_eq!(values(&drain(&mut w, 0)), vec![("WPNAV_SPEED".to_string(), 500.0)]);
        w.deliver(0, frame(&MavMessage::PARAM_SET(PARAM_SET_DATA { param_value: 200.0, target_system: 1, target_component: 1, param_id: "WPNAV_SPEED".into(), param_type: MavParamType::MAV_PARAM_TYPE_REAL32 })));
        w.step(10_000);
        assert_eq!(values(&drain(&mut w, 0)), vec![("WPNAV_SPEED".to_string(), 200.0)]);
        take_off(&mut w, 0, 10.0);
        let t = MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
            x: 100.0,
            z: -10.0,
            type_mask: PositionTargetTypemask::from_bits_retain(0b0000_1111_1111_1000),
            target_system: 1,
            target_component: 1,
            coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            ..Default::default()
        });
        w.deliver(0, frame(&t));
        w.step(10_000_000);
        let v = w.vehicle(0).velocity_ned();
        assert!((v[0] - 2.0).abs() < 0.05, "WPNAV_SPEED 200 cm/s: {v:?}");
    }
}

mod determinism {
    use super::gcs::*;
    use swarm_sitl::fault::{LinkFault, Selector};
    use swarm_sitl::{SitlConfig, World, CMAC};

    fn run(seed: u64) -> Vec<u8> {
        let mut cfg = SitlConfig::swarm(3, true, CMAC, seed);
        cfg.faults.links.push(LinkFault { vehicles: Selector::All, loss_pct: 20.0, latency_ms: 30.0, jitter_ms: 40.0 });
        let mut w = World::new(&cfg).unwrap();
        let mut all = Vec::new();
        for k in 0..400u64 {
            if k % 50 == 0 {
                for p in 0..3 {
                    w.deliver(p, command(p as u8 + 1, 176, [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
                }
            }
            w.step(25_000);
            for p in 0..w.len() {
                let out = w.take_output(p);
                all.extend_from_slice(&out.bytes);
                out.clear();
            }
        }
        all
    }

    #[test]
    fn two_runs_with_the_same_seed_send_the_same_bytes() {
        let a = run(7);
        assert!(a.len() > 10_000);
        assert_eq!(a, run(7));
        assert_ne!(a, run(8), "the seed drives the faults and the targets");
    }
}

mod malformed {
    use super::flight::*;
    use super::gcs::*;
    use bridging::rng::TaskRng;
    use swarm_sitl::codec::FrameReader;

    fn rng_bytes(rng: &mut TaskRng, n: usize) -> Vec<u8> {
        (0..n).map(|_| rng.below(256) as u8).collect()
    }

    #[test]
    fn random_and_mutated_frames_never_panic_and_the_vehicle_still_answers() {
        let mut w = world(1);
        let mut rng = TaskRng::new(42);
        let valid: Vec<Vec<u8>> = vec![
            command_long_bytes(1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            command_long_bytes(1, 176, [1.0, 4.0, 0.0, 0.0, 0.0, 0.0, 0.0]),
            command_long_bytes(1, 22, [f32::NAN, f32::INFINITY, 0.0, 0.0, 1e30, -1e30, f32::NAN]),
            command_long_bytes(1, 511, [f32::NAN, -1e30, 0.0, 0.0, 0.0, 0.0, 0.0]),
            bytes(&heartbeat()),
        ];
        let mut reader = FrameReader::new();
        for round in 0..20_000u32 {
            let mut b = match round % 4 {
                0 => {
                    let n = 1 + rng.below(300) as usize;
                    rng_bytes(&mut rng, n)
                }
                _ => valid[rng.below(valid.len() as u32) as usize].clone(),
            };
            match round % 4 {
                1 => {
                    // Flip a few bits (mostly caught by the CRC).
                    for _ in 0..=rng.below(3) {
                        let i = rng.below(b.len() as u32) as usize;
                        b[i] ^= 1 << rng.below(8);
                    }
                }
                2 => b.truncate(rng.below(b.len() as u32) as usize), // truncated
                3 => {
                    // A valid frame with out-of-range values and a recomputed CRC.
                    let len = b[1] as usize;
                    for _ in 0..4 {
                        let i = 10 + rng.below(len as u32) as usize;
                        b[i] = rng.below(256) as u8;
                    }
                    let extra = if b[7] == 76 { 152 } else { 50 };
                    let crc = mavlink::calculate_crc(&b[1..10 + len], extra);
                    b[10 + len..12 + len].copy_from_slice(&crc.to_le_bytes());
                }
                _ => {}
            }
            reader.push(&b);
            while let Some(f) = reader.next_frame() {
                w.deliver(0, f);
            }
            if round % 100 == 0 {
                w.step(10_000);
                drain(&mut w, 0);
            }
        }
        w.step(10_000);
        drain(&mut w, 0);
        // Still alive and answering.
        assert_eq!(ack_of(&mut w, 0, 1, 31_999, [0.0; 7]), 3);
        assert!(reader.discards.bad_crc > 0);
    }
}

mod faults {
    use super::flight::*;
    use super::gcs::*;
    use swarm_sitl::fault::{GpsLoss, LinkCut, LinkFault, Selector, VehicleFailure, VehicleRef};
    use swarm_sitl::mode::CopterMode;
    use swarm_sitl::{Failure, SitlConfig, VehicleId, World};

    fn cfg() -> SitlConfig {
        quick(2)
    }

    fn v(sysid: u8) -> VehicleRef {
        VehicleRef(VehicleId { network: 0, sysid })
    }

    #[test]
    fn a_cut_link_carries_nothing_until_restored() {
        let mut c = cfg();
        c.faults.cuts.push(LinkCut { vehicles: Selector::Some(vec![v(2)]), at_s: 1.0, restore_s: Some(3.0) });
        let mut w = World::new(&c).unwrap();
        w.step(1_000_000);
        drain(&mut w, 1);
        w.step(2_000_000);
        assert!(drain(&mut w, 1).is_empty());
        assert!(!drain(&mut w, 0).is_empty());
        w.step(1_000_000);
        assert!(!drain(&mut w, 1).is_empty());
    }

    #[test]
    fn packet_loss_drops_about_its_share() {
        let mut c = cfg();
        c.faults.links.push(LinkFault { vehicles: Selector::All, loss_pct: 30.0, ..Default::default() });
        let mut w = World::new(&c).unwrap();
        let mut got = 0;
        for _ in 0..100 {
            w.step(1_000_000);
            got += drain(&mut w, 0).iter().filter(|f| f.message_id == 33).count();
        }
        assert!((600..800).contains(&got), "about 700 of 1000 positions, got {got}");
    }

    #[test]
    fn a_silent_vehicle_stops_answering_and_a_falling_one_crashes_and_disarms() {
        let mut c = cfg();
        c.faults.failures.push(VehicleFailure { vehicle: v(1), at_s: 60.0, kind: Failure::Silent });
        c.faults.failures.push(VehicleFailure { vehicle: v(2), at_s: 60.0, kind: Failure::Fall });
        let mut w = World::new(&c).unwrap();
        take_off(&mut w, 0, 10.0);
        take_off(&mut w, 1, 10.0);
        w.advance_to(61_000_000);
        drain(&mut w, 0);
        w.deliver(0, command(1, 31_999, [0.0; 7]));
        w.step(3_000_000);
        assert!(drain(&mut w, 0).is_empty());
        assert!(w.vehicle(1).is_landed() && !w.vehicle(1).is_armed());
    }

    #[test]
    fn gps_loss_in_guided_lands_and_blocks_arming() {
        let mut c = cfg();
        c.faults.gps_loss.push(GpsLoss { vehicles: Selector::Some(vec![v(1)]), at_s: 30.0, restore_s: None });
        let mut w = World::new(&c).unwrap();
        take_off(&mut w, 0, 10.0);
        w.advance_to(31_000_000);
        assert_eq!(w.vehicle(0).copter_mode(), Some(CopterMode::Land));
        w.step(30_000_000);
        assert!(!w.vehicle(0).is_armed());
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), 4);
    }
}

mod targets {
    use bridging::TargetMotionSpec;
    use swarm_sitl::{SitlConfig, VehicleKind, World, CMAC};

    #[test]
    fn the_targets_are_ground_rovers_at_the_task_models_positions_at_each_decision() {
        let cfg = SitlConfig::swarm(3, true, CMAC, 5);
        let t = cfg.targets.clone().unwrap();
        let mut reference = TargetMotionSpec::RandomWalk.build(&t.task, 5);
        let mut p = reference.initial();
        let map = t.map();
        let mut w = World::new(&cfg).unwrap();
        assert_eq!(w.vehicle(3).kind, VehicleKind::Target);
        for k in 0..4usize {
            w.advance_to(k as u64 * 3_000_000);
            for (slot, at) in p.iter().enumerate() {
                let g = w.vehicle(3 + slot).geo();
                let want = map.map_to_geo(*at, 0.0);
                let e = map.geo_to_enu(g) - map.geo_to_enu(want);
                assert!(e.norm() < 0.05, "decision {k}, target {slot}: off by {} m", e.norm());
            }
            p = reference.advance(k, &p);
        }
    }
}

mod loopback {
    use super::gcs::*;
    use std::io::Read;
    use std::net::{TcpStream, UdpSocket};
    use std::time::{Duration, Instant};
    use swarm_sitl::codec::{Frame, FrameReader};
    use swarm_sitl::{Endpoints, Sitl, SitlConfig, CMAC};

    fn recv_frames(sock: &UdpSocket, reader: &mut FrameReader) -> Vec<Frame> {
        let mut buf = [0u8; 2048];
        let mut v = Vec::new();
        while let Ok((n, _)) = sock.recv_from(&mut buf) {
            reader.push(&buf[..n]);
            while let Some(f) = reader.next_frame() {
                v.push(f);
            }
            reader.clear();
        }
        v
    }

    /// Steps until `pred` holds on what `sock` receives, or fails after a wall-clock
    /// timeout (the wait is on the socket, the world advances only by steps).
    fn step_until(sitl: &mut Sitl, sock: &UdpSocket, mut pred: impl FnMut(&[Frame]) -> bool) -> Vec<Frame> {
        sock.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        let mut reader = FrameReader::new();
        let mut seen = Vec::new();
        let deadline = Instant::now() + Duration::from_secs(10);
        while Instant::now() < deadline {
            sitl.step(Duration::from_millis(50));
            seen.extend(recv_frames(sock, &mut reader));
            if pred(&seen) {
                return seen;
            }
        }
        panic!("condition not met within 10 s; saw {} frames", seen.len());
    }

    #[test]
    fn a_gcs_on_udp_gets_telemetry_and_acks_from_the_vehicle_it_writes_to() {
        let mut cfg = SitlConfig::swarm(2, false, CMAC, 0);
        cfg.endpoints = Endpoints::loopback_any();
        let mut sitl = Sitl::bind(cfg).unwrap();
        let addr = sitl.endpoints()[1].udp.unwrap();
        let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
        gcs.send_to(&bytes(&heartbeat()), addr).unwrap();
        gcs.send_to(&command_long_bytes(2, 31_999, [0.0; 7]), addr).unwrap();
        let seen = step_until(&mut sitl, &gcs, |f| f.iter().any(|f| f.message_id == 0) && !acks(f).is_empty());
        assert!(seen.iter().all(|f| f.system_id == 2), "only vehicle 2 talks to this peer");
        assert_eq!(acks(&seen), vec![(31_999, 3)]);
    }

    #[test]
    fn every_vehicle_sends_to_the_out_address_and_networks_past_254_use_the_next_port() {
        // Two adjacent free ports, chosen by the OS for the first.
        let (gcs0, gcs1) = (0..50)
            .find_map(|_| {
                let a = UdpSocket::bind("127.0.0.1:0").ok()?;
                let b = UdpSocket::bind(("127.0.0.1", a.local_addr().ok()?.port().checked_add(1)?)).ok()?;
                Some((a, b))
            })
            .expect("two adjacent free UDP ports");
        let mut cfg = SitlConfig::swarm(256, false, CMAC, 0);
        cfg.endpoints = Endpoints { tcp_base: None, udp_base: None, out: vec![gcs0.local_addr().unwrap()], ..Endpoints::loopback_any() };
        let mut sitl = Sitl::bind(cfg).unwrap();
        assert_eq!(sitl.endpoints()[254].id, swarm_sitl::VehicleId { network: 1, sysid: 1 });
        let seen = step_until(&mut sitl, &gcs0, |f| {
            let mut ids: Vec<u8> = f.iter().filter(|f| f.message_id == 0).map(|f| f.system_id).collect();
            ids.sort_unstable();
            ids.dedup();
            ids.len() == 254
        });
        assert!(seen.iter().all(|f| f.system_id >= 1 && f.system_id <= 254));
        let net1 = step_until(&mut sitl, &gcs1, |f| f.iter().filter(|f| f.message_id == 0).count() >= 2);
        let mut ids: Vec<u8> = net1.iter().map(|f| f.system_id).collect();
        ids.sort_unstable();
        ids.dedup();
        assert_eq!(ids, vec![1, 2], "network 1 holds sysids 1 and 2");
    }

    #[test]
    fn all_networks_can_share_one_out_address() {
        let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut cfg = SitlConfig::swarm(256, false, CMAC, 0);
        cfg.out_port_per_network = false;
        cfg.endpoints = Endpoints { tcp_base: None, udp_base: None, out: vec![gcs.local_addr().unwrap()], ..Endpoints::loopback_any() };
        let mut sitl = Sitl::bind(cfg).unwrap();
        // 256 vehicles, 254 + 2 sysids over two networks: sysids 1 and 2 each come from two
        // source addresses.
        let seen = step_until(&mut sitl, &gcs, |f| f.iter().filter(|f| f.message_id == 0).count() >= 256);
        let ones = seen.iter().filter(|f| f.message_id == 0 && f.system_id == 1).count();
        assert!(ones >= 2, "sysid 1 of both networks reached the one address");
    }

    #[test]
    fn a_tcp_client_on_the_arducopter_port_convention_gets_heartbeats() {
        let mut cfg = SitlConfig::swarm(1, false, CMAC, 0);
        cfg.endpoints = Endpoints::loopback_any();
        let mut sitl = Sitl::bind(cfg).unwrap();
        let mut c = TcpStream::connect(sitl.endpoints()[0].tcp.unwrap()).unwrap();
        c.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        let mut reader = FrameReader::new();
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut buf = [0u8; 4096];
        let mut heartbeats = 0;
        while heartbeats < 2 && Instant::now() < deadline {
            sitl.step(Duration::from_millis(100));
            if let Ok(n) = c.read(&mut buf) {
                reader.push(&buf[..n]);
                while let Some(f) = reader.next_frame() {
                    heartbeats += (f.message_id == 0) as u32;
                }
            }
        }
        assert!(heartbeats >= 2);
    }

    #[test]
    fn garbage_on_the_socket_is_ignored() {
        let mut cfg = SitlConfig::swarm(1, false, CMAC, 0);
        cfg.endpoints = Endpoints::loopback_any();
        let mut sitl = Sitl::bind(cfg).unwrap();
        let addr = sitl.endpoints()[0].udp.unwrap();
        let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
        for i in 0..200u32 {
            let junk: Vec<u8> = (0..(i % 300)).map(|k| (k * 7 + i) as u8 | if k == 0 { 0xFD } else { 0 }).collect();
            gcs.send_to(&junk, addr).unwrap();
        }
        gcs.send_to(&command_long_bytes(1, 31_999, [0.0; 7]), addr).unwrap();
        let seen = step_until(&mut sitl, &gcs, |f| !acks(f).is_empty());
        assert_eq!(acks(&seen), vec![(31_999, 3)]);
    }

    fn stepped_run_bytes() -> std::collections::BTreeMap<u8, Vec<u8>> {
        let sink = UdpSocket::bind("127.0.0.1:0").unwrap();
        sink.set_read_timeout(Some(Duration::from_millis(200))).unwrap();
        let mut cfg = SitlConfig::swarm(1, true, CMAC, 3);
        cfg.endpoints = Endpoints { tcp_base: None, udp_base: None, out: vec![sink.local_addr().unwrap()], ..Endpoints::loopback_any() };
        let mut sitl = Sitl::bind(cfg).unwrap();
        let mut by_sysid: std::collections::BTreeMap<u8, Vec<u8>> = Default::default();
        let mut buf = [0u8; 2048];
        for _ in 0..100 {
            sitl.step(Duration::from_millis(50));
            // Loopback delivers what was sent before the step returned; drain it all.
            sink.set_nonblocking(true).unwrap();
            while let Ok((n, _)) = sink.recv_from(&mut buf) {
                by_sysid.entry(buf[5]).or_default().extend_from_slice(&buf[..n]);
            }
        }
        by_sysid
    }

    #[test]
    fn two_stepped_runs_with_the_same_seed_put_the_same_bytes_on_the_wire() {
        let a = stepped_run_bytes();
        assert_eq!(a.len(), 3, "the copter and both targets sent");
        assert_eq!(a, stepped_run_bytes());
    }

    #[test]
    fn a_real_time_run_stops_on_its_handle() {
        let mut cfg = SitlConfig::swarm(1, false, CMAC, 0);
        cfg.endpoints = Endpoints::loopback_any();
        cfg.speedup = 10.0;
        let running = Sitl::bind(cfg).unwrap().spawn();
        std::thread::sleep(Duration::from_millis(200));
        let sitl = running.shutdown().unwrap();
        assert!(sitl.world().now_us() > 0);
    }
}

mod signing {
    //! MAVLink 2 signing as a signing ArduPilot does it, over loopback UDP in stepped mode.
    use super::gcs::*;
    use mavlink::dialects::ardupilotmega::*;
    use std::net::UdpSocket;
    use swarm_sitl::mav_signing::{self, Key, Rejection, Signer};
    use std::time::{Duration, Instant};
    use swarm_sitl::codec::{self, Frame, FrameReader};
    use swarm_sitl::{Endpoints, Sitl, SitlConfig, CMAC};

    const KEY: Key = Key([0x42; 32]);

    fn sitl(key: Option<Key>) -> (Sitl, UdpSocket, std::net::SocketAddr) {
        let mut cfg = SitlConfig::swarm(1, false, CMAC, 0);
        cfg.endpoints = Endpoints::loopback_any();
        cfg.signing_key = key;
        let sitl = Sitl::bind(cfg).unwrap();
        let addr = sitl.endpoints()[0].udp.unwrap();
        let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
        gcs.set_read_timeout(Some(Duration::from_millis(10))).unwrap();
        (sitl, gcs, addr)
    }

    fn signed(signer: &mut Signer, mut frame: Vec<u8>) -> Vec<u8> {
        assert!(codec::sign(&mut frame, signer));
        frame
    }

    /// Steps the SITL `steps` times by 50 ms, returning every frame the GCS socket got.
    fn step_and_read(sitl: &mut Sitl, gcs: &UdpSocket, steps: usize) -> Vec<Frame> {
        let mut reader = FrameReader::new();
        let mut buf = [0u8; 2048];
        let mut seen = Vec::new();
        for _ in 0..steps {
            sitl.step(Duration::from_millis(50));
            while let Ok((n, _)) = gcs.recv_from(&mut buf) {
                reader.push(&buf[..n]);
                reader.finish_datagram(|f| seen.push(f));
            }
        }
        seen
    }

    /// Steps until a COMMAND_ACK arrives (10 s wall-clock limit).
    fn until_ack(sitl: &mut Sitl, gcs: &UdpSocket) -> Vec<Frame> {
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut seen = Vec::new();
        while Instant::now() < deadline {
            seen.extend(step_and_read(sitl, gcs, 1));
            if !acks(&seen).is_empty() {
                return seen;
            }
        }
        panic!("no COMMAND_ACK within 10 s; saw {} frames", seen.len());
    }

    fn refused(sitl: &Sitl, why: Rejection) -> u64 {
        sitl.signing_refusals()[why.index()]
    }

    #[test]
    fn a_signing_vehicle_answers_only_frames_signed_with_its_key_and_only_once() {
        let (mut sitl, gcs, addr) = sitl(Some(KEY));
        let mut ours = Signer::new(KEY, 0, mav_signing::timestamp_now());
        let mut theirs = Signer::new(Key([0x43; 32]), 0, mav_signing::timestamp_now());
        // Unknown command 31999: answered MAV_RESULT_UNSUPPORTED (3) when accepted at all.
        gcs.send_to(&command_long_bytes(1, 31_999, [0.0; 7]), addr).unwrap();
        gcs.send_to(&signed(&mut theirs, command_long_bytes(1, 31_999, [0.0; 7])), addr).unwrap();
        let seen = step_and_read(&mut sitl, &gcs, 10);
        assert!(acks(&seen).is_empty(), "an unsigned or wrongly signed command was answered");
        assert_eq!((refused(&sitl, Rejection::Unsigned), refused(&sitl, Rejection::BadSignature)), (1, 1));

        let good = signed(&mut ours, command_long_bytes(1, 31_999, [0.0; 7]));
        gcs.send_to(&good, addr).unwrap();
        let seen = until_ack(&mut sitl, &gcs);
        assert_eq!(acks(&seen), vec![(31_999, 3)]);
        // Everything the vehicle sends is signed with the key, and verifies in order.
        let mut check = Signer::new(KEY, 0, mav_signing::timestamp_now());
        assert!(!seen.is_empty());
        for f in &seen {
            let bytes = f.signed.as_ref().expect("an unsigned frame from a signing vehicle");
            assert_eq!(check.verify(bytes), Ok(()), "message {}", f.message_id);
        }

        gcs.send_to(&good, addr).unwrap();
        let seen = step_and_read(&mut sitl, &gcs, 10);
        assert!(acks(&seen).is_empty(), "a replayed command was answered");
        assert_eq!(refused(&sitl, Rejection::Replayed), 1);
    }

    #[test]
    fn unsigned_radio_status_is_accepted_as_ardupilot_accepts_it() {
        let (mut sitl, gcs, addr) = sitl(Some(KEY));
        let radio = MavMessage::RADIO_STATUS(RADIO_STATUS_DATA { rssi: 200, remrssi: 190, txbuf: 90, ..Default::default() });
        gcs.send_to(&bytes(&radio), addr).unwrap();
        step_and_read(&mut sitl, &gcs, 4);
        assert_eq!(sitl.signing_refusals().iter().sum::<u64>(), 0);
    }

    #[test]
    fn setup_signing_turns_signing_on_and_an_all_zero_key_turns_it_off() {
        let (mut sitl, gcs, addr) = sitl(None);
        assert!(!sitl.signs(0));
        let setup = |key: [u8; 32], ts: u64| {
            bytes(&MavMessage::SETUP_SIGNING(SETUP_SIGNING_DATA { initial_timestamp: ts, target_system: 1, target_component: 1, secret_key: key }))
        };
        gcs.send_to(&setup(KEY.0, mav_signing::timestamp_now()), addr).unwrap();
        step_and_read(&mut sitl, &gcs, 2);
        assert!(sitl.signs(0), "SETUP_SIGNING did not turn signing on");
        gcs.send_to(&command_long_bytes(1, 31_999, [0.0; 7]), addr).unwrap();
        assert!(acks(&step_and_read(&mut sitl, &gcs, 6)).is_empty());
        assert_eq!(refused(&sitl, Rejection::Unsigned), 1);

        let mut ours = Signer::new(KEY, 0, mav_signing::timestamp_now());
        gcs.send_to(&signed(&mut ours, command_long_bytes(1, 31_999, [0.0; 7])), addr).unwrap();
        let seen = until_ack(&mut sitl, &gcs);
        assert!(seen.iter().all(|f| f.signed.is_some()));

        // Turning it off needs a signed SETUP_SIGNING now.
        gcs.send_to(&setup([0; 32], 0), addr).unwrap();
        step_and_read(&mut sitl, &gcs, 2);
        assert!(sitl.signs(0), "an unsigned SETUP_SIGNING turned signing off");
        gcs.send_to(&signed(&mut ours, setup([0; 32], 0)), addr).unwrap();
        step_and_read(&mut sitl, &gcs, 2);
        assert!(!sitl.signs(0));
        gcs.send_to(&command_long_bytes(1, 31_999, [0.0; 7]), addr).unwrap();
        assert_eq!(acks(&until_ack(&mut sitl, &gcs)), vec![(31_999, 3)]);
    }
}

mod mission {
    use std::path::Path;
    use swarm_sitl::{VehicleId, VehicleKind};

    #[test]
    fn the_paper_mission_simulates_three_copters_and_two_targets() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions/paper-3-agents.yaml");
        let m = swarm_mission::Mission::load(&path).unwrap();
        let cfg = swarm_sitl::mission::config_from_mission(&m, 0);
        cfg.validate().unwrap();
        let ids: Vec<(VehicleId, VehicleKind)> = cfg.vehicles.iter().map(|v| (v.id, v.kind)).collect();
        assert_eq!(ids.len(), 5);
        assert_eq!(ids[0], (VehicleId { network: 0, sysid: 1 }, VehicleKind::Copter));
        assert_eq!(ids[3], (VehicleId { network: 0, sysid: 101 }, VehicleKind::Target));
        assert_eq!(cfg.targets.unwrap().decision_period_s, m.decision_period.as_secs_f64());
        assert_eq!(cfg.ekf_ready_s, 40.0, "ArduCopter's EKF delay");
    }

    #[test]
    fn the_swarm_mission_simulates_its_twenty_targets_where_the_k_target_model_puts_them() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../missions/swarm-1000.yaml");
        let m = swarm_mission::Mission::load(&path).unwrap();
        let cfg = swarm_sitl::mission::config_from_mission(&m, 0);
        cfg.validate().unwrap();
        let targets: Vec<_> = cfg.vehicles.iter().filter(|v| v.kind == VehicleKind::Target).collect();
        assert_eq!(targets.len(), 20);
        assert_eq!(cfg.targets.as_ref().unwrap().nodes.len(), 20);
        let start = m.target_motion().build(&m.task, m.target_seed).initial();
        assert_eq!(start.len(), 20);
        for (k, t) in targets.iter().enumerate() {
            let want = m.frame.map_to_geo(start[k], 0.0);
            let e = m.frame.geo_to_enu(t.home) - m.frame.geo_to_enu(want);
            assert!(e.norm() < 1e-6, "target T{} starts {} m off the model's position", k + 1, e.norm());
        }
    }
}

mod arming {
    use super::flight::*;
    use super::gcs::*;
    use mavlink::dialects::ardupilotmega::*;
    use swarm_sitl::{SitlConfig, World, CMAC};

    const FAILED: u8 = 4;
    const ARM: [f32; 7] = [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];

    /// Sends an arm command at the current time; returns the ACK and the texts sent with it.
    fn arm(w: &mut World) -> (u8, Vec<String>) {
        drain(w, 0);
        w.deliver(0, command(1, 400, ARM));
        w.step(10_000);
        let frames = drain(w, 0);
        let a = acks(&frames);
        assert_eq!(a.len(), 1, "{a:?}");
        (a[0].1, texts(&frames))
    }

    #[test]
    fn the_default_ekf_delay_is_arducopters_40_s() {
        let cfg = SitlConfig::swarm(1, false, CMAC, 0);
        assert_eq!(cfg.ekf_ready_s, 40.0);
        let mut w = World::new(&cfg).unwrap();
        w.advance_to(39_000_000);
        assert_eq!(arm(&mut w).0, FAILED);
        w.advance_to(40_500_000);
        assert_eq!(arm(&mut w).0, ACCEPTED);
    }

    #[test]
    fn arming_is_refused_with_arducopters_texts_until_the_ekf_uses_the_gps() {
        let mut cfg = SitlConfig::swarm(1, false, CMAC, 0);
        cfg.ekf_ready_s = 10.0;
        let mut w = World::new(&cfg).unwrap();
        w.advance_to(500_000);
        let (r, t) = arm(&mut w);
        assert_eq!(r, FAILED);
        assert_eq!(t, vec!["Arm: GPS 1: Bad fix".to_string()], "before the GPS fix");
        w.advance_to(5_000_000);
        let (r, t) = arm(&mut w);
        assert_eq!(r, FAILED);
        assert_eq!(t, vec!["Arm: AHRS: waiting for home".to_string()], "fix, but the EKF does not use it yet");
        // GUIDED needs the position estimate too.
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, GUIDED, 0.0, 0.0, 0.0, 0.0, 0.0]), FAILED);
        drain(&mut w, 0);
        w.advance_to(10_500_000);
        let t = texts(&drain(&mut w, 0));
        assert!(t.contains(&"EKF3 IMU0 is using GPS".to_string()), "{t:?}");
        let (r, t) = arm(&mut w);
        assert_eq!(r, ACCEPTED, "{t:?}");
        assert!(t.contains(&"Arming motors".to_string()));
    }

    #[test]
    fn the_prearm_bit_and_the_ekf_flags_follow_the_ekf() {
        let mut cfg = SitlConfig::swarm(1, false, CMAC, 0);
        cfg.ekf_ready_s = 10.0;
        let mut w = World::new(&cfg).unwrap();
        w.advance_to(9_000_000);
        let frames = drain(&mut w, 0);
        let s = last_sys_status(&frames).unwrap();
        let prearm = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
        assert!(s.onboard_control_sensors_present.contains(prearm) && s.onboard_control_sensors_enabled.contains(prearm));
        assert!(!s.onboard_control_sensors_health.contains(prearm), "pre-arm checks fail before the EKF is ready");
        assert!(s.onboard_control_sensors_health.contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS), "the GPS itself has its fix");
        let f = last_ekf_flags(&frames).unwrap();
        assert!(f.contains(EkfStatusFlags::EKF_ATTITUDE) && f.contains(EkfStatusFlags::EKF_CONST_POS_MODE));
        assert!(!f.contains(EkfStatusFlags::EKF_POS_HORIZ_ABS) && !f.contains(EkfStatusFlags::EKF_PRED_POS_HORIZ_ABS));
        assert!(!frames.iter().any(|f| f.message_id == 242), "no HOME_POSITION before home is set");
        w.advance_to(12_000_000);
        let frames = drain(&mut w, 0);
        let s = last_sys_status(&frames).unwrap();
        assert!(s.onboard_control_sensors_health.contains(prearm));
        let f = last_ekf_flags(&frames).unwrap();
        for flag in [
            EkfStatusFlags::EKF_ATTITUDE,
            EkfStatusFlags::EKF_VELOCITY_HORIZ,
            EkfStatusFlags::EKF_POS_HORIZ_REL,
            EkfStatusFlags::EKF_POS_HORIZ_ABS,
            EkfStatusFlags::EKF_PRED_POS_HORIZ_REL,
            EkfStatusFlags::EKF_PRED_POS_HORIZ_ABS,
        ] {
            assert!(f.contains(flag), "{flag:?} once the EKF uses the GPS");
        }
        assert!(!f.contains(EkfStatusFlags::EKF_CONST_POS_MODE));
        w.advance_to(17_000_000);
        assert!(drain(&mut w, 0).iter().any(|f| f.message_id == 242), "HOME_POSITION once home is set");
    }

    #[test]
    fn failing_prearm_checks_are_reported_every_30_s_while_disarmed() {
        let mut cfg = SitlConfig::swarm(1, false, CMAC, 0);
        cfg.ekf_ready_s = 45.0;
        let mut w = World::new(&cfg).unwrap();
        let mut seen: Vec<(u64, String)> = Vec::new();
        for _ in 0..800 {
            w.step(100_000);
            for t in texts(&drain(&mut w, 0)) {
                if t.starts_with("PreArm:") {
                    seen.push((w.now_us() / 1_000_000, t));
                }
            }
        }
        assert_eq!(seen, vec![(31, "PreArm: AHRS: waiting for home".to_string())], "one report 30 s after boot, none once the checks pass");
    }

    #[test]
    fn force_arming_skips_the_checks() {
        let mut w = World::new(&SitlConfig::swarm(1, false, CMAC, 0)).unwrap();
        w.advance_to(1_000_000);
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 2989.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        assert!(w.vehicle(0).is_armed());
    }

    #[test]
    fn get_home_position_fails_until_home_is_set() {
        let mut cfg = SitlConfig::swarm(1, false, CMAC, 0);
        cfg.ekf_ready_s = 5.0;
        let mut w = World::new(&cfg).unwrap();
        w.advance_to(3_000_000);
        assert_eq!(ack_of(&mut w, 0, 1, 410, [0.0; 7]), FAILED);
        w.advance_to(6_000_000);
        assert!(w.vehicle(0).home_is_set());
        assert_eq!(ack_of(&mut w, 0, 1, 410, [0.0; 7]), ACCEPTED);
    }
}

mod gcs_identity {
    use super::flight::*;
    use super::gcs::*;
    use mavlink::dialects::ardupilotmega::*;
    use swarm_sitl::codec::{Payload, Sender};
    use swarm_sitl::mode::CopterMode;
    use swarm_sitl::World;

    fn airborne_with_failsafe() -> World {
        let mut cfg = quick(1);
        cfg.params.push(("FS_GCS_ENABLE".into(), 1.0));
        let mut w = World::new(&cfg).unwrap();
        take_off(&mut w, 0, 10.0);
        // The GCS (255) is heard once: from now on its silence counts.
        w.deliver(0, frame(&heartbeat()));
        w.step(10_000);
        w
    }

    fn param(w: &mut World, name: &str) -> Option<f32> {
        drain(w, 0);
        w.deliver(0, frame(&MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA { param_index: -1, target_system: 1, target_component: 1, param_id: name.into() })));
        w.step(10_000);
        drain(w, 0).iter().find_map(|f| match &f.payload {
            Payload::Message(MavMessage::PARAM_VALUE(p)) if p.param_id.to_str().unwrap().trim_end_matches('\0') == name => Some(p.param_value),
            _ => None,
        })
    }

    #[test]
    fn a_heartbeat_from_another_system_does_not_reset_the_gcs_failsafe() {
        let mut w = airborne_with_failsafe();
        // The controller's GCS (255) goes quiet; a second ground station (254) keeps beating.
        let other = Sender { system_id: 254, component_id: 190 };
        for _ in 0..8 {
            w.deliver(0, frame_from(other, &heartbeat()));
            w.step(1_000_000);
        }
        assert!(w.vehicle(0).in_gcs_failsafe(), "254 is not SYSID_MYGCS");
        assert_eq!(w.vehicle(0).copter_mode(), Some(CopterMode::Rtl));
    }

    #[test]
    fn mav_gcs_sysid_chooses_the_gcs_and_both_names_read_the_same_value() {
        let mut w = airborne_with_failsafe();
        assert_eq!(param(&mut w, "SYSID_MYGCS"), Some(255.0));
        assert_eq!(param(&mut w, "MAV_GCS_SYSID"), Some(255.0));
        assert_eq!(param(&mut w, "FS_GCS_ENABLE"), Some(1.0));
        assert_eq!(param(&mut w, "FS_GCS_TIMEOUT"), Some(5.0));
        w.deliver(0, frame(&MavMessage::PARAM_SET(PARAM_SET_DATA { param_value: 254.0, target_system: 1, target_component: 1, param_id: "MAV_GCS_SYSID".into(), param_type: MavParamType::MAV_PARAM_TYPE_INT16 })));
        w.step(10_000);
        assert_eq!(param(&mut w, "SYSID_MYGCS"), Some(254.0));
        let other = Sender { system_id: 254, component_id: 190 };
        for _ in 0..8 {
            w.deliver(0, frame_from(other, &heartbeat()));
            w.step(1_000_000);
        }
        assert!(!w.vehicle(0).in_gcs_failsafe(), "254 is now the GCS");
    }

    #[test]
    fn the_failsafe_on_the_ground_disarms_and_clears_when_the_gcs_returns() {
        let mut cfg = quick(1);
        cfg.params.push(("FS_GCS_ENABLE".into(), 1.0));
        let mut w = World::new(&cfg).unwrap();
        w.advance_to(2_500_000);
        w.deliver(0, frame(&heartbeat()));
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        drain(&mut w, 0);
        w.step(6_000_000);
        let t = texts(&drain(&mut w, 0));
        assert!(t.contains(&"GCS Failsafe - Disarming".to_string()), "{t:?}");
        assert!(!w.vehicle(0).is_armed());
        w.deliver(0, frame(&heartbeat()));
        w.step(100_000);
        assert!(texts(&drain(&mut w, 0)).contains(&"GCS Failsafe Cleared".to_string()));
        assert!(!w.vehicle(0).in_gcs_failsafe());
    }
}

mod new_faults {
    use super::flight::*;
    use super::gcs::*;
    use mavlink::dialects::ardupilotmega::*;
    use swarm_sitl::fault::{BatteryFault, ModeChange, ModeRef, Reboot, TelemetryStop, VehicleRef};
    use swarm_sitl::mode::CopterMode;
    use swarm_sitl::{BatteryLevel, SitlConfig, VehicleId, World};

    fn v1() -> VehicleRef {
        VehicleRef(VehicleId { network: 0, sysid: 1 })
    }

    fn flying(cfg: SitlConfig) -> World {
        let mut w = World::new(&cfg).unwrap();
        take_off(&mut w, 0, 10.0);
        w
    }

    #[test]
    fn a_pilot_mode_switch_changes_the_mode_the_heartbeat_shows_without_a_text() {
        let mut cfg = quick(1);
        cfg.faults.mode_changes.push(ModeChange { vehicle: v1(), at_s: 30.0, mode: ModeRef(CopterMode::Loiter) });
        let mut w = flying(cfg);
        w.advance_to(29_000_000);
        drain(&mut w, 0);
        let before = w.vehicle(0).position_ned();
        w.advance_to(33_000_000);
        let frames = drain(&mut w, 0);
        assert_eq!(last_heartbeat(&frames).unwrap().custom_mode, 5, "LOITER");
        assert!(texts(&frames).is_empty(), "ArduCopter sends no text for an RC mode change: {:?}", texts(&frames));
        let p = w.vehicle(0).position_ned();
        assert!((p[2] - before[2]).abs() < 0.3, "LOITER holds: {before:?} -> {p:?}");
        // The GCS can take it back.
        assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, GUIDED, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    }

    #[test]
    fn the_battery_failsafe_warns_as_arducopter_and_returns_home() {
        let mut cfg = quick(1);
        cfg.faults.battery.push(BatteryFault { vehicle: v1(), at_s: 30.0, level: BatteryLevel::Low });
        let mut w = flying(cfg);
        w.advance_to(29_900_000);
        drain(&mut w, 0);
        w.advance_to(31_500_000);
        let frames = drain(&mut w, 0);
        let t = texts(&frames);
        assert_eq!(t, vec!["Battery 1 is low 10.40V used 2200 mAh".to_string(), "Battery Failsafe".to_string()]);
        assert_eq!(w.vehicle(0).copter_mode(), Some(CopterMode::Rtl), "BATT_FS_LOW_ACT 2: RTL");
        let s = last_sys_status(&frames).unwrap();
        assert_eq!((s.voltage_battery, s.battery_remaining), (10_400, 15));
        assert!(!s.onboard_control_sensors_health.contains(MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY));
        assert_eq!(last_heartbeat(&frames).unwrap().system_status, MavState::MAV_STATE_CRITICAL);
        w.step(60_000_000);
        assert!(w.vehicle(0).is_landed() && !w.vehicle(0).is_armed());
        drain(&mut w, 0);
        w.deliver(0, command(1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        w.step(10_000);
        let frames = drain(&mut w, 0);
        assert_eq!(acks(&frames), vec![(400, 4)]);
        assert!(texts(&frames).contains(&"Arm: Battery 1 low voltage failsafe".to_string()));
    }

    #[test]
    fn a_critical_battery_lands_per_batt_fs_crt_act() {
        let mut cfg = quick(1);
        cfg.faults.battery.push(BatteryFault { vehicle: v1(), at_s: 30.0, level: BatteryLevel::Critical });
        let mut w = flying(cfg);
        w.advance_to(31_000_000);
        assert_eq!(w.vehicle(0).copter_mode(), Some(CopterMode::Land));
        assert!(w.vehicle(0).in_battery_failsafe());
    }

    #[test]
    fn a_copter_rebooting_in_the_air_falls_goes_silent_and_boots_disarmed_on_the_ground() {
        let mut cfg = quick(1);
        cfg.faults.reboots.push(Reboot { vehicle: v1(), at_s: 30.0, down_s: 3.0 });
        let mut w = flying(cfg);
        w.advance_to(30_000_000);
        drain(&mut w, 0);
        w.advance_to(32_900_000);
        assert!(drain(&mut w, 0).is_empty(), "silent while down");
        assert!(w.vehicle(0).is_rebooting());
        w.deliver(0, command(1, 31_999, [0.0; 7]));
        w.advance_to(33_000_000);
        assert!(acks(&drain(&mut w, 0)).is_empty(), "no answers while down");
        w.advance_to(34_500_000);
        let frames = drain(&mut w, 0);
        let hb = last_heartbeat(&frames).expect("heartbeats again after the boot");
        assert_eq!(hb.custom_mode, 0, "boots in STABILIZE");
        assert!(!hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED));
        let v = w.vehicle(0);
        assert!(v.is_landed() && !v.is_armed() && !v.is_rebooting() && v.position_ned()[2] == 0.0);
        assert_eq!(v.boot_time_us(), 33_000_000);
        let boot_ms = messages(&frames).iter().find_map(|m| match m {
            MavMessage::GLOBAL_POSITION_INT(g) => Some(g.time_boot_ms),
            _ => None,
        });
        assert!(boot_ms.unwrap() < 2_000, "time_boot_ms restarts at the boot: {boot_ms:?}");
        // The EKF warms up again (2 s here) before arming is possible.
        assert!(!w.vehicle(0).home_is_set());
        w.advance_to(35_500_000);
        assert!(w.vehicle(0).home_is_set());
        assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    }

    #[test]
    fn stopped_telemetry_leaves_the_heartbeat_and_restarts_on_request() {
        let mut cfg = quick(1);
        cfg.faults.telemetry_stops.push(TelemetryStop { vehicle: v1(), at_s: 5.0 });
        let mut w = World::new(&cfg).unwrap();
        w.advance_to(5_100_000);
        drain(&mut w, 0);
        w.step(3_000_000);
        let ids: Vec<u32> = drain(&mut w, 0).iter().map(|f| f.message_id).collect();
        assert!(!ids.is_empty() && ids.iter().all(|id| *id == 0), "only HEARTBEAT: {ids:?}");
        w.deliver(0, frame(&MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
            req_message_rate: 5,
            target_system: 1,
            target_component: 1,
            req_stream_id: MavDataStream::MAV_DATA_STREAM_POSITION,
            start_stop: 1,
        })));
        assert_eq!(ack_of(&mut w, 0, 1, 511, [24.0, 200_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
        w.step(1_000_000);
        let frames = drain(&mut w, 0);
        let n = |id: u32| frames.iter().filter(|f| f.message_id == id).count();
        assert!((4..=6).contains(&n(33)), "GLOBAL_POSITION_INT at 5 Hz: {}", n(33));
        assert!((4..=6).contains(&n(24)), "GPS_RAW_INT at 5 Hz: {}", n(24));
        assert_eq!(n(1), 0, "SYS_STATUS was not asked for");
    }

    #[test]
    fn runs_with_the_new_faults_repeat_byte_for_byte() {
        let run = || {
            let mut cfg = quick(2);
            let v2 = VehicleRef(VehicleId { network: 0, sysid: 2 });
            cfg.faults.mode_changes.push(ModeChange { vehicle: v1(), at_s: 4.0, mode: ModeRef(CopterMode::Loiter) });
            cfg.faults.battery.push(BatteryFault { vehicle: v2, at_s: 5.0, level: BatteryLevel::Low });
            cfg.faults.reboots.push(Reboot { vehicle: v2, at_s: 6.0, down_s: 1.0 });
            cfg.faults.telemetry_stops.push(TelemetryStop { vehicle: v1(), at_s: 7.0 });
            let mut w = World::new(&cfg).unwrap();
            let mut all = Vec::new();
            for _ in 0..100 {
                w.step(100_000);
                for p in 0..w.len() {
                    let out = w.take_output(p);
                    all.extend_from_slice(&out.bytes);
                    out.clear();
                }
            }
            all
        };
        let a = run();
        assert!(a.len() > 5_000);
        assert_eq!(a, run());
    }
}

mod reboot_links {
    use std::io::Read;
    use std::net::TcpStream;
    use std::time::{Duration, Instant};
    use swarm_sitl::codec::FrameReader;
    use swarm_sitl::fault::{Reboot, VehicleRef};
    use swarm_sitl::{Endpoints, Sitl, SitlConfig, VehicleId, CMAC};

    /// Reads what is there within the stream's timeout; `None` once the peer closed.
    fn read_some(c: &mut TcpStream, buf: &mut [u8]) -> Option<usize> {
        match c.read(buf) {
            Ok(0) => None,
            Ok(n) => Some(n),
            Err(e) if matches!(e.kind(), std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut) => Some(0),
            Err(_) => None,
        }
    }

    #[test]
    fn a_reboot_drops_the_tcp_connection_and_the_vehicle_can_be_reached_again() {
        let mut cfg = SitlConfig::swarm(1, false, CMAC, 0);
        cfg.endpoints = Endpoints::loopback_any();
        cfg.faults.reboots.push(Reboot { vehicle: VehicleRef(VehicleId { network: 0, sysid: 1 }), at_s: 1.0, down_s: 0.5 });
        let mut sitl = Sitl::bind(cfg).unwrap();
        let addr = sitl.endpoints()[0].tcp.unwrap();
        let mut c = TcpStream::connect(addr).unwrap();
        c.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        let mut buf = [0u8; 4096];
        let deadline = Instant::now() + Duration::from_secs(10);
        let mut closed = false;
        while Instant::now() < deadline && !closed {
            sitl.step(Duration::from_millis(100));
            closed = read_some(&mut c, &mut buf).is_none();
        }
        assert!(closed, "the reboot closed the connection");
        let mut c = TcpStream::connect(addr).unwrap();
        c.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
        let mut reader = FrameReader::new();
        let mut heartbeats = 0;
        while heartbeats < 1 && Instant::now() < deadline {
            sitl.step(Duration::from_millis(100));
            if let Some(n) = read_some(&mut c, &mut buf) {
                reader.push(&buf[..n]);
                while let Some(f) = reader.next_frame() {
                    heartbeats += (f.message_id == 0) as u32;
                }
            }
        }
        assert!(heartbeats >= 1, "heartbeats after reconnecting");
        assert!(sitl.world().vehicle(0).boot_time_us() >= 1_500_000);
    }
}

#[path = "sitl/mesh.rs"]
mod mesh;

#[path = "sitl/px4.rs"]
mod px4;

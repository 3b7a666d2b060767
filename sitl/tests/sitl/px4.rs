//! The PX4 personality (`--autopilot px4`), in stepped mode: PX4's heartbeat and custom mode
//! encoding, OFFBOARD's setpoint stream and its loss, arming refusals while the estimator
//! warms up, takeoff altitudes, auto-disarm, the data-link and battery failsafes, PX4's
//! parameter names, its default streams and its ports. A mixed swarm keeps each vehicle's own.

use super::gcs::*;
use mavlink::dialects::ardupilotmega::*;
use std::net::UdpSocket;
use std::time::{Duration, Instant};
use swarm_sitl::codec::{Frame, FrameReader, Payload, Sender};
use swarm_sitl::fault::{BatteryFault, VehicleRef};
use swarm_sitl::mode::px4::Px4Mode;
use swarm_sitl::{Autopilot, BatteryLevel, Endpoints, Sitl, SitlConfig, World, CMAC};

const ACCEPTED: u8 = 0;
const TEMPORARILY_REJECTED: u8 = 1;
const FAILED: u8 = 4;
const OFFBOARD: [f32; 7] = [1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0];
const HOLD: [f32; 7] = [1.0, 4.0, 3.0, 0.0, 0.0, 0.0, 0.0];

/// `n` PX4 copters whose estimator is ready 2 s after boot (the GPS fix too).
fn cfg(n: usize) -> SitlConfig {
    let mut cfg = SitlConfig::swarm(n, false, CMAC, 0);
    cfg.ekf_ready_s = 2.0;
    cfg.set_autopilot(Autopilot::Px4);
    cfg
}

fn world(n: usize) -> World {
    World::new(&cfg(n)).unwrap()
}

fn mode(w: &World) -> Px4Mode {
    w.vehicle(0).px4_mode().expect("a PX4 copter")
}

/// A position setpoint in LOCAL_NED, velocity, acceleration and yaw rate ignored (what
/// MAVSDK's `set_position_ned` sends).
fn setpoint(x: f32, y: f32, z: f32) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_LOCAL_NED(SET_POSITION_TARGET_LOCAL_NED_DATA {
        time_boot_ms: 0,
        x,
        y,
        z,
        vx: 0.0,
        vy: 0.0,
        vz: 0.0,
        afx: 0.0,
        afy: 0.0,
        afz: 0.0,
        yaw: 0.0,
        yaw_rate: 0.0,
        type_mask: PositionTargetTypemask::from_bits_truncate(0b1101_1111_1000),
        target_system: 1,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
    })
}

/// Steps `secs` of simulated time, sending `sp` every 100 ms (10 Hz) when given; returns
/// what the vehicle sent.
fn fly(w: &mut World, secs: f64, sp: Option<&MavMessage>) -> Vec<Frame> {
    let mut seen = Vec::new();
    for _ in 0..(secs * 10.0).round() as u64 {
        if let Some(m) = sp {
            w.deliver(0, frame(m));
        }
        w.step(100_000);
        seen.extend(drain(w, 0));
    }
    seen
}

/// Arms and takes off to `alt` m above home with NAV_TAKEOFF (param 7 AMSL), then holds.
fn take_off(w: &mut World, alt: f32) {
    w.advance_to(2_500_000);
    assert_eq!(ack_of(w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    let amsl = w.vehicle(0).home_geo().alt as f32 + alt;
    assert_eq!(ack_of(w, 0, 1, 22, [0.0, 0.0, 0.0, 0.0, f32::NAN, f32::NAN, amsl]), ACCEPTED);
    assert_eq!(mode(w), Px4Mode::AutoTakeoff);
    fly(w, 15.0, None);
    let z = w.vehicle(0).position_ned()[2];
    assert!((z + alt as f64).abs() < 0.3, "at {alt} m after takeoff, z = {z}");
    assert_eq!(mode(w), Px4Mode::AutoLoiter, "PX4 holds (AUTO.LOITER) when its takeoff is done");
}

/// Takes off to 10 m, streams setpoints for a second and switches to OFFBOARD.
fn in_offboard(w: &mut World) {
    take_off(w, 10.0);
    let here = setpoint(0.0, 0.0, -10.0);
    fly(w, 1.0, Some(&here));
    w.deliver(0, frame(&here));
    assert_eq!(ack_of(w, 0, 1, 176, OFFBOARD), ACCEPTED);
    assert_eq!(mode(w), Px4Mode::Offboard);
}

#[test]
fn the_heartbeat_says_px4_and_carries_px4s_custom_mode() {
    let mut w = world(1);
    w.step(1_500_000);
    let hb = last_heartbeat(&drain(&mut w, 0)).unwrap();
    assert_eq!(hb.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(hb.custom_mode, 3 << 16, "PX4 boots in POSCTL: main mode 3 in byte 2");
    w.advance_to(2_500_000);
    assert_eq!(ack_of(&mut w, 0, 1, 176, HOLD), ACCEPTED);
    w.step(1_000_000);
    let hb = last_heartbeat(&drain(&mut w, 0)).unwrap();
    assert_eq!(hb.custom_mode, (4 << 16) | (3 << 24), "AUTO.LOITER: main 4, sub 3");
    assert!(hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | MavModeFlag::MAV_MODE_FLAG_AUTO_ENABLED));
    // SET_MODE carries the encoded custom mode.
    w.deliver(0, frame(&MavMessage::SET_MODE(SET_MODE_DATA { custom_mode: 3 << 16, target_system: 1, base_mode: MavModeFlag::empty() })));
    w.step(10_000);
    let f = drain(&mut w, 0);
    assert_eq!(acks(&f), vec![(176, TEMPORARILY_REJECTED)], "SET_MODE without the custom-mode flag is refused");
    let set = MavMessage::SET_MODE(SET_MODE_DATA { custom_mode: Px4Mode::AutoLand.custom_mode(), target_system: 1, base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED });
    w.deliver(0, frame(&set));
    w.step(10_000);
    assert_eq!(acks(&drain(&mut w, 0)), vec![(176, ACCEPTED)]);
    assert_eq!(mode(&w), Px4Mode::AutoLand);
    // An AUTO sub mode PX4 does not have.
    assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, 4.0, 9.0, 0.0, 0.0, 0.0, 0.0]), TEMPORARILY_REJECTED);
}

#[test]
fn offboard_is_refused_until_setpoints_stream_and_entered_while_they_do() {
    let mut w = world(1);
    w.advance_to(2_500_000);
    assert_eq!(ack_of(&mut w, 0, 1, 176, OFFBOARD), TEMPORARILY_REJECTED, "no setpoint yet");
    assert_eq!(mode(&w), Px4Mode::PosCtl);
    // A setpoint for another system does not count.
    let mut other = setpoint(0.0, 0.0, -5.0);
    if let MavMessage::SET_POSITION_TARGET_LOCAL_NED(t) = &mut other {
        t.target_system = 7;
    }
    fly(&mut w, 0.5, Some(&other));
    assert_eq!(ack_of(&mut w, 0, 1, 176, OFFBOARD), TEMPORARILY_REJECTED);
    fly(&mut w, 0.5, Some(&setpoint(0.0, 0.0, -5.0)));
    assert_eq!(ack_of(&mut w, 0, 1, 176, OFFBOARD), ACCEPTED);
    assert_eq!(mode(&w), Px4Mode::Offboard);
    // The stream stops on the ground, disarmed: no failsafe, and the switch is refused again.
    fly(&mut w, 2.0, None);
    assert_eq!(ack_of(&mut w, 0, 1, 176, HOLD), ACCEPTED);
    assert_eq!(ack_of(&mut w, 0, 1, 176, OFFBOARD), TEMPORARILY_REJECTED, "the stream is older than COM_OF_LOSS_T");
}

#[test]
fn offboard_flies_the_setpoints_and_a_stalled_stream_ends_in_com_obl_rc_acts_action() {
    let mut w = world(1);
    in_offboard(&mut w);
    let go = setpoint(20.0, 10.0, -15.0);
    fly(&mut w, 20.0, Some(&go));
    let p = w.vehicle(0).position_ned();
    assert!((p[0] - 20.0).abs() < 0.5 && (p[1] - 10.0).abs() < 0.5 && (p[2] + 15.0).abs() < 0.5, "at the setpoint: {p:?}");
    // The stream stops: OFFBOARD holds on for COM_OF_LOSS_T (1 s)...
    let before = fly(&mut w, 0.9, None);
    assert_eq!(mode(&w), Px4Mode::Offboard);
    assert!(!texts(&before).iter().any(|t| t.contains("Failsafe")));
    // ... then PX4 leaves it: COM_OBL_RC_ACT 0 (position mode) needs RC, which a SITL has not,
    // so NAV_RCL_ACT's action is taken: return.
    let after = fly(&mut w, 1.1, None);
    assert_eq!(mode(&w), Px4Mode::AutoRtl);
    assert!(texts(&after).iter().any(|t| t == "Failsafe activated"), "{:?}", texts(&after));
    assert!(w.vehicle(0).in_px4_failsafe());
    assert_eq!(last_heartbeat(&after).unwrap().system_status, MavState::MAV_STATE_CRITICAL);
    // Setpoints coming back do not take it back into OFFBOARD.
    fly(&mut w, 1.0, Some(&go));
    assert_eq!(mode(&w), Px4Mode::AutoRtl);
    // It returns and lands, and disarms itself COM_DISARM_LAND (2 s) after touching down.
    let mut landed_at = None;
    for _ in 0..1200 {
        w.step(100_000);
        let f = drain(&mut w, 0);
        if landed_at.is_none() && w.vehicle(0).is_landed() {
            landed_at = Some(w.now_us());
            assert!(w.vehicle(0).is_armed(), "PX4 does not disarm at touch-down");
        }
        if texts(&f).iter().any(|t| t == "Disarmed by landing") {
            let dt = w.now_us() - landed_at.unwrap();
            assert!((1_900_000..=2_200_000).contains(&dt), "disarmed {dt} µs after landing");
            let g = w.vehicle(0).geo();
            let h = w.vehicle(0).home_geo();
            assert!(swarm_mission::MapFrame::new(h, [1.0, 1.0]).geo_to_enu(g).xy().norm() < 1.0, "landed at home");
            return;
        }
    }
    panic!("never disarmed after the return");
}

#[test]
fn com_obl_rc_act_chooses_the_offboard_loss_action() {
    for (act, want) in [(4.0, Px4Mode::AutoLand), (5.0, Px4Mode::AutoLoiter), (3.0, Px4Mode::AutoRtl)] {
        let mut c = cfg(1);
        c.params.push(("COM_OBL_RC_ACT".into(), act));
        let mut w = World::new(&c).unwrap();
        in_offboard(&mut w);
        fly(&mut w, 1.5, None);
        assert_eq!(mode(&w), want, "COM_OBL_RC_ACT {act}");
    }
    // A longer COM_OF_LOSS_T waits longer.
    let mut c = cfg(1);
    c.params.push(("COM_OF_LOSS_T".into(), 3.0));
    let mut w = World::new(&c).unwrap();
    in_offboard(&mut w);
    fly(&mut w, 2.5, None);
    assert_eq!(mode(&w), Px4Mode::Offboard);
    fly(&mut w, 1.0, None);
    assert_eq!(mode(&w), Px4Mode::AutoRtl);
}

#[test]
fn arming_is_refused_while_the_estimator_warms_up_with_px4s_preflight_texts() {
    let mut c = cfg(1);
    c.ekf_ready_s = 10.0;
    let mut w = World::new(&c).unwrap();
    let boot = fly(&mut w, 3.0, None);
    let t = texts(&boot);
    assert!(t.iter().any(|t| t == "Preflight Fail: vertical velocity unstable"), "{t:?}");
    assert!(t.iter().any(|t| t == "Preflight Fail: horizontal velocity unstable"), "{t:?}");
    let s = last_sys_status(&boot).unwrap();
    assert!(!s.onboard_control_sensors_health.contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK));
    drain(&mut w, 0);
    w.deliver(0, command(1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    w.step(10_000);
    let f = drain(&mut w, 0);
    assert_eq!(acks(&f), vec![(400, TEMPORARILY_REJECTED)]);
    assert!(texts(&f).iter().any(|t| t.starts_with("Preflight Fail: ")));
    // Forcing it from outside still runs the checks (Commander: from_external || !forced).
    assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 21196.0, 0.0, 0.0, 0.0, 0.0, 0.0]), TEMPORARILY_REJECTED);
    let ready = fly(&mut w, 8.0, None);
    assert!(!texts(&ready).iter().any(|t| t.contains("EKF3")), "ArduPilot's EKF texts are not PX4's");
    let s = last_sys_status(&ready).unwrap();
    assert!(s.onboard_control_sensors_health.contains(MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK));
    drain(&mut w, 0);
    w.deliver(0, command(1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    w.step(10_000);
    let f = drain(&mut w, 0);
    assert_eq!(acks(&f), vec![(400, ACCEPTED)]);
    assert!(texts(&f).iter().any(|t| t == "Armed by external command"));
    // Armed and never taking off: disarmed after COM_DISARM_PRFLT (10 s).
    let idle = fly(&mut w, 9.5, None);
    assert!(w.vehicle(0).is_armed(), "{:?}", texts(&idle));
    let idle = fly(&mut w, 1.0, None);
    assert!(!w.vehicle(0).is_armed());
    assert!(texts(&idle).iter().any(|t| t == "Disarmed by auto preflight disarming"));
}

#[test]
fn px4_arms_in_any_mode_that_allows_it_and_refuses_rtl_and_land() {
    let mut w = world(1);
    w.advance_to(2_500_000);
    assert_eq!(ack_of(&mut w, 0, 1, 176, [1.0, 4.0, 6.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    assert_eq!(mode(&w), Px4Mode::AutoLand);
    assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), TEMPORARILY_REJECTED);
    assert_eq!(ack_of(&mut w, 0, 1, 176, HOLD), ACCEPTED);
    assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    // Disarming in the air is refused.
    assert_eq!(ack_of(&mut w, 0, 1, 400, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED, "on the ground it disarms");
    assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    assert_eq!(ack_of(&mut w, 0, 1, 22, [0.0, 0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN]), ACCEPTED);
    fly(&mut w, 3.0, None);
    drain(&mut w, 0);
    w.deliver(0, command(1, 400, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    w.step(10_000);
    let f = drain(&mut w, 0);
    assert_eq!(acks(&f), vec![(400, TEMPORARILY_REJECTED)]);
    assert!(texts(&f).iter().any(|t| t == "Disarming denied: not landed"));
}

#[test]
fn takeoff_takes_param7_as_amsl_and_never_goes_below_mis_takeoff_alt() {
    // No altitude: MIS_TAKEOFF_ALT (2.5 m) above home.
    let mut w = world(1);
    w.advance_to(2_500_000);
    assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    assert_eq!(ack_of(&mut w, 0, 1, 22, [0.0, 0.0, 0.0, 0.0, f32::NAN, f32::NAN, f32::NAN]), ACCEPTED);
    fly(&mut w, 10.0, None);
    assert!((w.vehicle(0).position_ned()[2] + 2.5).abs() < 0.2);
    assert_eq!(mode(&w), Px4Mode::AutoLoiter);
    // An altitude below home + MIS_TAKEOFF_ALT (e.g. a relative altitude sent as AMSL) is raised,
    // with PX4's complaint.
    let mut w = world(1);
    w.advance_to(2_500_000);
    assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    drain(&mut w, 0);
    w.deliver(0, command(1, 22, [0.0, 0.0, 0.0, 0.0, f32::NAN, f32::NAN, 10.0]));
    w.step(10_000);
    let f = drain(&mut w, 0);
    assert_eq!(acks(&f), vec![(22, ACCEPTED)]);
    assert!(texts(&f).iter().any(|t| t == "Using minimum takeoff altitude: 2.50 m"), "{:?}", texts(&f));
    fly(&mut w, 10.0, None);
    assert!((w.vehicle(0).position_ned()[2] + 2.5).abs() < 0.2);
    // Takeoff asked before arming: AUTO.TAKEOFF waits, and arming launches it.
    let mut w = world(1);
    w.advance_to(2_500_000);
    let amsl = w.vehicle(0).home_geo().alt as f32 + 8.0;
    assert_eq!(ack_of(&mut w, 0, 1, 22, [0.0, 0.0, 0.0, 0.0, f32::NAN, f32::NAN, amsl]), ACCEPTED);
    fly(&mut w, 2.0, None);
    assert!(w.vehicle(0).is_landed() && mode(&w) == Px4Mode::AutoTakeoff);
    assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    fly(&mut w, 12.0, None);
    assert!((w.vehicle(0).position_ned()[2] + 8.0).abs() < 0.3);
    // Before the estimator has a position, takeoff is refused.
    let mut c = cfg(1);
    c.ekf_ready_s = 30.0;
    let mut w = World::new(&c).unwrap();
    w.advance_to(2_500_000);
    assert_eq!(ack_of(&mut w, 0, 1, 22, [0.0; 7]), TEMPORARILY_REJECTED);
}

#[test]
fn land_and_rtl_commands_switch_to_auto_land_and_auto_rtl() {
    let mut w = world(1);
    take_off(&mut w, 10.0);
    drain(&mut w, 0);
    w.deliver(0, command(1, 20, [0.0; 7]));
    w.step(10_000);
    let f = drain(&mut w, 0);
    assert_eq!(acks(&f), vec![(20, ACCEPTED)]);
    assert!(texts(&f).iter().any(|t| t == "Returning to launch"));
    assert_eq!(mode(&w), Px4Mode::AutoRtl);
    assert_eq!(ack_of(&mut w, 0, 1, 21, [0.0; 7]), ACCEPTED);
    assert_eq!(mode(&w), Px4Mode::AutoLand);
    let f = fly(&mut w, 40.0, None);
    assert!(w.vehicle(0).is_landed() && !w.vehicle(0).is_armed());
    assert!(texts(&f).iter().any(|t| t == "Disarmed by landing"));
    let es = messages(&f).into_iter().rev().find_map(|m| match m {
        MavMessage::EXTENDED_SYS_STATE(e) => Some(e.landed_state),
        _ => None,
    });
    assert_eq!(es, Some(MavLandedState::MAV_LANDED_STATE_ON_GROUND));
}

fn gcs_heartbeat_from(sysid: u8, mavtype: MavType) -> Frame {
    frame_from(
        Sender { system_id: sysid, component_id: 190 },
        &MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        }),
    )
}

#[test]
fn data_link_loss_holds_then_takes_nav_dll_act_after_com_dl_loss_t() {
    let mut c = cfg(1);
    c.params.push(("NAV_DLL_ACT".into(), 2.0));
    let mut w = World::new(&c).unwrap();
    take_off(&mut w, 10.0);
    // MAVSDK's heartbeat: MAV_TYPE_GCS from system 245; any GCS-type heartbeat counts.
    for _ in 0..5 {
        w.deliver(0, gcs_heartbeat_from(245, MavType::MAV_TYPE_GCS));
        fly(&mut w, 1.0, None);
    }
    // From here only an onboard computer's heartbeat: not a GCS.
    let mut seen = Vec::new();
    for _ in 0..9 {
        w.deliver(0, gcs_heartbeat_from(1, MavType::MAV_TYPE_ONBOARD_CONTROLLER));
        seen.extend(fly(&mut w, 1.0, None));
    }
    assert_eq!(mode(&w), Px4Mode::AutoLoiter);
    assert!(!texts(&seen).iter().any(|t| t.contains("ground station")));
    let lost = fly(&mut w, 1.5, None);
    let t = texts(&lost);
    assert!(t.iter().any(|t| t == "Connection to ground station lost"), "{t:?}");
    assert!(t.iter().any(|t| t == "Failsafe activated: entering Hold for 5 seconds"), "{t:?}");
    assert_eq!(mode(&w), Px4Mode::AutoLoiter);
    fly(&mut w, 5.0, None);
    assert_eq!(mode(&w), Px4Mode::AutoRtl, "NAV_DLL_ACT 2: return");
    // The link back: PX4 says so; the return goes on (cleared by a mode change or disarm).
    w.deliver(0, gcs_heartbeat_from(245, MavType::MAV_TYPE_GCS));
    let back = fly(&mut w, 1.0, None);
    assert!(texts(&back).iter().any(|t| t == "Data link regained"));
    assert_eq!(mode(&w), Px4Mode::AutoRtl);
    // With NAV_DLL_ACT 0 (PX4's default) the loss is only reported.
    let mut w = world(1);
    take_off(&mut w, 10.0);
    w.deliver(0, gcs_heartbeat_from(245, MavType::MAV_TYPE_GCS));
    fly(&mut w, 15.0, None);
    assert_eq!(mode(&w), Px4Mode::AutoLoiter);
}

#[test]
fn a_critical_battery_returns_with_com_low_bat_act_3_after_the_hold_delay() {
    let mut c = cfg(1);
    let v = VehicleRef(c.vehicles[0].id);
    c.faults.battery.push(BatteryFault { vehicle: v, at_s: 18.0, level: BatteryLevel::Low });
    c.faults.battery.push(BatteryFault { vehicle: v, at_s: 20.0, level: BatteryLevel::Critical });
    let mut w = World::new(&c).unwrap();
    take_off(&mut w, 10.0);
    let f = fly(&mut w, 1.0, None);
    assert!(texts(&f).iter().any(|t| t == "Low battery level, return advised"), "{:?}", texts(&f));
    assert_eq!(mode(&w), Px4Mode::AutoLoiter);
    let f = fly(&mut w, 1.5, None);
    // An action is announced as one (framework.cpp's notifyUser); "Critical battery level,
    // land now" is the text of the warning only (COM_LOW_BAT_ACT 0).
    assert!(texts(&f).iter().any(|t| t == "Failsafe activated: entering Hold for 5 seconds"), "{:?}", texts(&f));
    assert!(!texts(&f).iter().any(|t| t == "Critical battery level, land now"), "{:?}", texts(&f));
    fly(&mut w, 5.0, None);
    assert_eq!(mode(&w), Px4Mode::AutoRtl);
}

#[test]
fn a_critical_battery_with_com_low_bat_act_0_is_only_a_warning() {
    let mut c = cfg(1);
    c.params.push(("COM_LOW_BAT_ACT".into(), 0.0));
    let v = VehicleRef(c.vehicles[0].id);
    c.faults.battery.push(BatteryFault { vehicle: v, at_s: 20.0, level: BatteryLevel::Critical });
    let mut w = World::new(&c).unwrap();
    take_off(&mut w, 10.0);
    let f = fly(&mut w, 8.0, None);
    assert!(texts(&f).iter().any(|t| t == "Critical battery level, land now"), "{:?}", texts(&f));
    assert!(!texts(&f).iter().any(|t| t.starts_with("Failsafe activated")), "{:?}", texts(&f));
    assert_eq!(mode(&w), Px4Mode::AutoLoiter, "no action: it holds where it was");
    assert!(!w.vehicle(0).in_px4_failsafe());
}

#[test]
fn parameters_have_px4s_names_and_integers_are_encoded_bytewise() {
    let mut w = world(1);
    w.step(100_000);
    drain(&mut w, 0);
    let read = |name: &str| {
        MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA { param_index: -1, target_system: 1, target_component: 1, param_id: name.into() })
    };
    let value_of = |f: &[Frame]| {
        messages(f).into_iter().find_map(|m| match m {
            MavMessage::PARAM_VALUE(v) => Some(v),
            _ => None,
        })
    };
    for name in ["COM_OF_LOSS_T", "COM_OBL_RC_ACT", "NAV_DLL_ACT", "COM_RCL_EXCEPT", "MAV_SYS_ID", "MIS_TAKEOFF_ALT", "COM_DL_LOSS_T"] {
        w.deliver(0, frame(&read(name)));
        w.step(10_000);
        let v = value_of(&drain(&mut w, 0)).unwrap_or_else(|| panic!("no PARAM_VALUE for {name}"));
        assert_eq!(v.param_id.to_str().unwrap().trim_end_matches('\0'), name);
        match name {
            "COM_OF_LOSS_T" => assert_eq!((v.param_value, v.param_type), (1.0, MavParamType::MAV_PARAM_TYPE_REAL32)),
            "MIS_TAKEOFF_ALT" => assert_eq!(v.param_value, 2.5),
            "MAV_SYS_ID" => assert_eq!((v.param_value.to_bits(), v.param_type), (1, MavParamType::MAV_PARAM_TYPE_INT32)),
            "COM_DL_LOSS_T" => assert_eq!(v.param_value.to_bits(), 10),
            "COM_OBL_RC_ACT" | "NAV_DLL_ACT" | "COM_RCL_EXCEPT" => assert_eq!(v.param_value.to_bits(), 0),
            _ => unreachable!(),
        }
    }
    // ArduPilot's names are not PX4's.
    w.deliver(0, frame(&read("FS_GCS_ENABLE")));
    w.step(10_000);
    assert!(value_of(&drain(&mut w, 0)).is_none());
    // PARAM_SET, bytewise, is echoed and takes effect.
    let set = MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(4),
        target_system: 1,
        target_component: 1,
        param_id: "COM_OBL_RC_ACT".into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    });
    w.deliver(0, frame(&set));
    w.step(10_000);
    let v = value_of(&drain(&mut w, 0)).unwrap();
    assert_eq!(v.param_value.to_bits(), 4);
    assert_eq!(w.vehicle(0).px4_param("COM_OBL_RC_ACT"), Some(4.0));
    // The list is PX4's.
    w.deliver(0, frame(&MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA { target_system: 1, target_component: 1 })));
    w.step(10_000);
    let names: Vec<String> = messages(&drain(&mut w, 0))
        .into_iter()
        .filter_map(|m| match m {
            MavMessage::PARAM_VALUE(v) => Some(v.param_id.to_str().unwrap().trim_end_matches('\0').to_string()),
            _ => None,
        })
        .collect();
    assert_eq!(names.len(), swarm_sitl::params::px4::COUNT);
    assert!(names.iter().any(|n| n == "NAV_DLL_ACT") && !names.iter().any(|n| n == "FS_GCS_ENABLE"));
}

#[test]
fn px4_sends_no_global_position_int_before_its_estimator_has_a_global_position() {
    // mavlink_main.cpp streams its default set from boot, but GLOBAL_POSITION_INT.hpp sends
    // on an update of vehicle_global_position only, which EKF2 publishes once it has a global
    // position: during the warm-up, every stream but the position comes.
    let mut c = cfg(1);
    c.ekf_ready_s = 6.0;
    let mut w = World::new(&c).unwrap();
    let f = fly(&mut w, 5.0, None);
    let ids: std::collections::BTreeSet<u32> = f.iter().map(|f| f.message_id).collect();
    for id in [0, 1, 24, 230, 245] {
        assert!(ids.contains(&id), "message {id} streamed during the warm-up: {ids:?}");
    }
    assert!(!ids.contains(&33), "no GLOBAL_POSITION_INT before the estimator has a global position: {ids:?}");
    let f = fly(&mut w, 4.0, None);
    let n = f.iter().filter(|f| f.message_id == 33).count();
    // PX4's default rate on a GCS link (MAVLINK_MODE_NORMAL): 5 Hz, from the estimator's
    // first global position on (3 s of the 4).
    assert!((12..=17).contains(&n), "GLOBAL_POSITION_INT at 5 Hz once the estimator is ready: {n}");
    assert!(f.iter().any(|f| f.message_id == 242), "home set with the first global position");
}

#[test]
fn px4_streams_its_default_set_unasked_and_takes_set_message_interval_not_request_data_stream() {
    let mut w = world(1);
    let f = fly(&mut w, 5.0, None);
    let ids: std::collections::BTreeSet<u32> = f.iter().map(|f| f.message_id).collect();
    for id in [0, 1, 24, 33, 230, 242, 245] {
        assert!(ids.contains(&id), "message {id} streamed by default: {ids:?}");
    }
    assert!(!ids.contains(&193), "PX4 sends no EKF_STATUS_REPORT");
    let es = messages(&f).into_iter().rev().find_map(|m| match m {
        MavMessage::ESTIMATOR_STATUS(e) => Some(e.flags),
        _ => None,
    });
    assert!(es.unwrap().contains(EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS));
    // REQUEST_DATA_STREAM changes nothing.
    let stop = MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
        req_message_rate: 0,
        target_system: 1,
        target_component: 1,
        req_stream_id: MavDataStream::MAV_DATA_STREAM_ALL,
        start_stop: 0,
    });
    w.deliver(0, frame(&stop));
    let f = fly(&mut w, 1.0, None);
    assert!(f.iter().any(|f| f.message_id == 33));
    // SET_MESSAGE_INTERVAL does.
    assert_eq!(ack_of(&mut w, 0, 1, 511, [33.0, 500_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    let f = fly(&mut w, 2.0, None);
    let n = f.iter().filter(|f| f.message_id == 33).count();
    assert!((3..=5).contains(&n), "GLOBAL_POSITION_INT at 2 Hz: {n} in 2 s");
    assert_eq!(ack_of(&mut w, 0, 1, 511, [193.0, 100_000.0, 0.0, 0.0, 0.0, 0.0, 0.0]), FAILED);
    // AUTOPILOT_VERSION: PX4 v1.15.4, bytewise parameters.
    drain(&mut w, 0);
    w.deliver(0, command(1, 512, [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
    w.step(10_000);
    let v = messages(&drain(&mut w, 0)).into_iter().find_map(|m| match m {
        MavMessage::AUTOPILOT_VERSION(v) => Some(v),
        _ => None,
    });
    let v = v.unwrap();
    assert_eq!(v.flight_sw_version >> 8, (1 << 16) | (15 << 8) | 4);
    assert!(v.capabilities.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE));
    assert!(!v.capabilities.contains(MavProtocolCapability::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST));
}

#[test]
fn a_mixed_swarm_keeps_each_vehicles_autopilot_and_its_parameters() {
    let mut c = SitlConfig::swarm(2, false, CMAC, 0);
    c.ekf_ready_s = 2.0;
    c.vehicles[1].autopilot = Autopilot::Px4;
    c.params.push(("FS_GCS_ENABLE".into(), 1.0));
    c.params.push(("NAV_DLL_ACT".into(), 3.0));
    let mut w = World::new(&c).unwrap();
    w.step(1_500_000);
    let a = last_heartbeat(&drain(&mut w, 0)).unwrap();
    let b = last_heartbeat(&drain(&mut w, 1)).unwrap();
    assert_eq!(a.autopilot, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA);
    assert_eq!(a.custom_mode, 0, "ArduCopter's STABILIZE");
    assert_eq!(b.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
    assert_eq!(w.vehicle(1).px4_param("NAV_DLL_ACT"), Some(3.0));
    assert_eq!(w.vehicle(0).params.get(swarm_sitl::params::id::FS_GCS_ENABLE), 1.0);
    assert_eq!(w.vehicle(0).px4_mode(), None);
    // A name neither autopilot knows is refused.
    c.params.push(("NO_SUCH_PARAM".into(), 1.0));
    assert!(World::new(&c).is_err());
}

#[test]
fn px4_ports_send_to_the_gcs_and_to_each_vehicles_offboard_port() {
    let mut c = cfg(2);
    c.use_px4_ports();
    assert_eq!(c.endpoints.tcp_base, None);
    assert_eq!(c.endpoints.udp_base, Some(18570));
    assert_eq!(c.endpoints.out, vec!["127.0.0.1:14550".parse().unwrap()]);
    assert_eq!(c.offboard_out, Some("127.0.0.1:14540".parse().unwrap()));
    // The same on OS-chosen ports: two consecutive offboard ports, like 14540 and 14541.
    let (a, b) = (0..50)
        .find_map(|_| {
            let a = UdpSocket::bind("127.0.0.1:0").ok()?;
            let b = UdpSocket::bind(("127.0.0.1", a.local_addr().ok()?.port().checked_add(1)?)).ok()?;
            Some((a, b))
        })
        .expect("two consecutive free ports");
    let gcs = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut c = cfg(2);
    c.endpoints = Endpoints { tcp_base: None, udp_base: Some(0), out: vec![gcs.local_addr().unwrap()], ..Endpoints::loopback_any() };
    c.offboard_out = Some(a.local_addr().unwrap());
    let mut sitl = Sitl::bind(c).unwrap();
    assert_eq!(sitl.endpoints()[1].out.len(), 2);
    let mut heard = [std::collections::BTreeSet::new(), std::collections::BTreeSet::new(), std::collections::BTreeSet::new()];
    let deadline = Instant::now() + Duration::from_secs(10);
    for s in [&a, &b, &gcs] {
        s.set_read_timeout(Some(Duration::from_millis(5))).unwrap();
    }
    while Instant::now() < deadline && !(heard[0].len() == 1 && heard[1].len() == 1 && heard[2].len() == 2) {
        sitl.step(Duration::from_millis(100));
        for (k, s) in [&a, &b, &gcs].into_iter().enumerate() {
            let mut buf = [0u8; 2048];
            while let Ok((n, _)) = s.recv_from(&mut buf) {
                let mut r = FrameReader::new();
                r.push(&buf[..n]);
                while let Some(f) = r.next_frame() {
                    if let Payload::Message(MavMessage::HEARTBEAT(h)) = &f.payload {
                        assert_eq!(h.autopilot, MavAutopilot::MAV_AUTOPILOT_PX4);
                        heard[k].insert(f.system_id);
                    }
                }
            }
        }
    }
    assert_eq!(heard[0].iter().copied().collect::<Vec<_>>(), vec![1], "offboard port + 0 hears vehicle 1 only");
    assert_eq!(heard[1].iter().copied().collect::<Vec<_>>(), vec![2], "offboard port + 1 hears vehicle 2 only");
    assert_eq!(heard[2].iter().copied().collect::<Vec<_>>(), vec![1, 2], "the GCS port hears both");
}

#[test]
fn setpoints_outside_offboard_feed_the_stream_but_do_not_steer() {
    let mut w = world(1);
    w.advance_to(2_500_000);
    assert_eq!(ack_of(&mut w, 0, 1, 400, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ACCEPTED);
    let amsl = w.vehicle(0).home_geo().alt as f32 + 10.0;
    assert_eq!(ack_of(&mut w, 0, 1, 22, [0.0, 0.0, 0.0, 0.0, f32::NAN, f32::NAN, amsl]), ACCEPTED);
    // Streamed during AUTO.TAKEOFF and AUTO.LOITER (MAVSDK sends one before offboard.start()).
    let away = setpoint(30.0, 0.0, -5.0);
    fly(&mut w, 15.0, Some(&away));
    let p = w.vehicle(0).position_ned();
    assert!(p[0].abs() < 0.3 && (p[2] + 10.0).abs() < 0.3, "the takeoff was flown, not the setpoint: {p:?}");
    assert_eq!(mode(&w), Px4Mode::AutoLoiter);
    w.deliver(0, frame(&away));
    assert_eq!(ack_of(&mut w, 0, 1, 176, OFFBOARD), ACCEPTED, "the stream was there");
    fly(&mut w, 15.0, Some(&away));
    assert!((w.vehicle(0).position_ned()[0] - 30.0).abs() < 0.5);
}

#[test]
fn a_link_cut_stalls_the_setpoint_stream_and_px4_leaves_offboard_as_a_failsafe() {
    let mut c = cfg(1);
    let v = VehicleRef(c.vehicles[0].id);
    c.faults.cuts.push(swarm_sitl::fault::LinkCut { vehicles: swarm_sitl::fault::Selector::Some(vec![v]), at_s: 25.0, restore_s: Some(35.0) });
    let mut w = World::new(&c).unwrap();
    in_offboard(&mut w);
    let go = setpoint(10.0, 0.0, -10.0);
    // The controller goes on streaming; from 25 s nothing reaches the vehicle.
    while w.now_us() < 24_000_000 {
        fly(&mut w, 0.1, Some(&go));
    }
    assert_eq!(mode(&w), Px4Mode::Offboard);
    fly(&mut w, 2.5, Some(&go));
    assert_eq!(mode(&w), Px4Mode::AutoRtl, "COM_OF_LOSS_T after the cut: offboard lost");
    assert!(w.vehicle(0).in_px4_failsafe(), "a failsafe, not a pilot's switch");
    // After the link is back the controller sees AUTO.RTL and a CRITICAL heartbeat.
    while w.now_us() < 36_000_000 {
        fly(&mut w, 0.1, Some(&go));
    }
    let f = fly(&mut w, 1.5, Some(&go));
    let hb = last_heartbeat(&f).unwrap();
    assert_eq!(hb.custom_mode, Px4Mode::AutoRtl.custom_mode());
    assert_eq!(hb.system_status, MavState::MAV_STATE_CRITICAL);
}

#[test]
fn the_gcs_failsafe_on_gives_each_personality_its_own_parameter() {
    let mut c = SitlConfig::swarm(2, false, CMAC, 0);
    c.vehicles[1].autopilot = Autopilot::Px4;
    c.return_home_on_gcs_loss();
    // A name both tables have reaches both kinds of copter.
    c.params.push(("SIM_EKF_READY_S".into(), 7.0));
    let w = World::new(&c).unwrap();
    use swarm_sitl::params::id;
    assert_eq!(w.vehicle(0).params.get(id::FS_GCS_ENABLE), 1.0, "ArduCopter: RTL on GCS loss");
    assert_eq!(w.vehicle(0).params.get(id::SIM_EKF_READY_S), 7.0);
    assert_eq!(w.vehicle(1).px4_param("NAV_DLL_ACT"), Some(2.0), "PX4: Return mode on GCS loss");
    assert_eq!(w.vehicle(1).px4_param("SIM_EKF_READY_S"), Some(7.0));
    assert_eq!(w.vehicle(1).px4_param("FS_GCS_ENABLE"), None);
}

#[test]
fn a_data_link_loss_during_an_offboard_loss_return_keeps_returning() {
    // The link goes at 25 s for 20 s: setpoints and GCS heartbeats with it. PX4 leaves
    // OFFBOARD for AUTO.RTL after COM_OF_LOSS_T; COM_DL_LOSS_T (10 s) later the data-link
    // loss wants a return too: no more severe than the one flown, so no Hold, no new delay.
    let mut c = cfg(1);
    c.return_home_on_gcs_loss();
    let v = VehicleRef(c.vehicles[0].id);
    c.faults.cuts.push(swarm_sitl::fault::LinkCut { vehicles: swarm_sitl::fault::Selector::Some(vec![v]), at_s: 25.0, restore_s: Some(45.0) });
    let mut w = World::new(&c).unwrap();
    // The first GCS heartbeat after the takeoff (none before: no data link to lose).
    in_offboard(&mut w);
    let go = setpoint(10.0, 0.0, -10.0);
    while w.now_us() < 24_000_000 {
        w.deliver(0, gcs_heartbeat_from(255, MavType::MAV_TYPE_GCS));
        fly(&mut w, 1.0, Some(&go));
    }
    assert_eq!(mode(&w), Px4Mode::Offboard);
    fly(&mut w, 3.0, Some(&go));
    assert_eq!(mode(&w), Px4Mode::AutoRtl, "offboard lost: return");
    let mut modes = Vec::new();
    while w.now_us() < 44_000_000 {
        w.deliver(0, gcs_heartbeat_from(255, MavType::MAV_TYPE_GCS));
        fly(&mut w, 0.5, Some(&go));
        modes.push(mode(&w));
    }
    assert!(modes.iter().all(|m| *m == Px4Mode::AutoRtl), "the data-link loss at ~35 s must not put it back in Hold: {modes:?}");
    assert!(w.vehicle(0).in_px4_failsafe());
}

#[test]
fn a_data_link_loss_while_a_pilot_holds_it_returns_with_the_gcs_failsafe_on() {
    // A pilot's AUTO.LOITER, then no GCS heartbeat: NAV_DLL_ACT 2 (return_home_on_gcs_loss)
    // returns after COM_DL_LOSS_T and the Hold delay; PX4's default 0 would hover on.
    let mut c = cfg(1);
    c.return_home_on_gcs_loss();
    let mut w = World::new(&c).unwrap();
    take_off(&mut w, 10.0);
    w.deliver(0, gcs_heartbeat_from(255, MavType::MAV_TYPE_GCS));
    fly(&mut w, 10.5, None);
    assert_eq!(mode(&w), Px4Mode::AutoLoiter, "COM_DL_LOSS_T not yet over, or holding before the return");
    fly(&mut w, 6.0, None);
    assert_eq!(mode(&w), Px4Mode::AutoRtl);
    assert!(w.vehicle(0).in_px4_failsafe());
}

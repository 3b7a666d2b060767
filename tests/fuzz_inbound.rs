//! Fuzzing the controller's inbound path past the decoder: the vehicle table, the
//! supervisor and the decision loop, fed decoded frames of every kind they read, with any
//! field values, claiming the mission's system ids (and others), at any times.
//!
//! Each case flies the 3-agent mission under tokio's paused clock against five minimal
//! vehicles that obey the controller's commands (mode, arm, takeoff, RTL, LAND) and report
//! like a ready ArduCopter at 5 Hz, so that flights get past preflight into the launch, the
//! episode and the end; into that traffic the case mixes a scripted stream of hostile frames
//! (HEARTBEATs with any mode, flags and status; positions anywhere, including the poles, the
//! antimeridian and i32::MIN; GPS fixes, landed states, prearm health bits, EKF flags,
//! COMMAND_ACKs for any command with any result and target, STATUSTEXTs such as failsafe
//! announcements, PARAM_VALUEs with NaN), claiming the mission's sysids or others, and makes
//! vehicles go silent or refuse commands. Properties: no panic; the flight ends within its
//! limits (preflight refused, launch failed, the episode or the mission's duration); the
//! report's figures are within their ranges. The outcomes are printed.
//!
//! CI runs a bounded number of cases; more with
//! `PROPTEST_CASES=2000 cargo test --workspace --test fuzz_inbound -- --nocapture`
//! (see BENCHMARKS.md, RELIABILITY).

#![allow(deprecated)]

mod common;

use mavlink::dialects::ardupilotmega::*;
use mavlink::MavHeader;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::collections::BTreeMap;
use std::sync::Mutex;
use std::time::Duration;
use swarmctl::flight::{self, FlightConfig, Timing};
use swarmctl::link::{LinkEvent, LinkTx};
use swarmctl::mav::{Decoder, Encoder, Inbound};
use tokio::sync::mpsc;
use tokio::time::Instant;

fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// One scripted frame: after `delay_ms`, on `link`, from `sysid`.
#[derive(Debug, Clone)]
struct Shot {
    delay_ms: u64,
    link: usize,
    sysid: u8,
    message: MavMessage,
}

fn mode() -> impl Strategy<Value = u32> {
    prop_oneof![Just(0u32), Just(3), Just(4), Just(5), Just(6), Just(9), Just(21), any::<u32>()]
}

fn message() -> impl Strategy<Value = MavMessage> {
    let heartbeat = (mode(), any::<u8>(), 0u8..10).prop_map(|(custom_mode, base, status)| {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::from_bits_truncate(base),
            system_status: [
                MavState::MAV_STATE_UNINIT,
                MavState::MAV_STATE_BOOT,
                MavState::MAV_STATE_CALIBRATING,
                MavState::MAV_STATE_STANDBY,
                MavState::MAV_STATE_ACTIVE,
                MavState::MAV_STATE_CRITICAL,
                MavState::MAV_STATE_EMERGENCY,
                MavState::MAV_STATE_POWEROFF,
                MavState::MAV_STATE_FLIGHT_TERMINATION,
                MavState::MAV_STATE_ACTIVE,
            ][status as usize],
            mavlink_version: 3,
        })
    });
    // Near the mission (CMAC) most of the time, anywhere the wire allows otherwise.
    let coord = prop_oneof![
        3 => (-0.002f64..0.005).prop_map(|d| ((-35.363261 + d) * 1e7) as i32),
        1 => any::<i32>(),
        1 => prop_oneof![Just(i32::MIN), Just(i32::MAX), Just(0), Just(900_000_000), Just(-1_800_000_000)],
    ];
    let position = (coord.clone(), coord, any::<i32>(), prop_oneof![0i32..60_000, any::<i32>()], any::<u32>()).prop_map(
        |(lat, lon_raw, alt, rel, t)| {
            let lon = lon_raw.wrapping_add(((149.165230 + 35.363261) * 1e7) as i32);
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA { time_boot_ms: t, lat, lon, alt, relative_alt: rel, ..Default::default() })
        },
    );
    let gps = (0u8..9).prop_map(|fix| {
        MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            fix_type: [
                GpsFixType::GPS_FIX_TYPE_NO_GPS,
                GpsFixType::GPS_FIX_TYPE_NO_FIX,
                GpsFixType::GPS_FIX_TYPE_2D_FIX,
                GpsFixType::GPS_FIX_TYPE_3D_FIX,
                GpsFixType::GPS_FIX_TYPE_DGPS,
                GpsFixType::GPS_FIX_TYPE_RTK_FLOAT,
                GpsFixType::GPS_FIX_TYPE_RTK_FIXED,
                GpsFixType::GPS_FIX_TYPE_STATIC,
                GpsFixType::GPS_FIX_TYPE_PPP,
            ][fix as usize],
            satellites_visible: 10,
            ..Default::default()
        })
    });
    let landed = (0u8..5).prop_map(|l| {
        MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            landed_state: [
                MavLandedState::MAV_LANDED_STATE_UNDEFINED,
                MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                MavLandedState::MAV_LANDED_STATE_IN_AIR,
                MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                MavLandedState::MAV_LANDED_STATE_LANDING,
            ][l as usize],
            ..Default::default()
        })
    });
    let sys_status = any::<u32>().prop_map(|bits| {
        MavMessage::SYS_STATUS(SYS_STATUS_DATA {
            onboard_control_sensors_present: MavSysStatusSensor::from_bits_truncate(bits),
            onboard_control_sensors_enabled: MavSysStatusSensor::from_bits_truncate(bits),
            onboard_control_sensors_health: MavSysStatusSensor::from_bits_truncate(bits.rotate_left(3)),
            ..Default::default()
        })
    });
    let ekf = any::<u16>().prop_map(|bits| MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA { flags: EkfStatusFlags::from_bits_truncate(bits), ..Default::default() }));
    let command = prop_oneof![
        Just(MavCmd::MAV_CMD_DO_SET_MODE),
        Just(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM),
        Just(MavCmd::MAV_CMD_NAV_TAKEOFF),
        Just(MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH),
        Just(MavCmd::MAV_CMD_NAV_LAND),
        Just(MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL),
    ];
    let ack = (command, 0u8..6, prop_oneof![Just(255u8), any::<u8>()], prop_oneof![Just(190u8), any::<u8>()]).prop_map(|(command, r, ts, tc)| {
        MavMessage::COMMAND_ACK(COMMAND_ACK_DATA {
            command,
            result: [
                MavResult::MAV_RESULT_ACCEPTED,
                MavResult::MAV_RESULT_TEMPORARILY_REJECTED,
                MavResult::MAV_RESULT_DENIED,
                MavResult::MAV_RESULT_UNSUPPORTED,
                MavResult::MAV_RESULT_FAILED,
                MavResult::MAV_RESULT_IN_PROGRESS,
            ][r as usize],
            target_system: ts,
            target_component: tc,
            ..Default::default()
        })
    });
    let text = prop_oneof![
        Just("GCS Failsafe".to_string()),
        Just("Battery 1 is low 10.2V used 3000 mAh".to_string()),
        Just("PreArm: AHRS: waiting for home".to_string()),
        Just("Arm: Accels inconsistent".to_string()),
        Just("Land complete".to_string()),
        "[ -~]{0,50}",
    ]
    .prop_map(|t| MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity: MavSeverity::MAV_SEVERITY_CRITICAL, text: t.as_str().into(), ..Default::default() }));
    let param = (prop_oneof![Just("FS_GCS_ENABLE"), Just("MAV_GCS_SYSID"), Just("SYSID_MYGCS"), Just("X")], prop_oneof![any::<f32>(), Just(f32::NAN), Just(255.0)])
        .prop_map(|(name, v)| {
            let mut id = [0u8; 16];
            id[..name.len()].copy_from_slice(name.as_bytes());
            MavMessage::PARAM_VALUE(PARAM_VALUE_DATA { param_value: v, param_id: id.into(), ..Default::default() })
        });
    prop_oneof![3 => heartbeat, 3 => position, 1 => gps, 1 => landed, 1 => sys_status, 1 => ekf, 2 => ack, 1 => text, 1 => param]
}

fn shot() -> impl Strategy<Value = Shot> {
    (
        prop_oneof![3 => 0u64..50, 1 => 0u64..3000, 1 => Just(6000u64)],
        0usize..5,
        prop_oneof![4 => prop::sample::select(vec![1u8, 2, 3, 101, 102]), 1 => any::<u8>()],
        message(),
    )
        .prop_map(|(delay_ms, link, sysid, message)| Shot { delay_ms, link, sysid, message })
}

/// How one of the five vehicles misbehaves in a case.
#[derive(Debug, Clone, Copy)]
struct Temper {
    /// Answers commands (else it ignores them, as a vehicle that never hears us).
    obeys: bool,
    /// Silent between these times (ms).
    silent_ms: (u64, u64),
}

fn temper() -> impl Strategy<Value = Temper> {
    (prop_oneof![4 => Just(true), 1 => Just(false)], 0u64..120_000, 0u64..30_000)
        .prop_map(|(obeys, from, len)| Temper { obeys, silent_ms: (from, from + len) })
}

/// A minimal copter (or target): obeys mode, arm, takeoff, RTL and LAND, climbs and descends
/// at 2 m/s, and reports like a ready ArduCopter every 200 ms.
struct Minimal {
    target: bool,
    lat: i32,
    lon: i32,
    mode: u32,
    armed: bool,
    alt: f64,
    goal: f64,
}

impl Minimal {
    fn obey(&mut self, c: &COMMAND_LONG_DATA) -> MavResult {
        match c.command {
            MavCmd::MAV_CMD_DO_SET_MODE => self.mode = c.param2 as u32,
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => self.armed = c.param1 == 1.0,
            MavCmd::MAV_CMD_NAV_TAKEOFF if self.armed && self.mode == 4 => self.goal = c.param7 as f64,
            MavCmd::MAV_CMD_NAV_TAKEOFF => return MavResult::MAV_RESULT_FAILED,
            MavCmd::MAV_CMD_NAV_RETURN_TO_LAUNCH => self.mode = 6,
            MavCmd::MAV_CMD_NAV_LAND => self.mode = 9,
            _ => {}
        }
        MavResult::MAV_RESULT_ACCEPTED
    }

    fn step(&mut self) -> Vec<MavMessage> {
        if matches!(self.mode, 6 | 9) {
            self.goal = 0.0;
        }
        self.alt += (self.goal - self.alt).clamp(-0.4, 0.4);
        if self.alt < 0.05 && self.goal == 0.0 && matches!(self.mode, 6 | 9) {
            self.armed = false;
        }
        let airborne = self.alt > 0.5;
        let mut base = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
        if self.armed {
            base |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
        }
        let healthy = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
        vec![
            MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                custom_mode: self.mode,
                mavtype: if self.target { MavType::MAV_TYPE_GROUND_ROVER } else { MavType::MAV_TYPE_QUADROTOR },
                autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                base_mode: base,
                system_status: if self.armed { MavState::MAV_STATE_ACTIVE } else { MavState::MAV_STATE_STANDBY },
                mavlink_version: 3,
            }),
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                lat: self.lat,
                lon: self.lon,
                alt: 584_000 + (self.alt * 1000.0) as i32,
                relative_alt: (self.alt * 1000.0) as i32,
                ..Default::default()
            }),
            MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA { fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX, satellites_visible: 12, ..Default::default() }),
            MavMessage::SYS_STATUS(SYS_STATUS_DATA { onboard_control_sensors_present: healthy, onboard_control_sensors_enabled: healthy, onboard_control_sensors_health: healthy, ..Default::default() }),
            MavMessage::EKF_STATUS_REPORT(EKF_STATUS_REPORT_DATA { flags: EkfStatusFlags::EKF_POS_HORIZ_ABS | EkfStatusFlags::EKF_POS_HORIZ_REL | EkfStatusFlags::EKF_VELOCITY_HORIZ, ..Default::default() }),
            MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
                landed_state: if airborne { MavLandedState::MAV_LANDED_STATE_IN_AIR } else { MavLandedState::MAV_LANDED_STATE_ON_GROUND },
                ..Default::default()
            }),
        ]
    }
}

fn inbound(enc: &mut Encoder, sysid: u8, message: MavMessage) -> Inbound {
    let raw = enc.encode(&message);
    Inbound { header: MavHeader { system_id: sysid as u32, component_id: 1, sequence: 0 }, message, raw }
}

/// How the flights ended ("end reason" and whether any decision was taken), for the summary.
static OUTCOMES: Mutex<BTreeMap<String, usize>> = Mutex::new(BTreeMap::new());

/// Flies the mission against `shots` only; `Err` says why the case failed.
fn fly_against((shots, tempers): (Vec<Shot>, Vec<Temper>)) -> Result<(), TestCaseError> {
    let rt = tokio::runtime::Builder::new_current_thread().enable_time().start_paused(true).build().unwrap();
    rt.block_on(async move {
        let mission = common::paper_mission_of(6);
        let steps = mission.task.episode_steps;
        let (events_tx, events_rx) = mpsc::channel(4096);
        let mut links = Vec::new();
        let start = Instant::now();
        for (n, t) in tempers.into_iter().enumerate() {
            let (tx, mut rx) = LinkTx::channel(n, &format!("mem:{n}"));
            links.push(tx);
            let is_target = n >= 3;
            let sysid = if is_target { 101 + (n - 3) as u8 } else { 1 + n as u8 };
            let p = if is_target { bridging::Point::new(0.3 + 0.4 * (n - 3) as f64, 0.5) } else { mission.agents[n].base };
            let g = mission.frame.map_to_geo(p, 0.0);
            let mut v = Minimal { target: is_target, lat: (g.lat * 1e7) as i32, lon: (g.lon * 1e7) as i32, mode: if is_target { 10 } else { 0 }, armed: false, alt: 0.0, goal: 0.0 };
            let events = events_tx.clone();
            tokio::spawn(async move {
                let mut enc = Encoder::new(sysid, 1, None);
                let mut dec = Decoder::new(None);
                let mut tick = tokio::time::interval(Duration::from_millis(200));
                loop {
                    let mut out = Vec::new();
                    let ms = start.elapsed().as_millis() as u64;
                    let silent = ms >= t.silent_ms.0 && ms < t.silent_ms.1;
                    tokio::select! {
                        o = rx.recv() => {
                            let Some(o) = o else { return };
                            let mut frames = Vec::new();
                            dec.push(&o.bytes, false, &mut frames);
                            for f in frames {
                                if let MavMessage::COMMAND_LONG(c) = &f.message {
                                    if t.obeys && !silent && c.target_system == sysid && !is_target {
                                        let result = v.obey(c);
                                        out.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command: c.command, result, target_system: 255, target_component: 190, ..Default::default() }));
                                    }
                                }
                            }
                        }
                        _ = tick.tick() => if !silent { out.extend(v.step()) },
                    }
                    for m in out {
                        if events.send(LinkEvent { link: n, at: Instant::now(), inbound: inbound(&mut enc, sysid, m) }).await.is_err() {
                            return;
                        }
                    }
                }
            });
        }
        tokio::spawn(async move {
            let mut enc = Encoder::new(1, 1, None);
            for s in shots {
                tokio::time::sleep(Duration::from_millis(s.delay_ms)).await;
                let message = inbound(&mut enc, s.sysid, s.message);
                if events_tx.send(LinkEvent { link: s.link, at: Instant::now(), inbound: message }).await.is_err() {
                    return;
                }
            }
        });
        let timing = Timing { preflight_timeout: Duration::from_secs(20), ..Timing::default() };
        let cfg = FlightConfig { max_duration: Some(Duration::from_secs(120)), allow_missing: true, timing, ..common::scripted_flight(mission, links) };
        // Every wait of the controller is bounded: preflight 20 s, launch 240 s, the mission
        // 120 s, landing 180 s; an hour of paused time is far past all of them.
        let report = tokio::time::timeout(Duration::from_secs(3600), flight::fly(cfg, events_rx, std::future::pending()))
            .await
            .map_err(|_| TestCaseError::fail("the flight did not end within an hour of mission time"))?;
        let outcome = format!("{}{}", report.end_reason, if report.decisions > 0 { " (decided)" } else { "" });
        *OUTCOMES.lock().unwrap().entry(outcome).or_insert(0) += 1;
        prop_assert!(report.decisions <= steps, "{} decisions of {steps}", report.decisions);
        prop_assert!((0.0..=100.0).contains(&report.coverage_pct), "coverage {}", report.coverage_pct);
        prop_assert!(report.linked_decisions <= report.decisions);
        prop_assert_eq!(report.vehicles.len(), 5);
        for v in &report.vehicles {
            prop_assert!(v.relaying_decisions <= report.decisions);
        }
        Ok(())
    })
}

#[test]
fn any_frames_for_the_missions_vehicles_never_panic_and_the_flight_ends_within_its_limits() {
    let n = cases(200);
    let start = std::time::Instant::now();
    let mut runner = TestRunner::new(Config { cases: n, failure_persistence: None, ..Config::default() });
    let strategy = (proptest::collection::vec(shot(), 0..400), proptest::collection::vec(temper(), 5));
    let result = runner.run(&strategy, fly_against);
    eprintln!("inbound path: {n} cases in {:?}; outcomes {:?}", start.elapsed(), OUTCOMES.lock().unwrap());
    if let Err(e) = result {
        panic!("inbound path: {e}");
    }
}

//! The flight controller under tokio's paused clock, against scripted vehicles that live in
//! memory: timing behaviour (retries, lost vehicles, the end action on shutdown) tested
//! without sleeping and without sockets.
//!
//! Each scripted vehicle decodes what the controller sends, answers like ArduCopter (ACKs,
//! mode changes, arming, climbing, landing and disarming after RTL) and reports telemetry at
//! 10 Hz; a test can make it drop ACKs or go silent.

#![allow(deprecated)]

use bridging::policy::Hold;
use mavlink::dialects::ardupilotmega::*;
use mavlink::MavHeader;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use swarm_mission::Mission;
use swarmctl::flight::{self, FlightConfig, FlightReport, Phase, Timing};
use swarmctl::link::{LinkEvent, LinkStats, LinkTx, Outgoing};
use swarmctl::mav::{Decoder, Encoder, Inbound};
use swarmctl::tlog::Tlog;
use tokio::sync::mpsc;
use tokio::time::Instant;

/// What a scripted vehicle saw and how it misbehaves.
#[derive(Default)]
struct Script {
    /// Drop the first N COMMAND_ACKs.
    drop_acks: usize,
    /// Go silent between these mission times (seconds since start).
    silent: Option<(f64, f64)>,
    seen_commands: Vec<(MavCmd, u8, f32)>,
}

struct Sim {
    sysid: u8,
    lat: f64,
    lon: f64,
    rel_alt: f64,
    mode: u32,
    armed: bool,
    target_alt: f64,
    is_target: bool,
}

fn msg(sim: &Sim, m: MavMessage, enc: &mut Encoder) -> Inbound {
    let raw = enc.encode(&m);
    Inbound { header: MavHeader { system_id: sim.sysid as u32, component_id: 1, sequence: 0 }, message: m, raw }
}

async fn vehicle(mut sim: Sim, link: usize, mut rx: mpsc::Receiver<Outgoing>, events: mpsc::Sender<LinkEvent>, script: Arc<Mutex<Script>>, start: Instant) {
    let mut enc = Encoder::new(sim.sysid, 1, None);
    let mut dec = Decoder::new(None);
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    loop {
        tokio::select! {
            out = rx.recv() => {
                let Some(out) = out else { return };
                if out.to.is_some() && out.to != Some(sim.sysid) { continue; }
                let t = start.elapsed().as_secs_f64();
                if script.lock().unwrap().silent.is_some_and(|(a, b)| t >= a && t < b) { continue; }
                let mut frames = Vec::new();
                dec.push(&out.bytes, false, &mut frames);
                for f in frames {
                    let MavMessage::COMMAND_LONG(c) = f.message else { continue };
                    if c.target_system != sim.sysid { continue; }
                    match c.command {
                        MavCmd::MAV_CMD_DO_SET_MODE => sim.mode = c.param2 as u32,
                        MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => sim.armed = c.param1 == 1.0,
                        MavCmd::MAV_CMD_NAV_TAKEOFF => sim.target_alt = c.param7 as f64,
                        _ => {}
                    }
                    let answer = {
                        let mut s = script.lock().unwrap();
                        s.seen_commands.push((c.command, c.confirmation, c.param2));
                        if s.drop_acks > 0 && c.command != MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL {
                            s.drop_acks -= 1;
                            false
                        } else {
                            true
                        }
                    };
                    if !answer {
                        continue;
                    }
                    let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command: c.command, result: MavResult::MAV_RESULT_ACCEPTED, ..Default::default() });
                    let _ = events.send(LinkEvent { link, at: Instant::now(), inbound: msg(&sim, ack, &mut enc) }).await;
                }
            }
            _ = tick.tick() => {
                let t = start.elapsed().as_secs_f64();
                if script.lock().unwrap().silent.is_some_and(|(a, b)| t >= a && t < b) { continue; }
                // Climb or descend at 5 m/s.
                if sim.mode == 6 || sim.mode == 9 { sim.target_alt = 0.0; }
                let d = (sim.target_alt - sim.rel_alt).clamp(-0.5, 0.5);
                if sim.armed { sim.rel_alt += d; }
                if (sim.mode == 6 || sim.mode == 9) && sim.rel_alt <= 0.01 { sim.armed = false; }
                let base = if sim.armed { MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED } else { MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED };
                let mavtype = if sim.is_target { MavType::MAV_TYPE_GROUND_ROVER } else { MavType::MAV_TYPE_QUADROTOR };
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA { custom_mode: sim.mode, mavtype, autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode: base, system_status: MavState::MAV_STATE_ACTIVE, mavlink_version: 3 });
                let gps = MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA { fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX, satellites_visible: 12, ..Default::default() });
                let pos = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA { lat: (sim.lat * 1e7) as i32, lon: (sim.lon * 1e7) as i32, alt: 584_000 + (sim.rel_alt * 1000.0) as i32, relative_alt: (sim.rel_alt * 1000.0) as i32, ..Default::default() });
                let landed = if sim.rel_alt < 0.1 { MavLandedState::MAV_LANDED_STATE_ON_GROUND } else { MavLandedState::MAV_LANDED_STATE_IN_AIR };
                let ext = MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA { landed_state: landed, ..Default::default() });
                for m in [hb, gps, pos, ext] {
                    if events.send(LinkEvent { link, at: Instant::now(), inbound: msg(&sim, m, &mut enc) }).await.is_err() { return; }
                }
            }
        }
    }
}

fn mission() -> Mission {
    let text = include_str!("../missions/paper-3-agents.yaml").replace("episode_steps: 100", "episode_steps: 6");
    Mission::parse(&text, std::path::Path::new("missions/paper-3-agents.yaml")).unwrap()
}

/// Flies the 3-agent mission against scripted vehicles; `shutdown_after` interrupts it.
async fn fly_scripted(scripts: Vec<Arc<Mutex<Script>>>, shutdown_after: Option<Duration>) -> FlightReport {
    let m = mission();
    let (events_tx, events_rx) = mpsc::channel(4096);
    let start = Instant::now();
    let mut links: Vec<LinkTx> = Vec::new();
    let mut ids: Vec<(u8, bool, usize)> = m.agents.iter().enumerate().map(|(i, a)| (a.id.sysid, false, i)).collect();
    ids.extend(m.targets.iter().enumerate().map(|(k, t)| (t.id.sysid, true, k)));
    for (n, (sysid, is_target, idx)) in ids.into_iter().enumerate() {
        let (tx, rx) = LinkTx::channel(n, &format!("mem:{sysid}"));
        links.push(tx);
        let p = if is_target { bridging::Point::new(0.3 + 0.4 * idx as f64, 0.5) } else { m.agents[idx].base };
        let g = m.frame.map_to_geo(p, 0.0);
        let sim = Sim { sysid, lat: g.lat, lon: g.lon, rel_alt: 0.0, mode: if is_target { 10 } else { 0 }, armed: false, target_alt: 0.0, is_target };
        tokio::spawn(vehicle(sim, n, rx, events_tx.clone(), scripts[n].clone(), start));
    }
    drop(events_tx);
    let cfg = FlightConfig {
        agent_links: vec![0, 1, 2],
        target_links: [3, 4],
        link_stats: (0..5).map(|_| Arc::new(LinkStats::default())).collect(),
        links,
        policy: Box::new(Hold),
        fallback: None,
        time_scale: 1.0,
        max_duration: None,
        allow_missing: false,
        timing: Timing::default(),
        signing: None,
        tlog: Tlog::disabled(),
        decisions: None,
        status: None,
        mission: m,
    };
    let shutdown = async move {
        match shutdown_after {
            Some(d) => tokio::time::sleep(d).await,
            None => std::future::pending::<()>().await,
        }
    };
    flight::fly(cfg, events_rx, shutdown).await
}

fn scripts() -> Vec<Arc<Mutex<Script>>> {
    (0..5).map(|_| Arc::new(Mutex::new(Script::default()))).collect()
}

#[tokio::test(start_paused = true)]
async fn a_lost_ack_is_retried_with_the_confirmation_incremented() {
    let s = scripts();
    s[0].lock().unwrap().drop_acks = 1;
    let report = tokio::time::timeout(Duration::from_secs(600), fly_scripted(s.clone(), None)).await.expect("flight ends");
    assert_eq!(report.end_reason, "episode complete");
    let seen = s[0].lock().unwrap().seen_commands.clone();
    let modes: Vec<_> = seen.iter().filter(|c| c.0 == MavCmd::MAV_CMD_DO_SET_MODE && c.2 == 4.0).collect();
    assert!(modes.len() >= 2, "{seen:?}");
    assert_eq!((modes[0].1, modes[1].1), (0, 1), "the retry carries confirmation 1");
    assert_eq!(report.vehicles[0].retries, 1);
    assert!(report.vehicles.iter().take(3).all(|v| v.final_phase == Phase::Landed));
}

#[tokio::test(start_paused = true)]
async fn a_silent_vehicle_is_dropped_from_the_graph_and_rejoins_when_heard_again() {
    let s = scripts();
    // Takeoff ends about 6 s in; decisions every 5 s; silence 14-22 s is well inside the episode.
    s[1].lock().unwrap().silent = Some((14.0, 22.0));
    let report = tokio::time::timeout(Duration::from_secs(600), fly_scripted(s.clone(), None)).await.expect("flight ends");
    let events = report.vehicles[1].events.join("; ");
    assert!(events.contains("lost, removed from the graph"), "{events}");
    assert!(events.contains("rejoins the graph"), "{events}");
    assert!(report.vehicles[0].events.is_empty());
    assert_eq!(report.vehicles[1].final_phase, Phase::Landed);
}

#[tokio::test(start_paused = true)]
async fn shutdown_mid_flight_sends_every_agent_rtl_and_waits_for_the_landing() {
    let s = scripts();
    let report = tokio::time::timeout(Duration::from_secs(600), fly_scripted(s.clone(), Some(Duration::from_secs(15)))).await.expect("flight ends");
    assert!(report.interrupted);
    assert!(report.decisions < 6, "interrupted before the episode's end");
    for (i, sc) in s.iter().take(3).enumerate() {
        let seen = sc.lock().unwrap().seen_commands.clone();
        assert!(seen.iter().any(|c| c.0 == MavCmd::MAV_CMD_DO_SET_MODE && c.2 == 6.0), "agent {i} got RTL: {seen:?}");
        assert_eq!(report.vehicles[i].final_phase, Phase::Landed);
        assert!(report.vehicles[i].end_action_acked);
    }
    // Targets are tracked, never commanded.
    assert!(s[3].lock().unwrap().seen_commands.iter().all(|c| c.0 == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL));
}

#[tokio::test(start_paused = true)]
async fn a_vehicle_that_never_answers_fails_preflight_and_the_others_get_the_end_action() {
    let s = scripts();
    s[2].lock().unwrap().silent = Some((0.0, 1e9));
    let report = tokio::time::timeout(Duration::from_secs(600), fly_scripted(s.clone(), None)).await.expect("flight ends");
    let why = report.preflight_error.clone().expect("preflight refused");
    assert!(why.contains("sysid 3"), "{why}");
    assert_eq!(report.decisions, 0);
    let seen = s[0].lock().unwrap().seen_commands.clone();
    assert!(!seen.iter().any(|c| c.0 == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM), "nothing armed: {seen:?}");
    assert!(seen.iter().any(|c| c.0 == MavCmd::MAV_CMD_DO_SET_MODE && c.2 == 6.0), "end action sent anyway");
}

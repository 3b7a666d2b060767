//! The flight controller under tokio's paused clock, against scripted vehicles that live in
//! memory: timing behaviour (retries, lost vehicles, the end action on shutdown) tested
//! without sleeping and without sockets.
//!
//! Each scripted vehicle decodes what the controller sends, answers like ArduCopter (ACKs,
//! mode changes, arming, climbing, landing and disarming after RTL) and reports telemetry at
//! 10 Hz; a test can make it drop ACKs or go silent.

#![allow(deprecated)]

mod common;

use bridging::policy::Hold;
use mavlink::dialects::ardupilotmega::*;
use mavlink::MavHeader;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use swarm_mission::Mission;
use swarmctl::flight::{self, FlightConfig, FlightReport, Phase, Release};
use swarmctl::link::{LinkEvent, LinkTx, Outgoing};
use swarmctl::mav::{Decoder, Encoder, Inbound};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// What a scripted vehicle saw and how it misbehaves (times are mission seconds).
#[derive(Default)]
struct Script {
    /// Lose the first N commands on the way (no effect, no ACK).
    drop_acks: usize,
    /// Drop the first COMMAND_ACK of this command.
    drop_ack_of: Option<MavCmd>,
    /// Go silent between these mission times (seconds since start).
    silent: Option<(f64, f64)>,
    /// Go silent for good once this command arrives.
    silent_after: Option<MavCmd>,
    /// SYS_STATUS reports the prearm checks failing until then.
    prearm_ok_after: f64,
    /// ARM answered MAV_RESULT_FAILED, with an `Arm:` STATUSTEXT, until then.
    arm_refused_until: f64,
    /// Mode changes are ACCEPTED but never happen.
    ignore_mode_changes: bool,
    /// At this time the vehicle changes mode by itself (a pilot's switch, a failsafe),
    /// announcing it with the STATUSTEXT if one is given.
    mode_switch: Option<(f64, u32, Option<&'static str>)>,
    /// From this time on only HEARTBEATs go out, until the streams are asked for again.
    telemetry_stops: Option<f64>,
    /// At this time the autopilot reboots, as ArduCopter does: on the ground, disarmed, in
    /// STABILIZE, its boot clock from zero, HEARTBEATs first and its streams only once asked
    /// for again; so the controller hears the mode change before the boot clock going back.
    reboot_at: Option<f64>,
    /// PARAM_VALUEs it answers with.
    params: Vec<(&'static str, f32)>,
    seen_commands: Vec<(MavCmd, u8, f32)>,
    /// When each command was seen (mission seconds).
    seen_at: Vec<f64>,
    /// When the controller's HEARTBEATs and position targets arrived (mission seconds).
    heartbeats_at: Vec<f64>,
    position_targets_at: Vec<f64>,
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
    switched: bool,
    streaming: bool,
    /// Mission time of the last boot (seconds; the boot clock counts from it).
    booted_at: f64,
}

fn msg(sim: &Sim, m: MavMessage, enc: &mut Encoder) -> Inbound {
    let raw = enc.encode(&m);
    Inbound { header: MavHeader { system_id: sim.sysid as u32, component_id: 1, sequence: 0 }, message: m, raw }
}

fn text(s: &str) -> MavMessage {
    MavMessage::STATUSTEXT(STATUSTEXT_DATA { severity: MavSeverity::MAV_SEVERITY_CRITICAL, text: s.into(), ..Default::default() })
}

async fn vehicle(mut sim: Sim, link: usize, mut rx: mpsc::Receiver<Outgoing>, events: mpsc::Sender<LinkEvent>, script: Arc<Mutex<Script>>, start: Instant) {
    let mut enc = Encoder::new(sim.sysid, 1, None);
    let mut dec = Decoder::new(None);
    let mut tick = tokio::time::interval(Duration::from_millis(100));
    let mut gone = false;
    sim.streaming = true;
    loop {
        tokio::select! {
            out = rx.recv() => {
                let Some(out) = out else { return };
                if out.to.is_some() && out.to != Some(sim.sysid) { continue; }
                let t = start.elapsed().as_secs_f64();
                if gone || script.lock().unwrap().silent.is_some_and(|(a, b)| t >= a && t < b) { continue; }
                let mut frames = Vec::new();
                dec.push(&out.bytes, false, &mut frames);
                for f in frames {
                    match &f.message {
                        MavMessage::HEARTBEAT(_) if f.header.system_id == 255 => script.lock().unwrap().heartbeats_at.push(t),
                        MavMessage::SET_POSITION_TARGET_GLOBAL_INT(_) => script.lock().unwrap().position_targets_at.push(t),
                        _ => {}
                    }
                    let mut replies = Vec::new();
                    if let MavMessage::PARAM_REQUEST_READ(r) = &f.message {
                        let name: String = r.param_id.iter().take_while(|&&c| c != 0).map(|&c| c as char).collect();
                        if let Some((_, v)) = script.lock().unwrap().params.iter().find(|(n, _)| *n == name) {
                            replies.push(MavMessage::PARAM_VALUE(PARAM_VALUE_DATA { param_value: *v, param_id: r.param_id, ..Default::default() }));
                        }
                    }
                    if let MavMessage::COMMAND_LONG(c) = &f.message {
                        if c.target_system != sim.sysid { continue; }
                        let mut result = MavResult::MAV_RESULT_ACCEPTED;
                        let answer = {
                            let mut s = script.lock().unwrap();
                            s.seen_commands.push((c.command, c.confirmation, c.param2));
                            s.seen_at.push(t);
                            // A dropped command is lost on the way: no effect, no ACK.
                            let lost = s.drop_acks > 0 && c.command != MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL;
                            if lost {
                                s.drop_acks -= 1;
                                continue;
                            }
                            match c.command {
                                MavCmd::MAV_CMD_DO_SET_MODE if !s.ignore_mode_changes => sim.mode = c.param2 as u32,
                                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM if c.param1 == 1.0 && t < s.arm_refused_until => {
                                    result = MavResult::MAV_RESULT_FAILED;
                                    replies.push(text("Arm: AHRS: waiting for home"));
                                }
                                MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => sim.armed = c.param1 == 1.0,
                                // As ArduCopter: no takeoff once off the ground.
                                MavCmd::MAV_CMD_NAV_TAKEOFF if sim.rel_alt > 0.05 => result = MavResult::MAV_RESULT_FAILED,
                                MavCmd::MAV_CMD_NAV_TAKEOFF => sim.target_alt = c.param7 as f64,
                                MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL => sim.streaming = true,
                                _ => {}
                            }
                            if s.silent_after == Some(c.command) {
                                gone = true;
                            }
                            if s.drop_ack_of == Some(c.command) {
                                s.drop_ack_of = None;
                                false
                            } else {
                                !gone
                            }
                        };
                        if answer {
                            replies.push(MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command: c.command, result, target_system: 255, target_component: 190, ..Default::default() }));
                        }
                    }
                    for m in replies {
                        let _ = events.send(LinkEvent { link, at: Instant::now(), inbound: msg(&sim, m, &mut enc) }).await;
                    }
                }
            }
            _ = tick.tick() => {
                let t = start.elapsed().as_secs_f64();
                if gone || script.lock().unwrap().silent.is_some_and(|(a, b)| t >= a && t < b) { continue; }
                let mut extra = Vec::new();
                let (prearm_ok, stops) = {
                    let s = script.lock().unwrap();
                    if let Some((at, mode, why)) = s.mode_switch {
                        if t >= at && !sim.switched {
                            sim.switched = true;
                            sim.mode = mode;
                            if let Some(w) = why { extra.push(text(w)); }
                        }
                    }
                    if s.reboot_at.is_some_and(|at| t >= at && sim.booted_at < at) {
                        sim.booted_at = t;
                        sim.mode = 0;
                        sim.armed = false;
                        sim.rel_alt = 0.0;
                        sim.target_alt = 0.0;
                        sim.streaming = false;
                    }
                    (t >= s.prearm_ok_after, s.telemetry_stops)
                };
                if let Some(at) = stops {
                    if t >= at && t < at + 0.1 { sim.streaming = false; }
                }
                // Climb or descend at 5 m/s.
                if sim.mode == 6 || sim.mode == 9 { sim.target_alt = 0.0; }
                let d = (sim.target_alt - sim.rel_alt).clamp(-0.5, 0.5);
                if sim.armed { sim.rel_alt += d; }
                if (sim.mode == 6 || sim.mode == 9) && sim.rel_alt <= 0.01 { sim.armed = false; }
                let base = if sim.armed { MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED } else { MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED };
                let mavtype = if sim.is_target { MavType::MAV_TYPE_GROUND_ROVER } else { MavType::MAV_TYPE_QUADROTOR };
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA { custom_mode: sim.mode, mavtype, autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode: base, system_status: MavState::MAV_STATE_ACTIVE, mavlink_version: 3 });
                let mut out = vec![hb];
                if sim.streaming {
                    let gps = MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA { fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX, satellites_visible: 12, ..Default::default() });
                    let pos = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA { time_boot_ms: ((t - sim.booted_at) * 1000.0) as u32 + 60_000, lat: (sim.lat * 1e7) as i32, lon: (sim.lon * 1e7) as i32, alt: 584_000 + (sim.rel_alt * 1000.0) as i32, relative_alt: (sim.rel_alt * 1000.0) as i32, ..Default::default() });
                    let landed = if sim.rel_alt < 0.1 { MavLandedState::MAV_LANDED_STATE_ON_GROUND } else { MavLandedState::MAV_LANDED_STATE_IN_AIR };
                    let ext = MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA { landed_state: landed, ..Default::default() });
                    let bit = MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
                    let sys = MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                        onboard_control_sensors_present: bit,
                        onboard_control_sensors_enabled: bit,
                        onboard_control_sensors_health: if prearm_ok { bit } else { MavSysStatusSensor::empty() },
                        ..Default::default()
                    });
                    out.extend([gps, pos, ext]);
                    if !sim.is_target { out.push(sys); }
                }
                out.extend(extra);
                for m in out {
                    if events.send(LinkEvent { link, at: Instant::now(), inbound: msg(&sim, m, &mut enc) }).await.is_err() { return; }
                }
            }
        }
    }
}

/// Flies the 3-agent mission against scripted vehicles; `shutdown_after` interrupts it.
async fn fly_scripted(scripts: Vec<Arc<Mutex<Script>>>, shutdown_after: Option<Duration>) -> FlightReport {
    fly_scripted_with(scripts, shutdown_after, |_| {}).await
}

/// As [`fly_scripted`], with the mission edited first.
async fn fly_scripted_with(scripts: Vec<Arc<Mutex<Script>>>, shutdown_after: Option<Duration>, edit: impl FnOnce(&mut Mission)) -> FlightReport {
    fly_scripted_cfg(scripts, shutdown_after, |c| edit(&mut c.mission)).await
}

/// As [`fly_scripted`], with the flight's configuration (mission, policies) edited first.
async fn fly_scripted_cfg(scripts: Vec<Arc<Mutex<Script>>>, shutdown_after: Option<Duration>, edit: impl FnOnce(&mut FlightConfig)) -> FlightReport {
    let m = common::paper_mission_of(6);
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
        let sim = Sim { sysid, lat: g.lat, lon: g.lon, rel_alt: 0.0, mode: if is_target { 10 } else { 0 }, armed: false, target_alt: 0.0, is_target, switched: false, streaming: true, booted_at: 0.0 };
        tokio::spawn(vehicle(sim, n, rx, events_tx.clone(), scripts[n].clone(), start));
    }
    drop(events_tx);
    let mut cfg = common::scripted_flight(m, links);
    edit(&mut cfg);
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
    assert_eq!(report.failure, None);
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

/// Flies the scripted mission to its end (with a generous limit on the paused clock).
async fn fly_to_end(s: &[Arc<Mutex<Script>>]) -> FlightReport {
    tokio::time::timeout(Duration::from_secs(2000), fly_scripted(s.to_vec(), None)).await.expect("flight ends")
}

/// The resend schedule on the paused clock: the policy holds every agent still, so every
/// position target after the first of a decision is a re-send; between the first and the end
/// action no two are more than 500 ms apart (the resend period, 400 ms, plus at most one
/// supervisor tick). The real-time pymavlink flight checks the same with slack for a loaded
/// machine (tests/python/controller/test_fly_on_the_wire.py).
#[tokio::test(start_paused = true)]
async fn position_targets_are_never_more_than_500_ms_apart_until_the_end_action() {
    let s = scripts();
    let report = fly_to_end(&s).await;
    assert_eq!(report.end_reason, "episode complete", "{report:?}");
    for (i, sc) in s.iter().take(3).enumerate() {
        let sc = sc.lock().unwrap();
        let rtl = sc.seen_commands.iter().zip(&sc.seen_at).find(|(c, _)| c.0 == MavCmd::MAV_CMD_DO_SET_MODE && c.2 == 6.0).map(|(_, t)| *t).expect("RTL");
        let at: Vec<f64> = sc.position_targets_at.iter().copied().filter(|&t| t < rtl).collect();
        // Six decisions 5 s apart, re-sent about twice a second in between.
        assert!(at.len() >= 6 * 10, "agent {i}: {} position targets", at.len());
        let gaps: Vec<f64> = at.windows(2).map(|w| w[1] - w[0]).collect();
        let widest = gaps.iter().copied().fold(0.0, f64::max);
        assert!(widest <= 0.5 + 1e-6, "agent {i}: position targets {widest:.3} s apart: {gaps:?}");
        assert!(sc.position_targets_at.iter().all(|&t| t < rtl + 0.05), "agent {i}: position targets after the end action");
    }
}

fn commands_after(s: &Arc<Mutex<Script>>, t: f64) -> Vec<(MavCmd, u8, f32)> {
    let s = s.lock().unwrap();
    s.seen_commands.iter().zip(&s.seen_at).filter(|(_, &at)| at >= t).map(|(c, _)| *c).collect()
}

#[tokio::test(start_paused = true)]
async fn arming_refused_while_the_autopilot_boots_is_asked_again_until_it_arms() {
    let s = scripts();
    for sc in s.iter().take(3) {
        sc.lock().unwrap().arm_refused_until = 20.0;
    }
    let report = fly_to_end(&s).await;
    assert_eq!(report.end_reason, "episode complete", "{report:?}");
    assert_eq!(report.failure, None);
    let arms = s[0].lock().unwrap().seen_commands.iter().filter(|c| c.0 == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).count();
    assert!(arms >= 5, "ARM asked {arms} times in 20 s of refusals");
    assert!(report.vehicles.iter().take(3).all(|v| v.final_phase == Phase::Landed && v.relaying_decisions == 6), "{:?}", report.vehicles);
}

#[tokio::test(start_paused = true)]
async fn preflight_waits_for_the_prearm_checks_before_arming() {
    let s = scripts();
    s[1].lock().unwrap().prearm_ok_after = 30.0;
    let report = fly_to_end(&s).await;
    assert_eq!(report.end_reason, "episode complete");
    let first_arm = {
        let sc = s[1].lock().unwrap();
        sc.seen_commands.iter().zip(&sc.seen_at).find(|(c, _)| c.0 == MavCmd::MAV_CMD_COMPONENT_ARM_DISARM).map(|(_, t)| *t)
    };
    assert!(first_arm.is_some_and(|t| t >= 30.0), "armed at {first_arm:?}, before its prearm checks passed");
}

#[tokio::test(start_paused = true)]
async fn arming_refused_past_its_limit_drops_the_agent_and_names_the_last_prearm_text() {
    let s = scripts();
    s[0].lock().unwrap().arm_refused_until = 1e9;
    let report = fly_to_end(&s).await;
    assert_eq!(report.end_reason, "episode complete");
    let v = &report.vehicles[0];
    let events = v.events.join("; ");
    assert!(events.contains("arming refused for 60 s") && events.contains("Arm: AHRS: waiting for home"), "{events}");
    assert!(v.left_swarm.as_deref().unwrap_or("").contains("could not launch"), "{v:?}");
    assert!(v.statustexts.iter().any(|t| t.text == "Arm: AHRS: waiting for home"));
    assert_eq!(v.relaying_decisions, 0);
    assert!(report.vehicles[1].relaying_decisions == 6 && report.vehicles[2].relaying_decisions == 6);
}

#[tokio::test(start_paused = true)]
async fn a_mode_change_accepted_but_never_shown_fails_the_launch_within_its_limit() {
    let s = scripts();
    s[2].lock().unwrap().ignore_mode_changes = true;
    let report = fly_to_end(&s).await;
    assert_eq!(report.end_reason, "episode complete");
    let events = report.vehicles[2].events.join("; ");
    assert!(events.contains("GUIDED not shown in its HEARTBEAT within 15 s"), "{events}");
    // It never armed, so nothing to land: the run is not a failure.
    assert_eq!(report.failure, None, "{:?}", report.unconfirmed_landings);
}

#[tokio::test(start_paused = true)]
async fn a_vehicle_silent_during_launch_is_dropped_and_its_landing_reported_unconfirmed() {
    let s = scripts();
    s[1].lock().unwrap().silent_after = Some(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM);
    let report = fly_to_end(&s).await;
    assert_eq!(report.decisions, 6, "the others flew the episode");
    let events = report.vehicles[1].events.join("; ");
    assert!(events.contains("no COMMAND_ACK after 6 tries"), "{events}");
    assert_eq!(report.vehicles[1].final_phase, Phase::Ending);
    assert_eq!(report.unconfirmed_landings.len(), 1, "{:?}", report.unconfirmed_landings);
    assert!(report.failure.as_deref().unwrap_or("").contains("no confirmed landing"), "{:?}", report.failure);
}

#[tokio::test(start_paused = true)]
async fn a_pilots_mode_change_takes_the_agent_out_of_the_graph_and_is_never_fought() {
    let s = scripts();
    s[1].lock().unwrap().mode_switch = Some((12.0, 5, None)); // LOITER, link up, no failsafe text
    let report = fly_to_end(&s).await;
    let v = &report.vehicles[1];
    assert!(matches!(v.final_phase, Phase::Released(Release::PilotOverride { mode: 5 })), "{:?}", v.final_phase);
    assert!(v.relaying_decisions < 6, "still counted as a relay: {}", v.relaying_decisions);
    let after = commands_after(&s[1], 12.5);
    assert!(after.iter().all(|c| c.0 == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL), "commanded after the pilot took it: {after:?}");
    // Not a failure of the run: the pilot holds it.
    assert_eq!(report.failure, None);
}

/// The HEARTBEAT in STABILIZE that a rebooted autopilot sends first reads as a pilot's switch;
/// the boot clock going back a moment later says it was a reboot (the run goes on and ends).
#[tokio::test(start_paused = true)]
async fn a_reboot_heard_as_a_mode_change_first_is_still_a_reboot() {
    let s = scripts();
    s[2].lock().unwrap().reboot_at = Some(12.0);
    let report = fly_to_end(&s).await;
    let v = &report.vehicles[2];
    assert!(v.events.iter().any(|e| e.contains("its autopilot rebooted; out of the swarm")), "{:?}", v.events);
    // On the ground after its reboot: confirmed there, as any agent at the end.
    assert_eq!(v.final_phase, Phase::Landed, "{:?}", v.events);
    // Not taken back into the swarm (no GUIDED, arming or takeoff): only its streams asked for
    // again and, unlike a pilot's vehicle, the mission's end action (RTL) at the end.
    let after = commands_after(&s[2], 12.5);
    let modes: Vec<f32> = after.iter().filter(|c| c.0 == MavCmd::MAV_CMD_DO_SET_MODE).map(|c| c.2).collect();
    assert_eq!(modes, vec![6.0], "{after:?}");
    assert!(after.iter().all(|c| matches!(c.0, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL | MavCmd::MAV_CMD_DO_SET_MODE)), "commanded after its reboot: {after:?}");
}

#[tokio::test(start_paused = true)]
async fn a_failsafe_announced_by_statustext_is_a_failsafe_not_a_pilot() {
    let s = scripts();
    s[0].lock().unwrap().mode_switch = Some((12.0, 6, Some("Battery 1 is low 10.50V used 4200 mAh")));
    let report = fly_to_end(&s).await;
    let v = &report.vehicles[0];
    let left = v.left_swarm.clone().unwrap_or_default();
    assert!(left.contains("failsafe") && left.contains("Battery 1 is low"), "{left}");
    // RTL'd home by its failsafe, confirmed on the ground, never commanded again.
    assert_eq!(v.final_phase, Phase::Landed);
    assert!(commands_after(&s[0], 12.5).iter().all(|c| c.0 == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL));
}

#[tokio::test(start_paused = true)]
async fn a_gcs_failsafe_during_an_outage_is_left_alone_by_default() {
    let s = scripts();
    {
        let mut sc = s[1].lock().unwrap();
        sc.silent = Some((14.0, 22.0));
        sc.mode_switch = Some((17.0, 6, None)); // RTL while nobody hears it
    }
    let report = fly_to_end(&s).await;
    let v = &report.vehicles[1];
    assert!(v.left_swarm.as_deref().unwrap_or("").contains("after a link outage"), "{v:?}");
    assert_eq!(v.final_phase, Phase::Landed);
    assert!(!commands_after(&s[1], 22.0).iter().any(|c| c.0 == MavCmd::MAV_CMD_DO_SET_MODE && c.2 == 4.0), "taken back without supervision.on_failsafe: resume");
}

#[tokio::test(start_paused = true)]
async fn a_gcs_failsafe_during_an_outage_is_resumed_when_the_mission_says_so() {
    let s = scripts();
    {
        let mut sc = s[1].lock().unwrap();
        sc.silent = Some((14.0, 18.0));
        sc.mode_switch = Some((15.0, 5, None)); // LOITER (it holds in the air) while unheard
    }
    let report = tokio::time::timeout(Duration::from_secs(2000), fly_scripted_with(s.clone(), None, |m| m.supervision.resume_after_failsafe = true))
        .await
        .expect("flight ends");
    let v = &report.vehicles[1];
    let events = v.events.join("; ");
    assert!(events.contains("taken back") && events.contains("back in GUIDED"), "{events}");
    assert!(commands_after(&s[1], 18.0).iter().any(|c| c.0 == MavCmd::MAV_CMD_DO_SET_MODE && c.2 == 4.0));
    assert!(v.rejoins >= 1);
    assert_eq!(v.final_phase, Phase::Landed);
}

#[tokio::test(start_paused = true)]
async fn telemetry_that_stops_while_heartbeats_go_on_is_asked_for_again() {
    let s = scripts();
    s[2].lock().unwrap().telemetry_stops = Some(12.0);
    let report = fly_to_end(&s).await;
    let events = report.vehicles[2].events.join("; ");
    assert!(events.contains("streams asked for again"), "{events}");
    let asked = commands_after(&s[2], 12.0).iter().filter(|c| c.0 == MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL).count();
    assert!(asked > 0);
    assert_eq!(report.vehicles[2].final_phase, Phase::Landed);
}

#[tokio::test(start_paused = true)]
async fn a_run_in_which_no_agent_reaches_the_swarm_is_a_failure() {
    let s = scripts();
    for sc in s.iter().take(3) {
        sc.lock().unwrap().ignore_mode_changes = true;
    }
    let report = fly_to_end(&s).await;
    assert_eq!(report.end_reason, "no agent reached the swarm");
    assert!(report.failure.is_some());
    assert_eq!(report.decisions, 0);
}

#[tokio::test(start_paused = true)]
async fn a_vehicle_whose_gcs_failsafe_would_not_see_this_controller_is_refused_when_the_mission_says_so() {
    let s = scripts();
    for sc in s.iter().take(3) {
        sc.lock().unwrap().params = vec![("FS_GCS_ENABLE", 1.0), ("MAV_GCS_SYSID", 255.0)];
    }
    s[0].lock().unwrap().params = vec![("FS_GCS_ENABLE", 1.0), ("MAV_GCS_SYSID", 254.0)];
    let report = tokio::time::timeout(Duration::from_secs(2000), fly_scripted_with(s.clone(), None, |m| m.supervision.refuse_unseen_gcs = true))
        .await
        .expect("flight ends");
    let why = report.preflight_error.clone().expect("refused");
    assert!(why.contains("sysid 1") && why.contains("is 254"), "{why}");
    // With the default (warn) it flies, and says so in the vehicle's events.
    let s2 = scripts();
    for sc in s2.iter().take(3) {
        sc.lock().unwrap().params = vec![("FS_GCS_ENABLE", 1.0), ("MAV_GCS_SYSID", 255.0)];
    }
    s2[0].lock().unwrap().params = vec![("FS_GCS_ENABLE", 1.0), ("SYSID_MYGCS", 254.0)];
    let report = fly_to_end(&s2).await;
    assert_eq!(report.end_reason, "episode complete");
    assert!(report.vehicles[0].events.join("; ").contains("would not see this controller"));
    assert!(report.vehicles[1].events.is_empty(), "{:?}", report.vehicles[1].events);
}

#[tokio::test(start_paused = true)]
async fn a_resent_takeoff_refused_while_the_first_one_climbs_is_no_launch_failure() {
    let s = scripts();
    s[0].lock().unwrap().drop_ack_of = Some(MavCmd::MAV_CMD_NAV_TAKEOFF);
    let report = fly_to_end(&s).await;
    let v = &report.vehicles[0];
    assert!(v.left_swarm.is_none(), "{:?}", v.events);
    assert!(v.events.join("; ").contains("a resent takeoff was refused"), "{:?}", v.events);
    assert_eq!(v.relaying_decisions, 6);
}

/// A policy that blocks its worker for `block` of the paused clock at every decision, and
/// says when it was asked. It waits in real time too at most 30 s (a broken test ends).
struct Blocking {
    block: Duration,
    blocked: Arc<std::sync::atomic::AtomicBool>,
    /// Told when the policy starts blocking (the test's clock moves while it blocks), and
    /// until when it blocks.
    blocking: Arc<tokio::sync::Notify>,
    until: Arc<Mutex<Instant>>,
    asked_at: Arc<Mutex<Vec<Instant>>>,
}

impl bridging::Policy for Blocking {
    fn name(&self) -> String {
        "blocking".into()
    }
    fn decide(&mut self, _: &bridging::TaskConfig, _: &bridging::World, _: &bridging::Graph, out: &mut [bridging::Decision]) {
        let asked = Instant::now();
        self.asked_at.lock().unwrap().push(asked);
        *self.until.lock().unwrap() = asked + self.block;
        self.blocked.store(true, std::sync::atomic::Ordering::SeqCst);
        self.blocking.notify_one();
        let real = std::time::Instant::now();
        while Instant::now() < asked + self.block && real.elapsed() < Duration::from_secs(30) {
            std::thread::sleep(Duration::from_micros(200));
        }
        self.blocked.store(false, std::sync::atomic::Ordering::SeqCst);
        out.fill(Ok(bridging::Action::HOLD));
    }
}

#[tokio::test(start_paused = true)]
async fn a_policy_that_blocks_is_replaced_by_the_fallback_at_its_deadline_while_heartbeats_and_acks_go_on() {
    let blocked = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let asked_at = Arc::new(Mutex::new(Vec::new()));
    let blocking = Arc::new(tokio::sync::Notify::new());
    let until = Arc::new(Mutex::new(Instant::now()));
    // A blocked worker holds the paused clock still (tokio does so for every blocking task):
    // while the policy blocks, this task moves the clock on by hand, 10 ms at a time, up to
    // the instant the policy returns, so that every run sees the same times. It waits for the
    // policy on a notification, not on the clock, which does not move by itself then.
    let clock = {
        let (blocked, blocking, until) = (blocked.clone(), blocking.clone(), until.clone());
        tokio::spawn(async move {
            loop {
                blocking.notified().await;
                while blocked.load(std::sync::atomic::Ordering::SeqCst) {
                    let left = until.lock().unwrap().saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        tokio::task::yield_now().await;
                    } else {
                        tokio::time::advance(left.min(Duration::from_millis(10))).await;
                    }
                }
            }
        })
    };
    let s = scripts();
    let start = Instant::now();
    // 4 s of a 5 s decision period: past the 2.5 s deadline, free again for the next decision.
    let policy = Blocking { block: Duration::from_secs(4), blocked: blocked.clone(), blocking, until, asked_at: asked_at.clone() };
    let fly = fly_scripted_cfg(s.clone(), None, |c| {
        c.policy = Box::new(policy);
        c.fallback = Some(Box::new(Hold));
    });
    let report = tokio::time::timeout(Duration::from_secs(2000), fly).await.expect("flight ends");
    clock.abort();
    assert_eq!(report.end_reason, "episode complete", "{report:?}");
    assert_eq!(report.decisions, 6);
    assert_eq!(report.deadline_missed, 6, "every decision missed its deadline");
    assert_eq!(report.fallbacks_by_reason.get("missed its deadline"), Some(&18), "{:?}", report.fallbacks_by_reason);
    assert!(report.vehicles.iter().take(3).all(|v| v.relaying_decisions == 6 && v.final_phase == Phase::Landed), "{:?}", report.vehicles);
    let asked: Vec<f64> = asked_at.lock().unwrap().iter().map(|a| a.duration_since(start).as_secs_f64()).collect();
    assert_eq!(asked.len(), 6, "{asked:?}");
    let sc = s[0].lock().unwrap();
    // The fallback's position target goes out at the deadline, not when the policy returns.
    let first_target = sc.position_targets_at.iter().copied().find(|&t| t >= asked[0]).expect("a position target");
    assert!(first_target >= asked[0] + 2.5 && first_target < asked[0] + 2.6, "asked at {:.2} s, first position target at {first_target:.2} s", asked[0]);
    // Heartbeats at 1 Hz and position targets at 2.5 Hz all along, the policy blocked or not.
    for &a in &asked {
        let hb = sc.heartbeats_at.iter().filter(|&&t| t >= a && t < a + 4.0).count();
        assert!(hb >= 3, "{hb} heartbeats while the policy blocked from {a:.2} s");
    }
    let targets_while_blocked = sc.position_targets_at.iter().filter(|&&t| t >= asked[1] && t < asked[1] + 4.0).count();
    assert!(targets_while_blocked >= 8, "{targets_while_blocked} position targets while the policy blocked");
    // The end action goes out and is acknowledged while the last decision's policy still blocks.
    let rtl_at = sc.seen_commands.iter().zip(&sc.seen_at).find(|(c, _)| c.0 == MavCmd::MAV_CMD_DO_SET_MODE && c.2 == 6.0).map(|(_, t)| *t).expect("RTL");
    assert!(rtl_at < asked[5] + 4.0, "RTL at {rtl_at:.2} s, after the policy returned at {:.2} s", asked[5] + 4.0);
    assert!(report.vehicles.iter().take(3).all(|v| v.end_action_acked));
}

/// Sends agent 1 (index 0) one step north, towards agent 2, every decision; the others hold.
struct TowardsAgentTwo;

impl bridging::Policy for TowardsAgentTwo {
    fn name(&self) -> String {
        "towards-agent-2".into()
    }
    fn decide(&mut self, _: &bridging::TaskConfig, _: &bridging::World, _: &bridging::Graph, out: &mut [bridging::Decision]) {
        out.fill(Ok(bridging::Action::HOLD));
        out[0] = Ok(bridging::Action::from_signs(0, 1));
    }
}

/// The paper's mission with its three agents (30 m apart) in one altitude band that keeps
/// them `sep_m` apart, or in their own layers (`None`).
fn banded(sep_m: Option<f64>) -> impl FnOnce(&mut FlightConfig) {
    move |c| {
        if let Some(sep) = sep_m {
            let text = include_str!("../missions/paper-3-agents.yaml")
                .replace("episode_steps: 100", "episode_steps: 6")
                .replace("altitude_m: 20}", "band: 0}")
                .replace("altitude_m: 25}", "band: 0}")
                .replace("altitude_m: 30}", "band: 0}")
                .replace("targets:\n", &format!("bands: {{altitudes_m: [20, 40], min_horizontal_separation_m: {sep}}}\n\ntargets:\n"));
            c.mission = Mission::parse(&text, std::path::Path::new("missions/paper-3-agents.yaml")).unwrap();
            assert!(c.mission.agents.iter().all(|a| a.band == Some(0) && a.altitude_m == 20.0));
        }
        c.policy = Box::new(TowardsAgentTwo);
    }
}

#[tokio::test(start_paused = true)]
async fn a_waypoint_that_would_break_a_bands_separation_is_held_back_and_counted() {
    // One step north is 15 m: agent 1 would come 15 m from agent 2, inside the band's 25 m.
    let report = fly_scripted_cfg(scripts(), None, banded(Some(25.0))).await;
    assert_eq!(report.end_reason, "episode complete", "{report:?}");
    assert_eq!(report.decisions, 6);
    assert_eq!(report.waypoints_held_back, 6, "agent 1 is held back at every decision");
    assert!(report.vehicles.iter().take(3).all(|v| v.final_phase == Phase::Landed), "{:?}", report.vehicles);
    // A separation the step keeps (15 m from agent 2 is more than 10 m): nothing held back.
    let report = fly_scripted_cfg(scripts(), None, banded(Some(10.0))).await;
    assert_eq!((report.decisions, report.waypoints_held_back), (6, 0));
    // Own layers, no bands: nothing to keep.
    let report = fly_scripted_cfg(scripts(), None, banded(None)).await;
    assert_eq!((report.decisions, report.waypoints_held_back), (6, 0));
}

/// Faults for every agent at every decision (a policy with nothing usable to say).
struct AlwaysFaults;

impl bridging::Policy for AlwaysFaults {
    fn name(&self) -> String {
        "always-faults".into()
    }
    fn decide(&mut self, _: &bridging::TaskConfig, _: &bridging::World, _: &bridging::Graph, out: &mut [bridging::Decision]) {
        out.fill(Err(bridging::PolicyFault::NonFinite));
    }
}

/// A fallback that panics whenever it is asked.
struct PanickingFallback;

impl bridging::Policy for PanickingFallback {
    fn name(&self) -> String {
        "panics".into()
    }
    fn decide(&mut self, _: &bridging::TaskConfig, _: &bridging::World, _: &bridging::Graph, _: &mut [bridging::Decision]) {
        panic!("the fallback broke");
    }
}

#[tokio::test(start_paused = true)]
async fn a_fallback_that_panics_stays_off_the_event_loop_and_its_agents_hold() {
    // The fallback computes on a worker of its own: its panic is that worker's, the flight
    // goes on, and every agent the policy had nothing for holds, counted as a fallback.
    let report = fly_scripted_cfg(scripts(), None, |c| {
        c.policy = Box::new(AlwaysFaults);
        c.fallback = Some(Box::new(PanickingFallback));
    })
    .await;
    assert_eq!(report.end_reason, "episode complete", "{report:?}");
    assert_eq!(report.decisions, 6);
    assert_eq!(report.deadline_missed, 0);
    assert_eq!(report.fallbacks, 18, "{:?}", report.fallbacks_by_reason);
    assert!(report.vehicles.iter().take(3).all(|v| v.relaying_decisions == 6 && v.final_phase == Phase::Landed), "{:?}", report.vehicles);
}

#[tokio::test(start_paused = true)]
async fn an_agent_pinned_to_px4_whose_heartbeat_says_ardupilot_is_refused_at_preflight_with_the_reason() {
    let s = scripts();
    let report = tokio::time::timeout(Duration::from_secs(2000), fly_scripted_with(s.clone(), None, |m| m.agents[1].autopilot = Some(swarm_mission::Autopilot::Px4)))
        .await
        .expect("flight ends");
    let why = report.preflight_error.clone().expect("refused");
    assert!(why.contains("wrong autopilot") && why.contains("sysid 2") && why.contains("`autopilot: px4`") && why.contains("MAV_AUTOPILOT_ARDUPILOTMEGA"), "{why}");
    assert!(!why.contains("sysid 1") && !why.contains("sysid 3"), "{why}");
    // Refused at once (the first heartbeat says it), not at the preflight's timeout.
    assert_eq!(report.decisions, 0);
    assert!(s[1].lock().unwrap().seen_commands.iter().all(|(c, _, _)| *c != MavCmd::MAV_CMD_COMPONENT_ARM_DISARM));
    assert!(report.vehicles.iter().take(3).all(|v| v.final_phase != Phase::Landed), "nothing took off, nothing landed");
}

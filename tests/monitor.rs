//! `swarmctl monitor` (the ground station as a monitor of an onboard swarm), on loopback with OS-chosen ports.
//!
//! Each vehicle is a UDP socket of the test: it learns the monitor's address from the first
//! datagram the monitor sends it (its GCS heartbeat), then streams HEARTBEAT and
//! GLOBAL_POSITION_INT in real MAVLink 2, answers COMMAND_LONG with COMMAND_ACK and records
//! every command. Agent 3's telemetry is silent: the monitor hears it on the mesh only
//! (SWARM_MESH_NODE datagrams sent to its mesh socket). Every wait has a limit.

mod common;

use mavlink::dialects::ardupilotmega::*;
use mavlink::MavHeader;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use swarm_mesh::{Header, MeshMessage, NodeState, Phase, QuantizedLatent, MESH_COMPONENT};
use swarm_mission::{Geo, Link};
use swarmctl::agent::monitor::{run_monitor, MonitorConfig, MonitorReport};
use tokio::net::UdpSocket;

fn frame(sysid: u8, msg: &MavMessage) -> Vec<u8> {
    let mut out = Vec::new();
    mavlink::write_v2_msg(&mut out, MavHeader { system_id: sysid as u32, component_id: 1, sequence: 0 }, msg).unwrap();
    out
}

/// A vehicle on a socket: streams `at` (unless `silent`), records the commands it gets.
async fn vehicle(sock: UdpSocket, sysid: u8, at: Geo, silent: bool, commands: Arc<Mutex<Vec<COMMAND_LONG_DATA>>>, frames: Arc<Mutex<u32>>) {
    let mut buf = vec![0u8; 2048];
    let mut peer = None;
    let mut dec = swarmctl::mav::Decoder::new(None);
    let mut tick = tokio::time::interval(Duration::from_millis(10));
    for _ in 0..1000 {
        tokio::select! {
            r = sock.recv_from(&mut buf) => {
                let Ok((len, from)) = r else { return };
                peer = Some(from);
                let mut got = Vec::new();
                dec.push(&buf[..len], false, &mut got);
                for i in got {
                    *frames.lock().unwrap() += 1;
                    if let MavMessage::COMMAND_LONG(c) = i.message {
                        let ack = MavMessage::COMMAND_ACK(COMMAND_ACK_DATA { command: c.command, result: MavResult::MAV_RESULT_ACCEPTED, target_system: i.header.system_id as u8, target_component: i.header.component_id, ..Default::default() });
                        commands.lock().unwrap().push(c);
                        let _ = sock.send_to(&frame(sysid, &ack), from).await;
                    }
                }
            }
            _ = tick.tick() => {
                let (Some(p), false) = (peer, silent) else { continue };
                let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA { custom_mode: 4, mavtype: MavType::MAV_TYPE_QUADROTOR, autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode: MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED | MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, system_status: MavState::MAV_STATE_ACTIVE, mavlink_version: 3 });
                let pos = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA { lat: (at.lat * 1e7).round() as i32, lon: (at.lon * 1e7).round() as i32, alt: (at.alt * 1e3).round() as i32, ..Default::default() });
                let _ = sock.send_to(&frame(sysid, &hb), p).await;
                let _ = sock.send_to(&frame(sysid, &pos), p).await;
            }
        }
    }
}

struct Run {
    report: MonitorReport,
    commands: Vec<Vec<COMMAND_LONG_DATA>>,
    frames: Vec<u32>,
    placed: Vec<Geo>,
}

/// The 3-agent mission with every vehicle at `agents` / the two targets (map points), each on
/// its own loopback socket; the monitor runs ~1 s of wall time at 50x (10 mission periods).
async fn fly(agents: [[f64; 2]; 3], end_on_exit: bool) -> Run {
    let mut m = common::paper_mission();
    let targets = [[0.2, 0.5], [0.8, 0.5]];
    let placed: Vec<Geo> = agents.iter().chain(targets.iter()).map(|p| m.frame.map_to_geo(bridging::Point::new(p[0], p[1]), 20.0)).collect();
    let mut socks = Vec::new();
    for _ in 0..5 {
        let s = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        socks.push(s);
    }
    for (k, s) in socks.iter().enumerate() {
        let port = s.local_addr().unwrap().port();
        let l = Link::UdpOut { host: "127.0.0.1".into(), port };
        if k < 3 { m.agents[k].link = l } else { m.targets[k - 3].link = l }
    }
    let ids: Vec<u8> = m.agents.iter().map(|a| a.id.sysid).chain(m.targets.iter().map(|t| t.id.sysid)).collect();
    let commands: Vec<_> = (0..5).map(|_| Arc::new(Mutex::new(Vec::new()))).collect();
    let frames: Vec<_> = (0..5).map(|_| Arc::new(Mutex::new(0u32))).collect();
    for (k, s) in socks.into_iter().enumerate() {
        tokio::spawn(vehicle(s, ids[k], placed[k], k == 2, commands[k].clone(), frames[k].clone()));
    }
    // Agent 3 on the mesh only: its phase-1 broadcast every 20 ms.
    let mesh = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mesh_addr = mesh.local_addr().unwrap();
    let g3 = placed[2];
    let sysid3 = ids[2];
    tokio::spawn(async move {
        let s = UdpSocket::bind("127.0.0.1:0").await.unwrap();
        for d in 0..100u32 {
            let node = NodeState { decision: d, lat: (g3.lat * 1e7).round() as i32, lon: (g3.lon * 1e7).round() as i32, alt: (g3.alt * 1e3).round() as i32, targets: [[0; 3]; 2], phase: Phase::Features, last_action: 0, degree: 0, latent: QuantizedLatent::quantize(&[]) };
            let bytes = MeshMessage::Node(node).encode(Header { sequence: d as u8, system_id: sysid3, component_id: MESH_COMPONENT });
            let _ = s.send_to(&bytes, mesh_addr).await;
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    let (tx, rx) = tokio::sync::mpsc::channel(1024);
    let all: Vec<(Link, u16)> = m.agents.iter().map(|a| (a.link.clone(), a.id.network)).chain(m.targets.iter().map(|t| (t.link.clone(), t.id.network))).collect();
    let served = all.iter().map(|(l, n)| (swarmctl::link::link_key(l, *n), 1)).collect();
    let mut links = Vec::new();
    let resolved = swarmctl::link::open_links(&all, &served, &mut links, &mut Default::default(), None, &tx).await.unwrap();
    drop(tx);
    let cfg = MonitorConfig { mission: m.clone(), agent_links: resolved[..3].to_vec(), target_links: resolved[3..].to_vec(), time_scale: 50.0, end_on_exit, mesh_signing: None };
    let run = run_monitor(cfg, links, rx, Some(mesh), None, tokio::time::sleep(Duration::from_millis(1000)));
    let report = tokio::time::timeout(Duration::from_secs(20), run).await.expect("the monitor ends within its limits");
    Run { report, commands: commands.iter().map(|c| c.lock().unwrap().clone()).collect(), frames: frames.iter().map(|f| *f.lock().unwrap()).collect(), placed }
}

fn close(p: Option<[f64; 3]>, g: Geo) -> bool {
    p.is_some_and(|p| (p[0] - g.lat).abs() < 1e-6 && (p[1] - g.lon).abs() < 1e-6 && (p[2] - g.alt).abs() < 0.01)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn monitor_reports_positions_and_coverage_from_telemetry_and_mesh_and_commands_nothing() {
    // A chain between the targets (0.15 apart, range 0.25): linked.
    let r = fly([[0.35, 0.5], [0.5, 0.5], [0.65, 0.5]], false).await;
    let rep = &r.report;
    assert!(rep.samples >= 3, "samples {}", rep.samples);
    assert_eq!(rep.linked, rep.samples, "{rep:?}");
    assert_eq!(rep.coverage_pct, 100.0);
    assert!(rep.mesh_nodes_heard > 0);
    for (k, v) in rep.vehicles.iter().enumerate() {
        assert!(close(v.position, r.placed[k]), "vehicle {k}: {:?} vs {:?}", v.position, r.placed[k]);
        assert_eq!(v.end_action, None);
    }
    assert_eq!(rep.vehicles[0].source.as_deref(), Some("telemetry"));
    assert_eq!(rep.vehicles[0].mode.as_deref(), Some("GUIDED"));
    assert_eq!(rep.vehicles[2].source.as_deref(), Some("mesh"), "agent 3 is heard on the mesh only");
    assert!(!rep.end_action_sent);
    // It listened and spoke (heartbeats reached every vehicle) but commanded nothing.
    for k in 0..5 {
        assert!(r.frames[k] > 0, "vehicle {k} heard no heartbeat");
        assert!(r.commands[k].is_empty(), "vehicle {k} got {:?}", r.commands[k]);
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn monitor_with_end_on_exit_sends_every_agent_the_missions_end_action() {
    // Every agent at target 1: target 2 is out of reach, unlinked.
    let r = fly([[0.2, 0.5], [0.21, 0.5], [0.22, 0.5]], true).await;
    let rep = &r.report;
    assert!(rep.samples >= 3 && rep.linked == 0, "{rep:?}");
    assert!(rep.end_action_sent);
    // paper-3-agents: end_action rtl (ArduCopter's RTL is custom mode 6).
    for k in 0..3 {
        let c = &r.commands[k];
        assert!(!c.is_empty(), "agent {k} got no end action");
        assert!(c.iter().all(|c| c.command == MavCmd::MAV_CMD_DO_SET_MODE && c.param2 == 6.0 && c.target_system == rep.vehicles[k].sysid), "{c:?}");
        assert_eq!(rep.vehicles[k].end_action.as_deref(), Some("RTL accepted"));
    }
    // Targets are not commanded.
    assert!(r.commands[3].is_empty() && r.commands[4].is_empty());
}

//! The live view from outside: its HTTP endpoints and event stream on loopback, the CLI's
//! refusals, and `swarmctl replay` on a run directory built here with the record's own types.
//! (The page in a real browser: tests/python/view, scripts/ci.d/60-view.sh.)
//!
//! Modules:
//! - `http`: the page and its assets, the state, the event stream, the end action's guard.
//! - `cli`: `--serve` refusals (address in use, `--serve-control` alone).
//! - `replay`: a recorded run played and drawn again; bad files are errors with the place;
//!   Ctrl-C or SIGTERM ends `replay --serve` with exit 0, while it plays or after.
//! - `demo`: `view-demo` streams until Ctrl-C or SIGTERM, then exits 0.
//!
//! Every server binds `127.0.0.1:0`; every wait has a limit.

mod common;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use swarmctl::view::state::{Kind, MapInfo, Snapshot, VehicleView};
use swarmctl::view::{server, Publisher};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::TcpStream;
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(20);

use common::swarmctl_command as swarmctl;
use common::{repo, scratch};

/// A response: status, headers (lower-case names), body.
struct Response {
    status: u16,
    headers: Vec<(String, String)>,
    body: String,
}

impl Response {
    fn header(&self, name: &str) -> Option<&str> {
        self.headers.iter().find(|(n, _)| n == name).map(|(_, v)| v.as_str())
    }
}

/// One HTTP/1.1 request with `Connection: close`, read to the end (within [`LIMIT`]).
async fn request(addr: std::net::SocketAddr, method: &str, path: &str, extra: &[(&str, &str)]) -> Response {
    let mut s = timeout(LIMIT, TcpStream::connect(addr)).await.expect("connect in time").expect("connect");
    let mut req = format!("{method} {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\nContent-Length: 0\r\n");
    for (k, v) in extra {
        req.push_str(&format!("{k}: {v}\r\n"));
    }
    req.push_str("\r\n");
    s.write_all(req.as_bytes()).await.unwrap();
    let mut raw = Vec::new();
    timeout(LIMIT, s.read_to_end(&mut raw)).await.expect("response in time").unwrap();
    parse_response(&String::from_utf8_lossy(&raw))
}

fn parse_response(raw: &str) -> Response {
    let (head, body) = raw.split_once("\r\n\r\n").unwrap_or((raw, ""));
    let mut lines = head.lines();
    let status = lines.next().and_then(|l| l.split_whitespace().nth(1)).and_then(|c| c.parse().ok()).unwrap_or(0);
    let headers = lines.filter_map(|l| l.split_once(':')).map(|(k, v)| (k.trim().to_ascii_lowercase(), v.trim().to_string())).collect();
    Response { status, headers, body: body.to_string() }
}

/// Spawns `swarmctl ARGS`, which serves the live view, and waits for the address it announces
/// on stderr (stderr is read to its end meanwhile).
fn spawn_serving(args: &[&str]) -> (Child, std::net::SocketAddr) {
    let mut child = swarmctl().args(args).stderr(Stdio::piped()).spawn().unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let addr = loop {
        let line = rx.recv_timeout(LIMIT).expect("the view's address on stderr in time");
        if let Some(rest) = line.split("http://").nth(1) {
            break rest.split('/').next().unwrap().parse().unwrap();
        }
    };
    (child, addr)
}

/// The first state frame served at `addr` whose stage is `stage` (any stage: `None`).
fn frame_served(addr: std::net::SocketAddr, stage: Option<&str>) -> serde_json::Value {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
    rt.block_on(async {
        let mut ev = Events::open(addr).await;
        loop {
            let f = ev.next().await.expect("frames until the one looked for");
            if stage.is_none_or(|s| f["stage"] == s) {
                return f;
            }
        }
    })
}

/// Sends `child` the signal `name` (`TERM`, as `systemctl stop` does; `INT`, as Ctrl-C does).
fn signal(child: &Child, name: &str) {
    let ok = Command::new("kill").args([&format!("-{name}"), &child.id().to_string()]).status().expect("kill runs").success();
    assert!(ok, "kill -{name} {}", child.id());
}

/// `child`'s exit code (`None`: killed by a signal), once it exits within [`LIMIT`].
fn exit_code(child: &mut Child) -> Option<i32> {
    let deadline = std::time::Instant::now() + LIMIT;
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            return status.code();
        }
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            panic!("swarmctl did not exit within {LIMIT:?} of the signal");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// An open event stream: yields the JSON of each `event: state`.
struct Events {
    stream: TcpStream,
    buf: String,
}

impl Events {
    async fn open(addr: std::net::SocketAddr) -> Events {
        let mut stream = timeout(LIMIT, TcpStream::connect(addr)).await.unwrap().unwrap();
        let req = format!("GET /api/events HTTP/1.1\r\nHost: {addr}\r\nAccept: text/event-stream\r\n\r\n");
        stream.write_all(req.as_bytes()).await.unwrap();
        Events { stream, buf: String::new() }
    }

    /// The next state frame, or `None` when the stream ended.
    async fn next(&mut self) -> Option<serde_json::Value> {
        loop {
            if let Some(i) = self.buf.find("\ndata: ") {
                if let Some(end) = self.buf[i + 7..].find('\n') {
                    let data = self.buf[i + 7..i + 7 + end].to_string();
                    self.buf.drain(..i + 7 + end);
                    return Some(serde_json::from_str(&data).expect("a frame is JSON"));
                }
            }
            let mut chunk = [0u8; 65536];
            let n = timeout(LIMIT, self.stream.read(&mut chunk)).await.expect("an event in time").unwrap();
            if n == 0 {
                return None;
            }
            self.buf.push_str(&String::from_utf8_lossy(&chunk[..n]));
            // The stream's end: chunked encoding's last chunk.
            if self.buf.ends_with("\r\n0\r\n\r\n") && !self.buf.contains("\ndata: ") {
                return None;
            }
        }
    }
}

fn map() -> MapInfo {
    MapInfo {
        mission: "test".into(),
        policy: "heuristic".into(),
        source: "sim".into(),
        size_m: [300.0, 300.0],
        fence_m: [[0.0, 0.0], [300.0, 300.0]],
        comm_range: 0.25,
        comm_range_m: 75.0,
        episode_steps: 100,
    }
}

fn vehicle(sysid: u8, kind: Kind, x: f64) -> VehicleView {
    VehicleView {
        sysid,
        network: 0,
        kind,
        role: format!("{kind:?} {sysid}"),
        phase: "relaying".into(),
        mode: Some("GUIDED"),
        armed: true,
        pos_m: Some([x * 300.0, 150.0]),
        alt_m: Some(20.0),
        age_s: Some(0.1),
        in_graph: true,
        lost: false,
        overridden: false,
        failsafe: false,
        fallback: false,
        map: Some(bridging::Point::new(x, 0.5)),
    }
}

fn three_vehicles() -> Snapshot {
    let mut s = Snapshot::empty();
    s.stage = "episode".into();
    s.vehicles = vec![vehicle(1, Kind::Agent, 0.3), vehicle(101, Kind::Target, 0.1), vehicle(102, Kind::Target, 0.5)];
    s
}

async fn serve(control: bool) -> (Publisher, server::ViewServer) {
    let (p, rx) = Publisher::new(5.0);
    let s = server::start("127.0.0.1:0", map(), rx, control).await.expect("binds a free port");
    (p, s)
}

mod http {
    use super::*;

    #[tokio::test]
    async fn the_page_and_its_assets_come_from_the_binary_and_may_load_nothing_from_elsewhere() {
        let (_p, s) = serve(false).await;
        let page = request(s.addr, "GET", "/", &[]).await;
        assert_eq!(page.status, 200);
        assert!(page.header("content-type").unwrap().starts_with("text/html"));
        let csp = page.header("content-security-policy").expect("a CSP");
        assert!(csp.contains("default-src 'none'") && csp.contains("connect-src 'self'"), "{csp}");
        assert!(page.body.contains("<canvas id=\"map\"") && page.body.contains("src=\"/view.js\""));
        let js = request(s.addr, "GET", "/view.js", &[]).await;
        assert_eq!(js.status, 200);
        assert!(js.header("content-type").unwrap().starts_with("text/javascript"));
        assert!(js.body.contains("window.swarmView"));
        let css = request(s.addr, "GET", "/view.css", &[]).await;
        assert_eq!(css.status, 200);
        for (name, body) in [("index.html", &page.body), ("view.js", &js.body), ("view.css", &css.body)] {
            assert!(!body.contains("http://") && !body.contains("https://") && !body.contains("//cdn"), "{name} names another origin");
        }
    }

    #[tokio::test]
    async fn the_state_is_served_as_json_with_the_graph_and_the_path() {
        let (mut p, s) = serve(false).await;
        p.record_decision(1, Some(true), []);
        p.publish(tokio::time::Instant::now(), three_vehicles());
        // The renderer runs in its own task: wait for the frame of tick 1.
        let v = timeout(LIMIT, async {
            loop {
                let r = request(s.addr, "GET", "/api/state", &[]).await;
                assert_eq!(r.status, 200);
                assert_eq!(r.header("content-type"), Some("application/json"));
                let v: serde_json::Value = serde_json::from_str(&r.body).unwrap();
                if v["tick"] == 1 {
                    return v;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
        .await
        .expect("the frame of tick 1 in time");
        assert_eq!(v["vehicles"].as_array().unwrap().len(), 3);
        assert_eq!(v["linked"], true);
        assert_eq!(v["coverage"], "1");
        assert_eq!(v["paths"], serde_json::json!([[1, 0, 2]]));
        assert_eq!(v["map"]["mission"], "test");
    }

    #[tokio::test]
    async fn the_event_stream_sends_the_current_state_then_every_new_one() {
        let (mut p, s) = serve(false).await;
        p.record_decision(1, Some(false), []);
        p.publish(tokio::time::Instant::now(), three_vehicles());
        let mut ev = Events::open(s.addr).await;
        // The first frame is the current one (maybe the empty one, rendered before tick 1).
        let mut f = ev.next().await.expect("a first frame");
        while f["tick"] != 1 {
            f = ev.next().await.expect("the frame of tick 1");
        }
        p.record_decision(2, Some(true), []);
        p.publish(tokio::time::Instant::now(), three_vehicles());
        let f = ev.next().await.expect("the frame of tick 2");
        assert_eq!(f["tick"], 2);
        assert_eq!(f["covered"], 1);
        assert_eq!(f["coverage"], "01");
    }

    #[tokio::test]
    async fn the_event_stream_ends_when_the_source_is_gone() {
        let (mut p, s) = serve(false).await;
        let mut ev = Events::open(s.addr).await;
        assert!(ev.next().await.is_some());
        p.publish_end(tokio::time::Instant::now(), "episode complete");
        drop(p);
        let mut last = None;
        while let Some(f) = ev.next().await {
            last = Some(f);
        }
        let last = last.expect("the final frame before the end");
        assert_eq!(last["stage"], "done");
        assert_eq!(last["end_reason"], "episode complete");
    }

    #[tokio::test]
    async fn without_serve_control_there_is_no_end_action() {
        let (_p, s) = serve(false).await;
        let info: serde_json::Value = serde_json::from_str(&request(s.addr, "GET", "/api/info", &[]).await.body).unwrap();
        assert_eq!(info["control"], false);
        let r = request(s.addr, "POST", "/api/end", &[(server::CONFIRM_HEADER, server::CONFIRM_VALUE)]).await;
        assert_eq!(r.status, 404);
    }

    #[tokio::test]
    async fn the_end_action_needs_the_confirmation_header_and_this_sites_own_page() {
        let (_p, s) = serve(true).await;
        let info: serde_json::Value = serde_json::from_str(&request(s.addr, "GET", "/api/info", &[]).await.body).unwrap();
        assert_eq!(info["control"], true);
        assert_eq!(request(s.addr, "POST", "/api/end", &[]).await.status, 403);
        let foreign = request(s.addr, "POST", "/api/end", &[(server::CONFIRM_HEADER, server::CONFIRM_VALUE), ("Origin", "http://evil.example")]).await;
        assert_eq!(foreign.status, 403);
        assert!(timeout(Duration::from_millis(200), s.end_requested.notified()).await.is_err(), "a refused request ends nothing");
        let own = format!("http://{}", s.addr);
        let ok = request(s.addr, "POST", "/api/end", &[(server::CONFIRM_HEADER, server::CONFIRM_VALUE), ("Origin", own.as_str())]).await;
        assert_eq!(ok.status, 202);
        timeout(LIMIT, s.end_requested.notified()).await.expect("the end request reaches the run");
        assert_eq!(request(s.addr, "GET", "/api/end", &[]).await.status, 405, "GET never ends a mission");
    }
}

mod demo {
    use super::*;

    /// `view-demo` without `--seconds` streams until told: SIGTERM or Ctrl-C ends it, exit 0.
    #[test]
    fn view_demo_given_sigterm_or_ctrl_c_exits_0() {
        for sig in ["TERM", "INT"] {
            let (mut child, addr) = spawn_serving(&["view-demo", "--vehicles", "20", "--serve", "127.0.0.1:0"]);
            frame_served(addr, None);
            signal(&child, sig);
            assert_eq!(exit_code(&mut child), Some(0), "view-demo, SIG{sig}");
        }
    }
}

mod cli {
    use super::*;

    #[test]
    fn an_address_in_use_is_refused_with_exit_5_naming_it_before_anything_starts() {
        let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let addr = taken.local_addr().unwrap().to_string();
        for args in [vec!["view-demo", "--seconds", "1", "--serve", &addr], vec!["sim", "--quiet", "--run-dir", "/nonexistent/never-created", "--serve", &addr]] {
            let out = swarmctl().args(&args).current_dir(repo()).output().unwrap();
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(5), "{args:?}: {err}");
            assert!(err.contains(&addr) && err.contains("in use"), "{args:?}: {err}");
        }
        assert!(!Path::new("/nonexistent/never-created").exists());
    }

    #[test]
    fn serve_control_alone_is_refused() {
        let out = swarmctl().args(["sim", "--serve-control"]).output().unwrap();
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stderr).contains("--serve"));
    }
}

mod replay {
    use super::*;
    use mavlink::dialects::ardupilotmega::*;
    use swarm_mission::Mission;

    /// A run directory as `swarmctl sim` writes one: two decisions, telemetry of every vehicle.
    fn run_dir(name: &str) -> (PathBuf, Mission) {
        run_dir_with_agent_3(name, (3, 0))
    }

    /// The same, with agent 3 as system `id.0` of network `id.1` (its frames in that
    /// network's tlog).
    fn run_dir_with_agent_3(name: &str, id: (u8, u16)) -> (PathBuf, Mission) {
        let dir = scratch(name);
        let mission = Mission::load(repo().join("missions/paper-3-agents.yaml")).unwrap();
        let ids = [(1u8, 0u16, "agent 1"), (2, 0, "agent 2"), (id.0, id.1, "agent 3"), (101, 0, "target T1"), (102, 0, "target T2")];
        let vehicles: Vec<serde_json::Value> = ids
            .iter()
            .map(|(sysid, network, role)| serde_json::json!({"sysid": sysid, "network": network, "role": role, "history": [[0.0, "waiting"], [1.0, "relaying"], [9.0, "landed"]]}))
            .collect();
        let report = serde_json::json!({
            "mission": "paper-3-agents", "policy": "heuristic", "decisions": 2, "linked_decisions": 1,
            "coverage_pct": 50.0, "end_reason": "episode complete", "vehicles": vehicles,
            "time_scale": 10.0, "started_unix_us": 1_000_000_000u64,
            "map": swarmctl::view::replay::ReportMap::of_mission(&mission),
        });
        std::fs::write(dir.join("report.json"), serde_json::to_string_pretty(&report).unwrap()).unwrap();
        let agents = |x: f64| serde_json::json!([
            {"sysid": 1, "network": 0, "active": true, "phase": "relaying", "pos": [x, 0.42], "action": 4, "waypoint": null},
            {"sysid": 2, "network": 0, "active": true, "phase": "relaying", "pos": [x, 0.52], "action": 4, "waypoint": null, "fallback": true},
            {"sysid": id.0, "network": id.1, "active": true, "phase": "relaying", "pos": [x, 0.62], "action": 4, "waypoint": null}]);
        let lines = [
            serde_json::json!({"tick": 1, "t": 2.0, "linked": false, "targets": [[0.3, 0.5], [0.8, 0.5]], "agents": agents(0.1), "fallbacks": 0}),
            serde_json::json!({"tick": 2, "t": 4.0, "linked": true, "targets": [[0.3, 0.5], [0.7, 0.5]], "agents": agents(0.5), "fallbacks": 1}),
        ];
        std::fs::write(dir.join("decisions.jsonl"), lines.iter().map(|l| format!("{l}\n")).collect::<String>()).unwrap();
        // Telemetry every 0.1 mission seconds (10 ms of wall time at time_scale 10).
        let mut tlogs: std::collections::BTreeMap<u16, Vec<u8>> = std::collections::BTreeMap::new();
        for (k, (sysid, network, _)) in ids.into_iter().enumerate() {
            let tlog = tlogs.entry(network).or_default();
            let mut enc = swarmctl::mav::Encoder::new(sysid, 1, None);
            for step in 0..60u64 {
                let p = bridging::Point::new(0.1 + 0.005 * step as f64, 0.42 + 0.1 * k as f64);
                let g = mission.frame.map_to_geo(p, 0.0);
                let msg = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    lat: (g.lat * 1e7) as i32,
                    lon: (g.lon * 1e7) as i32,
                    relative_alt: 20_000,
                    time_boot_ms: step as u32 * 100,
                    ..Default::default()
                });
                tlog.extend_from_slice(&(1_000_000_000u64 + step * 10_000).to_be_bytes());
                tlog.extend_from_slice(&enc.encode(&msg));
            }
        }
        for (network, tlog) in tlogs {
            std::fs::write(swarmctl::tlog::path_for_network(&dir.join("traffic.tlog"), network), tlog).unwrap();
        }
        (dir, mission)
    }

    fn replay(args: &[&str]) -> std::process::Output {
        swarmctl().arg("replay").args(args).current_dir(repo()).output().unwrap()
    }

    #[test]
    fn a_replay_draws_the_trajectory_figure_again_from_the_record() {
        let (dir, _) = run_dir("svg");
        let out = replay(&[dir.to_str().unwrap(), "--svg"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let svg = std::fs::read_to_string(dir.join("trajectory.svg")).unwrap();
        assert!(svg.starts_with("<svg") && svg.contains("linked 1 of 2 decisions (50.0%)"), "{}", &svg[..svg.len().min(400)]);
    }

    /// Replays `dir` at speed 20 and returns the last frame of state it served.
    fn last_frame_served(dir: &Path) -> serde_json::Value {
        let (mut child, addr) = spawn_serving(&["replay", dir.to_str().unwrap(), "--serve", "127.0.0.1:0", "--speed", "20"]);
        let last = frame_served(addr, Some("done"));
        let _ = child.kill();
        let _ = child.wait();
        last
    }

    /// `replay --serve` runs until told: SIGTERM (`systemctl stop`) or Ctrl-C ends it with
    /// exit 0, whether it is still playing the run or serving its final state.
    #[test]
    fn a_replay_given_sigterm_or_ctrl_c_while_playing_or_after_exits_0() {
        let (dir, _) = run_dir("stop");
        let dir = dir.to_str().unwrap();
        // At 0.05 mission seconds per second, the record's 9 s play for three minutes.
        for (speed, stage, sig) in [("0.05", None, "TERM"), ("0.05", None, "INT"), ("20", Some("done"), "TERM")] {
            let (mut child, addr) = spawn_serving(&["replay", dir, "--serve", "127.0.0.1:0", "--speed", speed]);
            let f = frame_served(addr, stage);
            assert_ne!(stage.is_none(), f["stage"] == "done", "{f}");
            signal(&child, sig);
            assert_eq!(exit_code(&mut child), Some(0), "replay at speed {speed}, SIG{sig} at stage {}", f["stage"]);
        }
    }

    #[test]
    fn a_replay_serves_the_recorded_positions_decisions_and_end() {
        let (dir, mission) = run_dir("serve");
        let last = last_frame_served(&dir);
        assert_eq!(last["tick"], 2);
        assert_eq!(last["covered"], 1);
        assert_eq!(last["coverage"], "01");
        assert_eq!(last["map"]["source"], "replay");
        let vs = last["vehicles"].as_array().unwrap();
        assert_eq!(vs.len(), 5);
        assert_eq!(vs[1]["fallback"], true, "agent 2 used the fallback at the last decision");
        assert_eq!(vs[4]["phase"], "landed", "the state from the report's history at the end");
        // The last position of agent 1 in the tlog: x = 0.1 + 0.005 * 59 of a 300 m map.
        let x = vs[0]["pos_m"][0].as_f64().unwrap();
        let want = (0.1 + 0.005 * 59.0) * mission.frame.size_m[0];
        assert!((x - want).abs() < 0.5, "x {x} m, recorded {want} m");
    }

    /// Each agent's mode in its own autopilot's words: PX4's (OFFBOARD, AUTO.RTL, ...) for a
    /// PX4 vehicle, ArduCopter's for an ArduPilot one; the report's `autopilot` where the
    /// HEARTBEAT names neither.
    #[test]
    fn a_replay_names_each_agents_mode_as_its_autopilot_does() {
        let (dir, _) = run_dir("modes");
        let report_path = dir.join("report.json");
        let mut report: serde_json::Value = serde_json::from_slice(&std::fs::read(&report_path).unwrap()).unwrap();
        report["vehicles"][2]["autopilot"] = "px4".into();
        std::fs::write(&report_path, report.to_string()).unwrap();
        let tlog = swarmctl::tlog::path_for_network(&dir.join("traffic.tlog"), 0);
        let mut bytes = std::fs::read(&tlog).unwrap();
        let px4 = |main: u32, sub: u32| (main << 16) | (sub << 24);
        for (sysid, autopilot, custom_mode) in [
            (1u8, MavAutopilot::MAV_AUTOPILOT_PX4, px4(4, 5)),
            (2, MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA, 4),
            (3, MavAutopilot::MAV_AUTOPILOT_GENERIC, px4(6, 0)),
        ] {
            let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA { custom_mode, mavtype: MavType::MAV_TYPE_QUADROTOR, autopilot, ..Default::default() });
            bytes.extend_from_slice(&(1_000_000_000u64 + 500_000).to_be_bytes());
            bytes.extend_from_slice(&swarmctl::mav::Encoder::new(sysid, 1, None).encode(&hb));
        }
        std::fs::write(&tlog, bytes).unwrap();
        let last = last_frame_served(&dir);
        let modes: Vec<&str> = last["vehicles"].as_array().unwrap()[..3].iter().map(|v| v["mode"].as_str().unwrap_or("-")).collect();
        assert_eq!(modes, ["AUTO.RTL", "GUIDED", "OFFBOARD"]);
    }

    #[test]
    fn a_replay_tells_apart_two_networks_that_reuse_a_system_id() {
        // Agent 3 is system 1 of network 1, like agent 1 of network 0: its frames are in
        // traffic-net1.tlog, and it must keep its own position (0.1 * 2 north of agent 1).
        let (dir, mission) = run_dir_with_agent_3("two-nets", (1, 1));
        assert!(dir.join("traffic-net1.tlog").exists());
        let last = last_frame_served(&dir);
        let vs = last["vehicles"].as_array().unwrap();
        assert_eq!(vs.len(), 5);
        let y = |i: usize| vs[i]["pos_m"][1].as_f64().unwrap_or(f64::NAN);
        let h = mission.frame.size_m[1];
        assert!((y(0) - 0.42 * h).abs() < 0.5, "agent 1 at {} m", y(0));
        assert!((y(2) - 0.62 * h).abs() < 0.5, "agent 3 (network 1) at {} m", y(2));
    }

    #[test]
    fn a_bad_decision_line_is_an_error_naming_the_file_and_the_line() {
        let (dir, _) = run_dir("bad-line");
        let path = dir.join("decisions.jsonl");
        let mut text = std::fs::read_to_string(&path).unwrap();
        text.push_str("{\"tick\": 3, \"t\": 6.0, \"linked\": tru");
        std::fs::write(&path, text).unwrap();
        let out = replay(&[dir.to_str().unwrap(), "--svg"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains("decisions.jsonl:3: not a decision") && err.contains("cut off"), "{err}");
    }

    #[test]
    fn a_truncated_tlog_is_an_error_naming_the_byte_and_the_frame() {
        let (dir, _) = run_dir("truncated");
        let path = dir.join("traffic.tlog");
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 3]).unwrap();
        let out = replay(&[dir.to_str().unwrap(), "--svg"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains("traffic.tlog: byte ") && err.contains("(frame 300): truncated"), "{err}");
    }

    #[test]
    fn a_corrupt_tlog_frame_is_an_error_and_never_a_panic() {
        let (dir, _) = run_dir("corrupt");
        let path = dir.join("traffic.tlog");
        let mut bytes = std::fs::read(&path).unwrap();
        bytes[8 + 12] ^= 0xFF; // a payload byte of the first frame: its CRC fails
        let frames = swarmctl::tlog::read(&bytes, &path);
        let e = frames.unwrap_err();
        assert_eq!((e.offset, e.frame), (0, 1));
        assert!(e.message.contains("not a valid MAVLink frame"), "{e}");
        // Every cut of a good file inside a record is an error at that record, never a panic.
        let good = std::fs::read(&path).unwrap();
        for cut in 1..200 {
            if let Err(e) = swarmctl::tlog::read(&good[..cut], &path) {
                assert!(e.message.starts_with("truncated"), "cut at {cut}: {e}");
            }
        }
    }

    #[test]
    fn a_run_that_does_not_record_its_map_needs_the_mission() {
        let (dir, _) = run_dir("no-map");
        let path = dir.join("report.json");
        let mut report: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        report.as_object_mut().unwrap().remove("map");
        std::fs::write(&path, report.to_string()).unwrap();
        let out = replay(&[dir.to_str().unwrap(), "--svg"]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{err}");
        assert!(err.contains("report.json") && err.contains("--mission FILE"), "{err}");
        let out = replay(&[dir.to_str().unwrap(), "--svg", "--mission", "missions/paper-3-agents.yaml"]);
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    }

    #[test]
    fn replay_with_nothing_to_do_says_what_it_takes() {
        let (dir, _) = run_dir("nothing");
        let out = replay(&[dir.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stderr).contains("--serve ADDR"));
    }

    #[test]
    fn a_missing_run_directory_names_the_file_it_could_not_read() {
        let out = replay(&["/nonexistent/run", "--svg"]);
        assert_eq!(out.status.code(), Some(2));
        assert!(String::from_utf8_lossy(&out.stderr).contains("/nonexistent/run/report.json: cannot read it"));
    }
}

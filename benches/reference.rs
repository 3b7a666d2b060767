//! swarmctl against a Python reference controller, same telemetry, same bundle, same run:
//! `cargo bench --profile dev --bench reference` (`scripts/bench-reference` installs the
//! reference's venv and runs this with `SWARMCTL_BENCH_PYTHON` set).
//!
//! For N vehicles, a generator thread sends real MAVLink GLOBAL_POSITION_INT frames over
//! loopback UDP at the SITL's rate (43 per vehicle per second, vehicle `i` as system
//! `i % 254 + 1`, component `i / 254 + 1`, scattered over the map). The side under test
//! receives and parses them, keeps each vehicle's latest position, and every 250 ms: builds
//! the one-hop graph (comm range), runs the shipped DGN bundle (`policies/dgn`, per agent:
//! one encoder run per node, one agent run per agent), turns the actions into waypoints and
//! sends one SET_POSITION_TARGET_GLOBAL_INT per vehicle back over UDP. The tick latency runs
//! from the tick to the last frame sent; frames/s is the telemetry it parsed.
//!
//! * `swarmctl`: this crate's decoder, graph, `dgn_runtime::DgnPolicy` (tract), waypoints
//!   and encoder, on one tokio current-thread loop (decision inline, as the reference does),
//!   twice: per agent (the reference's work, model run for model run) and batched (one
//!   encoder and one agent run per tick, what `swarmctl fly` runs by default);
//! * `reference`: `benches/reference/controller_ref.py` (pymavlink + onnxruntime), the
//!   benchmark's reference only, spawned with the same N and fed by the same generator.

use bridging::rng::TaskRng;
use bridging::{Action, Policy, TaskConfig, World};
use mavlink::dialects::ardupilotmega::{MavMessage, GLOBAL_POSITION_INT_DATA};
use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};
use swarm_mission::{Geo, Geofence, MapFrame};
use swarmctl::flight::decision::waypoints;
use swarmctl::flight::latency::{self, LatencyMs};
use swarmctl::mav::{position_target, Decoder, Encoder};

const FRAMES_PER_VEHICLE_S: usize = 43;
const PERIOD: Duration = Duration::from_millis(250);
const ORIGIN: Geo = Geo { lat: -35.363261, lon: 149.165230, alt: 584.0 };
/// The map's size in metres: 300 m per unit, as `benches/controller.rs`.
const SIZE_M: f64 = 300.0;

fn run_secs() -> f64 {
    std::env::var("SWARMCTL_BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(6.0)
}

#[derive(Debug, Default, Clone)]
struct Figures {
    frames: u64,
    seconds: f64,
    ticks: Option<LatencyMs>,
}

fn frame() -> MapFrame {
    MapFrame::new(ORIGIN, [SIZE_M, SIZE_M])
}

/// Sends every vehicle's GLOBAL_POSITION_INT to `to` at the SITL's rate until `stop`.
fn generator(n: usize, to: std::net::SocketAddr, stop: Arc<AtomicBool>) -> std::thread::JoinHandle<u64> {
    std::thread::spawn(move || {
        let sock = UdpSocket::bind("127.0.0.1:0").expect("bind generator");
        let mut rng = TaskRng::new(n as u64);
        let fr = frame();
        let mut encs: Vec<Encoder> = (0..n).map(|i| Encoder::new((i % 254) as u8 + 1, (i / 254) as u8 + 1, None)).collect();
        let pos: Vec<Geo> = (0..n).map(|_| fr.map_to_geo(bridging::Point::new(0.2 + 0.6 * rng.unit(), 0.2 + 0.6 * rng.unit()), 20.0)).collect();
        let per_ms = (n * FRAMES_PER_VEHICLE_S) as f64 / 1000.0;
        let start = Instant::now();
        let mut sent = 0u64;
        while !stop.load(Ordering::Relaxed) {
            let due = (start.elapsed().as_secs_f64() * 1e3 * per_ms) as u64;
            while sent < due {
                let i = (sent % n as u64) as usize;
                let g = pos[i];
                let msg = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                    time_boot_ms: start.elapsed().as_millis() as u32,
                    lat: (g.lat * 1e7).round() as i32,
                    lon: (g.lon * 1e7).round() as i32,
                    alt: ((ORIGIN.alt + 20.0) * 1e3) as i32,
                    relative_alt: 20_000,
                    ..Default::default()
                });
                let _ = sock.send_to(&encs[i].encode(&msg), to);
                sent += 1;
            }
            std::thread::sleep(Duration::from_micros(500));
        }
        sent
    })
}

fn load_policy(task: &TaskConfig) -> dgn_runtime::DgnPolicy {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/dgn");
    dgn_runtime::DgnPolicy::load_for_task_with(&dir, task, true).expect("policies/dgn loads")
}

/// The swarmctl side: receive, parse, keep, and decide every period, for `secs`.
async fn swarmctl_side(n: usize, secs: f64, execution: dgn_runtime::Execution) -> Figures {
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await.expect("bind");
    let to = sock.local_addr().expect("addr");
    let task = TaskConfig::paper(n);
    let mut policy = load_policy(&task);
    policy.set_execution(execution);
    let fr = frame();
    let fence = Geofence { min: bridging::Point::new(0.0, 0.0), max: bridging::Point::new(1.0, 1.0), min_altitude_m: 5.0, max_altitude_m: 60.0 };
    let mut world = World {
        agents: vec![bridging::Point::new(0.5, 0.5); n],
        last_actions: vec![Action::HOLD; n],
        active: vec![true; n],
        targets: vec![bridging::Point::new(0.2, 0.3), bridging::Point::new(0.8, 0.6)],
        t: 0,
    };
    let mut latest: Vec<Option<(i32, i32)>> = vec![None; n];
    // Batched, the plans for the swarm's size are built on the first decision: once, before
    // the clock starts, as the reference's sessions are run on the golden vectors before it.
    let mut out = vec![Ok(Action::HOLD); n];
    policy.decide(&task, &world, &world.graph(task.comm_range), &mut out);
    policy.reset(0);
    let stop = Arc::new(AtomicBool::new(false));
    let gen = generator(n, to, stop.clone());
    let mut dec = Decoder::new(None);
    let mut enc = Encoder::new(255, 190, None);
    let mut inbound = Vec::new();
    let mut buf = vec![0u8; 2048];
    let mut ticker = tokio::time::interval(PERIOD);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let start = Instant::now();
    let mut frames = 0u64;
    let mut ticks = Vec::new();
    // Position targets go back where the telemetry came from (the generator, which drops them).
    let mut reply_to = None;
    let previous = vec![None; n];
    while start.elapsed().as_secs_f64() < secs {
        tokio::select! {
            r = sock.recv_from(&mut buf) => {
                let Ok((len, from)) = r else { continue };
                reply_to = Some(from);
                dec.push(&buf[..len], false, &mut inbound);
                for inb in inbound.drain(..) {
                    if let MavMessage::GLOBAL_POSITION_INT(p) = &inb.message {
                        let i = (inb.header.component_id as usize - 1) * 254 + inb.header.system_id as usize - 1;
                        if i < n {
                            latest[i] = Some((p.lat, p.lon));
                            frames += 1;
                        }
                    }
                }
            }
            _ = ticker.tick() => {
                let at = Instant::now();
                for (i, l) in latest.iter().enumerate() {
                    world.active[i] = l.is_some();
                    if let Some((lat, lon)) = l {
                        world.agents[i] = fr.geo_to_map(Geo { lat: *lat as f64 * 1e-7, lon: *lon as f64 * 1e-7, alt: ORIGIN.alt });
                    }
                }
                let graph = world.graph(task.comm_range);
                policy.decide(&task, &world, &graph, &mut out);
                let actions: Vec<Action> = out.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
                for (i, wp) in waypoints(&task, &fence, &world, &previous, &actions).iter().enumerate() {
                    if let Some(wp) = wp {
                        let g = fr.map_to_geo(*wp, 0.0);
                        let bytes = enc.encode(&position_target((i % 254) as u8 + 1, 0, g.lat, g.lon, 20.0));
                        if let Some(to) = reply_to {
                            let _ = sock.try_send_to(&bytes, to);
                        }
                    }
                }
                world.last_actions = actions;
                world.t += 1;
                if world.active.iter().any(|&a| a) {
                    ticks.push(at.elapsed());
                }
            }
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    let _ = gen.join();
    Figures { frames, seconds, ticks: latency::exact(&ticks) }
}

/// The reference side: the Python script on its own port, fed by the same generator.
fn reference_side(python: &str, n: usize, secs: f64) -> Result<Figures, String> {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benches/reference/controller_ref.py");
    let bundle = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/dgn");
    let mut child = std::process::Command::new(python)
        .arg(&script)
        .args(["--vehicles", &n.to_string(), "--seconds", &secs.to_string(), "--bundle"])
        .arg(&bundle)
        .stdout(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| format!("{python}: {e}"))?;
    // The script prints its port once it listens (after loading the bundle and its golden check).
    let mut stdout = std::io::BufReader::new(child.stdout.take().expect("piped"));
    let mut line = String::new();
    std::io::BufRead::read_line(&mut stdout, &mut line).map_err(|e| e.to_string())?;
    let port: u16 = line.trim().strip_prefix("port ").and_then(|p| p.parse().ok()).ok_or_else(|| format!("the reference said {line:?}"))?;
    let stop = Arc::new(AtomicBool::new(false));
    let gen = generator(n, ([127, 0, 0, 1], port).into(), stop.clone());
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stdout, &mut rest).map_err(|e| e.to_string())?;
    stop.store(true, Ordering::Relaxed);
    let _ = gen.join();
    let status = child.wait().map_err(|e| e.to_string())?;
    if !status.success() {
        return Err(format!("the reference exited with {status}"));
    }
    let v: serde_json::Value = serde_json::from_str(rest.trim()).map_err(|e| format!("{e}: {rest:?}"))?;
    let f = |k: &str| v[k].as_f64().unwrap_or(f64::NAN);
    let samples = v["ticks"].as_u64().unwrap_or(0);
    Ok(Figures {
        frames: v["frames"].as_u64().unwrap_or(0),
        seconds: f("seconds"),
        ticks: (samples > 0).then(|| LatencyMs { p50: f("tick_p50_ms"), p99: f("tick_p99_ms"), max: f("tick_max_ms"), samples }),
    })
}

fn main() {
    let secs = run_secs();
    let python = std::env::var("SWARMCTL_BENCH_PYTHON").ok();
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    println!("swarmctl vs the Python reference (pymavlink + onnxruntime), DGN bundle policies/dgn, {n} s per side, a decision every {} ms, {FRAMES_PER_VEHICLE_S} frames/vehicle/s offered", PERIOD.as_millis(), n = secs);
    println!("{:>8} {:<18} {:>6} | {:>9} {:>9} {:>9} {:>9} | {:>9} {:>9}", "vehicles", "side", "ticks", "frames/s", "tick p50", "p99", "max ms", "fps ratio", "p99 ratio");
    for n in [100usize, 1000] {
        let theirs = python.as_deref().map(|p| reference_side(p, n, secs));
        let per_agent = rt.block_on(swarmctl_side(n, secs, dgn_runtime::Execution::PerAgent));
        let batched = rt.block_on(swarmctl_side(n, secs, dgn_runtime::Execution::Batched));
        let fps = |f: &Figures| f.frames as f64 / f.seconds;
        let p99 = |f: &Figures| f.ticks.as_ref().map_or(f64::NAN, |t| t.p99);
        let row = |name: &str, f: &Figures, ratio: String| {
            let (count, t) = match &f.ticks {
                Some(t) => (t.samples, format!("{:>9.2} {:>9.2} {:>9.2}", t.p50, t.p99, t.max)),
                None => (0, format!("{:>9} {:>9} {:>9}", "-", "-", "-")),
            };
            println!("{n:>8} {name:<18} {count:>6} | {:>9.0} {t} | {ratio}", fps(f));
        };
        let reference = match theirs {
            None => {
                println!("{n:>8} reference skipped: SWARMCTL_BENCH_PYTHON is not set (scripts/bench-reference sets it)");
                None
            }
            Some(Err(e)) => {
                println!("{n:>8} reference failed: {e}");
                None
            }
            Some(Ok(f)) => {
                row("reference", &f, String::new());
                Some(f)
            }
        };
        for (name, ours) in [("swarmctl per agent", &per_agent), ("swarmctl batched", &batched)] {
            let ratio = reference.as_ref().map_or(String::new(), |r| format!("{:>9.2} {:>9.2}", fps(ours) / fps(r), p99(r) / p99(ours)));
            row(name, ours, ratio);
        }
    }
    println!("fps ratio: swarmctl's frames handled per second over the reference's; p99 ratio: the reference's tick p99 over swarmctl's (above 1: swarmctl is faster)");
}

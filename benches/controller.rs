//! Tick latency and event-loop lag while decisions run: `cargo bench --bench controller`
//! (`--profile dev` for the dev profile).
//!
//! The controller's event loop reduced to what competes with a decision: telemetry frames
//! arriving for every vehicle (GLOBAL_POSITION_INT, 17 frames per vehicle per second: what a
//! vehicle sends with the streams the controller asks for), each stamped at its arrival and
//! handled by the loop (the lag is the time between the two), and a decision every period: the
//! policy on the world of N agents, then the waypoints and the SET_POSITION_TARGET_GLOBAL_INT
//! frame of every agent (the tick latency runs from asking to the last frame encoded). On the
//! same runtime as `swarmctl fly` (tokio, one thread; the policy on its blocking pool), in
//! one run:
//!
//! * `worker`: the policy on `flight::worker::Worker` (tokio's blocking pool), as the
//!   controller does it; a tick whose policy is still computing the previous one is missed;
//! * `inline`: the policy called on the event loop itself, as the controller did before
//!   (the heuristic only, to show what the worker spares the loop).
//!
//! Policies: `heuristic` (the paper's two targets; its exact assignment is O(n^3) past 8
//! agents, so it stops at 1000), `heuristic-tree` (the K-target relay heuristic), and the
//! shipped learned bundle `policies/dgn` (or `DGN_BUNDLE`), batched (one encoder and one agent
//! run per tick, what `fly` runs) and per agent (batch-1 runs, as separate vehicles), loaded
//! past its 3-agent size check on purpose: these are the runtime's figures, not the policy's
//! quality. Agents uniform over the map, two targets; the heuristics on the task of
//! `missions/swarm-1000.yaml` (range 0.05, step 0.005: a neighbourhood about as large at every
//! size), the learned bundle on the paper's (range 0.25, the task it was trained on: at 1000
//! agents every agent has about 200 neighbours to rank). `CONTROLLER_BENCH_SIZES=3,30` picks
//! sizes.

use bridging::rng::TaskRng;
use bridging::{Action, Point, Policy, TaskConfig, World};
use dgn_runtime::{DgnPolicy, Execution};
use std::path::{Path, PathBuf};
use mavlink::dialects::ardupilotmega::{MavMessage, GLOBAL_POSITION_INT_DATA};
use mavlink::MavHeader;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;
use swarm_mission::{Geo, Geofence, MapFrame};
use swarmctl::flight::decision::waypoints;
use swarmctl::flight::latency::{self, Histogram, LatencyMs};
use swarmctl::flight::worker::{Job, Worker};
use swarmctl::mav::{position_target, Encoder, Inbound};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// Telemetry frames per vehicle per second: what a vehicle sends with the streams the
/// controller asks for (`flight::supervisor::STREAMS_READ`, HEARTBEAT and HOME_POSITION).
const FRAMES_PER_VEHICLE_S: usize = 17;
/// How long each configuration runs.
const RUN: Duration = Duration::from_secs(4);
const PERIOD: Duration = Duration::from_millis(250);

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Worker,
    Inline,
}

#[derive(Clone, Copy, PartialEq)]
enum Side {
    Heuristic,
    Tree,
    DgnBatched,
    DgnPerAgent,
}

impl Side {
    fn name(self) -> &'static str {
        match self {
            Side::Heuristic => "heuristic",
            Side::Tree => "heuristic-tree",
            Side::DgnBatched => "dgn batched",
            Side::DgnPerAgent => "dgn per agent",
        }
    }

    fn policy(self, task: &TaskConfig) -> Box<dyn Policy> {
        let dgn = |execution| {
            let dir = std::env::var_os("DGN_BUNDLE").map(PathBuf::from).unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("policies/dgn"));
            let mut p = DgnPolicy::load_for_task_with(&dir, task, true).expect("the learned bundle");
            p.set_execution(execution);
            Box::new(p) as Box<dyn Policy>
        };
        match self {
            Side::Heuristic => swarmctl::policies::builtin("heuristic").expect("built-in"),
            Side::Tree => swarmctl::policies::builtin("heuristic-tree").expect("built-in"),
            Side::DgnBatched => dgn(Execution::Batched),
            Side::DgnPerAgent => dgn(Execution::PerAgent),
        }
    }
}

struct Figures {
    ticks: Option<LatencyMs>,
    lag: Option<LatencyMs>,
    missed: usize,
    frames: u64,
}

fn world_of(n: usize) -> World {
    let mut rng = TaskRng::new(n as u64);
    World {
        agents: (0..n).map(|_| Point::new(rng.unit(), rng.unit())).collect(),
        last_actions: vec![Action::HOLD; n],
        active: vec![true; n],
        targets: vec![Point::new(0.2, 0.3), Point::new(0.8, 0.6)],
        t: 1,
    }
}

/// Waypoints and position-target frames for `actions`, as the hub does after a decision.
fn send_plan(task: &TaskConfig, fence: &Geofence, frame: &MapFrame, world: &World, actions: &[Action], enc: &mut Encoder) -> usize {
    let previous = vec![None; world.agents.len()];
    let mut bytes = 0;
    for (i, wp) in waypoints(task, fence, world, &previous, actions).iter().enumerate() {
        if let Some(wp) = wp {
            let g = frame.map_to_geo(*wp, 0.0);
            bytes += enc.encode(&position_target((i % 254) as u8 + 1, 0, g.lat, g.lon, 20.0)).len();
        }
    }
    bytes
}

/// The task of `n` agents and two targets: `missions/swarm-1000.yaml`'s map for the
/// heuristics; the paper's for the learned bundle, the task it was trained on (a bundle
/// refuses another range or step).
fn task_of(n: usize, world: &World, side: Side) -> TaskConfig {
    let paper = TaskConfig { agent_starts: world.agents.clone(), ..TaskConfig::paper(n) };
    match side {
        Side::DgnBatched | Side::DgnPerAgent => paper,
        Side::Heuristic | Side::Tree => TaskConfig { comm_range: 0.05, step: 0.005, target_min_sep: 0.08, target_max_sep: 0.3, ..paper },
    }
}

async fn run(n: usize, mode: Mode, side: Side) -> Figures {
    let world = Arc::new(world_of(n));
    let task = Arc::new(task_of(n, &world, side));
    let frame = MapFrame::new(Geo { lat: -35.363261, lon: 149.165230, alt: 584.0 }, [4000.0, 4000.0]);
    let fence = Geofence { min: Point::new(0.0, 0.0), max: Point::new(1.0, 1.0), min_altitude_m: 5.0, max_altitude_m: 60.0 };
    // A learned policy builds its plans for the batch size on its first decision: that, and
    // the policies' loading, happen before any frame is sent (not timed, no lag).
    let warmed = |mut p: Box<dyn Policy>| {
        let graph = world.graph(task.comm_range);
        let mut out = vec![Ok(Action::HOLD); n];
        p.decide(&task, &world, &graph, &mut out);
        p
    };
    let mut primary = Worker::new(warmed(side.policy(&task)), task.clone());
    let mut inline = warmed(side.policy(&task));
    let (tx, mut rx) = mpsc::channel::<(Instant, Inbound)>(8192usize.max(64 * n));
    let stop = Arc::new(AtomicBool::new(false));
    // The links: a thread that delivers every vehicle's telemetry, stamped as a link does.
    let producer = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            let mut enc = Encoder::new(1, 1, None);
            let msg = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA { lat: -353632610, lon: 1491652300, ..Default::default() });
            let raw = enc.encode(&msg);
            let per_ms = (n * FRAMES_PER_VEHICLE_S) as f64 / 1000.0;
            let start = std::time::Instant::now();
            let mut sent = 0u64;
            while !stop.load(Ordering::Relaxed) {
                let due = (start.elapsed().as_secs_f64() * 1e3 * per_ms) as u64;
                while sent < due {
                    let sysid = (sent % n as u64) as u32 % 254 + 1;
                    let inb = Inbound { header: MavHeader { system_id: sysid, component_id: 1, sequence: 0 }, message: msg.clone(), raw: raw.clone() };
                    if tx.blocking_send((Instant::now(), inb)).is_err() {
                        return;
                    }
                    sent += 1;
                }
                std::thread::sleep(Duration::from_micros(500));
            }
        })
    };
    let mut enc = Encoder::new(255, 190, None);
    let mut lag = Histogram::default();
    let mut ticks = Vec::new();
    let mut missed = 0;
    let mut asked: Option<std::time::Instant> = None;
    let mut positions = vec![(0i32, 0i32); 255];
    let mut ticker = tokio::time::interval(PERIOD);
    // An inline decision longer than the period skips the ticks it covered (no burst after).
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    let end = Instant::now() + RUN;
    let mut tick = 0;
    loop {
        tokio::select! {
            ev = rx.recv() => {
                let Some((at, inb)) = ev else { break };
                lag.record(Instant::now().saturating_duration_since(at));
                if let MavMessage::GLOBAL_POSITION_INT(p) = &inb.message {
                    positions[inb.header.system_id as usize % 255] = (p.lat, p.lon);
                }
            }
            answer = primary.finished(), if primary.is_running() => {
                if let (Some(a), Some(at)) = (answer, asked.take()) {
                    let actions: Vec<Action> = a.decisions.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
                    std::hint::black_box(send_plan(&task, &fence, &frame, &world, &actions, &mut enc));
                    ticks.push(at.elapsed());
                }
            }
            _ = ticker.tick() => {
                if Instant::now() >= end {
                    break;
                }
                tick += 1;
                match mode {
                    Mode::Worker => {
                        if primary.start(Job { tick, world: world.clone(), graph: None, measured: None }) {
                            asked = Some(std::time::Instant::now());
                        } else {
                            missed += 1;
                        }
                    }
                    Mode::Inline => {
                        let at = std::time::Instant::now();
                        let graph = world.graph(task.comm_range);
                        let mut out = vec![Ok(Action::HOLD); n];
                        inline.decide(&task, &world, &graph, &mut out);
                        let actions: Vec<Action> = out.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
                        std::hint::black_box(send_plan(&task, &fence, &frame, &world, &actions, &mut enc));
                        ticks.push(at.elapsed());
                    }
                }
            }
        }
    }
    stop.store(true, Ordering::Relaxed);
    drop(rx);
    let _ = producer.join();
    // A decision still computing is waited for, so the next configuration starts clean.
    if primary.is_running() {
        let _ = primary.finished().await;
    }
    std::hint::black_box(&positions);
    Figures { ticks: latency::exact(&ticks), lag: lag.summary(), missed, frames: lag.len() }
}

fn fmt(l: &Option<LatencyMs>) -> String {
    match l {
        Some(l) => format!("{:.3} | {:.3} | {:.3}", l.p50, l.p99, l.max),
        None => "- | - | -".to_string(),
    }
}

fn main() {
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    let sizes: Vec<usize> = std::env::var("CONTROLLER_BENCH_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![3, 30, 300, 1000, 3000]);
    println!("controller tick latency and event-loop lag, a decision every {} ms, {} s per row, {FRAMES_PER_VEHICLE_S} frames per vehicle per second", PERIOD.as_millis(), RUN.as_secs());
    println!("| agents | policy | mode | ticks | missed | tick p50 | tick p99 | tick max | lag p50 | lag p99 | lag max | frames/s |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|");
    for &n in &sizes {
        let mut rows = vec![(Side::Tree, Mode::Worker), (Side::DgnBatched, Mode::Worker), (Side::DgnPerAgent, Mode::Worker)];
        if n <= 1000 {
            rows.insert(0, (Side::Heuristic, Mode::Inline));
            rows.insert(0, (Side::Heuristic, Mode::Worker));
        }
        for (side, mode) in rows {
            let f = rt.block_on(run(n, mode, side));
            let name = if mode == Mode::Worker { "worker" } else { "inline" };
            let count = f.ticks.map_or(0, |t| t.samples);
            println!("| {n} | {} | {name} | {count} | {} | {} | {} | {:.0} |", side.name(), f.missed, fmt(&f.ticks), fmt(&f.lag), f.frames as f64 / RUN.as_secs_f64());
        }
    }
}

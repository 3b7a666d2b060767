//! `swarmctl fly` and `swarmctl sim`: validate everything, open the links, fly, keep the
//! record.
//!
//! Order matters for safety: the mission and the policy are loaded and checked, and every
//! link opened, before the first byte goes to any vehicle; a failure there exits with the
//! documented code and sends nothing. `sim` differs from `fly` only in where the `sim`
//! vehicles come from: it binds the bundled SITL in-process on loopback, points every
//! simulated vehicle of a MAVLink network at that network's `udpin` socket of the controller
//! (one per network, each its own system id space; the peer table routes commands by system
//! id) and scales the controller's clock by the SITL's speedup. The run directory receives
//! the `.tlog`s (one per network), the decisions, the JSON report and a trajectory SVG.
//! What is `sim`-only (the SITL) lives in [`crate::sim`].

use crate::exit::Failure;
use crate::flight::{self, FlightConfig, FlightReport, Timing};
use crate::link::{self, LinkStats, LinkTx};
use crate::mav::{self, SigningKey};
use crate::{plot, policies, tlog::Tlog};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use swarm_mission::{Link, Mission, PolicyRef};


/// Options common to `fly` and `sim`, already validated by the CLI.
#[derive(Debug, Clone)]
pub struct RunOptions {
    pub mission: PathBuf,
    pub policy: Option<String>,
    pub fallback: Option<String>,
    pub max_duration: Option<Duration>,
    pub allow_missing: bool,
    pub run_dir: Option<PathBuf>,
    pub quiet: bool,
    pub json: bool,
    pub signing_key: Option<PathBuf>,
    pub preflight_timeout: Option<Duration>,
    /// Ground stations to relay the vehicles' traffic to and from (`--forward`).
    pub forwards: Vec<Link>,
    /// The live view in a browser (`--serve`, `--serve-control`).
    pub serve: Option<crate::view::ServeOptions>,
    /// How the policy and the fallback load (`--allow-untrained-size`, `--per-agent-runs`).
    pub load: policies::LoadOptions,
}

/// Parses a `--forward` address as MAVProxy's `--out` does: `udp:HOST:PORT` (or
/// `udpout:`) sends to a ground station there, `udpin:HOST:PORT` waits for one to speak
/// first, `tcp:`/`tcpin:` as for vehicles.
pub fn parse_forward(s: &str) -> Result<Link, String> {
    let spec = match s.strip_prefix("udp:") {
        Some(rest) => format!("udpout:{rest}"),
        None => s.to_string(),
    };
    match Link::parse(&spec) {
        Ok(Link::Sim) | Ok(Link::Serial { .. }) => Err(format!("--forward {s}: expected udp:HOST:PORT, udpin:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT")),
        Ok(l) => Ok(l),
        Err(e) => Err(format!("--forward {s}: {e}")),
    }
}

/// `sim`-only options.
#[derive(Debug, Clone)]
pub struct SimOptions {
    pub speedup: f64,
    pub faults: Option<PathBuf>,
    pub seed: Option<u64>,
    /// One virtual clock for the SITL and the controller ([`crate::sim::Clock::Lockstep`]).
    pub lockstep: bool,
}

/// The Unix time a lockstep flight's clock starts at (2000-01-01T00:00:00Z), in
/// microseconds: its tlog stamps and `started_unix_us` are virtual, the same on every run.
pub const LOCKSTEP_EPOCH_US: u64 = 946_684_800_000_000;

/// One flight and its record, as the run directory's `report.json` holds it.
pub struct Flown {
    pub report: FlightReport,
    /// `report.json`: the report, the ground truth, the task model's figure (in `sim`).
    pub json: serde_json::Value,
    pub truth: Option<crate::sim::TruthCoverage>,
    pub run_dir: PathBuf,
    pub eval_coverage_pct: Option<f64>,
}

pub(crate) fn policy_spec(r: &PolicyRef) -> String {
    match r {
        PolicyRef::Builtin(n) => n.clone(),
        PolicyRef::Bundle(p) => p.display().to_string(),
    }
}

/// Runs `fly` (no `sim`) or `sim`, and prints its summary (or its JSON).
pub fn fly_command(opts: RunOptions, sim: Option<SimOptions>) -> Result<(), Failure> {
    let (json, quiet) = (opts.json, opts.quiet);
    let flown = fly_recorded(opts, sim)?;
    if json {
        println!("{}", flown.json);
    } else if !quiet {
        print_summary(&flown.report, &flown.run_dir, flown.eval_coverage_pct);
        if let Some(t) = &flown.truth {
            println!("ground truth: coverage {:.1}% ({} of {} samples, one per period with every agent relaying, linked at the vehicles' true positions)", t.coverage_pct, t.linked, t.samples);
        }
    }
    Failure::of_flight(&flown.report, "swarmctl")
}

/// Validates, flies and records one flight (`fly` without `sim`), printing nothing but its
/// live status; what went wrong before anything flew is the error.
pub fn fly_recorded(opts: RunOptions, sim: Option<SimOptions>) -> Result<Flown, Failure> {
    // 1. Validate: mission, seed, policy, fallback, faults, key. Nothing is sent yet.
    let mut mission = match Mission::load(&opts.mission) {
        Ok(m) => m,
        Err(e) => {
            return Err(Failure::Invalid(e.to_string()));
        }
    };
    if let Some(s) = sim.as_ref().and_then(|s| s.seed) {
        mission.target_seed = s;
    }
    let policy_name = opts.policy.clone().unwrap_or_else(|| policy_spec(&mission.policy));
    let policy = match policies::load(&policy_name, &mission.task, &opts.load) {
        Ok(p) => p,
        Err(e) => {
            return Err(Failure::Policy(format!("swarmctl: {e}")));
        }
    };
    let fallback_name = opts.fallback.clone().or_else(|| mission.fallback.as_ref().map(policy_spec));
    let fallback = match fallback_name.as_deref().map(|f| policies::load(f, &mission.task, &opts.load)) {
        None => None,
        Some(Ok(p)) => Some(p),
        Some(Err(e)) => {
            return Err(Failure::Policy(format!("swarmctl: fallback: {e}")));
        }
    };
    // With more than two targets only the K-target policies decide; a two-target one would
    // fault for every agent at every decision, so it is refused before anything flies.
    let mut policy = policy;
    let mut fallback = fallback;
    let k_refusals = [("", Some(&mut policy)), ("fallback ", fallback.as_mut())];
    for (what, p) in k_refusals {
        if let Some(why) = p.and_then(|p| policies::refuses_k_targets(p.as_mut(), &mission.task, mission.target_seed)) {
            return Err(Failure::Invalid(format!(
                "swarmctl: {}: {what}{why}; with {} targets use heuristic-tree, random or hold",
                opts.mission.display(),
                mission.targets.len()
            )));
        }
    }
    let key = match &opts.signing_key {
        None => None,
        Some(p) => match mav::load_signing_key(p) {
            Ok(k) => Some(k),
            Err(e) => {
                return Err(Failure::Invalid(format!("swarmctl: {e}")));
            }
        },
    };
    let faults = crate::sim::load_faults(sim.as_ref().and_then(|s| s.faults.as_deref()))?;
    if sim.as_ref().is_some_and(|s| s.lockstep) {
        let real = mission.agents.iter().map(|a| (a.id, &a.link)).chain(mission.targets.iter().map(|t| (t.id, &t.link))).find(|(_, l)| !l.is_sim());
        if let Some((id, l)) = real {
            let why = format!("swarmctl sim --lockstep: {id} has `link: {l}`; lockstep steps the bundled SITL's clock, and a real autopilot cannot be stepped (fly it in real time, without --lockstep, or give it `link: sim`)");
            return Err(Failure::Invalid(why));
        }
        if !opts.forwards.is_empty() {
            return Err(Failure::Invalid("swarmctl sim --lockstep: --forward relays to a ground station that runs on the wall clock, not on the flight's virtual clock (watch a lockstep flight with --serve, which paces it to --speedup)".into()));
        }
    }
    if sim.is_none() {
        if let Some(a) = mission.agents.iter().find(|a| a.link.is_sim()) {
            let why = format!(
                "swarmctl fly: {} has `link: sim`; fly talks to real links only (use `swarmctl sim` to fly simulated vehicles)",
                a.id
            );
            return Err(Failure::Invalid(why));
        }
    }
    // One thread for the hub and every link: a frame is received, parsed and handled on the
    // thread that owns the vehicles, with no wake-up of another thread in between (the
    // decision computes on the blocking pool, the journal writes on its own thread). At 1000
    // vehicles the controller needs about a tenth of one core (BENCHMARKS.md).
    // In lockstep the runtime's clock is tokio's paused one: it moves only when every task
    // is idle, and the SITL's driver is one of those tasks (crate::sim).
    let lockstep = sim.as_ref().is_some_and(|s| s.lockstep);
    let runtime = match tokio::runtime::Builder::new_current_thread().enable_all().start_paused(lockstep).build() {
        Ok(r) => r,
        Err(e) => {
            return Err(Failure::Runtime(format!("swarmctl: cannot start the runtime: {e}")));
        }
    };
    let result = runtime.block_on(run_async(opts, sim, mission, (policy_name, policy), fallback, key, faults));
    // A policy still computing (one that blocks) must not hold the exit: its task is left.
    runtime.shutdown_timeout(Duration::from_secs(2));
    result
}

#[allow(clippy::too_many_arguments)]
async fn run_async(
    opts: RunOptions,
    sim: Option<SimOptions>,
    mission: Mission,
    (policy_name, policy): (String, Box<dyn bridging::Policy>),
    fallback: Option<Box<dyn bridging::Policy>>,
    key: Option<SigningKey>,
    faults: crate::sim::Faults,
) -> Result<Flown, Failure> {
    let signing = key.clone();
    // 1b. The live view first: an address in use fails here, before anything is started.
    let mut view = None;
    if let Some(serve) = &opts.serve {
        let map = crate::view::MapInfo::of_mission(&mission, &policy_name, if sim.is_some() { "sim" } else { "fly" });
        view = Some(crate::view::start(serve, map).await.map_err(|e| Failure::Link(format!("swarmctl: {e}")))?);
    }
    let (publisher, view_server) = match view {
        Some((p, s)) => (Some(p), Some(s)),
        None => (None, None),
    };
    let all_links: Vec<(Link, u16)> = mission
        .agents
        .iter()
        .map(|a| (a.link.clone(), a.id.network))
        .chain(mission.targets.iter().map(|t| (t.link.clone(), t.id.network)))
        .collect();
    let mut served: HashMap<String, usize> = HashMap::new();
    for (l, net) in &all_links {
        *served.entry(link::link_key(l, *net)).or_insert(0) += 1;
    }
    // The inbound queue: a few frames per vehicle (they arrive in bursts of a whole network).
    let (events_tx, events_rx) = tokio::sync::mpsc::channel(8192usize.max(64 * all_links.len()));
    let mut links: Vec<LinkTx> = Vec::new();
    let mut by_name: HashMap<String, usize> = HashMap::new();

    // 2. In `sim`, one loopback socket per network of simulated vehicles, then the SITL.
    let mut sitl_handle = None;
    let lockstep = sim.as_ref().is_some_and(|s| s.lockstep);
    // In lockstep the controller's clock is the simulation's own: no scaling.
    let time_scale = match &sim {
        Some(s) if !s.lockstep => s.speedup,
        _ => 1.0,
    };
    if let Some(s) = &sim {
        let largest = served.iter().filter(|(k, _)| k.starts_with("sim:")).map(|(_, n)| *n).max().unwrap_or(0);
        let clock = match s.lockstep {
            false => crate::sim::Clock::RealTime { speedup: s.speedup },
            // Watched in a browser, a lockstep flight is held to --speedup.
            true => crate::sim::Clock::Lockstep { pace: opts.serve.as_ref().map(|_| s.speedup) },
        };
        let (nets, running) = crate::sim::start(&mission, clock, faults, 0, signing.clone(), events_tx.clone(), link::outbound_queue_for(largest)).await?;
        for (net, tx) in nets {
            by_name.insert(format!("sim:{net}"), links.len());
            links.push(tx);
        }
        sitl_handle = Some(running);
    }

    // 3. Every real link, once each.
    let resolved = match link::open_links(&all_links, &served, &mut links, &mut by_name, signing.clone(), &events_tx).await {
        Ok(r) => r,
        Err(e) => {
            if let Some(h) = sitl_handle {
                h.stop();
            }
            return Err(Failure::Link(format!("swarmctl: {e}")));
        }
    };
    // 3b. Ground stations beside it (`--forward`), after the vehicles' links.
    let mut forwards = Vec::new();
    for (k, l) in opts.forwards.iter().enumerate() {
        let id = links.len() + k;
        let queue = link::outbound_queue_for(all_links.len());
        match link::open(id, l, None, events_tx.clone(), Arc::new(LinkStats::default()), queue).await {
            Ok(tx) => forwards.push(tx),
            Err(e) => {
                let why = format!("swarmctl: --forward: {e}");
                if let Some(h) = sitl_handle {
                    h.stop();
                }
                return Err(Failure::Link(why));
            }
        }
    }
    drop(events_tx);
    let n = mission.agents.len();

    // 4. The run directory.
    let run_dir = opts.run_dir.clone().unwrap_or_else(|| default_run_dir(&mission.name));
    if let Err(e) = std::fs::create_dir_all(&run_dir) {
        return Err(Failure::Runtime(format!("swarmctl: cannot create the run directory {}: {e}", run_dir.display())));
    }
    let stamps = if lockstep { crate::tlog::StampClock::starting_at(LOCKSTEP_EPOCH_US) } else { crate::tlog::StampClock::wall() };
    let tlog = match Tlog::create(&run_dir.join("traffic.tlog")) {
        Ok(t) => t.with_clock(stamps),
        Err(e) => {
            return Err(Failure::Runtime(format!("swarmctl: cannot create {}: {e}", run_dir.join("traffic.tlog").display())));
        }
    };
    let decisions: Option<Box<dyn std::io::Write + Send>> = std::fs::File::create(run_dir.join("decisions.jsonl"))
        .ok()
        .map(|f| Box::new(std::io::BufWriter::new(f)) as Box<dyn std::io::Write + Send>);

    let (bar, status) = crate::progress::status_sink(opts.quiet, opts.json);
    let mut timing = Timing::default();
    if let Some(p) = opts.preflight_timeout {
        timing.preflight_timeout = p;
    }
    timing.landing_timeout = timing.landing_timeout.max(flight::landing_time_for(&mission));
    timing.inline_policy = sim.as_ref().is_some_and(|s| s.lockstep);
    let cfg = FlightConfig {
        mission: mission.clone(),
        agent_links: resolved[..n].to_vec(),
        target_links: resolved[n..].to_vec(),
        links,
        forwards,
        policy,
        fallback,
        time_scale,
        max_duration: opts.max_duration,
        allow_missing: opts.allow_missing,
        timing,
        signing,
        tlog,
        decisions,
        status: Some(status),
        observer: publisher.map(|p| Box::new(p) as Box<dyn flight::Observer>),
    };
    // The live view's End mission action (`--serve-control`) takes the path of Ctrl-C.
    let end_requested = view_server.as_ref().map(|s| s.end_requested.clone());
    let view_end = async move {
        match end_requested {
            Some(n) => n.notified().await,
            None => std::future::pending().await,
        }
    };
    let stop = crate::shutdown::signal();
    let shutdown = async {
        tokio::select! {
            _ = stop => {}
            _ = view_end => {}
        }
    };
    let started_unix_us = stamps.now_us();
    let report = flight::fly(cfg, events_rx, shutdown).await;
    bar.finish_and_clear();
    if let Some(s) = view_server {
        s.stop(Duration::from_secs(2)).await;
    }
    let (truth, lockstep_stats) = match sitl_handle {
        Some(h) => h.stop_scoring(&mission).await,
        None => (None, None),
    };

    // 5. The record.
    let mut json = serde_json::to_value(&report).unwrap_or_default();
    if let Some(t) = &truth {
        json["truth"] = serde_json::to_value(t).unwrap_or_default();
    }
    if let Some(l) = &lockstep_stats {
        json["lockstep"] = serde_json::to_value(l).unwrap_or_default();
    }
    let mut eval_coverage_pct = None;
    if sim.is_some() {
        let eval_cov = eval_same_scenario(&mission, &policy_name, &opts.load);
        eval_coverage_pct = Some(eval_cov);
        json["eval_coverage_pct_same_seed"] = eval_cov.into();
        json["target_seed"] = mission.target_seed.into();
    }
    json["run_dir"] = run_dir.display().to_string().into();
    // What `swarmctl replay` needs besides the logs: the run's clock and its map.
    json["time_scale"] = time_scale.into();
    json["started_unix_us"] = started_unix_us.into();
    json["map"] = serde_json::to_value(crate::view::replay::ReportMap::of_mission(&mission)).unwrap_or_default();
    let _ = std::fs::write(run_dir.join("report.json"), serde_json::to_string_pretty(&json).unwrap_or_default());
    let _ = std::fs::write(run_dir.join("trajectory.svg"), trajectory_svg(&report, &mission));
    Ok(Flown { report, json, truth, run_dir, eval_coverage_pct })
}






/// `runs/MISSION-YYYYMMDD-HHMMSSZ` (UTC): sorts by time and reads as a date.
pub fn default_run_dir(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    Path::new("runs").join(format!("{name}-{}", utc_stamp(secs)))
}

/// Unix seconds as `YYYYMMDD-HHMMSSZ` (the civil-from-days algorithm of H. Hinnant).
fn utc_stamp(secs: u64) -> String {
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + if m <= 2 { 1 } else { 0 };
    format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}Z", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// The pure-model coverage of the same policy on the same scenario (the sim-to-eval gap).
pub(crate) fn eval_same_scenario(mission: &Mission, policy: &str, load: &policies::LoadOptions) -> f64 {
    match policies::load(policy, &mission.task, load) {
        Ok(mut p) => crate::eval::run_episode(p.as_mut(), &mission.task, mission.target_seed, false).coverage_pct,
        Err(_) => f64::NAN,
    }
}

/// The run's trajectory figure: one position per decision, the caption's coverage exactly the
/// report's (`linked_decisions` of `decisions`), a scale bar from the mission's map size.
fn trajectory_svg(report: &FlightReport, mission: &Mission) -> String {
    let title = format!("Trajectories: {} ({})", report.mission, report.policy);
    plot::trajectory_figure_of(&title, &report.trajectory, report.linked_decisions, report.decisions, report.coverage_pct, &mission.task, mission.frame.size_m)
}


fn print_summary(r: &FlightReport, dir: &Path, eval_cov: Option<f64>) {
    println!("mission {} with {}: {} ({} decisions)", r.mission, r.policy, r.end_reason, r.decisions);
    print!("coverage {:.1}% ({} of {} decisions linked)", r.coverage_pct, r.linked_decisions, r.decisions);
    if let Some(e) = eval_cov {
        print!("; the task model on the same scenario: {e:.1}%");
    }
    println!();
    if r.targets > 2 {
        println!("{} targets: coverage counts decisions with all of them joined; target pairs connected {:.1}% on average", r.targets, r.target_pairs_connected_pct);
    }
    if r.waypoints_held_back > 0 {
        println!("waypoints held back to keep the bands' horizontal separation: {}", r.waypoints_held_back);
    }
    if r.fallbacks > 0 {
        println!("fallback decisions: {} {:?}", r.fallbacks, r.fallbacks_by_reason);
    }
    let ms = |l: &Option<flight::latency::LatencyMs>| match l {
        Some(l) => format!("p50 {:.2} ms, p99 {:.2} ms, max {:.2} ms", l.p50, l.p99, l.max),
        None => "-".to_string(),
    };
    println!("decision latency {} ({} missed the deadline); event-loop lag {}", ms(&r.decision_latency_ms), r.deadline_missed, ms(&r.event_loop_lag_ms));
    if let Some(b) = &r.event_loop_busy_ms {
        println!("event loop held by: frame batches {}; ticks {}; decisions taken {}; position targets sent {}", ms(&b.frames), ms(&b.ticks), ms(&b.decisions), ms(&b.sends));
    }
    if r.frames_dropped_from_log + r.decisions_dropped_from_log > 0 {
        println!("not logged (the disk fell behind): {} frames, {} decision lines", r.frames_dropped_from_log, r.decisions_dropped_from_log);
    }
    if r.rejected_signing > 0 {
        let reasons: Vec<String> = r.rejected_signing_by_reason.iter().filter(|(_, n)| **n > 0).map(|(why, n)| format!("{n} {why}")).collect();
        println!("frames refused by signing: {} ({})", r.rejected_signing, reasons.join(", "));
    }
    if let Some(why) = &r.failure {
        println!("FAILED: {why}");
    }
    println!("{:<8} {:<10} {:<14} {:>6} {:>7} {:>9}  events", "vehicle", "role", "final", "cmds", "retries", "relaying");
    for v in &r.vehicles {
        let events = if v.events.is_empty() { "-".to_string() } else { v.events.join("; ") };
        let relaying = if v.role.starts_with("agent") { format!("{}/{}", v.relaying_decisions, r.decisions) } else { "-".into() };
        println!(
            "{:<8} {:<10} {:<14} {:>6} {:>7} {:>9}  {}",
            flight::status::short_id(v.network, v.sysid), v.role, v.final_phase.name(), v.commands_sent, v.retries, relaying, events
        );
    }
    println!("run directory: {}", dir.display());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_directories_are_named_by_utc_date_and_time() {
        assert_eq!(utc_stamp(0), "19700101-000000Z");
        assert_eq!(utc_stamp(951_782_400), "20000229-000000Z");
        assert_eq!(utc_stamp(1_797_234_373), "20261214-074613Z");
    }

    #[test]
    fn forward_addresses_follow_mavproxy_out() {
        assert!(matches!(parse_forward("udp:127.0.0.1:14550"), Ok(Link::UdpOut { port: 14550, .. })));
        assert!(matches!(parse_forward("udpin:0.0.0.0:14551"), Ok(Link::UdpIn { port: 14551, .. })));
        let e = parse_forward("serial:/dev/ttyUSB0:57600").unwrap_err();
        assert!(e.contains("expected udp:HOST:PORT"), "{e}");
        assert!(parse_forward("udp:nowhere").is_err());
    }
}

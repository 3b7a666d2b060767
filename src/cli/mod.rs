//! Command-line interface: the flags ([`args`], clap), validated once here and dispatched to
//! the command that runs them ([`dispatch`]).
//!
//! Every command returns `Result<(), Failure>`; [`main`] maps it to the exit code of the
//! contract in `main.rs` ([`crate::exit`]). Nothing below `main` calls `process::exit`, so
//! every command's clean-up runs.

pub mod args;

pub use args::*;
use crate::exit::Failure;
use crate::policies;
use clap::Parser;
use std::path::{Path, PathBuf};
use swarm_mission::Mission;

fn run_options(mission: PathBuf, f: FlightArgs) -> Result<crate::run::RunOptions, String> {
    let secs = secs_arg;
    let policy = match f.policy.as_slice() {
        [] => None,
        [one] => Some(one.clone()),
        _ => return Err(format!("--policy given {} times: one flight flies one policy (several only with `sim --episodes N`)", f.policy.len())),
    };
    Ok(crate::run::RunOptions {
        mission,
        policy,
        fallback: f.fallback,
        max_duration: secs(f.max_duration, "max-duration")?,
        allow_missing: f.allow_missing,
        run_dir: f.run_dir,
        quiet: f.quiet,
        json: f.json,
        signing_key: f.signing_key,
        preflight_timeout: secs(f.preflight_timeout, "preflight-timeout")?,
        forwards: f.forwards.iter().map(|a| crate::run::parse_forward(a)).collect::<Result<_, _>>()?,
        serve: f.serve.map(|addr| crate::view::ServeOptions { addr, control: f.serve_control }),
        load: policies::LoadOptions { allow_untrained_size: f.allow_untrained_size, per_agent_runs: f.per_agent_runs },
    })
}

fn default_mission() -> PathBuf {
    let here = PathBuf::from(DEFAULT_MISSION);
    if here.exists() {
        return here;
    }
    Path::new(env!("CARGO_MANIFEST_DIR")).join(DEFAULT_MISSION)
}

pub fn main() -> u8 {
    crate::logging::init();
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            // Help and --version print on stdout and succeed; a usage error is invalid input.
            return crate::exit::report(if e.use_stderr() { Err(Failure::Invalid(String::new())) } else { Ok(()) });
        }
    };
    crate::exit::report(dispatch(cli))
}

/// Runs the command `cli` names; its failure is the exit code ([`crate::exit`]).
pub fn dispatch(cli: Cli) -> Result<(), Failure> {
    match cli.command {
        Command::Eval(args) => eval_cmd(args),
        Command::Replay(a) => {
            if let Some(x) = a.speed.filter(|x| !(x.is_finite() && *x > 0.0 && *x <= 10_000.0)) {
                return Err(Failure::Invalid(format!("swarmctl replay: --speed {x}: expected a number in (0, 10000]")));
            }
            if a.serve.is_none() && !a.svg {
                return Err(Failure::Invalid("swarmctl replay: nothing to do: give --serve ADDR (play it in the live view), --svg (draw its figure again), or both".into()));
            }
            crate::view::replay_command(crate::view::ReplayOptions { run_dir: a.run_dir, serve: a.serve, speed: a.speed, svg: a.svg, mission: a.mission })
        }
        Command::ViewDemo(a) => {
            if !(3..=100_000).contains(&a.vehicles) {
                return Err(Failure::Invalid(format!("swarmctl view-demo: --vehicles {}: expected 3..=100000", a.vehicles)));
            }
            if let Some(s) = a.seconds.filter(|s| !(s.is_finite() && *s > 0.0 && *s < 1e7)) {
                return Err(Failure::Invalid(format!("swarmctl view-demo: --seconds {s}: expected a positive number of seconds")));
            }
            crate::view::demo_command(a.vehicles, a.seed, &a.serve, a.seconds.map(std::time::Duration::from_secs_f64))
        }
        Command::Mission(MissionCommand::Check { files }) => mission_check(&files),
        Command::Agent(a) => agent_cmd(a),
        Command::Monitor(a) => match secs_arg(a.max_duration, "max-duration").and_then(|m| speedup_arg(a.speedup).map(|()| m)) {
            Ok(max_duration) => crate::agent::monitor::monitor_command(crate::agent::monitor::MonitorOptions { mission: a.mission, mesh: a.mesh, end_on_exit: a.end_on_exit, max_duration, speedup: a.speedup, mesh_signing_key: a.mesh_signing_key, json: a.json, quiet: a.quiet }).map(|_| ()),
            Err(e) => Err(Failure::Invalid(format!("swarmctl monitor: {e}"))),
        },
        Command::Beacon(a) => {
            let max_duration = match (secs_arg(a.max_duration, "max-duration"), speedup_arg(a.speedup)) {
                (Ok(m), Ok(())) => m,
                (Err(e), _) | (_, Err(e)) => {
                    return Err(Failure::Invalid(format!("swarmctl beacon: {e}")));
                }
            };
            crate::agent::beacon::beacon_command(crate::agent::beacon::BeaconOptions { mission: a.mission, sysid: a.sysid, from: a.from, mesh: a.mesh, max_duration, speedup: a.speedup, mesh_signing_key: a.mesh_signing_key }).map(|_| ())
        }
        Command::Fly(a) => match run_options(a.mission, a.flight) {
            Ok(o) => crate::run::fly_command(o, None),
            Err(e) => {
                Err(Failure::Invalid(format!("swarmctl fly: {e}")))
            }
        },
        Command::Sim(mut a) => {
            if let Err(e) = speedup_arg(a.speedup) {
                return Err(Failure::Invalid(format!("swarmctl sim: {e}")));
            }
            let mission = a.mission.take().unwrap_or_else(default_mission);
            if let Some(n) = a.episodes {
                return episodes_cmd(mission, n, a);
            }
            if a.onboard {
                // No --serve onboard (refused below), so nothing to pace a lockstep run to.
                let clock = if a.lockstep { crate::sim::Clock::Lockstep { pace: None } } else { crate::sim::Clock::RealTime { speedup: a.speedup } };
                return onboard_cmd(mission, clock, a.faults, a.seed, a.brief_targets, a.flight);
            }
            match run_options(mission, a.flight) {
                Ok(o) => crate::run::fly_command(o, Some(crate::run::SimOptions { speedup: a.speedup, faults: a.faults, seed: a.seed, lockstep: a.lockstep })),
                Err(e) => {
                    Err(Failure::Invalid(format!("swarmctl sim: {e}")))
                }
            }
        }
    }
}

/// `swarmctl sim --episodes N`: every policy over N scenarios, in lockstep (crate::episodes).
fn episodes_cmd(mission: PathBuf, n: usize, mut a: SimArgs) -> Result<(), Failure> {
    let fail = |e: String| {
        Err(Failure::Invalid(format!("swarmctl sim --episodes: {e}")))
    };
    if n == 0 || n > 100_000 {
        return fail(format!("{n}: expected a number of scenarios in 1..=100000"));
    }
    if a.onboard && (a.flight.fallback.is_some() || !a.flight.forwards.is_empty() || a.flight.signing_key.is_some() || a.flight.allow_missing) {
        return fail("--onboard: --fallback, --forward, --signing-key and --allow-missing are not supported onboard (the fallback is the agents' local one)".into());
    }
    let jobs = a.jobs.unwrap_or_else(|| std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1));
    if jobs == 0 || jobs > 256 {
        return fail(format!("--jobs {jobs}: expected 1..=256 flights at a time"));
    }
    if a.flight.serve.is_some() {
        return fail("--serve shows one flight: watch a scenario alone with `sim --lockstep --serve ADDR --seed S`".into());
    }
    let seed = match a.seed {
        Some(s) => s,
        None => match Mission::load(&mission) {
            Ok(m) => m.target_seed,
            Err(e) => {
                return Err(Failure::Invalid(e.to_string()));
            }
        },
    };
    let policies = std::mem::take(&mut a.flight.policy);
    let (json, quiet) = (a.flight.json, a.flight.quiet);
    let dir = a.flight.run_dir.take().unwrap_or_else(|| crate::episodes::default_dir(&mission));
    let flight = match run_options(mission, a.flight) {
        Ok(o) => o,
        Err(e) => return fail(e),
    };
    let opts = crate::episodes::EpisodesOptions {
        flight,
        sim: crate::run::SimOptions { speedup: a.speedup, faults: a.faults, seed: None, lockstep: true },
        policies,
        episodes: n,
        seed,
        jobs,
        dir,
        onboard: a.onboard,
        brief_targets: a.brief_targets,
    };
    let progress = |done: usize, total: usize| {
        if !quiet && !json && (done == total || done % 10 == 0) {
            eprintln!("swarmctl sim --episodes: {done} of {total} flights flown");
        }
    };
    let report = match crate::episodes::fly(&opts, progress) {
        Ok(r) => r,
        Err(e) => return Err(e),
    };
    if json {
        match serde_json::to_string(&report) {
            Ok(s) => println!("{s}"),
            Err(e) => return Err(Failure::Runtime(format!("swarmctl sim --episodes: cannot encode the report: {e}"))),
        }
    } else {
        print!("{}", crate::episodes::format_table(&report, &opts));
        if !quiet {
            println!("
run directories under {}", opts.dir.display());
        }
    }
    crate::episodes::outcome(&report)
}

/// A `--NAME SECS` flag: a positive number of seconds, below 1e7.
fn secs_arg(v: Option<f64>, what: &str) -> Result<Option<std::time::Duration>, String> {
    match v {
        None => Ok(None),
        Some(s) if s.is_finite() && s > 0.0 && s < 1e7 => Ok(Some(std::time::Duration::from_secs_f64(s))),
        Some(s) => Err(format!("--{what} {s}: expected a positive number of seconds")),
    }
}

/// `--speedup X`: simulated seconds per second, in (0, 1000].
fn speedup_arg(x: f64) -> Result<(), String> {
    if x.is_finite() && x > 0.0 && x <= 1000.0 {
        Ok(())
    } else {
        Err(format!("--speedup {x}: expected a number in (0, 1000]"))
    }
}

fn agent_cmd(a: AgentArgs) -> Result<(), Failure> {
    let (max_duration, preflight_timeout) = match (secs_arg(a.max_duration, "max-duration"), secs_arg(a.preflight_timeout, "preflight-timeout"), speedup_arg(a.speedup)) {
        (Ok(m), Ok(p), Ok(())) => (m, p),
        (Err(e), _, _) | (_, Err(e), _) | (_, _, Err(e)) => {
            return Err(Failure::Invalid(format!("swarmctl agent: {e}")));
        }
    };
    let opts = crate::agent::field::AgentOptions {
        mission: a.mission,
        sysid: a.sysid,
        fc: a.fc,
        mesh: a.mesh,
        policy: a.policy,
        max_duration,
        preflight_timeout,
        signing_key: a.signing_key,
        tlog: a.tlog,
        speedup: a.speedup,
        mesh_signing_key: a.mesh_signing_key,
        allow_untrained_size: a.allow_untrained_size,
    };
    let json = a.json;
    // The report first (whatever the outcome), then the exit code `fly`'s would be.
    crate::agent::field::agent_command(opts).and_then(|(flight, mesh)| {
        if json {
            println!("{}", serde_json::json!({ "flight": flight, "mesh": mesh }));
        } else {
            eprintln!(
                "swarmctl agent: {}: {} decisions ({} by DGN from the mesh, {} fallbacks), {} mesh bytes sent, {} late, {} neighbours dropped",
                flight.end_reason, flight.decisions, mesh.dgn_decisions, flight.fallbacks, mesh.bytes_sent, mesh.late, mesh.dropped_members
            );
        }
        Failure::of_flight(&flight, "swarmctl agent")
    })
}

#[cfg(feature = "sim")]
fn onboard_cmd(mission: PathBuf, clock: crate::sim::Clock, faults: Option<PathBuf>, seed: Option<u64>, brief_targets: bool, f: FlightArgs) -> Result<(), Failure> {
    if f.fallback.is_some() || f.serve.is_some() || !f.forwards.is_empty() || f.signing_key.is_some() || f.allow_missing || f.run_dir.is_some() {
        return Err(Failure::Invalid("swarmctl sim --onboard: --fallback, --serve, --forward, --signing-key, --allow-missing and --run-dir are not supported onboard (the fallback is the agents' local one)".into()));
    }
    let (max_duration, preflight_timeout) = match (secs_arg(f.max_duration, "max-duration"), secs_arg(f.preflight_timeout, "preflight-timeout")) {
        (Ok(m), Ok(p)) => (m, p),
        (Err(e), _) | (_, Err(e)) => {
            return Err(Failure::Invalid(format!("swarmctl sim --onboard: {e}")));
        }
    };
    let policy = match f.policy.as_slice() {
        [] => None,
        [one] => Some(one.clone()),
        _ => {
            return Err(Failure::Invalid(format!("swarmctl sim --onboard: --policy given {} times: one flight flies one policy", f.policy.len())));
        }
    };
    // Each onboard agent runs its own models, batch 1, whatever --per-agent-runs says.
    let opts = crate::agent::onboard_sim::OnboardOptions { mission, policy, clock, faults, seed, brief_targets, max_duration, preflight_timeout, allow_untrained_size: f.allow_untrained_size };
    let (json, quiet) = (f.json, f.quiet);
    crate::agent::onboard_sim::onboard_command(opts).and_then(|r| {
        if json {
            println!("{}", serde_json::to_string(&r).unwrap_or_default());
        }
        if !quiet {
            eprintln!("swarmctl sim --onboard: {}: coverage {:.1} % ({} of {} ground-truth samples with every agent relaying were linked)", r.mission, r.coverage_pct, r.linked, r.samples);
            for a in &r.agents {
                let p50 = percentile(&a.mesh.compute_ms, 0.5);
                eprintln!(
                    "  agent {}: {}; {} decisions, {} by DGN from the mesh, {} fallbacks; mesh {:.0} B/s sent, {} late, {} neighbours dropped, {} relayed; compute p50 {:.2} ms",
                    a.sysid, a.end_reason, a.flight_decisions, a.mesh.dgn_decisions, a.fallbacks, a.mesh_bytes_per_s, a.mesh.late, a.mesh.dropped_members, a.mesh.relayed, p50
                );
            }
            eprintln!("  mesh: {} datagrams sent, {} lost to mesh faults", r.mesh_datagrams, r.mesh_dropped);
        }
        // The run's exit code is its worst agent's, as `fly`'s would be.
        match Failure::worst(r.agents.iter().filter_map(|a| a.outcome.clone())) {
            None => Ok(()),
            Some(f) => Err(f.prefixed("swarmctl sim --onboard")),
        }
    })
}

#[cfg(not(feature = "sim"))]
fn onboard_cmd(_: PathBuf, _: crate::sim::Clock, _: Option<PathBuf>, _: Option<u64>, _: bool, _: FlightArgs) -> Result<(), Failure> {
    Err(Failure::Invalid("swarmctl sim --onboard: this swarmctl was built without the `sim` feature (the bundled SITL)".into()))
}

/// The `q`-quantile of `v` (nearest rank), 0 for none.
pub fn percentile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    s[((s.len() - 1) as f64 * q).round() as usize]
}

fn mission_check(files: &[PathBuf]) -> Result<(), Failure> {
    // Every file is checked and its errors printed; the exit is 2 if any failed.
    let mut all_valid = true;
    for f in files {
        // A fault file (top-level `faults:`) is checked as one, by the SITL's checker.
        if let Some(ok) = check_fault_file(f) {
            if !ok {
                all_valid = false;
            }
            continue;
        }
        match Mission::load(f) {
            Ok(m) if m.targets.len() == 2 && m.agent_groups.iter().all(|g| !g.generated) && m.bands.is_none() => println!(
                "{}: ok: mission ({} agents, targets {} and {}, policy {})",
                f.display(),
                m.agents.len(),
                m.targets[0].id,
                m.targets[1].id,
                m.policy
            ),
            Ok(m) => {
                let (first, last) = (&m.targets[0].id, &m.targets[m.targets.len() - 1].id);
                println!("{}: ok: mission ({} agents, {} targets {first} to {last}, policy {})", f.display(), m.agents.len(), m.targets.len(), m.policy);
                for line in m.summary() {
                    println!("  {line}");
                }
            }
            Err(e) => {
                eprintln!("{e}");
                all_valid = false;
            }
        }
    }
    if all_valid {
        Ok(())
    } else {
        Err(Failure::Invalid(String::new()))
    }
}

/// Checks `f` as a SITL fault file if it is one (a top-level `faults:` key): `Some(valid)`;
/// `None` for any other file (a mission).
fn check_fault_file(f: &Path) -> Option<bool> {
    let text = std::fs::read_to_string(f).ok()?;
    #[cfg(feature = "sim")]
    {
        use swarm_sitl::fault::FaultConfig;
        if !FaultConfig::is_fault_document(&text) {
            return None;
        }
        let checked = FaultConfig::load(f);
        match &checked {
            Ok(c) => println!("{}: ok: fault file ({})", f.display(), c.summary()),
            Err(e) => eprintln!("{e}"),
        }
        Some(checked.is_ok())
    }
    #[cfg(not(feature = "sim"))]
    {
        if !text.lines().any(|l| l.starts_with("faults:")) {
            return None;
        }
        eprintln!("{}:1:1: a fault file for the bundled SITL; this swarmctl is built without the `sim` feature that checks them", f.display());
        Some(false)
    }
}

/// `swarmctl eval`'s flags, as [`crate::compare::eval_command`] takes them.
fn eval_cmd(a: EvalArgs) -> Result<(), Failure> {
    let task = match a.mission {
        Some(path) => crate::compare::TaskSource::Mission(path),
        None => crate::compare::TaskSource::Paper { agents: a.agents, targets: a.targets },
    };
    crate::compare::eval_command(crate::compare::EvalOptions {
        policies: a.policies,
        fallback: a.fallback,
        episodes: a.episodes,
        seed: a.seed,
        task,
        mission_scenario: a.mission_scenario,
        json: a.json,
        plots: a.plots,
        load: policies::LoadOptions { allow_untrained_size: a.allow_untrained_size, per_agent_runs: a.per_agent_runs },
    })
}

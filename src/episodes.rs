//! `swarmctl sim --episodes N`: the protocol's scenarios flown by the hundred, in lockstep.
//!
//! Episode `i` flies the mission with its targets' seed `S + i`, the scenario that
//! `swarmctl eval --mission M --mission-scenario` scores for a mission of that seed, so the
//! flown figure and the task model's are of the same scenario. Every flight is a whole
//! `swarmctl sim --lockstep` ([`crate::run::fly_recorded`]): its own SITL, its own
//! current-thread runtime on the paused clock, its own run directory
//! (`DIR/POLICY/seed-S`). `jobs` flights run at a time, one thread each; lockstep makes
//! each flight's figures independent of how many run beside it.
//!
//! What is scored per episode: the controller's coverage (`flown`, the share of its
//! decisions at which the targets were joined), the SITL's ground truth (`truth`, the same
//! at the vehicles' true positions, counted only while every agent is relaying) and the
//! task model's coverage on the same scenario (`model`). The table prints each as mean ±
//! std with a 95 % interval of the mean, the gap `flown - model`, and the five worst
//! scenarios by gap, each with the command that flies it alone.
//!
//! With `onboard`, every flight is a whole `swarmctl sim --onboard --lockstep`
//! ([`crate::agent::onboard_sim`]): one agent per UAV deciding from its mesh, no ground
//! station. Nobody then scores the flight from telemetry, so `flown` is absent, the ground
//! truth is the flight's figure and the gap is `truth - model`.

use crate::eval::Stat;
use crate::exit::Failure;
use crate::run::{self, RunOptions, SimOptions};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;

/// What `sim --episodes` was asked for, already validated by the CLI.
#[derive(Debug, Clone)]
pub struct EpisodesOptions {
    /// The flight's options; `policy` and `run_dir` are set per episode.
    pub flight: RunOptions,
    /// The SITL's options; `seed` is set per episode, `lockstep` is always on.
    pub sim: SimOptions,
    /// Policies to fly, each over every scenario (none: the mission's).
    pub policies: Vec<String>,
    pub episodes: usize,
    /// The first scenario's targets' seed (scenario `i` is `seed + i`).
    pub seed: u64,
    /// Flights at a time.
    pub jobs: usize,
    /// Where the episodes' run directories go.
    pub dir: PathBuf,
    /// Every episode flown by onboard agents (`sim --onboard`) instead of the ground station.
    pub onboard: bool,
    /// Onboard, the agents start from the targets' start positions (`sim --brief-targets`).
    pub brief_targets: bool,
}

/// One flown scenario.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodeResult {
    /// The targets' seed of the scenario.
    pub seed: u64,
    /// The controller's coverage, percent (`null` when the flight did not fly).
    pub flown: Option<f64>,
    /// Coverage from the SITL's ground truth, percent.
    pub truth: Option<f64>,
    /// The task model's coverage of the same policy on the same scenario, percent.
    pub model: Option<f64>,
    /// `flown - model`, points (onboard: `truth - model`).
    pub gap: Option<f64>,
    pub decisions: usize,
    pub linked_decisions: usize,
    pub end_reason: String,
    /// Why the flight failed, when it did (a preflight refusal, a failed run).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub failure: Option<String>,
    /// Agents that ended on the ground after flying.
    pub landed: usize,
    /// Waypoints held back for band separation, summed over the episode.
    pub held_back: usize,
    /// Decisions taken by the fallback.
    pub fallbacks: usize,
    pub run_dir: String,
}

/// Mean, population std (as `eval` prints) and the half-width of a 95 % interval of the
/// mean (1.96 sample std / sqrt n), over the episodes that have the figure.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Summary {
    pub mean: f64,
    pub std: f64,
    pub ci95: f64,
    pub n: usize,
}

impl Summary {
    pub fn of(xs: &[f64]) -> Summary {
        let s = Stat::of(xs);
        let n = xs.len();
        let ci95 = if n > 1 {
            let sample_var = xs.iter().map(|x| (x - s.mean).powi(2)).sum::<f64>() / (n - 1) as f64;
            1.96 * sample_var.sqrt() / (n as f64).sqrt()
        } else {
            f64::NAN
        };
        Summary { mean: s.mean, std: s.std, ci95, n }
    }
}

/// One policy's episodes.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyResult {
    pub policy: String,
    pub flown: Summary,
    pub truth: Summary,
    pub model: Summary,
    pub gap: Summary,
    /// Episodes that did not fly to their end (see each episode's `failure`).
    pub failed: usize,
    pub episodes: Vec<EpisodeResult>,
}

/// The whole sweep, as `--json` prints it.
#[derive(Debug, Clone, Serialize)]
pub struct EpisodesReport {
    pub mission: String,
    pub seed: u64,
    pub episodes: usize,
    pub faults: Option<String>,
    /// Flown by onboard agents (no ground station: `flown` is absent, the gap is the truth's).
    pub onboard: bool,
    pub results: Vec<PolicyResult>,
}

/// Flies every (policy, scenario) pair, `jobs` at a time, and collects the figures.
/// `progress(done, total)` is called after each flight.
pub fn fly(opts: &EpisodesOptions, progress: impl Fn(usize, usize) + Sync) -> Result<EpisodesReport, Failure> {
    let policies: Vec<Option<String>> = if opts.policies.is_empty() { vec![None] } else { opts.policies.iter().cloned().map(Some).collect() };
    let work: Vec<(usize, usize)> = (0..policies.len()).flat_map(|p| (0..opts.episodes).map(move |e| (p, e))).collect();
    let results: Mutex<Vec<Option<Result<(String, EpisodeResult), Failure>>>> = Mutex::new((0..work.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let done = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    std::thread::scope(|scope| {
        for _ in 0..opts.jobs.clamp(1, work.len().max(1)) {
            scope.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::SeqCst);
                if k >= work.len() || stop.load(Ordering::SeqCst) {
                    return;
                }
                let (p, e) = work[k];
                let r = fly_one(opts, policies[p].as_deref(), opts.seed + e as u64);
                // A refusal before flying (a bad policy, a bad fault file) would refuse every
                // episode alike; an interruption (Ctrl-C) stops the sweep.
                if matches!(&r, Err(_)) || matches!(&r, Ok((_, ep)) if ep.end_reason == "interrupted") {
                    stop.store(true, Ordering::SeqCst);
                }
                results.lock().unwrap_or_else(|p| p.into_inner())[k] = Some(r);
                progress(done.fetch_add(1, Ordering::SeqCst) + 1, work.len());
            });
        }
    });
    let results = results.into_inner().unwrap_or_else(|p| p.into_inner());
    let mut per_policy: Vec<(String, Vec<EpisodeResult>)> = Vec::new();
    let mut interrupted = false;
    for (k, r) in results.into_iter().enumerate() {
        let (p, _) = work[k];
        match r {
            None => continue,
            Some(Err(e)) => return Err(e),
            Some(Ok((name, ep))) => {
                interrupted |= ep.end_reason == "interrupted";
                if per_policy.len() <= p {
                    per_policy.push((name, Vec::new()));
                }
                per_policy[p].1.push(ep);
            }
        }
    }
    if interrupted {
        return Err(Failure::Interrupted);
    }
    let mission = swarm_mission::Mission::load(&opts.flight.mission).map(|m| m.name).unwrap_or_default();
    let results = per_policy.into_iter().map(|(policy, episodes)| summarize(policy, episodes)).collect();
    Ok(EpisodesReport { mission, seed: opts.seed, episodes: opts.episodes, faults: opts.sim.faults.as_ref().map(|f| f.display().to_string()), onboard: opts.onboard, results })
}

fn summarize(policy: String, episodes: Vec<EpisodeResult>) -> PolicyResult {
    let col = |f: fn(&EpisodeResult) -> Option<f64>| Summary::of(&episodes.iter().filter_map(f).collect::<Vec<_>>());
    PolicyResult {
        policy,
        flown: col(|e| e.flown),
        truth: col(|e| e.truth),
        model: col(|e| e.model),
        gap: col(|e| e.gap),
        failed: episodes.iter().filter(|e| e.failure.is_some()).count(),
        episodes,
    }
}

/// Scenario `seed`'s run directory: `DIR/POLICY/seed-S`.
fn run_dir_of(opts: &EpisodesOptions, policy: Option<&str>, seed: u64) -> PathBuf {
    opts.dir.join(crate::plot::file_name_of(policy.unwrap_or("mission-policy"))).join(format!("seed-{seed}"))
}

/// Flies scenario `seed` with `policy` (the mission's when `None`), quietly, into its own run
/// directory. An error is a refusal before anything flew.
fn fly_one(opts: &EpisodesOptions, policy: Option<&str>, seed: u64) -> Result<(String, EpisodeResult), Failure> {
    if opts.onboard {
        return fly_one_onboard(opts, policy, seed);
    }
    let mut flight = opts.flight.clone();
    flight.policy = policy.map(str::to_string);
    flight.quiet = true;
    flight.json = false;
    let run_dir = run_dir_of(opts, policy, seed);
    flight.run_dir = Some(run_dir.clone());
    let mut sim = opts.sim.clone();
    sim.seed = Some(seed);
    sim.lockstep = true;
    let flown = run::fly_recorded(flight, Some(sim))?;
    let r = &flown.report;
    let flew = r.preflight_error.is_none() && r.decisions > 0;
    let failure = r.preflight_error.clone().map(|e| format!("preflight refused: {e}")).or_else(|| r.failure.clone()).or_else(|| (!flew).then(|| "no decision was taken".to_string()));
    let flown_pct = flew.then_some(r.coverage_pct);
    let model = flown.eval_coverage_pct.filter(|m| m.is_finite());
    let name = flown.json.get("policy").and_then(|v| v.as_str()).unwrap_or(policy.unwrap_or("")).to_string();
    let landed = r.vehicles.iter().filter(|v| v.role.starts_with("agent") && matches!(v.final_phase, crate::flight::Phase::Landed)).count();
    Ok((
        name,
        EpisodeResult {
            seed,
            flown: flown_pct,
            truth: flown.truth.filter(|t| t.samples > 0).map(|t| t.coverage_pct),
            model,
            gap: flown_pct.zip(model).map(|(f, m)| f - m),
            decisions: r.decisions,
            linked_decisions: r.linked_decisions,
            end_reason: r.end_reason.clone(),
            failure,
            landed,
            held_back: r.waypoints_held_back,
            fallbacks: r.fallbacks,
            run_dir: run_dir.display().to_string(),
        },
    ))
}

/// Flies scenario `seed` with onboard agents; the run directory holds the onboard report.
#[cfg(feature = "sim")]
fn fly_one_onboard(opts: &EpisodesOptions, policy: Option<&str>, seed: u64) -> Result<(String, EpisodeResult), Failure> {
    use crate::agent::onboard_sim;
    let run_dir = run_dir_of(opts, policy, seed);
    let r = onboard_sim::onboard_command(onboard_sim::OnboardOptions {
        mission: opts.flight.mission.clone(),
        policy: policy.map(str::to_string),
        clock: crate::sim::Clock::Lockstep { pace: None },
        faults: opts.sim.faults.clone(),
        seed: Some(seed),
        brief_targets: opts.brief_targets,
        max_duration: opts.flight.max_duration,
        preflight_timeout: opts.flight.preflight_timeout,
        allow_untrained_size: opts.flight.load.allow_untrained_size,
    })?;
    std::fs::create_dir_all(&run_dir)
        .and_then(|_| std::fs::write(run_dir.join("report.json"), serde_json::to_string_pretty(&r).unwrap_or_default()))
        .map_err(|e| Failure::Runtime(format!("swarmctl sim --episodes: {}: {e}", run_dir.display())))?;
    let mut mission = swarm_mission::Mission::load(&opts.flight.mission).map_err(|e| Failure::Invalid(e.to_string()))?;
    mission.target_seed = seed;
    let name = policy.map(str::to_string).unwrap_or_else(|| run::policy_spec(&mission.policy));
    let model = Some(run::eval_same_scenario(&mission, &name, &opts.flight.load)).filter(|m| m.is_finite());
    let failure = crate::exit::Failure::worst(r.agents.iter().filter_map(|a| a.outcome.clone())).map(|f| f.to_string());
    let truth = (r.samples > 0).then_some(r.coverage_pct);
    let mut reasons: Vec<&str> = r.agents.iter().map(|a| a.end_reason.as_str()).collect();
    reasons.dedup();
    Ok((
        format!("{name} (onboard)"),
        EpisodeResult {
            seed,
            flown: None,
            truth,
            model,
            gap: truth.zip(model).map(|(t, m)| t - m),
            decisions: r.samples,
            linked_decisions: r.linked,
            end_reason: reasons.join(", "),
            failure,
            landed: r.agents.iter().filter(|a| a.landed).count(),
            held_back: 0,
            fallbacks: r.agents.iter().map(|a| a.fallbacks).sum(),
            run_dir: run_dir.display().to_string(),
        },
    ))
}

#[cfg(not(feature = "sim"))]
fn fly_one_onboard(_: &EpisodesOptions, _: Option<&str>, _: u64) -> Result<(String, EpisodeResult), Failure> {
    Err(Failure::Invalid("swarmctl sim --onboard: this swarmctl was built without the `sim` feature (the bundled SITL)".into()))
}

/// The command that flies one scenario of the sweep alone.
pub fn command_for(opts: &EpisodesOptions, policy: &str, seed: u64) -> String {
    let onboard = match (opts.onboard, opts.brief_targets) {
        (false, _) => "",
        (true, false) => " --onboard",
        (true, true) => " --onboard --brief-targets",
    };
    let policy = policy.strip_suffix(" (onboard)").unwrap_or(policy);
    let mut c = format!("swarmctl sim{onboard} --lockstep --mission {} --policy {policy} --seed {seed}", opts.flight.mission.display());
    if let Some(f) = &opts.sim.faults {
        c.push_str(&format!(" --faults {}", f.display()));
    }
    c
}

/// The table `sim --episodes` prints: eval's shape, with the flight's columns.
pub fn format_table(report: &EpisodesReport, opts: &EpisodesOptions) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let faults = report.faults.as_ref().map(|f| format!(", faults {f}")).unwrap_or_default();
    let by = if report.onboard { " by onboard agents (no ground station: no flown figure; the gap is truth - model)" } else { "" };
    let _ = writeln!(s, "{} scenarios flown in lockstep{by}, mission {}, target seeds {}..={}{faults}\n", report.episodes, report.mission, report.seed, report.seed + report.episodes.saturating_sub(1) as u64);
    let _ = writeln!(s, "{:<26} {:>24} {:>24} {:>24} {:>16}", "policy", "flown % (±std) [95% CI]", "truth % (±std)", "task model % (±std)", "gap (points)");
    let cell = |x: &Summary| if x.n == 0 { format!("{:>24}", "-") } else { format!("{:>7.2} ± {:<5.2} [±{:.2}]", x.mean, x.std, x.ci95) };
    for r in &report.results {
        let _ = writeln!(s, "{:<26} {:>24} {:>24} {:>24} {:>+9.2} ± {:<4.2}", r.policy, cell(&r.flown), cell(&r.truth), cell(&r.model), r.gap.mean, r.gap.ci95);
        if r.failed > 0 {
            let _ = writeln!(s, "{:<26} {} of {} episodes did not fly to their end (see --json)", "", r.failed, r.episodes.len());
        }
    }
    for r in &report.results {
        let mut worst: Vec<&EpisodeResult> = r.episodes.iter().filter(|e| e.gap.is_some()).collect();
        worst.sort_by(|a, b| a.gap.partial_cmp(&b.gap).unwrap_or(std::cmp::Ordering::Equal).then(a.seed.cmp(&b.seed)));
        let _ = writeln!(s, "\n{}: the five worst scenarios by gap", r.policy);
        for e in worst.iter().take(5) {
            let _ = writeln!(
                s,
                "  seed {:<8} {} {:>6.2}  model {:>6.2}  gap {:>+7.2}   {}",
                e.seed,
                if report.onboard { "truth" } else { "flown" },
                e.flown.or(e.truth).unwrap_or(f64::NAN),
                e.model.unwrap_or(f64::NAN),
                e.gap.unwrap_or(f64::NAN),
                command_for(opts, &r.policy, e.seed)
            );
        }
    }
    s
}

/// Whether every episode flew to its end; otherwise the failure to exit with.
pub fn outcome(report: &EpisodesReport) -> Result<(), Failure> {
    let failed: usize = report.results.iter().map(|r| r.failed).sum();
    let total: usize = report.results.iter().map(|r| r.episodes.len()).sum();
    if failed == 0 {
        return Ok(());
    }
    Err(Failure::Runtime(format!("swarmctl sim --episodes: {failed} of {total} episodes did not fly to their end (their `failure` in --json, their run directories for the rest)")))
}

/// `runs/episodes-MISSION-YYYYMMDD-HHMMSSZ`.
pub fn default_dir(mission: &Path) -> PathBuf {
    let name = swarm_mission::Mission::load(mission).map(|m| m.name).unwrap_or_else(|_| "mission".into());
    run::default_run_dir(&format!("episodes-{name}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_interval_of_the_mean_uses_the_sample_std() {
        let s = Summary::of(&[1.0, 3.0]);
        assert_eq!(s.mean, 2.0);
        assert_eq!(s.std, 1.0);
        // sample std sqrt(2), n = 2: 1.96 * sqrt(2) / sqrt(2)
        assert!((s.ci95 - 1.96).abs() < 1e-12);
        assert!(Summary::of(&[5.0]).ci95.is_nan());
    }

    #[test]
    fn policy_folders_are_file_names() {
        assert_eq!(crate::plot::file_name_of("policies/dgn"), "policies_dgn");
        assert_eq!(crate::plot::file_name_of("heuristic-tree"), "heuristic-tree");
    }
}

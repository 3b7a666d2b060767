//! `swarmctl fly` and `swarmctl sim`: validate everything, open the links, fly, keep the
//! record.
//!
//! Order matters for safety: the mission and the policy are loaded and checked, and every
//! link opened, before the first byte goes to any vehicle; a failure there exits with the
//! documented code and sends nothing. `sim` differs from `fly` only in where the `sim`
//! vehicles come from: it binds the bundled SITL in-process on loopback, points every
//! simulated vehicle at one shared `udpin` socket of the controller (the peer table routes
//! commands by system id) and scales the controller's clock by the SITL's speedup. The run
//! directory receives the `.tlog`, the decisions, the JSON report and a trajectory SVG.

use crate::cli::{EXIT_INVALID, EXIT_OK, EXIT_POLICY, EXIT_RUNTIME};
use crate::flight::{self, FlightConfig, FlightReport, Timing};
use crate::link::{self, LinkStats, LinkTx};
use crate::mav::{self, SigningKey};
use crate::{plot, policies, tlog::Tlog};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Duration;
use swarm_mission::{Link, Mission, PolicyRef};

pub const EXIT_PREFLIGHT: u8 = 4;
pub const EXIT_LINK: u8 = 5;
pub const EXIT_INTERRUPTED: u8 = 130;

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
}

/// `sim`-only options.
#[derive(Debug, Clone)]
pub struct SimOptions {
    pub speedup: f64,
    pub faults: Option<PathBuf>,
    pub seed: Option<u64>,
}

fn policy_spec(r: &PolicyRef) -> String {
    match r {
        PolicyRef::Builtin(n) => n.clone(),
        PolicyRef::Bundle(p) => p.display().to_string(),
    }
}

/// Runs `fly` (no `sim`) or `sim`; returns the exit code.
pub fn run(opts: RunOptions, sim: Option<SimOptions>) -> u8 {
    // 1. Validate: mission, seed, policy, fallback, faults, key. Nothing is sent yet.
    let mut mission = match Mission::load(&opts.mission) {
        Ok(m) => m,
        Err(e) => {
            eprintln!("{e}");
            return EXIT_INVALID;
        }
    };
    if let Some(s) = sim.as_ref().and_then(|s| s.seed) {
        mission.target_seed = s;
    }
    let policy_name = opts.policy.clone().unwrap_or_else(|| policy_spec(&mission.policy));
    let policy = match policies::load(&policy_name, &mission.task) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("swarmctl: {e}");
            return EXIT_POLICY;
        }
    };
    let fallback_name = opts.fallback.clone().or_else(|| mission.fallback.as_ref().map(policy_spec));
    let fallback = match fallback_name.as_deref().map(|f| policies::load(f, &mission.task)) {
        None => None,
        Some(Ok(p)) => Some(p),
        Some(Err(e)) => {
            eprintln!("swarmctl: fallback: {e}");
            return EXIT_POLICY;
        }
    };
    let key = match &opts.signing_key {
        None => None,
        Some(p) => match SigningKey::load(p) {
            Ok(k) => Some(k),
            Err(e) => {
                eprintln!("swarmctl: {e}");
                return EXIT_INVALID;
            }
        },
    };
    let faults = match sim.as_ref().and_then(|s| s.faults.as_ref()) {
        None => swarm_sitl::fault::FaultConfig::default(),
        Some(p) => match std::fs::read_to_string(p).map_err(|e| e.to_string()).and_then(|t| swarm_sitl::fault::FaultConfig::from_yaml(&t).map_err(|e| e.to_string())) {
            Ok(f) => f,
            Err(e) => {
                eprintln!("{}: {e}", p.display());
                return EXIT_INVALID;
            }
        },
    };
    if sim.is_some() {
        let sim_networks: std::collections::BTreeSet<u16> = mission
            .agents
            .iter()
            .map(|a| (a.id, &a.link))
            .chain(mission.targets.iter().map(|t| (t.id, &t.link)))
            .filter(|(_, l)| l.is_sim())
            .map(|(id, _)| id.network)
            .collect();
        if sim_networks.len() > 1 {
            eprintln!(
                "swarmctl sim: the mission's simulated vehicles span MAVLink networks {sim_networks:?}; `sim` serves one network (up to 254 vehicles) per run. Run `swarm-sitl --mission` for larger swarms and fly them with one link per network."
            );
            return EXIT_INVALID;
        }
    }
    if sim.is_none() {
        if let Some(a) = mission.agents.iter().find(|a| a.link.is_sim()) {
            eprintln!(
                "swarmctl fly: {} has `link: sim`; fly talks to real links only (use `swarmctl sim` to fly simulated vehicles)",
                a.id
            );
            return EXIT_INVALID;
        }
    }
    let runtime = match tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("swarmctl: cannot start the runtime: {e}");
            return EXIT_RUNTIME;
        }
    };
    runtime.block_on(run_async(opts, sim, mission, (policy_name, policy), fallback, key, faults))
}

#[allow(clippy::too_many_arguments)]
async fn run_async(
    opts: RunOptions,
    sim: Option<SimOptions>,
    mission: Mission,
    (policy_name, policy): (String, Box<dyn bridging::Policy>),
    fallback: Option<Box<dyn bridging::Policy>>,
    key: Option<SigningKey>,
    faults: swarm_sitl::fault::FaultConfig,
) -> u8 {
    let signing = key.as_ref().map(|k| mav::signing_data(k, 0));
    let (events_tx, events_rx) = tokio::sync::mpsc::channel(8192);
    let mut links: Vec<LinkTx> = Vec::new();
    let mut stats: Vec<Arc<LinkStats>> = Vec::new();
    let mut by_name: HashMap<String, usize> = HashMap::new();

    // 2. In `sim`, the shared loopback socket every simulated vehicle sends to, then the SITL.
    let mut sitl_handle = None;
    let time_scale = sim.as_ref().map(|s| s.speedup).unwrap_or(1.0);
    if let Some(s) = &sim {
        let sock = match tokio::net::UdpSocket::bind("127.0.0.1:0").await {
            Ok(s) => s,
            Err(e) => {
                eprintln!("swarmctl sim: cannot bind a loopback UDP port: {e}");
                return EXIT_LINK;
            }
        };
        let local = match sock.local_addr() {
            Ok(a) => a,
            Err(e) => {
                eprintln!("swarmctl sim: {e}");
                return EXIT_LINK;
            }
        };
        let mut cfg = swarm_sitl::mission::config_from_mission(&mission, mission.target_seed);
        cfg.speedup = s.speedup;
        cfg.faults = faults;
        // As a field operator would: if the controller vanishes, the copters return home.
        cfg.params.push(("FS_GCS_ENABLE".into(), 1.0));
        cfg.endpoints = swarm_sitl::config::Endpoints {
            bind: std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST),
            tcp_base: None,
            udp_base: Some(0),
            out: vec![local],
        };
        let sitl = match swarm_sitl::sitl::Sitl::bind(cfg) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("swarmctl sim: cannot start the SITL: {e}");
                return EXIT_LINK;
            }
        };
        let st = Arc::new(LinkStats::default());
        links.push(link::attach_udp(0, format!("udpin:{local}"), sock, signing.clone(), events_tx.clone(), st.clone()));
        stats.push(st);
        by_name.insert("sim".into(), 0);
        sitl_handle = Some(sitl.spawn());
    }

    // 3. Every real link, once each.
    let mut resolved: Vec<usize> = Vec::new();
    let all_links: Vec<Link> = mission.agents.iter().map(|a| a.link.clone()).chain(mission.targets.iter().map(|t| t.link.clone())).collect();
    for l in &all_links {
        let key = if l.is_sim() { "sim".to_string() } else { l.to_string() };
        if let Some(&i) = by_name.get(&key) {
            resolved.push(i);
            continue;
        }
        let id = links.len();
        let st = Arc::new(LinkStats::default());
        match link::open(id, l, signing.clone(), events_tx.clone(), st.clone()).await {
            Ok(tx) => {
                links.push(tx);
                stats.push(st);
                by_name.insert(l.to_string(), id);
                resolved.push(id);
            }
            Err(e) => {
                eprintln!("swarmctl: {e}");
                if let Some(h) = sitl_handle {
                    let _ = h.shutdown();
                }
                return EXIT_LINK;
            }
        }
    }
    drop(events_tx);
    let n = mission.agents.len();

    // 4. The run directory.
    let run_dir = opts.run_dir.clone().unwrap_or_else(|| default_run_dir(&mission.name));
    if let Err(e) = std::fs::create_dir_all(&run_dir) {
        eprintln!("swarmctl: cannot create the run directory {}: {e}", run_dir.display());
        return EXIT_RUNTIME;
    }
    let tlog = match Tlog::create(&run_dir.join("traffic.tlog")) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("swarmctl: cannot create {}: {e}", run_dir.join("traffic.tlog").display());
            return EXIT_RUNTIME;
        }
    };
    let decisions: Option<Box<dyn std::io::Write + Send>> = std::fs::File::create(run_dir.join("decisions.jsonl"))
        .ok()
        .map(|f| Box::new(std::io::BufWriter::new(f)) as Box<dyn std::io::Write + Send>);

    let bar = indicatif::ProgressBar::with_draw_target(None, if opts.quiet || opts.json { indicatif::ProgressDrawTarget::hidden() } else { indicatif::ProgressDrawTarget::stderr() });
    let status_bar = bar.clone();
    let mut timing = Timing::default();
    if let Some(p) = opts.preflight_timeout {
        timing.preflight_timeout = p;
    }
    let cfg = FlightConfig {
        mission: mission.clone(),
        agent_links: resolved[..n].to_vec(),
        target_links: [resolved[n], resolved[n + 1]],
        links,
        link_stats: stats,
        policy,
        fallback,
        time_scale,
        max_duration: opts.max_duration,
        allow_missing: opts.allow_missing,
        timing,
        signing,
        tlog,
        decisions,
        status: Some(Box::new(move |line: &str| status_bar.set_message(line.to_string()))),
    };
    bar.set_style(indicatif::ProgressStyle::with_template("{spinner} {msg}").expect("static template"));
    bar.enable_steady_tick(Duration::from_millis(200));
    let shutdown = async {
        let ctrl_c = tokio::signal::ctrl_c();
        #[cfg(unix)]
        {
            let mut term = match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
                Ok(t) => t,
                Err(_) => {
                    let _ = ctrl_c.await;
                    return;
                }
            };
            tokio::select! {
                _ = ctrl_c => {}
                _ = term.recv() => {}
            }
        }
        #[cfg(not(unix))]
        {
            let _ = ctrl_c.await;
        }
    };
    let report = flight::fly(cfg, events_rx, shutdown).await;
    bar.finish_and_clear();
    if let Some(h) = sitl_handle {
        let _ = h.shutdown();
    }

    // 5. The record and the summary.
    let mut json = serde_json::to_value(&report).unwrap_or_default();
    if sim.is_some() {
        let eval_cov = eval_same_scenario(&mission, &policy_name);
        json["eval_coverage_pct_same_seed"] = eval_cov.into();
        json["target_seed"] = mission.target_seed.into();
    }
    json["run_dir"] = run_dir.display().to_string().into();
    let _ = std::fs::write(run_dir.join("report.json"), serde_json::to_string_pretty(&json).unwrap_or_default());
    let _ = std::fs::write(run_dir.join("trajectory.svg"), trajectory_svg(&report, &mission));
    if opts.json {
        println!("{json}");
    } else if !opts.quiet {
        print_summary(&report, &run_dir, json.get("eval_coverage_pct_same_seed").and_then(|v| v.as_f64()));
    }
    if let Some(why) = &report.preflight_error {
        eprintln!("swarmctl: preflight refused: {why}");
        return EXIT_PREFLIGHT;
    }
    if report.interrupted {
        return EXIT_INTERRUPTED;
    }
    EXIT_OK
}

fn default_run_dir(name: &str) -> PathBuf {
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    Path::new("runs").join(format!("{name}-{stamp}"))
}

/// The pure-model coverage of the same policy on the same scenario (the sim-to-eval gap).
fn eval_same_scenario(mission: &Mission, policy: &str) -> f64 {
    match policies::load(policy, &mission.task) {
        Ok(mut p) => crate::eval::run_episode(p.as_mut(), &mission.task, mission.target_seed, false).coverage_pct,
        Err(_) => f64::NAN,
    }
}

/// The run's trajectory figure: one position per decision, the caption's coverage exactly the
/// report's (`linked_decisions` of `decisions`), a scale bar from the mission's map size.
fn trajectory_svg(report: &FlightReport, mission: &Mission) -> String {
    let mut traj = crate::eval::Trajectory { agents: Vec::new(), targets: Vec::new() };
    let mut linked_at = Vec::new();
    for (a, t, l) in &report.trajectory {
        traj.agents.push(a.clone());
        traj.targets.push(*t);
        linked_at.push(*l);
    }
    if traj.agents.is_empty() {
        // No decision was made: show the bases only (the targets' positions are unknown).
        traj.agents.push(mission.task.agent_starts.clone());
        linked_at.push(false);
    }
    let panel = plot::Panel {
        label: String::new(),
        trajectory: &traj,
        linked_at,
        linked: report.linked_decisions,
        scored: report.decisions,
        coverage_pct: report.coverage_pct,
        unit: "decisions",
    };
    let title = format!("Trajectories: {} ({})", report.mission, report.policy);
    plot::trajectory_figure(&title, &[panel], &mission.task, Some(mission.frame.size_m))
}

fn print_summary(r: &FlightReport, dir: &Path, eval_cov: Option<f64>) {
    println!("mission {} with {}: {} ({} decisions)", r.mission, r.policy, r.end_reason, r.decisions);
    print!("coverage {:.1}% ({} of {} decisions linked)", r.coverage_pct, r.linked_decisions, r.decisions);
    if let Some(e) = eval_cov {
        print!("; the task model on the same scenario: {e:.1}%");
    }
    println!();
    if r.fallbacks > 0 {
        println!("fallback decisions: {} {:?}", r.fallbacks, r.fallbacks_by_reason);
    }
    if r.rejected_unsigned > 0 {
        println!("unsigned or badly signed frames dropped: {}", r.rejected_unsigned);
    }
    println!("{:<8} {:<9} {:<10} {:>6} {:>7}  events", "sysid", "role", "final", "cmds", "retries");
    for v in &r.vehicles {
        println!(
            "{:<8} {:<9} {:<10} {:>6} {:>7}  {}",
            v.sysid,
            v.role,
            format!("{:?}", v.final_phase).to_lowercase(),
            v.commands_sent,
            v.retries,
            v.events.join("; ")
        );
    }
    println!("run directory: {}", dir.display());
}

//! `swarmctl sim --onboard`: the bundled SITL with its mesh radio, and one onboard agent per
//! simulated UAV, as tasks of one process.
//!
//! Each agent is [`super::fly_agent`] with its own FC link (UDP to its vehicle's SITL socket,
//! the companion computer's serial in the field) and its own mesh link (UDP to its vehicle's
//! mesh radio, [`swarm_sitl::mesh`]); nothing else is shared between them but the decision
//! clock's epoch (a GPS clock in the field). There is no ground station: coverage is scored
//! from the SITL's ground truth ([`swarm_sitl::truth`]), one sample per decision period,
//! over the samples in which every agent is relaying (GUIDED, armed, airborne): linked when
//! a path of relaying agents joins the targets within the radio range.
//!
//! It runs on either of `sim`'s clocks ([`crate::sim::Clock`]): in real time, the SITL on its
//! own thread and the agents on a runtime of their own; in lockstep (`sim --onboard
//! --lockstep`), the agents on one current-thread runtime with tokio's paused clock and the
//! SITL stepped by a task of it, every agent's FC link and mesh socket counted against the
//! SITL's vehicle sockets and radios so that the clock never moves while a datagram is on its
//! way. The same mission, policy, seed and fault file then fly the same run on any machine.

use super::{fly_agent, mesh_link::MeshLink, AgentSetup};
use crate::exit::Failure;
use crate::tlog::Tlog;
use std::path::PathBuf;
use std::time::Duration;
use swarm_mission::{Link, Mission};

/// What `sim --onboard` was asked.
pub struct OnboardOptions {
    pub mission: PathBuf,
    pub policy: Option<String>,
    pub clock: crate::sim::Clock,
    pub faults: Option<PathBuf>,
    pub seed: Option<u64>,
    /// `--brief-targets`: every agent starts from the simulated radios' start positions, as
    /// the mission's `last_known` would brief them.
    pub brief_targets: bool,
    pub max_duration: Option<Duration>,
    pub preflight_timeout: Option<Duration>,
    /// `--allow-untrained-size`: the bundle loads on a swarm size its manifest does not state.
    pub allow_untrained_size: bool,
}

/// One agent's part of the report.
#[derive(Debug, Clone, serde::Serialize)]
pub struct AgentSummary {
    pub sysid: u8,
    pub end_reason: String,
    /// Whether the agent's controller saw its vehicle land (RTL or LAND, disarmed).
    pub landed: bool,
    pub flight_decisions: usize,
    pub fallbacks: usize,
    /// Why the controller flew the local fallback, by reason (the policy's fault).
    pub fallbacks_by_reason: std::collections::BTreeMap<String, usize>,
    pub mesh: super::runtime::MeshReport,
    /// Mesh bytes this agent sent per second of mission time (heartbeats, both rounds, relays).
    pub mesh_bytes_per_s: f64,
    /// Why its flight did not succeed (a preflight refusal, a failed run, an interruption),
    /// with the exit code `fly` would give it; in the report, its message as `failure`.
    #[serde(rename = "failure", serialize_with = "failure_message")]
    pub outcome: Option<crate::exit::Failure>,
}

fn failure_message<S: serde::Serializer>(f: &Option<crate::exit::Failure>, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_some(&f.as_ref().map(|f| f.to_string()))
}

/// The report of an onboard run.
#[derive(Debug, Clone, serde::Serialize)]
pub struct OnboardReport {
    pub mission: String,
    pub policy: String,
    /// Ground-truth samples in which every agent was relaying, and how many were linked.
    pub samples: usize,
    pub linked: usize,
    pub coverage_pct: f64,
    pub agents: Vec<AgentSummary>,
    /// Datagrams the SITL's radios carried (sent) and lost to the mesh faults.
    pub mesh_datagrams: u64,
    pub mesh_dropped: u64,
    /// What lockstep counted (absent in real time).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub lockstep: Option<crate::sim::LockstepStats>,
}

use crate::sim::truth_coverage;

/// Sets every simulated target's `last_known` to where the SITL will place it at launch (the
/// start of its track; the targets wait there for the swarm's first waypoint), as an operator
/// who knows where the ground radios stand would brief the swarm.
fn brief_from_track(mission: &mut Mission) {
    let mut track = swarm_sitl::target::TargetTrack::new(mission.target_motion(), &mission.task, mission.target_seed, mission.frame.clone(), 1);
    let start = track.normalized_at(0);
    for (t, at) in mission.targets.iter_mut().zip(start) {
        if t.link.is_sim() {
            t.last_known = Some(at);
        }
    }
}

/// Runs it: everything validated first, then the SITL, then the agents; returns when every
/// agent's flight has ended (and the SITL is stopped).
pub fn onboard_command(opts: OnboardOptions) -> Result<OnboardReport, Failure> {
    let mut mission = Mission::load(&opts.mission).map_err(|e| Failure::Invalid(e.to_string()))?;
    if let Some(s) = opts.seed {
        mission.target_seed = s;
    }
    if opts.brief_targets {
        brief_from_track(&mut mission);
    }
    super::check_mission(&mission)
        .map_err(|e| Failure::Invalid(format!("swarmctl sim --onboard: {e}")))?;
    if let Some(a) = mission.agents.iter().find(|a| !a.link.is_sim()) {
        return Err(Failure::Invalid(format!("swarmctl sim --onboard: {} has a real link ({}); onboard simulation flies simulated vehicles only", a.id, a.link)));
    }
    if let Some(t) = mission.targets.iter().find(|t| !t.link.is_sim()) {
        return Err(Failure::Invalid(format!("swarmctl sim --onboard: target {} has a real link ({}); its ground radio is not simulated", t.id, t.link)));
    }
    let bundle = super::bundle_of(opts.policy.as_deref(), &mission)?;
    // One policy per agent (each has its own recurrent state), all checked before anything starts.
    let mut policies = Vec::with_capacity(mission.agents.len());
    for _ in &mission.agents {
        let p = dgn_runtime::DgnPolicy::load_for_task_with(
            &bundle,
            &mission.task,
            opts.allow_untrained_size,
        )
        .map_err(|e| {
            Failure::Policy(format!("swarmctl sim --onboard: {}: {e}", bundle.display()))
        })?;
        policies.push(p);
    }
    let faults = crate::sim::load_faults(opts.faults.as_deref())?;
    let mut cfg = swarm_sitl::mission::config_from_mission(&mission, mission.target_seed);
    let (time_scale, lockstep) = match opts.clock {
        crate::sim::Clock::RealTime { speedup } => (speedup, false),
        // The SITL is stepped on the runtime's virtual clock: one simulated second a second.
        crate::sim::Clock::Lockstep { .. } => (1.0, true),
    };
    cfg.speedup = time_scale;
    cfg.faults = faults;
    // Each agent is its vehicle's controller: if it vanishes, the copter returns home
    // (ArduPilot's FS_GCS_ENABLE, PX4's NAV_DLL_ACT).
    cfg.return_home_on_gcs_loss();
    cfg.endpoints = swarm_sitl::config::Endpoints {
        bind: std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST),
        tcp_base: None,
        udp_base: Some(0),
        out: Vec::new(),
    };
    cfg.mesh = Some(swarm_sitl::mission::mesh_from_mission(&mission));
    let mut sitl = swarm_sitl::sitl::Sitl::bind(cfg).map_err(|e| {
        Failure::Link(format!(
            "swarmctl sim --onboard: cannot start the SITL: {e}"
        ))
    })?;
    sitl.record_truth(mission.decision_period);
    let place_of = |id| {
        sitl.endpoints()
            .iter()
            .find(|e| e.id == id)
            .map(|e| e.place)
    };
    let agent_places: Vec<usize> = mission
        .agents
        .iter()
        .filter_map(|a| place_of(a.id))
        .collect();
    let target_places: Vec<usize> = mission
        .targets
        .iter()
        .filter_map(|t| place_of(t.id))
        .collect();
    let mut links = Vec::new();
    for a in &mission.agents {
        let fc = sitl
            .endpoints()
            .iter()
            .find(|e| e.id == a.id)
            .and_then(|e| e.udp);
        let radio = sitl
            .mesh_endpoints()
            .iter()
            .find(|e| e.id == a.id)
            .map(|e| e.addr);
        let (Some(fc), Some(radio)) = (fc, radio) else {
            return Err(Failure::Runtime(format!(
                "swarmctl sim --onboard: the SITL has no sockets for {}",
                a.id
            )));
        };
        links.push((
            Link::UdpOut {
                host: fc.ip().to_string(),
                port: fc.port(),
            },
            MeshLink::UdpOut(radio),
        ));
    }
    let runtime = if lockstep {
        tokio::runtime::Builder::new_current_thread().enable_all().start_paused(true).build()
    } else {
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()
    }
    .map_err(|e| Failure::Runtime(format!("swarmctl: cannot start the runtime: {e}")))?;
    let counters: Vec<std::sync::Arc<crate::link::LinkStats>> = links.iter().map(|_| Default::default()).collect();
    let (results, sitl, lockstep_stats) = runtime.block_on(async {
        let peers = counters.iter().zip(&agent_places).map(|(c, &place)| crate::sim::Peer { stats: c.clone(), places: vec![place] }).collect();
        let running = crate::sim::Running::start(sitl, opts.clock, peers);
        let epoch = tokio::time::Instant::now();
        let mut tasks = Vec::new();
        // One stop for every agent: Ctrl-C or SIGTERM, told to each of them.
        let (stop_tx, stop_rx) = tokio::sync::watch::channel(false);
        let signal = crate::shutdown::signal();
        tokio::spawn(async move {
            signal.await;
            let _ = stop_tx.send(true);
        });
        for (i, (policy, (fc, mesh))) in policies.into_iter().zip(links).enumerate() {
            let setup = AgentSetup {
                mission: mission.clone(),
                me: i,
                policy,
                fc,
                mesh,
                time_scale,
                epoch,
                index_offset: 0,
                max_duration: opts.max_duration,
                preflight_timeout: opts.preflight_timeout,
                signing: None,
                mesh_signing: None,
                tlog: Tlog::disabled(),
                counters: counters[i].clone(),
                inline_policy: lockstep,
            };
            let mut stop = stop_rx.clone();
            tasks.push(tokio::spawn(fly_agent(setup, async move {
                let _ = stop.wait_for(|s| *s).await;
            })));
        }
        let mut out = Vec::new();
        for t in tasks {
            out.push(t.await);
        }
        let (sitl, stats) = running.stop_sitl().await;
        (out, sitl, stats)
    });
    runtime.shutdown_timeout(Duration::from_secs(2));
    let sitl = sitl.map_err(|e| Failure::Runtime(format!("swarmctl sim --onboard: the SITL failed: {e}")))?;
    let mut agents = Vec::new();
    for (i, r) in results.into_iter().enumerate() {
        let run = match r {
            Ok(Ok(run)) => run,
            Ok(Err(e)) => {
                return Err(Failure::Link(format!(
                    "swarmctl sim --onboard: agent {}: {e}",
                    mission.agents[i].id
                )))
            }
            Err(e) => {
                return Err(Failure::Runtime(format!(
                    "swarmctl sim --onboard: agent {} stopped: {e}",
                    mission.agents[i].id
                )))
            }
        };
        let bytes_per_s = if run.mesh.running_s > 0.0 {
            run.mesh.bytes_sent as f64 / run.mesh.running_s
        } else {
            0.0
        };
        agents.push(AgentSummary {
            outcome: Failure::of_flight(&run.flight, &format!("agent {}", mission.agents[i].id)).err(),
            sysid: mission.agents[i].id.sysid,
            end_reason: run.flight.end_reason.clone(),
            landed: run.flight.unconfirmed_landings.is_empty() && run.flight.failure.is_none(),
            flight_decisions: run.flight.decisions,
            fallbacks: run.flight.fallbacks,
            fallbacks_by_reason: run.flight.fallbacks_by_reason.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            mesh_bytes_per_s: bytes_per_s,
            mesh: run.mesh,
        });
    }
    let (samples, linked) = truth_coverage(&mission, sitl.truth(), &agent_places, &target_places);
    let stats = sitl.mesh_stats().cloned().unwrap_or_default();
    Ok(OnboardReport {
        mission: mission.name.clone(),
        policy: format!("{} (onboard)", bundle.display()),
        samples,
        linked,
        coverage_pct: if samples > 0 {
            100.0 * linked as f64 / samples as f64
        } else {
            0.0
        },
        agents,
        mesh_datagrams: stats.sent.iter().sum(),
        mesh_dropped: stats.dropped.iter().sum(),
        lockstep: lockstep_stats,
    })
}

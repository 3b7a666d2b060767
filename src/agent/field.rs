//! `swarmctl agent`: one UAV's onboard agent in the field, validated once, then flown.
//!
//! The decision clock is the wall clock (which GPS or NTP keeps alike on every companion
//! computer): decision `k` starts at `k * period` after the UNIX epoch, and that `k` is its
//! index on the mesh, so agents started at different times agree on which period is which.
//! Against a SITL run faster than real time (`--speedup X`), the period is `period / X` of
//! the wall clock, the same on every agent given the same X.

use super::{bundle_of, check_mission, fly_agent, mesh_link::MeshLink, AgentSetup};
use crate::exit::Failure;
use crate::tlog::Tlog;
use std::path::PathBuf;
use std::time::Duration;
use swarm_mission::{Link, Mission};

/// What `swarmctl agent` was asked (parsed, not yet validated).
pub struct AgentOptions {
    pub mission: PathBuf,
    pub sysid: u8,
    pub fc: String,
    pub mesh: String,
    pub policy: Option<String>,
    pub max_duration: Option<Duration>,
    pub preflight_timeout: Option<Duration>,
    pub signing_key: Option<PathBuf>,
    /// Where the FC link's tlog goes (none: no tlog).
    pub tlog: Option<PathBuf>,
    /// Simulated seconds per second (a SITL's speedup; 1 in the field): the periods are
    /// `decision_period / speedup` of the wall clock.
    pub speedup: f64,
    /// The mesh signing key file ([`super::seal`]).
    pub mesh_signing_key: Option<PathBuf>,
    /// `--allow-untrained-size`: the bundle loads on a swarm size its manifest does not state.
    pub allow_untrained_size: bool,
}

/// Runs one agent until its flight ends; the report of its mesh and flight.
pub fn agent_command(
    opts: AgentOptions,
) -> Result<(crate::flight::FlightReport, super::runtime::MeshReport), Failure> {
    let mission = Mission::load(&opts.mission).map_err(|e| Failure::Invalid(e.to_string()))?;
    check_mission(&mission).map_err(|e| Failure::Invalid(format!("swarmctl agent: {e}")))?;
    let me = mission
        .agents
        .iter()
        .position(|a| a.id.sysid == opts.sysid)
        .ok_or_else(|| {
            let ids: Vec<String> = mission
                .agents
                .iter()
                .map(|a| a.id.sysid.to_string())
                .collect();
            Failure::Invalid(format!(
                "swarmctl agent: --sysid {}: not an agent of {} (its agents' system ids: {})",
                opts.sysid,
                opts.mission.display(),
                ids.join(", ")
            ))
        })?;
    let fc = Link::parse(&opts.fc)
        .map_err(|e| Failure::Invalid(format!("swarmctl agent: --fc: {e}")))?;
    if fc.is_sim() {
        return Err(Failure::Invalid("swarmctl agent: --fc sim: an agent flies a real flight controller (use `swarmctl sim --onboard` to simulate)".into()));
    }
    let mesh: MeshLink = opts
        .mesh
        .parse()
        .map_err(|e| Failure::Invalid(format!("swarmctl agent: --mesh {e}")))?;
    let bundle = bundle_of(opts.policy.as_deref(), &mission)?;
    let policy = dgn_runtime::DgnPolicy::load_for_task_with(
        &bundle,
        &mission.task,
        opts.allow_untrained_size,
    )
    .map_err(|e| Failure::Policy(format!("swarmctl agent: {}: {e}", bundle.display())))?;
    let signing = crate::mav::load_optional_signing_key(opts.signing_key.as_deref())
        .map_err(|e| Failure::Invalid(format!("swarmctl agent: {e}")))?;
    let mesh_signing = crate::mav::load_optional_signing_key(opts.mesh_signing_key.as_deref())
        .map_err(|e| Failure::Invalid(format!("swarmctl agent: --mesh-signing-key: {e}")))?;
    let tlog = match &opts.tlog {
        None => Tlog::disabled(),
        Some(p) => Tlog::create(p).map_err(|e| {
            Failure::Runtime(format!(
                "swarmctl agent: cannot create {}: {e}",
                p.display()
            ))
        })?,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| Failure::Runtime(format!("swarmctl: cannot start the runtime: {e}")))?;
    let result = runtime.block_on(async {
        let period = mission
            .decision_period
            .div_f64(opts.speedup)
            .max(Duration::from_millis(1));
        let unix = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default();
        let k0 = (unix.as_nanos() / period.as_nanos()) as u64;
        let into = Duration::from_nanos((unix.as_nanos() % period.as_nanos()) as u64);
        let now = tokio::time::Instant::now();
        let epoch = now.checked_sub(into).unwrap_or(now);
        let setup = AgentSetup {
            mission: mission.clone(),
            me,
            policy,
            fc,
            mesh,
            time_scale: opts.speedup,
            epoch,
            index_offset: k0,
            max_duration: opts.max_duration,
            preflight_timeout: opts.preflight_timeout,
            signing,
            mesh_signing,
            tlog,
            counters: Default::default(),
            inline_policy: false,
        };
        fly_agent(setup, crate::shutdown::signal()).await
    });
    runtime.shutdown_timeout(Duration::from_secs(2));
    let run = result.map_err(|e| Failure::Link(format!("swarmctl agent: {e}")))?;
    Ok((run.flight, run.mesh))
}

//! # The onboard mode: `swarmctl agent`, one per UAV, deciding from what it hears
//!
//! The distributed mode. An agent runs on a UAV's companion computer and has exactly
//! two inputs: its own flight controller's link (`--fc`) and the mesh radio (`--mesh`). Its
//! neighbourhood is who it hears; the ground station is not needed (nor used).
//!
//! * [`dgn`]: one agent's DGN decision from what it heard (pure).
//! * [`heard`]: what the agent heard on the mesh: rounds by decision, late messages, target
//!   gossip (pure).
//! * [`fallback`]: the local fallback, from the same view (pure).
//! * [`runtime`]: the mesh task (the two rounds per period on the socket) and the policy
//!   adapters the controller calls.
//! * [`mesh_link`]: the mesh socket (`udpout:` to a radio, `udpbcast:` on a mesh LAN).
//! * [`seal`]: mesh signing (`--mesh-signing-key`), every frame signed and checked.
//! * [`field`]: `swarmctl agent` in the field (the wall clock aligns the periods).
//! * [`beacon`]: `swarmctl beacon`, a ground radio's position on the mesh in the field.
//! * [`monitor`]: `swarmctl monitor`, the ground station as a listener (vehicles' telemetry
//!   and the mesh), coverage as heard, the end action only when asked.
//! * [`onboard_sim`]: `swarmctl sim --onboard`: the SITL with its mesh radio and one agent
//!   per simulated UAV, coverage from the SITL's ground truth.
//!
//! [`fly_agent`] puts them together for one UAV: the flight controller is flown by the
//! controller `fly` runs ([`crate::flight::fly`]: the same preflight, supervision, command
//! tracking, end actions, pilot-override rules and record), on a one-agent mission whose
//! policy is [`runtime::OnboardPolicy`] and whose fallback is [`runtime::LocalFallback`]; the
//! FC link's frames pass through a tee that hands the mesh task the agent's own position.
//! What the controller hands its policy (a one-agent world: the agent's own position and last
//! action) is the FC link's; everything about the others comes from the mesh task.

pub mod beacon;
pub mod dgn;
pub mod fallback;
pub mod field;
pub mod heard;
pub mod mesh_link;
pub mod monitor;
#[cfg(feature = "sim")]
pub mod onboard_sim;
pub mod runtime;
pub mod seal;
pub mod track;

use crate::flight::{self, FlightConfig, FlightReport, Timing};
use crate::link::{self, LinkEvent, LinkStats};
use crate::tlog::Tlog;
use mavlink::dialects::ardupilotmega::MavMessage;
use runtime::{LocalFallback, MeshConfig, MeshReport, OnboardPolicy, Shared, SharedState};
use std::sync::{Arc, Mutex};
use std::time::Duration;
use swarm_mission::{Link, Mission};
use tokio::sync::{mpsc, oneshot, watch};
use tokio::time::Instant;

/// Everything one agent needs, validated.
pub struct AgentSetup {
    /// The whole mission (every agent's identity, the targets, the map): the same file on
    /// every UAV.
    pub mission: Mission,
    /// This UAV's index among the mission's agents.
    pub me: usize,
    pub policy: dgn_runtime::DgnPolicy,
    pub fc: Link,
    pub mesh: mesh_link::MeshLink,
    /// Simulated seconds per second (the SITL's speedup; 1 in the field).
    pub time_scale: f64,
    /// The clock decision periods are aligned on (same for every agent), and the mesh index
    /// of its first period ([`runtime::MeshConfig::index_offset`]).
    pub epoch: Instant,
    pub index_offset: u64,
    pub max_duration: Option<Duration>,
    pub preflight_timeout: Option<Duration>,
    pub signing: Option<crate::mav::SigningKey>,
    /// The mesh's signing key ([`seal`]); none: unsigned.
    pub mesh_signing: Option<crate::mav::SigningKey>,
    pub tlog: Tlog,
    /// Where the FC link and the mesh socket count the datagrams they read and sent (what
    /// `sim --onboard --lockstep` compares with the SITL's own counts).
    pub counters: Arc<LinkStats>,
    /// The controller's policy computes on the event loop's thread (lockstep:
    /// [`crate::flight::Timing::inline_policy`]).
    pub inline_policy: bool,
}

/// What one agent's run did.
pub struct AgentRun {
    pub flight: FlightReport,
    pub mesh: MeshReport,
}

/// Why an agent could not start.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    #[error("{0}")]
    Invalid(String),
    #[error("{0}")]
    Link(String),
}

/// The mission as the agent's own controller sees it: this agent only, no targets (the
/// controller's world is the agent's own; the targets are known from the mesh only).
pub fn one_agent_mission(m: &Mission, me: usize) -> Mission {
    let mut s = m.clone();
    s.agents = vec![m.agents[me].clone()];
    s.agent_groups = vec![swarm_mission::AgentGroup {
        path: format!("agents[{me}]"),
        first: 0,
        count: 1,
        generated: false,
    }];
    s.targets = Vec::new();
    s.task.agent_starts = vec![m.task.agent_starts[me]];
    s.supervision.min_agents = 1;
    s
}

/// The DGN bundle an agent runs: `--policy` (a directory, or `dgn` for the shipped one), else
/// the mission's; a built-in heuristic is refused (onboard mode runs the learned policy, the
/// local fallback aside).
pub fn bundle_of(
    policy: Option<&str>,
    mission: &Mission,
) -> Result<std::path::PathBuf, crate::exit::Failure> {
    use crate::exit::Failure;
    let shipped = || crate::policies::shipped_bundle().map_err(|e| Failure::Policy(e.to_string()));
    match policy {
        Some(p) if p == crate::policies::SHIPPED_NAME => shipped(),
        Some(p) if std::path::Path::new(p).is_dir() => Ok(p.into()),
        Some(p) => Err(Failure::Policy(format!("--policy {p}: onboard mode runs a DGN bundle: give its directory, or `dgn` for the shipped one"))),
        None => match &mission.policy {
            swarm_mission::PolicyRef::Bundle(p) => Ok(p.clone()),
            swarm_mission::PolicyRef::Builtin(n) if n == crate::policies::SHIPPED_NAME => shipped(),
            swarm_mission::PolicyRef::Builtin(n) => Err(Failure::Policy(format!("the mission's policy `{n}` is not a DGN bundle; onboard mode runs the learned policy (--policy DIR, or --policy dgn)"))),
        },
    }
}

/// Refuses a mission the mesh cannot carry: agents are told apart by system id on the mesh,
/// and the message holds two targets.
pub fn check_mission(m: &Mission) -> Result<(), AgentError> {
    let mut seen = std::collections::BTreeSet::new();
    for a in &m.agents {
        if !seen.insert(a.id.sysid) {
            return Err(AgentError::Invalid(format!("{}: two agents have system id {}: on the mesh agents are told apart by system id, so onboard mode needs them unique across networks", m.source.display(), a.id.sysid)));
        }
    }
    if m.targets.len() != 2 {
        return Err(AgentError::Invalid(format!("{}: {} targets; onboard mode decides for the paper's two targets (SWARM_MESH_NODE carries two)", m.source.display(), m.targets.len())));
    }
    Ok(())
}

/// Flies one UAV onboard until its episode ends, `max_duration` passes or `shutdown`
/// resolves (the controller then sends the end action, as `fly` does).
pub async fn fly_agent(
    setup: AgentSetup,
    shutdown: impl std::future::Future<Output = ()> + Send + 'static,
) -> Result<AgentRun, AgentError> {
    check_mission(&setup.mission)?;
    // Told when this agent reads no more (see LinkStats::closed), however it ends.
    struct Closed(Arc<LinkStats>);
    impl Drop for Closed {
        fn drop(&mut self) {
            self.0.closed.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    }
    let _closed = Closed(setup.counters.clone());
    let m = &setup.mission;
    let me = setup.me;
    let my_sysid = m.agents[me].id.sysid;
    let mesh = setup
        .mesh
        .open()
        .await
        .map_err(|e| AgentError::Link(format!("--mesh {}: {e}", setup.mesh)))?
        .counted_in(setup.counters.clone());
    let (events_tx, mut events_rx) = mpsc::channel::<LinkEvent>(1024);
    let fc = link::open(
        0,
        &setup.fc,
        setup.signing.clone(),
        events_tx,
        setup.counters.clone(),
        link::outbound_queue_for(1),
    )
    .await
    .map_err(|e| AgentError::Link(format!("--fc: {e}")))?;
    // The tee: every FC frame to the controller; the agent's own position to the mesh task.
    let (hub_tx, hub_rx) = mpsc::channel::<LinkEvent>(1024);
    let (pos_tx, pos_rx) = watch::channel(None);
    tokio::spawn(async move {
        while let Some(ev) = events_rx.recv().await {
            if let MavMessage::GLOBAL_POSITION_INT(p) = &ev.inbound.message {
                if u32::from(ev.inbound.header.system_id) == u32::from(my_sysid)
                    && ev.inbound.header.component_id == 1
                {
                    let _ = pos_tx.send(Some([p.lat, p.lon, p.alt]));
                }
            }
            if hub_tx.send(ev).await.is_err() {
                break;
            }
        }
    });
    let shared: SharedState = Arc::new(Mutex::new(Shared::default()));
    let period = m.decision_period.div_f64(setup.time_scale.max(1e-6));
    let geometry = dgn::Geometry {
        frame: m.frame.clone(),
        n_agents: m.agents.len(),
        range: m.task.comm_range,
        k: setup.policy.neighborhood_size(),
        observation: setup.policy.observation(),
    };
    let mesh_cfg = MeshConfig {
        geometry,
        sysids: m.agents.iter().map(|a| a.id.sysid).collect(),
        me,
        period,
        time_scale: setup.time_scale,
        epoch: setup.epoch,
        index_offset: setup.index_offset,
        signing: setup.mesh_signing.clone(),
        step: m.task.step,
        target_separation: (m.task.target_min_sep, m.task.target_max_sep),
        briefed: m.targets.iter().map(|t| t.last_known.map(|p| m.frame.map_to_geo(p, 0.0).e7())).collect(),
    };
    let (stop_tx, stop_rx) = oneshot::channel::<()>();
    let mesh_task = tokio::spawn(runtime::run_mesh(
        mesh_cfg,
        setup.policy,
        mesh,
        pos_rx,
        shared.clone(),
        async move {
            let _ = stop_rx.await;
        },
    ));
    let mut timing = Timing::default();
    if let Some(p) = setup.preflight_timeout {
        timing.preflight_timeout = p;
    }
    timing.landing_timeout = timing.landing_timeout.max(flight::landing_time_for(m));
    // The controller decides on the mesh's grid, just after the mesh task has decided.
    timing.decision_grid = Some((setup.epoch, runtime::fly_at(period)));
    timing.inline_policy = setup.inline_policy;
    let cfg = FlightConfig {
        mission: one_agent_mission(m, me),
        agent_links: vec![0],
        target_links: Vec::new(),
        links: vec![fc],
        forwards: Vec::new(),
        policy: Box::new(OnboardPolicy {
            shared: shared.clone(),
            max_age: period + period / 2,
        }),
        fallback: Some(Box::new(LocalFallback {
            shared: shared.clone(),
            step: m.task.step,
            search: fallback::Search::formation(&m.task.agent_starts, me),
        })),
        time_scale: setup.time_scale,
        max_duration: setup.max_duration,
        allow_missing: false,
        timing,
        signing: setup.signing,
        tlog: setup.tlog,
        decisions: None,
        status: None,
        observer: None,
    };
    let flight = flight::fly(cfg, hub_rx, shutdown).await;
    let _ = stop_tx.send(());
    let mesh = mesh_task.await.unwrap_or_default();
    Ok(AgentRun { flight, mesh })
}

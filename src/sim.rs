//! What `swarmctl sim` adds to `fly`: the bundled SITL, started in-process on loopback, its
//! fault file, and nothing else (the flight itself is exactly `fly`'s code path).
//!
//! Every MAVLink network of the mission's simulated vehicles (254 vehicles each, numbered by
//! the SITL as `swarm_sitl::config::id_for_place` does) gets its own `udpin` socket of the
//! controller, so each network keeps its own system id space: the SITL sends network `k` to
//! the base port + `k` (`out_port_per_network`), and [`start`] binds those ports.
//!
//! Two clocks are possible ([`Clock`]). In **real time** the SITL runs on its own thread at
//! `--speedup` times the wall clock. In **lockstep** (`sim --lockstep`) the controller's
//! runtime runs on tokio's paused clock and the SITL is stepped by a task of that runtime
//! ([`lockstep`]): the virtual clock moves only when every task is idle, one physics step
//! at a time, and never while a datagram is still on its way through the kernel (both sides
//! count what they sent and received). The frames still go over the loopback sockets and
//! through `fly`'s decoder, peer table, supervisor and journal; nothing in the flight code
//! knows which clock it runs on. A stall of the machine costs wall time only.
//!
//! The SITL is linked only with the `sim` cargo feature (on by default): a
//! `cargo build --no-default-features` binary flies real vehicles and does not contain the
//! simulator at all; there, [`load_faults`] and [`start`] say so instead of running.

use crate::exit::Failure;
#[cfg(feature = "sim")]
use crate::link::{self, LinkStats};
use crate::link::{LinkEvent, LinkTx};
use std::path::Path;
use std::sync::Arc;
use swarm_mission::Mission;
use tokio::sync::mpsc;

#[cfg(feature = "sim")]
pub type Faults = swarm_sitl::fault::FaultConfig;
#[cfg(not(feature = "sim"))]
#[derive(Debug, Clone, Default)]
pub struct Faults;

/// How the SITL's time runs against the controller's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Clock {
    /// The SITL on its own thread at this many times the wall clock; the controller scales
    /// its timers by the same factor.
    RealTime { speedup: f64 },
    /// One virtual clock for the SITL and the controller (which must run on a runtime with
    /// tokio's paused clock); `pace`, when given, holds the flight to at most that many
    /// simulated seconds per wall second (so that an operator can watch it).
    Lockstep { pace: Option<f64> },
}

/// A running SITL; [`Running::stop`] ends it.
pub struct Running {
    #[cfg(feature = "sim")]
    inner: Inner,
}

#[cfg(feature = "sim")]
enum Inner {
    Thread(swarm_sitl::sitl::SitlHandle),
    Lockstep { stop: Arc<std::sync::atomic::AtomicBool>, task: tokio::task::JoinHandle<(swarm_sitl::sitl::Sitl, LockstepStats)> },
}

/// What a lockstep run counted (in `report.json` as `lockstep`).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct LockstepStats {
    /// Physics steps the SITL took.
    pub steps: u64,
    /// Datagrams one side sent that the other never read within [`SETTLE_LIMIT`] of wall
    /// time (a full socket buffer; 0 in an ordinary run). Where this is not 0 the run may not
    /// replay exactly.
    pub datagrams_lost_to_sitl: u64,
    pub datagrams_lost_to_controller: u64,
}

impl Running {
    pub fn stop(self) {
        #[cfg(feature = "sim")]
        match self.inner {
            Inner::Thread(h) => {
                let _ = h.shutdown();
            }
            Inner::Lockstep { stop, task } => {
                stop.store(true, std::sync::atomic::Ordering::SeqCst);
                task.abort();
            }
        }
    }

    /// Stops it and scores `mission`'s coverage from the SITL's ground truth (`None` when
    /// some agent or target of the mission is not simulated, or the SITL failed), with what
    /// lockstep counted (`None` in real time).
    pub async fn stop_scoring(self, mission: &Mission) -> (Option<TruthCoverage>, Option<LockstepStats>) {
        #[cfg(feature = "sim")]
        {
            let (sitl, stats) = self.stop_sitl().await;
            let Ok(sitl) = sitl else { return (None, stats) };
            let place = |id| sitl.world().vehicles().position(|v| v.id == id);
            let agents: Option<Vec<usize>> = mission.agents.iter().map(|a| place(a.id)).collect();
            let targets: Option<Vec<usize>> = mission.targets.iter().map(|t| place(t.id)).collect();
            let (Some(agents), Some(targets)) = (agents, targets) else { return (None, stats) };
            let (samples, linked) = truth_coverage(mission, sitl.truth(), &agents, &targets);
            (Some(TruthCoverage::new(samples, linked)), stats)
        }
        #[cfg(not(feature = "sim"))]
        {
            let _ = mission;
            (None, None)
        }
    }
}

#[cfg(feature = "sim")]
impl Running {
    /// `sitl` on `clock`: on its own thread in real time (at its config's speedup), or
    /// stepped by a task of this runtime (whose clock must be paused) in lockstep with
    /// `peers` (every socket that talks to the SITL's is counted by one of them).
    pub fn start(sitl: swarm_sitl::sitl::Sitl, clock: Clock, peers: Vec<Peer>) -> Running {
        let inner = match clock {
            Clock::RealTime { .. } => Inner::Thread(sitl.spawn()),
            Clock::Lockstep { pace } => {
                let stop = Arc::new(std::sync::atomic::AtomicBool::new(false));
                Inner::Lockstep { stop: stop.clone(), task: tokio::spawn(lockstep(sitl, peers, stop, pace)) }
            }
        };
        Running { inner }
    }

    /// Stops it and hands the SITL back (or why it failed), with what lockstep counted
    /// (`None` in real time).
    pub async fn stop_sitl(self) -> (Result<swarm_sitl::sitl::Sitl, String>, Option<LockstepStats>) {
        match self.inner {
            Inner::Thread(h) => (h.shutdown().map_err(|e| e.to_string()), None),
            Inner::Lockstep { stop, task } => {
                stop.store(true, std::sync::atomic::Ordering::SeqCst);
                match task.await {
                    Ok((sitl, stats)) => (Ok(sitl), Some(stats)),
                    Err(e) => (Err(format!("its lockstep task ended: {e}")), None),
                }
            }
        }
    }
}

/// Who talks to the SITL in lockstep: where it counts its datagrams, and the vehicles it
/// alone talks to (their sockets and mesh radios). A peer that may stop reading before the
/// end (an onboard agent, [`LinkStats::closed`]) names its vehicles, so that what the SITL
/// still sends them is not waited for; one that reads to the end (a ground station's network
/// link) names none.
#[cfg(feature = "sim")]
#[derive(Clone)]
pub struct Peer {
    pub stats: Arc<LinkStats>,
    pub places: Vec<usize>,
}

/// The longest wall time lockstep waits for a datagram one side sent to be readable on the
/// other side: loopback delivers in microseconds, and only a full socket buffer loses one,
/// but a loaded machine may not run this process for a while (so not less than seconds).
pub const SETTLE_LIMIT: std::time::Duration = std::time::Duration::from_secs(5);

/// The receive buffer asked for the controller's simulated-network sockets (the kernel caps
/// it at `net.core.rmem_max`): a whole network's telemetry of one physics step arrives at
/// once, and what does not fit is lost.
pub const SIM_SOCKET_BUFFER: usize = 4 << 20;

/// The lockstep driver: steps `sitl` one physics step at a time on the runtime's (paused)
/// clock. Before each step, whatever the controller's links sent has been read by the SITL;
/// after it, whatever the SITL sent has been read by the links; then it sleeps until the next
/// step, and tokio's paused clock, which moves only when every task is idle, fires the
/// controller's own timers in between at their exact instants. Runs until `stop`.
#[cfg(feature = "sim")]
async fn lockstep(
    mut sitl: swarm_sitl::sitl::Sitl,
    links: Vec<Peer>,
    stop: Arc<std::sync::atomic::AtomicBool>,
    pace: Option<f64>,
) -> (swarm_sitl::sitl::Sitl, LockstepStats) {
    use std::sync::atomic::Ordering::{Relaxed, SeqCst};
    let step = sitl.physics_step();
    let start = tokio::time::Instant::now();
    let wall_start = std::time::Instant::now();
    let mut stats = LockstepStats::default();
    let links_out = |links: &[Peer]| links.iter().map(|p| p.stats.datagrams_out.load(Relaxed)).sum::<u64>();
    // What the peers read, a closed peer counted as having read all the SITL sent it.
    let links_in = |links: &[Peer], sitl: &swarm_sitl::sitl::Sitl| {
        links
            .iter()
            .map(|p| match p.stats.closed.load(SeqCst) {
                true => p.places.iter().map(|&v| sitl.datagrams_sent_by(v)).sum(),
                false => p.stats.datagrams_in.load(Relaxed),
            })
            .sum::<u64>()
    };
    while !stop.load(SeqCst) {
        // 1. Everything the controller sent so far reaches the SITL before it steps. The
        //    kernel delivers on its own: no other task needs to run meanwhile.
        let sent = links_out(&links);
        let waited = std::time::Instant::now();
        // (Nothing new sent, nothing to read: the vehicles' sockets and the mesh radios
        // hear only the peers counted here, --forward being refused in lockstep.)
        while sitl.datagrams().received + stats.datagrams_lost_to_sitl < sent {
            if sitl.receive_ready().is_err() {
                sitl.receive_queued();
            }
            let got = sitl.datagrams().received + stats.datagrams_lost_to_sitl;
            if got >= sent {
                break;
            }
            if waited.elapsed() > SETTLE_LIMIT {
                tracing::warn!(missing = sent - got, "lockstep: datagrams to the SITL never arrived");
                stats.datagrams_lost_to_sitl += sent - got;
                break;
            }
            std::thread::yield_now();
        }
        sitl.advance(step);
        stats.steps += 1;
        // 2. Everything the SITL sent is read by the links before time moves on: the links'
        //    tasks must run, so this task yields (which polls the sockets without moving the
        //    clock) until they have.
        let sent = sitl.datagrams().sent;
        let waited = std::time::Instant::now();
        loop {
            let got = links_in(&links, &sitl) + stats.datagrams_lost_to_controller;
            if got >= sent {
                break;
            }
            if waited.elapsed() > SETTLE_LIMIT {
                tracing::warn!(missing = sent - got, "lockstep: datagrams to the controller never arrived");
                stats.datagrams_lost_to_controller += sent - got;
                break;
            }
            tokio::task::yield_now().await;
        }
        let next = step * (stats.steps as u32);
        if let Some(x) = pace {
            // At most `x` simulated seconds per wall second: wait out the difference (on the
            // wall clock: the runtime's clock is virtual).
            let due = next.div_f64(x);
            let ahead = due.saturating_sub(wall_start.elapsed());
            if !ahead.is_zero() {
                std::thread::sleep(ahead.min(std::time::Duration::from_millis(50)));
            }
        }
        tokio::time::sleep_until(start + next).await;
    }
    (sitl, stats)
}

/// Coverage scored from the SITL's ground truth, not from what the controller was told: one
/// sample per decision period of simulated time, counted when every agent is relaying (a
/// copter in GUIDED, armed, off the ground: `swarm_sitl::truth`), linked when a path of
/// agents joins the targets within the mission's radio range at their true positions.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TruthCoverage {
    pub samples: usize,
    pub linked: usize,
    pub coverage_pct: f64,
}

impl TruthCoverage {
    pub fn new(samples: usize, linked: usize) -> TruthCoverage {
        let coverage_pct = if samples > 0 { 100.0 * linked as f64 / samples as f64 } else { 0.0 };
        TruthCoverage { samples, linked, coverage_pct }
    }
}

/// Coverage from ground truth: `(window samples, linked samples)`. `agents` and `targets` are
/// the places of the mission's agents and targets in the samples.
#[cfg(feature = "sim")]
pub fn truth_coverage(m: &Mission, samples: &[swarm_sitl::truth::TruthSample], agents: &[usize], targets: &[usize]) -> (usize, usize) {
    let mut window = 0;
    let mut linked = 0;
    for s in samples {
        if !agents.iter().all(|&p| s.vehicles.get(p).is_some_and(|v| v.relaying)) {
            continue;
        }
        window += 1;
        let geo = |ps: &[usize]| ps.iter().filter_map(|&p| s.vehicles.get(p).map(|v| v.geo)).collect::<Vec<_>>();
        if crate::coverage::linked(m, &geo(agents), &geo(targets)) {
            linked += 1;
        }
    }
    (window, linked)
}

#[cfg(not(feature = "sim"))]
fn no_sim() -> Failure {
    Failure::Invalid("this swarmctl was built without the `sim` feature (the bundled SITL): rebuild with default features to use `sim`".into())
}

/// Reads and checks a fault file (`FILE:LINE:COLUMN` errors), or no faults.
pub fn load_faults(path: Option<&Path>) -> Result<Faults, Failure> {
    #[cfg(feature = "sim")]
    {
        match path {
            None => Ok(Faults::default()),
            Some(p) => swarm_sitl::fault::FaultConfig::load(p).map_err(|e| Failure::Invalid(e.to_string())),
        }
    }
    #[cfg(not(feature = "sim"))]
    {
        match path {
            None => Ok(Faults),
            Some(_) => Err(no_sim()),
        }
    }
}

/// The MAVLink networks of the mission's `link: sim` vehicles, in order.
pub fn sim_networks(mission: &Mission) -> Vec<u16> {
    let nets: std::collections::BTreeSet<u16> = mission
        .agents
        .iter()
        .map(|a| (a.id, &a.link))
        .chain(mission.targets.iter().map(|t| (t.id, &t.link)))
        .filter(|(_, l)| l.is_sim())
        .map(|(id, _)| id.network)
        .collect();
    nets.into_iter().collect()
}

/// Tries for a run of free loopback ports at base + network, for every network.
#[cfg(feature = "sim")]
const PORT_TRIES: usize = 64;

/// Binds one loopback UDP socket per network in `networks`, network `k` at `base + k` for one
/// base (what the SITL's `out_port_per_network` sends to). Returns the base and the sockets.
#[cfg(feature = "sim")]
async fn bind_network_ports(networks: &[u16]) -> Result<(u16, Vec<tokio::net::UdpSocket>), String> {
    let (Some(&low), Some(&high)) = (networks.first(), networks.last()) else { return Err("no simulated vehicles".into()) };
    let mut last = String::new();
    for _ in 0..PORT_TRIES {
        let first = tokio::net::UdpSocket::bind("127.0.0.1:0").await.map_err(|e| format!("cannot bind a loopback UDP port: {e}"))?;
        let port = first.local_addr().map_err(|e| e.to_string())?.port();
        // The first socket serves the lowest network: base + low = port.
        let Some(base) = port.checked_sub(low).filter(|b| b.checked_add(high).is_some()) else { continue };
        let mut socks = vec![first];
        for &net in &networks[1..] {
            match tokio::net::UdpSocket::bind(("127.0.0.1", base + net)).await {
                Ok(s) => socks.push(s),
                Err(e) => {
                    last = format!("port {} for network {net}: {e}", base + net);
                    break;
                }
            }
        }
        if socks.len() == networks.len() {
            for s in &socks {
                // Best effort: a smaller buffer only risks losing datagrams of large swarms.
                let _ = socket2::SockRef::from(s).set_recv_buffer_size(SIM_SOCKET_BUFFER);
            }
            return Ok((base, socks));
        }
    }
    Err(format!("no run of free loopback ports for networks {networks:?} after {PORT_TRIES} tries (last: {last})"))
}

/// Starts the SITL for the mission's `link: sim` vehicles on `clock`. Every network of
/// simulated vehicles sends to its own loopback `udpin` socket of the controller, served as
/// links `first_id`, `first_id + 1`, ... in the order of [`sim_networks`]; returns each
/// network with its link.
pub async fn start(
    mission: &Mission,
    clock: Clock,
    faults: Faults,
    first_id: usize,
    signing: Option<crate::mav::SigningKey>,
    events: mpsc::Sender<LinkEvent>,
    queue: usize,
) -> Result<(Vec<(u16, LinkTx)>, Running), Failure> {
    #[cfg(feature = "sim")]
    {
        let networks = sim_networks(mission);
        let (base, socks) = bind_network_ports(&networks).await.map_err(|e| Failure::Link(format!("swarmctl sim: {e}")))?;
        let out = std::net::SocketAddr::from((std::net::Ipv4Addr::LOCALHOST, base));
        let mut cfg = swarm_sitl::mission::config_from_mission(mission, mission.target_seed);
        cfg.speedup = match clock {
            Clock::RealTime { speedup } => speedup,
            // Unused: the lockstep driver steps the world itself.
            Clock::Lockstep { .. } => 1.0,
        };
        cfg.faults = faults;
        // The same key on both sides: the vehicles sign and verify as the controller does.
        cfg.signing_key = signing.clone();
        // As a field operator would: if the controller vanishes, the copters return home
        // (ArduPilot's FS_GCS_ENABLE, PX4's NAV_DLL_ACT).
        cfg.return_home_on_gcs_loss();
        cfg.endpoints = swarm_sitl::config::Endpoints {
            bind: std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST),
            tcp_base: None,
            udp_base: Some(0),
            out: vec![out],
        };
        cfg.out_port_per_network = true;
        let mut sitl = swarm_sitl::sitl::Sitl::bind(cfg).map_err(|e| Failure::Link(format!("swarmctl sim: cannot start the SITL: {e}")))?;
        sitl.record_truth(mission.decision_period);
        let mut links = Vec::with_capacity(networks.len());
        for (k, (net, sock)) in networks.iter().zip(socks).enumerate() {
            let name = format!("udpin:127.0.0.1:{}", base + net);
            let tx = link::attach_udp(first_id + k, name, sock, signing.clone(), events.clone(), Arc::new(LinkStats::default()), queue);
            links.push((*net, tx));
        }
        let peers = links.iter().map(|(_, tx)| Peer { stats: tx.stats.clone(), places: Vec::new() }).collect();
        let running = Running::start(sitl, clock, peers);
        Ok((links, running))
    }
    #[cfg(not(feature = "sim"))]
    {
        let _ = (mission, clock, faults, first_id, signing, events, queue);
        Err(no_sim())
    }
}

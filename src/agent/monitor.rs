//! `swarmctl monitor`: the ground station as a monitor of an onboard swarm.
//!
//! The monitor listens, and commands nothing unless asked. Its inputs are the vehicles'
//! MAVLink telemetry links (the mission's links, opened as `fly` opens them:
//! [`crate::link::open_links`]) and, optionally, a mesh link it only listens on: it decodes
//! the SWARM_MESH_NODE and SWARM_MESH_TARGET broadcasts it hears ([`super::seal`]: checked
//! against the mesh signing key when it has one) and
//! never sends on the mesh. A vehicle's position is the freshest of its own
//! GLOBAL_POSITION_INT and its last mesh broadcast, so an agent whose telemetry link is out
//! of range is still shown while the mesh carries it; a target's is its own telemetry or its
//! beacon on the mesh.
//!
//! Every decision period it takes one sample: when every agent's position is fresher than
//! two periods and both targets are known, the sample counts, and it is *linked* when a path
//! of agents joins the targets within the mission's radio range ([`linked`], the rule
//! `sim --onboard` scores ground truth with). The live status line and the report's
//! coverage are these samples: coverage *as the monitor hears the swarm*.
//!
//! The swarm keeps working without the monitor: stopping it (Ctrl-C, `--max-duration`)
//! only stops listening. On its links it sends nothing but a GCS HEARTBEAT every period
//! (so that UDP endpoints learn where to send telemetry), from its own system id
//! ([`monitor_sysid`]: never the mission's GCS id, whose heartbeats feed the agents' GCS
//! failsafe). With `end_on_exit`, and only then, stopping sends every agent the mission's
//! end action (DO_SET_MODE to RTL or LAND, in each agent's autopilot's numbers), tracked to its COMMAND_ACK and retried as `fly`
//! tracks commands ([`crate::flight::command::Tracker`]), each within a limit.

use crate::flight::autopilot::{Autopilot, Mode};
use crate::flight::command::{Outcome, Tracker};
use crate::flight::status::short_id;
use crate::link::{LinkEvent, LinkTx};
use crate::mav::{self, Encoder};
use mavlink::dialects::ardupilotmega::{MavCmd, MavMessage, MavModeFlag};
use std::time::Duration;
use swarm_mesh::MeshMessage;
use swarm_mission::{EndAction, Geo, Mission};
use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio::time::Instant;


/// The monitor's system id: one below the mission's GCS id (254 for the usual 255), so its
/// heartbeats never stand in for the GCS (or agent) the vehicles' failsafe watches.
pub fn monitor_sysid(m: &Mission) -> u8 {
    if m.gcs_sysid > 1 {
        m.gcs_sysid - 1
    } else {
        254
    }
}

/// How a monitor runs.
pub struct MonitorConfig {
    pub mission: Mission,
    /// The link (index into the links handed to [`run_monitor`]) of each agent, then of
    /// each target, in the mission's order.
    pub agent_links: Vec<usize>,
    pub target_links: Vec<usize>,
    /// Simulated seconds per second (1 in the field).
    pub time_scale: f64,
    pub end_on_exit: bool,
    /// The mesh signing key ([`super::seal`]): only frames signed with it are heard.
    pub mesh_signing: Option<mav_signing::Key>,
}

/// Where a vehicle's last position came from, and when.
#[derive(Debug, Clone, Copy)]
struct Fix {
    geo: Geo,
    at: Instant,
}

#[derive(Debug, Default)]
struct Seen {
    telemetry: Option<Fix>,
    mesh: Option<Fix>,
    mode: Option<u32>,
    /// The autopilot its HEARTBEAT names (the end action and the mode names are its own).
    autopilot: Option<Autopilot>,
    armed: bool,
    mesh_decision: Option<u32>,
    tracker: Tracker,
    end: Option<String>,
}

impl Seen {
    fn freshest(&self) -> Option<(Fix, &'static str)> {
        match (self.telemetry, self.mesh) {
            (Some(t), Some(m)) if m.at > t.at => Some((m, "mesh")),
            (Some(t), _) => Some((t, "telemetry")),
            (None, Some(m)) => Some((m, "mesh")),
            (None, None) => None,
        }
    }
}

/// One vehicle as the monitor last saw it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct VehicleSeen {
    pub network: u16,
    pub sysid: u8,
    pub role: String,
    /// `[lat, lon, alt MSL m]`, the freshest heard.
    pub position: Option<[f64; 3]>,
    /// `telemetry` (its own GLOBAL_POSITION_INT) or `mesh`.
    pub source: Option<String>,
    pub mode: Option<String>,
    pub armed: bool,
    /// The last decision index it broadcast on the mesh.
    pub mesh_decision: Option<u32>,
    /// The end action's outcome, when one was sent.
    pub end_action: Option<String>,
}

/// What a monitor saw.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct MonitorReport {
    pub mission: String,
    /// Samples in which every agent and both targets were known, and how many were linked.
    pub samples: usize,
    pub linked: usize,
    pub coverage_pct: f64,
    pub telemetry_frames: u64,
    pub mesh_nodes_heard: u64,
    pub mesh_targets_heard: u64,
    pub mesh_rejected: u64,
    pub end_action_sent: bool,
    pub vehicles: Vec<VehicleSeen>,
}

fn geo_of(lat: i32, lon: i32, alt_mm: i32) -> Geo {
    Geo { lat: lat as f64 * 1e-7, lon: lon as f64 * 1e-7, alt: alt_mm as f64 * 1e-3 }
}

fn end_mode(m: &Mission) -> Mode {
    match m.end_action {
        EndAction::Rtl => Mode::Rtl,
        EndAction::Land => Mode::Land,
    }
}

impl Seen {
    /// Its autopilot: as its HEARTBEAT says, else as the mission pins it (agent `k`).
    fn ap(&self, m: &Mission, k: usize) -> Autopilot {
        self.autopilot.or_else(|| m.agents.get(k).and_then(|a| a.autopilot).map(Autopilot::pinned)).unwrap_or_default()
    }
}

/// Listens until `stop` resolves (or every link and the mesh close), then, with
/// `end_on_exit`, sends the end action. `status` receives the live status line every period.
pub async fn run_monitor(
    cfg: MonitorConfig,
    links: Vec<LinkTx>,
    mut events: mpsc::Receiver<LinkEvent>,
    mesh: Option<UdpSocket>,
    mut status: Option<crate::flight::StatusSink>,
    stop: impl std::future::Future<Output = ()>,
) -> MonitorReport {
    tokio::pin!(stop);
    let m = &cfg.mission;
    let n = m.agents.len();
    let scale = cfg.time_scale.max(1e-6);
    let period = m.decision_period.div_f64(scale).max(Duration::from_millis(1));
    let fresh = period * 2;
    let ids: Vec<_> = m.agents.iter().map(|a| a.id).chain(m.targets.iter().map(|t| t.id)).collect();
    let vlinks: Vec<usize> = cfg.agent_links.iter().chain(cfg.target_links.iter()).copied().collect();
    let mut seen: Vec<Seen> = (0..ids.len()).map(|_| Seen::default()).collect();
    let mut enc = Encoder::new(monitor_sysid(m), m.gcs_compid, None);
    let mut report = MonitorReport { mission: m.name.clone(), ..Default::default() };
    let mut tick = tokio::time::interval(period);
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut buf = vec![0u8; 2048];
    let mut rejected = [0u64; 6];
    let mut seal = super::seal::Seal::new(cfg.mesh_signing.clone());
    let mut events_open = true;
    let on_event = |ev: &LinkEvent, seen: &mut Vec<Seen>, report: &mut MonitorReport| {
        let h = &ev.inbound.header;
        let Some(k) = (0..ids.len()).find(|&k| vlinks.get(k) == Some(&ev.link) && ids[k].sysid as u32 == h.system_id as u32 && h.component_id == 1) else { return None };
        report.telemetry_frames += 1;
        match &ev.inbound.message {
            MavMessage::GLOBAL_POSITION_INT(p) if !(p.lat == 0 && p.lon == 0) => seen[k].telemetry = Some(Fix { geo: geo_of(p.lat, p.lon, p.alt), at: ev.at }),
            MavMessage::HEARTBEAT(hb) => {
                seen[k].mode = Some(hb.custom_mode);
                seen[k].autopilot = Autopilot::from_heartbeat(hb.autopilot);
                seen[k].armed = hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
            }
            MavMessage::COMMAND_ACK(ack) => return Some((k, ack.clone())),
            _ => {}
        }
        None
    };
    loop {
        tokio::select! {
            _ = &mut stop => break,
            ev = events.recv(), if events_open => match ev {
                Some(ev) => { on_event(&ev, &mut seen, &mut report); }
                None => events_open = false,
            },
            r = async { match &mesh { Some(s) => s.recv_from(&mut buf).await, None => std::future::pending().await } } => {
                let Ok((len, _)) = r else { continue };
                let now = Instant::now();
                for (h, msg) in seal.open(&buf[..len], &mut rejected) {
                    match msg {
                        MeshMessage::Node(s) => {
                            report.mesh_nodes_heard += 1;
                            if let Some(k) = (0..n).find(|&k| ids[k].sysid == h.system_id) {
                                seen[k].mesh = Some(Fix { geo: geo_of(s.lat, s.lon, s.alt), at: now });
                                seen[k].mesh_decision = Some(s.decision);
                            }
                        }
                        MeshMessage::Target(t) => {
                            report.mesh_targets_heard += 1;
                            let at = now.checked_sub(Duration::from_millis(t.age_ms as u64).div_f64(scale)).unwrap_or(now);
                            if let Some(s) = seen.get_mut(n + t.target as usize) {
                                if s.mesh.is_none_or(|f| f.at < at) {
                                    s.mesh = Some(Fix { geo: geo_of(t.lat, t.lon, t.alt), at });
                                }
                            }
                        }
                        MeshMessage::Heartbeat => {}
                    }
                }
            }
            _ = tick.tick() => {
                let now = Instant::now();
                let hb = enc.encode(&mav::gcs_heartbeat());
                for l in &links {
                    l.send(None, hb.clone());
                }
                let pos = |s: &Seen, limit: Option<Duration>| s.freshest().filter(|(f, _)| limit.is_none_or(|l| now.saturating_duration_since(f.at) <= l)).map(|(f, _)| f.geo);
                let agents: Vec<Geo> = seen[..n].iter().filter_map(|s| pos(s, Some(fresh))).collect();
                let targets: Vec<Geo> = seen[n..].iter().filter_map(|s| pos(s, None)).collect();
                let sample = (agents.len() == n && targets.len() == m.targets.len()).then(|| crate::coverage::linked(m, &agents, &targets));
                if let Some(l) = sample {
                    report.samples += 1;
                    report.linked += l as usize;
                }
                if let Some(sink) = status.as_mut() {
                    sink(&status_line(&report, sample, &ids[..n], &seen[..n], now, fresh));
                }
            }
        }
    }
    report.mesh_rejected = rejected.iter().sum::<u64>() + seal.refused;
    if cfg.end_on_exit {
        report.end_action_sent = true;
        end_all(&cfg, &links, &vlinks, &ids, &mut seen, &mut events, &mut enc, &on_event, &mut report, scale).await;
    }
    report.coverage_pct = if report.samples > 0 { 100.0 * report.linked as f64 / report.samples as f64 } else { 0.0 };
    let now = Instant::now();
    report.vehicles = ids
        .iter()
        .zip(&seen)
        .enumerate()
        .map(|(k, (id, s))| VehicleSeen {
            network: id.network,
            sysid: id.sysid,
            role: if k < n { format!("agent {}", k + 1) } else { format!("target {}", k - n + 1) },
            position: s.freshest().map(|(f, _)| [f.geo.lat, f.geo.lon, f.geo.alt]),
            source: s.freshest().map(|(f, src)| if now.saturating_duration_since(f.at) <= fresh { src.to_string() } else { format!("{src} (stale)") }),
            mode: s.mode.map(|c| s.ap(&cfg.mission, k).mode_name(c).to_string()),
            armed: s.armed,
            mesh_decision: s.mesh_decision,
            end_action: s.end.clone(),
        })
        .collect();
    report
}

/// Every agent the end action, each tracked to its ACK (3 retries, 1 s each, mission time).
#[allow(clippy::too_many_arguments)]
async fn end_all(
    cfg: &MonitorConfig,
    links: &[LinkTx],
    vlinks: &[usize],
    ids: &[swarm_mission::VehicleId],
    seen: &mut Vec<Seen>,
    events: &mut mpsc::Receiver<LinkEvent>,
    enc: &mut Encoder,
    on_event: &impl Fn(&LinkEvent, &mut Vec<Seen>, &mut MonitorReport) -> Option<(usize, mavlink::dialects::ardupilotmega::COMMAND_ACK_DATA)>,
    report: &mut MonitorReport,
    scale: f64,
) {
    let m = &cfg.mission;
    let n = m.agents.len();
    let ack_timeout = Duration::from_secs(1).div_f64(scale);
    let mode = end_mode(m);
    // Each agent's end mode in its own autopilot's numbers.
    let aps: Vec<Autopilot> = (0..n).map(|k| seen[k].ap(m, k)).collect();
    let gcs = (enc.sysid, enc.compid);
    let send = |enc: &mut Encoder, k: usize, confirmation: u8| {
        let frame = enc.encode(&mav::command_long(ids[k].sysid, MavCmd::MAV_CMD_DO_SET_MODE, confirmation, aps[k].set_mode_params(mode)));
        if let Some(l) = links.iter().find(|l| l.id == vlinks[k]) {
            l.send(Some(ids[k].sysid), frame);
        }
    };
    let now = Instant::now();
    for k in 0..n {
        let s = seen[k].tracker.start(MavCmd::MAV_CMD_DO_SET_MODE, aps[k].set_mode_params(mode), now, ack_timeout);
        send(enc, k, s.confirmation);
    }
    // The last limit: every try of every agent timed out, with room for the ACKs in flight.
    let limit = Instant::now() + ack_timeout * 6;
    let mut pump = tokio::time::interval(ack_timeout / 4);
    while (0..n).any(|k| seen[k].end.is_none()) && Instant::now() < limit {
        tokio::select! {
            ev = events.recv() => {
                let Some(ev) = ev else { break };
                if let Some((k, ack)) = on_event(&ev, seen, report) {
                    seen[k].tracker.on_ack(&ack, gcs, Instant::now(), ack_timeout);
                }
            }
            _ = pump.tick() => {}
            _ = tokio::time::sleep_until(limit) => {}
        }
        let now = Instant::now();
        for k in 0..n {
            if seen[k].end.is_some() {
                continue;
            }
            match seen[k].tracker.pump(now, 3, ack_timeout) {
                Ok(Some(s)) => send(enc, k, s.confirmation),
                Ok(None) => {}
                Err(_) => {}
            }
            if let Some((_, outcome)) = seen[k].tracker.take_outcome() {
                let what = aps[k].mode_name(aps[k].custom_mode(mode));
                seen[k].end = Some(match outcome {
                    Outcome::Accepted => format!("{what} accepted"),
                    o => format!("{what}: {}", o.describe()),
                });
            }
        }
    }
    for (k, s) in seen[..n].iter_mut().enumerate().filter(|(_, s)| s.end.is_none()) {
        s.end = Some(format!("{}: no answer", aps[k].mode_name(aps[k].custom_mode(mode))));
    }
}

fn status_line(r: &MonitorReport, sample: Option<bool>, ids: &[swarm_mission::VehicleId], seen: &[Seen], now: Instant, fresh: Duration) -> String {
    let mut out = format!("monitor | samples {}", r.samples);
    out.push_str(match sample {
        Some(true) => " | T1-T2 linked  ",
        Some(false) => " | T1-T2 unlinked",
        None => " | T1-T2 --      ",
    });
    if r.samples > 0 {
        out.push_str(&format!(" | coverage {:.0}%", 100.0 * r.linked as f64 / r.samples as f64));
    }
    for (id, s) in ids.iter().zip(seen) {
        let heard = match s.freshest() {
            Some((f, src)) if now.saturating_duration_since(f.at) <= fresh => src,
            Some(_) => "stale",
            None => "unheard",
        };
        let mode = s.mode.map(|c| s.autopilot.unwrap_or_default().mode_name(c)).unwrap_or("-");
        out.push_str(&format!(" | {}:{mode}/{heard}", short_id(id.network, id.sysid)));
    }
    out
}

/// What `swarmctl monitor` was asked.
pub struct MonitorOptions {
    pub mission: std::path::PathBuf,
    /// A mesh link to listen on (`udpbcast:ADDR:PORT` binds PORT; `udpout:` is refused: a
    /// monitor sends nothing on the mesh).
    pub mesh: Option<String>,
    pub end_on_exit: bool,
    /// Mission time after which it stops.
    pub max_duration: Option<Duration>,
    /// Simulated seconds per second (a SITL's speedup; 1 in the field).
    pub speedup: f64,
    /// The mesh signing key file ([`super::seal`]).
    pub mesh_signing_key: Option<std::path::PathBuf>,
    pub json: bool,
    pub quiet: bool,
}

/// Runs a monitor until Ctrl-C or SIGTERM (exit 130) or `max_duration`, then prints its
/// report.
pub fn monitor_command(opts: MonitorOptions) -> Result<MonitorReport, crate::exit::Failure> {
    use crate::exit::Failure;
    let mission = Mission::load(&opts.mission).map_err(|e| Failure::Invalid(e.to_string()))?;
    super::check_mission(&mission).map_err(|e| Failure::Invalid(format!("swarmctl monitor: {e}")))?;
    if let Some(id) = mission.agents.iter().map(|a| (a.id, &a.link)).chain(mission.targets.iter().map(|t| (t.id, &t.link))).find(|(_, l)| l.is_sim()).map(|(id, _)| id) {
        return Err(Failure::Invalid(format!("swarmctl monitor: {id} has `link: sim`; the monitor listens on real links (the mission's telemetry links)")));
    }
    let mesh_link = match &opts.mesh {
        None => None,
        Some(s) => match s.parse::<super::mesh_link::MeshLink>() {
            Ok(super::mesh_link::MeshLink::UdpOut(_)) => return Err(Failure::Invalid(format!("swarmctl monitor: --mesh {s}: the monitor only listens; give udpbcast:ADDR:PORT (it binds PORT)"))),
            Ok(l) => Some(l),
            Err(e) => return Err(Failure::Invalid(format!("swarmctl monitor: --mesh {e}"))),
        },
    };
    let mesh_signing = crate::mav::load_optional_signing_key(opts.mesh_signing_key.as_deref()).map_err(|e| Failure::Invalid(format!("swarmctl monitor: --mesh-signing-key: {e}")))?;
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().map_err(|e| Failure::Runtime(format!("swarmctl: cannot start the runtime: {e}")))?;
    let report = runtime.block_on(async {
        let mesh = match &mesh_link {
            Some(l) => Some(l.open().await.map_err(|e| Failure::Link(format!("swarmctl monitor: --mesh {l}: {e}")))?.socket),
            None => None,
        };
        let all: Vec<(swarm_mission::Link, u16)> = mission.agents.iter().map(|a| (a.link.clone(), a.id.network)).chain(mission.targets.iter().map(|t| (t.link.clone(), t.id.network))).collect();
        let mut served = std::collections::HashMap::new();
        for (l, net) in &all {
            *served.entry(crate::link::link_key(l, *net)).or_insert(0) += 1;
        }
        let (tx, rx) = mpsc::channel(8192);
        let mut links = Vec::new();
        let resolved = crate::link::open_links(&all, &served, &mut links, &mut Default::default(), None, &tx).await.map_err(|e| Failure::Link(format!("swarmctl: {e}")))?;
        drop(tx);
        let n = mission.agents.len();
        let cfg = MonitorConfig { mission: mission.clone(), agent_links: resolved[..n].to_vec(), target_links: resolved[n..].to_vec(), time_scale: opts.speedup, end_on_exit: opts.end_on_exit, mesh_signing };
        let (bar, sink) = crate::progress::status_sink(opts.quiet, opts.json);
        let max = opts.max_duration.map(|d| d.div_f64(opts.speedup));
        let shutdown = crate::shutdown::Shutdown::new(max);
        let signalled = shutdown.signalled();
        let r = run_monitor(cfg, links, rx, mesh, Some(sink), shutdown.wait()).await;
        bar.finish_and_clear();
        Ok::<_, Failure>((r, signalled.get()))
    })?;
    let (report, signalled) = report;
    runtime.shutdown_timeout(Duration::from_secs(1));
    if opts.json {
        println!("{}", serde_json::to_string(&report).unwrap_or_default());
    } else if !opts.quiet {
        println!("mission {}: coverage as heard {:.1}% ({} of {} samples linked); {} mesh node messages, {} target beacons heard", report.mission, report.coverage_pct, report.linked, report.samples, report.mesh_nodes_heard, report.mesh_targets_heard);
        for v in &report.vehicles {
            let pos = v.position.map(|p| format!("{:.7},{:.7} {:.1} m", p[0], p[1], p[2])).unwrap_or_else(|| "-".into());
            println!("{:<8} {:<9} {:<10} {:<36} {}", short_id(v.network, v.sysid), v.role, v.mode.as_deref().unwrap_or("-"), format!("{pos} ({})", v.source.as_deref().unwrap_or("unheard")), v.end_action.as_deref().unwrap_or(""));
        }
    }
    // Stopped by a signal (not its time limit): 130, after the end action (if asked).
    if signalled {
        return Err(Failure::Interrupted);
    }
    Ok(report)
}

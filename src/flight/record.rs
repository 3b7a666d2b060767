//! The record of a flight: the JSON report (coverage, outcome, per-vehicle states, events and
//! ArduPilot's STATUSTEXTs, per-link counters) and the decisions log (`decisions.jsonl`,
//! one [`DecisionLine`] per decision). The `.tlog` is [`crate::tlog`].
//!
//! The hub creates its report with [`FlightReport::new`], fills in the counts as the run goes,
//! and closes it here at the end ([`Hub::close`]): the journal drained, the coverage, the
//! fallbacks, the latencies, the landings left unconfirmed, the links' counters.

use super::journal::Journal;
use super::vehicle::{Phase, Release, StatusText, Vehicle};
use super::{latency, Hub};
use bridging::Point;
use mav_signing::Rejection;
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::atomic::Ordering::Relaxed;
use swarm_mission::Mission;
use tokio::time::Instant;

/// What a flight did, for the JSON report and the summary.
#[derive(Debug, Clone, Serialize)]
pub struct FlightReport {
    pub mission: String,
    pub policy: String,
    pub decisions: usize,
    pub episode_steps: usize,
    /// Decisions at which every target was joined to every other (T1 and T2 linked, with two)
    /// through agents that were really relaying.
    pub linked_decisions: usize,
    pub coverage_pct: f64,
    /// K, the mission's number of targets.
    pub targets: usize,
    /// The share of target pairs connected, averaged over the decisions, percent (the
    /// coverage itself with two targets; a smoother figure with more).
    pub target_pairs_connected_pct: f64,
    /// Waypoints not sent because they would have brought two agents of one altitude band
    /// closer than the band's horizontal separation: the agent held instead
    /// ([`super::separation`]).
    pub waypoints_held_back: usize,
    pub fallbacks: usize,
    pub fallbacks_by_reason: BTreeMap<String, usize>,
    pub interrupted: bool,
    pub end_reason: String,
    /// Why preflight refused to fly, if it did.
    pub preflight_error: Option<String>,
    /// Why the run failed (exit code 1), if it did: nothing flew, every link closed, a vehicle
    /// did not confirm its landing.
    pub failure: Option<String>,
    /// Agents whose landing was not confirmed within the landing limit.
    pub unconfirmed_landings: Vec<String>,
    pub vehicles: Vec<VehicleReport>,
    pub links: Vec<LinkReport>,
    /// Frames refused by signing on every link, all reasons together.
    pub rejected_signing: u64,
    /// The same, by reason: `unsigned`, `bad_signature` (another key or a damaged frame),
    /// `replayed`, `too_old`, `too_many_streams`.
    pub rejected_signing_by_reason: BTreeMap<String, u64>,
    pub frames_logged: u64,
    /// Frames not logged because the journal's queue was full (the disk fell behind).
    pub frames_dropped_from_log: u64,
    /// Decision lines not logged for the same reason.
    pub decisions_dropped_from_log: u64,
    /// Decisions whose policy did not answer within the deadline (half a decision period),
    /// or was still computing an earlier one: the fallback decided them.
    pub deadline_missed: usize,
    /// From asking a decision to sending its position targets, wall clock.
    pub decision_latency_ms: Option<super::latency::LatencyMs>,
    /// From a frame's arrival at its link to its handling by the event loop.
    pub event_loop_lag_ms: Option<super::latency::LatencyMs>,
    /// How long the event loop's handlers held it (frame batches, ticks, decisions taken).
    pub event_loop_busy_ms: Option<super::latency::BusyMs>,
    /// The fastest GCS heartbeat rate the run used (mission time): 1 Hz on clean links, more
    /// while an agent's downlink was losing frames (`supervisor::heartbeat_period`).
    pub fastest_heartbeat_hz: f64,
    /// Agents' and targets' map positions per decision, for the trajectory figure.
    #[serde(skip)]
    pub trajectory: Vec<(Vec<Point>, Vec<Point>, bool)>,
}

#[derive(Debug, Clone, Serialize)]
pub struct VehicleReport {
    pub sysid: u8,
    pub network: u16,
    pub role: String,
    pub final_phase: Phase,
    /// The autopilot its HEARTBEAT named (ardupilot, px4; absent when never heard or neither).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub autopilot: Option<&'static str>,
    /// Why it left the swarm, if it did (pilot override, failsafe, launch failure, ...).
    pub left_swarm: Option<String>,
    pub end_action_acked: bool,
    pub commands_sent: u32,
    pub retries: u32,
    /// Decisions at which it was in the graph (really relaying).
    pub relaying_decisions: usize,
    /// Times it came back into the graph after leaving it (silence, no position, resumed).
    pub rejoins: usize,
    pub history: Vec<(f64, Phase)>,
    pub events: Vec<String>,
    pub statustexts: Vec<StatusText>,
    /// Positions ignored because they jumped farther than a copter flies.
    pub implausible_positions: u64,
    /// The GCS-failsafe parameters it reported (FS_GCS_ENABLE, MAV_GCS_SYSID / SYSID_MYGCS).
    pub gcs_params: BTreeMap<String, f32>,
    /// Its downlink's loss at the end, percent (from the gaps in its sequence numbers).
    pub downlink_loss_pct: f64,
}

#[derive(Debug, Clone, Serialize)]
pub struct LinkReport {
    pub name: String,
    /// Outbound frames dropped because the link's queue was full or it was down.
    pub dropped_outbound: u64,
    /// Frames refused by signing, by reason (the names of
    /// [`FlightReport::rejected_signing_by_reason`]).
    pub rejected_signing: BTreeMap<String, u64>,
    /// Frames refused because they claimed a vehicle that speaks from another address.
    pub rejected_spoofed: u64,
    pub reconnects: u64,
}

/// One line of `decisions.jsonl`.
#[derive(Debug, Serialize)]
pub struct DecisionLine {
    pub tick: usize,
    /// Mission seconds since the start.
    pub t: f64,
    /// Every target joined to every other.
    pub linked: bool,
    /// The share of target pairs connected (1 or 0 with two targets).
    pub pairs_connected: f64,
    /// The targets' map positions, T1 first (K of them); `null` when a decision could not be
    /// taken.
    pub targets: Option<Vec<[f64; 2]>>,
    pub agents: Vec<AgentLine>,
    pub fallbacks: usize,
    /// Agents whose waypoint was held back to keep their band's separation.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub held_back: usize,
    /// Why no decision was taken at this tick (agents held their waypoints), if none was.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub skipped: Option<String>,
}

#[derive(Debug, Serialize)]
pub struct AgentLine {
    pub sysid: u8,
    pub network: u16,
    /// In the graph for this decision (really relaying).
    pub active: bool,
    pub phase: Phase,
    pub pos: [f64; 2],
    pub action: usize,
    pub waypoint: Option<[f64; 2]>,
    /// This agent's decision came from the fallback policy (written only when it did).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub fallback: bool,
    /// Its waypoint was held back to keep its band's separation: it held (written only when
    /// it was).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub held_back: bool,
}

fn is_zero(n: &usize) -> bool {
    *n == 0
}

impl FlightReport {
    /// The report of a flight of `mission` with `policy`, before anything flew.
    pub fn new(mission: &Mission, policy: String) -> FlightReport {
        FlightReport {
            mission: mission.name.clone(),
            policy,
            decisions: 0,
            episode_steps: mission.task.episode_steps,
            linked_decisions: 0,
            coverage_pct: 0.0,
            targets: mission.targets.len(),
            target_pairs_connected_pct: 0.0,
            waypoints_held_back: 0,
            fallbacks: 0,
            fallbacks_by_reason: BTreeMap::new(),
            interrupted: false,
            end_reason: String::new(),
            preflight_error: None,
            failure: None,
            unconfirmed_landings: Vec::new(),
            vehicles: Vec::new(),
            links: Vec::new(),
            rejected_signing: 0,
            fastest_heartbeat_hz: 0.0,
            rejected_signing_by_reason: BTreeMap::new(),
            frames_logged: 0,
            frames_dropped_from_log: 0,
            decisions_dropped_from_log: 0,
            deadline_missed: 0,
            decision_latency_ms: None,
            event_loop_lag_ms: None,
            event_loop_busy_ms: None,
            trajectory: Vec::new(),
        }
    }
}

impl Hub {
    /// Ends the run's record: the view's last snapshot, the journal written out and flushed
    /// (off the event loop), then the report's figures.
    pub(super) async fn close(mut self) -> FlightReport {
        let now = Instant::now();
        self.publish_view(now, true);
        if let Some(o) = self.cfg.observer.as_mut() {
            o.on_end(now, &self.report.end_reason);
        }
        let journal = std::mem::replace(&mut self.journal, Journal::start(crate::tlog::Tlog::disabled(), None));
        let written = tokio::task::spawn_blocking(move || journal.finish()).await.unwrap_or_default();
        self.report.frames_logged = written.frames_logged;
        self.report.frames_dropped_from_log = written.frames_dropped;
        self.report.decisions_dropped_from_log = written.decisions_dropped;
        for why in &written.tlog_failures {
            tracing::warn!("tlog: {why}");
        }
        self.figures()
    }

    /// The report's figures at the end.
    fn figures(mut self) -> FlightReport {
        let mut report = std::mem::replace(&mut self.report, FlightReport::new(&self.cfg.mission, String::new()));
        let hub = &mut self;
        let pairs_connected = hub.pairs_connected;
    report.coverage_pct = if report.decisions > 0 { 100.0 * report.linked_decisions as f64 / report.decisions as f64 } else { 0.0 };
    report.target_pairs_connected_pct = if report.decisions > 0 { 100.0 * pairs_connected / report.decisions as f64 } else { 0.0 };
    report.waypoints_held_back = hub.held_back;
    for (_, fault) in &hub.fallbacks {
        *report.fallbacks_by_reason.entry(fault.to_string()).or_insert(0) += 1;
    }
    report.fallbacks = hub.fallbacks.len();
    report.deadline_missed = hub.deadline_missed;
    report.decision_latency_ms = latency::exact(&hub.decision_latency);
    report.event_loop_lag_ms = hub.lag.summary();
    report.event_loop_busy_ms = hub.busy.summary();
    report.trajectory = std::mem::take(&mut hub.trajectory);
    // Every agent that was commanded, or flew, must be confirmed on the ground.
    for &v in &hub.agents {
        let veh = &hub.vehicles[v];
        let awaited = match &veh.phase {
            Phase::Ending => true,
            Phase::Released(Release::PilotOverride { mode }) => veh.reached_swarm && veh.comes_down_after_pilot(*mode),
            Phase::Released(_) => veh.reached_swarm,
            _ => false,
        };
        if awaited {
            report.unconfirmed_landings.push(format!("{} ({}, last state {})", veh.id, veh.role_name(), veh.phase));
        }
    }
    // A run in which no agent ever reached the swarm flew nothing, whatever ended it
    // (`--max-duration` in preflight included): a failure. A preflight refusal and an
    // interruption say so themselves (their own exit codes).
    let said = report.failure.is_some() || report.preflight_error.is_some() || report.interrupted;
    if !said && !hub.agents.is_empty() && hub.agents.iter().all(|&v| !hub.vehicles[v].reached_swarm) {
        report.failure = Some(format!("nothing flew: no agent reached the swarm ({})", report.end_reason));
    }
    if !report.unconfirmed_landings.is_empty() && report.failure.is_none() {
        report.failure = Some(format!("no confirmed landing within {:.0} s for {}", hub.cfg.timing.landing_timeout.as_secs_f64(), report.unconfirmed_landings.join(", ")));
    }
    report.links = hub
        .cfg
        .links
        .iter()
        .map(|l| LinkReport {
            name: l.name.clone(),
            dropped_outbound: l.stats.dropped_outbound.load(Relaxed),
            rejected_signing: Rejection::ALL.iter().map(|r| (r.name().to_string(), l.stats.rejected_signing[r.index()].load(Relaxed))).collect(),
            rejected_spoofed: l.stats.rejected_spoofed.load(Relaxed),
            reconnects: l.stats.reconnects.load(Relaxed),
        })
        .collect();
    for l in &report.links {
        for (why, n) in &l.rejected_signing {
            *report.rejected_signing_by_reason.entry(why.clone()).or_insert(0) += n;
        }
    }
    report.rejected_signing = report.rejected_signing_by_reason.values().sum();
    report.vehicles = hub.vehicles.iter().zip(&hub.counters).map(|(v, c)| vehicle_report(v, c)).collect();
    report
}
}

/// Per-vehicle counters kept by the hub for the report.
#[derive(Debug, Clone, Default)]
pub struct Counters {
    pub relaying_decisions: usize,
}

pub fn vehicle_report(v: &Vehicle, c: &Counters) -> VehicleReport {
    let left_swarm = v.history.iter().find_map(|(t, p)| match p {
        Phase::Released(r) => Some(format!("t={t:.1}s: {}", r.describe(v.ap()))),
        _ => None,
    });
    let rejoins = v
        .history
        .windows(2)
        .filter(|w| w[1].1 == Phase::Relaying && matches!(w[0].1, Phase::Suspended(_) | Phase::Resuming))
        .count();
    VehicleReport {
        sysid: v.id.sysid,
        network: v.id.network,
        role: v.role_name(),
        final_phase: v.phase.clone(),
        autopilot: v.tel.autopilot.map(|a| a.name()),
        left_swarm,
        end_action_acked: v.end_action_acked,
        commands_sent: v.cmd.sent,
        retries: v.cmd.retries,
        relaying_decisions: c.relaying_decisions,
        rejoins,
        history: v.history.clone(),
        events: v.events.clone(),
        statustexts: v.statustexts.iter().cloned().collect(),
        gcs_params: v.tel.params.clone(),
        implausible_positions: v.implausible_positions,
        downlink_loss_pct: v.tel.downlink.loss * 100.0,
    }
}

/// Whether the pilot holds the vehicle (the controller leaves it alone).
pub fn under_pilot(v: &Vehicle) -> bool {
    matches!(v.phase, Phase::Released(Release::PilotOverride { .. }))
}

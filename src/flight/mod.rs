//! The flight controller behind `swarmctl fly` and `swarmctl sim`: a hub that owns every
//! vehicle's state, fed by link events and a fixed-rate tick.
//!
//! The run goes through four stages: **preflight** (every vehicle heard and ready), **launch**
//! (agents to GUIDED, armed, at their altitude), **episode** (a decision every period) and
//! **end** (every agent its end action, then the landings awaited). Per vehicle the work is
//! split along its concerns, one module each:
//!
//! * [`vehicle`]: the one lifecycle state of a vehicle and what it last reported;
//! * [`supervisor`]: the lifecycle rules, comparing each vehicle's state with its telemetry
//!   every tick (who is really relaying, who was overridden, who must be retried);
//! * [`command`]: commands tracked to their COMMAND_ACK, retried, timed out;
//! * [`decision`]: positions to the task's world, the policy, waypoints;
//! * [`separation`]: waypoints held back to keep an altitude band's horizontal separation;
//! * [`worker`]: the policy computing off the event loop;
//! * [`record`]: the report and the decisions log; [`journal`]: the thread that writes the
//!   tlogs and the decisions log; [`latency`]: the report's latency figures;
//!   [`status`]: the live status line.
//!
//! This module is the hub: it routes frames to vehicles (and to and from `--forward` ground
//! stations), runs the stages, and turns the supervisor's requests into frames.
//!
//! A decision is asked, not awaited: the hub snapshots the world, hands it to the policy's
//! worker and goes on serving frames and ticks. The answer is taken when it comes, if it
//! comes within the deadline (half a decision period). Otherwise (and for the agents the
//! policy faulted on, and while a late policy is still computing) the fallback decides. The
//! fallback computes on a worker of its own, asked at the same time as the policy and on
//! the same snapshot, so that its answer is there when the policy's deadline passes; one
//! still computing then is waited for another half period, after which the agents it was
//! to decide for hold (as they do when the fallback's worker is still busy with an earlier
//! decision, or lost). Nothing of a decision's
//! computing (graph, policy, fallback) runs on the event loop, which must keep handling
//! about 17 frames per vehicle per second ([`supervisor::STREAMS_READ`]). A decision whose policy missed its deadline is
//! counted ([`FlightReport::deadline_missed`]); a late answer is discarded.
//!
//! Frames are handled in batches: a wake of the loop handles what the links queued, up to
//! [`FRAME_BATCH`] frames, before it looks at the timers again. The report keeps how long
//! the loop's handlers held it ([`FlightReport::event_loop_busy_ms`]), which tells what the
//! lag comes from.
//!
//! Time: every limit is scaled by [`FlightConfig::time_scale`] (the SITL's speedup in `sim`),
//! and the loop uses tokio's clock only, so tests drive it with paused time. The loop ends
//! only through the end stage: the episode's end, `--max-duration`, a shutdown signal, a
//! refused preflight or too few agents all send every commanded agent its end action first.

#![allow(deprecated)]

pub mod command;
pub mod config;
pub mod decision;
pub mod journal;
pub mod latency;
pub mod record;
pub mod separation;
pub mod status;
pub mod supervisor;
pub mod vehicle;
pub mod worker;

pub use config::{landing_time_for, FlightConfig, StatusSink, Timing};
pub use decision::{plan_tick, TickPlan};
pub use record::{FlightReport, LinkReport, VehicleReport};
pub use vehicle::{Phase, Release, Suspension};

use crate::link::LinkEvent;
use crate::mav::{self, Encoder};
use bridging::{Action, Decision, Point, PolicyFault, World};
use journal::Journal;
use mavlink::dialects::ardupilotmega::*;
use mavlink::Message;
use record::{AgentLine, Counters, DecisionLine};
use mav_signing::Rejection;
use std::collections::{BTreeMap, HashMap};
use std::future::Future;
use std::sync::atomic::Ordering::Relaxed;
use std::sync::Arc;
use std::time::Duration;
use worker::{Answer, Job, Worker};
use supervisor::{Ctx, Request, GCS_PARAMS};
use tokio::sync::mpsc;
use tokio::time::Instant;
use vehicle::{Role, Vehicle};

/// The stage of the whole run.
#[derive(PartialEq, Clone, Copy, Debug)]
enum Stage {
    Preflight,
    Launch,
    Episode,
    End,
}

impl Stage {
    fn name(self) -> &'static str {
        match self {
            Stage::Preflight => "preflight",
            Stage::Launch => "launch",
            Stage::Episode => "episode",
            Stage::End => "ending",
        }
    }
}

fn scaled(t: &Timing, scale: f64) -> Timing {
    let s = |d: Duration| d.div_f64(scale.max(1e-6));
    Timing {
        supervisor_period: s(t.supervisor_period),
        heartbeat_period: s(t.heartbeat_period),
        resend_period: s(t.resend_period),
        lost_after: s(t.lost_after),
        max_position_age: s(t.max_position_age),
        stream_stale_after: s(t.stream_stale_after),
        ack_timeout: s(t.ack_timeout),
        retries: t.retries,
        preflight_timeout: s(t.preflight_timeout),
        arm_retry_period: s(t.arm_retry_period),
        mode_timeout: s(t.mode_timeout),
        arm_timeout: s(t.arm_timeout),
        takeoff_timeout: s(t.takeoff_timeout),
        launch_timeout: s(t.launch_timeout),
        landing_timeout: s(t.landing_timeout),
        failsafe_text_window: s(t.failsafe_text_window),
        decision_grid: t.decision_grid,
    }
}

/// The first decision time at or after `now`: `now` itself, or the next point of the
/// decision grid ([`Timing::decision_grid`]).
fn first_decision(now: Instant, grid: Option<(Instant, Duration)>, period: Duration) -> Instant {
    let Some((epoch, offset)) = grid else { return now };
    let p = period.as_nanos().max(1);
    let start = epoch + offset;
    let since = now.saturating_duration_since(start).as_nanos();
    let k = since.div_ceil(p);
    start + Duration::from_nanos((k * p).min(u64::MAX as u128) as u64)
}

/// The supervisor's view of the run at `now`.
fn ctx_of<'a>(now: Instant, start: Instant, stage: Stage, timing: &'a Timing, cfg: &'a FlightConfig) -> Ctx<'a> {
    Ctx {
        now,
        t: now.duration_since(start).as_secs_f64() * cfg.time_scale,
        timing,
        time_scale: cfg.time_scale,
        mission: &cfg.mission,
        launching: matches!(stage, Stage::Launch | Stage::Episode),
    }
}

/// The most frames one wake of the event loop handles before it looks at its timers again:
/// at 17 frames per vehicle per second, 1000 vehicles queue about 17 frames a millisecond
/// (43 at the bundled SITL's default rates).
pub const FRAME_BATCH: usize = 256;

/// The most position targets one wake of the event loop encodes and queues.
pub const POSITION_TARGETS_PER_WAKE: usize = 32;

/// What woke the event loop besides a frame or the shutdown.
enum Wake {
    Tick(Instant),
    Answer(Option<Answer>),
    FallbackAnswer(Option<Answer>),
    Deadline,
}

/// Whom a pending decision waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Awaiting {
    Policy,
    /// The policy's answer is in (or given up on) and some agents have no usable decision:
    /// the fallback's answer is awaited for them.
    Fallback,
}

/// A decision asked and not yet taken.
struct Pending {
    tick: usize,
    /// Wall-clock time it was asked (its latency in the report).
    asked: std::time::Instant,
    /// When the policy (or the fallback) is given up on.
    deadline_at: Instant,
    awaiting: Awaiting,
    world: Arc<World>,
    /// Every agent's waypoint when the decision was asked.
    previous: Vec<Option<Point>>,
    /// The primary's decisions, once it answered (or its faults).
    decisions: Vec<Decision>,
    graph: Option<Arc<bridging::Graph>>,
    /// Whether every target was joined, and the share of target pairs connected, once known.
    linked: Option<(bool, f64)>,
    /// Whether the fallback's worker computes this decision too (it was free when asked).
    fallback_asked: bool,
    /// The fallback's answer, once in.
    fallback: Option<Answer>,
}

/// A decision taken: what the loop records of it.
#[derive(Debug, Clone, Copy)]
struct Taken {
    tick: usize,
    /// Every target joined to every other through relaying agents.
    linked: bool,
    /// The share of target pairs connected.
    pairs_connected: f64,
}

struct Hub {
    cfg: FlightConfig,
    /// `cfg.timing` scaled to the run's clock.
    timing: Timing,
    vehicles: Vec<Vehicle>,
    index: HashMap<(usize, u8), usize>,
    /// Vehicle index of agent `i`, of target `k`.
    agents: Vec<usize>,
    targets: Vec<usize>,
    /// The bands' horizontal separation, when the mission has bands.
    separation: Option<separation::Separation>,
    /// Waypoints held back to keep the separation.
    held_back: usize,
    counters: Vec<Counters>,
    enc: Encoder,
    start: Instant,
    stage: Stage,
    /// The MAVLink network of each link (the network of the vehicles on it): which tlog its
    /// frames go to.
    link_network: Vec<u16>,
    journal: Journal,
    primary: Worker,
    /// Decides for the agents the policy gave nothing usable for (off the event loop too).
    fallback: Worker,
    /// How long the policy may take for one decision (and the fallback, after it).
    deadline: Duration,
    pending: Option<Pending>,
    /// Agent-decisions taken from the fallback (or held), by fault.
    fallbacks: Vec<(usize, PolicyFault)>,
    deadline_missed: usize,
    decision_latency: Vec<Duration>,
    /// Agents' and targets' map positions per decision (for the report's figure).
    trajectory: Vec<(Vec<Point>, Vec<Point>, bool)>,
    /// Time from a frame's arrival at its link to its handling here.
    lag: latency::Histogram,
    /// How long the loop's handlers held it, by what woke it.
    busy: latency::Busy,
    /// Agents (vehicle indices) whose position target is still to be sent.
    outbox: std::collections::VecDeque<usize>,
}

impl Hub {
    fn t(&self, now: Instant) -> f64 {
        now.duration_since(self.start).as_secs_f64() * self.cfg.time_scale
    }

    fn ctx(&self, now: Instant) -> Ctx<'_> {
        ctx_of(now, self.start, self.stage, &self.timing, &self.cfg)
    }

    fn send(&mut self, link: usize, to: Option<u8>, msg: &MavMessage) {
        let bytes = self.enc.encode(msg);
        self.journal.frame(self.network_of(link), &bytes);
        self.cfg.links[link].send(to, bytes);
    }

    fn network_of(&self, link: usize) -> u16 {
        self.link_network.get(link).copied().unwrap_or(0)
    }

    /// Sends what the supervisor asked for vehicle `v`.
    fn apply(&mut self, v: usize, requests: Vec<Request>, now: Instant) {
        let (link, sysid) = (self.vehicles[v].link, self.vehicles[v].id.sysid);
        for r in requests {
            match r {
                Request::Command(command, params) => {
                    let s = self.vehicles[v].cmd.start(command, params, now, self.timing.ack_timeout);
                    self.send(link, Some(sysid), &mav::command_long(sysid, s.command, s.confirmation, s.params));
                }
                Request::Streams => {
                    // REQUEST_DATA_STREAM first, for older firmware that knows only it; then
                    // SET_MESSAGE_INTERVAL per message, which ArduPilot applies over the
                    // stream's rate (the last request for a message wins): the rates the
                    // controller reads at, and the streams it never reads stopped (-1), unless
                    // a `--forward` ground station may be showing them.
                    self.send(link, Some(sysid), &mav::request_data_stream(sysid, MavDataStream::MAV_DATA_STREAM_POSITION, 10));
                    self.send(link, Some(sysid), &mav::request_data_stream(sysid, MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS, 2));
                    let stopped: &[u32] = if self.cfg.forwards.is_empty() { &supervisor::STREAMS_UNREAD } else { &[] };
                    let intervals = supervisor::STREAMS_READ.iter().map(|&(id, hz)| (id, 1e6 / hz)).chain(stopped.iter().map(|&id| (id, -1.0)));
                    for (msg_id, interval_us) in intervals {
                        let m = mav::command_long(sysid, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 0, [msg_id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0]);
                        self.send(link, Some(sysid), &m);
                    }
                }
                Request::ReadParams => {
                    for name in GCS_PARAMS {
                        self.send(link, Some(sysid), &mav::param_request_read(sysid, name));
                    }
                }
            }
        }
    }

    fn on_event(&mut self, ev: LinkEvent) {
        self.lag.record(Instant::now().saturating_duration_since(ev.at));
        if ev.link >= self.cfg.links.len() {
            self.from_forward(ev);
            return;
        }
        self.journal.frame(self.network_of(ev.link), &ev.inbound.raw);
        let Ok(sysid) = u8::try_from(ev.inbound.header.system_id) else { return };
        let Some(&v) = self.index.get(&(ev.link, sysid)) else { return };
        for f in &self.cfg.forwards {
            f.send(None, ev.inbound.raw.clone());
        }
        let now = ev.at;
        let t = self.t(now);
        let gcs = (self.cfg.mission.gcs_sysid, self.cfg.mission.gcs_compid);
        let in_progress_wait = self.timing.ack_timeout * 3;
        let veh = &mut self.vehicles[v];
        if ev.inbound.header.component_id == 1 {
            veh.tel.downlink.observe(ev.inbound.header.sequence);
        }
        match &ev.inbound.message {
            MavMessage::COMMAND_ACK(ack) if ev.inbound.header.component_id == 1 => {
                if !veh.cmd.on_ack(ack, gcs, now, in_progress_wait) {
                    tracing::debug!(vehicle = %veh.id, command = ?ack.command, "COMMAND_ACK for nothing pending here: ignored");
                }
                veh.tel.heard = Some(now);
            }
            MavMessage::GLOBAL_POSITION_INT(p) => {
                if let Some(old) = veh.tel.boot_ms {
                    if p.time_boot_ms.saturating_add(5000) < old {
                        let msg = format!("t={t:.1}s: its boot clock went back ({} ms -> {} ms): the autopilot rebooted", old, p.time_boot_ms);
                        tracing::warn!(vehicle = %veh.id, "{msg}");
                        veh.event(msg);
                        veh.streams_requested = None;
                        veh.params_requested = false;
                        veh.rebooted = true;
                    }
                }
                veh.ingest(ev.inbound.header.component_id, &ev.inbound.message, now, t);
            }
            m => veh.ingest(ev.inbound.header.component_id, m, now, t),
        }
    }

    /// A frame from a `--forward` ground station: to the vehicle it is for (every vehicle
    /// with that system id, on its own link), or to every link when it names none.
    fn from_forward(&mut self, ev: LinkEvent) {
        let target = ev.inbound.message.target_system_id().filter(|&t| t != 0);
        match target {
            Some(t) => {
                let mut links: Vec<usize> = self.vehicles.iter().filter(|v| v.id.sysid == t).map(|v| v.link).collect();
                links.dedup();
                for l in links {
                    self.journal.frame(self.network_of(l), &ev.inbound.raw);
                    self.cfg.links[l].send(Some(t), ev.inbound.raw.clone());
                }
            }
            None => {
                for l in 0..self.cfg.links.len() {
                    self.journal.frame(self.network_of(l), &ev.inbound.raw);
                    self.cfg.links[l].send(None, ev.inbound.raw.clone());
                }
            }
        }
    }

    /// Retries and timeouts of pending commands.
    fn pump_commands(&mut self, now: Instant) {
        for v in 0..self.vehicles.len() {
            match self.vehicles[v].cmd.pump(now, self.timing.retries, self.timing.ack_timeout) {
                Ok(None) => {}
                Ok(Some(s)) => {
                    let (link, sysid) = (self.vehicles[v].link, self.vehicles[v].id.sysid);
                    self.send(link, Some(sysid), &mav::command_long(sysid, s.command, s.confirmation, s.params));
                }
                Err(tries) => {
                    let veh = &mut self.vehicles[v];
                    let command = veh.cmd.outcome.as_ref().map(|o| o.0);
                    let msg = format!("{command:?}: no COMMAND_ACK after {tries} tries").replace("Some(", "").replace(')', "");
                    tracing::warn!(vehicle = %veh.id, "{msg}");
                    veh.event(msg);
                }
            }
        }
    }

    fn supervise(&mut self, now: Instant) {
        for v in 0..self.vehicles.len() {
            self.with_ctx(v, now, |cx, veh, out| out.extend(cx.step(veh)));
        }
    }

    /// Runs `f` with the supervisor's context on vehicle `v`, then sends what it asked for.
    fn with_ctx<R>(&mut self, v: usize, now: Instant, f: impl FnOnce(&Ctx<'_>, &mut Vehicle, &mut Vec<Request>) -> R) -> R {
        // The context borrows the timing and the mission, the vehicle is borrowed apart.
        let cx = ctx_of(now, self.start, self.stage, &self.timing, &self.cfg);
        let mut out = Vec::new();
        let r = f(&cx, &mut self.vehicles[v], &mut out);
        self.apply(v, out, now);
        r
    }

    fn begin_end(&mut self, now: Instant, reason: &str, report: &mut FlightReport) {
        report.end_reason = reason.to_string();
        self.stage = Stage::End;
        // A decision still being computed is not taken: the end action comes first.
        if let Some(p) = self.pending.take() {
            tracing::debug!(tick = p.tick, "the run ends while decision {} is computed: it is not taken", p.tick);
        }
        for &v in &self.agents.clone() {
            self.with_ctx(v, now, |cx, veh, out| cx.begin_end(veh, out));
        }
    }

    /// True when every agent that is awaited is down.
    fn end_step(&mut self, now: Instant) -> bool {
        let mut done = true;
        for &v in &self.agents.clone() {
            done &= self.with_ctx(v, now, |cx, veh, out| cx.end_step(veh, out));
        }
        done
    }

    /// Agents brought down after a failed launch, while the others fly on.
    fn bring_down_failed(&mut self, now: Instant) {
        for &v in &self.agents.clone() {
            if self.vehicles[v].phase == Phase::Ending {
                self.with_ctx(v, now, |cx, veh, out| cx.end_step(veh, out));
            }
        }
    }

    /// The GCS heartbeat period now (mission time): faster while an agent's link is lossy, so
    /// that loss alone does not trip its GCS failsafe ([`supervisor::heartbeat_period`]).
    fn heartbeat_period(&self) -> Duration {
        let worst = self
            .agents
            .iter()
            .map(|&v| &self.vehicles[v])
            .filter(|v| !matches!(v.phase, Phase::Released(_) | Phase::Landed))
            .map(|v| v.tel.downlink.loss)
            .fold(0.0, f64::max);
        supervisor::heartbeat_period(self.cfg.timing.heartbeat_period, worst, supervisor::FS_GCS_TIMEOUT_DEFAULT)
    }

    fn gcs_heartbeat(&mut self) {
        for l in 0..self.cfg.links.len() {
            self.send(l, None, &mav::gcs_heartbeat());
        }
    }

    /// Queues every relaying agent's position target (a resend supersedes what is still
    /// queued). They go out [`POSITION_TARGETS_PER_WAKE`] at a time between the loop's other
    /// wakes ([`Hub::send_queued_waypoints`]): encoding a thousand frames at once would hold
    /// the loop for milliseconds.
    fn send_waypoints(&mut self) {
        self.outbox.clear();
        self.outbox.extend(self.agents.iter().copied().filter(|&v| self.vehicles[v].phase == Phase::Relaying && self.vehicles[v].waypoint.is_some()));
    }

    /// Sends up to `at_most` of the queued position targets, each with its agent's waypoint
    /// as it is now (an agent no longer relaying is skipped).
    fn send_queued_waypoints(&mut self, at_most: usize) {
        let ms = self.start.elapsed().as_millis() as u32;
        for _ in 0..at_most {
            let Some(v) = self.outbox.pop_front() else { break };
            let veh = &self.vehicles[v];
            if veh.phase != Phase::Relaying {
                continue;
            }
            let Some(wp) = veh.waypoint else { continue };
            let Role::Agent(i) = veh.role else { continue };
            let g = self.cfg.mission.frame.map_to_geo(wp, 0.0);
            let alt = self.cfg.mission.agents[i].altitude_m as f32;
            let (link, sysid) = (veh.link, veh.id.sysid);
            self.send(link, Some(sysid), &mav::position_target(sysid, ms, g.lat, g.lon, alt));
        }
    }

    fn count(&self, p: impl Fn(&Phase) -> bool) -> usize {
        self.agents.iter().filter(|&&v| p(&self.vehicles[v].phase)).count()
    }

    /// Preflight: what is missing, and whether the GCS failsafe would see this controller.
    fn preflight_gaps(&self, now: Instant) -> Vec<String> {
        let cx = self.ctx(now);
        self.vehicles
            .iter()
            .filter(|v| v.phase != Phase::Ready)
            .map(|v| {
                let mut why = cx.not_ready(v).unwrap_or_else(|| "not ready".into());
                let refused = self.cfg.links.get(v.link).map_or(0, |l| l.stats.rejected_signing_by_sysid[v.id.sysid as usize].load(Relaxed));
                if v.tel.heard.is_none() && refused > 0 {
                    why = format!("never heard: {refused} frames claiming it refused by signing ({})", self.signing_reasons(v.link));
                }
                format!("{} ({why})", v.id)
            })
            .collect()
    }

    /// The signing refusals of link `link`, as "N unsigned, M bad_signature" (wrong key?).
    fn signing_reasons(&self, link: usize) -> String {
        let Some(l) = self.cfg.links.get(link) else { return String::new() };
        let parts: Vec<String> = Rejection::ALL
            .iter()
            .filter_map(|r| {
                let n = l.stats.rejected_signing[r.index()].load(Relaxed);
                (n > 0).then(|| format!("{n} {}", r.name()))
            })
            .collect();
        let hint = if l.stats.rejected_signing[Rejection::BadSignature.index()].load(Relaxed) > 0 {
            ": a bad signature means another key"
        } else if l.stats.rejected_signing[Rejection::Unsigned.index()].load(Relaxed) > 0 {
            ": is signing set up on the vehicle?"
        } else {
            ""
        };
        format!("on {}: {}{hint}", l.name, parts.join(", "))
    }

    /// Agents whose GCS failsafe would not see this controller (first), and agents that did
    /// not report the parameters to tell (second).
    fn gcs_failsafe_problems(&self) -> (Vec<String>, Vec<String>) {
        let gcs = self.cfg.mission.gcs_sysid as f32;
        let mut problems = Vec::new();
        let mut unknown = Vec::new();
        for &v in &self.agents {
            let veh = &self.vehicles[v];
            let p = &veh.tel.params;
            let fs = p.get("FS_GCS_ENABLE").copied();
            let my_gcs = p.get("MAV_GCS_SYSID").or_else(|| p.get("SYSID_MYGCS")).copied();
            match (fs, my_gcs) {
                (Some(fs), Some(id)) if fs != 0.0 && id != gcs => problems.push(format!(
                    "{}: FS_GCS_ENABLE={fs} but its GCS sysid (MAV_GCS_SYSID/SYSID_MYGCS) is {id}, not this controller's {gcs}: its GCS failsafe would not see this controller",
                    veh.id
                )),
                (Some(_), Some(_)) => {}
                _ => unknown.push(format!("{}: did not report FS_GCS_ENABLE and MAV_GCS_SYSID/SYSID_MYGCS: cannot tell whether its GCS failsafe sees this controller", veh.id)),
            }
        }
        (problems, unknown)
    }

    /// Shows `line` to the live view and hands it to the journal.
    fn write_decision(&mut self, line: DecisionLine) {
        if let Some(view) = self.cfg.view.as_mut() {
            view.on_decision(&line);
        }
        self.journal.decision(line);
    }

    /// Hands the live view (if any) a snapshot when one is due, or now when `force`d.
    fn publish_view(&mut self, now: Instant, force: bool) {
        let t = self.t(now);
        if let Some(view) = self.cfg.view.as_mut() {
            view.publish_flight(now, force, t, self.stage.name(), &self.cfg.mission, &self.vehicles, self.cfg.time_scale, self.cfg.timing.max_position_age);
        }
    }

    /// Asks decision `tick`: the world is snapshot and handed to the policy's worker. Returns
    /// the decision when it is taken at once (no world to decide on, or nobody free to compute
    /// it), `None` when its answer is awaited.
    fn begin_decision(&mut self, now: Instant, tick: usize) -> Option<Taken> {
        let mission = &self.cfg.mission;
        let world = match decision::snapshot(mission, &self.vehicles, &self.agents, &self.targets, tick, now, self.timing.max_position_age) {
            Ok(w) => Arc::new(w),
            Err(decision::NoWorld::TargetUnknown(k)) => {
                let why = format!("target T{}'s position is unknown or too old: agents hold", k + 1);
                tracing::warn!(tick, "{why}");
                let line = DecisionLine { tick, t: self.t(now), linked: false, pairs_connected: 0.0, targets: None, agents: Vec::new(), fallbacks: 0, held_back: 0, skipped: Some(why) };
                self.write_decision(line);
                return Some(Taken { tick, linked: false, pairs_connected: 0.0 });
            }
        };
        let previous: Vec<Option<Point>> = self.agents.iter().map(|&v| self.vehicles[v].waypoint).collect();
        // A diagnostic switch (training/README, "Flight against the task model"): with
        // SWARMCTL_DECIDE_ON_WAYPOINTS=1 the policy decides on the grid the task model's
        // agents stand on, each agent at the waypoint it has (nearly) reached; the coverage
        // stays that of the measured positions. Off by default.
        let (seen, measured) = if std::env::var_os("SWARMCTL_DECIDE_ON_WAYPOINTS").is_some_and(|v| v == "1") {
            (Arc::new(decision::on_waypoints(&world, &previous, mission.task.step)), Some(world.clone()))
        } else {
            (world.clone(), None)
        };
        let mut p = Pending {
            tick,
            asked: std::time::Instant::now(),
            deadline_at: now + self.deadline,
            awaiting: Awaiting::Policy,
            world: world.clone(),
            previous,
            decisions: Vec::new(),
            graph: None,
            linked: None,
            fallback_asked: false,
            fallback: None,
        };
        p.fallback_asked = self.fallback.start(Job { tick, world: seen.clone(), graph: None, measured: measured.clone() });
        if !p.fallback_asked {
            tracing::debug!(tick, "the fallback is still computing an earlier decision: not asked for this one");
        }
        if self.primary.start(Job { tick, world: seen, graph: None, measured }) {
            self.pending = Some(p);
            return None;
        }
        let fault = match self.primary.lost() {
            Some(why) => PolicyFault::Failed(why.to_string()),
            None => {
                self.deadline_missed += 1;
                tracing::warn!(tick, "the policy is still computing an earlier decision: the fallback decides");
                PolicyFault::Deadline
            }
        };
        p.decisions = vec![Err(fault); p.world.agents.len()];
        self.fall_back(p, now)
    }

    /// The policy's answer (`None`: it panicked). A late answer (of a decision the fallback
    /// already took) is discarded.
    fn on_answer(&mut self, answer: Option<Answer>, now: Instant) -> Option<Taken> {
        let Some(mut p) = self.pending.take_if(|p| p.awaiting == Awaiting::Policy && answer.as_ref().is_none_or(|a| a.tick == p.tick)) else {
            if let Some(a) = answer {
                tracing::debug!(tick = a.tick, "the late answer of decision {} discarded", a.tick);
            }
            return None;
        };
        match answer {
            Some(a) => {
                p.decisions = a.decisions;
                p.graph = Some(a.graph);
                p.linked = Some((a.linked, a.pairs_connected));
            }
            None => {
                let why = self.primary.lost().unwrap_or("the policy failed").to_string();
                tracing::warn!(tick = p.tick, "{why}: the fallback decides from now on");
                p.decisions = vec![Err(PolicyFault::Failed(why)); p.world.agents.len()];
            }
        }
        self.fall_back(p, now)
    }

    /// The pending decision's deadline passed: the policy's goes to the fallback; when the
    /// fallback's passes too, the agents it was computing for hold.
    fn on_deadline(&mut self, now: Instant) -> Option<Taken> {
        let mut p = self.pending.take()?;
        match p.awaiting {
            Awaiting::Policy => {
                self.deadline_missed += 1;
                tracing::warn!(tick = p.tick, "the policy missed its deadline of {:.0} ms: the fallback decides", self.deadline.as_secs_f64() * 1e3);
                p.decisions = vec![Err(PolicyFault::Deadline); p.world.agents.len()];
                self.fall_back(p, now)
            }
            Awaiting::Fallback => {
                tracing::warn!(tick = p.tick, "the fallback missed its deadline too: the agents it decides for hold");
                Some(self.conclude(p, now))
            }
        }
    }

    /// Decision `p` with the policy's decisions in: taken at once when every active agent
    /// has a usable one or the fallback's answer is in; otherwise the fallback's answer is
    /// awaited (another half period at most), or, when the fallback is not computing this
    /// decision, the agents without a decision hold.
    fn fall_back(&mut self, mut p: Pending, now: Instant) -> Option<Taken> {
        let needs = p.decisions.iter().enumerate().any(|(i, d)| d.is_err() && p.world.active[i]);
        if !needs || p.fallback.is_some() {
            return Some(self.conclude(p, now));
        }
        if p.fallback_asked {
            p.awaiting = Awaiting::Fallback;
            p.deadline_at = now + self.deadline;
            self.pending = Some(p);
            return None;
        }
        let why = self.fallback.lost().unwrap_or("it was still computing an earlier decision");
        tracing::warn!(tick = p.tick, "the fallback has no answer ({why}): the agents without a decision hold");
        Some(self.conclude(p, now))
    }

    /// The fallback's answer (`None`: it panicked). Kept with its decision until the
    /// policy's answer (or deadline) says whether it is needed; taken at once when it was
    /// awaited. One for no decision pending (already taken) is discarded.
    fn on_fallback_answer(&mut self, answer: Option<Answer>, now: Instant) -> Option<Taken> {
        let Some(p) = self.pending.as_mut().filter(|p| p.fallback_asked && answer.as_ref().is_none_or(|a| a.tick == p.tick)) else {
            if let Some(a) = answer {
                tracing::debug!(tick = a.tick, "the fallback's answer of decision {}, taken already, discarded", a.tick);
            }
            return None;
        };
        match answer {
            Some(a) => p.fallback = Some(a),
            None => {
                tracing::warn!(tick = p.tick, "the fallback panicked: agents without a decision hold from now on");
                p.fallback_asked = false;
            }
        }
        if p.awaiting == Awaiting::Fallback {
            let p = self.pending.take().expect("pending");
            return Some(self.conclude(p, now));
        }
        None
    }

    /// Takes decision `p`: the fallback's decisions for the agents without a usable one
    /// (holding when it gave none, as [`bridging::policy::WithFallback::repair`] does),
    /// waypoints, the decisions log, the view, and the position targets sent; waypoints that
    /// would break a band's separation are held back ([`separation`]).
    fn conclude(&mut self, mut p: Pending, now: Instant) -> Taken {
        let world = p.world.clone();
        let n = world.agents.len();
        let mut scratch = None;
        if let Some(a) = p.fallback.take() {
            if p.graph.is_none() {
                p.linked = Some((a.linked, a.pairs_connected));
                p.graph = Some(a.graph);
            }
            scratch = Some(a.decisions);
        }
        // Neither worker answered: the graph was never built, and it is not built here.
        let (linked, pairs_connected) = p.linked.unwrap_or((false, 0.0));
        let mut fell_back = Vec::new();
        for (i, d) in p.decisions.iter_mut().enumerate() {
            if let Err(fault) = d {
                if world.active[i] {
                    self.fallbacks.push((i, fault.clone()));
                    fell_back.push(i);
                }
                *d = match scratch.as_ref().and_then(|s| s.get(i)) {
                    Some(Ok(a)) => Ok(*a),
                    _ => Ok(Action::HOLD),
                };
            }
        }
        let mut actions: Vec<Action> = p.decisions.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
        let mission = &self.cfg.mission;
        let mut waypoints = decision::waypoints(&mission.task, &mission.geofence, &world, &p.previous, &actions);
        let held = match &self.separation {
            Some(sep) => {
                let holds = decision::waypoints(&mission.task, &mission.geofence, &world, &p.previous, &vec![Action::HOLD; n]);
                sep.hold_back(&holds, &mut waypoints)
            }
            None => Vec::new(),
        };
        for &i in &held {
            // The agent holds: that is the action it flies, and the one its neighbours see.
            actions[i] = Action::HOLD;
        }
        if !held.is_empty() {
            tracing::debug!(tick = p.tick, held = held.len(), "waypoints held back to keep the bands' horizontal separation");
        }
        self.held_back += held.len();
        let mut line = DecisionLine {
            tick: p.tick,
            t: self.t(now),
            linked,
            pairs_connected,
            targets: Some(world.targets.iter().map(|t| [t.x, t.y]).collect()),
            agents: Vec::with_capacity(n),
            fallbacks: fell_back.len(),
            held_back: held.len(),
            skipped: None,
        };
        for (i, &v) in self.agents.iter().enumerate() {
            let wp = waypoints[i];
            let veh = &mut self.vehicles[v];
            if let Some(next) = wp {
                veh.waypoint = Some(next);
                veh.last_action = actions[i];
                self.counters[v].relaying_decisions += 1;
            }
            let pos = world.agents[i];
            line.agents.push(AgentLine {
                sysid: veh.id.sysid,
                network: veh.id.network,
                active: world.active[i],
                phase: veh.phase.clone(),
                pos: [pos.x, pos.y],
                action: actions[i].index(),
                waypoint: wp.map(|w| [w.x, w.y]),
                fallback: fell_back.binary_search(&i).is_ok(),
                held_back: held.binary_search(&i).is_ok(),
            });
        }
        self.write_decision(line);
        self.trajectory.push((world.agents.clone(), world.targets.clone(), linked));
        self.send_waypoints();
        self.decision_latency.push(p.asked.elapsed());
        Taken { tick: p.tick, linked, pairs_connected }
    }
}

/// Flies the mission until the episode ends, `max_duration` passes or `shutdown` resolves.
pub async fn fly(mut cfg: FlightConfig, mut events: mpsc::Receiver<LinkEvent>, shutdown: impl Future<Output = ()>) -> FlightReport {
    let now = Instant::now();
    let mission = cfg.mission.clone();
    let mut vehicles = Vec::new();
    let mut index = HashMap::new();
    let mut agents = Vec::new();
    for (i, a) in mission.agents.iter().enumerate() {
        index.insert((cfg.agent_links[i], a.id.sysid), vehicles.len());
        agents.push(vehicles.len());
        vehicles.push(Vehicle::new(a.id, cfg.agent_links[i], Role::Agent(i), now));
    }
    let mut targets = Vec::with_capacity(mission.targets.len());
    for (k, tn) in mission.targets.iter().enumerate() {
        // A config without a link for a target reaches it on the first one (the caller's
        // mistake, which then shows as that target never heard).
        let link = cfg.target_links.get(k).copied().unwrap_or(0);
        index.insert((link, tn.id.sysid), vehicles.len());
        targets.push(vehicles.len());
        vehicles.push(Vehicle::new(tn.id, link, Role::Target(k), now));
    }
    let mut primary = std::mem::replace(&mut cfg.policy, Box::new(bridging::policy::Hold));
    let mut fallback: Box<dyn bridging::Policy> = cfg.fallback.take().unwrap_or_else(|| Box::new(bridging::policy::Hold));
    primary.reset(mission.target_seed);
    fallback.reset(mission.target_seed);
    let policy_name = primary.name();
    let task = Arc::new(mission.task.clone());
    // Each link's network: that of the vehicles reached on it (one network per link).
    let mut link_network = vec![0u16; cfg.links.len()];
    for (i, a) in mission.agents.iter().enumerate() {
        link_network[cfg.agent_links[i]] = a.id.network;
    }
    for (k, t) in mission.targets.iter().enumerate() {
        if let Some(l) = cfg.target_links.get(k).and_then(|&l| link_network.get_mut(l)) {
            *l = t.id.network;
        }
    }
    let journal = Journal::start(std::mem::replace(&mut cfg.tlog, crate::tlog::Tlog::disabled()), cfg.decisions.take());
    let enc = Encoder::new(mission.gcs_sysid, mission.gcs_compid, cfg.signing.as_ref());
    let mut report = FlightReport {
        mission: mission.name.clone(),
        policy: policy_name,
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
    };
    let timing = scaled(&cfg.timing, cfg.time_scale);
    let counters = vec![Counters::default(); vehicles.len()];
    let decision_period = mission.decision_period.div_f64(cfg.time_scale.max(1e-6));
    let mut hub = Hub {
        cfg,
        timing: timing.clone(),
        vehicles,
        index,
        agents,
        targets,
        separation: separation::Separation::of(&mission),
        held_back: 0,
        counters,
        enc,
        start: now,
        stage: Stage::Preflight,
        link_network,
        journal,
        primary: Worker::new(primary, task.clone()),
        fallback: Worker::new(fallback, task),
        deadline: decision_period / 2,
        pending: None,
        fallbacks: Vec::new(),
        deadline_missed: 0,
        decision_latency: Vec::new(),
        trajectory: Vec::new(),
        lag: latency::Histogram::default(),
        busy: latency::Busy::default(),
        outbox: std::collections::VecDeque::new(),
    };
    let mut ticker = tokio::time::interval(timing.supervisor_period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // The pending decision's deadline; re-armed whenever that deadline changes.
    let deadline_timer = tokio::time::sleep_until(now);
    tokio::pin!(deadline_timer);
    let mut armed: Option<Instant> = None;
    let max_end = hub.cfg.max_duration.map(|d| now + d.div_f64(hub.cfg.time_scale.max(1e-6)));
    let min_agents = mission.supervision.min_agents;
    tokio::pin!(shutdown);

    let mut next_heartbeat = now;
    let mut next_resend = now;
    let mut next_decision = now;
    let mut tick = 0usize;
    let mut last_linked = None;
    // The sum over decisions of the share of target pairs connected.
    let mut pairs_connected = 0.0f64;
    let mut end_started = now;
    let mut launch_started = now;
    let mut last_status = String::new();
    let mut links_closed = false;
    let mut outbox_first = false;
    loop {
        let due = hub.pending.as_ref().map(|p| p.deadline_at);
        if due != armed {
            if let Some(at) = due {
                deadline_timer.as_mut().reset(at);
            }
            armed = due;
        }
        // Biased, so that one instant's wakes are taken in one order on every run (an
        // unbiased select picks at random and a lockstep flight would not replay): the
        // shutdown, the answers, the deadline and the tick first (each at most once per
        // wake-up of its own); then frames and queued waypoints take turns, so that neither
        // a flood of telemetry nor a long outbox holds the other off.
        let wake = tokio::select! {
            biased;
            _ = &mut shutdown, if hub.stage != Stage::End && !report.interrupted => {
                report.interrupted = true;
                let now = Instant::now();
                hub.begin_end(now, "interrupted", &mut report);
                end_started = now;
                continue;
            }
            answer = hub.primary.finished(), if hub.primary.is_running() => Wake::Answer(answer),
            answer = hub.fallback.finished(), if hub.fallback.is_running() => Wake::FallbackAnswer(answer),
            _ = &mut deadline_timer, if armed.is_some() => Wake::Deadline,
            at = ticker.tick() => Wake::Tick(at),
            _ = std::future::ready(()), if !hub.outbox.is_empty() && outbox_first => {
                let started = std::time::Instant::now();
                hub.send_queued_waypoints(POSITION_TARGETS_PER_WAKE);
                hub.busy.sends.record(started.elapsed());
                outbox_first = false;
                continue;
            }
            ev = events.recv(), if !links_closed => {
                let started = std::time::Instant::now();
                outbox_first = true;
                match ev {
                    Some(ev) => {
                        hub.on_event(ev);
                        // What the links queued meanwhile, in the same wake (bounded, so
                        // that ticks are not held off).
                        for _ in 1..FRAME_BATCH {
                            let Ok(ev) = events.try_recv() else { break };
                            hub.on_event(ev);
                        }
                        hub.busy.frames.record(started.elapsed());
                    }
                    None => {
                        links_closed = true;
                        if hub.stage != Stage::End {
                            report.failure = Some("every link closed".into());
                            let now = Instant::now();
                            hub.begin_end(now, "all links closed", &mut report);
                            end_started = now;
                        }
                    }
                }
                continue;
            }
            _ = std::future::ready(()), if !hub.outbox.is_empty() => {
                let started = std::time::Instant::now();
                hub.send_queued_waypoints(POSITION_TARGETS_PER_WAKE);
                hub.busy.sends.record(started.elapsed());
                outbox_first = false;
                continue;
            }
        };
        // What follows a decision taken: the view, the coverage, the end of the episode.
        macro_rules! decided {
            ($done:expr, $now:expr) => {
                if let Some(Taken { tick: t, linked, pairs_connected: share }) = $done {
                    hub.publish_view($now, true);
                    last_linked = Some(linked);
                    report.decisions = t;
                    if linked {
                        report.linked_decisions += 1;
                    }
                    pairs_connected += share;
                    next_resend = $now + timing.resend_period;
                    if t >= mission.task.episode_steps && hub.stage == Stage::Episode {
                        hub.begin_end($now, "episode complete", &mut report);
                        end_started = $now;
                    }
                }
            };
        }
        let started = std::time::Instant::now();
        let tick_at = match wake {
            Wake::Tick(at) => at,
            Wake::Answer(answer) => {
                let now = Instant::now();
                decided!(hub.on_answer(answer, now), now);
                hub.busy.decisions.record(started.elapsed());
                continue;
            }
            Wake::FallbackAnswer(answer) => {
                let now = Instant::now();
                decided!(hub.on_fallback_answer(answer, now), now);
                hub.busy.decisions.record(started.elapsed());
                continue;
            }
            Wake::Deadline => {
                armed = None;
                let now = Instant::now();
                decided!(hub.on_deadline(now), now);
                hub.busy.decisions.record(started.elapsed());
                continue;
            }
        };
        // Schedule on the tick's own instant, not on when the loop got to run: periodic
        // sends then keep their period exactly, however late a tick is served.
        let now = tick_at;
        if now >= next_heartbeat {
            hub.gcs_heartbeat();
            let period = hub.heartbeat_period();
            report.fastest_heartbeat_hz = report.fastest_heartbeat_hz.max(1.0 / period.as_secs_f64());
            next_heartbeat = advance(next_heartbeat, period.div_f64(hub.cfg.time_scale), now);
        }
        hub.pump_commands(now);
        hub.supervise(now);
        if hub.stage != Stage::End {
            hub.bring_down_failed(now);
            if max_end.is_some_and(|end| now >= end) {
                hub.begin_end(now, "max duration reached", &mut report);
                end_started = now;
            }
        }
        match hub.stage {
            Stage::Preflight => {
                // Only the vehicles' phases on every tick: what is missing is worded (a string
                // per vehicle) only when the preflight times out.
                let mut go = hub.vehicles.iter().all(|v| v.phase == Phase::Ready);
                if !go && now.duration_since(hub.start) > timing.preflight_timeout {
                    let gaps = hub.preflight_gaps(now);
                    let agents_ok = hub.count(|p| *p == Phase::Ready);
                    let targets_ok = hub.targets.iter().filter(|&&v| hub.vehicles[v].phase == Phase::Ready).count();
                    if hub.cfg.allow_missing && agents_ok > 0 && targets_ok == hub.targets.len() {
                        tracing::warn!("flying without: {}", gaps.join(", "));
                        go = true;
                    } else {
                        let why = format!("not ready after {:.0} s: {}", hub.cfg.timing.preflight_timeout.as_secs_f64(), gaps.join(", "));
                        report.preflight_error = Some(why);
                        hub.begin_end(now, "preflight refused", &mut report);
                        end_started = now;
                    }
                }
                if go {
                    let (problems, unknown) = hub.gcs_failsafe_problems();
                    let waited = now.duration_since(hub.start) > timing.heartbeat_period;
                    let refuse = mission.supervision.refuse_unseen_gcs;
                    if refuse && !problems.is_empty() {
                        report.preflight_error = Some(format!("GCS failsafe check (supervision.gcs_failsafe_check: refuse): {}", problems.join("; ")));
                        hub.begin_end(now, "preflight refused", &mut report);
                        end_started = now;
                    } else if refuse && !unknown.is_empty() && now.duration_since(hub.start) > timing.preflight_timeout {
                        report.preflight_error = Some(format!("GCS failsafe check (supervision.gcs_failsafe_check: refuse): {}", unknown.join("; ")));
                        hub.begin_end(now, "preflight refused", &mut report);
                        end_started = now;
                    } else if (unknown.is_empty() || waited) && !refuse || (refuse && unknown.is_empty()) {
                        for p in &problems {
                            tracing::warn!("{p}");
                        }
                        for p in &unknown {
                            tracing::debug!("{p}");
                        }
                        for &v in &hub.agents.clone() {
                            let id = hub.vehicles[v].id.to_string();
                            for p in problems.iter().filter(|p| p.starts_with(&id)) {
                                hub.vehicles[v].event(format!("preflight: {p}"));
                            }
                        }
                        hub.stage = Stage::Launch;
                        launch_started = now;
                    }
                }
            }
            Stage::Launch => {
                let launching = hub.count(|p| p.launching() || *p == Phase::Ready);
                let flying = hub.count(|p| *p == Phase::Relaying);
                if launching > 0 && now.duration_since(launch_started) > timing.launch_timeout {
                    for &v in &hub.agents.clone() {
                        if hub.vehicles[v].phase.launching() || hub.vehicles[v].phase == Phase::Ready {
                            let why = format!("the launch took over {:.0} s", hub.cfg.timing.launch_timeout.as_secs_f64());
                            hub.with_ctx(v, now, |cx, veh, out| cx.fail_launch(veh, why, out));
                        }
                    }
                } else if launching == 0 && flying >= min_agents {
                    tracing::info!(flying, "swarm airborne: episode starts");
                    hub.stage = Stage::Episode;
                    next_decision = first_decision(now, timing.decision_grid, decision_period);
                } else if launching == 0 {
                    let why = if flying == 0 { "no agent reached the swarm".to_string() } else { format!("too few agents reached the swarm ({flying} < supervision.min_agents {min_agents})") };
                    report.failure = Some(why.clone());
                    hub.begin_end(now, &why, &mut report);
                    end_started = now;
                }
            }
            Stage::Episode => {
                let in_swarm = hub.count(|p| p.in_swarm() || p.launching());
                if in_swarm < min_agents {
                    let why = format!("too few agents left in the swarm ({in_swarm} < supervision.min_agents {min_agents})");
                    report.failure = Some(why.clone());
                    hub.begin_end(now, &why, &mut report);
                    end_started = now;
                } else if now >= next_decision && hub.pending.is_none() && tick < mission.task.episode_steps {
                    tick += 1;
                    next_decision += decision_period;
                    decided!(hub.begin_decision(now, tick), now);
                } else if now >= next_resend {
                    hub.send_waypoints();
                    next_resend = advance(next_resend, timing.resend_period, now);
                }
            }
            Stage::End => {
                let done = hub.end_step(now);
                if done || now.duration_since(end_started) > timing.landing_timeout {
                    break;
                }
            }
        }
        let snap = status::Snapshot { tick, episode_steps: mission.task.episode_steps, linked: last_linked, covered: report.linked_decisions, targets: hub.targets.len(), stage: hub.stage.name() };
        let line = status::line(&snap, &hub.vehicles);
        if line != last_status {
            if let Some(f) = hub.cfg.status.as_mut() {
                f(&line);
            }
            last_status = line;
        }
        hub.publish_view(now, false);
        hub.busy.ticks.record(started.elapsed());
    }
    let now = Instant::now();
    hub.publish_view(now, true);
    if let Some(view) = hub.cfg.view.as_mut() {
        view.publish_end(now, &report.end_reason);
    }
    // The journal writes what is queued and flushes, off the event loop.
    let journal = std::mem::replace(&mut hub.journal, Journal::start(crate::tlog::Tlog::disabled(), None));
    let written = tokio::task::spawn_blocking(move || journal.finish()).await.unwrap_or_default();
    report.frames_logged = written.frames_logged;
    report.frames_dropped_from_log = written.frames_dropped;
    report.decisions_dropped_from_log = written.decisions_dropped;
    for why in &written.tlog_failures {
        tracing::warn!("tlog: {why}");
    }
    finish(hub, report, pairs_connected)
}

/// The report's figures at the end; `pairs_connected` is the sum over decisions of the share
/// of target pairs connected.
fn finish(mut hub: Hub, mut report: FlightReport, pairs_connected: f64) -> FlightReport {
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
            Phase::Released(Release::PilotOverride { mode }) => veh.reached_swarm && matches!(*mode, mav::copter_mode::RTL | mav::copter_mode::LAND | mav::copter_mode::SMART_RTL),
            Phase::Released(_) => veh.reached_swarm,
            _ => false,
        };
        if awaited {
            report.unconfirmed_landings.push(format!("{} ({}, last state {})", veh.id, veh.role_name(), veh.phase));
        }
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
    report.vehicles = hub.vehicles.iter().zip(&hub.counters).map(|(v, c)| record::vehicle_report(v, c)).collect();
    report
}

/// The next time of a periodic action due at `due`: one period on, or one period from `now`
/// if the loop fell more than a period behind.
fn advance(due: Instant, period: Duration, now: Instant) -> Instant {
    let next = due + period;
    if next <= now {
        now + period
    } else {
        next
    }
}

#[cfg(test)]
mod decision_grid_tests {
    use super::first_decision;
    use std::time::Duration;
    use tokio::time::Instant;

    #[test]
    fn without_a_grid_the_first_decision_is_now_and_with_one_the_next_grid_point() {
        let epoch = Instant::now();
        let p = Duration::from_secs(5);
        let off = Duration::from_millis(1_250);
        let now = epoch + Duration::from_millis(7_000);
        assert_eq!(first_decision(now, None, p), now);
        assert_eq!(first_decision(now, Some((epoch, off)), p), epoch + Duration::from_millis(11_250));
        // On a grid point: that point; before the grid starts: its first point.
        assert_eq!(first_decision(epoch + Duration::from_millis(6_250), Some((epoch, off)), p), epoch + Duration::from_millis(6_250));
        assert_eq!(first_decision(epoch, Some((epoch, off)), p), epoch + off);
    }
}

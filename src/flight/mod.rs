//! The flight controller behind `swarmctl fly` and `swarmctl sim`: a hub that owns every
//! vehicle's state, fed by link events and a fixed-rate tick.
//!
//! The run goes through four stages: **preflight** (every vehicle heard and ready), **launch**
//! (agents to GUIDED, armed, at their altitude), **episode** (a decision every period) and
//! **end** (every agent its end action, then the landings awaited). Per vehicle the work is
//! split along its concerns, one module each:
//!
//! * [`vehicle`]: the one lifecycle state of a vehicle and what it last reported;
//! * [`autopilot`]: what differs between ArduPilot and PX4 (modes, launch, texts,
//!   parameters), so that everything else is autopilot-neutral;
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
//! This module is the hub: [`fly`] is its event loop, one `match` over the [`Event`]s that
//! wake it (the shutdown, the workers' answers, the decision deadline, the tick, frames and
//! queued position targets), with one method per event. The hub routes frames to vehicles
//! (and to and from `--forward` ground stations), runs the stages ([`Stage`], each with its
//! own data) and turns the supervisor's requests into frames. The policy/fallback
//! arbitration is [`arbiter`], the preflight checks [`preflight`].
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

pub mod arbiter;
pub mod autopilot;
pub mod command;
pub mod config;
pub mod decision;
pub mod journal;
pub mod latency;
pub mod observer;
pub mod preflight;
pub mod record;
pub mod separation;
pub mod status;
pub mod supervisor;
pub mod vehicle;
pub mod worker;

pub use config::{landing_time_for, FlightConfig, StatusSink, Timing};
pub use decision::{plan_tick, TickPlan};
pub use observer::{Moment, Observer};
pub use record::{FlightReport, LinkReport, VehicleReport};
pub use vehicle::{Phase, Release, Suspension};

use crate::link::LinkEvent;
use crate::mav::{self, Encoder};
use arbiter::{Pending, Taken};
use bridging::{Point, PolicyFault};
use journal::Journal;
use mavlink::dialects::ardupilotmega::*;
use mavlink::Message;
use record::{Counters, DecisionLine};
use std::future::Future;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::time::Duration;
use supervisor::{Ctx, Request};
use tokio::sync::mpsc;
use tokio::time::Instant;
use vehicle::{Role, Vehicle};
use worker::{Answer, Worker};

/// The stage of the whole run, with what it needs to know of itself.
#[derive(PartialEq, Clone, Debug)]
enum Stage {
    /// Every vehicle heard and ready, the GCS failsafe checked.
    Preflight,
    /// Agents to GUIDED, armed, at their altitude, since `since`.
    Launch { since: Instant },
    /// Decision `tick` was the last asked; the next is due at `next_decision`.
    Episode { tick: usize, next_decision: Instant },
    /// Every agent was sent its end action at `since`, for `cause`; the landings are awaited.
    /// `tick` is the last decision asked, for the status line.
    End { since: Instant, cause: EndCause, tick: usize },
}

impl Stage {
    fn name(&self) -> &'static str {
        match self {
            Stage::Preflight => "preflight",
            Stage::Launch { .. } => "launch",
            Stage::Episode { .. } => "episode",
            Stage::End { .. } => "ending",
        }
    }

    fn is_end(&self) -> bool {
        matches!(self, Stage::End { .. })
    }

    /// The last decision asked.
    fn tick(&self) -> usize {
        match self {
            Stage::Episode { tick, .. } | Stage::End { tick, .. } => *tick,
            _ => 0,
        }
    }
}

/// Why the run ended: the report's `end_reason` (its [`Display`](std::fmt::Display)) and,
/// for the causes that are failures, its `failure` or `preflight_error`.
#[derive(PartialEq, Clone, Debug)]
pub enum EndCause {
    EpisodeComplete,
    MaxDuration,
    /// Ctrl-C, SIGTERM or the live view's End mission action.
    Interrupted,
    LinksClosed,
    /// Preflight refused to fly, for this reason.
    PreflightRefused(String),
    /// The launch ended with `flying` agents in the swarm, fewer than `min` (none: `flying` 0).
    TooFewLaunched { flying: usize, min: usize },
    /// Only `in_swarm` agents were left in the swarm, fewer than `min`.
    TooFewLeft { in_swarm: usize, min: usize },
}

impl std::fmt::Display for EndCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EndCause::EpisodeComplete => f.write_str("episode complete"),
            EndCause::MaxDuration => f.write_str("max duration reached"),
            EndCause::Interrupted => f.write_str("interrupted"),
            EndCause::LinksClosed => f.write_str("all links closed"),
            EndCause::PreflightRefused(_) => f.write_str("preflight refused"),
            EndCause::TooFewLaunched { flying: 0, .. } => f.write_str("no agent reached the swarm"),
            EndCause::TooFewLaunched { flying, min } => write!(f, "too few agents reached the swarm ({flying} < supervision.min_agents {min})"),
            EndCause::TooFewLeft { in_swarm, min } => write!(f, "too few agents left in the swarm ({in_swarm} < supervision.min_agents {min})"),
        }
    }
}

impl EndCause {
    /// What the report's `failure` says of this end, if it is one.
    fn failure(&self) -> Option<String> {
        match self {
            EndCause::LinksClosed => Some("every link closed".into()),
            EndCause::TooFewLaunched { .. } | EndCause::TooFewLeft { .. } => Some(self.to_string()),
            _ => None,
        }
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
fn ctx_of<'a>(now: Instant, start: Instant, stage: &Stage, timing: &'a Timing, cfg: &'a FlightConfig) -> Ctx<'a> {
    Ctx {
        now,
        t: now.duration_since(start).as_secs_f64() * cfg.time_scale,
        timing,
        time_scale: cfg.time_scale,
        mission: &cfg.mission,
        launching: matches!(stage, Stage::Launch { .. } | Stage::Episode { .. }),
    }
}

/// The most frames one wake of the event loop handles before it looks at its timers again:
/// at 17 frames per vehicle per second, 1000 vehicles queue about 17 frames a millisecond
/// (43 at the bundled SITL's default rates).
pub const FRAME_BATCH: usize = 256;

/// The most position targets one wake of the event loop encodes and queues.
pub const POSITION_TARGETS_PER_WAKE: usize = 32;


/// What woke the event loop.
enum Event {
    Shutdown,
    /// The policy's answer (`None`: its worker panicked).
    Answer(Option<Answer>),
    /// The fallback's answer (`None`: its worker panicked).
    FallbackAnswer(Option<Answer>),
    /// The pending decision's deadline.
    Deadline,
    Tick(Instant),
    /// A frame from a link (`None`: every link closed).
    Frame(Option<LinkEvent>),
    /// Position targets are queued.
    Send,
}

/// Which vehicle a frame is from, by its link and system id: looked up for every frame
/// received, so a table per link rather than a hashed map.
#[derive(Default)]
struct VehicleIndex(Vec<[Option<usize>; 256]>);

impl VehicleIndex {
    fn insert(&mut self, link: usize, sysid: u8, vehicle: usize) {
        if self.0.len() <= link {
            self.0.resize(link + 1, [None; 256]);
        }
        self.0[link][usize::from(sysid)] = Some(vehicle);
    }

    fn get(&self, link: usize, sysid: u8) -> Option<usize> {
        self.0.get(link)?[usize::from(sysid)]
    }
}

struct Hub {
    cfg: FlightConfig,
    /// `cfg.timing` scaled to the run's clock.
    timing: Timing,
    vehicles: Vec<Vehicle>,
    index: VehicleIndex,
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
    /// The report, filled in as the run goes and closed at its end ([`record`]).
    report: FlightReport,
    /// The sum over decisions of the share of target pairs connected.
    pairs_connected: f64,
    /// Every target joined to every other at the last decision taken, once one was.
    last_linked: Option<bool>,
    /// The status line last shown (a new one is shown only when it differs).
    last_status: String,
    /// When the GCS heartbeat and the position targets are next sent.
    next_heartbeat: Instant,
    next_resend: Instant,
    /// `--max-duration`'s end on the run's clock.
    max_end: Option<Instant>,
    /// The decision period on the run's clock.
    decision_period: Duration,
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

/// Flies the mission until the episode ends, `max_duration` passes or `shutdown` resolves.
///
/// The hub's event loop. Its `select!` is biased, so that one instant's events are taken in
/// one order on every run (an unbiased select picks at random and a lockstep flight would not
/// replay): the shutdown, the answers, the deadline and the tick first (each at most once per
/// wake-up of its own); then frames and queued waypoints take turns, so that neither a flood
/// of telemetry nor a long outbox holds the other off.
pub async fn fly(cfg: FlightConfig, mut events: mpsc::Receiver<LinkEvent>, shutdown: impl Future<Output = ()>) -> FlightReport {
    let mut hub = Hub::new(cfg, Instant::now());
    let mut ticker = tokio::time::interval(hub.timing.supervisor_period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    // The pending decision's deadline; re-armed whenever that deadline changes.
    let deadline_timer = tokio::time::sleep_until(hub.start);
    tokio::pin!(deadline_timer, shutdown);
    let mut armed: Option<Instant> = None;
    let (mut links_closed, mut outbox_first) = (false, false);
    loop {
        let due = hub.pending.as_ref().map(|p| p.deadline_at);
        if due != armed {
            if let Some(at) = due {
                deadline_timer.as_mut().reset(at);
            }
            armed = due;
        }
        let event = tokio::select! {
            biased;
            _ = &mut shutdown, if !hub.stage.is_end() => Event::Shutdown,
            answer = hub.primary.finished(), if hub.primary.is_running() => Event::Answer(answer),
            answer = hub.fallback.finished(), if hub.fallback.is_running() => Event::FallbackAnswer(answer),
            _ = &mut deadline_timer, if armed.is_some() => Event::Deadline,
            at = ticker.tick() => Event::Tick(at),
            _ = std::future::ready(()), if !hub.outbox.is_empty() && outbox_first => Event::Send,
            ev = events.recv(), if !links_closed => Event::Frame(ev),
            _ = std::future::ready(()), if !hub.outbox.is_empty() => Event::Send,
        };
        match event {
            Event::Shutdown => hub.begin_end(Instant::now(), EndCause::Interrupted),
            Event::Answer(answer) => hub.on_decision_event(|hub, now| hub.on_answer(answer, now)),
            Event::FallbackAnswer(answer) => hub.on_decision_event(|hub, now| hub.on_fallback_answer(answer, now)),
            Event::Deadline => {
                armed = None;
                hub.on_decision_event(|hub, now| hub.on_deadline(now));
            }
            Event::Tick(at) => {
                if hub.on_tick(at).is_break() {
                    break;
                }
            }
            Event::Frame(Some(ev)) => {
                outbox_first = true;
                hub.on_frames(ev, &mut events);
            }
            Event::Frame(None) => {
                (links_closed, outbox_first) = (true, true);
                if !hub.stage.is_end() {
                    hub.begin_end(Instant::now(), EndCause::LinksClosed);
                }
            }
            Event::Send => {
                outbox_first = false;
                hub.on_send();
            }
        }
    }
    hub.close().await
}

impl Hub {
    /// The hub for `cfg`, its run starting at `now`: one vehicle per agent and target, the
    /// workers of the policy and the fallback, the journal, an empty report.
    fn new(mut cfg: FlightConfig, now: Instant) -> Hub {
        let mission = cfg.mission.clone();
        let mut vehicles = Vec::new();
        let mut index = VehicleIndex::default();
        let mut agents = Vec::new();
        for (i, a) in mission.agents.iter().enumerate() {
            index.insert(cfg.agent_links[i], a.id.sysid, vehicles.len());
            agents.push(vehicles.len());
            let mut v = Vehicle::new(a.id, cfg.agent_links[i], Role::Agent(i), now);
            v.pinned = a.autopilot.map(autopilot::Autopilot::pinned);
            vehicles.push(v);
        }
        let mut targets = Vec::with_capacity(mission.targets.len());
        for (k, tn) in mission.targets.iter().enumerate() {
            // A config without a link for a target reaches it on the first one (the caller's
            // mistake, which then shows as that target never heard).
            let link = cfg.target_links.get(k).copied().unwrap_or(0);
            index.insert(link, tn.id.sysid, vehicles.len());
            targets.push(vehicles.len());
            vehicles.push(Vehicle::new(tn.id, link, Role::Target(k), now));
        }
        let mut primary = std::mem::replace(&mut cfg.policy, Box::new(bridging::policy::Hold));
        let mut fallback: Box<dyn bridging::Policy> = cfg.fallback.take().unwrap_or_else(|| Box::new(bridging::policy::Hold));
        primary.reset(mission.target_seed);
        fallback.reset(mission.target_seed);
        let report = FlightReport::new(&mission, primary.name());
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
        let timing = cfg.timing.scaled(cfg.time_scale);
        let inline_policy = timing.inline_policy;
        let decision_period = mission.decision_period.div_f64(cfg.time_scale.max(1e-6));
        let max_end = cfg.max_duration.map(|d| now + d.div_f64(cfg.time_scale.max(1e-6)));
        Hub {
            timing,
            counters: vec![Counters::default(); vehicles.len()],
            vehicles,
            index,
            agents,
            targets,
            separation: separation::Separation::of(&mission),
            held_back: 0,
            enc,
            start: now,
            stage: Stage::Preflight,
            report,
            pairs_connected: 0.0,
            last_linked: None,
            last_status: String::new(),
            next_heartbeat: now,
            next_resend: now,
            max_end,
            decision_period,
            link_network,
            journal,
            primary: Worker::new(primary, task.clone(), inline_policy),
            fallback: Worker::new(fallback, task, inline_policy),
            deadline: decision_period / 2,
            pending: None,
            fallbacks: Vec::new(),
            deadline_missed: 0,
            decision_latency: Vec::new(),
            trajectory: Vec::new(),
            lag: latency::Histogram::default(),
            busy: latency::Busy::default(),
            outbox: std::collections::VecDeque::new(),
            cfg,
        }
    }

    /// A frame, then what the links queued meanwhile, in the same wake (bounded, so that
    /// ticks are not held off).
    fn on_frames(&mut self, first: LinkEvent, events: &mut mpsc::Receiver<LinkEvent>) {
        let started = std::time::Instant::now();
        self.on_event(first);
        for _ in 1..FRAME_BATCH {
            let Ok(ev) = events.try_recv() else { break };
            self.on_event(ev);
        }
        self.busy.frames.record(started.elapsed());
    }

    /// Up to [`POSITION_TARGETS_PER_WAKE`] queued position targets.
    fn on_send(&mut self) {
        let started = std::time::Instant::now();
        self.send_queued_waypoints(POSITION_TARGETS_PER_WAKE);
        self.busy.sends.record(started.elapsed());
    }

    /// An answer or the deadline of the pending decision, handed to the arbiter (`arbitrate`);
    /// what follows if that takes the decision.
    fn on_decision_event(&mut self, arbitrate: impl FnOnce(&mut Hub, Instant) -> Option<Taken>) {
        let started = std::time::Instant::now();
        let now = Instant::now();
        let taken = arbitrate(self, now);
        self.on_taken(taken, now);
        self.busy.decisions.record(started.elapsed());
    }

    /// What follows a decision taken (if `taken` is one): the view, the coverage, the end of
    /// the episode.
    fn on_taken(&mut self, taken: Option<Taken>, now: Instant) {
        let Some(Taken { tick, linked, pairs_connected }) = taken else { return };
        self.publish_view(now, true);
        self.last_linked = Some(linked);
        self.report.decisions = tick;
        if linked {
            self.report.linked_decisions += 1;
        }
        self.pairs_connected += pairs_connected;
        self.next_resend = now + self.timing.resend_period;
        if tick >= self.cfg.mission.task.episode_steps && matches!(self.stage, Stage::Episode { .. }) {
            self.begin_end(now, EndCause::EpisodeComplete);
        }
    }

    /// One supervisor tick, at the tick's own instant `now` (not when the loop got to run:
    /// periodic sends then keep their period exactly, however late a tick is served). Breaks
    /// when the run is over: every agent down after the end, or the landing limit passed.
    fn on_tick(&mut self, now: Instant) -> ControlFlow<()> {
        let started = std::time::Instant::now();
        if now >= self.next_heartbeat {
            self.gcs_heartbeat();
            let period = self.heartbeat_period();
            self.report.fastest_heartbeat_hz = self.report.fastest_heartbeat_hz.max(1.0 / period.as_secs_f64());
            self.next_heartbeat = advance(self.next_heartbeat, period.div_f64(self.cfg.time_scale), now);
        }
        self.pump_commands(now);
        self.supervise(now);
        self.stream_setpoints(now);
        if !self.stage.is_end() {
            self.bring_down_failed(now);
            if self.max_end.is_some_and(|end| now >= end) {
                self.begin_end(now, EndCause::MaxDuration);
            }
        }
        match self.stage {
            Stage::Preflight => self.preflight_step(now),
            Stage::Launch { since } => self.launch_step(now, since),
            Stage::Episode { tick, next_decision } => self.episode_step(now, tick, next_decision),
            Stage::End { since, .. } => {
                if self.end_step(now) || now.duration_since(since) > self.timing.landing_timeout {
                    return ControlFlow::Break(());
                }
            }
        }
        self.show_status();
        self.publish_view(now, false);
        self.busy.ticks.record(started.elapsed());
        ControlFlow::Continue(())
    }

    /// The launch stage's tick: a launch that takes too long fails for the agents still in
    /// it; once none is, the episode starts (or the run ends, with too few agents up).
    fn launch_step(&mut self, now: Instant, since: Instant) {
        let launching = self.count(|p| p.launching() || *p == Phase::Ready);
        let flying = self.count(|p| *p == Phase::Relaying);
        let min = self.cfg.mission.supervision.min_agents;
        if launching > 0 && now.duration_since(since) > self.timing.launch_timeout {
            for &v in &self.agents.clone() {
                if self.vehicles[v].phase.launching() || self.vehicles[v].phase == Phase::Ready {
                    let why = format!("the launch took over {:.0} s", self.cfg.timing.launch_timeout.as_secs_f64());
                    self.with_ctx(v, now, |cx, veh, out| cx.fail_launch(veh, why, out));
                }
            }
        } else if launching == 0 && flying >= min {
            tracing::info!(flying, "swarm airborne: episode starts");
            self.stage = Stage::Episode { tick: 0, next_decision: first_decision(now, self.timing.decision_grid, self.decision_period) };
        } else if launching == 0 {
            self.begin_end(now, EndCause::TooFewLaunched { flying, min });
        }
    }

    /// The episode's tick: the next decision when it is due (and none is pending), otherwise
    /// the position targets again when their resend is due.
    fn episode_step(&mut self, now: Instant, tick: usize, next_decision: Instant) {
        let in_swarm = self.count(|p| p.in_swarm() || p.launching());
        let min = self.cfg.mission.supervision.min_agents;
        if in_swarm < min {
            self.begin_end(now, EndCause::TooFewLeft { in_swarm, min });
        } else if now >= next_decision && self.pending.is_none() && tick < self.cfg.mission.task.episode_steps {
            let tick = tick + 1;
            self.stage = Stage::Episode { tick, next_decision: next_decision + self.decision_period };
            let taken = self.begin_decision(now, tick);
            self.on_taken(taken, now);
        } else if now >= self.next_resend {
            self.send_waypoints();
            self.next_resend = advance(self.next_resend, self.timing.resend_period, now);
        }
    }

    /// Hands the status line to the status sink when it changed.
    fn show_status(&mut self) {
        let r = &self.report;
        let snap = status::Snapshot { tick: self.stage.tick(), episode_steps: r.episode_steps, linked: self.last_linked, covered: r.linked_decisions, targets: self.targets.len(), stage: self.stage.name() };
        let line = status::line(&snap, &self.vehicles);
        if line != self.last_status {
            if let Some(f) = self.cfg.status.as_mut() {
                f(&line);
            }
            self.last_status = line;
        }
    }

    /// The end stage: the report says why, and every agent is sent its end action.
    fn begin_end(&mut self, now: Instant, cause: EndCause) {
        self.report.end_reason = cause.to_string();
        match &cause {
            EndCause::Interrupted => self.report.interrupted = true,
            EndCause::PreflightRefused(why) => self.report.preflight_error = Some(why.clone()),
            _ => {}
        }
        if let Some(why) = cause.failure() {
            self.report.failure = Some(why);
        }
        self.stage = Stage::End { since: now, cause, tick: self.stage.tick() };
        // A decision still being computed is not taken: the end action comes first.
        if let Some(p) = self.pending.take() {
            tracing::debug!(tick = p.tick, "the run ends while decision {} is computed: it is not taken", p.tick);
        }
        for &v in &self.agents.clone() {
            self.with_ctx(v, now, |cx, veh, out| cx.begin_end(veh, out));
        }
    }


    fn t(&self, now: Instant) -> f64 {
        now.duration_since(self.start).as_secs_f64() * self.cfg.time_scale
    }

    fn ctx(&self, now: Instant) -> Ctx<'_> {
        ctx_of(now, self.start, &self.stage, &self.timing, &self.cfg)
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
                    // REQUEST_DATA_STREAM first, for older firmware that knows only it (not to
                    // PX4, which ignores it); then SET_MESSAGE_INTERVAL per message, which
                    // ArduPilot applies over the stream's rate (the last request for a message
                    // wins): the rates the controller reads at, and the streams it never reads
                    // stopped (-1), unless a `--forward` ground station may be showing them.
                    let ap = self.vehicles[v].ap();
                    if ap.takes_request_data_stream() {
                        self.send(link, Some(sysid), &mav::request_data_stream(sysid, MavDataStream::MAV_DATA_STREAM_POSITION, 10));
                        self.send(link, Some(sysid), &mav::request_data_stream(sysid, MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS, 2));
                    }
                    let stopped: &[u32] = if self.cfg.forwards.is_empty() { &supervisor::STREAMS_UNREAD } else { &[] };
                    // The estimator's report is the autopilot's own (EKF_STATUS_REPORT, ESTIMATOR_STATUS).
                    let read = supervisor::STREAMS_READ.iter().map(|&(id, hz)| (if id == 193 { ap.estimator_msg_id() } else { id }, hz));
                    let intervals = read.map(|(id, hz)| (id, 1e6 / hz)).chain(stopped.iter().map(|&id| (id, -1.0)));
                    for (msg_id, interval_us) in intervals {
                        let m = mav::command_long(sysid, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 0, [msg_id as f32, interval_us, 0.0, 0.0, 0.0, 0.0, 0.0]);
                        self.send(link, Some(sysid), &m);
                    }
                }
                Request::ReadParams => {
                    for name in self.vehicles[v].ap().failsafe_params() {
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
        let Some(v) = self.index.get(ev.link, sysid) else { return };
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
                supervisor::watch_boot_clock(veh, p.time_boot_ms, t);
                veh.ingest(ev.inbound.header.component_id, &ev.inbound.message, now, t);
            }
            MavMessage::ESTIMATOR_STATUS(e) if ev.inbound.header.component_id == 1 => {
                supervisor::watch_estimator_clock(veh, e.time_usec, t);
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
        let cx = ctx_of(now, self.start, &self.stage, &self.timing, &self.cfg);
        let mut out = Vec::new();
        let r = f(&cx, &mut self.vehicles[v], &mut out);
        self.apply(v, out, now);
        r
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
            self.vehicles[v].setpoint_sent = Some(Instant::now());
            self.send(link, Some(sysid), &mav::position_target(sysid, ms, g.lat, g.lon, alt));
        }
    }

    /// PX4's OFFBOARD stream: every agent whose autopilot needs one gets a position setpoint
    /// at least every [`Timing::setpoint_period`], from its preflight (before the switch, which
    /// PX4 refuses without a stream) to its end action's acknowledgement, on the supervisor's
    /// tick whatever else the loop is doing. The setpoint is its waypoint, or until it has one
    /// the point it launched from (its position before that), at its altitude: what lifts it
    /// off once armed in OFFBOARD.
    fn stream_setpoints(&mut self, now: Instant) {
        let ms = self.start.elapsed().as_millis() as u32;
        for &v in &self.agents {
            let veh = &self.vehicles[v];
            if !veh.ap().streams_setpoints() || !streamed(veh) {
                continue;
            }
            if veh.setpoint_sent.is_some_and(|at| now.saturating_duration_since(at) < self.timing.setpoint_period) {
                continue;
            }
            let Role::Agent(i) = veh.role else { continue };
            let alt = self.cfg.mission.agents[i].altitude_m as f32;
            let at = match (veh.waypoint, veh.launch_point, veh.tel.position) {
                (Some(wp), _, _) => self.cfg.mission.frame.map_to_geo(wp, 0.0),
                (None, Some(g), _) | (None, None, Some((g, _, _))) => g,
                (None, None, None) => continue,
            };
            let (link, sysid) = (veh.link, veh.id.sysid);
            let msg = mav::position_target(sysid, ms, at.lat, at.lon, alt);
            self.vehicles[v].setpoint_sent = Some(now);
            let bytes = self.enc.encode(&msg);
            self.journal.frame(self.network_of(link), &bytes);
            self.cfg.links[link].send(Some(sysid), bytes);
        }
    }

    fn count(&self, p: impl Fn(&Phase) -> bool) -> usize {
        self.agents.iter().filter(|&&v| p(&self.vehicles[v].phase)).count()
    }


    /// Shows `line` to the observer and hands it to the journal.
    fn write_decision(&mut self, line: DecisionLine) {
        if let Some(o) = self.cfg.observer.as_mut() {
            o.on_decision(&line);
        }
        self.journal.decision(line);
    }

    /// Tells the observer (if any) how the flight is, `force`d after a decision and at the end.
    fn publish_view(&mut self, now: Instant, force: bool) {
        let t = self.t(now);
        if let Some(o) = self.cfg.observer.as_mut() {
            let m = Moment { now, t, stage: self.stage.name(), mission: &self.cfg.mission, vehicles: &self.vehicles, time_scale: self.cfg.time_scale, max_position_age: self.cfg.timing.max_position_age };
            o.on_tick(&m, force);
        }
    }
}


/// Whether an agent's setpoint stream runs in its state: from ready (PX4 must see the stream
/// before the switch to OFFBOARD) through the launch and the swarm to its end action, until
/// that is acknowledged (leaving OFFBOARD for want of setpoints before RTL is taken would be
/// PX4's offboard-loss failsafe). A pilot's or a failsafe's vehicle gets none.
fn streamed(v: &Vehicle) -> bool {
    match v.phase {
        Phase::Ready | Phase::SettingGuided | Phase::Arming | Phase::TakingOff | Phase::Relaying | Phase::Suspended(_) | Phase::Resuming => true,
        Phase::Ending => !v.end_action_acked,
        _ => false,
    }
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

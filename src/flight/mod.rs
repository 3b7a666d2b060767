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
//! * [`record`]: the report and the decisions log; [`status`]: the live status line.
//!
//! This module is the hub: it routes frames to vehicles (and to and from `--forward` ground
//! stations), runs the stages, and turns the supervisor's requests into frames.
//!
//! Time: every limit is scaled by [`FlightConfig::time_scale`] (the SITL's speedup in `sim`),
//! and the loop uses tokio's clock only, so tests drive it with paused time. The loop ends
//! only through the end stage: the episode's end, `--max-duration`, a shutdown signal, a
//! refused preflight or too few agents all send every commanded agent its end action first.

#![allow(deprecated)]

pub mod command;
pub mod config;
pub mod decision;
pub mod record;
pub mod status;
pub mod supervisor;
pub mod vehicle;

pub use config::{FlightConfig, StatusSink, Timing};
pub use decision::{plan_tick, TickPlan};
pub use record::{FlightReport, LinkReport, VehicleReport};
pub use vehicle::{Phase, Release, Suspension};

use crate::link::LinkEvent;
use crate::mav::{self, Encoder};
use bridging::policy::WithFallback;
use bridging::Policy;
use mavlink::dialects::ardupilotmega::*;
use mavlink::Message;
use record::{AgentLine, Counters, DecisionLine};
use mav_signing::Rejection;
use std::collections::{BTreeMap, HashMap};
use std::future::Future;
use std::io::Write;
use std::sync::atomic::Ordering::Relaxed;
use std::time::Duration;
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
    }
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

struct Hub {
    cfg: FlightConfig,
    /// `cfg.timing` scaled to the run's clock.
    timing: Timing,
    vehicles: Vec<Vehicle>,
    index: HashMap<(usize, u8), usize>,
    /// Vehicle index of agent `i`, of target `k`.
    agents: Vec<usize>,
    targets: [usize; 2],
    counters: Vec<Counters>,
    enc: Encoder,
    start: Instant,
    stage: Stage,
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
        self.cfg.tlog.record(&bytes);
        self.cfg.links[link].send(to, bytes);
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
                    // SET_MESSAGE_INTERVAL for what the controller reads, and REQUEST_DATA_STREAM
                    // as the fallback older firmware understands; ArduPilot honours whichever it knows.
                    for (msg_id, hz) in [(33u32, 10.0f32), (24, 2.0), (245, 2.0), (1, 1.0), (193, 1.0)] {
                        let m = mav::command_long(sysid, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 0, [msg_id as f32, 1e6 / hz, 0.0, 0.0, 0.0, 0.0, 0.0]);
                        self.send(link, Some(sysid), &m);
                    }
                    self.send(link, Some(sysid), &mav::request_data_stream(sysid, MavDataStream::MAV_DATA_STREAM_POSITION, 10));
                    self.send(link, Some(sysid), &mav::request_data_stream(sysid, MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS, 2));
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
        self.cfg.tlog.record(&ev.inbound.raw);
        if ev.link >= self.cfg.links.len() {
            self.from_forward(ev);
            return;
        }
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
                let links: Vec<usize> = self.vehicles.iter().filter(|v| v.id.sysid == t).map(|v| v.link).collect();
                for l in links {
                    self.cfg.links[l].send(Some(t), ev.inbound.raw.clone());
                }
            }
            None => {
                for l in &self.cfg.links {
                    l.send(None, ev.inbound.raw.clone());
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

    fn gcs_heartbeat(&mut self) {
        for l in 0..self.cfg.links.len() {
            self.send(l, None, &mav::gcs_heartbeat());
        }
    }

    fn send_waypoints(&mut self) {
        let ms = self.start.elapsed().as_millis() as u32;
        for &v in &self.agents.clone() {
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

    fn write_decision(&mut self, line: &DecisionLine) {
        if let Some(w) = self.cfg.decisions.as_mut() {
            if let Ok(s) = serde_json::to_string(line) {
                let _ = writeln!(w, "{s}");
            }
        }
    }

    /// Hands the live view (if any) a snapshot when one is due, or now when `force`d.
    fn publish_view(&mut self, now: Instant, force: bool) {
        let t = self.t(now);
        if let Some(view) = self.cfg.view.as_mut() {
            view.publish_flight(now, force, t, self.stage.name(), &self.cfg.mission, &self.vehicles, self.cfg.time_scale, self.cfg.timing.max_position_age);
        }
    }

    /// One decision: returns whether the targets were linked through relaying agents.
    fn decide(&mut self, now: Instant, tick: usize, policy: &mut WithFallback, deadline: Duration, report: &mut FlightReport) -> bool {
        let mission = &self.cfg.mission;
        let world = match decision::snapshot(mission, &self.vehicles, &self.agents, self.targets, tick, now, self.timing.max_position_age) {
            Ok(w) => w,
            Err(decision::NoWorld::TargetUnknown(k)) => {
                let why = format!("target T{}'s position is unknown or too old: agents hold", k + 1);
                tracing::warn!(tick, "{why}");
                let line = DecisionLine { tick, t: self.t(now), linked: false, targets: None, agents: Vec::new(), fallbacks: 0, skipped: Some(why) };
                self.write_decision(&line);
                if let Some(view) = self.cfg.view.as_mut() {
                    view.on_decision(&line);
                }
                return false;
            }
        };
        let previous: Vec<Option<bridging::Point>> = self.agents.iter().map(|&v| self.vehicles[v].waypoint).collect();
        let fallbacks_before = policy.fallbacks.len();
        let plan = plan_tick(&mission.task, &mission.geofence, &world, &previous, policy, deadline);
        let mut line = DecisionLine {
            tick,
            t: self.t(now),
            linked: plan.linked,
            targets: Some([[world.targets[0].x, world.targets[0].y], [world.targets[1].x, world.targets[1].y]]),
            agents: Vec::with_capacity(self.agents.len()),
            fallbacks: policy.fallbacks.len() - fallbacks_before,
            skipped: None,
        };
        let fell_back: std::collections::HashSet<usize> = policy.fallbacks[fallbacks_before..].iter().map(|(i, _)| *i).collect();
        for (i, &v) in self.agents.iter().enumerate() {
            let wp = plan.waypoints[i];
            let veh = &mut self.vehicles[v];
            if let Some(next) = wp {
                veh.waypoint = Some(next);
                veh.last_action = plan.actions[i];
                self.counters[v].relaying_decisions += 1;
            }
            let p = world.agents[i];
            line.agents.push(AgentLine {
                sysid: veh.id.sysid,
                network: veh.id.network,
                active: world.active[i],
                phase: veh.phase.clone(),
                pos: [p.x, p.y],
                action: plan.actions[i].index(),
                waypoint: wp.map(|w| [w.x, w.y]),
                fallback: fell_back.contains(&i),
            });
        }
        report.fallbacks = policy.fallbacks.len();
        self.write_decision(&line);
        if let Some(view) = self.cfg.view.as_mut() {
            view.on_decision(&line);
        }
        report.trajectory.push((world.agents.clone(), world.targets, plan.linked));
        self.send_waypoints();
        plan.linked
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
    let mut targets = [0usize; 2];
    for (k, tn) in mission.targets.iter().enumerate() {
        index.insert((cfg.target_links[k], tn.id.sysid), vehicles.len());
        targets[k] = vehicles.len();
        vehicles.push(Vehicle::new(tn.id, cfg.target_links[k], Role::Target(k), now));
    }
    let primary = std::mem::replace(&mut cfg.policy, Box::new(bridging::policy::Hold));
    let fallback = cfg.fallback.take().unwrap_or_else(|| Box::new(bridging::policy::Hold));
    let mut policy = WithFallback::new(primary, fallback);
    policy.reset(mission.target_seed);
    let enc = Encoder::new(mission.gcs_sysid, mission.gcs_compid, cfg.signing.as_ref());
    let mut report = FlightReport {
        mission: mission.name.clone(),
        policy: policy.primary.name(),
        decisions: 0,
        episode_steps: mission.task.episode_steps,
        linked_decisions: 0,
        coverage_pct: 0.0,
        fallbacks: 0,
        fallbacks_by_reason: HashMap::new(),
        interrupted: false,
        end_reason: String::new(),
        preflight_error: None,
        failure: None,
        unconfirmed_landings: Vec::new(),
        vehicles: Vec::new(),
        links: Vec::new(),
        rejected_signing: 0,
        rejected_signing_by_reason: BTreeMap::new(),
        frames_logged: 0,
        trajectory: Vec::new(),
    };
    let timing = scaled(&cfg.timing, cfg.time_scale);
    let counters = vec![Counters::default(); vehicles.len()];
    let mut hub = Hub { cfg, timing: timing.clone(), vehicles, index, agents, targets, counters, enc, start: now, stage: Stage::Preflight };
    let mut ticker = tokio::time::interval(timing.supervisor_period);
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let decision_period = mission.decision_period.div_f64(hub.cfg.time_scale.max(1e-6));
    let deadline = decision_period / 2;
    let max_end = hub.cfg.max_duration.map(|d| now + d.div_f64(hub.cfg.time_scale.max(1e-6)));
    let min_agents = mission.supervision.min_agents;
    tokio::pin!(shutdown);

    let mut next_heartbeat = now;
    let mut next_resend = now;
    let mut next_decision = now;
    let mut tick = 0usize;
    let mut last_linked = None;
    let mut end_started = now;
    let mut launch_started = now;
    let mut last_status = String::new();
    let mut links_closed = false;
    loop {
        let tick_at = tokio::select! {
            ev = events.recv(), if !links_closed => {
                match ev {
                    Some(ev) => hub.on_event(ev),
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
            _ = &mut shutdown, if hub.stage != Stage::End && !report.interrupted => {
                report.interrupted = true;
                let now = Instant::now();
                hub.begin_end(now, "interrupted", &mut report);
                end_started = now;
                continue;
            }
            at = ticker.tick() => at,
        };
        // Schedule on the tick's own instant, not on when the loop got to run: periodic
        // sends then keep their period exactly, however late a tick is served.
        let now = tick_at;
        if now >= next_heartbeat {
            hub.gcs_heartbeat();
            next_heartbeat = advance(next_heartbeat, timing.heartbeat_period, now);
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
                let gaps = hub.preflight_gaps(now);
                let mut go = gaps.is_empty();
                if !go && now.duration_since(hub.start) > timing.preflight_timeout {
                    let agents_ok = hub.count(|p| *p == Phase::Ready);
                    let targets_ok = hub.targets.iter().filter(|&&v| hub.vehicles[v].phase == Phase::Ready).count();
                    if hub.cfg.allow_missing && agents_ok > 0 && targets_ok == 2 {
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
                    next_decision = now;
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
                } else if now >= next_decision {
                    tick += 1;
                    let linked = hub.decide(now, tick, &mut policy, deadline, &mut report);
                    hub.publish_view(now, true);
                    last_linked = Some(linked);
                    report.decisions = tick;
                    if linked {
                        report.linked_decisions += 1;
                    }
                    next_decision += decision_period;
                    next_resend = now + timing.resend_period;
                    if tick >= mission.task.episode_steps {
                        hub.begin_end(now, "episode complete", &mut report);
                        end_started = now;
                    }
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
        let snap = status::Snapshot { tick, episode_steps: mission.task.episode_steps, linked: last_linked, covered: report.linked_decisions, stage: hub.stage.name() };
        let line = status::line(&snap, &hub.vehicles);
        if line != last_status {
            if let Some(f) = hub.cfg.status.as_mut() {
                f(&line);
            }
            last_status = line;
        }
        hub.publish_view(now, false);
    }
    let now = Instant::now();
    hub.publish_view(now, true);
    if let Some(view) = hub.cfg.view.as_mut() {
        view.publish_end(now, &report.end_reason);
    }
    finish(hub, policy, report)
}

fn finish(mut hub: Hub, policy: WithFallback, mut report: FlightReport) -> FlightReport {
    report.coverage_pct = if report.decisions > 0 { 100.0 * report.linked_decisions as f64 / report.decisions as f64 } else { 0.0 };
    for (_, fault) in &policy.fallbacks {
        *report.fallbacks_by_reason.entry(fault.to_string()).or_insert(0) += 1;
    }
    report.fallbacks = policy.fallbacks.len();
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
    hub.cfg.tlog.flush();
    report.frames_logged = hub.cfg.tlog.frames;
    if let Some(w) = hub.cfg.decisions.as_mut() {
        let _ = w.flush();
    }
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

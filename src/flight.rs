//! The flight controller behind `swarmctl fly` and `swarmctl sim`: one event loop that owns
//! every vehicle's state, driven by link events and a fixed-rate supervisor tick.
//!
//! Per agent: discovered -> healthy (3D fix, fresh position) -> GUIDED -> armed -> taking off
//! to its layer -> swarm (under policy control) -> ending (RTL or LAND sent) -> landed.
//! Targets are tracked from their own telemetry. Every decision period the freshest
//! positions become the task's normalized map, the neighborhood graph and the policy's
//! input; each agent's action becomes a waypoint one step away, clamped to the geofence, sent
//! as `SET_POSITION_TARGET_GLOBAL_INT` and re-sent at 2 Hz. Commands are tracked to their
//! `COMMAND_ACK`, retried with `confirmation` incremented, `IN_PROGRESS` extends the wait.
//!
//! Time: every duration is scaled by [`FlightConfig::time_scale`] (the SITL's speedup in
//! `sim`), and the loop uses tokio's clock only, so tests drive it with paused time. The
//! loop ends only through the end phase: the episode's end, `--max-duration`, a shutdown
//! signal or a fatal preflight all send every discovered agent its end action first.

#![allow(deprecated)]

use crate::link::{LinkEvent, LinkStats, LinkTx};
use crate::mav::{self, copter_mode, Encoder};
use crate::tlog::Tlog;
use bridging::env::apply_action;
use bridging::policy::WithFallback;
use bridging::{Action, Decision, Point, Policy, World};
use mavlink::dialects::ardupilotmega::*;
use serde::Serialize;
use std::collections::HashMap;
use std::future::Future;
use std::io::Write;
use std::sync::Arc;
use std::time::Duration;
use swarm_mission::{EndAction, Geo, Mission, VehicleId};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// Timeouts and rates, in mission (unscaled) seconds.
#[derive(Debug, Clone)]
pub struct Timing {
    pub supervisor_period: Duration,
    pub heartbeat_period: Duration,
    pub resend_period: Duration,
    /// A vehicle silent this long is lost (leaves the graph) until heard again.
    pub lost_after: Duration,
    /// Positions older than this are never used.
    pub max_position_age: Duration,
    pub ack_timeout: Duration,
    pub retries: u8,
    pub preflight_timeout: Duration,
    pub takeoff_timeout: Duration,
    pub landing_timeout: Duration,
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            supervisor_period: Duration::from_millis(50),
            heartbeat_period: Duration::from_secs(1),
            // 2.5 Hz: "2 Hz or more" with room for scheduling jitter.
            resend_period: Duration::from_millis(400),
            lost_after: Duration::from_secs(3),
            max_position_age: Duration::from_secs(2),
            ack_timeout: Duration::from_millis(1500),
            retries: 5,
            preflight_timeout: Duration::from_secs(30),
            takeoff_timeout: Duration::from_secs(90),
            landing_timeout: Duration::from_secs(180),
        }
    }
}

pub struct FlightConfig {
    pub mission: Mission,
    /// For every agent then both targets, the index of the link it is reached on.
    pub agent_links: Vec<usize>,
    pub target_links: [usize; 2],
    pub links: Vec<LinkTx>,
    pub link_stats: Vec<Arc<LinkStats>>,
    pub policy: Box<dyn Policy>,
    pub fallback: Option<Box<dyn Policy>>,
    pub time_scale: f64,
    pub max_duration: Option<Duration>,
    pub allow_missing: bool,
    pub timing: Timing,
    pub signing: Option<Arc<mavlink::SigningData>>,
    pub tlog: Tlog,
    /// Where decisions are logged, one JSON object per line.
    pub decisions: Option<Box<dyn Write + Send>>,
    /// Called with a one-line status after every supervisor tick that changed something.
    pub status: Option<StatusSink>,
}

/// Receives the live status line.
pub type StatusSink = Box<dyn FnMut(&str) + Send>;

/// Lifecycle of one agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    Waiting,
    Discovered,
    Healthy,
    SettingGuided,
    Arming,
    TakingOff,
    Swarm,
    Ending,
    Landed,
    Failed,
}

#[derive(Debug, Clone, Default)]
struct Telemetry {
    heard: Option<Instant>,
    mode: Option<u32>,
    armed: bool,
    fix_3d: bool,
    position: Option<(Geo, f64, Instant)>,
    on_ground: Option<bool>,
}

#[derive(Debug, Clone)]
struct Pending {
    command: MavCmd,
    params: [f32; 7],
    confirmation: u8,
    deadline: Instant,
}

#[derive(Debug, Clone, PartialEq, Eq)]
enum CmdOutcome {
    Accepted,
    Refused(String),
    TimedOut,
}

struct Vehicle {
    id: VehicleId,
    link: usize,
    /// `Some(i)` for agent i, `None` for a target.
    agent: Option<usize>,
    phase: Phase,
    tel: Telemetry,
    pending: Option<Pending>,
    outcome: Option<(MavCmd, CmdOutcome)>,
    streams_requested: bool,
    phase_since: Instant,
    lost: bool,
    waypoint: Option<Point>,
    last_action: Action,
    history: Vec<(f64, Phase)>,
    events: Vec<String>,
    commands_sent: u32,
    retries: u32,
    end_action_acked: bool,
    /// The mode the end action asks for (RTL, or LAND once RTL was refused).
    end_mode: u32,
    /// When to ask again after a refused or unanswered end action.
    end_retry_at: Option<Instant>,
}

/// What a flight did, for the JSON report and the summary.
#[derive(Debug, Clone, Serialize)]
pub struct FlightReport {
    pub mission: String,
    pub policy: String,
    pub decisions: usize,
    pub episode_steps: usize,
    pub linked_decisions: usize,
    pub coverage_pct: f64,
    pub fallbacks: usize,
    pub fallbacks_by_reason: HashMap<String, usize>,
    pub interrupted: bool,
    pub end_reason: String,
    /// Why preflight refused to fly, if it did.
    pub preflight_error: Option<String>,
    pub vehicles: Vec<VehicleReport>,
    pub rejected_unsigned: u64,
    pub frames_logged: u64,
    /// Agents' and targets' map positions per decision, for the trajectory figure.
    #[serde(skip)]
    pub trajectory: Vec<(Vec<Point>, [Point; 2], bool)>,
}

#[derive(Debug, Clone, Serialize)]
pub struct VehicleReport {
    pub sysid: u8,
    pub network: u16,
    pub role: String,
    pub final_phase: Phase,
    pub end_action_acked: bool,
    pub commands_sent: u32,
    pub retries: u32,
    pub history: Vec<(f64, Phase)>,
    pub events: Vec<String>,
}


struct Ctl {
    cfg: FlightConfig,
    vehicles: Vec<Vehicle>,
    index: HashMap<(usize, u8), usize>,
    enc: Encoder,
    start: Instant,
}

fn scaled(d: Duration, scale: f64) -> Duration {
    d.div_f64(scale.max(1e-6))
}

impl Ctl {
    fn t(&self, now: Instant) -> f64 {
        now.duration_since(self.start).as_secs_f64() * self.cfg.time_scale
    }

    fn dur(&self, d: Duration) -> Duration {
        scaled(d, self.cfg.time_scale)
    }

    fn send(&mut self, link: usize, to: Option<u8>, msg: &MavMessage) {
        let bytes = self.enc.encode(msg);
        self.cfg.tlog.record(&bytes);
        self.cfg.links[link].send(to, bytes);
    }

    fn set_phase(&mut self, v: usize, phase: Phase, now: Instant) {
        let t = self.t(now);
        let veh = &mut self.vehicles[v];
        if veh.phase != phase {
            tracing::info!(vehicle = %veh.id, from = ?veh.phase, to = ?phase, "state change");
            veh.phase = phase;
            veh.phase_since = now;
            veh.history.push((t, phase));
        }
    }

    fn command(&mut self, v: usize, command: MavCmd, params: [f32; 7], now: Instant) {
        let deadline = now + self.dur(self.cfg.timing.ack_timeout);
        let (link, sysid) = (self.vehicles[v].link, self.vehicles[v].id.sysid);
        self.vehicles[v].pending = Some(Pending { command, params, confirmation: 0, deadline });
        self.vehicles[v].outcome = None;
        self.vehicles[v].commands_sent += 1;
        self.send(link, Some(sysid), &mav::command_long(sysid, command, 0, params));
    }

    fn on_event(&mut self, ev: LinkEvent) {
        self.cfg.tlog.record(&ev.inbound.raw);
        let Ok(sysid) = u8::try_from(ev.inbound.header.system_id) else { return };
        let Some(&v) = self.index.get(&(ev.link, sysid)) else { return };
        let now = ev.at;
        let t = self.t(now);
        let veh = &mut self.vehicles[v];
        match &ev.inbound.message {
            MavMessage::HEARTBEAT(hb) => {
                if ev.inbound.header.component_id != 1 || hb.mavtype == MavType::MAV_TYPE_GCS {
                    return;
                }
                veh.tel.heard = Some(now);
                veh.tel.mode = Some(hb.custom_mode);
                veh.tel.armed = hb.base_mode.contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                if veh.lost {
                    veh.lost = false;
                    let msg = format!("heard again at t={t:.1}s: rejoins the graph");
                    tracing::info!(vehicle = %veh.id, "{msg}");
                    veh.events.push(msg);
                }
            }
            MavMessage::GLOBAL_POSITION_INT(p) => {
                veh.tel.heard = Some(now);
                let geo = Geo { lat: p.lat as f64 * 1e-7, lon: p.lon as f64 * 1e-7, alt: p.alt as f64 * 1e-3 };
                if geo.lat.is_finite() && geo.lat.abs() <= 90.0 && geo.lon.abs() <= 180.0 {
                    veh.tel.position = Some((geo, p.relative_alt as f64 * 1e-3, now));
                }
            }
            MavMessage::GPS_RAW_INT(g) => {
                veh.tel.fix_3d = matches!(
                    g.fix_type,
                    GpsFixType::GPS_FIX_TYPE_3D_FIX
                        | GpsFixType::GPS_FIX_TYPE_DGPS
                        | GpsFixType::GPS_FIX_TYPE_RTK_FLOAT
                        | GpsFixType::GPS_FIX_TYPE_RTK_FIXED
                        | GpsFixType::GPS_FIX_TYPE_STATIC
                        | GpsFixType::GPS_FIX_TYPE_PPP
                );
            }
            MavMessage::EXTENDED_SYS_STATE(s) => {
                veh.tel.on_ground = Some(s.landed_state == MavLandedState::MAV_LANDED_STATE_ON_GROUND);
            }
            MavMessage::COMMAND_ACK(ack) => {
                let Some(p) = veh.pending.as_mut() else { return };
                if ack.command != p.command {
                    return;
                }
                match ack.result {
                    MavResult::MAV_RESULT_ACCEPTED => {
                        veh.outcome = Some((p.command, CmdOutcome::Accepted));
                        veh.pending = None;
                    }
                    MavResult::MAV_RESULT_IN_PROGRESS => {
                        p.deadline = now + scaled(self.cfg.timing.ack_timeout * 3, self.cfg.time_scale);
                    }
                    r => {
                        veh.outcome = Some((p.command, CmdOutcome::Refused(format!("{r:?}"))));
                        veh.pending = None;
                    }
                }
            }
            MavMessage::STATUSTEXT(st) => {
                if let Ok(text) = st.text.to_str() {
                    tracing::debug!(vehicle = %veh.id, "statustext: {text}");
                }
            }
            _ => {}
        }
    }

    /// Retries and timeouts of pending commands.
    fn pump_commands(&mut self, now: Instant) {
        let retries = self.cfg.timing.retries;
        for v in 0..self.vehicles.len() {
            let Some(p) = self.vehicles[v].pending.clone() else { continue };
            if now < p.deadline {
                continue;
            }
            if p.confirmation >= retries {
                let veh = &mut self.vehicles[v];
                veh.pending = None;
                veh.outcome = Some((p.command, CmdOutcome::TimedOut));
                let msg = format!("{:?}: no COMMAND_ACK after {} tries", p.command, p.confirmation + 1);
                tracing::warn!(vehicle = %veh.id, "{msg}");
                veh.events.push(msg);
                continue;
            }
            let confirmation = p.confirmation + 1;
            let deadline = now + self.dur(self.cfg.timing.ack_timeout);
            let (link, sysid) = (self.vehicles[v].link, self.vehicles[v].id.sysid);
            self.vehicles[v].pending = Some(Pending { confirmation, deadline, ..p.clone() });
            self.vehicles[v].retries += 1;
            self.send(link, Some(sysid), &mav::command_long(sysid, p.command, confirmation, p.params));
        }
    }

    fn fresh_position(&self, v: usize, now: Instant) -> Option<(Geo, f64)> {
        let (g, rel, at) = self.vehicles[v].tel.position?;
        (now.duration_since(at) <= self.dur(self.cfg.timing.max_position_age)).then_some((g, rel))
    }

    fn map_position(&self, v: usize, now: Instant) -> Option<Point> {
        self.fresh_position(v, now).map(|(g, _)| self.cfg.mission.frame.geo_to_map(g))
    }

    /// Discovery, health, stream requests, lost/rejoin; the agents' takeoff sequence.
    fn supervise(&mut self, now: Instant, launching: bool) {
        let lost_after = self.dur(self.cfg.timing.lost_after);
        for v in 0..self.vehicles.len() {
            let heard = self.vehicles[v].tel.heard;
            if let Some(h) = heard {
                if !self.vehicles[v].lost && now.duration_since(h) > lost_after && self.vehicles[v].phase != Phase::Waiting {
                    let t = self.t(now);
                    let veh = &mut self.vehicles[v];
                    veh.lost = true;
                    let msg = format!("silent for {:.1} s at t={t:.1}s: lost, removed from the graph", now.duration_since(h).as_secs_f64() * self.cfg.time_scale);
                    tracing::warn!(vehicle = %veh.id, "{msg}");
                    veh.events.push(msg);
                }
            }
            if self.vehicles[v].phase == Phase::Waiting && heard.is_some() {
                self.set_phase(v, Phase::Discovered, now);
            }
            if !self.vehicles[v].streams_requested && heard.is_some() {
                self.request_streams(v);
                self.vehicles[v].streams_requested = true;
            }
            if self.vehicles[v].phase == Phase::Discovered && self.vehicles[v].tel.fix_3d && self.fresh_position(v, now).is_some() {
                self.set_phase(v, Phase::Healthy, now);
            }
            if launching && self.vehicles[v].agent.is_some() && !self.vehicles[v].lost {
                self.launch_step(v, now);
            }
        }
    }

    fn request_streams(&mut self, v: usize) {
        let (link, sysid) = (self.vehicles[v].link, self.vehicles[v].id.sysid);
        // SET_MESSAGE_INTERVAL for what the controller reads, and REQUEST_DATA_STREAM as the
        // fallback older firmware understands; ArduPilot honours whichever it knows.
        for (msg_id, hz) in [(33u32, 10.0f32), (24, 2.0), (245, 2.0), (1, 1.0)] {
            let m = mav::command_long(sysid, MavCmd::MAV_CMD_SET_MESSAGE_INTERVAL, 0, [msg_id as f32, 1e6 / hz, 0.0, 0.0, 0.0, 0.0, 0.0]);
            self.send(link, Some(sysid), &m);
        }
        self.send(link, Some(sysid), &mav::request_data_stream(sysid, MavDataStream::MAV_DATA_STREAM_POSITION, 10));
        self.send(link, Some(sysid), &mav::request_data_stream(sysid, MavDataStream::MAV_DATA_STREAM_EXTENDED_STATUS, 2));
    }

    /// An agent that cannot join the swarm: recorded, then brought down at once (LAND if it
    /// is still on the ground, which disarms it; the mission's end action otherwise), so that
    /// no vehicle is left armed without a command.
    fn fail(&mut self, v: usize, why: String, now: Instant) {
        tracing::warn!(vehicle = %self.vehicles[v].id, "{why}");
        self.vehicles[v].events.push(why);
        self.set_phase(v, Phase::Failed, now);
        let low = self.fresh_position(v, now).map(|(_, rel)| rel < 1.0).unwrap_or(true);
        let mode = if low { copter_mode::LAND } else { self.mission_end_mode() };
        self.end_vehicle(v, mode, now);
    }

    fn mission_end_mode(&self) -> u32 {
        match self.cfg.mission.end_action {
            EndAction::Rtl => copter_mode::RTL,
            EndAction::Land => copter_mode::LAND,
        }
    }

    fn end_vehicle(&mut self, v: usize, mode: u32, now: Instant) {
        tracing::info!(vehicle = %self.vehicles[v].id, "end action {}", copter_mode::name(mode));
        self.vehicles[v].end_mode = mode;
        self.vehicles[v].end_retry_at = None;
        self.command(v, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, mode as f32, 0.0, 0.0, 0.0, 0.0, 0.0], now);
        self.set_phase(v, Phase::Ending, now);
    }

    fn launch_step(&mut self, v: usize, now: Instant) {
        let phase = self.vehicles[v].phase;
        let outcome = self.vehicles[v].outcome.clone();
        let busy = self.vehicles[v].pending.is_some();
        let agent = self.vehicles[v].agent.expect("agents only");
        let alt = self.cfg.mission.agents[agent].altitude_m;
        let tel = self.vehicles[v].tel.clone();
        match phase {
            Phase::Healthy => {
                self.command(v, MavCmd::MAV_CMD_DO_SET_MODE, [1.0, copter_mode::GUIDED as f32, 0.0, 0.0, 0.0, 0.0, 0.0], now);
                self.set_phase(v, Phase::SettingGuided, now);
            }
            Phase::SettingGuided => {
                if tel.mode == Some(copter_mode::GUIDED) && !busy {
                    self.command(v, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], now);
                    self.set_phase(v, Phase::Arming, now);
                } else if let Some(why) = refusal(&outcome).filter(|_| !busy) {
                    self.fail(v, format!("GUIDED refused: {why}"), now);
                }
            }
            Phase::Arming => {
                if tel.armed && !busy {
                    self.command(v, MavCmd::MAV_CMD_NAV_TAKEOFF, [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, alt as f32], now);
                    self.set_phase(v, Phase::TakingOff, now);
                } else if let Some(why) = refusal(&outcome).filter(|_| !busy) {
                    self.fail(v, format!("arming refused: {why}"), now);
                }
            }
            Phase::TakingOff => {
                let climbed = self.fresh_position(v, now).map(|(_, rel)| rel >= 0.9 * alt).unwrap_or(false);
                if climbed {
                    self.set_phase(v, Phase::Swarm, now);
                } else if let Some(why) = refusal(&outcome).filter(|_| !busy) {
                    self.fail(v, format!("takeoff refused: {why}"), now);
                } else if now.duration_since(self.vehicles[v].phase_since) > self.dur(self.cfg.timing.takeoff_timeout) {
                    self.fail(v, "did not reach its altitude in time".into(), now);
                }
            }
            _ => {}
        }
    }

    fn gcs_heartbeat(&mut self) {
        for l in 0..self.cfg.links.len() {
            self.send(l, None, &mav::gcs_heartbeat());
        }
    }

    fn send_waypoints(&mut self) {
        let ms = self.start.elapsed().as_millis() as u32;
        for v in 0..self.vehicles.len() {
            let veh = &self.vehicles[v];
            if veh.phase != Phase::Swarm || veh.lost {
                continue;
            }
            let Some(wp) = veh.waypoint else { continue };
            let agent = veh.agent.expect("agents only");
            let g = self.cfg.mission.frame.map_to_geo(wp, 0.0);
            let alt = self.cfg.mission.agents[agent].altitude_m as f32;
            let (link, sysid) = (veh.link, veh.id.sysid);
            self.send(link, Some(sysid), &mav::position_target(sysid, ms, g.lat, g.lon, alt));
        }
    }

    /// One decision: returns whether the targets were linked on the freshest positions.
    fn decide(&mut self, now: Instant, tick: usize, policy: &mut WithFallback, deadline: Duration, report: &mut FlightReport) -> bool {
        let n = self.cfg.mission.agents.len();
        let task = self.cfg.mission.task.clone();
        let mut agents = Vec::with_capacity(n);
        let mut active = Vec::with_capacity(n);
        let mut last_actions = Vec::with_capacity(n);
        for i in 0..n {
            let v = i; // agents come first in the vehicle table
            let pos = self.map_position(v, now);
            let ok = pos.is_some() && self.vehicles[v].phase == Phase::Swarm && !self.vehicles[v].lost;
            agents.push(pos.unwrap_or(task.agent_starts[i]).clamp_unit());
            active.push(ok);
            last_actions.push(self.vehicles[v].last_action);
        }
        let t1 = self.map_position(n, now);
        let t2 = self.map_position(n + 1, now);
        let (Some(t1), Some(t2)) = (t1, t2) else {
            tracing::warn!(tick, "a target's position is unknown or too old: agents hold");
            return false;
        };
        let world = World { agents, last_actions, active, targets: [t1.clamp_unit(), t2.clamp_unit()], t: tick };
        let previous: Vec<Option<Point>> = (0..n).map(|i| self.vehicles[i].waypoint).collect();
        let plan = plan_tick(&task, &self.cfg.mission.geofence, &world, &previous, policy, deadline);
        let linked = plan.linked;
        let mut line = serde_json::json!({"tick": tick, "t": self.t(now), "linked": linked, "targets": [[t1.x, t1.y], [t2.x, t2.y]], "agents": []});
        for i in 0..n {
            let v = i; // agents come first in the vehicle table
            let action = plan.actions[i];
            let measured = world.agents[i];
            let wp = plan.waypoints[i];
            if let Some(next) = wp {
                self.vehicles[v].waypoint = Some(next);
                self.vehicles[v].last_action = action;
            }
            line["agents"].as_array_mut().expect("array").push(serde_json::json!({
                "sysid": self.vehicles[v].id.sysid, "active": world.active[i], "pos": [measured.x, measured.y],
                "action": action.index(), "waypoint": wp.map(|w| [w.x, w.y]),
            }));
        }
        let fell_back = policy.fallbacks.len() - report.fallbacks;
        line["fallbacks"] = fell_back.into();
        report.fallbacks = policy.fallbacks.len();
        if let Some(w) = self.cfg.decisions.as_mut() {
            let _ = writeln!(w, "{line}");
        }
        report.trajectory.push((world.agents.clone(), world.targets, linked));
        self.send_waypoints();
        linked
    }

    fn begin_end(&mut self, now: Instant) {
        let mode = self.mission_end_mode();
        for v in 0..self.vehicles.len() {
            let phase = self.vehicles[v].phase;
            if self.vehicles[v].agent.is_none() || matches!(phase, Phase::Waiting | Phase::Ending | Phase::Landed) {
                continue;
            }
            self.end_vehicle(v, mode, now);
        }
    }

    /// True when every agent that got its end action is down (or has stopped answering).
    fn end_step(&mut self, now: Instant) -> bool {
        let mut done = true;
        for v in 0..self.vehicles.len() {
            if self.vehicles[v].phase != Phase::Ending {
                continue;
            }
            let retry_in = self.dur(self.cfg.timing.ack_timeout);
            match self.vehicles[v].outcome.take() {
                Some((MavCmd::MAV_CMD_DO_SET_MODE, CmdOutcome::Accepted)) => self.vehicles[v].end_action_acked = true,
                Some((MavCmd::MAV_CMD_DO_SET_MODE, CmdOutcome::Refused(why))) if self.vehicles[v].end_mode == copter_mode::RTL => {
                    // ArduCopter refuses RTL without a home or GPS; LAND needs neither.
                    let msg = format!("RTL refused ({why}): LAND instead");
                    tracing::warn!(vehicle = %self.vehicles[v].id, "{msg}");
                    self.vehicles[v].events.push(msg);
                    self.end_vehicle(v, copter_mode::LAND, now);
                }
                Some((_, CmdOutcome::Refused(why))) => {
                    let msg = format!("{} refused ({why}): asking again", copter_mode::name(self.vehicles[v].end_mode));
                    self.vehicles[v].events.push(msg);
                    self.vehicles[v].end_retry_at = Some(now + retry_in);
                }
                // Unanswered after every retry (the vehicle may be out of contact): ask again later.
                Some((_, CmdOutcome::TimedOut)) => self.vehicles[v].end_retry_at = Some(now + retry_in),
                _ => {}
            }
            let tel = &self.vehicles[v].tel;
            let down = !tel.armed && tel.on_ground.unwrap_or(true) && tel.heard.is_some();
            if down && self.vehicles[v].pending.is_none() {
                self.set_phase(v, Phase::Landed, now);
                continue;
            }
            if self.vehicles[v].pending.is_none() && self.vehicles[v].end_retry_at.is_some_and(|t| now >= t) {
                let mode = self.vehicles[v].end_mode;
                self.end_vehicle(v, mode, now);
            }
            done = false;
        }
        done
    }

    fn status_line(&self, tick: usize, linked: Option<bool>, covered: usize) -> String {
        let mut s = format!("tick {tick}/{}", self.cfg.mission.task.episode_steps);
        match linked {
            Some(true) => s.push_str(" | link UP  "),
            Some(false) => s.push_str(" | link DOWN"),
            None => s.push_str(" | link --  "),
        }
        if tick > 0 {
            s.push_str(&format!(" | coverage {:.0}%", 100.0 * covered as f64 / tick as f64));
        }
        for v in &self.vehicles {
            if v.agent.is_some() {
                let tag = if v.lost { "LOST".to_string() } else { format!("{:?}", v.phase) };
                s.push_str(&format!(" | {}:{}", v.id.sysid, tag));
            }
        }
        s
    }
}

/// Flies the mission until the episode ends, `max_duration` passes or `shutdown` resolves.
pub async fn fly(
    mut cfg: FlightConfig,
    mut events: mpsc::Receiver<LinkEvent>,
    shutdown: impl Future<Output = ()>,
) -> FlightReport {
    let now = Instant::now();
    let mut vehicles = Vec::new();
    let mut index = HashMap::new();
    let mission = cfg.mission.clone();
    for (i, a) in mission.agents.iter().enumerate() {
        index.insert((cfg.agent_links[i], a.id.sysid), vehicles.len());
        vehicles.push(new_vehicle(a.id, cfg.agent_links[i], Some(i), now));
    }
    for (k, tn) in mission.targets.iter().enumerate() {
        index.insert((cfg.target_links[k], tn.id.sysid), vehicles.len());
        vehicles.push(new_vehicle(tn.id, cfg.target_links[k], None, now));
    }
    let primary = std::mem::replace(&mut cfg.policy, Box::new(bridging::policy::Hold));
    let fallback = cfg.fallback.take().unwrap_or_else(|| Box::new(bridging::policy::Hold));
    let mut policy = WithFallback::new(primary, fallback);
    policy.reset(mission.target_seed);
    let enc = Encoder::new(mission.gcs_sysid, mission.gcs_compid, cfg.signing.clone());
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
        vehicles: Vec::new(),
        rejected_unsigned: 0,
        frames_logged: 0,
        trajectory: Vec::new(),
    };
    let mut ctl = Ctl { cfg, vehicles, index, enc, start: now };
    let timing = ctl.cfg.timing.clone();
    let mut supervisor = tokio::time::interval(ctl.dur(timing.supervisor_period));
    supervisor.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let decision_period = ctl.dur(mission.decision_period);
    let deadline = decision_period / 2;
    let max_end = ctl.cfg.max_duration.map(|d| now + ctl.dur(d));
    tokio::pin!(shutdown);

    #[derive(PartialEq, Clone, Copy, Debug)]
    enum Stage {
        Preflight,
        Launch,
        Episode,
        End,
    }
    let mut stage = Stage::Preflight;
    let mut next_heartbeat = now;
    let mut next_resend = now;
    let mut next_decision = now;
    let mut tick = 0usize;
    let mut last_linked = None;
    let mut end_started = now;
    let mut last_status = String::new();
    loop {
        let tick_at = tokio::select! {
            ev = events.recv() => {
                match ev {
                    Some(ev) => ctl.on_event(ev),
                    None => {
                        if stage != Stage::End {
                            report.end_reason = "all links closed".into();
                            ctl.begin_end(Instant::now());
                            stage = Stage::End;
                            end_started = Instant::now();
                        }
                    }
                }
                continue;
            }
            _ = &mut shutdown, if stage != Stage::End && !report.interrupted => {
                report.interrupted = true;
                report.end_reason = "interrupted".into();
                let now = Instant::now();
                ctl.begin_end(now);
                stage = Stage::End;
                end_started = now;
                continue;
            }
            at = supervisor.tick() => at,
        };
        // Schedule on the tick's own instant, not on when the loop got to run: periodic
        // sends then keep their period exactly, however late a tick is served.
        let now = tick_at;
        if now >= next_heartbeat {
            ctl.gcs_heartbeat();
            next_heartbeat = advance(next_heartbeat, ctl.dur(timing.heartbeat_period), now);
        }
        ctl.pump_commands(now);
        ctl.supervise(now, stage == Stage::Launch || stage == Stage::Episode);
        if stage != Stage::End {
            // Agents that failed to launch are being brought down meanwhile.
            ctl.end_step(now);
        }
        if stage != Stage::End {
            if let Some(end) = max_end {
                if now >= end {
                    report.end_reason = "max duration reached".into();
                    ctl.begin_end(now);
                    stage = Stage::End;
                    end_started = now;
                }
            }
        }
        match stage {
            Stage::Preflight => {
                let missing: Vec<String> = ctl
                    .vehicles
                    .iter()
                    .filter(|v| !matches!(v.phase, Phase::Healthy))
                    .map(|v| format!("{} ({})", v.id, match v.phase { Phase::Waiting => "never heard", _ => "no 3D fix or position" }))
                    .collect();
                if missing.is_empty() {
                    stage = Stage::Launch;
                } else if now.duration_since(ctl.start) > ctl.dur(timing.preflight_timeout) {
                    let agents_ok = ctl.vehicles.iter().filter(|v| v.agent.is_some() && v.phase == Phase::Healthy).count();
                    let targets_ok = ctl.vehicles.iter().filter(|v| v.agent.is_none() && v.phase == Phase::Healthy).count();
                    if ctl.cfg.allow_missing && agents_ok > 0 && targets_ok == 2 {
                        tracing::warn!("flying without: {}", missing.join(", "));
                        stage = Stage::Launch;
                    } else {
                        let why = format!("not ready after {:.0} s: {}", timing.preflight_timeout.as_secs_f64(), missing.join(", "));
                        report.preflight_error = Some(why.clone());
                        report.end_reason = "preflight refused".into();
                        ctl.begin_end(now);
                        stage = Stage::End;
                        end_started = now;
                    }
                }
            }
            Stage::Launch => {
                let agents: Vec<&Vehicle> = ctl.vehicles.iter().filter(|v| v.agent.is_some()).collect();
                let settled = agents.iter().all(|v| matches!(v.phase, Phase::Swarm | Phase::Failed | Phase::Ending | Phase::Landed | Phase::Waiting | Phase::Discovered));
                let flying = agents.iter().filter(|v| v.phase == Phase::Swarm).count();
                if settled && flying > 0 {
                    tracing::info!(flying, "swarm airborne: episode starts");
                    stage = Stage::Episode;
                    next_decision = now;
                } else if settled {
                    report.end_reason = "no agent reached the swarm".into();
                    ctl.begin_end(now);
                    stage = Stage::End;
                    end_started = now;
                }
            }
            Stage::Episode => {
                if now >= next_decision {
                    tick += 1;
                    let linked = ctl.decide(now, tick, &mut policy, deadline, &mut report);
                    last_linked = Some(linked);
                    report.decisions = tick;
                    if linked {
                        report.linked_decisions += 1;
                    }
                    next_decision += decision_period;
                    next_resend = now + ctl.dur(timing.resend_period);
                    if tick >= mission.task.episode_steps {
                        report.end_reason = "episode complete".into();
                        ctl.begin_end(now);
                        stage = Stage::End;
                        end_started = now;
                    }
                } else if now >= next_resend {
                    ctl.send_waypoints();
                    next_resend = advance(next_resend, ctl.dur(timing.resend_period), now);
                }
            }
            Stage::End => {
                let done = ctl.end_step(now);
                if done || now.duration_since(end_started) > ctl.dur(timing.landing_timeout) {
                    break;
                }
            }
        }
        let line = ctl.status_line(tick, last_linked, report.linked_decisions);
        if line != last_status {
            if let Some(f) = ctl.cfg.status.as_mut() {
                f(&line);
            }
            last_status = line;
        }
    }
    report.coverage_pct = if report.decisions > 0 { 100.0 * report.linked_decisions as f64 / report.decisions as f64 } else { 0.0 };
    for (_, fault) in &policy.fallbacks {
        *report.fallbacks_by_reason.entry(fault.to_string()).or_insert(0) += 1;
    }
    report.fallbacks = policy.fallbacks.len();
    report.rejected_unsigned = ctl.cfg.link_stats.iter().map(|s| s.rejected_unsigned.load(std::sync::atomic::Ordering::Relaxed)).sum();
    ctl.cfg.tlog.flush();
    report.frames_logged = ctl.cfg.tlog.frames;
    if let Some(w) = ctl.cfg.decisions.as_mut() {
        let _ = w.flush();
    }
    report.vehicles = ctl
        .vehicles
        .iter()
        .map(|v| VehicleReport {
            sysid: v.id.sysid,
            network: v.id.network,
            role: match v.agent {
                Some(i) => format!("agent {}", i + 1),
                None => "target".into(),
            },
            final_phase: v.phase,
            end_action_acked: v.end_action_acked,
            commands_sent: v.commands_sent,
            retries: v.retries,
            history: v.history.clone(),
            events: v.events.clone(),
        })
        .collect();
    report
}

/// One decision, as pure computation: what the policy chose and where each agent goes.
#[derive(Debug, Clone, PartialEq)]
pub struct TickPlan {
    /// Whether T1 and T2 were linked on the positions the decision used.
    pub linked: bool,
    pub actions: Vec<Action>,
    /// The next waypoint of each active agent (map coordinates, inside the geofence).
    pub waypoints: Vec<Option<Point>>,
}

/// The decision step of the control loop: graph, policy (with per-agent fallback; a policy
/// slower than `deadline` has all its decisions replaced), then waypoints one step away from
/// the previous waypoint (if the agent reached it) or from where the agent is, clamped to the
/// geofence.
pub fn plan_tick(
    task: &bridging::TaskConfig,
    fence: &swarm_mission::Geofence,
    world: &World,
    previous: &[Option<Point>],
    policy: &mut WithFallback,
    deadline: Duration,
) -> TickPlan {
    let n = world.agents.len();
    let graph = world.graph(task.comm_range);
    let linked = graph.connected(n, n + 1);
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); n];
    let started = std::time::Instant::now();
    policy.primary.decide(task, world, &graph, &mut out);
    if started.elapsed() > deadline {
        out.fill(Err(bridging::PolicyFault::Deadline));
    }
    policy.repair(task, world, &graph, &mut out);
    let mut actions = Vec::with_capacity(n);
    let mut waypoints = Vec::with_capacity(n);
    for i in 0..n {
        let action = out[i].clone().unwrap_or(Action::HOLD);
        actions.push(action);
        waypoints.push(world.active[i].then(|| {
            let measured = world.agents[i];
            let base = match previous[i] {
                Some(w) if w.dist(measured) < task.step / 2.0 => w,
                _ => measured,
            };
            fence.clamp(apply_action(task, base, action))
        }));
    }
    TickPlan { linked, actions, waypoints }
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

/// Why the last command failed, if it did.
fn refusal(outcome: &Option<(MavCmd, CmdOutcome)>) -> Option<String> {
    match outcome {
        Some((_, CmdOutcome::Refused(r))) => Some(r.clone()),
        Some((_, CmdOutcome::TimedOut)) => Some("no COMMAND_ACK".into()),
        _ => None,
    }
}

fn new_vehicle(id: VehicleId, link: usize, agent: Option<usize>, now: Instant) -> Vehicle {
    Vehicle {
        id,
        link,
        agent,
        phase: Phase::Waiting,
        tel: Telemetry::default(),
        pending: None,
        outcome: None,
        streams_requested: false,
        phase_since: now,
        lost: false,
        waypoint: None,
        last_action: Action::HOLD,
        history: vec![(0.0, Phase::Waiting)],
        events: Vec::new(),
        commands_sent: 0,
        retries: 0,
        end_action_acked: false,
        end_mode: copter_mode::RTL,
        end_retry_at: None,
    }
}

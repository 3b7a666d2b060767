//! The supervisor: every tick, each vehicle's state is compared with what the vehicle
//! itself reports, and moved on.
//!
//! It holds the lifecycle rules and nothing else: no sockets, no clock of its own (the
//! hub passes `now`), no policy. Its output is a list of [`Request`]s (commands, stream and
//! parameter requests) that the hub sends. The rules, in the words of the README:
//!
//! * **Preflight**: ready = 3D fix, a fresh position, the EKF using it (EKF_STATUS_REPORT),
//!   ArduPilot's prearm checks passing (the SYS_STATUS prearm health bit), when the vehicle
//!   reports those.
//! * **Launch**: GUIDED, ARM, TAKEOFF, each with a limit; an ARM refused with FAILED or
//!   TEMPORARILY_REJECTED (what ArduCopter answers while its prearm checks fail after boot) is
//!   asked again until the arming limit, and a refusal names the last PreArm text. An agent
//!   that cannot launch is dropped from the swarm with the reason, and brought down.
//! * **Relaying** means: in GUIDED, armed, airborne, position fresh. Anything else takes the
//!   agent out of the graph at once: silence or missing positions for now (it rejoins by
//!   itself), a mode change, a disarm or a landing for good. A mode change that the
//!   controller did not ask for while the link was up is a pilot's override and is never
//!   fought; one found after a link outage (or announced by a failsafe STATUSTEXT) is a
//!   failsafe, taken back only if the mission says `supervision.on_failsafe: resume` and the
//!   agent is still airborne and armed.
//! * **Ending**: the end action is re-asked until acknowledged (RTL refused: LAND); an agent
//!   counts as landed only on telemetry newer than its last command (disarmed, or
//!   EXTENDED_SYS_STATE on the ground).

#![allow(deprecated)]

use super::autopilot::Mode;
use super::command::Outcome;
use super::config::Timing;
use super::vehicle::{Phase, Release, Role, Suspension, Vehicle};
use mavlink::dialects::ardupilotmega::{MavCmd, MavLandedState};
use swarm_mission::{Mission, Supervision};
use std::time::Duration;
use tokio::time::Instant;

/// What the supervisor asks the hub to send to a vehicle.
#[derive(Debug, Clone, PartialEq)]
pub enum Request {
    /// A tracked COMMAND_LONG.
    Command(MavCmd, [f32; 7]),
    /// SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM for the telemetry the controller reads.
    Streams,
    /// PARAM_REQUEST_READ of the GCS-failsafe parameters.
    ReadParams,
}

/// The telemetry the controller reads, with the rate it asks for (Hz): GLOBAL_POSITION_INT,
/// GPS_RAW_INT, EXTENDED_SYS_STATE, SYS_STATUS, EKF_STATUS_REPORT (HEARTBEAT comes at 1 Hz
/// unasked).
pub const STREAMS_READ: [(u32, f32); 5] = [(33, 10.0), (24, 2.0), (245, 2.0), (1, 1.0), (193, 1.0)];

/// What an autopilot streams in the groups a GCS asks for that the controller never reads:
/// ATTITUDE, LOCAL_POSITION_NED and VFR_HUD (10, 10 and 4 Hz at the bundled SITL's defaults).
/// The controller stops them (SET_MESSAGE_INTERVAL -1) when no `--forward` ground station is
/// attached: 24 of the 42 frames a SITL vehicle would send each second, which on a radio shared
/// by a swarm (and on the controller's one event loop at 1000 vehicles) is most of the load.
pub const STREAMS_UNREAD: [u32; 3] = [30, 32, 74];

/// The parameters read from every ArduPilot agent: the GCS failsafe and whose heartbeats it
/// counts. ArduPilot 4.7 calls the second `MAV_GCS_SYSID`; earlier versions `SYSID_MYGCS`.
/// (Each autopilot's list: [`super::autopilot::Autopilot::failsafe_params`].)
pub const GCS_PARAMS: [&str; 3] = ["FS_GCS_ENABLE", "MAV_GCS_SYSID", "SYSID_MYGCS"];

/// Reads a reboot from a vehicle's boot clock (GLOBAL_POSITION_INT.time_boot_ms, before the
/// vehicle ingests it): a jump back of more than 5 s means the autopilot restarted, so its
/// streams and parameters are asked for again, and the next [`Ctx::step`] takes it out of the
/// swarm. `t` is mission time, for the record.
pub fn watch_boot_clock(v: &mut Vehicle, time_boot_ms: u32, t: f64) {
    let Some(old) = v.tel.boot_ms else { return };
    if time_boot_ms.saturating_add(5000) < old {
        rebooted(v, old, time_boot_ms, t);
    }
}

/// The same from ESTIMATOR_STATUS.time_usec (PX4's boot clock too): a rebooted PX4 sends no
/// GLOBAL_POSITION_INT until its estimator has a global position again, tens of seconds
/// later, but its ESTIMATOR_STATUS from boot; without this its reboot would read as a
/// pilot's switch to POSCTL.
pub fn watch_estimator_clock(v: &mut Vehicle, time_usec: u64, t: f64) {
    let ms = u32::try_from(time_usec / 1000).unwrap_or(u32::MAX);
    let old = v.tel.estimator_ms.replace(ms);
    if let Some(old) = old.filter(|&old| ms.saturating_add(5000) < old) {
        rebooted(v, old, ms, t);
    }
}

fn rebooted(v: &mut Vehicle, old: u32, new: u32, t: f64) {
    let msg = format!("t={t:.1}s: its boot clock went back ({old} ms -> {new} ms): the autopilot rebooted");
    tracing::warn!(vehicle = %v.id, "{msg}");
    v.event(msg);
    v.streams_requested = None;
    v.params_requested = false;
    v.rebooted = true;
    // Both clocks start again: neither reads this reboot a second time.
    v.tel.boot_ms = None;
    v.tel.estimator_ms = None;
}

/// What the supervisor works with this tick.
pub struct Ctx<'a> {
    pub now: Instant,
    /// Mission time (seconds since start, unscaled), for the record.
    pub t: f64,
    /// Every limit, already scaled to the run's clock.
    pub timing: &'a Timing,
    /// Seconds of mission time per second of the clock (the SITL's speedup).
    pub time_scale: f64,
    pub mission: &'a Mission,
    /// Whether agents that are ready may be launched now.
    pub launching: bool,
}

/// DO_SET_MODE to `mode`, as `v`'s autopilot encodes it.
fn set_mode(v: &Vehicle, mode: Mode) -> Request {
    Request::Command(MavCmd::MAV_CMD_DO_SET_MODE, v.ap().set_mode_params(mode))
}

/// The launch's takeoff, as `v`'s autopilot takes it (`None`: PX4 climbs on its setpoint
/// stream in OFFBOARD).
fn takeoff(v: &Vehicle, alt_m: f64) -> Option<Request> {
    v.ap().takeoff_params(alt_m).map(|p| Request::Command(MavCmd::MAV_CMD_NAV_TAKEOFF, p))
}

fn arm() -> Request {
    Request::Command(MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
}

/// What every launch phase reads of a vehicle before it acts ([`Ctx::launch_step`]).
struct LaunchState {
    /// The agent's altitude, metres above home.
    alt: f64,
    /// A command is still awaiting its ACK.
    busy: bool,
    /// The last command's outcome, once it has one (taken only when none is awaiting).
    outcome: Option<(MavCmd, Outcome)>,
    /// A HEARTBEAT came after the last command was sent.
    hb_after_cmd: bool,
    /// The vehicle shows the control mode (GUIDED, OFFBOARD), and its name.
    in_control: bool,
    out_of_control: bool,
    control: &'static str,
}

impl LaunchState {
    fn of(sup: &Ctx<'_>, v: &mut Vehicle) -> LaunchState {
        let agent = v.agent().expect("agents launch");
        let busy = v.cmd.busy();
        let in_control = v.in_control();
        LaunchState {
            alt: sup.mission.agents[agent].altitude_m,
            busy,
            outcome: if busy { None } else { v.cmd.take_outcome() },
            hb_after_cmd: v.tel.heartbeat.is_some_and(|h| sup.after_last_command(v, h)),
            in_control,
            out_of_control: v.tel.mode.is_some() && !in_control,
            control: v.ap().control_name(),
        }
    }
}


impl Ctx<'_> {
    fn supervision(&self) -> Supervision {
        self.mission.supervision
    }

    /// Moves `v` to `phase`, recording the change.
    pub fn enter(&self, v: &mut Vehicle, phase: Phase) {
        if v.phase != phase {
            tracing::info!(vehicle = %v.id, from = %v.phase, to = %phase, t = self.t, "state change");
            v.phase = phase.clone();
            v.phase_since = self.now;
            v.history.push((self.t, phase));
        }
    }

    fn mission_secs(&self, d: std::time::Duration) -> f64 {
        d.as_secs_f64() * self.time_scale
    }

    fn fresh_position(&self, v: &Vehicle) -> bool {
        v.tel.position.is_some_and(|(_, _, at)| self.now.duration_since(at) <= self.timing.max_position_age)
    }

    fn silent(&self, v: &Vehicle) -> bool {
        v.tel.heard.is_none_or(|h| self.now.duration_since(h) > self.timing.lost_after)
    }

    /// Telemetry item `at` says something about the last command only if newer than it.
    fn after_last_command(&self, v: &Vehicle, at: Instant) -> bool {
        v.cmd.last_sent.is_none_or(|s| at > s)
    }

    /// Why a vehicle is not ready for flight, or `None` when it is.
    pub fn not_ready(&self, v: &Vehicle) -> Option<String> {
        if v.tel.heard.is_none() {
            return Some("never heard".into());
        }
        if self.silent(v) {
            return Some("silent".into());
        }
        if !v.tel.fix_3d {
            return Some("no 3D GPS fix".into());
        }
        if !self.fresh_position(v) {
            return Some("no position".into());
        }
        if matches!(v.role, Role::Target(_)) {
            return None;
        }
        if let Some(why) = v.autopilot_mismatch() {
            return Some(why);
        }
        if v.tel.ekf_ok == Some(false) {
            return Some(if v.ap() == super::autopilot::Autopilot::Px4 { "estimator without an absolute position yet (ESTIMATOR_STATUS)" } else { "EKF not using GPS yet" }.into());
        }
        // PX4 flies its setpoints relative to home and returns to it: home must be set.
        if v.ap() == super::autopilot::Autopilot::Px4 && v.tel.home.is_none() {
            return Some("no home position yet (HOME_POSITION)".into());
        }
        match v.tel.prearm_ok {
            Some(false) => Some(match &v.last_prearm_text {
                Some(t) => format!("prearm checks failing (last: \"{t}\")"),
                None => "prearm checks failing".into(),
            }),
            Some(true) => None,
            // An autopilot that does not report the prearm bit: give its SYS_STATUS a
            // moment to arrive before trusting the fix alone.
            None if self.now.duration_since(v.phase_since) < self.timing.heartbeat_period * 2 => Some("waiting for SYS_STATUS".into()),
            None => None,
        }
    }

    /// One tick for one vehicle: discovery, health, links, launch and the swarm checks.
    pub fn step(&self, v: &mut Vehicle) -> Vec<Request> {
        let mut out = Vec::new();
        if v.phase == Phase::Waiting {
            if v.tel.heard.is_none() {
                return out;
            }
            self.enter(v, Phase::Discovered);
        }
        self.keep_streams(v, &mut out);
        if v.agent().is_some() && !v.params_requested {
            v.params_requested = true;
            out.push(Request::ReadParams);
        }
        let silent = self.silent(v);
        // A rebooted ArduCopter sends HEARTBEATs (STABILIZE, disarmed) before any message with
        // its boot clock, so the controller may have just read its reboot as a pilot's mode
        // switch; the clock going back soon after (within the time it takes to ask for its
        // streams again and hear them) says what it was.
        let misread_reboot = matches!(v.phase, Phase::Released(Release::PilotOverride { .. }))
            && self.now.duration_since(v.phase_since) <= 2 * self.timing.lost_after;
        if std::mem::take(&mut v.rebooted) && (v.phase.in_swarm() || v.phase.launching() || misread_reboot) {
            let msg = format!("t={:.1}s: its autopilot rebooted; out of the swarm", self.t);
            tracing::warn!(vehicle = %v.id, "{msg}");
            v.event(msg);
            self.enter(v, Phase::Released(Release::Rebooted));
            return out;
        }
        match v.phase.clone() {
            Phase::Discovered if self.not_ready(v).is_none() => self.enter(v, Phase::Ready),
            Phase::Ready if self.not_ready(v).is_some() && !self.launching => self.enter(v, Phase::Discovered),
            Phase::Ready if self.launching && v.agent().is_some() => {
                v.launch_point = v.tel.position.map(|(g, _, _)| g);
                out.push(set_mode(v, Mode::Control));
                v.step_started = Some(self.now);
                self.enter(v, Phase::SettingGuided);
            }
            p if p.launching() => self.launch_step(v, &mut out),
            p if p.in_swarm() => self.swarm_step(v, silent, &mut out),
            _ => {}
        }
        if silent && !v.was_silent && v.tel.heard.is_some() {
            v.was_silent = true;
            if !v.phase.in_swarm() {
                let s = v.tel.heard.map(|h| self.mission_secs(self.now.duration_since(h))).unwrap_or(0.0);
                v.event(format!("silent for {s:.1} s at t={:.1}s", self.t));
            }
        } else if !silent && v.was_silent && !v.phase.in_swarm() {
            v.was_silent = false;
        }
        out
    }

    /// Asks for the telemetry streams when first heard, and again whenever heartbeats go on
    /// but the streams stop (a lost stream-rate setting, an autopilot reboot).
    ///
    /// "The streams stop" means no streamed message at all ([`Telemetry::streamed`]), not
    /// "no position": PX4 streams SYS_STATUS, GPS_RAW_INT, EXTENDED_SYS_STATE and
    /// ESTIMATOR_STATUS from boot but GLOBAL_POSITION_INT only once its estimator has a
    /// global position (EKF2's `PublishGlobalPosition`), tens of seconds after a cold boot;
    /// asking again then changes nothing, and the preflight waits with "no position". A
    /// vehicle whose positions stop after it had some while the rest of its telemetry goes on
    /// (and its estimator does not say it lost its position) is asked for them again (one
    /// event per outage).
    ///
    /// [`Telemetry::streamed`]: super::vehicle::Telemetry::streamed
    fn keep_streams(&self, v: &mut Vehicle, out: &mut Vec<Request>) {
        let stale = |at: Option<Instant>| at.is_none_or(|a| self.now.duration_since(a) > self.timing.stream_stale_after);
        let pos_at = v.tel.position.map(|(_, _, p)| p);
        if !stale(pos_at) {
            v.positions_stopped = false;
        }
        let due = match v.streams_requested {
            // At the first HEARTBEAT, which says whose streams to ask for.
            None => v.tel.heartbeat.is_some(),
            Some(at) => {
                let hb_fresh = v.tel.heartbeat.is_some_and(|h| self.now.duration_since(h) <= self.timing.lost_after);
                let asked_long_ago = self.now.duration_since(at) > self.timing.stream_stale_after;
                let streams_stopped = stale(v.tel.streamed);
                // Not while its estimator says it has no position (a PX4 warming up again
                // after a reboot, a GPS loss): it has none to send.
                let positions_stopped = pos_at.is_some() && stale(pos_at) && v.tel.ekf_ok != Some(false);
                hb_fresh && asked_long_ago && (streams_stopped || positions_stopped)
            }
        };
        if due {
            if v.streams_requested.is_some() {
                if stale(v.tel.streamed) {
                    tracing::info!(vehicle = %v.id, "heartbeats but no telemetry: streams asked for again");
                    v.event(format!("no telemetry at t={:.1}s while its heartbeat went on: streams asked for again", self.t));
                } else if !v.positions_stopped {
                    v.positions_stopped = true;
                    tracing::info!(vehicle = %v.id, "its other telemetry goes on but its positions stopped: asked for again");
                    v.event(format!("no position at t={:.1}s while its other telemetry went on: positions asked for again", self.t));
                }
            }
            v.streams_requested = Some(self.now);
            out.push(Request::Streams);
        }
    }

    /// An agent that cannot launch: out of the swarm with the reason, then brought down at
    /// once (LAND if it is on the ground, which disarms it; the mission's end action if it
    /// is in the air), so that no vehicle is left armed without a command.
    pub fn fail_launch(&self, v: &mut Vehicle, why: String, out: &mut Vec<Request>) {
        tracing::warn!(vehicle = %v.id, "{why}");
        v.event(format!("t={:.1}s: {why}; dropped from the swarm", self.t));
        self.enter(v, Phase::Released(Release::LaunchFailed(why)));
        let low = v.tel.position.map(|(_, rel, _)| rel < 1.0).unwrap_or(true);
        let mode = if low { Mode::Land } else { self.end_mode() };
        self.begin_ending(v, mode, out);
    }

    pub fn end_mode(&self) -> Mode {
        match self.mission.end_action {
            swarm_mission::EndAction::Rtl => Mode::Rtl,
            swarm_mission::EndAction::Land => Mode::Land,
        }
    }

    /// Sends the end action (`mode`) and moves to Ending.
    pub fn begin_ending(&self, v: &mut Vehicle, mode: Mode, out: &mut Vec<Request>) {
        tracing::info!(vehicle = %v.id, "end action {}", v.ap().mode_name(v.ap().custom_mode(mode)));
        v.end_mode = mode;
        v.retry_at = None;
        out.push(set_mode(v, mode));
        self.enter(v, Phase::Ending);
    }

    fn step_overdue(&self, v: &Vehicle, limit: std::time::Duration) -> bool {
        v.step_started.is_some_and(|s| self.now.duration_since(s) > limit)
    }

    /// One step of an agent's launch: the phase's own method.
    fn launch_step(&self, v: &mut Vehicle, out: &mut Vec<Request>) {
        let s = LaunchState::of(self, v);
        match v.phase {
            Phase::SettingGuided => self.launch_setting_control(v, s, out),
            Phase::Arming => self.launch_arming(v, s, out),
            Phase::TakingOff => self.launch_taking_off(v, s, out),
            _ => {}
        }
    }

    /// Waiting for the control mode (GUIDED, OFFBOARD) to show, then arming.
    fn launch_setting_control(&self, v: &mut Vehicle, s: LaunchState, out: &mut Vec<Request>) {
        let LaunchState { busy, outcome, hb_after_cmd, in_control, control, .. } = s;
        let secs = |d| self.mission_secs(d);
        // The ACK, or the effect once a retry went unanswered too: on a lossy link
        // the ACKs may be lost while the HEARTBEAT already shows GUIDED.
        if in_control && hb_after_cmd && (!busy || v.cmd.retried()) {
            v.cmd.settle();
            v.retry_at = None;
            out.push(arm());
            v.step_started = Some(self.now);
            self.enter(v, Phase::Arming);
        } else if let Some((_, o)) = outcome.filter(|(_, o)| *o != Outcome::Accepted) {
            if o.is_transient() && !self.step_overdue(v, self.timing.mode_timeout) {
                v.retry_at = Some(self.now + self.timing.arm_retry_period);
            } else {
                self.fail_launch(v, format!("{control} refused: {}", o.describe()), out);
            }
        } else if v.retry_at.is_some_and(|r| self.now >= r) && !busy {
            // A transient refusal: PX4 answers TEMPORARILY_REJECTED to OFFBOARD until
            // its setpoint stream counts (the hub streams from before the switch).
            v.retry_at = None;
            out.push(set_mode(v, Mode::Control));
        } else if self.step_overdue(v, self.timing.mode_timeout) && !busy {
            self.fail_launch(v, format!("{control} not shown in its HEARTBEAT within {:.0} s", secs(self.timing.mode_timeout)), out);
        }
    }

    /// Waiting for the vehicle to arm, then taking off.
    fn launch_arming(&self, v: &mut Vehicle, s: LaunchState, out: &mut Vec<Request>) {
        let LaunchState { alt, busy, outcome, hb_after_cmd, in_control, out_of_control, .. } = s;
        let secs = |d| self.mission_secs(d);
        if v.tel.armed && hb_after_cmd && in_control && (!busy || v.cmd.retried()) {
            v.cmd.settle();
            v.retry_at = None;
            out.extend(takeoff(v, alt));
            v.step_started = Some(self.now);
            self.enter(v, Phase::TakingOff);
        } else if hb_after_cmd && out_of_control && !busy {
            let mode = v.tel.mode.unwrap_or(0);
            self.release_for_mode(v, mode, out);
        } else if let Some((_, o)) = outcome.filter(|(_, o)| *o != Outcome::Accepted) {
            let last = v.last_prearm_text.clone().map(|t| format!("; last: \"{t}\"")).unwrap_or_default();
            if o.is_transient() && !self.step_overdue(v, self.timing.arm_timeout) {
                // ArduCopter refuses arming for a while after boot: ask again.
                if v.retry_at.is_none() {
                    tracing::info!(vehicle = %v.id, "arming refused ({}{last}): asking again", o.describe());
                }
                v.retry_at = Some(self.now + self.timing.arm_retry_period);
            } else if o.is_transient() {
                self.fail_launch(v, format!("arming refused for {:.0} s: {}{last}", secs(self.timing.arm_timeout), o.describe()), out);
            } else {
                self.fail_launch(v, format!("arming refused: {}{last}", o.describe()), out);
            }
        } else if v.retry_at.is_some_and(|r| self.now >= r) && !busy {
            v.retry_at = None;
            out.push(arm());
        } else if self.step_overdue(v, self.timing.arm_timeout) && !busy && v.retry_at.is_none() {
            self.fail_launch(v, format!("not armed within {:.0} s", secs(self.timing.arm_timeout)), out);
        }
    }

    /// Waiting for the climb to the agent's altitude, then relaying.
    fn launch_taking_off(&self, v: &mut Vehicle, s: LaunchState, out: &mut Vec<Request>) {
        let LaunchState { alt, busy, outcome, hb_after_cmd, in_control, out_of_control, control } = s;
        let secs = |d| self.mission_secs(d);
        let climbed = self.fresh_position(v) && v.tel.position.is_some_and(|(_, rel, _)| rel >= 0.9 * alt);
        if climbed && v.tel.armed && in_control {
            v.cmd.settle();
            v.reached_swarm = true;
            self.enter(v, Phase::Relaying);
        } else if let Some((_, o)) = outcome.filter(|(_, o)| *o != Outcome::Accepted) {
            // ArduCopter refuses a takeoff once the vehicle has left the ground: a
            // retry (after a lost ACK) of a takeoff that has begun is refused while
            // the first one climbs. That is no failure; the takeoff limit still holds.
            let climbing = v.tel.armed && in_control && (v.tel.airborne() || v.tel.position.is_some_and(|(_, rel, _)| rel > 0.3));
            let ready = v.tel.armed && in_control;
            if climbing && v.cmd.retries > 0 {
                v.event(format!("t={:.1}s: a resent takeoff was refused ({}) while the first one climbs: waiting for the altitude", self.t, o.describe()));
            } else if o.is_transient() && ready && !self.step_overdue(v, self.timing.takeoff_timeout) {
                // Still armed in GUIDED on the ground: ask again (within the takeoff limit;
                // a disarm meanwhile ends the launch below).
                v.event(format!("t={:.1}s: takeoff refused ({}) while armed in {control}: asking again", self.t, o.describe()));
                v.retry_at = Some(self.now + self.timing.arm_retry_period);
            } else {
                self.fail_launch(v, format!("takeoff refused: {}", o.describe()), out);
            }
        } else if hb_after_cmd && !busy && out_of_control {
            let mode = v.tel.mode.unwrap_or(0);
            self.release_for_mode(v, mode, out);
        } else if hb_after_cmd && !busy && !v.tel.armed {
            self.fail_launch(v, "disarmed during the takeoff".into(), out);
        } else if v.retry_at.is_some_and(|r| self.now >= r) && !busy {
            v.retry_at = None;
            out.extend(takeoff(v, alt));
        } else if self.step_overdue(v, self.timing.takeoff_timeout) && !busy {
            self.fail_launch(v, format!("did not reach {alt:.0} m within {:.0} s", secs(self.timing.takeoff_timeout)), out);
        }
    }

    /// A mode the controller did not ask for: a failsafe (after an outage, or announced by a
    /// failsafe STATUSTEXT) or a pilot's override.
    fn release_for_mode(&self, v: &mut Vehicle, mode: u32, out: &mut Vec<Request>) {
        let text = v.failsafe_text_since(self.now - self.timing.failsafe_text_window.min(self.now.duration_since(v.phase_since)));
        let during_outage = v.was_silent;
        // A failsafe shows three ways: the link was out when it happened, ArduPilot announced
        // it (STATUSTEXT, which a lossy link may lose), or the HEARTBEAT says CRITICAL (every
        // heartbeat, while any failsafe is active).
        let text = text.or_else(|| v.tel.failsafe_state.then(|| "HEARTBEAT system_status CRITICAL".to_string()));
        let release = if during_outage || text.is_some() {
            Release::Failsafe { mode, during_outage, text }
        } else {
            Release::PilotOverride { mode }
        };
        let msg = format!("t={:.1}s: {}; out of the graph", self.t, release.describe(v.ap()));
        tracing::warn!(vehicle = %v.id, "{msg}");
        v.event(msg);
        let resumable = matches!(release, Release::Failsafe { during_outage: true, .. })
            && self.supervision().resume_after_failsafe
            && v.tel.armed
            && v.tel.airborne()
            && v.phase.in_swarm();
        if resumable {
            v.event(format!("t={:.1}s: still airborne after the outage: taken back (supervision.on_failsafe: resume)", self.t));
            out.push(set_mode(v, Mode::Control));
            v.step_started = Some(self.now);
            self.enter(v, Phase::Resuming);
        } else {
            self.enter(v, Phase::Released(release));
        }
    }

    fn swarm_step(&self, v: &mut Vehicle, silent: bool, out: &mut Vec<Request>) {
        if silent {
            if v.phase != Phase::Suspended(Suspension::Silent) && v.phase != Phase::Resuming {
                let s = v.tel.heard.map(|h| self.mission_secs(self.now.duration_since(h))).unwrap_or(0.0);
                let msg = format!("silent for {s:.1} s at t={:.1}s: lost, removed from the graph", self.t);
                tracing::warn!(vehicle = %v.id, "{msg}");
                v.event(msg);
                v.was_silent = true;
                self.enter(v, Phase::Suspended(Suspension::Silent));
            }
            return;
        }
        let Some(hb) = v.tel.heartbeat else { return };
        // Judge the heartbeat only once it is newer than our last command (a mode change in
        // flight shows a moment after its ACK).
        // After a silence, only a heartbeat from after it says what the vehicle does now (the
        // first frames back may be positions, with the last heartbeat from before the cut).
        let since_silence = v.phase != Phase::Suspended(Suspension::Silent) || hb > v.phase_since;
        let judged = self.after_last_command(v, hb) && !v.cmd.busy() && since_silence;
        if v.phase == Phase::Resuming {
            let outcome = if v.cmd.busy() { None } else { v.cmd.take_outcome() };
            if judged && v.in_control() && v.tel.armed && v.tel.airborne() {
                v.was_silent = false;
                v.event(format!("t={:.1}s: back in {}: rejoins the graph", self.t, v.ap().control_name()));
                self.enter(v, Phase::Relaying);
            } else if outcome.is_some_and(|(_, o)| o != Outcome::Accepted) || self.step_overdue(v, self.timing.mode_timeout) {
                let mode = v.tel.mode.unwrap_or(0);
                v.event(format!("t={:.1}s: could not be taken back; left to its failsafe", self.t));
                self.enter(v, Phase::Released(Release::Failsafe { mode, during_outage: true, text: None }));
            }
            return;
        }
        if !judged {
            return;
        }
        if v.tel.mode.is_some() && !v.in_control() {
            let mode = v.tel.mode.unwrap_or(0);
            self.release_for_mode(v, mode, out);
            return;
        }
        if !v.tel.armed {
            let msg = format!("t={:.1}s: disarmed (or rebooted) in flight; out of the swarm", self.t);
            tracing::warn!(vehicle = %v.id, "{msg}");
            v.event(msg);
            self.enter(v, Phase::Released(Release::Disarmed));
            return;
        }
        if let Some((MavLandedState::MAV_LANDED_STATE_ON_GROUND, at)) = v.tel.landed_state {
            if self.after_last_command(v, at) && self.now.duration_since(at) <= self.timing.lost_after {
                v.event(format!("t={:.1}s: reports being on the ground; out of the swarm", self.t));
                self.enter(v, Phase::Released(Release::Landed));
                return;
            }
        }
        if !self.fresh_position(v) {
            if v.phase == Phase::Relaying {
                v.event(format!("t={:.1}s: no fresh position: out of the graph until it reports one", self.t));
                self.enter(v, Phase::Suspended(Suspension::NoPosition));
            }
            return;
        }
        if v.phase != Phase::Relaying {
            if v.phase == Phase::Suspended(Suspension::Silent) {
                let msg = format!("heard again at t={:.1}s: rejoins the graph", self.t);
                tracing::info!(vehicle = %v.id, "{msg}");
                v.event(msg);
            } else {
                v.event(format!("t={:.1}s: position again: rejoins the graph", self.t));
            }
            v.was_silent = false;
            self.enter(v, Phase::Relaying);
        }
    }

    /// The end of the mission for one agent: every agent the controller still commands gets
    /// the end action; a pilot's vehicle is left to the pilot, a failsafe's to its failsafe.
    pub fn begin_end(&self, v: &mut Vehicle, out: &mut Vec<Request>) {
        if v.agent().is_none() {
            return;
        }
        match &v.phase {
            Phase::Waiting | Phase::Ending | Phase::Landed => {}
            Phase::Released(Release::PilotOverride { .. } | Release::Failsafe { .. }) => {}
            _ => {
                let mode = self.end_mode();
                self.begin_ending(v, mode, out);
            }
        }
    }

    /// Whether `v` is confirmed on the ground by telemetry newer than its last command.
    pub fn confirmed_down(&self, v: &Vehicle) -> bool {
        let disarmed = v.tel.heartbeat.is_some_and(|h| self.after_last_command(v, h)) && !v.tel.armed;
        let on_ground = v
            .tel
            .landed_state
            .is_some_and(|(s, at)| s == MavLandedState::MAV_LANDED_STATE_ON_GROUND && self.after_last_command(v, at));
        disarmed || (on_ground && !v.tel.armed)
    }

    /// One tick of the end phase for `v`; true when nothing more is awaited from it.
    pub fn end_step(&self, v: &mut Vehicle, out: &mut Vec<Request>) -> bool {
        match v.phase.clone() {
            Phase::Ending => {}
            Phase::Released(r) => {
                // Released agents are not commanded; those that flew are still awaited on the
                // ground, except one a pilot holds in the air (LOITER, POSHOLD, ...). One the
                // pilot sent to RTL or LAND is coming down by itself and is awaited, as is one
                // whose own failsafe took it home after the pilot's switch, and a GCS failsafe
                // whose STATUSTEXT a lossy link lost (it looks like a pilot's). One already on
                // the ground, disarmed, is landed, whoever brought it down.
                if !v.reached_swarm {
                    return true;
                }
                if self.confirmed_down(v) {
                    self.enter(v, Phase::Landed);
                    return true;
                }
                let coming_down = matches!(r, Release::PilotOverride { mode } if v.comes_down_after_pilot(mode));
                return matches!(r, Release::PilotOverride { .. }) && !coming_down;
            }
            _ => return true,
        }
        let retry_in = self.timing.ack_timeout;
        if !v.cmd.busy() {
            match v.cmd.take_outcome() {
                Some((MavCmd::MAV_CMD_DO_SET_MODE, Outcome::Accepted)) => v.end_action_acked = true,
                Some((MavCmd::MAV_CMD_DO_SET_MODE, o @ Outcome::Refused(_))) if v.end_mode == Mode::Rtl => {
                    // ArduCopter refuses RTL without a home or GPS (PX4 too: "Switching to
                    // Return is currently not possible"); LAND needs neither.
                    let msg = format!("RTL refused ({}): LAND instead", o.describe());
                    tracing::warn!(vehicle = %v.id, "{msg}");
                    v.event(msg);
                    self.begin_ending(v, Mode::Land, out);
                    return false;
                }
                Some((_, o @ Outcome::Refused(_))) => {
                    v.event(format!("{} refused ({}): asking again", v.ap().mode_name(v.ap().custom_mode(v.end_mode)), o.describe()));
                    v.retry_at = Some(self.now + retry_in);
                }
                // Unanswered after every retry (the vehicle may be out of contact): ask again later.
                Some((_, Outcome::TimedOut)) => v.retry_at = Some(self.now + retry_in),
                _ => {}
            }
        }
        if !v.cmd.busy() && self.confirmed_down(v) {
            // One that never got as far as its takeoff (the run ended before its launch, or
            // the launch failed on the ground) is down, but it never took off: not landed.
            let took_off = v.reached_swarm || v.history.iter().any(|(_, p)| *p == Phase::TakingOff);
            if took_off {
                self.enter(v, Phase::Landed);
            } else {
                v.event(format!("t={:.1}s: on the ground, disarmed: it never took off", self.t));
                self.enter(v, Phase::Released(Release::NeverTookOff));
            }
            return true;
        }
        if !v.cmd.busy() && v.retry_at.is_some_and(|t| self.now >= t) {
            v.retry_at = None;
            out.push(set_mode(v, v.end_mode));
        }
        false
    }
}

/// The GCS heartbeat period for a downlink losing `loss` of its frames: MAVLink's 1 Hz on a
/// clean link; on a lossy one, often enough that losing every heartbeat for
/// `fs_gcs_timeout` (ArduPilot's FS_GCS_TIMEOUT, 5 s by default, after which a copter with
/// FS_GCS_ENABLE goes home) stays below [`HEARTBEAT_ALL_LOST`] per window, assuming the uplink
/// loses what the downlink does; never faster than [`FASTEST_HEARTBEAT`]. At 30 % loss a 1 Hz
/// heartbeat leaves about a 0.2 % chance every second that five in a row are lost.
pub fn heartbeat_period(base: Duration, loss: f64, fs_gcs_timeout: Duration) -> Duration {
    if !(loss > 0.0) {
        return base;
    }
    let per_window = (HEARTBEAT_ALL_LOST.ln() / loss.min(0.95).ln()).ceil().max(1.0);
    let period = fs_gcs_timeout.as_secs_f64() / per_window;
    Duration::from_secs_f64(period.clamp(FASTEST_HEARTBEAT.as_secs_f64(), base.as_secs_f64()))
}

/// The chance, per FS_GCS_TIMEOUT window, that loss alone keeps every heartbeat from a vehicle.
pub const HEARTBEAT_ALL_LOST: f64 = 1e-6;
/// The fastest GCS heartbeat (mission time): 5 Hz.
pub const FASTEST_HEARTBEAT: Duration = Duration::from_millis(200);
/// ArduPilot's default FS_GCS_TIMEOUT.
pub const FS_GCS_TIMEOUT_DEFAULT: Duration = Duration::from_secs(5);

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: Duration = Duration::from_secs(1);

    #[test]
    fn a_clean_link_keeps_mavlinks_1_hz_heartbeat() {
        assert_eq!(heartbeat_period(BASE, 0.0, FS_GCS_TIMEOUT_DEFAULT), BASE);
        assert_eq!(heartbeat_period(BASE, f64::NAN, FS_GCS_TIMEOUT_DEFAULT), BASE);
        // 5 % loss: five heartbeats per 5 s already make 0.05^5 < 1e-6.
        assert_eq!(heartbeat_period(BASE, 0.05, FS_GCS_TIMEOUT_DEFAULT), BASE);
    }

    #[test]
    fn a_lossy_link_gets_heartbeats_often_enough_to_keep_the_gcs_failsafe_away() {
        let p = heartbeat_period(BASE, 0.3, FS_GCS_TIMEOUT_DEFAULT);
        // 0.3^12 < 1e-6 <= 0.3^11: twelve heartbeats per 5 s window.
        assert!((p.as_secs_f64() - 5.0 / 12.0).abs() < 1e-9, "{p:?}");
        let per_window = FS_GCS_TIMEOUT_DEFAULT.as_secs_f64() / p.as_secs_f64();
        assert!(0.3f64.powf(per_window.round()) <= HEARTBEAT_ALL_LOST);
        assert_eq!(heartbeat_period(BASE, 0.9, FS_GCS_TIMEOUT_DEFAULT), FASTEST_HEARTBEAT);
        assert_eq!(heartbeat_period(BASE, 1.0, FS_GCS_TIMEOUT_DEFAULT), FASTEST_HEARTBEAT);
    }
}

//! What a flight is given: the mission, its links, the policy, and every time limit.
//!
//! [`Timing`] holds every wait the controller makes, in mission (unscaled) seconds; the
//! controller divides them by [`FlightConfig::time_scale`] (the SITL's speedup in `sim`).
//! Nothing here runs: the hub in [`super`] reads it.

use crate::link::LinkTx;
use crate::tlog::Tlog;
use bridging::Policy;
use std::io::Write;
use std::time::Duration;
use swarm_mission::Mission;

/// Timeouts and rates, in mission (unscaled) seconds. Every wait of the controller is here.
#[derive(Debug, Clone)]
pub struct Timing {
    pub supervisor_period: Duration,
    pub heartbeat_period: Duration,
    pub resend_period: Duration,
    /// PX4's OFFBOARD setpoint stream: one setpoint at least this often to every PX4 agent
    /// (PX4 wants above 2 Hz, and leaves OFFBOARD after COM_OF_LOSS_T, 1 s, without one).
    pub setpoint_period: Duration,
    /// A vehicle silent this long is lost (leaves the graph) until heard again.
    pub lost_after: Duration,
    /// Positions older than this are never used.
    pub max_position_age: Duration,
    /// Heartbeats go on but no position for this long: the telemetry streams are asked for
    /// again (an autopilot that rebooted or lost its stream rates).
    pub stream_stale_after: Duration,
    pub ack_timeout: Duration,
    pub retries: u8,
    /// How long every vehicle may take to be heard and pass its checks (3D fix, EKF,
    /// ArduPilot's prearm checks). ArduCopter refuses to arm for about 40 s after boot.
    pub preflight_timeout: Duration,
    /// A refused ARM (prearm checks failing) is asked again this often, within the arming limit.
    pub arm_retry_period: Duration,
    /// GUIDED must show in the HEARTBEAT within this long of the request.
    pub mode_timeout: Duration,
    /// Arming must show in the HEARTBEAT within this long (refusals retried meanwhile).
    pub arm_timeout: Duration,
    pub takeoff_timeout: Duration,
    /// The launch as a whole (from the first GUIDED request to the last agent at altitude).
    pub launch_timeout: Duration,
    pub landing_timeout: Duration,
    /// A failsafe STATUSTEXT this recent explains a mode change the controller did not ask.
    pub failsafe_text_window: Duration,
    /// Decisions on a shared grid instead of from the episode's start: `Some((epoch,
    /// offset))`, on the runtime's clock (not scaled), puts each decision at the first
    /// `epoch + offset + k * period` from the episode's start on. The onboard mode aligns its
    /// controller's decisions just after the mesh task's (see `crate::agent`).
    pub decision_grid: Option<(tokio::time::Instant, Duration)>,
    /// Policies compute on the event loop's own thread instead of tokio's blocking pool
    /// ([`super::worker`]). Lockstep sets it: there the clock stands still while a policy
    /// computes anyway, and a blocking thread's wall time would otherwise decide the order of
    /// the events of one virtual instant (its answer before or after the SITL's step).
    pub inline_policy: bool,
}

impl Default for Timing {
    fn default() -> Self {
        Timing {
            supervisor_period: Duration::from_millis(50),
            heartbeat_period: Duration::from_secs(1),
            // 2.5 Hz: "2 Hz or more" with room for scheduling jitter.
            resend_period: Duration::from_millis(400),
            // 20 Hz, every supervisor tick: MAVSDK's offboard rate (offboard_impl.h's
            // SEND_INTERVAL_S 0.05). At 5 Hz, five setpoints per default COM_OF_LOSS_T, a link
            // losing 30-50 % of frames starved the stream within the launch (fault matrix).
            setpoint_period: Duration::from_millis(50),
            lost_after: Duration::from_secs(3),
            max_position_age: Duration::from_secs(2),
            stream_stale_after: Duration::from_secs(3),
            ack_timeout: Duration::from_millis(1500),
            retries: 5,
            preflight_timeout: Duration::from_secs(120),
            arm_retry_period: Duration::from_secs(2),
            mode_timeout: Duration::from_secs(15),
            arm_timeout: Duration::from_secs(60),
            takeoff_timeout: Duration::from_secs(90),
            launch_timeout: Duration::from_secs(240),
            landing_timeout: Duration::from_secs(180),
            failsafe_text_window: Duration::from_secs(3),
            decision_grid: None,
            inline_policy: false,
        }
    }
}

impl Timing {
    /// Every wait divided by `scale` (seconds of mission time per second of the run's clock):
    /// the limits as the controller's clock counts them. The retries and the decision grid
    /// (already on the runtime's clock) are kept.
    pub fn scaled(&self, scale: f64) -> Timing {
        let s = |d: Duration| d.div_f64(scale.max(1e-6));
        Timing {
            supervisor_period: s(self.supervisor_period),
            heartbeat_period: s(self.heartbeat_period),
            resend_period: s(self.resend_period),
            setpoint_period: s(self.setpoint_period),
            lost_after: s(self.lost_after),
            max_position_age: s(self.max_position_age),
            stream_stale_after: s(self.stream_stale_after),
            ack_timeout: s(self.ack_timeout),
            retries: self.retries,
            preflight_timeout: s(self.preflight_timeout),
            arm_retry_period: s(self.arm_retry_period),
            mode_timeout: s(self.mode_timeout),
            arm_timeout: s(self.arm_timeout),
            takeoff_timeout: s(self.takeoff_timeout),
            launch_timeout: s(self.launch_timeout),
            landing_timeout: s(self.landing_timeout),
            failsafe_text_window: s(self.failsafe_text_window),
            decision_grid: self.decision_grid,
            inline_policy: self.inline_policy,
        }
    }
}

/// Receives the live status line.
pub type StatusSink = Box<dyn FnMut(&str) + Send>;

pub struct FlightConfig {
    pub mission: Mission,
    /// For every agent, the index of the link it is reached on.
    pub agent_links: Vec<usize>,
    /// For every target (T1, T2, ...: one per mission target), the index of the link its
    /// telemetry arrives on.
    pub target_links: Vec<usize>,
    /// The links, each with its counters ([`crate::link::LinkStats`]).
    pub links: Vec<LinkTx>,
    /// Links to other ground stations (`--forward`): every vehicle frame is copied to them,
    /// and what they send is routed to the vehicles.
    pub forwards: Vec<LinkTx>,
    pub policy: Box<dyn Policy>,
    pub fallback: Option<Box<dyn Policy>>,
    pub time_scale: f64,
    pub max_duration: Option<Duration>,
    pub allow_missing: bool,
    pub timing: Timing,
    pub signing: Option<crate::mav::SigningKey>,
    pub tlog: Tlog,
    /// Where decisions are logged, one JSON object per line.
    pub decisions: Option<Box<dyn Write + Send>>,
    /// Called with a one-line status after every supervisor tick that changed something.
    pub status: Option<StatusSink>,
    /// Who watches the flight as it goes (the live view's publisher with `--serve`), if
    /// anyone: told of every tick, decision and the end; it never blocks.
    pub observer: Option<Box<dyn super::Observer>>,
}

/// How long an RTL from anywhere in the mission's map may take, as ArduCopter flies it (the
/// landing limit is at least this): climb and fly home at `WPNAV_SPEED`'s default 5 m/s across
/// the map's diagonal, descend from the geofence's ceiling at `WPNAV_SPEED_DN`'s 1.5 m/s to 10 m
/// and at `LAND_SPEED`'s 0.5 m/s from there, plus [`LANDING_MARGIN`] (the loiter over home,
/// `RTL_LOIT_TIME`, and the disarm). The paper's 300 m map needs about 170 s, under the
/// 180 s default; a 4 km map about 20 minutes.
pub fn landing_time_for(mission: &Mission) -> Duration {
    let [east, north] = mission.frame.size_m;
    let across = (east * east + north * north).sqrt() / 5.0;
    let ceiling = mission.geofence.max_altitude_m.max(10.0);
    let down = (ceiling - 10.0) / 1.5 + 10.0 / 0.5;
    Duration::from_secs_f64(across + down) + LANDING_MARGIN
}

/// Time beyond the flight itself in [`landing_time_for`].
pub const LANDING_MARGIN: Duration = Duration::from_secs(30);

#[cfg(test)]
mod tests {
    use super::*;

    fn mission(text: &str, name: &str) -> Mission {
        Mission::parse(text, std::path::Path::new(name)).unwrap()
    }

    #[test]
    fn the_landing_limit_grows_with_the_map_and_keeps_its_default_on_the_papers() {
        let paper = mission(include_str!("../../missions/paper-3-agents.yaml"), "missions/paper-3-agents.yaml");
        assert!(landing_time_for(&paper) < Timing::default().landing_timeout, "{:?}", landing_time_for(&paper));
        let big = mission(include_str!("../../missions/swarm-1000.yaml"), "missions/swarm-1000.yaml");
        // 5657 m at 5 m/s, 60 m down, the margin.
        let t = landing_time_for(&big).as_secs_f64();
        assert!((1150.0..1250.0).contains(&t), "{t}");
    }
}

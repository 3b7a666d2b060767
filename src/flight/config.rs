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
    /// The live view's publisher (`--serve`), if any: fed at each decision and at a bounded
    /// rate between them; it never blocks (see [`crate::view`]).
    pub view: Option<crate::view::Publisher>,
}

//! Which autopilot a simulated copter answers as: [`Autopilot`], one value per personality.
//!
//! Everything that differs between ArduCopter and PX4 is chosen here or in the personality's
//! own module: the HEARTBEAT autopilot id, the version and capabilities AUTOPILOT_VERSION
//! reports, how parameter values are encoded (which telemetry it streams by default is
//! [`crate::telemetry`]'s [`Telemetry::streamed_by`](crate::telemetry::Telemetry::streamed_by)), and (in
//! [`crate::vehicle`], `vehicle/px4.rs`) the PX4 mode encoding, OFFBOARD, arming, takeoff,
//! failsafes and parameter names. The ArduPilot personality is the SITL as it always was.

use mavlink::dialects::ardupilotmega::{MavAutopilot, MavProtocolCapability};

/// The autopilot a copter emulates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Autopilot {
    /// ArduCopter 4.5 (the default).
    #[default]
    #[serde(alias = "ardupilotmega", alias = "arducopter")]
    ArduPilot,
    /// PX4 v1.15 (multicopter).
    Px4,
}

impl Autopilot {
    pub const ALL: [Autopilot; 2] = [Autopilot::ArduPilot, Autopilot::Px4];

    pub fn name(self) -> &'static str {
        match self {
            Autopilot::ArduPilot => "ardupilot",
            Autopilot::Px4 => "px4",
        }
    }

    /// `ardupilot` (or `arducopter`, `apm`) or `px4`, any case.
    pub fn parse(s: &str) -> Option<Autopilot> {
        match s.trim().to_ascii_lowercase().as_str() {
            "ardupilot" | "arducopter" | "ardupilotmega" | "apm" => Some(Autopilot::ArduPilot),
            "px4" => Some(Autopilot::Px4),
            _ => None,
        }
    }

    /// HEARTBEAT.autopilot: MAV_AUTOPILOT_ARDUPILOTMEGA (3) or MAV_AUTOPILOT_PX4 (12).
    pub fn mav_autopilot(self) -> MavAutopilot {
        match self {
            Autopilot::ArduPilot => MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            Autopilot::Px4 => MavAutopilot::MAV_AUTOPILOT_PX4,
        }
    }

    /// AUTOPILOT_VERSION.flight_sw_version: ArduCopter 4.5.7 or PX4 v1.15.4, official
    /// releases (major << 24 | minor << 16 | patch << 8 | 255).
    pub fn flight_sw_version(self) -> u32 {
        match self {
            Autopilot::ArduPilot => (4 << 24) | (5 << 16) | (7 << 8) | 255,
            Autopilot::Px4 => (1 << 24) | (15 << 16) | (4 << 8) | 255,
        }
    }

    /// AUTOPILOT_VERSION.capabilities. ArduPilot encodes parameter values C-cast, PX4
    /// bytewise (an INT32's bits in the float), which is how GCS libraries tell them apart.
    pub fn capabilities(self) -> MavProtocolCapability {
        use MavProtocolCapability as C;
        let common = C::MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C::MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | C::MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | C::MAV_PROTOCOL_CAPABILITY_MISSION_INT;
        match self {
            Autopilot::ArduPilot => common | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
            Autopilot::Px4 => {
                common | C::MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | C::MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
            }
        }
    }

    /// Whether this autopilot answers REQUEST_DATA_STREAM (PX4 does not: it streams by
    /// default and takes SET_MESSAGE_INTERVAL).
    pub fn honours_request_data_stream(self) -> bool {
        self == Autopilot::ArduPilot
    }
}

impl std::fmt::Display for Autopilot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Autopilot {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Autopilot::parse(s).ok_or_else(|| format!("`{s}` is not an autopilot; use ardupilot or px4"))
    }
}

//! Fault injection: what goes wrong, when, and to whom.
//!
//! [`FaultConfig`] is the YAML section (`faults:`) and what the command-line flags build:
//! per-link packet loss, latency and jitter; link cuts with restore times; vehicles that
//! fail (go silent, or fall); GPS loss; a pilot's RC mode switch; a battery failsafe; an
//! autopilot reboot; telemetry streams that stop. Three parts, each in its own file: the
//! fault file's format and checks (`file`: [`FaultConfig::load`] refuses a bad file with
//! `FILE:LINE:COLUMN: path.to.field: what is wrong; what is accepted`, [`FaultFileError`]);
//! the runtime shaping of links (`shaping`: [`LinkShaper`] loses and delays one vehicle's
//! frames from generators seeded by the run's seed and the vehicle's place, so that a run
//! with the same seed and inputs loses and delays the very same frames); and the schedule of
//! the one-off faults (`schedule`: [`scheduled_events`], applied by [`crate::world`] at their
//! simulated times). Every public item is re-exported here, at `swarm_sitl::fault::*`.

mod file;
mod schedule;
mod shaping;

pub use file::{
    BatteryFault, FaultConfig, FaultError, FaultFileError, GpsLoss, LinkCut, LinkFault, ModeChange, ModeRef, Reboot, Selector, TelemetryStop,
    VehicleFailure, VehicleRef, DEFAULT_REBOOT_DOWN_S, MAX_REBOOT_DOWN_S,
};
pub use schedule::{scheduled_events, Event};
pub use shaping::{Direction, LinkShaper};
pub(crate) use shaping::DelayLine;

/// Simulated seconds as the microseconds the SITL's clock counts.
fn us(s: f64) -> u64 {
    (s * 1e6).round() as u64
}

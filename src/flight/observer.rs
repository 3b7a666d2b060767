//! Who watches a flight as it goes: the [`Observer`] the hub tells of its ticks, its
//! decisions and its end. The live view ([`crate::view`]'s publisher) is one; the flight
//! knows only this trait, so that it depends on no watcher.
//!
//! An observer must never block the hub: it is called on the event loop, at every tick.

use super::record::DecisionLine;
use super::vehicle::Vehicle;
use std::time::Duration;
use swarm_mission::Mission;
use tokio::time::Instant;

/// The flight at one instant, as an observer sees it.
pub struct Moment<'a> {
    pub now: Instant,
    /// Mission seconds since the start.
    pub t: f64,
    /// The stage's name (`preflight`, `launch`, `episode`, `ending`).
    pub stage: &'static str,
    pub mission: &'a Mission,
    pub vehicles: &'a [Vehicle],
    /// Seconds of mission time per second of the run's clock.
    pub time_scale: f64,
    /// Positions older than this (mission time) are stale.
    pub max_position_age: Duration,
}

/// Told of a flight as it goes; every call returns at once.
pub trait Observer: Send {
    /// After every tick (`force`: after a decision, and at the end), the flight as it is.
    fn on_tick(&mut self, moment: &Moment<'_>, force: bool);
    /// A decision, as the decisions log records it.
    fn on_decision(&mut self, line: &DecisionLine);
    /// The run is over, for `end_reason`.
    fn on_end(&mut self, now: Instant, end_reason: &str);
}

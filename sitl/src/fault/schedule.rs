//! The schedule of a run's one-off faults (failures, GPS loss and its return, mode changes,
//! battery failsafes, reboots, telemetry stops): when each happens and to which simulated
//! vehicle, in a reproducible order. [`crate::world`] applies them at their simulated times;
//! the fault file they come from is read and checked in `file`.

use super::{us, FaultConfig, VehicleRef};
use crate::mode::CopterMode;
use crate::vehicle::{BatteryLevel, Failure};
use swarm_mission::VehicleId;

/// A scheduled change to a vehicle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Event {
    Fail(Failure),
    GpsLost(bool),
    ModeChange(CopterMode),
    Battery(BatteryLevel),
    Reboot { down_us: u64 },
    TelemetryStop,
}

/// The scheduled faults of a run, as `(time, place, event)`, sorted by time (then place,
/// then order of appearance) so that they apply in a reproducible order. Faults naming a
/// vehicle that is not simulated are dropped.
pub fn scheduled_events(cfg: &FaultConfig, ids: &[VehicleId]) -> Vec<(u64, usize, Event)> {
    let mut ev = Vec::new();
    let place = |r: VehicleRef| ids.iter().position(|id| *id == r.0);
    for f in &cfg.failures {
        if let Some(p) = place(f.vehicle) {
            ev.push((us(f.at_s), p, Event::Fail(f.kind)));
        }
    }
    for g in &cfg.gps_loss {
        for (p, _) in ids.iter().enumerate().filter(|(_, id)| g.vehicles.matches(**id)) {
            ev.push((us(g.at_s), p, Event::GpsLost(true)));
            if let Some(r) = g.restore_s {
                ev.push((us(r), p, Event::GpsLost(false)));
            }
        }
    }
    for m in &cfg.mode_changes {
        if let Some(p) = place(m.vehicle) {
            ev.push((us(m.at_s), p, Event::ModeChange(m.mode.0)));
        }
    }
    for b in &cfg.battery {
        if let Some(p) = place(b.vehicle) {
            ev.push((us(b.at_s), p, Event::Battery(b.level)));
        }
    }
    for r in &cfg.reboots {
        if let Some(p) = place(r.vehicle) {
            ev.push((us(r.at_s), p, Event::Reboot { down_us: us(r.down_s) }));
        }
    }
    for t in &cfg.telemetry_stops {
        if let Some(p) = place(t.vehicle) {
            ev.push((us(t.at_s), p, Event::TelemetryStop));
        }
    }
    ev.sort_by_key(|(t, p, _)| (*t, *p));
    ev
}


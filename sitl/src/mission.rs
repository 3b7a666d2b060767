//! A mission file as a SITL run: the `sim` vehicles of a [`Mission`] become a
//! [`SitlConfig`]. Agents start on the ground at their base (the mission's `home_of`);
//! simulated targets (any number of them: the mission's K) start where `U_T` puts them and
//! move by it, one decision per `decision_period_s`. Vehicles whose link is real (serial, UDP, TCP) are not simulated.
//! Places follow the mission's order: agents first, then targets. An agent pinned to
//! `autopilot: px4` answers with the PX4 personality, every other copter as ArduCopter.

use crate::config::{SitlConfig, TargetsSpec, VehicleSpec};
use crate::target::TargetTrack;
use crate::vehicle::VehicleKind;
use swarm_mission::Mission;

/// The SITL config for a mission's simulated vehicles.
pub fn config_from_mission(m: &Mission, seed: u64) -> SitlConfig {
    let mut vehicles = Vec::new();
    for (i, a) in m.agents.iter().enumerate() {
        if a.link.is_sim() {
            vehicles.push(VehicleSpec { id: a.id, kind: VehicleKind::Copter, home: m.home_of(i), autopilot: autopilot_of(a.autopilot) });
        }
    }
    let period = m.decision_period.as_secs_f64();
    let mut track = TargetTrack::new(m.target_motion(), &m.task, m.target_seed, m.frame.clone(), 1);
    let start = track.normalized_at(0);
    let mut nodes = Vec::new();
    for (slot, t) in m.targets.iter().enumerate() {
        // The track places `m.task.target_count` targets, one per mission target.
        if let (true, Some(&at)) = (t.link.is_sim(), start.get(slot)) {
            vehicles.push(VehicleSpec { id: t.id, kind: VehicleKind::Target, home: m.frame.map_to_geo(at, 0.0), autopilot: Default::default() });
            nodes.push((slot, t.id));
        }
    }
    let targets = (!nodes.is_empty()).then(|| TargetsSpec {
        nodes,
        motion: m.target_motion().clone(),
        seed: m.target_seed,
        task: m.task.clone(),
        map_origin: m.frame.origin,
        map_size_m: m.frame.size_m,
        decision_period_s: period,
        // The flown scenario is the model's from its first step (config::TargetStart).
        start: crate::config::TargetStart::FirstWaypoint,
    });
    // ArduCopter's EKF delay (`config::DEFAULT_EKF_READY_S`, 40 s): the controller waits for it.
    SitlConfig::with_defaults(vehicles, targets, seed)
}

/// The personality of an agent the mission pins to `pinned` (ArduPilot when unpinned).
pub fn autopilot_of(pinned: Option<swarm_mission::Autopilot>) -> crate::autopilot::Autopilot {
    match pinned {
        None | Some(swarm_mission::Autopilot::ArduPilot) => crate::autopilot::Autopilot::ArduPilot,
        Some(swarm_mission::Autopilot::Px4) => crate::autopilot::Autopilot::Px4,
    }
}

/// The mesh a mission's onboard run emulates (`swarmctl sim --onboard`): the radio's range
/// is the mission's `comm_range`; every simulated target is a ground radio beaconing its
/// position [`swarm_mesh::BEACONS_PER_PERIOD`] times a decision period.
pub fn mesh_from_mission(m: &Mission) -> crate::mesh::MeshSpec {
    crate::mesh::MeshSpec {
        range: m.task.comm_range,
        map_origin: m.frame.origin,
        map_size_m: m.frame.size_m,
        ground_radios: m.targets.iter().enumerate().filter(|(_, t)| t.link.is_sim()).map(|(k, t)| (k as u8, t.id)).collect(),
        beacon_period_s: m.decision_period.as_secs_f64() / f64::from(swarm_mesh::BEACONS_PER_PERIOD),
        sitl_beacons: true,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::autopilot::Autopilot;

    #[test]
    fn a_mission_pinning_px4_gives_that_agent_the_px4_personality() {
        let text = include_str!("../../missions/paper-3-agents-mixed.yaml");
        let m = Mission::parse(text, std::path::Path::new("mixed.yaml")).unwrap();
        let cfg = config_from_mission(&m, 0);
        let copters: Vec<_> = cfg.vehicles.iter().filter(|v| v.kind == VehicleKind::Copter).map(|v| (v.id.sysid, v.autopilot)).collect();
        assert_eq!(copters, [(1, Autopilot::ArduPilot), (2, Autopilot::Px4), (3, Autopilot::ArduPilot)]);
        assert!(cfg.vehicles.iter().filter(|v| v.kind == VehicleKind::Target).all(|v| v.autopilot == Autopilot::ArduPilot));
    }

    #[test]
    fn the_simulated_radios_beacon_as_often_as_swarmctl_beacon_in_the_field() {
        let text = include_str!("../../missions/paper-3-agents.yaml");
        let m = Mission::parse(text, std::path::Path::new("paper-3-agents.yaml")).unwrap();
        let mesh = mesh_from_mission(&m);
        let per_period = m.decision_period.as_secs_f64() / mesh.beacon_period_s;
        assert!((per_period - f64::from(swarm_mesh::BEACONS_PER_PERIOD)).abs() < 1e-9, "{per_period} beacons a period");
        assert_eq!(swarm_mesh::BEACONS_PER_PERIOD, 4, "BENCHMARKS.md's onboard figures are for four beacons a period");
        assert_eq!(mesh.range, m.task.comm_range);
    }
}

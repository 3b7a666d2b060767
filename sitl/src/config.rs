//! What a SITL run simulates: [`SitlConfig`], checked once by [`SitlConfig::validate`].
//!
//! A config lists every vehicle in its *place* (its index in [`SitlConfig::vehicles`]),
//! which fixes its ports (TCP `tcp_base + 10 * place`, UDP `udp_base + place`) and, when the
//! config is built from flags, its identity: place `i` is network `i / 254`, system id
//! `1 + i % 254`, so the same vehicle keeps its identity and ports across runs. Past 254
//! vehicles the swarm spans several MAVLink networks, each with its own system-id space and
//! its own GCS port (`--out` port + network index), as Skybrush's `id_offset` networks do.
//! Configs come from flags ([`SitlConfig::swarm`]), from a mission file
//! ([`crate::mission`]), or are written directly by an in-process caller.

use crate::fault::FaultConfig;
use crate::vehicle::VehicleKind;
use bridging::{Point, TargetMotionSpec, TaskConfig};
use std::collections::BTreeSet;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use swarm_mission::{Geo, MapFrame, VehicleId};

/// ArduPilot's SITL default location (CMAC, Canberra).
pub const CMAC: Geo = Geo { lat: -35.363261, lon: 149.165230, alt: 584.0 };
/// Simulated seconds from boot until ArduCopter's EKF uses the GPS, typically.
pub const DEFAULT_EKF_READY_S: f64 = 40.0;
/// Vehicles per MAVLink network: system ids 1..=254 (0 is broadcast, 255 the GCS).
pub const VEHICLES_PER_NETWORK: usize = 254;

/// One simulated vehicle.
#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    pub id: VehicleId,
    pub kind: VehicleKind,
    /// Where it starts, on the ground: home and EKF origin.
    pub home: Geo,
    /// The autopilot a copter answers as (ArduPilot unless a mission or `--autopilot` says
    /// PX4); ignored for targets.
    pub autopilot: crate::autopilot::Autopilot,
}

/// The simulated ground targets: which vehicles they are and how `U_T` moves them.
#[derive(Debug, Clone, PartialEq)]
pub struct TargetsSpec {
    /// `(slot, id)`: vehicle `id` drives target T1 (slot 0), T2 (slot 1), ... of the
    /// `task.target_count` targets `motion` moves. A mission whose other targets are real
    /// radios simulates only some.
    pub nodes: Vec<(usize, VehicleId)>,
    pub motion: TargetMotionSpec,
    pub seed: u64,
    pub task: TaskConfig,
    pub map_origin: Geo,
    /// East and north extent of the map, metres.
    pub map_size_m: [f64; 2],
    pub decision_period_s: f64,
    /// When the targets' clock starts ([`TargetStart`]).
    pub start: TargetStart,
}

/// When the targets start along their track.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TargetStart {
    /// At the SITL's boot: decision `k` of a controller that starts its episode at time `t0`
    /// sees the targets at the model's step `k + t0 / period`.
    #[default]
    Boot,
    /// Parked at the model's `P_0` until the first position target reaches a copter (the
    /// swarm's first decision), then along the track from there. "First": the first to reach
    /// an armed copter that is not a repeat of the one before it, so that PX4's OFFBOARD
    /// stream, which sends a hold setpoint from before the switch until the first waypoint,
    /// sets them off at the same event as ArduCopter's first waypoint. The targets' decision-level
    /// positions are the model's `P_0, P_1, ...` at the controller's decisions `0, 1, ...`, so
    /// a flight and `swarmctl eval --mission-scenario` score one scenario. What a mission run
    /// (`swarmctl sim`, `swarm-sitl --mission`) uses.
    FirstWaypoint,
}

impl TargetsSpec {
    pub fn map(&self) -> MapFrame {
        MapFrame::new(self.map_origin, self.map_size_m)
    }
}

/// Where the vehicles listen and send.
#[derive(Debug, Clone, PartialEq)]
pub struct Endpoints {
    /// Address the listening sockets bind to.
    pub bind: IpAddr,
    /// ArduPilot's convention: place `i` serves TCP on `tcp_base + 10 * i`. `Some(0)`: a
    /// port chosen by the OS for each vehicle. `None`: no TCP.
    pub tcp_base: Option<u16>,
    /// Place `i` listens for UDP on `udp_base + i` and answers every peer that wrote to it.
    /// `Some(0)`: OS-chosen ports. `None`: no listening UDP port (but see `out`).
    pub udp_base: Option<u16>,
    /// GCS addresses every vehicle of network 0 sends to from its own UDP socket (network
    /// `k` sends to the same hosts at port + `k`, unless
    /// [`SitlConfig::out_port_per_network`] is false), as multi-vehicle SITL launchers do
    /// with `--out udp:127.0.0.1:14550`.
    pub out: Vec<SocketAddr>,
}

impl Default for Endpoints {
    fn default() -> Self {
        Endpoints { bind: IpAddr::V4(Ipv4Addr::LOCALHOST), tcp_base: Some(5760), udp_base: None, out: Vec::new() }
    }
}

impl Endpoints {
    /// Every socket on an OS-chosen loopback port: what tests and `swarmctl sim` want.
    pub fn loopback_any() -> Endpoints {
        Endpoints { bind: IpAddr::V4(Ipv4Addr::LOCALHOST), tcp_base: Some(0), udp_base: Some(0), out: Vec::new() }
    }
}

/// A whole run.
#[derive(Debug, Clone, PartialEq)]
pub struct SitlConfig {
    /// In place order.
    pub vehicles: Vec<VehicleSpec>,
    pub targets: Option<TargetsSpec>,
    /// Seeds the fault generators (the targets have their own seed).
    pub seed: u64,
    /// Simulated seconds per wall-clock second in real-time runs.
    pub speedup: f64,
    pub endpoints: Endpoints,
    pub faults: FaultConfig,
    /// Parameter overrides applied to every copter, e.g. `("FS_GCS_ENABLE", 1.0)`.
    pub params: Vec<(String, f32)>,
    /// Simulated seconds from start until the GPS has a 3D fix and the EKF a position
    /// (arming in GPS modes is refused before).
    pub gps_lock_s: f64,
    /// Simulated seconds from boot until the EKF uses the GPS: home set, position estimate,
    /// pre-arm checks able to pass (ArduCopter: about 40 s). Sets every copter's SITL
    /// parameter SIM_EKF_READY_S (a `params` entry for it wins). Tests that need a quick arm
    /// set it short.
    pub ekf_ready_s: f64,
    /// Physics step, simulated milliseconds (telemetry times are multiples of it).
    pub physics_step_ms: u32,
    /// Network `k` sends to the `out` addresses at port + `k` (true, the default: one GCS
    /// port per network, like Skybrush), or every network to the same addresses (false: a
    /// controller that tells networks apart by the vehicles' source addresses).
    pub out_port_per_network: bool,
    /// MAVLink 2 signing key every vehicle holds from boot, as an ArduPilot that was given
    /// one by SETUP_SIGNING keeps it in storage: with it, vehicles sign what they send and
    /// refuse unsigned, wrongly signed and replayed frames ([`crate::transport`] says how).
    pub signing_key: Option<mav_signing::Key>,
    /// The mesh radio between the copters' companion computers and the ground radios
    /// (`swarmctl sim --onboard`), emulated on sockets bound on `endpoints.bind`; `None`: no
    /// mesh.
    pub mesh: Option<MeshSpec>,
    /// PX4 SITL's offboard API link (`--px4-ports`): the vehicle at place `i` also sends, from
    /// its UDP socket, to this host at port + `i` (PX4's 14540 + i, where MAVSDK and MAVROS
    /// listen), besides `endpoints.out` (PX4's GCS link, 14550). `None`: no such link.
    pub offboard_out: Option<SocketAddr>,
}

/// How the mesh radio ([`crate::mesh`]) is emulated in a run ([`SitlConfig::mesh`]).
#[derive(Debug, Clone, PartialEq)]
pub struct MeshSpec {
    /// Radio range, normalized map units (the mission's `comm_range`: the radio's range).
    pub range: f64,
    pub map_origin: Geo,
    /// East and north extent of the map, metres.
    pub map_size_m: [f64; 2],
    /// The ground radios: `(target index, vehicle)`; each beacons that vehicle's position.
    pub ground_radios: Vec<(u8, VehicleId)>,
    /// Simulated seconds between two beacons of a ground radio.
    pub beacon_period_s: f64,
    /// Whether the ground radios beacon their target's true position themselves
    /// (SWARM_MESH_TARGET every `beacon_period_s`, what `swarmctl sim --onboard` relies on);
    /// `false`: they transmit only what is written to their sockets, as in the field, where a
    /// `swarmctl beacon` per target reads the target's GPS and writes its beacons.
    pub sitl_beacons: bool,
}

impl MeshSpec {
    pub fn map(&self) -> swarm_mission::MapFrame {
        swarm_mission::MapFrame::new(self.map_origin, self.map_size_m)
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigError {
    #[error("no vehicles: give at least one copter (--vehicles N) or a mission")]
    NoVehicles,
    #[error("vehicle at place {place}: {id} appears twice")]
    DuplicateId { place: usize, id: VehicleId },
    #[error("vehicle at place {place}: system id 0 is broadcast and 255 the GCS; use 1..=254")]
    ReservedSysid { place: usize },
    #[error("target {id} is not among the vehicles as a target")]
    UnknownTarget { id: VehicleId },
    #[error("{field}: {message}")]
    Invalid { field: &'static str, message: String },
    #[error("{0}")]
    Faults(String),
    #[error(transparent)]
    Param(#[from] crate::params::UnknownParam),
}

/// Identity of the vehicle at `place` in a flag-built swarm.
pub fn id_for_place(place: usize) -> VehicleId {
    VehicleId { network: (place / VEHICLES_PER_NETWORK) as u16, sysid: (1 + place % VEHICLES_PER_NETWORK) as u8 }
}

impl SitlConfig {
    /// `copters` ArduCopters plus, with `targets`, the two ground targets (random walk,
    /// seed `seed`) on a 300 m x 300 m map whose south-west corner is `origin`. Up to ten
    /// copters start at the task model's default bases (the paper's layout for three);
    /// more start on a 5 m grid from the origin. Copters take places `0..copters`, the
    /// targets the next two.
    pub fn swarm(copters: usize, targets: bool, origin: Geo, seed: u64) -> SitlConfig {
        let size = [300.0, 300.0];
        let map = MapFrame::new(origin, size);
        let starts: Vec<Point> = if copters <= 10 {
            bridging::config::default_starts(copters)
        } else {
            let cols = (copters as f64).sqrt().ceil() as usize;
            (0..copters).map(|i| Point::new((i % cols) as f64 * 5.0 / size[0], (i / cols) as f64 * 5.0 / size[1])).collect()
        };
        let mut vehicles: Vec<VehicleSpec> = starts
            .iter()
            .enumerate()
            .map(|(i, p)| VehicleSpec { id: id_for_place(i), kind: VehicleKind::Copter, home: map.map_to_geo(*p, 0.0), autopilot: Default::default() })
            .collect();
        let targets = targets.then(|| {
            let ids = [id_for_place(copters), id_for_place(copters + 1)];
            let task = TaskConfig::paper(copters.max(1));
            let mut track = crate::target::TargetTrack::new(&TargetMotionSpec::RandomWalk, &task, seed, map.clone(), 1);
            let start = track.normalized_at(0);
            for (slot, id) in ids.iter().enumerate() {
                vehicles.push(VehicleSpec { id: *id, kind: VehicleKind::Target, home: map.map_to_geo(start[slot], 0.0), autopilot: Default::default() });
            }
            TargetsSpec {
                nodes: vec![(0, ids[0]), (1, ids[1])],
                motion: TargetMotionSpec::RandomWalk,
                seed,
                task,
                map_origin: origin,
                map_size_m: size,
                decision_period_s: 3.0,
                start: TargetStart::Boot,
            }
        });
        SitlConfig::with_defaults(vehicles, targets, seed)
    }

    /// `vehicles` and `targets` with every other setting at its default: real time, ArduPilot's
    /// TCP ports, no faults, no parameter overrides, GPS lock after 2 s, EKF ready after
    /// ArduCopter's 40 s, 100 Hz physics.
    pub fn with_defaults(vehicles: Vec<VehicleSpec>, targets: Option<TargetsSpec>, seed: u64) -> SitlConfig {
        SitlConfig {
            vehicles,
            targets,
            seed,
            speedup: 1.0,
            endpoints: Endpoints::default(),
            faults: FaultConfig::default(),
            params: Vec::new(),
            gps_lock_s: 2.0,
            ekf_ready_s: DEFAULT_EKF_READY_S,
            physics_step_ms: 10,
            out_port_per_network: true,
            signing_key: None,
            mesh: None,
            offboard_out: None,
        }
    }

    /// Checks everything once; the world and the transports trust a validated config.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.vehicles.is_empty() {
            return Err(ConfigError::NoVehicles);
        }
        let mut seen = BTreeSet::new();
        for (place, v) in self.vehicles.iter().enumerate() {
            if v.id.sysid == 0 || v.id.sysid == 255 {
                return Err(ConfigError::ReservedSysid { place });
            }
            if !seen.insert(v.id) {
                return Err(ConfigError::DuplicateId { place, id: v.id });
            }
            let h = v.home;
            if !(h.lat.abs() <= 90.0 && h.lon.abs() <= 180.0 && h.alt.is_finite()) {
                return Err(ConfigError::Invalid { field: "home", message: format!("place {place}: {h:?} is not a WGS84 position") });
            }
        }
        if let Some(t) = &self.targets {
            for (_, id) in &t.nodes {
                if !self.vehicles.iter().any(|v| v.id == *id && v.kind == VehicleKind::Target) {
                    return Err(ConfigError::UnknownTarget { id: *id });
                }
            }
            if !(t.decision_period_s > 0.0 && t.decision_period_s.is_finite()) {
                return Err(ConfigError::Invalid { field: "decision_period_s", message: "must be > 0".into() });
            }
            t.motion.validate().map_err(|e| ConfigError::Invalid { field: "targets.motion", message: e.to_string() })?;
        }
        if !(self.speedup > 0.0 && self.speedup <= 1000.0) {
            return Err(ConfigError::Invalid { field: "speedup", message: format!("{} is not in (0, 1000]", self.speedup) });
        }
        if !(1..=100).contains(&self.physics_step_ms) {
            return Err(ConfigError::Invalid { field: "physics_step_ms", message: "must be in 1..=100".into() });
        }
        if !(self.gps_lock_s >= 0.0 && self.gps_lock_s.is_finite()) {
            return Err(ConfigError::Invalid { field: "gps_lock_s", message: "must be >= 0".into() });
        }
        if !(0.0..=600.0).contains(&self.ekf_ready_s) {
            return Err(ConfigError::Invalid { field: "ekf_ready_s", message: format!("{} is not in [0, 600] seconds", self.ekf_ready_s) });
        }
        if let Some(base) = self.endpoints.tcp_base.filter(|b| *b != 0) {
            if base as usize + 10 * (self.vehicles.len() - 1) > u16::MAX as usize {
                return Err(ConfigError::Invalid { field: "tcp_base", message: format!("{} vehicles do not fit above TCP port {base}", self.vehicles.len()) });
            }
        }
        if let Some(base) = self.endpoints.udp_base.filter(|b| *b != 0) {
            if base as usize + self.vehicles.len() - 1 > u16::MAX as usize {
                return Err(ConfigError::Invalid { field: "udp_base", message: format!("{} vehicles do not fit above UDP port {base}", self.vehicles.len()) });
            }
        }
        let mut p = crate::params::Params::defaults(1);
        for (name, value) in &self.params {
            // A name either autopilot knows is fine (each vehicle takes the ones its own
            // table has); one neither knows is refused.
            if crate::params::px4::index_of(name).is_none() {
                p.set_named(name, *value)?;
            }
        }
        if let Some(o) = self.offboard_out {
            if o.port() as usize + self.vehicles.len() - 1 > u16::MAX as usize {
                return Err(ConfigError::Invalid { field: "offboard_out", message: format!("{} vehicles do not fit above UDP port {}", self.vehicles.len(), o.port()) });
            }
        }
        self.faults.validate().map_err(|e| ConfigError::Faults(e.to_string()))?;
        Ok(())
    }

    /// The GCS failsafe on, as a field operator sets it for a GCS-driven swarm: a copter that
    /// stops hearing its ground station returns home. Each personality takes its own
    /// parameter from [`Self::params`]: ArduCopter's FS_GCS_ENABLE = 1 (RTL after
    /// FS_GCS_TIMEOUT, events.cpp), PX4's NAV_DLL_ACT = 2 ("Return mode" after COM_DL_LOSS_T,
    /// src/modules/commander/commander_params.yaml; PX4 ships 0, "Disabled").
    pub fn return_home_on_gcs_loss(&mut self) {
        self.params.push(("FS_GCS_ENABLE".into(), 1.0));
        self.params.push(("NAV_DLL_ACT".into(), 2.0));
    }

    /// Sets every copter's autopilot.
    pub fn set_autopilot(&mut self, autopilot: crate::autopilot::Autopilot) {
        for v in self.vehicles.iter_mut().filter(|v| v.kind == VehicleKind::Copter) {
            v.autopilot = autopilot;
        }
    }

    /// PX4 SITL's ports for a run of PX4 vehicles: no TCP; place `i` listens on UDP
    /// 18570 + i (PX4's GCS link's local port), sends to the GCS at 127.0.0.1:14550 and to the
    /// offboard API at 127.0.0.1:14540 + i (ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink).
    pub fn use_px4_ports(&mut self) {
        let lo = IpAddr::V4(Ipv4Addr::LOCALHOST);
        self.endpoints.tcp_base = None;
        self.endpoints.udp_base = Some(18570);
        self.endpoints.out = vec![SocketAddr::new(lo, 14550)];
        self.offboard_out = Some(SocketAddr::new(lo, 14540));
    }

    /// How many MAVLink networks the vehicles span.
    pub fn networks(&self) -> usize {
        self.vehicles.iter().map(|v| v.id.network as usize + 1).max().unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn places_past_254_start_a_new_network_with_its_own_sysid_space() {
        assert_eq!(id_for_place(0), VehicleId { network: 0, sysid: 1 });
        assert_eq!(id_for_place(253), VehicleId { network: 0, sysid: 254 });
        assert_eq!(id_for_place(254), VehicleId { network: 1, sysid: 1 });
        let cfg = SitlConfig::swarm(1000, true, CMAC, 0);
        cfg.validate().unwrap();
        assert_eq!(cfg.networks(), 4);
        assert_eq!(cfg.vehicles.len(), 1002);
    }
}

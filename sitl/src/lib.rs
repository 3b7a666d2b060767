//! # swarm-sitl: a pure-Rust kinematic MAVLink SITL for a swarm of ArduCopters (or PX4 copters)
//!
//! Simulates N ArduCopter quadrotors and the two ground targets of the network-bridging
//! task (moved by the task model's `U_T`) in one process, each vehicle speaking MAVLink 2
//! (MAVLink 1 accepted) on its own sockets the way an ArduPilot SITL instance does, so that
//! pymavlink, MAVProxy or a GCS fly them as they fly ArduCopter for everything the swarm
//! controller uses: modes, arming, takeoff, GUIDED position and velocity targets, RTL,
//! LAND, parameters, message rates, the GCS failsafe.
//! A copter whose [`VehicleSpec::autopilot`] is [`Autopilot::Px4`] answers as PX4 v1.15 does
//! instead (PX4's mode encoding, OFFBOARD and its setpoint stream, arming, takeoff, failsafes,
//! parameter names, ports: `vehicle/px4.rs`, sitl/README.md), so MAVSDK flies it.
//!
//! ## Modules, from the core out
//!
//! * [`codec`]: MAVLink bytes <-> checked frames; malformed input is skipped, never a panic.
//! * [`autopilot`]: which autopilot a copter answers as, ArduPilot or PX4 ([`Autopilot`]).
//! * [`params`]: the parameter table (ArduPilot names, units, defaults; PX4's in `params::px4`).
//! * [`mode`]: ArduCopter's mode numbers and their properties.
//! * [`telemetry`]: which periodic messages are due when.
//! * [`vehicle`]: one vehicle: boot and EKF, arming, failsafes, answers, point-mass
//!   kinematics, telemetry (one submodule each).
//! * [`target`]: the targets' trajectory from `U_T`, interpolated between decisions.
//! * [`fault`]: loss, latency, jitter, link cuts, vehicle failures, GPS loss, pilot mode
//!   switches, battery failsafes, reboots, telemetry stops; the fault-file checker.
//! * [`config`]: [`SitlConfig`], what a run simulates; [`mission`]: built from a mission.
//! * [`world`]: all of the above on a simulated clock, no I/O: the deterministic core.
//! * [`transport`]: the sockets (per-vehicle TCP and UDP, `--out` GCS addresses, peer table).
//! * [`mesh`]: the mesh radio between the agents' companion computers and the ground
//!   radios, delivering by range from the simulated positions, with the mesh faults.
//! * [`truth`]: ground truth sampled on the simulated clock (coverage without a GCS).
//! * [`sitl`]: [`Sitl`], the world behind the sockets, real time or stepped.
//! * [`bench`](mod@bench): the scale benchmark (`swarm-sitl bench`).
//!
//! ## Using it in-process
//!
//! ```no_run
//! use swarm_sitl::{Endpoints, Sitl, SitlConfig, CMAC};
//! let mut cfg = SitlConfig::swarm(3, true, CMAC, 0);
//! cfg.endpoints = Endpoints::loopback_any();
//! let sitl = Sitl::bind(cfg).unwrap();
//! for ep in sitl.endpoints() {
//!     println!("{} tcp {:?} udp {:?}", ep.id, ep.tcp, ep.udp);
//! }
//! let running = sitl.spawn();          // real time on its own thread
//! // ... fly ...
//! let sitl = running.shutdown().unwrap();
//! ```
//!
//! Tests use the stepped API instead ([`Sitl::step`], or [`world::World`] directly), which
//! advances simulated time without sleeping. Vehicle identity is
//! [`swarm_mission::VehicleId`] (network index, system id).

// ArduPilot still honours SET_MODE, REQUEST_DATA_STREAM and the *_INT frames, so we do.
#![allow(deprecated)]

pub mod autopilot;
pub mod bench;
pub mod codec;
pub mod config;
pub mod fault;
pub mod mesh;
pub mod mission;
pub mod mode;
pub mod params;
pub mod sitl;
pub mod target;
pub mod telemetry;
pub mod transport;
pub mod truth;
pub mod vehicle;
pub mod world;

pub use autopilot::Autopilot;
pub use config::{Endpoints, SitlConfig, TargetsSpec, VehicleSpec, CMAC};
pub use fault::FaultConfig;
pub use sitl::{Sitl, SitlError, SitlHandle, StopHandle};
pub use swarm_mission::{Geo, VehicleId};
pub use transport::VehicleEndpoint;
pub use mav_signing;
pub use vehicle::{BatteryLevel, Failure, VehicleKind};
pub use world::World;

//! The mesh radio: the IP radio network the agents' companion computers broadcast on,
//! emulated from the simulated positions.
//!
//! Every copter carries a mesh radio; the ground targets carry one too (the ground radios the
//! swarm bridges), which beacons the target's position as SWARM_MESH_TARGET
//! ([`swarm_mesh`]). A datagram an agent hands to its radio reaches exactly the radios
//! within [`MeshSpec::range`] of the sender at the moment it was sent (normalized map
//! distance, `<=`, the task model's graph test), each through the receiving vehicle's mesh
//! faults (`faults.mesh`: loss, latency, jitter; `faults.mesh_cuts`), and is then handed to
//! whoever listens on the receiver's radio. The radio does not read what it carries:
//! like a real one it moves datagrams, so a malformed one is delivered as it is (the
//! agents' decoder refuses it). The ground radios only transmit.
//!
//! * [`air`]: who hears whom, the faults, the beacons, on the simulated clock, no sockets.
//! * [`radio`]: one UDP socket per radio (a copter's companion computer's side of it, a
//!   ground radio's Ethernet port), with the air behind it; driven by [`crate::Sitl`] after
//!   every step.

pub mod air;
pub mod radio;

pub use air::{MeshAir, MeshStats};
/// How the mesh is emulated in a run: part of the run's [`crate::SitlConfig`], defined there.
pub use crate::config::MeshSpec;
pub use radio::{MeshEndpoint, MeshRadio};

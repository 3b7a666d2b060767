//! The mesh radio: the IP radio network the agents' companion computers broadcast on
//! (issue 11), emulated from the simulated positions.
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
pub use radio::{MeshEndpoint, MeshRadio};

use swarm_mission::{Geo, VehicleId};

/// How the mesh is emulated in a run.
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

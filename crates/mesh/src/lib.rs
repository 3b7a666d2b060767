//! # swarm-mesh: what the agents of a bridging swarm say to one another over the mesh radio
//!
//! The mesh protocol of `swarmctl agent`, as a small MAVLink 2 dialect extension
//! (`message_definitions/swarmctl.xml`, ids 44000-44009): SWARM_MESH_NODE, one agent's
//! features and first-layer latent per decision period (DGN's two rounds), and
//! SWARM_MESH_TARGET, a ground radio's position, relayed by agents with its age and hop
//! count. MAVLink's guidance prefers such a dedicated message to TUNNEL. An agent also sends
//! common.xml's HEARTBEAT on the mesh, as every MAVLink component does.
//!
//! * [`frame`]: MAVLink 2 framing and checksums, datagram scanning; hostile input is a
//!   counted [`Reject`], never a panic.
//! * [`message`]: the two messages' fields, wire layout and range checks, and the int8
//!   quantization of the latent ([`QuantizedLatent`]).
//!
//! Hand-written rather than generated: two fixed messages are ~200 lines, while generating
//! them with `mavlink-bindgen` at build time adds a build dependency (and its XML parser and
//! code generator) to every first build, which this project keeps small. The dialect test
//! recomputes each message's CRC_EXTRA and layout from the XML, which is what a generator
//! would guarantee. What does not live here: who hears whom (the radio, or the SITL's
//! emulation of it in `swarm_sitl::mesh`) and what an agent does with what it hears
//! (`swarmctl::agent`).

pub mod frame;
pub mod message;

pub use frame::{Header, Reject};

/// How many times a period a ground radio beacons its position (SWARM_MESH_TARGET): the
/// field's `swarmctl beacon` and the SITL's simulated radios alike. Four: at 30 % datagram loss
/// a radio in range then goes a whole period unheard 0.8 % of the time, against 9 % with two,
/// and drops out of the agents' neighbourhoods that much less (BENCHMARKS.md, "Four beacons a
/// period"). A beacon is one small datagram.
pub const BEACONS_PER_PERIOD: u32 = 4;
pub use message::{decode, decode_signed, lookup, MeshMessage, NodeState, Phase, QuantizedLatent, TargetPosition, MAX_LATENT, MESH_COMPONENT};

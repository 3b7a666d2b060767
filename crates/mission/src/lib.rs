//! # swarm-mission: the mission file that `swarmctl fly`, `swarmctl sim` and `swarm-sitl` read
//!
//! A mission says where the task's normalized map lies on Earth, which vehicles fly it and
//! over which links, how the targets are tracked or simulated, which policy decides, and
//! what the aircraft do when it ends. It is parsed in two stages, as the style guide asks:
//! [`raw`] mirrors the YAML exactly (serde, unknown fields refused), then
//! [`Mission::from_raw`] checks every value once and builds the typed [`Mission`] the rest of
//! the program trusts. Every error names the file, line and column of the offending value
//! and says what would be accepted ([`MissionError`]); line numbers of semantic errors come
//! from [`locate`], which maps YAML paths to source positions.
//!
//! Mission files are outside input and are read as such: at most [`MAX_MISSION_BYTES`], no
//! node nested deeper than [`MAX_NESTING_DEPTH`] (refused while scanning, so the time is
//! linear in the file's size), every number finite and inside a stated range, unknown keys
//! refused everywhere, names and link strings bounded and free of control characters, and
//! error messages safe to print.
//!
//! [`frame`] converts between the normalized map and WGS84 (through ECEF and a local ENU
//! tangent plane). This crate does no networking and reads only the mission file itself.

pub mod frame;
pub mod link;
pub mod locate;
pub mod raw;

mod checked;

pub use checked::*;
pub use checked::FieldError;
pub use frame::{Geo, MapFrame};
pub use link::{Link, LinkError};

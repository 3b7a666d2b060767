//! # swarmctl: a MAVLink ground-control swarm controller for dynamic network bridging
//!
//! The library behind the `swarmctl` binary. The task model (graph, reward, targets,
//! baselines, oracle) is the pure `bridging` crate; mission files are `swarm-mission`. This
//! crate holds what the commands do:
//!
//! * [`cli`]: argument parsing (the clap flags in [`cli::args`], validated once) and dispatch,
//!   the exit-code contract.
//! * [`policies`]: turns a policy name or bundle path into a [`bridging::Policy`].
//! * [`eval`]: the paper's evaluation protocol over seeded scenarios, with the oracle bound;
//!   [`compare`]: `swarmctl eval`, the policies it compares, their table and figures.
//! * [`plot`]: SVG figures of trajectories and coverage.
//! * [`progress`]: `eval`'s progress on stderr (a bar on a terminal, plain lines elsewhere).
//! * [`logging`]: the stderr log setup (filter, colours only on a terminal, component per line).
//! * [`run`]: `fly` and `sim`: validation, links, the record; [`flight`]: the controller
//!   itself; [`link`], [`mav`], [`tlog`]: MAVLink on the wire and on disk.
//! * [`view`]: the live view in a browser (`--serve`), `replay` and `view-demo`.
//! * [`agent`]: the onboard mode (`swarmctl agent`, `sim --onboard`): one agent per UAV,
//!   deciding from its FC link and the mesh only.
//! * [`exit`]: every failure and its exit code, in one place.

pub mod agent;
pub mod cli;
pub mod compare;
pub mod coverage;
pub mod episodes;
pub mod eval;
pub mod exit;
pub mod flight;
pub mod link;
pub mod logging;
pub mod mav;
pub mod plot;
pub mod policies;
pub mod progress;
pub mod run;
pub mod shutdown;
pub mod sim;
pub mod tlog;
pub mod view;

//! # bridging: the dynamic network bridging task model
//!
//! This crate is the pure core of swarmctl: the Dec-POMDP of *Distributed Autonomous Swarm
//! Formation for Dynamic Network Bridging* (Galliera et al.), as plain deterministic
//! functions and data. N agents (UAV relays) on the normalized map `[0,1]^2` must keep a
//! communication path alive between two moving targets T1 and T2, each agent seeing only its
//! one-hop neighborhood.
//!
//! What lives here: the configuration of the task ([`TaskConfig`]), the action encoding
//! ([`Action`]), the neighborhood graph ([`Graph`]), the target motion `U_T`
//! ([`targets`]), per-node observations ([`observation`]), the reward and its components
//! ([`reward`]), the state of the task ([`World`]) and the environment that steps it
//! ([`Env`]), with any number K of targets (two in the paper's task), the policy interface shared
//! by every decision maker ([`Policy`]), the non-learning baselines ([`heuristic`], and for K
//! targets [`relay_tree`]) and the oracle upper bound on coverage ([`oracle`]).
//!
//! What does not: sockets, async, clocks, files, MAVLink, neural networks. The controller
//! (`swarmctl`), the SITL and the Python bindings all call into this crate; it calls nothing
//! of theirs. Same inputs, same outputs, on every machine: randomness comes only from
//! `rand_chacha` generators seeded by the caller, sampled with this crate's own integer
//! arithmetic so that no dependency upgrade can change a scenario.
//!
//! Every place where the paper is silent or ambiguous is decided in one place, the
//! [`interpretation`] module, and made configurable through [`TaskConfig`] where a researcher
//! would want to vary it.

pub mod action;
pub mod config;
pub mod env;
pub mod geometry;
pub mod graph;
pub mod heuristic;
pub mod interpretation;
pub mod observation;
pub mod oracle;
pub mod policy;
pub mod relay_tree;
pub mod reward;
pub mod rng;
pub mod targets;
pub mod world;

pub use action::{Action, ACTION_COUNT};
pub use config::{ConfigError, DiagonalMode, TargetMotionSpec, TaskConfig};
pub use env::{Env, StepOutcome};
pub use geometry::Point;
pub use graph::Graph;
pub use observation::{Neighborhood, NodeFeatures, NODE_FEATURES};
pub use policy::{Decision, Policy, PolicyFault};
pub use reward::Reward;
pub use targets::TargetMotion;
pub use world::World;

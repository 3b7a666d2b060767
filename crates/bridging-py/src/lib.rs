//! # bridging-py: the task model, reached from Python
//!
//! Training drives the very `bridging::Env` that `swarmctl` runs, never a second
//! implementation of the dynamics. This crate has two layers:
//!
//! - [`batch`]: a pure-Rust batch of environments stepped in one call, writing graph
//!   observations (node features, padded one-hop neighborhoods with masks, adjacency) into
//!   flat buffers laid out as numpy arrays. No Python here, so `cargo test --workspace`
//!   exercises it without an interpreter.
//! - `python` (cargo feature `python`, turned on by maturin through `pyproject.toml`): the
//!   PyO3 module `bridging_py._core` around [`batch::BatchEnv`]. The Python package in
//!   `python/bridging_py` turns its byte buffers into numpy arrays and builds the PettingZoo
//!   `ParallelEnv` and the vector env on top.
//!
//! It depends on nothing but the task model and serde_json: no tokio, no MAVLink, no tract.

pub mod batch;

#[cfg(feature = "python")]
mod python;

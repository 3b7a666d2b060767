//! From a policy reference (a built-in name or a bundle directory) to a [`Policy`].
//!
//! Built-ins: `heuristic` (the strongest centralized baseline, [`RelayHeuristic`]),
//! `heuristic-paper` (Algorithm 1, interior reading), `heuristic-paper-literal` (Algorithm 1
//! as written), `hold` and `random`. Anything else must be a policy bundle directory, loaded
//! with the tract-onnx runtime of `dgn-runtime` (see `training/README.md`).

use bridging::heuristic::{PaperHeuristic, PaperReading, RelayHeuristic};
use bridging::policy::{Hold, Random};
use bridging::{Policy, TaskConfig};
use std::path::{Path, PathBuf};
use swarm_mission::BUILTIN_POLICIES;

/// Why a policy could not be loaded. Maps to exit code 3.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("policy `{0}` is neither a built-in policy ({list}) nor a policy bundle directory", list = BUILTIN_POLICIES.join(", "))]
    Unknown(String),
    #[error("policy bundle {}: {message}", path.display())]
    Bundle { path: PathBuf, message: String },
}

/// A built-in policy by name.
pub fn builtin(name: &str) -> Option<Box<dyn Policy>> {
    Some(match name {
        "heuristic" => Box::new(RelayHeuristic),
        "heuristic-paper" => Box::new(PaperHeuristic::new(PaperReading::Interior)),
        "heuristic-paper-literal" => Box::new(PaperHeuristic::new(PaperReading::Literal)),
        "hold" => Box::new(Hold),
        "random" => Box::new(Random::default()),
        _ => return None,
    })
}

/// Loads `spec` (name or bundle path) for a task `task`.
pub fn load(spec: &str, task: &TaskConfig) -> Result<Box<dyn Policy>, LoadError> {
    if let Some(p) = builtin(spec) {
        return Ok(p);
    }
    let path = Path::new(spec);
    if path.is_dir() {
        return load_bundle(path, task);
    }
    Err(LoadError::Unknown(spec.to_string()))
}

/// A learned policy bundle (`dgn-runtime`): manifest, models and the task it was trained
/// for are all checked here, before anything flies.
fn load_bundle(path: &Path, task: &TaskConfig) -> Result<Box<dyn Policy>, LoadError> {
    dgn_runtime::DgnPolicy::load_for_task(path, task)
        .map(|p| Box::new(p) as Box<dyn Policy>)
        .map_err(|e| LoadError::Bundle { path: path.to_path_buf(), message: e.to_string() })
}

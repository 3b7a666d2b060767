//! From a policy reference (a built-in name or a bundle directory) to a [`Policy`].
//!
//! Built-ins: `heuristic` (the strongest centralized baseline, [`RelayHeuristic`]),
//! `heuristic-paper` (Algorithm 1, interior reading), `heuristic-paper-literal` (Algorithm 1
//! as written), `heuristic-tree` (relays along the targets' minimum spanning tree, for any
//! number of targets: [`TreeRelayHeuristic`]), `hold` and `random`. `dgn` (the name the eval table prints for it) is the
//! shipped learned policy, the bundle `policies/dgn` found by [`shipped_bundle`]. Anything
//! else must be a policy bundle directory, loaded with the tract-onnx runtime of
//! `dgn-runtime` (see `training/README.md`).
//!
//! How bundles load is the caller's [`LoadOptions`], passed to [`load`] (no process-wide
//! state): a bundle is refused (exit 3) on a task with more or fewer agents than its manifest
//! says it was trained and validated on, unless the operator passed `--allow-untrained-size`
//! ([`LoadOptions::allow_untrained_size`]); its models run batched, once per decision for the
//! whole swarm ([`dgn_runtime::Execution::Batched`]), unless the operator passed
//! `--per-agent-runs` ([`LoadOptions::per_agent_runs`]): the same decisions either way.

use bridging::heuristic::{PaperHeuristic, PaperReading, RelayHeuristic};
use bridging::policy::{Hold, Random};
use bridging::relay_tree::TreeRelayHeuristic;
use bridging::{Policy, TaskConfig};
use std::path::{Path, PathBuf};
use swarm_mission::BUILTIN_POLICIES;

/// The name of the shipped learned policy.
pub const SHIPPED_NAME: &str = "dgn";
/// Where the shipped bundle lives in the repository.
pub const SHIPPED_DIR: &str = "policies/dgn";
/// Overrides where `--policy dgn` looks (a bundle directory).
pub const SHIPPED_ENV: &str = "SWARMCTL_DGN_BUNDLE";

/// The operator's choices for loading learned policy bundles (built-ins ignore them).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoadOptions {
    /// `--allow-untrained-size`: bundles load on swarm sizes outside the range their
    /// manifest states.
    pub allow_untrained_size: bool,
    /// `--per-agent-runs`: bundles run their models per node and per agent (batch 1) rather
    /// than batched over the swarm.
    pub per_agent_runs: bool,
}

impl LoadOptions {
    /// How bundles loaded with these options run their models.
    pub fn execution(&self) -> dgn_runtime::Execution {
        if self.per_agent_runs {
            dgn_runtime::Execution::PerAgent
        } else {
            dgn_runtime::Execution::Batched
        }
    }
}

/// Where `--policy dgn` may be, in the order tried: `policies/dgn` under the working
/// directory, under each ancestor of the executable's directory (a binary inside the
/// repository), and under the repository this binary was built from. `$SWARMCTL_DGN_BUNDLE`,
/// when set, replaces them all.
pub fn shipped_candidates() -> Vec<PathBuf> {
    if let Some(d) = std::env::var_os(SHIPPED_ENV) {
        return vec![PathBuf::from(d)];
    }
    let mut v = vec![PathBuf::from(SHIPPED_DIR)];
    if let Ok(exe) = std::env::current_exe() {
        for a in exe.ancestors().skip(1) {
            v.push(a.join(SHIPPED_DIR));
        }
    }
    v.push(Path::new(env!("CARGO_MANIFEST_DIR")).join(SHIPPED_DIR));
    v
}

/// The shipped bundle: the first of [`shipped_candidates`] holding a manifest.
pub fn shipped_bundle() -> Result<PathBuf, LoadError> {
    let c = shipped_candidates();
    c.iter()
        .find(|d| d.join(dgn_runtime::bundle::MANIFEST_FILE).is_file())
        .cloned()
        .ok_or_else(|| LoadError::ShippedMissing { searched: c.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ") })
}

#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("policy `{0}` is neither a built-in policy ({list}) nor a policy bundle directory", list = BUILTIN_POLICIES.join(", "))]
    Unknown(String),
    #[error("policy bundle {}: {message}", path.display())]
    Bundle { path: PathBuf, message: String },
    #[error("policy `dgn`: the shipped bundle policies/dgn was not found (looked in: {searched}); run from the repository, set {SHIPPED_ENV}=DIR, or pass the bundle directory itself")]
    ShippedMissing { searched: String },
}

/// A built-in policy by name.
pub fn builtin(name: &str) -> Option<Box<dyn Policy>> {
    Some(match name {
        "heuristic" => Box::new(RelayHeuristic),
        "heuristic-paper" => Box::new(PaperHeuristic::new(PaperReading::Interior)),
        "heuristic-paper-literal" => Box::new(PaperHeuristic::new(PaperReading::Literal)),
        "heuristic-tree" => Box::new(TreeRelayHeuristic),
        "hold" => Box::new(Hold),
        "random" => Box::new(Random::default()),
        _ => return None,
    })
}

/// Loads `spec` (name or bundle path) for a task `task`, a bundle as `opts` says.
pub fn load(spec: &str, task: &TaskConfig, opts: &LoadOptions) -> Result<Box<dyn Policy>, LoadError> {
    if let Some(p) = builtin(spec) {
        return Ok(p);
    }
    if spec == SHIPPED_NAME {
        return load_bundle(&shipped_bundle()?, task, opts);
    }
    let path = Path::new(spec);
    if path.is_dir() {
        return load_bundle(path, task, opts);
    }
    Err(LoadError::Unknown(spec.to_string()))
}

/// A learned policy bundle (`dgn-runtime`): manifest, models and the task it was trained
/// for are all checked here, before anything flies.
fn load_bundle(path: &Path, task: &TaskConfig, opts: &LoadOptions) -> Result<Box<dyn Policy>, LoadError> {
    dgn_runtime::DgnPolicy::load_for_task_with(path, task, opts.allow_untrained_size)
        .map(|mut p| {
            p.set_execution(opts.execution());
            Box::new(p) as Box<dyn Policy>
        })
        .map_err(|e| LoadError::Bundle { path: path.to_path_buf(), message: e.to_string() })
}

/// Why `policy` cannot decide on `task`'s K targets, if it cannot: it faults for every agent
/// on the first state of scenario `seed` (the two-target policies' answer to K > 2). `None`
/// with two targets, where every policy decides.
pub fn refuses_k_targets(policy: &mut dyn Policy, task: &TaskConfig, seed: u64) -> Option<String> {
    if task.target_count == 2 {
        return None;
    }
    let env = bridging::Env::new(task.clone(), seed).ok()?;
    let mut out = vec![Ok(bridging::Action::HOLD); task.n_agents()];
    policy.decide(task, env.world(), env.graph(), &mut out);
    match out.first() {
        Some(Err(fault)) if out.iter().all(Result::is_err) => Some(fault.to_string()),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dgn_resolves_to_the_shipped_bundle() {
        let dir = shipped_bundle().unwrap();
        assert!(dir.join("manifest.json").is_file());
        let p = load("dgn", &TaskConfig::paper(3), &LoadOptions::default()).unwrap();
        assert_eq!(p.name(), "dgn");
    }

    #[test]
    fn a_bundle_outside_its_trained_sizes_is_refused_unless_allowed() {
        // One past the largest swarm the shipped bundle's manifest states.
        let manifest = dgn_runtime::Manifest::load(&shipped_bundle().unwrap()).unwrap();
        let n = manifest.sizes().agents.max + 1;
        let e = load("dgn", &TaskConfig::paper(n), &LoadOptions::default()).err().expect("refused");
        let msg = e.to_string();
        let range = manifest.sizes().agents.to_string();
        assert!(msg.contains(&format!("{n} agents")) && msg.contains(&range) && msg.contains("--allow-untrained-size"), "{msg}");
        let ok = load("dgn", &TaskConfig::paper(n), &LoadOptions { allow_untrained_size: true, ..LoadOptions::default() });
        assert!(ok.is_ok());
    }
}

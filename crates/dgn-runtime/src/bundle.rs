//! The policy bundle on disk: its manifest, and every check made before a policy may fly.
//!
//! A bundle is a directory written by `training/dgn/export.py`:
//!
//! | file | what |
//! |---|---|
//! | `manifest.json` | format and version, node-feature layout and normalization, neighborhood size, action map, the task it was trained for, model I/O shapes, training record |
//! | `encoder.onnx` | node encoder + first attention layer: `features [1,K,9]`, `mask [1,K]` -> `latent [1,H]` |
//! | `agent.onnx` | second attention layer + LSTM + dueling head: `latents [1,K,H]`, `mask [1,K]`, `h [1,L]`, `c [1,L]` -> `q [1,9]`, `h_out [1,L]`, `c_out [1,L]` |
//! | `golden.json` | inputs and PyTorch outputs, for the parity test (not needed to fly) |
//!
//! [`Manifest::load`] reads and checks the manifest against what this runtime understands;
//! [`crate::DgnPolicy::load`] then checks that the ONNX files agree with it. Each failure is a
//! [`BundleError`] naming the file and the field, and what would have been accepted.

use bridging::observation::FEATURE_NAMES;
use bridging::{Action, DiagonalMode, TaskConfig, ACTION_COUNT, NODE_FEATURES};
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// The `format` string of a DGN bundle manifest.
pub const FORMAT: &str = "swarmctl-dgn";
/// The manifest versions this runtime reads.
pub const SUPPORTED_VERSIONS: &[u32] = &[1];
pub const MANIFEST_FILE: &str = "manifest.json";
pub const GOLDEN_FILE: &str = "golden.json";

/// Why a bundle cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    #[error("{path}: not a policy bundle directory (expected a directory with {MANIFEST_FILE}, encoder.onnx and agent.onnx)")]
    NotADirectory { path: PathBuf },
    #[error("{path}: missing {what}")]
    MissingFile { path: PathBuf, what: &'static str },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{path}: invalid manifest: {message}")]
    Manifest { path: PathBuf, message: String },
    #[error("{path}: format is {found:?}; this runtime reads {FORMAT:?}")]
    UnknownFormat { path: PathBuf, found: String },
    #[error("{path}: format_version {found} is not supported; this runtime reads version(s) {supported:?}")]
    UnsupportedVersion { path: PathBuf, found: u32, supported: &'static [u32] },
    #[error("{path}: {field}: {message}")]
    Field { path: PathBuf, field: String, message: String },
    #[error("{path}: {tensor}: shape {found} does not match the manifest's {expected:?}")]
    Shape { path: PathBuf, tensor: String, expected: Vec<usize>, found: String },
    #[error("{path}: cannot load the model: {message}")]
    Model { path: PathBuf, message: String },
    #[error("bundle trained for {field} = {bundle}, but the task has {field} = {task}; retrain or use a task with {field} = {bundle}")]
    TaskMismatch { field: &'static str, bundle: String, task: String },
}

#[derive(Debug, Clone, Deserialize)]
pub struct TensorSpec {
    pub name: String,
    pub shape: Vec<usize>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ModelSpec {
    pub file: String,
    #[serde(default)]
    pub opset: Option<u32>,
    pub inputs: Vec<TensorSpec>,
    pub outputs: Vec<TensorSpec>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct Models {
    pub encoder: ModelSpec,
    pub agent: ModelSpec,
}

#[derive(Debug, Clone, Deserialize)]
pub struct NodeFeatureSpec {
    pub names: Vec<String>,
    pub offset: Vec<f32>,
    pub scale: Vec<f32>,
}

#[derive(Debug, Clone, Deserialize)]
pub struct NeighborhoodSpec {
    pub size: usize,
}

#[derive(Debug, Clone, Deserialize)]
pub struct ActionSpec {
    pub count: usize,
    pub hold: usize,
    pub signs: Vec<[i8; 2]>,
}

/// The task a bundle was trained for.
#[derive(Debug, Clone, Deserialize)]
pub struct TaskSpec {
    pub n_agents: usize,
    pub comm_range: f64,
    pub step: f64,
    pub episode_steps: usize,
    pub diagonal: DiagonalMode,
}

#[derive(Debug, Clone, Deserialize)]
pub struct RecurrentSpec {
    pub size: usize,
}

/// `manifest.json`, checked.
#[derive(Debug, Clone, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    #[serde(default = "default_name")]
    pub name: String,
    pub node_features: NodeFeatureSpec,
    pub neighborhood: NeighborhoodSpec,
    pub actions: ActionSpec,
    pub task: TaskSpec,
    pub models: Models,
    pub recurrent_state: RecurrentSpec,
    /// The training record (config, seed, commit, demonstrations, time), kept as written.
    #[serde(default)]
    pub training: serde_json::Value,
    #[serde(default)]
    pub evaluation: Option<serde_json::Value>,
}

fn default_name() -> String {
    "dgn".into()
}

/// The relative tolerance for comm range and step (they are written as decimal JSON).
const TASK_TOLERANCE: f64 = 1e-9;

impl Manifest {
    /// Reads `dir/manifest.json` and checks everything that does not need the ONNX files.
    pub fn load(dir: &Path) -> Result<Manifest, BundleError> {
        if !dir.is_dir() {
            return Err(BundleError::NotADirectory { path: dir.to_path_buf() });
        }
        let path = dir.join(MANIFEST_FILE);
        if !path.is_file() {
            return Err(BundleError::MissingFile { path, what: "the manifest" });
        }
        let text = std::fs::read_to_string(&path).map_err(|source| BundleError::Io { path: path.clone(), source })?;
        // Format and version first, so that a future manifest gets the version error rather
        // than a confusing missing-field one.
        let head: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| BundleError::Manifest { path: path.clone(), message: e.to_string() })?;
        let format = head.get("format").and_then(|v| v.as_str()).unwrap_or("").to_string();
        if format != FORMAT {
            return Err(BundleError::UnknownFormat { path, found: format });
        }
        let version = head.get("format_version").and_then(|v| v.as_u64()).unwrap_or(0) as u32;
        if !SUPPORTED_VERSIONS.contains(&version) {
            return Err(BundleError::UnsupportedVersion { path, found: version, supported: SUPPORTED_VERSIONS });
        }
        let m: Manifest =
            serde_json::from_value(head).map_err(|e| BundleError::Manifest { path: path.clone(), message: e.to_string() })?;
        m.check(&path)?;
        Ok(m)
    }

    fn check(&self, path: &Path) -> Result<(), BundleError> {
        let field = |field: &str, message: String| BundleError::Field { path: path.to_path_buf(), field: field.into(), message };
        let nf = &self.node_features;
        if nf.names != FEATURE_NAMES {
            return Err(field(
                "node_features.names",
                format!("{:?} is not this runtime's layout {:?} (bridging::observation)", nf.names, FEATURE_NAMES),
            ));
        }
        for (name, v) in [("node_features.offset", &nf.offset), ("node_features.scale", &nf.scale)] {
            if v.len() != NODE_FEATURES || v.iter().any(|x| !x.is_finite()) {
                return Err(field(name, format!("needs {NODE_FEATURES} finite numbers, got {v:?}")));
            }
        }
        if self.neighborhood.size < 1 {
            return Err(field("neighborhood.size", "must be at least 1 (the node itself)".into()));
        }
        let a = &self.actions;
        if a.count != ACTION_COUNT || a.hold != Action::HOLD.index() {
            return Err(field(
                "actions",
                format!("count {} / hold {}: this runtime has {ACTION_COUNT} actions with hold = {}", a.count, a.hold, Action::HOLD.index()),
            ));
        }
        let expected: Vec<[i8; 2]> = Action::all().map(|x| { let (dx, dy) = x.signs(); [dx, dy] }).collect();
        if a.signs != expected {
            return Err(field("actions.signs", format!("{:?} is not the action map index = 3*ix + iy: {expected:?}", a.signs)));
        }
        if self.recurrent_state.size == 0 {
            return Err(field("recurrent_state.size", "must be at least 1".into()));
        }
        if self.task.n_agents == 0 || !self.task.comm_range.is_finite() || !self.task.step.is_finite() {
            return Err(field("task", "n_agents, comm_range and step must be positive numbers".into()));
        }
        let (k, l) = (self.neighborhood.size, self.recurrent_state.size);
        let h = self.latent_size(path)?;
        let want = |spec: &ModelSpec, ins: &[(&str, Vec<usize>)], outs: &[(&str, Vec<usize>)], which: &str| {
            let got_in: Vec<(&str, &Vec<usize>)> = spec.inputs.iter().map(|t| (t.name.as_str(), &t.shape)).collect();
            let got_out: Vec<(&str, &Vec<usize>)> = spec.outputs.iter().map(|t| (t.name.as_str(), &t.shape)).collect();
            let exp_in: Vec<(&str, &Vec<usize>)> = ins.iter().map(|(n, s)| (*n, s)).collect();
            let exp_out: Vec<(&str, &Vec<usize>)> = outs.iter().map(|(n, s)| (*n, s)).collect();
            if got_in != exp_in || got_out != exp_out {
                return Err(field(
                    &format!("models.{which}"),
                    format!("inputs {got_in:?} / outputs {got_out:?}; with neighborhood.size {k} and recurrent_state.size {l} expected inputs {exp_in:?} / outputs {exp_out:?}"),
                ));
            }
            Ok(())
        };
        want(
            &self.models.encoder,
            &[("features", vec![1, k, NODE_FEATURES]), ("mask", vec![1, k])],
            &[("latent", vec![1, h])],
            "encoder",
        )?;
        want(
            &self.models.agent,
            &[("latents", vec![1, k, h]), ("mask", vec![1, k]), ("h", vec![1, l]), ("c", vec![1, l])],
            &[("q", vec![1, ACTION_COUNT]), ("h_out", vec![1, l]), ("c_out", vec![1, l])],
            "agent",
        )
    }

    /// `H`, the size of the latent a node shares, from the encoder's output.
    fn latent_size(&self, path: &Path) -> Result<usize, BundleError> {
        match self.models.encoder.outputs.first().map(|t| t.shape.as_slice()) {
            Some([1, h]) if *h > 0 => Ok(*h),
            other => Err(BundleError::Field {
                path: path.to_path_buf(),
                field: "models.encoder.outputs".into(),
                message: format!("expected one output `latent` of shape [1, H], got {other:?}"),
            }),
        }
    }

    pub fn latent(&self) -> usize {
        self.models.encoder.outputs[0].shape[1]
    }

    /// Whether `cfg` is the task this bundle was trained for: comm range, step and diagonal
    /// mode must match (the agent count may differ: ids beyond the trained count and
    /// neighborhoods larger than `neighborhood.size` are outside what it was trained on).
    pub fn check_task(&self, cfg: &TaskConfig) -> Result<(), BundleError> {
        let close = |a: f64, b: f64| (a - b).abs() <= TASK_TOLERANCE * a.abs().max(b.abs()).max(1.0);
        if !close(self.task.comm_range, cfg.comm_range) {
            return Err(BundleError::TaskMismatch {
                field: "comm_range",
                bundle: self.task.comm_range.to_string(),
                task: cfg.comm_range.to_string(),
            });
        }
        if !close(self.task.step, cfg.step) {
            return Err(BundleError::TaskMismatch { field: "step", bundle: self.task.step.to_string(), task: cfg.step.to_string() });
        }
        if self.task.diagonal != cfg.diagonal {
            return Err(BundleError::TaskMismatch {
                field: "diagonal",
                bundle: format!("{:?}", self.task.diagonal),
                task: format!("{:?}", cfg.diagonal),
            });
        }
        Ok(())
    }
}

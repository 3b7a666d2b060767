//! The policy bundle on disk: its manifest, and every check made before a policy may fly.
//!
//! A bundle is a directory written by `training/dgn/export.py`:
//!
//! | file | what |
//! |---|---|
//! | `manifest.json` | format and version, node-feature layout and normalization, neighborhood size, action map, the task it was trained for, model I/O shapes, training record |
//! | `encoder.onnx` | node encoder + first attention layer: `features [1,K,9]`, `mask [1,K]` (and `age [1,K]` with `message_age`) -> `latent [1,H]` |
//! | `agent.onnx` | second attention layer + LSTM + dueling head: `latents [1,K,H]`, `mask [1,K]`, `h [1,L]`, `c [1,L]` -> `q [1,9]`, `h_out [1,L]`, `c_out [1,L]` |
//! | `golden.json` | inputs and PyTorch outputs, for the parity test (not needed to fly) |
//!
//! [`Manifest::load`] reads and checks the manifest against what this runtime understands;
//! [`crate::DgnPolicy::load`] then checks that the ONNX files agree with it. Each failure is a
//! [`BundleError`] naming the file and the field, and what would have been accepted.

use crate::select::Selection;
use bridging::observation::ObservationVersion;
use bridging::{Action, DiagonalMode, TaskConfig, ACTION_COUNT, NODE_FEATURES};
use serde::Deserialize;
use std::io::Read;
use std::path::{Path, PathBuf};

/// The `format` string of a DGN bundle manifest.
pub const FORMAT: &str = "swarmctl-dgn";
/// The manifest versions this runtime reads.
pub const SUPPORTED_VERSIONS: &[u32] = &[1];
pub const MANIFEST_FILE: &str = "manifest.json";
pub const GOLDEN_FILE: &str = "golden.json";
/// The most a manifest may weigh (they are a few KB; this bounds what a bad path can cost).
pub const MAX_MANIFEST_BYTES: u64 = 4 << 20;
/// The most a model file may weigh (the shipped ones are under 1 MB).
pub const MAX_MODEL_BYTES: u64 = 256 << 20;
/// The largest magnitude a normalization offset or scale may have. Raw features are map
/// coordinates in [0, 1], action indices and small counts; a scale beyond this (say 3e38)
/// turns every input into +-inf or garbage and is a broken manifest, not a choice.
pub const MAX_NORMALIZATION: f32 = 1e6;
/// The operator's override of [`BundleError::UntrainedSize`], as the CLI spells it.
pub const UNTRAINED_SIZE_FLAG: &str = "--allow-untrained-size";
/// The task model always has two targets (T1, T2).
pub const TASK_TARGETS: usize = 2;

/// Why a bundle cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum BundleError {
    #[error("{path}: not a policy bundle directory (expected a directory with {MANIFEST_FILE}, encoder.onnx and agent.onnx)")]
    NotADirectory { path: PathBuf },
    #[error("{path}: missing {what}")]
    MissingFile { path: PathBuf, what: &'static str },
    #[error("{path}: {what} is not a regular file ({kind}); a bundle's files must be plain files")]
    NotRegularFile { path: PathBuf, what: &'static str, kind: &'static str },
    #[error("{path}: {what} is {size} bytes, more than the {limit} this runtime reads")]
    TooLarge { path: PathBuf, what: &'static str, size: u64, limit: u64 },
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
    #[error("trained and validated on {range} {what}, but the task has {found} {what}; \
             pass {UNTRAINED_SIZE_FLAG} to run it outside that range anyway")]
    UntrainedSize { path: PathBuf, what: &'static str, range: String, found: usize },
}

/// What is at `path`, for a file the bundle needs: `Ok(size)` for a regular file (symlinks
/// followed), else the error naming what it is instead. Never opens it, so a FIFO cannot block.
pub(crate) fn regular_file(path: &Path, what: &'static str, limit: u64) -> Result<u64, BundleError> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(BundleError::MissingFile { path: path.to_path_buf(), what }),
        Err(source) => return Err(BundleError::Io { path: path.to_path_buf(), source }),
    };
    if !meta.is_file() {
        use std::os::unix::fs::FileTypeExt;
        let t = meta.file_type();
        let kind = if t.is_dir() {
            "a directory"
        } else if t.is_fifo() {
            "a FIFO"
        } else if t.is_char_device() {
            "a character device"
        } else if t.is_block_device() {
            "a block device"
        } else if t.is_socket() {
            "a socket"
        } else {
            "not a plain file"
        };
        return Err(BundleError::NotRegularFile { path: path.to_path_buf(), what, kind });
    }
    if meta.len() > limit {
        return Err(BundleError::TooLarge { path: path.to_path_buf(), what, size: meta.len(), limit });
    }
    Ok(meta.len())
}

/// Reads a bundle file whole, checked by [`regular_file`] first and never past `limit`
/// bytes (a file that grows while being read is refused too).
pub(crate) fn read_bounded(path: &Path, what: &'static str, limit: u64) -> Result<Vec<u8>, BundleError> {
    let size = regular_file(path, what, limit)?;
    let io = |source| BundleError::Io { path: path.to_path_buf(), source };
    let f = std::fs::File::open(path).map_err(io)?;
    let mut buf = Vec::with_capacity(size as usize);
    f.take(limit + 1).read_to_end(&mut buf).map_err(io)?;
    if buf.len() as u64 > limit {
        return Err(BundleError::TooLarge { path: path.to_path_buf(), what, size: buf.len() as u64, limit });
    }
    Ok(buf)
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

/// An inclusive range of counts.
#[derive(Debug, Clone, Copy, Deserialize, PartialEq, Eq)]
pub struct CountRange {
    pub min: usize,
    pub max: usize,
}

impl std::fmt::Display for CountRange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.min == self.max {
            write!(f, "exactly {}", self.min)
        } else {
            write!(f, "{} to {}", self.min, self.max)
        }
    }
}

/// The swarm sizes and target counts a bundle was trained and validated on (manifest field
/// `swarm_sizes`; a manifest without it covers exactly `task.n_agents` agents and 2 targets).
#[derive(Debug, Clone, Deserialize)]
pub struct SwarmSizes {
    pub agents: CountRange,
    pub targets: CountRange,
}

/// `manifest.json`, checked.
#[derive(Debug, Clone, Deserialize)]
pub struct Manifest {
    pub format: String,
    pub format_version: u32,
    #[serde(default = "default_name")]
    pub name: String,
    /// The node-feature layout, `"v1"` (node id; the default, for bundles written before
    /// the field existed), `"v2"` (size-free) or `"v3"` (size-free, with the agents'
    /// tie-break): [`bridging::observation::ObservationVersion`].
    #[serde(default = "default_observation")]
    pub observation: String,
    #[serde(default)]
    pub swarm_sizes: Option<SwarmSizes>,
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
    /// How the action is taken from the Q-values ([`crate::select`]); absent: the argmax.
    #[serde(default)]
    pub action_selection: Option<ActionSelectionSpec>,
    /// The encoder reads each member's message age (absent: it does not).
    #[serde(default)]
    pub message_age: Option<MessageAgeSpec>,
}

/// `message_age` as written: `{"max": A, ...}`. The encoder has a third input `age [1,K]`:
/// per slot, the decisions since that member's features were heard (0: this decision, and
/// for the node itself, a target and padding). An onboard agent keeps a member it did not
/// hear this decision, with the features it last heard, while that is at most `A`
/// decisions old; the ground station, which reads every vehicle's telemetry, gives 0.
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct MessageAgeSpec {
    pub max: u32,
}

/// The largest `message_age.max` this runtime accepts (a member is kept at most this many
/// decisions after it was last heard).
pub const MAX_MESSAGE_AGE: u32 = 16;

/// `action_selection` as written: `{"rule": "argmax"}` or
/// `{"rule": "co_located_rank", "within": W}` (W in map units, `0 < W <= task.step`).
#[derive(Debug, Clone, Deserialize, PartialEq)]
pub struct ActionSelectionSpec {
    pub rule: String,
    #[serde(default)]
    pub within: Option<f64>,
}

fn default_name() -> String {
    "dgn".into()
}

fn default_observation() -> String {
    "v1".into()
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
        let bytes = read_bounded(&path, "the manifest", MAX_MANIFEST_BYTES)?;
        let text = String::from_utf8(bytes).map_err(|e| BundleError::Manifest { path: path.clone(), message: format!("not UTF-8: {e}") })?;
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
        let Some(version) = ObservationVersion::parse(&self.observation) else {
            return Err(field("observation", format!("{:?} is not an observation layout this runtime builds {:?}", self.observation, ObservationVersion::NAMES)));
        };
        let nf = &self.node_features;
        let names = version.feature_names();
        if nf.names != names {
            return Err(field(
                "node_features.names",
                format!("{:?} is not this runtime's observation {} layout {names:?} (bridging::observation)", nf.names, version.name()),
            ));
        }
        for (name, v) in [("node_features.offset", &nf.offset), ("node_features.scale", &nf.scale)] {
            if v.len() != NODE_FEATURES || v.iter().any(|x| !x.is_finite()) {
                return Err(field(name, format!("needs {NODE_FEATURES} finite numbers, got {v:?}")));
            }
            if let Some((j, x)) = v.iter().enumerate().find(|(_, x)| x.abs() > MAX_NORMALIZATION) {
                return Err(field(
                    name,
                    format!("{x:e} for feature {:?} is beyond +-{MAX_NORMALIZATION:e}: raw features are map coordinates, action indices and small counts, so this would turn them into overflowing or meaningless inputs", names[j]),
                ));
            }
        }
        let sizes = self.sizes();
        for (what, r) in [("swarm_sizes.agents", sizes.agents), ("swarm_sizes.targets", sizes.targets)] {
            if r.min == 0 || r.min > r.max {
                return Err(field(what, format!("min {} / max {}: needs 1 <= min <= max", r.min, r.max)));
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
        self.selection_checked().map_err(|m| field("action_selection", m))?;
        if self.recurrent_state.size == 0 {
            return Err(field("recurrent_state.size", "must be at least 1".into()));
        }
        if self.task.n_agents == 0 || !self.task.comm_range.is_finite() || !self.task.step.is_finite() {
            return Err(field("task", "n_agents, comm_range and step must be positive numbers".into()));
        }
        if let Some(a) = &self.message_age {
            if a.max == 0 || a.max > MAX_MESSAGE_AGE {
                return Err(field("message_age.max", format!("{}: needs 1 to {MAX_MESSAGE_AGE} decisions (omit message_age for an encoder without the age input)", a.max)));
            }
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
        let mut encoder_inputs = vec![("features", vec![1, k, NODE_FEATURES]), ("mask", vec![1, k])];
        if self.message_age.is_some() {
            encoder_inputs.push(("age", vec![1, k]));
        }
        want(&self.models.encoder, &encoder_inputs, &[("latent", vec![1, h])], "encoder")?;
        want(
            &self.models.agent,
            &[("latents", vec![1, k, h]), ("mask", vec![1, k]), ("h", vec![1, l]), ("c", vec![1, l])],
            &[("q", vec![1, ACTION_COUNT]), ("h_out", vec![1, l]), ("c_out", vec![1, l])],
            "agent",
        )
    }

    /// The action selection ([`crate::select`]), or what is wrong with the manifest's.
    fn selection_checked(&self) -> Result<Selection, String> {
        let Some(spec) = &self.action_selection else {
            return Ok(Selection::Argmax);
        };
        match (spec.rule.as_str(), spec.within) {
            ("argmax", None) => Ok(Selection::Argmax),
            ("co_located_rank", Some(w)) if w.is_finite() && w > 0.0 && w <= self.task.step => Ok(Selection::CoLocatedRank { within: w }),
            ("co_located_rank", w) => Err(format!(
                "co_located_rank needs \"within\": a distance in map units above 0 and at most the task's step {}, got {w:?}",
                self.task.step
            )),
            ("argmax", Some(w)) => Err(format!("argmax takes no \"within\" (got {w})")),
            (rule, _) => Err(format!("rule {rule:?} is not one of {:?}", crate::select::RULES)),
        }
    }

    /// How the action is taken from the Q-values (checked at load).
    pub fn selection(&self) -> Selection {
        self.selection_checked().unwrap_or_default()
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

    /// The largest message age the encoder reads (`message_age.max`); 0: it reads none.
    pub fn message_age(&self) -> u32 {
        self.message_age.as_ref().map_or(0, |a| a.max)
    }

    /// The observation layout (checked at load).
    pub fn observation_version(&self) -> ObservationVersion {
        ObservationVersion::parse(&self.observation).unwrap_or_default()
    }

    /// The swarm sizes and target counts trained and validated on.
    pub fn sizes(&self) -> SwarmSizes {
        self.swarm_sizes.clone().unwrap_or(SwarmSizes {
            agents: CountRange { min: self.task.n_agents, max: self.task.n_agents },
            targets: CountRange { min: TASK_TARGETS, max: TASK_TARGETS },
        })
    }

    /// Refuses a task whose number of agents (or targets) is outside what the bundle was
    /// trained and validated on ([`BundleError::UntrainedSize`]). `dir` names the bundle.
    pub fn check_size(&self, dir: &Path, cfg: &TaskConfig) -> Result<(), BundleError> {
        let s = self.sizes();
        for (what, r, found) in [("agents", s.agents, cfg.n_agents()), ("targets", s.targets, TASK_TARGETS)] {
            if found < r.min || found > r.max {
                return Err(BundleError::UntrainedSize { path: dir.to_path_buf(), what, range: r.to_string(), found });
            }
        }
        Ok(())
    }

    /// Whether `cfg` is the task this bundle was trained for: comm range, step and diagonal
    /// mode must match. The agent count is [`Manifest::check_size`]'s (an operator may
    /// override that one).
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

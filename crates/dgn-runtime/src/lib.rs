//! # dgn-runtime: the learned DGN policy, run per agent with tract-onnx
//!
//! What lives here: loading and validating a policy bundle ([`bundle`]), and [`DgnPolicy`],
//! which implements [`bridging::Policy`] like the heuristics do, so `swarmctl eval`, `sim` and
//! `fly` can swap one for the other. What does not: training and export (Python, in
//! `training/`), the task model (`bridging`), fallbacks on a fault (the controller's job:
//! a [`bridging::PolicyFault`] for one agent leaves the others deciding).
//!
//! Decentralized as in the paper: every node (agents *and* targets) runs `encoder.onnx` on
//! its own one-hop neighborhood and gets the latent it would broadcast; every active agent
//! runs `agent.onnx` on its neighbors' latents and its own LSTM state. Nothing else crosses
//! between nodes. The recurrent state lives per agent and is zeroed by [`Policy::reset`].
//! In one process the "broadcast" is a vector indexed by node, but each latent depends only
//! on its node's neighborhood, and each decision only on the latents of the agent's
//! neighborhood, which is exactly what a radio round would carry.
//!
//! Two ways to run that round ([`Execution`]): per agent (the default, one batch-1 model run
//! per node and per agent, as separate vehicles would), or batched, for a controller that
//! decides for the whole swarm: the same two models with their batch dimension set to the
//! swarm's size, so one encoder run and one agent run per decision. The bundle's models
//! were exported with batch 1 written into their `Reshape` shapes (`[1, 5, 4, 8]`): for a
//! batched plan each such leading 1 becomes ONNX's 0 ("the input's own dimension"), which
//! is what batch-generic export would have written ([`batch_generic`]); the bundle's files
//! and its format stay as they are. Each row of a batch
//! sees only its own node's inputs, so the decisions are the per-agent ones (a test checks
//! it on the golden vectors and on a whole episode). The per-agent calls
//! ([`DgnPolicy::encode`], [`DgnPolicy::agent_step`]) stay as they are for an onboard
//! runtime; the batched ones sit beside them ([`DgnPolicy::encode_batch`],
//! [`DgnPolicy::agent_step_batch`]).
//!
//! ```no_run
//! use bridging::{Env, Policy, TaskConfig};
//! let cfg = TaskConfig::paper(3);
//! let mut policy = dgn_runtime::DgnPolicy::load_for_task("policies/dgn".as_ref(), &cfg)?;
//! # Ok::<(), dgn_runtime::BundleError>(())
//! ```

pub mod bundle;
mod guard;
pub mod select;

pub use bundle::{BundleError, Manifest};
pub use select::Selection;

use bridging::observation::{node_features_versioned, NodeFeatures, ObservationVersion};
use bridging::{Action, Decision, Graph, Policy, PolicyFault, TaskConfig, World, ACTION_COUNT, NODE_FEATURES};
use std::path::{Path, PathBuf};
use tract_onnx::prelude::*;

/// A loaded model with its run state spawned once: `SimplePlan::run` would allocate a fresh
/// state on every call, which is most of the cost of a model this small.
struct Plan {
    state: std::cell::RefCell<TypedSimpleState>,
}

impl Plan {
    fn new(plan: Arc<TypedRunnableModel>) -> TractResult<Plan> {
        Ok(Plan { state: std::cell::RefCell::new(plan.spawn()?) })
    }
    /// One run; a panic inside tract (a model that loaded but is not sound) is an error, so
    /// the agent falls back instead of the controller crashing.
    fn run(&self, inputs: TVec<TValue>) -> TractResult<TVec<TValue>> {
        guard::contain(|| self.state.borrow_mut().run(inputs)).unwrap_or_else(|panic| Err(TractError::msg(format!("tract failed running the model ({panic})"))))
    }
}

/// Node `v`'s neighborhood truncated to at most `k` members: the task model's rule
/// ([`bridging::observation::Neighborhood::bounded`]), shared with the other side of training.
pub fn bounded_neighborhood(world: &World, graph: &Graph, v: usize, k: usize) -> Vec<usize> {
    bridging::observation::Neighborhood::bounded(world, graph, v, k).members
}

/// How [`DgnPolicy`]'s [`Policy::decide`] runs the models.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Execution {
    /// One encoder run per node and one agent run per agent, each of batch 1: what separate
    /// vehicles run (the paper's decentralized execution).
    #[default]
    PerAgent,
    /// One encoder run for every node and one agent run for every agent per decision (the
    /// models' batch dimension set to the swarm's size, plans built once per size).
    Batched,
}

/// The models planned for a batch of `nodes` encoder rows and `agents` agent rows.
struct BatchPlans {
    nodes: usize,
    agents: usize,
    encoder: Plan,
    agent: Plan,
}

/// One agent's recurrent state.
#[derive(Debug, Clone)]
struct AgentState {
    h: Vec<f32>,
    c: Vec<f32>,
}

/// The learned policy of a bundle, behind [`bridging::Policy`].
pub struct DgnPolicy {
    dir: PathBuf,
    manifest: Manifest,
    encoder: Plan,
    agent: Plan,
    /// Both models' bytes, kept to plan them again for a batch size.
    encoder_bytes: Vec<u8>,
    agent_bytes: Vec<u8>,
    execution: Execution,
    batch: Option<BatchPlans>,
    k: usize,
    latent: usize,
    lstm: usize,
    observation: ObservationVersion,
    selection: Selection,
    /// The manifest's `message_age.max` (0: the encoder has no age input).
    message_age: u32,
    states: Vec<AgentState>,
    last_q: Vec<Option<[f32; ACTION_COUNT]>>,
}

impl std::fmt::Debug for DgnPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DgnPolicy").field("dir", &self.dir).field("k", &self.k).finish_non_exhaustive()
    }
}

fn load_model(dir: &Path, spec: &bundle::ModelSpec, what: &'static str) -> Result<(Plan, Vec<u8>), BundleError> {
    let path = dir.join(&spec.file);
    let bytes = bundle::read_bounded(&path, what, bundle::MAX_MODEL_BYTES)?;
    let plan = plan_model(&path, &bytes, spec, 1)?;
    Ok((plan, bytes))
}

/// The model in `bytes` planned for a batch of `batch` (the manifest's shapes have batch 1).
fn plan_model(path: &Path, bytes: &[u8], spec: &bundle::ModelSpec, batch: usize) -> Result<Plan, BundleError> {
    // tract may panic on a damaged file (see `guard`): that is a bad model, not a crash.
    guard::contain(|| build_plan(path, bytes, spec, batch)).unwrap_or_else(|panic| {
        Err(BundleError::Model { path: path.to_path_buf(), message: format!("the model is damaged: tract failed reading it ({panic})") })
    })
}

/// `shape` (the manifest's, batch first) with the batch dimension set to `batch`.
fn with_batch(shape: &[usize], batch: usize) -> Vec<usize> {
    let mut s = shape.to_vec();
    if let Some(b) = s.first_mut() {
        *b = batch;
    }
    s
}

/// Rewrites `graph` so that it runs on any batch size: the shape of every `Reshape` (a
/// `Constant` node or an initializer) whose first dimension is 1, the batch the model was
/// exported with, gets 0 there, ONNX's "keep the input's dimension". Every `Reshape` of the
/// DGN models keeps the batch first (their inputs are `[batch, ...]`), which the parity
/// tests at batch sizes above 1 check against the golden vectors. Returns how many shapes
/// it changed.
pub fn batch_generic(graph: &mut tract_onnx::pb::GraphProto) -> usize {
    let shapes: std::collections::HashSet<String> = graph.node.iter().filter(|n| n.op_type == "Reshape").filter_map(|n| n.input.get(1).cloned()).collect();
    fn lead_one_to_zero(t: &mut tract_onnx::pb::TensorProto) -> bool {
        // INT64 (data_type 7), in int64_data or little-endian raw_data.
        if t.data_type != 7 {
            return false;
        }
        if let Some(first) = t.int64_data.first_mut() {
            if *first == 1 {
                *first = 0;
                return true;
            }
            return false;
        }
        if t.raw_data.len() >= 8 && t.raw_data[..8] == 1i64.to_le_bytes() {
            t.raw_data[..8].copy_from_slice(&0i64.to_le_bytes());
            return true;
        }
        false
    }
    let mut changed = 0;
    for n in graph.node.iter_mut().filter(|n| n.op_type == "Constant" && n.output.first().is_some_and(|o| shapes.contains(o))) {
        for a in n.attribute.iter_mut().filter(|a| a.name == "value") {
            if let Some(t) = a.t.as_mut() {
                changed += lead_one_to_zero(t) as usize;
            }
        }
    }
    for t in graph.initializer.iter_mut().filter(|t| shapes.contains(&t.name)) {
        changed += lead_one_to_zero(t) as usize;
    }
    changed
}

fn build_plan(path: &Path, bytes: &[u8], spec: &bundle::ModelSpec, batch: usize) -> Result<Plan, BundleError> {
    let path = path.to_path_buf();
    let err = |e: TractError| BundleError::Model { path: path.clone(), message: format!("{e:#}") };
    let onnx = tract_onnx::onnx();
    let mut model = if batch == 1 {
        onnx.model_for_read(&mut &bytes[..]).map_err(err)?
    } else {
        let mut proto = onnx.proto_model_for_read(&mut &bytes[..]).map_err(err)?;
        if let Some(graph) = proto.graph.as_mut() {
            batch_generic(graph);
        }
        onnx.model_for_proto_model(&proto).map_err(err)?
    };
    // The ONNX file's own declared inputs and outputs must be the manifest's, in order.
    let names = |outlets: &[OutletId], model: &InferenceModel| -> Vec<String> {
        outlets.iter().map(|o| model.node(o.node).name.clone()).collect()
    };
    let in_names = names(model.input_outlets().map_err(err)?, &model);
    let want_in: Vec<String> = spec.inputs.iter().map(|t| t.name.clone()).collect();
    if in_names != want_in {
        return Err(BundleError::Model { path, message: format!("inputs are {in_names:?}, the manifest says {want_in:?}") });
    }
    for (i, t) in spec.inputs.iter().enumerate() {
        let fact = model.input_fact(i).map_err(err)?.clone();
        if let Ok(Some(shape)) = fact.shape.as_concrete_finite() {
            let found: Vec<usize> = shape.to_vec();
            if found != t.shape {
                return Err(BundleError::Shape { path, tensor: t.name.clone(), expected: t.shape.clone(), found: format!("{found:?}") });
            }
        }
        model = model.with_input_fact(i, f32::fact(with_batch(&t.shape, batch)).into()).map_err(err)?;
    }
    let typed = model.into_optimized().map_err(err)?;
    let n_out = typed.output_outlets().map_err(err)?.len();
    if n_out != spec.outputs.len() {
        return Err(BundleError::Model { path, message: format!("{n_out} outputs, the manifest lists {}", spec.outputs.len()) });
    }
    for (i, t) in spec.outputs.iter().enumerate() {
        let fact = typed.output_fact(i).map_err(err)?;
        let found: Option<Vec<usize>> = fact.shape.as_concrete().map(|s| s.to_vec());
        let expected = with_batch(&t.shape, batch);
        if found.as_deref() != Some(expected.as_slice()) {
            return Err(BundleError::Shape { path, tensor: t.name.clone(), expected, found: format!("{:?}", fact.shape) });
        }
    }
    Plan::new(typed.into_runnable().map_err(err)?).map_err(err)
}

fn values(t: &TValue) -> Result<Vec<f32>, PolicyFault> {
    Ok(t.to_plain_array_view::<f32>().map_err(fault)?.iter().copied().collect())
}

fn fault(e: impl std::fmt::Display) -> PolicyFault {
    PolicyFault::Failed(format!("dgn runtime: {e}"))
}

impl DgnPolicy {
    /// Loads and validates the bundle in `dir`: manifest, then both models against it.
    pub fn load(dir: &Path) -> Result<DgnPolicy, BundleError> {
        let manifest = Manifest::load(dir)?;
        let (encoder, encoder_bytes) = load_model(dir, &manifest.models.encoder, "the encoder model")?;
        let (agent, agent_bytes) = load_model(dir, &manifest.models.agent, "the agent model")?;
        Ok(DgnPolicy {
            dir: dir.to_path_buf(),
            k: manifest.neighborhood.size,
            latent: manifest.latent(),
            lstm: manifest.recurrent_state.size,
            observation: manifest.observation_version(),
            selection: manifest.selection(),
            message_age: manifest.message_age(),
            manifest,
            encoder,
            agent,
            encoder_bytes,
            agent_bytes,
            execution: Execution::PerAgent,
            batch: None,
            states: Vec::new(),
            last_q: Vec::new(),
        })
    }

    /// [`DgnPolicy::load`], then [`DgnPolicy::check_task`] and [`DgnPolicy::check_size`]:
    /// what a controller should call.
    pub fn load_for_task(dir: &Path, cfg: &TaskConfig) -> Result<DgnPolicy, BundleError> {
        DgnPolicy::load_for_task_with(dir, cfg, false)
    }

    /// [`DgnPolicy::load_for_task`]; `allow_untrained_size` skips the swarm-size check (the
    /// operator's explicit `--allow-untrained-size`), never the task check.
    pub fn load_for_task_with(dir: &Path, cfg: &TaskConfig, allow_untrained_size: bool) -> Result<DgnPolicy, BundleError> {
        let p = DgnPolicy::load(dir)?;
        p.check_task(cfg)?;
        if !allow_untrained_size {
            p.check_size(cfg)?;
        }
        Ok(p)
    }

    /// How [`Policy::decide`] runs the models from now on (per agent unless told).
    pub fn set_execution(&mut self, execution: Execution) {
        self.execution = execution;
    }

    pub fn execution(&self) -> Execution {
        self.execution
    }

    /// Refuses a task with more or fewer agents (or targets) than the bundle was trained and
    /// validated on (the manifest's `swarm_sizes`).
    pub fn check_size(&self, cfg: &TaskConfig) -> Result<(), BundleError> {
        self.manifest.check_size(&self.dir, cfg)
    }

    /// The node-feature layout this bundle observes.
    pub fn observation(&self) -> ObservationVersion {
        self.observation
    }

    /// How this bundle takes an action from its Q-values ([`select`]).
    pub fn selection(&self) -> Selection {
        self.selection
    }

    /// Agent `i`'s rank under the bundle's selection among the agents of its neighborhood
    /// `members` (node indices; targets and inactive agents do not count).
    fn rank(&self, world: &World, members: &[usize], i: usize) -> usize {
        let n = world.agents.len();
        let others = members.iter().filter(|&&u| u < n && world.active[u]).map(|&u| (u, world.agents[u]));
        self.selection.rank(i, world.agents[i], others)
    }

    /// Refuses a task whose comm range, step or diagonal mode differ from the bundle's.
    pub fn check_task(&self, cfg: &TaskConfig) -> Result<(), BundleError> {
        self.manifest.check_task(cfg)
    }

    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }
    pub fn dir(&self) -> &Path {
        &self.dir
    }
    pub fn neighborhood_size(&self) -> usize {
        self.k
    }
    pub fn latent_size(&self) -> usize {
        self.latent
    }
    pub fn recurrent_size(&self) -> usize {
        self.lstm
    }

    /// Each agent's Q-values at the last decision (`None`: inactive or faulted).
    pub fn last_q_values(&self) -> &[Option<[f32; ACTION_COUNT]>] {
        &self.last_q
    }

    /// `encoder.onnx` on one neighborhood of raw node features (`raw.len() == mask.len() ==
    /// K`; member 0 is the node itself). Normalizes as the manifest says; masked slots are
    /// zeros. Every member's message is taken as fresh (age 0): [`DgnPolicy::encode_aged`].
    pub fn encode(&self, raw: &[NodeFeatures], mask: &[bool]) -> Result<Vec<f32>, PolicyFault> {
        self.encode_aged(raw, mask, &[])
    }

    /// [`DgnPolicy::encode`] with each slot's message age in decisions (`age.len() == K`, or
    /// empty for all fresh). A bundle without `message_age` reads no ages: any given must be 0.
    pub fn encode_aged(&self, raw: &[NodeFeatures], mask: &[bool], age: &[u32]) -> Result<Vec<f32>, PolicyFault> {
        let k = self.k;
        if raw.len() != k || mask.len() != k || !(age.is_empty() || age.len() == k) {
            return Err(fault(format!(
                "encoder needs {k} members, {k} mask slots and no ages or {k}, got {}, {} and {}",
                raw.len(),
                mask.len(),
                age.len()
            )));
        }
        if self.message_age == 0 && age.iter().any(|&a| a > 0) {
            return Err(fault("this bundle's encoder reads no message ages, but a member's message is old"));
        }
        let nf = &self.manifest.node_features;
        let mut x = vec![0f32; k * NODE_FEATURES];
        let mut m = vec![0f32; k];
        let mut a = vec![0f32; k];
        for s in 0..k {
            if mask[s] {
                m[s] = 1.0;
                a[s] = age.get(s).copied().unwrap_or(0) as f32;
                for j in 0..NODE_FEATURES {
                    x[s * NODE_FEATURES + j] = (raw[s][j] - nf.offset[j]) * nf.scale[j];
                }
            }
        }
        let mut inputs = tvec![
            Tensor::from_shape(&[1, k, NODE_FEATURES], &x).map_err(fault)?.into_tvalue(),
            Tensor::from_shape(&[1, k], &m).map_err(fault)?.into_tvalue(),
        ];
        if self.message_age > 0 {
            inputs.push(Tensor::from_shape(&[1, k], &a).map_err(fault)?.into_tvalue());
        }
        let out = self.encoder.run(inputs).map_err(fault)?;
        let v = values(&out[0])?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(PolicyFault::NonFinite);
        }
        Ok(v)
    }

    /// The largest message age the encoder reads (the manifest's `message_age.max`; 0: none,
    /// and an onboard agent keeps only the members it heard this decision).
    pub fn message_age(&self) -> u32 {
        self.message_age
    }

    /// `agent.onnx`: `latents` is `K * H` (member 0 the agent itself, masked slots ignored),
    /// `h`, `c` the agent's state. Returns `(q, h', c')`.
    #[allow(clippy::type_complexity)]
    pub fn agent_step(&self, latents: &[f32], mask: &[bool], h: &[f32], c: &[f32]) -> Result<(Vec<f32>, Vec<f32>, Vec<f32>), PolicyFault> {
        let (k, hd, l) = (self.k, self.latent, self.lstm);
        if latents.len() != k * hd || mask.len() != k || h.len() != l || c.len() != l {
            return Err(fault("agent inputs have the wrong sizes"));
        }
        let m: Vec<f32> = mask.iter().map(|&b| b as u8 as f32).collect();
        let inputs = tvec![
            Tensor::from_shape(&[1, k, hd], latents).map_err(fault)?.into_tvalue(),
            Tensor::from_shape(&[1, k], &m).map_err(fault)?.into_tvalue(),
            Tensor::from_shape(&[1, l], h).map_err(fault)?.into_tvalue(),
            Tensor::from_shape(&[1, l], c).map_err(fault)?.into_tvalue(),
        ];
        let out = self.agent.run(inputs).map_err(fault)?;
        let (q, h2, c2) = (values(&out[0])?, values(&out[1])?, values(&out[2])?);
        if q.iter().chain(&h2).chain(&c2).any(|x| !x.is_finite()) {
            return Err(PolicyFault::NonFinite);
        }
        Ok((q, h2, c2))
    }

    /// What node `v` broadcasts: its first-layer latent, from its own neighborhood only.
    pub fn node_latent(&self, world: &World, graph: &Graph, v: usize) -> Result<Vec<f32>, PolicyFault> {
        let members = bounded_neighborhood(world, graph, v, self.k);
        let mut raw = vec![[0f32; NODE_FEATURES]; self.k];
        let mut mask = vec![false; self.k];
        for (s, &u) in members.iter().enumerate() {
            raw[s] = node_features_versioned(world, graph, u, self.observation);
            mask[s] = true;
        }
        self.encode(&raw, &mask)
    }

    /// The plans for `nodes` encoder rows and `agents` agent rows, built on first use of
    /// those sizes (a swarm keeps its size over a run, so once).
    fn batch_plans(&mut self, nodes: usize, agents: usize) -> Result<&BatchPlans, PolicyFault> {
        if !self.batch.as_ref().is_some_and(|b| b.nodes == nodes && b.agents == agents) {
            let models = &self.manifest.models;
            let encoder = plan_model(&self.dir.join(&models.encoder.file), &self.encoder_bytes, &models.encoder, nodes.max(1)).map_err(fault)?;
            let agent = plan_model(&self.dir.join(&models.agent.file), &self.agent_bytes, &models.agent, agents.max(1)).map_err(fault)?;
            self.batch = Some(BatchPlans { nodes, agents, encoder, agent });
        }
        Ok(self.batch.as_ref().expect("just built"))
    }

    /// [`DgnPolicy::encode`] for a batch of neighborhoods in one run: `raw` is `B * K`
    /// members, `mask` `B * K` (row `b` is neighborhood `b`, its member 0 the node itself).
    /// Returns `B` latents of `H` each, or a fault for a row that came out non-finite.
    pub fn encode_batch(&mut self, raw: &[NodeFeatures], mask: &[bool]) -> Result<Vec<Result<Vec<f32>, PolicyFault>>, PolicyFault> {
        let k = self.k;
        if raw.len() != mask.len() || raw.len() % k != 0 || raw.is_empty() {
            return Err(fault(format!("encoder batch needs a multiple of {k} members, got {}", raw.len())));
        }
        let b = raw.len() / k;
        let agents = self.batch.as_ref().map_or(1, |p| p.agents);
        self.batch_plans(b, agents)?;
        self.run_encoder_batch(raw, mask)
    }

    fn run_encoder_batch(&self, raw: &[NodeFeatures], mask: &[bool]) -> Result<Vec<Result<Vec<f32>, PolicyFault>>, PolicyFault> {
        let (k, hd) = (self.k, self.latent);
        let plans = self.batch.as_ref().ok_or_else(|| fault("no batch plan"))?;
        let b = plans.nodes;
        let nf = &self.manifest.node_features;
        let mut x = vec![0f32; b * k * NODE_FEATURES];
        let mut m = vec![0f32; b * k];
        for (s, (f, &on)) in raw.iter().zip(mask).enumerate().take(b * k) {
            if on {
                m[s] = 1.0;
                for j in 0..NODE_FEATURES {
                    x[s * NODE_FEATURES + j] = (f[j] - nf.offset[j]) * nf.scale[j];
                }
            }
        }
        let mut inputs = tvec![
            Tensor::from_shape(&[b, k, NODE_FEATURES], &x).map_err(fault)?.into_tvalue(),
            Tensor::from_shape(&[b, k], &m).map_err(fault)?.into_tvalue(),
        ];
        if self.message_age > 0 {
            // The ground station reads every vehicle's own telemetry: every member is fresh.
            inputs.push(Tensor::from_shape(&[b, k], &vec![0f32; b * k]).map_err(fault)?.into_tvalue());
        }
        let out = plans.encoder.run(inputs).map_err(fault)?;
        let v = values(&out[0])?;
        if v.len() != b * hd {
            return Err(fault(format!("the encoder gave {} values for {b} rows of {hd}", v.len())));
        }
        Ok(v.chunks(hd).map(|row| if row.iter().all(|x| x.is_finite()) { Ok(row.to_vec()) } else { Err(PolicyFault::NonFinite) }).collect())
    }

    /// [`DgnPolicy::agent_step`] for a batch of agents in one run: `latents` is `B * K * H`,
    /// `mask` `B * K`, `h` and `c` `B * LSTM`. Returns each row's `(q, h', c')`, or a fault
    /// for a row that came out non-finite.
    #[allow(clippy::type_complexity)]
    pub fn agent_step_batch(&mut self, latents: &[f32], mask: &[bool], h: &[f32], c: &[f32]) -> Result<Vec<Result<(Vec<f32>, Vec<f32>, Vec<f32>), PolicyFault>>, PolicyFault> {
        let (k, hd, l) = (self.k, self.latent, self.lstm);
        if mask.is_empty() || mask.len() % k != 0 {
            return Err(fault("agent batch inputs have the wrong sizes"));
        }
        let b = mask.len() / k;
        if latents.len() != b * k * hd || h.len() != b * l || c.len() != b * l {
            return Err(fault("agent batch inputs have the wrong sizes"));
        }
        let nodes = self.batch.as_ref().map_or(1, |p| p.nodes);
        self.batch_plans(nodes, b)?;
        self.run_agent_batch(latents, mask, h, c)
    }

    #[allow(clippy::type_complexity)]
    fn run_agent_batch(&self, latents: &[f32], mask: &[bool], h: &[f32], c: &[f32]) -> Result<Vec<Result<(Vec<f32>, Vec<f32>, Vec<f32>), PolicyFault>>, PolicyFault> {
        let (k, hd, l) = (self.k, self.latent, self.lstm);
        let plans = self.batch.as_ref().ok_or_else(|| fault("no batch plan"))?;
        let b = plans.agents;
        let m: Vec<f32> = mask.iter().map(|&on| on as u8 as f32).collect();
        let inputs = tvec![
            Tensor::from_shape(&[b, k, hd], latents).map_err(fault)?.into_tvalue(),
            Tensor::from_shape(&[b, k], &m).map_err(fault)?.into_tvalue(),
            Tensor::from_shape(&[b, l], h).map_err(fault)?.into_tvalue(),
            Tensor::from_shape(&[b, l], c).map_err(fault)?.into_tvalue(),
        ];
        let out = plans.agent.run(inputs).map_err(fault)?;
        let (q, h2, c2) = (values(&out[0])?, values(&out[1])?, values(&out[2])?);
        if q.len() != b * ACTION_COUNT || h2.len() != b * l || c2.len() != b * l {
            return Err(fault("the agent model gave outputs of the wrong sizes"));
        }
        Ok((0..b)
            .map(|r| {
                let (q, h, c) = (&q[r * ACTION_COUNT..(r + 1) * ACTION_COUNT], &h2[r * l..(r + 1) * l], &c2[r * l..(r + 1) * l]);
                if q.iter().chain(h).chain(c).all(|x| x.is_finite()) {
                    Ok((q.to_vec(), h.to_vec(), c.to_vec()))
                } else {
                    Err(PolicyFault::NonFinite)
                }
            })
            .collect())
    }

    /// One decision for every agent with one encoder run and one agent run: the batched
    /// [`Execution`]. Rows of nodes that compute nothing (inactive agents) are zeros and
    /// their outputs ignored.
    fn decide_batched(&mut self, world: &World, graph: &Graph, out: &mut [Decision]) -> Result<(), PolicyFault> {
        let n = world.agents.len();
        let nodes = world.node_count();
        let (k, hd, l) = (self.k, self.latent, self.lstm);
        self.batch_plans(nodes, n)?;
        let computes = |v: usize| v >= n || world.active[v];
        let members: Vec<Vec<usize>> = (0..nodes).map(|v| if computes(v) { bounded_neighborhood(world, graph, v, k) } else { Vec::new() }).collect();
        // Round 1: every node's latent, one row each.
        let mut raw = vec![[0f32; NODE_FEATURES]; nodes * k];
        let mut mask = vec![false; nodes * k];
        for (v, ms) in members.iter().enumerate() {
            for (s, &u) in ms.iter().enumerate() {
                raw[v * k + s] = node_features_versioned(world, graph, u, self.observation);
                mask[v * k + s] = true;
            }
        }
        let latents = self.run_encoder_batch(&raw, &mask)?;
        // Round 2: every active agent from what its neighborhood sent, one row each.
        let mut lat = vec![0f32; n * k * hd];
        let mut amask = vec![false; n * k];
        let mut h = vec![0f32; n * l];
        let mut c = vec![0f32; n * l];
        let mut own_fault: Vec<Option<PolicyFault>> = vec![None; n];
        for i in (0..n).filter(|&i| world.active[i]) {
            for (s, &u) in members[i].iter().enumerate() {
                match &latents[u] {
                    _ if !computes(u) => {}
                    Ok(row) => {
                        lat[(i * k + s) * hd..(i * k + s + 1) * hd].copy_from_slice(row);
                        amask[i * k + s] = true;
                    }
                    Err(e) if s == 0 => own_fault[i] = Some(e.clone()),
                    Err(_) => {}
                }
            }
            h[i * l..(i + 1) * l].copy_from_slice(&self.states[i].h);
            c[i * l..(i + 1) * l].copy_from_slice(&self.states[i].c);
        }
        let rows = self.run_agent_batch(&lat, &amask, &h, &c)?;
        for (i, (slot, row)) in out.iter_mut().zip(rows).enumerate().take(n) {
            self.last_q[i] = None;
            if !world.active[i] {
                *slot = Ok(Action::HOLD);
                continue;
            }
            if let Some(e) = own_fault[i].take() {
                *slot = Err(e);
                continue;
            }
            let rank = self.rank(world, &members[i], i);
            *slot = row.map(|(q, h, c)| {
                self.states[i] = AgentState { h, c };
                self.take_q(i, &q, rank)
            });
        }
        Ok(())
    }

    /// The `rank`-th best action of Q-values `q` (0: the greedy one), the Q-values kept as
    /// agent `i`'s last.
    fn take_q(&mut self, i: usize, q: &[f32], rank: usize) -> Action {
        let best = select::ranked(q, rank);
        let mut arr = [0f32; ACTION_COUNT];
        arr.copy_from_slice(q);
        self.last_q[i] = Some(arr);
        Action::from_index(best).expect("ranked < 9")
    }

    fn ensure_states(&mut self, n: usize) {
        if self.states.len() != n {
            self.states = vec![AgentState { h: vec![0.0; self.lstm], c: vec![0.0; self.lstm] }; n];
            self.last_q = vec![None; n];
        }
    }

    /// Agent `i`'s decision from its neighbors' latents (`latents[u]` for node `u`; `None`
    /// where a node could not compute one) and its own state, which it then advances.
    fn decide_agent(&mut self, world: &World, graph: &Graph, i: usize, latents: &[Option<Result<Vec<f32>, PolicyFault>>]) -> Decision {
        let members = bounded_neighborhood(world, graph, i, self.k);
        let hd = self.latent;
        let mut lat = vec![0f32; self.k * hd];
        let mut mask = vec![false; self.k];
        for (s, &u) in members.iter().enumerate() {
            match &latents[u] {
                Some(Ok(l)) => {
                    lat[s * hd..(s + 1) * hd].copy_from_slice(l);
                    mask[s] = true;
                }
                // The agent's own latent failed: it cannot decide.
                Some(Err(e)) if s == 0 => return Err(e.clone()),
                // A neighbor that could not compute its latent is simply not heard.
                _ => {}
            }
        }
        let st = &self.states[i];
        let (q, h, c) = self.agent_step(&lat, &mask, &st.h, &st.c)?;
        self.states[i] = AgentState { h, c };
        let rank = self.rank(world, &members, i);
        Ok(self.take_q(i, &q, rank))
    }
}

impl Policy for DgnPolicy {
    fn name(&self) -> String {
        self.manifest.name.clone()
    }

    fn reset(&mut self, _seed: u64) {
        self.states.clear();
        self.last_q.clear();
    }

    fn decide(&mut self, cfg: &TaskConfig, world: &World, graph: &Graph, out: &mut [Decision]) {
        // The network observes T1 and T2 (observation columns 5-8): two targets only.
        if bridging::policy::two_targets(&*self, world, out).is_none() {
            return;
        }
        let n = world.agents.len();
        self.ensure_states(n);
        if let Err(e) = self.check_task(cfg) {
            out.fill(Err(PolicyFault::Failed(e.to_string())));
            return;
        }
        if self.execution == Execution::Batched {
            if let Err(e) = self.decide_batched(world, graph, out) {
                out.fill(Err(e));
            }
            return;
        }
        // Round 1: every node in the graph (active agents and both targets) computes and
        // "broadcasts" its latent. Inactive agents have no edges and compute nothing.
        let latents: Vec<Option<Result<Vec<f32>, PolicyFault>>> = (0..world.node_count())
            .map(|v| (v >= n || world.active[v]).then(|| self.node_latent(world, graph, v)))
            .collect();
        // Round 2: each active agent decides from what its neighborhood sent.
        for (i, slot) in out.iter_mut().enumerate().take(n) {
            self.last_q[i] = None;
            *slot = if world.active[i] { self.decide_agent(world, graph, i, &latents) } else { Ok(Action::HOLD) };
        }
    }
}

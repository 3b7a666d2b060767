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
//! ```no_run
//! use bridging::{Env, Policy, TaskConfig};
//! let cfg = TaskConfig::paper(3);
//! let mut policy = dgn_runtime::DgnPolicy::load_for_task("policies/dgn".as_ref(), &cfg)?;
//! # Ok::<(), dgn_runtime::BundleError>(())
//! ```

pub mod bundle;
mod guard;

pub use bundle::{BundleError, Manifest};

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
    k: usize,
    latent: usize,
    lstm: usize,
    observation: ObservationVersion,
    states: Vec<AgentState>,
    last_q: Vec<Option<[f32; ACTION_COUNT]>>,
}

impl std::fmt::Debug for DgnPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("DgnPolicy").field("dir", &self.dir).field("k", &self.k).finish_non_exhaustive()
    }
}

fn load_model(dir: &Path, spec: &bundle::ModelSpec, what: &'static str) -> Result<Plan, BundleError> {
    let path = dir.join(&spec.file);
    let bytes = bundle::read_bounded(&path, what, bundle::MAX_MODEL_BYTES)?;
    // tract may panic on a damaged file (see `guard`): that is a bad model, not a crash.
    guard::contain(|| build_plan(&path, &bytes, spec)).unwrap_or_else(|panic| {
        Err(BundleError::Model { path: path.clone(), message: format!("the model is damaged: tract failed reading it ({panic})") })
    })
}

fn build_plan(path: &Path, bytes: &[u8], spec: &bundle::ModelSpec) -> Result<Plan, BundleError> {
    let path = path.to_path_buf();
    let err = |e: TractError| BundleError::Model { path: path.clone(), message: format!("{e:#}") };
    let mut model = tract_onnx::onnx().model_for_read(&mut &bytes[..]).map_err(err)?;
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
        model = model.with_input_fact(i, f32::fact(&t.shape).into()).map_err(err)?;
    }
    let typed = model.into_optimized().map_err(err)?;
    let n_out = typed.output_outlets().map_err(err)?.len();
    if n_out != spec.outputs.len() {
        return Err(BundleError::Model { path, message: format!("{n_out} outputs, the manifest lists {}", spec.outputs.len()) });
    }
    for (i, t) in spec.outputs.iter().enumerate() {
        let fact = typed.output_fact(i).map_err(err)?;
        let found: Option<Vec<usize>> = fact.shape.as_concrete().map(|s| s.to_vec());
        if found.as_deref() != Some(t.shape.as_slice()) {
            return Err(BundleError::Shape { path, tensor: t.name.clone(), expected: t.shape.clone(), found: format!("{:?}", fact.shape) });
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
        let encoder = load_model(dir, &manifest.models.encoder, "the encoder model")?;
        let agent = load_model(dir, &manifest.models.agent, "the agent model")?;
        Ok(DgnPolicy {
            dir: dir.to_path_buf(),
            k: manifest.neighborhood.size,
            latent: manifest.latent(),
            lstm: manifest.recurrent_state.size,
            observation: manifest.observation_version(),
            manifest,
            encoder,
            agent,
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

    /// Refuses a task with more or fewer agents (or targets) than the bundle was trained and
    /// validated on (the manifest's `swarm_sizes`).
    pub fn check_size(&self, cfg: &TaskConfig) -> Result<(), BundleError> {
        self.manifest.check_size(&self.dir, cfg)
    }

    /// The node-feature layout this bundle observes.
    pub fn observation(&self) -> ObservationVersion {
        self.observation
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
    /// zeros.
    pub fn encode(&self, raw: &[NodeFeatures], mask: &[bool]) -> Result<Vec<f32>, PolicyFault> {
        let k = self.k;
        if raw.len() != k || mask.len() != k {
            return Err(fault(format!("encoder needs {k} members, got {}", raw.len())));
        }
        let nf = &self.manifest.node_features;
        let mut x = vec![0f32; k * NODE_FEATURES];
        let mut m = vec![0f32; k];
        for s in 0..k {
            if mask[s] {
                m[s] = 1.0;
                for j in 0..NODE_FEATURES {
                    x[s * NODE_FEATURES + j] = (raw[s][j] - nf.offset[j]) * nf.scale[j];
                }
            }
        }
        let inputs = tvec![
            Tensor::from_shape(&[1, k, NODE_FEATURES], &x).map_err(fault)?.into_tvalue(),
            Tensor::from_shape(&[1, k], &m).map_err(fault)?.into_tvalue(),
        ];
        let out = self.encoder.run(inputs).map_err(fault)?;
        let v = values(&out[0])?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(PolicyFault::NonFinite);
        }
        Ok(v)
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
        let mut best = 0;
        for a in 1..ACTION_COUNT {
            if q[a] > q[best] {
                best = a;
            }
        }
        let mut arr = [0f32; ACTION_COUNT];
        arr.copy_from_slice(&q);
        self.last_q[i] = Some(arr);
        Ok(Action::from_index(best).expect("argmax < 9"))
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
        let n = world.agents.len();
        self.ensure_states(n);
        if let Err(e) = self.check_task(cfg) {
            out.fill(Err(PolicyFault::Failed(e.to_string())));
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

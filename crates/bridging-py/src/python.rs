//! The PyO3 module `bridging_py._core`: [`BatchEnv`] with byte-buffer results that the
//! Python package (`python/bridging_py`) views as numpy arrays, so this crate needs no
//! numpy bindings and Python never re-implements a step.

use crate::batch::BatchEnv;
use bridging::TaskConfig;
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyBytes;

fn f32_bytes<'py>(py: Python<'py>, v: &[f32]) -> Bound<'py, PyBytes> {
    let mut b = Vec::with_capacity(v.len() * 4);
    for x in v {
        b.extend_from_slice(&x.to_le_bytes());
    }
    PyBytes::new(py, &b)
}

fn i32_bytes<'py>(py: Python<'py>, v: &[i32]) -> Bound<'py, PyBytes> {
    let mut b = Vec::with_capacity(v.len() * 4);
    for x in v {
        b.extend_from_slice(&x.to_le_bytes());
    }
    PyBytes::new(py, &b)
}

/// A batch of bridging environments (the Rust task model), stepped in one call.
#[pyclass(name = "BatchEnv", unsendable)]
struct PyBatchEnv {
    inner: BatchEnv,
}

#[pymethods]
impl PyBatchEnv {
    /// `config_json`: a `bridging::TaskConfig` as JSON; default the paper's setup with
    /// `n_agents` agents. `neighborhood_size`: default `n_agents + 2` (every node).
    /// `observation`: the node-feature layout, `"v1"` (node id), `"v2"` (size-free) or `"v3"`
    /// (size-free, with the agents' tie-break). `threads`: how many threads step, observe and
    /// label the batch (default: every core, `std::thread::available_parallelism`).
    #[new]
    #[pyo3(signature = (n_envs, n_agents=3, neighborhood_size=None, config_json=None, observation="v1", threads=None))]
    fn new(
        n_envs: usize,
        n_agents: usize,
        neighborhood_size: Option<usize>,
        config_json: Option<&str>,
        observation: &str,
        threads: Option<usize>,
    ) -> PyResult<Self> {
        let version = bridging::observation::ObservationVersion::parse(observation)
            .ok_or_else(|| PyValueError::new_err(format!("observation {observation:?}: expected one of {:?}", bridging::observation::ObservationVersion::NAMES)))?;
        let cfg = match config_json {
            Some(s) => serde_json::from_str::<TaskConfig>(s).map_err(|e| PyValueError::new_err(format!("config_json: {e}")))?,
            None => TaskConfig::paper(n_agents),
        };
        let k = neighborhood_size.unwrap_or(cfg.n_agents() + 2);
        let threads = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
        let inner = BatchEnv::new(cfg, n_envs, k)
            .map_err(|e| PyValueError::new_err(e.to_string()))?
            .with_observation(version)
            .with_threads(threads);
        Ok(PyBatchEnv { inner })
    }

    #[getter]
    fn n_envs(&self) -> usize {
        self.inner.n_envs()
    }
    #[getter]
    fn n_agents(&self) -> usize {
        self.inner.n_agents()
    }
    #[getter]
    fn n_nodes(&self) -> usize {
        self.inner.n_nodes()
    }
    #[getter]
    fn neighborhood_size(&self) -> usize {
        self.inner.neighborhood_size()
    }
    #[getter]
    fn threads(&self) -> usize {
        self.inner.threads()
    }
    #[getter]
    fn observation(&self) -> &'static str {
        self.inner.observation().name()
    }
    #[getter]
    fn episode_steps(&self) -> usize {
        self.inner.config().episode_steps
    }
    #[getter]
    fn comm_range(&self) -> f64 {
        self.inner.config().comm_range
    }
    #[getter]
    fn step_size(&self) -> f64 {
        self.inner.config().step
    }
    /// The task configuration as JSON (the `bridging::TaskConfig` serde form).
    fn config_json(&self) -> PyResult<String> {
        serde_json::to_string(self.inner.config()).map_err(|e| PyValueError::new_err(e.to_string()))
    }

    fn reset(&mut self, seeds: Vec<u64>) -> PyResult<()> {
        if seeds.len() != self.inner.n_envs() {
            return Err(PyValueError::new_err(format!("{} seeds for {} envs", seeds.len(), self.inner.n_envs())));
        }
        self.inner.reset(&seeds);
        Ok(())
    }

    /// `actions`: bytes of `[E, N]` u8 action indices. Returns bytes of
    /// (reward f32 `[E]`, linked u8 `[E]`, done u8 `[E]`, base f32 `[E]`, centroid_penalty f32 `[E]`).
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        actions: &[u8],
    ) -> PyResult<(Bound<'py, PyBytes>, Bound<'py, PyBytes>, Bound<'py, PyBytes>, Bound<'py, PyBytes>, Bound<'py, PyBytes>)> {
        let r = self.inner.step(actions).map_err(PyValueError::new_err)?;
        Ok((
            f32_bytes(py, &r.reward),
            PyBytes::new(py, &r.linked),
            PyBytes::new(py, &r.done),
            f32_bytes(py, &r.base),
            f32_bytes(py, &r.centroid_penalty),
        ))
    }

    /// Bytes of (features f32 `[E,V,9]`, neighbors i32 `[E,V,K]`, mask u8 `[E,V,K]`,
    /// adjacency u8 `[E,V,V]`, active u8 `[E,N]`).
    #[allow(clippy::type_complexity)]
    fn observe<'py>(
        &self,
        py: Python<'py>,
    ) -> (Bound<'py, PyBytes>, Bound<'py, PyBytes>, Bound<'py, PyBytes>, Bound<'py, PyBytes>, Bound<'py, PyBytes>) {
        let b = &self.inner;
        let (e, v, k, n) = (b.n_envs(), b.n_nodes(), b.neighborhood_size(), b.n_agents());
        let mut f = vec![0f32; e * v * bridging::NODE_FEATURES];
        let mut nb = vec![0i32; e * v * k];
        let mut m = vec![0u8; e * v * k];
        let mut adj = vec![0u8; e * v * v];
        let mut act = vec![0u8; e * n];
        b.observe(&mut f, &mut nb, &mut m, &mut adj, &mut act);
        (f32_bytes(py, &f), i32_bytes(py, &nb), PyBytes::new(py, &m), PyBytes::new(py, &adj), PyBytes::new(py, &act))
    }

    /// The relay heuristic's actions, bytes of `[E, N]` u8.
    fn heuristic_actions<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.heuristic_actions())
    }

    /// Marks agent `agent` of env `env` lost (`False`) or present.
    fn set_active(&mut self, env: usize, agent: usize, active: bool) -> PyResult<()> {
        if env >= self.inner.n_envs() || agent >= self.inner.n_agents() {
            return Err(PyValueError::new_err("env or agent index out of range"));
        }
        self.inner.env_mut(env).set_active(agent, active);
        Ok(())
    }

    /// Moves agent `agent` of env `env` to `(x, y)` (clamped to the map) without a decision.
    fn set_agent_position(&mut self, env: usize, agent: usize, x: f64, y: f64) -> PyResult<()> {
        if env >= self.inner.n_envs() || agent >= self.inner.n_agents() || !x.is_finite() || !y.is_finite() {
            return Err(PyValueError::new_err("env or agent index out of range, or a non-finite position"));
        }
        self.inner.set_agent_position(env, agent, x, y);
        Ok(())
    }

    /// Positions `[(x, y)] * N` of the agents and `[(x, y)] * 2` of the targets in env `env`.
    #[allow(clippy::type_complexity)]
    fn positions(&self, env: usize) -> PyResult<(Vec<(f64, f64)>, Vec<(f64, f64)>, usize)> {
        if env >= self.inner.n_envs() {
            return Err(PyValueError::new_err("env index out of range"));
        }
        let w = self.inner.env(env).world();
        Ok((w.agents.iter().map(|p| (p.x, p.y)).collect(), w.targets.iter().map(|p| (p.x, p.y)).collect(), w.t))
    }
}

/// `derive_seed(seed, index, purpose)`: the scenario seeds of the evaluation protocol.
#[pyfunction]
fn derive_seed(seed: u64, index: u64, purpose: u64) -> u64 {
    bridging::rng::derive_seed(seed, index, purpose)
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyBatchEnv>()?;
    m.add_function(wrap_pyfunction!(derive_seed, m)?)?;
    m.add("NODE_FEATURES", bridging::NODE_FEATURES)?;
    m.add("FEATURE_NAMES", bridging::observation::FEATURE_NAMES.to_vec())?;
    m.add("FEATURE_NAMES_V2", bridging::observation::FEATURE_NAMES_V2.to_vec())?;
    m.add("FEATURE_NAMES_V3", bridging::observation::FEATURE_NAMES_V3.to_vec())?;
    m.add("DEGREE_CAP", bridging::observation::DEGREE_CAP)?;
    Ok(())
}

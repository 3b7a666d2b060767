//! Many episodes of the bridging task stepped together, with observations written into flat
//! row-major buffers (the layout of the numpy arrays the Python side builds on them).
//!
//! For `E` environments, `N` agents, `V = N + 2` nodes and neighborhood size `K`:
//!
//! | buffer | shape | meaning |
//! |---|---|---|
//! | features | `[E, V, 9]` f32 | `bridging::observation::node_features_versioned`, raw, in the batch's layout (v1, v2 or v3) |
//! | neighbors | `[E, V, K]` i32 | node `v`'s `Neighborhood` (self first, then ascending), padded with `v` |
//! | mask | `[E, V, K]` u8 | 1 for a real member, 0 for padding |
//! | adjacency | `[E, V, V]` u8 | 1 where an edge exists (no self loops) |
//! | active | `[E, N]` u8 | agents still in the graph |
//!
//! A neighborhood larger than `K` keeps the node itself and its `K - 1` nearest neighbors
//! (ties by node index), the same rule as the Rust policy runtime.
//!
//! With [`BatchEnv::with_threads`], stepping, observing and labelling split the environments
//! into contiguous chunks, one per thread. The environments are independent, so the results
//! are the same for any number of threads (a test checks it).

use bridging::heuristic::RelayHeuristic;
use bridging::observation::{node_features_versioned, ObservationVersion, NODE_FEATURES};
use bridging::{Action, ConfigError, Decision, Env, Graph, Point, Policy, TaskConfig, World};

/// Node `v`'s neighborhood truncated to at most `k` members: the task model's rule
/// ([`bridging::observation::Neighborhood::bounded`]), shared with the other side of training.
pub fn bounded_neighborhood(world: &World, graph: &Graph, v: usize, k: usize) -> Vec<usize> {
    bridging::observation::Neighborhood::bounded(world, graph, v, k).members
}

/// Rewards of one batched step.
#[derive(Debug, Clone, Default)]
pub struct StepBatch {
    /// `reward.total` per environment.
    pub reward: Vec<f32>,
    /// `reward.linked` per environment.
    pub linked: Vec<u8>,
    /// `done` per environment.
    pub done: Vec<u8>,
    /// `reward.base` and `reward.centroid_penalty`, for diagnostics.
    pub base: Vec<f32>,
    pub centroid_penalty: Vec<f32>,
}

/// A batch of environments sharing one configuration.
pub struct BatchEnv {
    cfg: TaskConfig,
    envs: Vec<Env>,
    k: usize,
    observation: ObservationVersion,
    threads: usize,
}

/// Below this many nodes per thread a batch is not split further: spawning a thread costs
/// more than stepping a few small environments (`training/bench_env.py`: 16 envs of 12 agents,
/// 224 nodes, ran at half speed on two threads; of 30 agents, 512 nodes, 1.2 times faster).
const MIN_NODES_PER_THREAD: usize = 256;

/// Runs the jobs at once, the first on the calling thread (one job: no thread is spawned).
fn in_parallel<'a>(jobs: Vec<Box<dyn FnOnce() + Send + 'a>>) {
    let mut jobs = jobs.into_iter();
    let Some(first) = jobs.next() else { return };
    if jobs.len() == 0 {
        return first();
    }
    std::thread::scope(|s| {
        for job in jobs {
            s.spawn(job);
        }
        first();
    });
}

impl BatchEnv {
    /// `n_envs` environments of `cfg`, seeded `0..n_envs` until [`BatchEnv::reset`];
    /// neighborhoods padded (or truncated) to `k` members (`k >= 1`).
    pub fn new(cfg: TaskConfig, n_envs: usize, k: usize) -> Result<BatchEnv, ConfigError> {
        if k == 0 {
            return Err(ConfigError::Invalid { field: "neighborhood_size", message: "must be at least 1".into() });
        }
        let envs = (0..n_envs as u64).map(|s| Env::new(cfg.clone(), s)).collect::<Result<Vec<_>, _>>()?;
        Ok(BatchEnv { cfg, envs, k, observation: ObservationVersion::V1, threads: 1 })
    }

    /// Splits every step, observation and labelling over up to `threads` threads (default 1;
    /// 0 counts as 1). Small batches use fewer ([`MIN_NODES_PER_THREAD`]).
    pub fn with_threads(mut self, threads: usize) -> BatchEnv {
        self.threads = threads.max(1);
        self
    }

    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Environments per chunk: one chunk per thread that has enough work.
    fn chunk(&self) -> usize {
        let e = self.envs.len().max(1);
        let by_work = (e * self.n_nodes() / MIN_NODES_PER_THREAD).max(1);
        e.div_ceil(self.threads.min(by_work).min(e))
    }

    /// The node-feature layout [`BatchEnv::observe`] writes (default v1).
    pub fn with_observation(mut self, version: ObservationVersion) -> BatchEnv {
        self.observation = version;
        self
    }

    pub fn observation(&self) -> ObservationVersion {
        self.observation
    }

    /// Moves agent `agent` of env `env` to `(x, y)` (clamped to the map), rebuilding its graph.
    pub fn set_agent_position(&mut self, env: usize, agent: usize, x: f64, y: f64) {
        self.envs[env].set_agent_position(agent, Point::new(x, y));
    }

    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }
    pub fn n_envs(&self) -> usize {
        self.envs.len()
    }
    pub fn n_agents(&self) -> usize {
        self.cfg.n_agents()
    }
    pub fn n_nodes(&self) -> usize {
        self.cfg.n_agents() + 2
    }
    pub fn neighborhood_size(&self) -> usize {
        self.k
    }
    pub fn env(&self, i: usize) -> &Env {
        &self.envs[i]
    }
    pub fn env_mut(&mut self, i: usize) -> &mut Env {
        &mut self.envs[i]
    }

    /// Starts a new episode in every environment, `seeds[i]` for environment `i`.
    pub fn reset(&mut self, seeds: &[u64]) {
        assert_eq!(seeds.len(), self.envs.len(), "one seed per environment");
        for (env, &s) in self.envs.iter_mut().zip(seeds) {
            env.reset(s);
        }
    }

    /// Applies `actions` (`[E, N]` action indices, row-major). An index outside 0..9 is
    /// refused with the offending position.
    pub fn step(&mut self, actions: &[u8]) -> Result<StepBatch, String> {
        let (e, n) = (self.envs.len(), self.n_agents());
        if actions.len() != e * n {
            return Err(format!("expected {} actions ({e} envs x {n} agents), got {}", e * n, actions.len()));
        }
        let acts = actions
            .iter()
            .enumerate()
            .map(|(p, &idx)| {
                Action::from_index(idx as usize)
                    .ok_or_else(|| format!("action {idx} of env {}, agent {} is not in 0..=8", p / n, p % n))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let chunk = self.chunk();
        let mut outcomes = vec![(0.0f32, 0u8, 0u8, 0.0f32, 0.0f32); e];
        let jobs = self
            .envs
            .chunks_mut(chunk)
            .zip(acts.chunks(chunk * n))
            .zip(outcomes.chunks_mut(chunk))
            .map(|((envs, acts), outs)| {
                Box::new(move || {
                    for ((env, a), out) in envs.iter_mut().zip(acts.chunks(n)).zip(outs) {
                        let o = env.step(a);
                        let r = &o.reward;
                        *out = (r.total as f32, r.linked as u8, o.done as u8, r.base as f32, r.centroid_penalty as f32);
                    }
                }) as Box<dyn FnOnce() + Send>
            })
            .collect();
        in_parallel(jobs);
        let mut out = StepBatch::default();
        for (total, linked, done, base, penalty) in outcomes {
            out.reward.push(total);
            out.linked.push(linked);
            out.done.push(done);
            out.base.push(base);
            out.centroid_penalty.push(penalty);
        }
        Ok(out)
    }

    /// Writes the observation buffers described in the module docs. Each slice must have
    /// exactly the length of its shape.
    pub fn observe(&self, features: &mut [f32], neighbors: &mut [i32], mask: &mut [u8], adjacency: &mut [u8], active: &mut [u8]) {
        let (v_n, k, n) = (self.n_nodes(), self.k, self.n_agents());
        assert_eq!(features.len(), self.envs.len() * v_n * NODE_FEATURES);
        assert_eq!(neighbors.len(), self.envs.len() * v_n * k);
        assert_eq!(mask.len(), neighbors.len());
        assert_eq!(adjacency.len(), self.envs.len() * v_n * v_n);
        assert_eq!(active.len(), self.envs.len() * n);
        let c = self.chunk();
        let jobs = self
            .envs
            .chunks(c)
            .zip(features.chunks_mut(c * v_n * NODE_FEATURES))
            .zip(neighbors.chunks_mut(c * v_n * k).zip(mask.chunks_mut(c * v_n * k)))
            .zip(adjacency.chunks_mut(c * v_n * v_n).zip(active.chunks_mut(c * n)))
            .map(|(((envs, f), (nb, m)), (adj, act))| {
                Box::new(move || {
                    for (i, env) in envs.iter().enumerate() {
                        self.observe_one(
                            env,
                            &mut f[i * v_n * NODE_FEATURES..(i + 1) * v_n * NODE_FEATURES],
                            &mut nb[i * v_n * k..(i + 1) * v_n * k],
                            &mut m[i * v_n * k..(i + 1) * v_n * k],
                            &mut adj[i * v_n * v_n..(i + 1) * v_n * v_n],
                            &mut act[i * n..(i + 1) * n],
                        );
                    }
                }) as Box<dyn FnOnce() + Send>
            })
            .collect();
        in_parallel(jobs);
    }

    /// One environment's rows of the buffers of [`BatchEnv::observe`].
    fn observe_one(&self, env: &Env, features: &mut [f32], neighbors: &mut [i32], mask: &mut [u8], adjacency: &mut [u8], active: &mut [u8]) {
        let (v_n, k) = (self.n_nodes(), self.k);
        let (world, graph) = (env.world(), env.graph());
        for v in 0..v_n {
            let f = node_features_versioned(world, graph, v, self.observation);
            features[v * NODE_FEATURES..(v + 1) * NODE_FEATURES].copy_from_slice(&f);
            let members = bounded_neighborhood(world, graph, v, k);
            for s in 0..k {
                let (idx, m) = match members.get(s) {
                    Some(&u) => (u as i32, 1),
                    None => (v as i32, 0),
                };
                neighbors[v * k + s] = idx;
                mask[v * k + s] = m;
            }
            let row = &mut adjacency[v * v_n..(v + 1) * v_n];
            row.fill(0);
            for &u in graph.neighbors(v) {
                row[u as usize] = 1;
            }
        }
        for (j, a) in active.iter_mut().enumerate() {
            *a = world.active[j] as u8;
        }
    }

    /// The relay heuristic's action for every agent (`[E, N]`), e.g. for demonstrations.
    pub fn heuristic_actions(&self) -> Vec<u8> {
        let n = self.n_agents();
        let c = self.chunk();
        let mut out = vec![Action::HOLD.index() as u8; self.envs.len() * n];
        let jobs = self
            .envs
            .chunks(c)
            .zip(out.chunks_mut(c * n))
            .map(|(envs, out)| {
                Box::new(move || {
                    let mut d: Vec<Decision> = vec![Ok(Action::HOLD); n];
                    let mut h = RelayHeuristic;
                    for (env, row) in envs.iter().zip(out.chunks_mut(n)) {
                        h.decide(env.config(), env.world(), env.graph(), &mut d);
                        for (o, x) in row.iter_mut().zip(&d) {
                            *o = x.as_ref().map(|a| a.index()).unwrap_or(Action::HOLD.index()) as u8;
                        }
                    }
                }) as Box<dyn FnOnce() + Send>
            })
            .collect();
        in_parallel(jobs);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    type Buffers = (Vec<f32>, Vec<i32>, Vec<u8>, Vec<u8>, Vec<u8>);

    fn buffers(b: &BatchEnv) -> Buffers {
        let (e, v, k) = (b.n_envs(), b.n_nodes(), b.neighborhood_size());
        (vec![0.0; e * v * 9], vec![0; e * v * k], vec![0; e * v * k], vec![0; e * v * v], vec![0; e * b.n_agents()])
    }

    #[test]
    fn batched_steps_match_single_envs_step_for_step() {
        let cfg = TaskConfig::paper(3);
        let mut b = BatchEnv::new(cfg.clone(), 4, 5).unwrap();
        let seeds = [11u64, 12, 13, 14];
        b.reset(&seeds);
        let mut singles: Vec<Env> = seeds.iter().map(|&s| Env::new(cfg.clone(), s).unwrap()).collect();
        for t in 0..100u32 {
            let acts: Vec<u8> = (0..12).map(|j| ((t as usize * 7 + j * 5) % 9) as u8).collect();
            let r = b.step(&acts).unwrap();
            for (i, env) in singles.iter_mut().enumerate() {
                let a: Vec<Action> = acts[i * 3..i * 3 + 3].iter().map(|&x| Action::from_index(x as usize).unwrap()).collect();
                let o = env.step(&a);
                assert_eq!(r.reward[i], o.reward.total as f32);
                assert_eq!(r.linked[i] == 1, o.reward.linked);
                assert_eq!(b.env(i).world(), env.world());
            }
        }
        assert!(b.step(&[9; 12]).is_err());
    }

    #[test]
    fn any_number_of_threads_gives_the_same_steps_observations_and_labels() {
        let run = |threads: usize| {
            let cfg = TaskConfig::paper(12);
            let mut b = BatchEnv::new(cfg, 48, 8).unwrap().with_observation(ObservationVersion::V3).with_threads(threads);
            b.reset(&(5..53).collect::<Vec<u64>>());
            let mut trace = Vec::new();
            for t in 0..20usize {
                let acts: Vec<u8> = (0..48 * 12).map(|j| ((t * 5 + j * 7) % 9) as u8).collect();
                let r = b.step(&acts).unwrap();
                let (mut f, mut nb, mut m, mut adj, mut act) = buffers(&b);
                b.observe(&mut f, &mut nb, &mut m, &mut adj, &mut act);
                trace.push((r.reward, r.linked, (f, nb, m, adj, act), b.heuristic_actions()));
            }
            (b.chunk(), trace)
        };
        let (one, serial) = run(1);
        assert_eq!(one, 48, "one thread: one chunk of every env");
        for threads in [2, 3, 8] {
            let (chunk, parallel) = run(threads);
            assert!(chunk < 48, "{threads} threads split the 48 envs (672 nodes) into chunks of {chunk}");
            assert!(parallel == serial, "{threads} threads");
        }
        let err = BatchEnv::new(TaskConfig::paper(3), 2, 5).unwrap().with_threads(2).step(&[0, 1, 2, 3, 9, 4]).unwrap_err();
        assert_eq!(err, "action 9 of env 1, agent 1 is not in 0..=8");
    }

    #[test]
    fn neighborhoods_list_self_first_then_neighbors_and_mask_padding() {
        let mut b = BatchEnv::new(TaskConfig::paper(3), 1, 5).unwrap();
        b.reset(&[3]);
        let (mut f, mut nb, mut m, mut adj, mut act) = buffers(&b);
        b.observe(&mut f, &mut nb, &mut m, &mut adj, &mut act);
        // The agents start 0.1 apart: agent 1 (the middle one) sees 0 and 2.
        assert_eq!(&nb[5..8], &[1, 0, 2]);
        assert_eq!(&m[5..10], &[1, 1, 1, 0, 0]);
        assert_eq!(&nb[8..10], &[1, 1]);
        assert_eq!(adj[5], 1);
        assert_eq!(adj[5 + 1], 0);
        assert_eq!(f[9 + 1], 2.0, "agent 1 has id 2");
        assert_eq!(act, vec![1, 1, 1]);
    }

    #[test]
    fn oversized_neighborhood_keeps_the_nearest() {
        let mut b = BatchEnv::new(TaskConfig::paper(3), 1, 2).unwrap();
        b.reset(&[3]);
        let (mut f, mut nb, mut m, mut adj, mut act) = buffers(&b);
        b.observe(&mut f, &mut nb, &mut m, &mut adj, &mut act);
        // Agent 0 (y = 0.42) sees agent 1 (0.1 away) and agent 2 (0.2 away): it keeps 1.
        assert_eq!(&nb[0..2], &[0, 1]);
        assert_eq!(&m[0..2], &[1, 1]);
    }

    #[test]
    fn v2_writes_the_degree_and_moved_agents_rebuild_the_graph() {
        let mut b = BatchEnv::new(TaskConfig::paper(3), 1, 5).unwrap().with_observation(ObservationVersion::V2);
        b.reset(&[3]);
        let (mut f, mut nb, mut m, mut adj, mut act) = buffers(&b);
        b.observe(&mut f, &mut nb, &mut m, &mut adj, &mut act);
        let degree = |b: &BatchEnv, v: usize| b.env(0).graph().neighbors(v).len() as f32;
        for v in 0..5 {
            assert_eq!(f[v * 9 + 1], degree(&b, v), "node {v}");
        }
        let before = degree(&b, 1);
        b.set_agent_position(0, 0, 0.9, 0.05);
        assert_eq!(b.env(0).world().agents[0], Point::new(0.9, 0.05));
        b.observe(&mut f, &mut nb, &mut m, &mut adj, &mut act);
        assert_eq!(f[9 + 1], before - 1.0, "agent 1 lost agent 0");
        assert_eq!(f[1], degree(&b, 0));
    }
}

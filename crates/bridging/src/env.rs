//! The environment: one episode of the bridging task, stepped one decision at a time.
//!
//! A step applies every agent's action (the next position is the waypoint one step away,
//! clamped to the map), moves the targets by `U_T`, rebuilds the graph and scores the new
//! state. Coverage and reward are both measured on the state *after* the step, so an
//! episode of `episode_steps` decisions has exactly that many scored steps; the initial
//! state is observed but not scored.
//!
//! Two targets (the paper's task, [`Env`] and [`World`]) or K targets ([`EnvK`] and
//! [`WorldK`], the same struct with its targets in a `Vec`): one state layout, one graph
//! numbering (agents `0..n`, then the targets in order), and the same step. The two-target
//! types stay the interface of the controller, the SITL and the Python bindings; `EnvK` with
//! K = 2 replays `Env` exactly (a test says so).

use crate::action::Action;
use crate::config::{ConfigError, TaskConfig};
use crate::geometry::Point;
use crate::graph::Graph;
use crate::reward::{reward, Reward};
use crate::targets::{TargetMotion, TargetMotionK};

/// The full state `s`: what a centralized observer sees. Policies receive it with the graph
/// and take from it only what their information model allows (the decentralized ones, a
/// node's [`crate::Neighborhood`]).
///
/// `T` holds the targets' positions: `[Point; 2]` (T1, T2; the default, the paper's task) or
/// `Vec<Point>` ([`WorldK`], K targets).
#[derive(Debug, Clone, PartialEq)]
pub struct World<T = [Point; 2]> {
    pub agents: Vec<Point>,
    /// Each agent's previous action (hold before the first decision).
    pub last_actions: Vec<Action>,
    /// `false` for an agent that is not part of the graph (a vehicle the controller lost).
    pub active: Vec<bool>,
    /// T1, T2 (, T3, ...).
    pub targets: T,
    /// Decisions taken so far.
    pub t: usize,
}

/// A world of K targets.
pub type WorldK = World<Vec<Point>>;

impl World {
    /// The state at `t = 0`: agents at their starts, holding.
    pub fn initial(cfg: &TaskConfig, targets: [Point; 2]) -> World {
        let n = cfg.n_agents();
        World {
            agents: cfg.agent_starts.clone(),
            last_actions: vec![Action::HOLD; n],
            active: vec![true; n],
            targets,
            t: 0,
        }
    }

    /// The same state as a [`WorldK`].
    pub fn to_k(&self) -> WorldK {
        World {
            agents: self.agents.clone(),
            last_actions: self.last_actions.clone(),
            active: self.active.clone(),
            targets: self.targets.to_vec(),
            t: self.t,
        }
    }
}

impl WorldK {
    /// The state at `t = 0` with K targets: agents at their starts, holding.
    pub fn initial_k(cfg: &TaskConfig, targets: Vec<Point>) -> WorldK {
        let n = cfg.n_agents();
        World { agents: cfg.agent_starts.clone(), last_actions: vec![Action::HOLD; n], active: vec![true; n], targets, t: 0 }
    }

    /// The same state as a two-target [`World`], if it has exactly two targets.
    pub fn to_pair(&self) -> Option<World> {
        let targets: [Point; 2] = self.targets.as_slice().try_into().ok()?;
        Some(World {
            agents: self.agents.clone(),
            last_actions: self.last_actions.clone(),
            active: self.active.clone(),
            targets,
            t: self.t,
        })
    }
}

impl<T: AsRef<[Point]>> World<T> {
    /// The targets' positions, T1 first.
    pub fn target_positions(&self) -> &[Point] {
        self.targets.as_ref()
    }

    /// K, the number of targets.
    pub fn target_count(&self) -> usize {
        self.targets.as_ref().len()
    }

    /// Agents then the targets.
    pub fn node_count(&self) -> usize {
        self.agents.len() + self.target_count()
    }

    /// Node `v`'s position (agents `0..n`, then the targets), without building the list.
    pub fn node_position(&self, v: usize) -> Point {
        let n = self.agents.len();
        if v < n {
            self.agents[v]
        } else {
            self.targets.as_ref()[v - n]
        }
    }

    pub fn node_positions(&self) -> Vec<Point> {
        let mut p = Vec::with_capacity(self.node_count());
        p.extend_from_slice(&self.agents);
        p.extend_from_slice(self.targets.as_ref());
        p
    }

    pub fn graph(&self, range: f64) -> Graph {
        let mut active = self.active.clone();
        active.resize(self.node_count(), true);
        Graph::build(&self.node_positions(), &active, range)
    }

    /// Index of target `k` (0 for T1) in the graph.
    pub fn target_node(&self, k: usize) -> usize {
        self.agents.len() + k
    }

    /// Moves every active agent by its action and records it (inactive agents stay put).
    fn apply_actions(&mut self, cfg: &TaskConfig, actions: &[Action]) {
        assert_eq!(actions.len(), self.agents.len(), "one action per agent");
        for (i, &a) in actions.iter().enumerate() {
            if !self.active[i] {
                continue;
            }
            self.agents[i] = apply_action(cfg, self.agents[i], a);
            self.last_actions[i] = a;
        }
    }
}

/// The result of one decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    pub reward: Reward,
    /// The episode has reached `episode_steps`.
    pub done: bool,
}

/// One episode of the task.
pub struct Env {
    cfg: TaskConfig,
    motion: Box<dyn TargetMotion>,
    world: World,
    graph: Graph,
}

impl Env {
    /// A new episode of `cfg` whose targets move by `cfg.target_motion` seeded with `seed`.
    pub fn new(cfg: TaskConfig, seed: u64) -> Result<Env, ConfigError> {
        cfg.validate()?;
        let motion = cfg.target_motion.build(&cfg, seed);
        Ok(Env::start(cfg, motion))
    }

    /// A new episode with a custom target motion model.
    pub fn with_motion(cfg: TaskConfig, motion: Box<dyn TargetMotion>) -> Result<Env, ConfigError> {
        cfg.validate()?;
        Ok(Env::start(cfg, motion))
    }

    fn start(cfg: TaskConfig, mut motion: Box<dyn TargetMotion>) -> Env {
        let world = World::initial(&cfg, motion.initial());
        let graph = world.graph(cfg.comm_range);
        Env { cfg, motion, world, graph }
    }

    /// Starts over with a new seed (same config).
    pub fn reset(&mut self, seed: u64) {
        let motion = self.cfg.target_motion.build(&self.cfg, seed);
        *self = Env::start(self.cfg.clone(), motion);
    }

    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    pub fn is_done(&self) -> bool {
        self.world.t >= self.cfg.episode_steps
    }

    /// Marks an agent as present or lost (lost agents leave the graph and do not move).
    pub fn set_active(&mut self, agent: usize, active: bool) {
        self.world.active[agent] = active;
        self.graph = self.world.graph(self.cfg.comm_range);
    }

    /// Puts an agent at `p` (clamped to the map) without a decision, e.g. a waypoint that
    /// was not quite reached (training's domain randomization); the graph follows.
    pub fn set_agent_position(&mut self, agent: usize, p: Point) {
        self.world.agents[agent] = p.clamp_unit();
        self.graph = self.world.graph(self.cfg.comm_range);
    }

    /// Applies one decision per agent. `actions.len()` must equal the number of agents.
    pub fn step(&mut self, actions: &[Action]) -> StepOutcome {
        self.world.apply_actions(&self.cfg, actions);
        let t = self.world.t;
        self.world.targets = self.motion.advance(t, self.world.targets);
        self.world.t = t + 1;
        self.graph = self.world.graph(self.cfg.comm_range);
        StepOutcome {
            reward: reward(&self.world, &self.graph, self.cfg.path_bonus),
            done: self.is_done(),
        }
    }
}

/// One episode of the task with K targets (`cfg.target_count`): [`Env`]'s twin.
pub struct EnvK {
    cfg: TaskConfig,
    motion: Box<dyn TargetMotionK>,
    world: WorldK,
    graph: Graph,
}

impl EnvK {
    /// A new episode of `cfg` whose targets move by `cfg.target_motion` seeded with `seed`.
    pub fn new(cfg: TaskConfig, seed: u64) -> Result<EnvK, ConfigError> {
        cfg.validate()?;
        let motion = cfg.target_motion.build_k(&cfg, seed);
        Ok(EnvK::start(cfg, motion))
    }

    /// A new episode with a custom target motion model (it must place `cfg.target_count`
    /// targets).
    pub fn with_motion(cfg: TaskConfig, motion: Box<dyn TargetMotionK>) -> Result<EnvK, ConfigError> {
        cfg.validate()?;
        Ok(EnvK::start(cfg, motion))
    }

    fn start(cfg: TaskConfig, mut motion: Box<dyn TargetMotionK>) -> EnvK {
        let world = WorldK::initial_k(&cfg, motion.initial());
        let graph = world.graph(cfg.comm_range);
        EnvK { cfg, motion, world, graph }
    }

    /// Starts over with a new seed (same config).
    pub fn reset(&mut self, seed: u64) {
        let motion = self.cfg.target_motion.build_k(&self.cfg, seed);
        *self = EnvK::start(self.cfg.clone(), motion);
    }

    pub fn config(&self) -> &TaskConfig {
        &self.cfg
    }

    pub fn world(&self) -> &WorldK {
        &self.world
    }

    pub fn graph(&self) -> &Graph {
        &self.graph
    }

    pub fn is_done(&self) -> bool {
        self.world.t >= self.cfg.episode_steps
    }

    /// Marks an agent as present or lost (lost agents leave the graph and do not move).
    pub fn set_active(&mut self, agent: usize, active: bool) {
        self.world.active[agent] = active;
        self.graph = self.world.graph(self.cfg.comm_range);
    }

    /// Applies one decision per agent. `actions.len()` must equal the number of agents.
    pub fn step(&mut self, actions: &[Action]) -> StepOutcome {
        self.world.apply_actions(&self.cfg, actions);
        let t = self.world.t;
        self.world.targets = self.motion.advance(t, &self.world.targets);
        self.world.t = t + 1;
        self.graph = self.world.graph(self.cfg.comm_range);
        StepOutcome { reward: reward(&self.world, &self.graph, self.cfg.path_bonus), done: self.is_done() }
    }
}

/// The waypoint `action` leads to from `p`: one step, clamped to the map.
pub fn apply_action(cfg: &TaskConfig, p: Point, action: Action) -> Point {
    (p + cfg.displacement(action)).clamp_unit()
}

/// The targets' positions at `t = 0..=episode_steps` for the scenario `seed`. Targets never
/// react to agents, so this is the scenario's whole target trajectory.
pub fn target_trajectory(cfg: &TaskConfig, seed: u64) -> Vec<[Point; 2]> {
    let mut motion = cfg.target_motion.build(cfg, seed);
    let mut p = motion.initial();
    let mut out = Vec::with_capacity(cfg.episode_steps + 1);
    out.push(p);
    for t in 0..cfg.episode_steps {
        p = motion.advance(t, p);
        out.push(p);
    }
    out
}

/// The K targets' positions at `t = 0..=episode_steps` for the scenario `seed`
/// (`cfg.target_count` targets; with 2, the same positions as [`target_trajectory`]).
pub fn target_trajectory_k(cfg: &TaskConfig, seed: u64) -> Vec<Vec<Point>> {
    let mut motion = cfg.target_motion.build_k(cfg, seed);
    let mut p = motion.initial();
    let mut out = Vec::with_capacity(cfg.episode_steps + 1);
    for t in 0..cfg.episode_steps {
        let next = motion.advance(t, &p);
        out.push(std::mem::replace(&mut p, next));
    }
    out.push(p);
    out
}

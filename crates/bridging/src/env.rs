//! The environment: one episode of the bridging task, stepped one decision at a time.
//!
//! A step applies every agent's action (the next position is the waypoint one step away,
//! clamped to the map), moves the targets by `U_T`, rebuilds the graph and scores the new
//! state. Coverage and reward are both measured on the state *after* the step, so an
//! episode of `episode_steps` decisions has exactly that many scored steps; the initial
//! state is observed but not scored.
//!
//! What lives here: [`Env`], the episode of `cfg.target_count` targets (two in the paper's
//! task), and the targets' whole trajectory of a scenario ([`target_trajectory`]). What does
//! not: the state itself ([`crate::world`]), the targets' motion models ([`crate::targets`])
//! and the score of a state ([`crate::reward`]). The evaluation, the benches, the Python
//! bindings (training) and the tests drive episodes through `Env`; the controller, which
//! steps real vehicles instead, builds its [`World`] from telemetry and never uses it.

use crate::action::Action;
use crate::config::{ConfigError, TaskConfig};
use crate::geometry::Point;
use crate::graph::Graph;
use crate::reward::{reward, Reward};
use crate::targets::TargetMotion;
use crate::world::World;

/// The result of one decision.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepOutcome {
    pub reward: Reward,
    /// The episode has reached `episode_steps`.
    pub done: bool,
}

/// One episode of the task, with `cfg.target_count` targets.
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

    /// A new episode with a custom target motion model (it must place `cfg.target_count`
    /// targets).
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
        self.world.targets = self.motion.advance(t, &self.world.targets);
        self.world.t = t + 1;
        self.graph = self.world.graph(self.cfg.comm_range);
        StepOutcome { reward: reward(&self.world, &self.graph, self.cfg.path_bonus), done: self.is_done() }
    }
}

/// The targets' positions at `t = 0..=episode_steps` for the scenario `seed`
/// (`cfg.target_count` of them at each step). Targets never react to agents, so this is the
/// scenario's whole target trajectory.
pub fn target_trajectory(cfg: &TaskConfig, seed: u64) -> Vec<Vec<Point>> {
    let mut motion = cfg.target_motion.build(cfg, seed);
    let mut p = motion.initial();
    let mut out = Vec::with_capacity(cfg.episode_steps + 1);
    for t in 0..cfg.episode_steps {
        let next = motion.advance(t, &p);
        out.push(std::mem::replace(&mut p, next));
    }
    out.push(p);
    out
}

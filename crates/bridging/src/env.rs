//! The environment: one episode of the bridging task, stepped one decision at a time.
//!
//! A step applies every agent's action (the next position is the waypoint one step away,
//! clamped to the map), moves the targets by `U_T`, rebuilds the graph and scores the new
//! state. Coverage and reward are both measured on the state *after* the step, so an
//! episode of `episode_steps` decisions has exactly that many scored steps; the initial
//! state is observed but not scored.

use crate::action::Action;
use crate::config::{ConfigError, TaskConfig};
use crate::geometry::Point;
use crate::graph::Graph;
use crate::reward::{reward, Reward};
use crate::targets::TargetMotion;

/// The full state `s`: what a centralized observer sees. Policies receive it with the graph
/// and take from it only what their information model allows (the decentralized ones, a
/// node's [`crate::Neighborhood`]).
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    pub agents: Vec<Point>,
    /// Each agent's previous action (hold before the first decision).
    pub last_actions: Vec<Action>,
    /// `false` for an agent that is not part of the graph (a vehicle the controller lost).
    pub active: Vec<bool>,
    /// T1, T2.
    pub targets: [Point; 2],
    /// Decisions taken so far.
    pub t: usize,
}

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

    /// Agents then T1, T2.
    pub fn node_count(&self) -> usize {
        self.agents.len() + 2
    }

    pub fn node_positions(&self) -> Vec<Point> {
        let mut p = Vec::with_capacity(self.node_count());
        p.extend_from_slice(&self.agents);
        p.extend_from_slice(&self.targets);
        p
    }

    pub fn graph(&self, range: f64) -> Graph {
        let mut active = self.active.clone();
        active.extend([true, true]);
        Graph::build(&self.node_positions(), &active, range)
    }

    /// Index of T1 / T2 in the graph.
    pub fn target_node(&self, k: usize) -> usize {
        self.agents.len() + k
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
        assert_eq!(actions.len(), self.world.agents.len(), "one action per agent");
        for (i, &a) in actions.iter().enumerate() {
            if !self.world.active[i] {
                continue;
            }
            self.world.agents[i] = apply_action(&self.cfg, self.world.agents[i], a);
            self.world.last_actions[i] = a;
        }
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

//! The state `s` of the task: where the agents and the targets are, what each agent did
//! last, which agents are still part of the graph, and how many decisions have been taken.
//!
//! What lives here: [`World`], the neighborhood graph it induces ([`World::graph`]), and the
//! move of one agent by one action ([`apply_action`]). What does not: how the state evolves
//! over an episode (the targets' motion and the scoring: [`crate::env`]), and what a node may
//! see of it ([`crate::observation`]). Every part of the crate that reads a state reads this
//! one: the environment, the reward, the observations, the policies and the baselines; and
//! so do the controller, which builds a `World` from its vehicles' telemetry, and the onboard
//! runtime.

use crate::action::Action;
use crate::config::TaskConfig;
use crate::geometry::Point;
use crate::graph::Graph;

/// The full state `s`: what a centralized observer sees. Policies receive it with the graph
/// and take from it only what their information model allows (the decentralized ones, a
/// node's [`crate::Neighborhood`]).
///
/// One graph numbering everywhere: agents `0..n`, then the targets in order (T1, T2, ...).
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    pub agents: Vec<Point>,
    /// Each agent's previous action (hold before the first decision).
    pub last_actions: Vec<Action>,
    /// `false` for an agent that is not part of the graph (a vehicle the controller lost).
    pub active: Vec<bool>,
    /// T1, T2 (, T3, ...): the task's K targets (the paper's task has two).
    pub targets: Vec<Point>,
    /// Decisions taken so far.
    pub t: usize,
}

impl World {
    /// The state at `t = 0`: agents at their starts, holding.
    pub fn initial(cfg: &TaskConfig, targets: Vec<Point>) -> World {
        let n = cfg.n_agents();
        World { agents: cfg.agent_starts.clone(), last_actions: vec![Action::HOLD; n], active: vec![true; n], targets, t: 0 }
    }

    /// The targets' positions, T1 first.
    pub fn target_positions(&self) -> &[Point] {
        &self.targets
    }

    /// K, the number of targets.
    pub fn target_count(&self) -> usize {
        self.targets.len()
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
            self.targets[v - n]
        }
    }

    pub fn node_positions(&self) -> Vec<Point> {
        let mut p = Vec::with_capacity(self.node_count());
        p.extend_from_slice(&self.agents);
        p.extend_from_slice(&self.targets);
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
    pub(crate) fn apply_actions(&mut self, cfg: &TaskConfig, actions: &[Action]) {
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

/// The waypoint `action` leads to from `p`: one step, clamped to the map.
pub fn apply_action(cfg: &TaskConfig, p: Point, action: Action) -> Point {
    (p + cfg.displacement(action)).clamp_unit()
}

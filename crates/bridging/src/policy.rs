//! The policy interface every decision maker implements, and the trivial policies.
//!
//! A policy receives the state and graph of one tick and fills one [`Decision`] per agent.
//! Centralized baselines read the whole [`World`]; decentralized (learned) policies must
//! build each agent's input from that agent's [`crate::Neighborhood`] only. A decision is a
//! `Result` so that a policy can fail for one agent (a non-finite Q-value, a missed
//! deadline) without failing the others: the controller then takes that agent's action from
//! its fallback policy.
//!
//! A world has the task's K targets (two in the paper's task). A policy written for two
//! targets only (the paper's heuristics, the learned DGN) takes T1 and T2 with
//! [`two_targets`], which with any other count refuses every agent's decision with a
//! [`PolicyFault::Failed`] saying so; the baselines here and the K-target heuristic
//! ([`crate::relay_tree::TreeRelayHeuristic`]) decide for any K.
//!
//! Called by the evaluation, the controller (flight and the onboard runtime), the Python
//! bindings and the benches; implemented by the baselines of this crate, by the learned
//! policy's runtime and by the controller's own policies.

use crate::action::{Action, ACTION_COUNT};
use crate::config::TaskConfig;
use crate::geometry::Point;
use crate::graph::Graph;
use crate::rng::{derive_seed, purpose, TaskRng};
use crate::world::World;

/// Why a policy could not decide for an agent.
#[derive(Debug, Clone, PartialEq)]
pub enum PolicyFault {
    /// The policy produced NaN or infinite values.
    NonFinite,
    /// The policy did not answer in time.
    Deadline,
    /// Any other failure, with a message for the operator.
    Failed(String),
}

impl std::fmt::Display for PolicyFault {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PolicyFault::NonFinite => write!(f, "non-finite output"),
            PolicyFault::Deadline => write!(f, "missed its deadline"),
            PolicyFault::Failed(m) => write!(f, "{m}"),
        }
    }
}

impl std::error::Error for PolicyFault {}

pub type Decision = Result<Action, PolicyFault>;

pub trait Policy: Send {
    /// The name shown in tables and reports.
    fn name(&self) -> String;

    /// Called at the start of every episode; `seed` identifies the scenario.
    fn reset(&mut self, _seed: u64) {}

    /// Decides for every agent: `out.len() == world.agents.len()`. Entries of inactive
    /// agents are ignored. A policy that cannot decide for the world's number of targets
    /// fails every agent (module docs).
    fn decide(&mut self, cfg: &TaskConfig, world: &World, graph: &Graph, out: &mut [Decision]);
}

/// T1 and T2 of `world`, for a `policy` that decides for two targets only; with any other
/// number of targets, `None`, and every decision in `out` is that policy's refusal.
pub fn two_targets(policy: &dyn Policy, world: &World, out: &mut [Decision]) -> Option<[Point; 2]> {
    match world.targets[..] {
        [t1, t2] => Some([t1, t2]),
        _ => {
            let fault = format!("{} decides for two targets only, not {}", policy.name(), world.target_count());
            out.fill(Err(PolicyFault::Failed(fault)));
            None
        }
    }
}

/// Every agent holds its position.
#[derive(Debug, Clone, Default)]
pub struct Hold;

impl Policy for Hold {
    fn name(&self) -> String {
        "hold".into()
    }
    fn decide(&mut self, _: &TaskConfig, _: &World, _: &Graph, out: &mut [Decision]) {
        out.fill(Ok(Action::HOLD));
    }
}

/// Uniformly random actions, seeded per scenario.
#[derive(Debug, Clone)]
pub struct Random {
    rng: TaskRng,
}

impl Default for Random {
    fn default() -> Self {
        Random { rng: TaskRng::new(0) }
    }
}

impl Policy for Random {
    fn name(&self) -> String {
        "random".into()
    }
    fn reset(&mut self, seed: u64) {
        self.rng = TaskRng::new(derive_seed(seed, 0, purpose::POLICY));
    }
    fn decide(&mut self, _: &TaskConfig, _: &World, _: &Graph, out: &mut [Decision]) {
        for d in out.iter_mut() {
            *d = Ok(Action::from_index(self.rng.below(ACTION_COUNT as u32) as usize).expect("index < 9"));
        }
    }
}

/// A policy whose unusable per-agent decisions are replaced by a fallback policy's, with a
/// count of how often that happened. The fallback runs only on ticks that need it.
pub struct WithFallback {
    pub primary: Box<dyn Policy>,
    pub fallback: Box<dyn Policy>,
    /// Agent-decisions taken from the fallback since the last reset, by fault.
    pub fallbacks: Vec<(usize, PolicyFault)>,
    scratch: Vec<Decision>,
}

impl WithFallback {
    pub fn new(primary: Box<dyn Policy>, fallback: Box<dyn Policy>) -> Self {
        WithFallback { primary, fallback, fallbacks: Vec::new(), scratch: Vec::new() }
    }

    /// Replaces every `Err` in `out` (for active agents) by the fallback's decision.
    pub fn repair(&mut self, cfg: &TaskConfig, world: &World, graph: &Graph, out: &mut [Decision]) {
        if self.prepare(&world.active, out) {
            self.fallback.decide(cfg, world, graph, &mut self.scratch);
            self.apply(&world.active, out);
        }
    }

    /// Whether the fallback must run (some active agent's decision failed); clears its slots.
    fn prepare(&mut self, active: &[bool], out: &[Decision]) -> bool {
        let needs = out.iter().enumerate().any(|(i, d)| d.is_err() && active[i]);
        if needs {
            self.scratch.clear();
            self.scratch.resize(out.len(), Ok(Action::HOLD));
        }
        needs
    }

    fn apply(&mut self, active: &[bool], out: &mut [Decision]) {
        for (i, d) in out.iter_mut().enumerate() {
            if let Err(fault) = d {
                if active[i] {
                    self.fallbacks.push((i, fault.clone()));
                }
                *d = match &self.scratch[i] {
                    Ok(a) => Ok(*a),
                    Err(_) => Ok(Action::HOLD),
                };
            }
        }
    }
}

impl Policy for WithFallback {
    fn name(&self) -> String {
        format!("{}+{}", self.primary.name(), self.fallback.name())
    }
    fn reset(&mut self, seed: u64) {
        self.primary.reset(seed);
        self.fallback.reset(seed);
        self.fallbacks.clear();
    }
    fn decide(&mut self, cfg: &TaskConfig, world: &World, graph: &Graph, out: &mut [Decision]) {
        self.primary.decide(cfg, world, graph, out);
        self.repair(cfg, world, graph, out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Env;

    struct Broken;
    impl Policy for Broken {
        fn name(&self) -> String {
            "broken".into()
        }
        fn decide(&mut self, _: &TaskConfig, _: &World, _: &Graph, out: &mut [Decision]) {
            out.fill(Ok(Action::from_index(0).unwrap()));
            out[1] = Err(PolicyFault::NonFinite);
        }
    }

    #[test]
    fn fallback_replaces_only_the_faulty_agent_and_counts_it() {
        let cfg = TaskConfig::paper(3);
        let env = Env::new(cfg.clone(), 1).unwrap();
        let mut p = WithFallback::new(Box::new(Broken), Box::new(Hold));
        let mut out = vec![Ok(Action::HOLD); 3];
        p.decide(&cfg, env.world(), env.graph(), &mut out);
        assert_eq!(out, vec![Ok(Action::from_index(0).unwrap()), Ok(Action::HOLD), Ok(Action::from_index(0).unwrap())]);
        assert_eq!(p.fallbacks, vec![(1, PolicyFault::NonFinite)]);
    }
}

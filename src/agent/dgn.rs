//! One agent's DGN decision from what it heard: the pure core of the onboard mode.
//!
//! DGN's two rounds, as the ground station's [`dgn_runtime::DgnPolicy`] computes them for
//! every agent at once, here for one agent from its mesh view only:
//!
//! 1. [`Round::latent`]: the agent's one-hop neighborhood is who it heard this period (the
//!    SWARM_MESH_NODE phase-1 broadcasts of this decision; with a bundle that reads message
//!    ages, also the agents last heard up to its `message_age.max` decisions before, with the
//!    features they were heard with and their age as the encoder's `age` input; and the ground radios heard
//!    first-hand in the period whose latest position is within radio range of it: a radio
//!    that has just walked out of range is no neighbour, as in the task model), bounded to the bundle's K slots by the task model's rule (itself first,
//!    then its K-1 nearest in node order); `encoder.onnx` over those members' own features
//!    gives the latent it broadcasts in phase 2.
//! 2. [`Round::decide`]: `agent.onnx` over the members' latents (the phase-2 broadcasts that
//!    arrived; a member whose latent did not is masked out, as DGN masks an absent slot) and
//!    the agent's own LSTM state gives the Q-values; the action is the first argmax, or the
//!    bundle's co-located rank ([`dgn_runtime::select`]) from the members' positions.
//!
//! Node indices and features follow the mission, as on the ground station: agents are
//! numbered in the mission's order (their sysids say who is who), targets after them.
//! Positions are the degE7 integers the flight controllers report, mapped exactly as the
//! ground station maps them (`geo_to_map`, then clamped to the map), so with a perfect mesh
//! the inputs are the same floats.
//!
//! **Targets' latents.** A ground radio runs no model. Each agent computes a heard target's
//! latent itself, from the target's neighborhood as the agent knows it: the agents it heard
//! (and itself) within radio range of the target. This equals the ground station's target
//! latent whenever every agent in range of the target is also heard by the deciding agent
//! (always so when the agents around a target are within range of one another); otherwise
//! the agent sees fewer members than the ground station does. The parity test counts both.

use bridging::observation::{tiebreak, NodeFeatures, ObservationVersion, DEGREE_CAP};
use bridging::{Action, Point, PolicyFault, ACTION_COUNT, NODE_FEATURES};
use swarm_mesh::NodeState;
#[cfg(doc)]
use swarm_mesh::QuantizedLatent;
use swarm_mission::{Geo, MapFrame};

/// A GLOBAL_POSITION_INT's integers (degE7, MSL mm) to the map, exactly as the ground
/// station maps a vehicle's report (`flight::vehicle`, then `decision::snapshot`).
pub fn to_map(frame: &MapFrame, at: [i32; 3]) -> Point {
    frame
        .geo_to_map(Geo {
            lat: at[0] as f64 * 1e-7,
            lon: at[1] as f64 * 1e-7,
            alt: at[2] as f64 * 1e-3,
        })
        .clamp_unit()
}

/// What an agent knows of one other agent this period: its phase-1 features.
#[derive(Debug, Clone, PartialEq)]
pub struct HeardAgent {
    /// Its node index (its place in the mission's agent list).
    pub node: usize,
    pub state: NodeState,
    /// Decisions since `state` was heard: 0 this decision ([`super::heard::MeshView::take_features`]).
    pub age: u32,
}

/// The task's geometry and the bundle's shape: what every agent knows from the mission file
/// and the policy bundle, the same on every agent.
#[derive(Debug, Clone)]
pub struct Geometry {
    pub frame: MapFrame,
    pub n_agents: usize,
    pub range: f64,
    pub k: usize,
    pub observation: ObservationVersion,
}

/// One node as the round sees it.
#[derive(Debug, Clone, Copy)]
struct Node {
    index: usize,
    pos: Point,
    features: NodeFeatures,
    /// Decisions since its features were heard (0: this decision, itself, a target).
    age: u32,
}

/// One decision period of one agent.
pub struct Round<'a> {
    pub geometry: &'a Geometry,
    /// The deciding agent: its node index and its own phase-1 state.
    pub me: usize,
    pub own: &'a NodeState,
    /// The agents heard this period (phase 1 of this decision), any order, and those kept
    /// from earlier decisions with their age (only for a bundle that reads message ages).
    pub heard: &'a [HeardAgent],
    /// The targets heard first-hand this period and believed within radio range of the
    /// agent: `(target index, position)`.
    pub targets_heard: &'a [(usize, [i32; 3])],
    /// What the agent believes of T1 and T2 (columns 5-8 of a target's features).
    pub targets_known: [[i32; 3]; 2],
}

/// What phase 1 gave: the bounded neighborhood and the latents the agent computes itself
/// (its own, and the heard targets').
#[derive(Debug, Clone)]
pub struct Neighborhood {
    /// Node indices: the agent itself, then its members in ascending order (the slots of
    /// both models).
    pub members: Vec<usize>,
    /// The agent's own latent (what it broadcasts).
    pub own_latent: Vec<f32>,
    /// Latents of the target members, by node index.
    pub target_latents: Vec<(usize, Vec<f32>)>,
    /// The agent's rank among the agent members at its point, under the bundle's action
    /// selection ([`dgn_runtime::select`]; 0 takes the argmax).
    pub rank: usize,
}

impl Round<'_> {
    fn agent_node(&self, node: usize, s: &NodeState, age: u32) -> Node {
        let g = self.geometry;
        let pos = to_map(&g.frame, [s.lat, s.lon, s.alt]);
        let t1 = to_map(&g.frame, s.targets[0]);
        let t2 = to_map(&g.frame, s.targets[1]);
        let id = match g.observation {
            ObservationVersion::V1 => (node + 1) as f32,
            ObservationVersion::V2 => (s.degree as usize).min(DEGREE_CAP) as f32,
            ObservationVersion::V3 => tiebreak(node),
        };
        Node {
            index: node,
            pos,
            age,
            features: [
                0.0,
                id,
                pos.x as f32,
                pos.y as f32,
                s.last_action as f32,
                t1.x as f32,
                t1.y as f32,
                t2.x as f32,
                t2.y as f32,
            ],
        }
    }

    fn target_node(&self, k: usize, at: [i32; 3], degree: usize) -> Node {
        let g = self.geometry;
        let pos = to_map(&g.frame, at);
        let t1 = to_map(&g.frame, self.targets_known[0]);
        let t2 = to_map(&g.frame, self.targets_known[1]);
        let id = match g.observation {
            ObservationVersion::V1 => (g.n_agents + k + 1) as f32,
            ObservationVersion::V2 => degree.min(DEGREE_CAP) as f32,
            ObservationVersion::V3 => 0.0,
        };
        Node {
            index: g.n_agents + k,
            pos,
            age: 0,
            features: [
                1.0,
                id,
                pos.x as f32,
                pos.y as f32,
                0.0,
                t1.x as f32,
                t1.y as f32,
                t2.x as f32,
                t2.y as f32,
            ],
        }
    }

    /// `center` first, then up to K-1 of `others` nearest to it (ties: lower index) in
    /// ascending node order: [`bridging::observation::Neighborhood::bounded`].
    fn bounded(&self, center: Node, mut others: Vec<Node>) -> Vec<Node> {
        others.sort_by_key(|n| n.index);
        others.dedup_by_key(|n| n.index);
        others.retain(|n| n.index != center.index);
        let k = self.geometry.k;
        if others.len() + 1 > k {
            others.sort_by(|a, b| center.pos.dist(a.pos).total_cmp(&center.pos.dist(b.pos)).then(a.index.cmp(&b.index)));
            others.truncate(k.saturating_sub(1));
            others.sort_by_key(|n| n.index);
        }
        let mut members = Vec::with_capacity(others.len() + 1);
        members.push(center);
        members.extend(others);
        members
    }

    fn encode(
        &self,
        policy: &dgn_runtime::DgnPolicy,
        members: &[Node],
    ) -> Result<Vec<f32>, PolicyFault> {
        let k = self.geometry.k;
        let mut raw = vec![[0f32; NODE_FEATURES]; k];
        let mut mask = vec![false; k];
        let mut age = vec![0u32; k];
        for (s, m) in members.iter().enumerate().take(k) {
            raw[s] = m.features;
            mask[s] = true;
            age[s] = m.age;
        }
        policy.encode_aged(&raw, &mask, &age)
    }

    /// Phase 1 -> 2: the neighborhood, the agent's latent and the heard targets' latents.
    pub fn latent(&self, policy: &dgn_runtime::DgnPolicy) -> Result<Neighborhood, PolicyFault> {
        let me = self.agent_node(self.me, self.own, 0);
        let range = self.geometry.range;
        // An agent kept from an earlier decision is a member only while where it was last
        // heard is within radio range of this agent now (training keeps only members of the
        // true graph; one that has left it is not heard again).
        let agents: Vec<Node> = self
            .heard
            .iter()
            .filter(|h| h.node != self.me)
            .map(|h| self.agent_node(h.node, &h.state, h.age))
            .filter(|a| a.age == 0 || a.pos.dist(me.pos) <= range)
            .collect();
        // Every agent the deciding agent heard this decision, itself included: a target's
        // neighborhood (training drops a missed agent from it, as here).
        let mut everyone: Vec<Node> = agents.iter().filter(|a| a.age == 0).copied().collect();
        everyone.push(me);
        let targets: Vec<Node> = self
            .targets_heard
            .iter()
            .map(|&(k, at)| {
                let pos = to_map(&self.geometry.frame, at);
                let degree = everyone.iter().filter(|a| a.pos.dist(pos) <= range).count();
                self.target_node(k, at, degree)
            })
            .collect();
        let mut others = agents;
        others.extend(targets.iter().copied());
        let members = self.bounded(me, others);
        let own_latent = self.encode(policy, &members)?;
        let mut target_latents = Vec::new();
        for t in targets
            .iter()
            .filter(|t| members.iter().any(|m| m.index == t.index))
        {
            let around: Vec<Node> = everyone
                .iter()
                .filter(|a| a.pos.dist(t.pos) <= range)
                .copied()
                .collect();
            let tm = self.bounded(*t, around);
            target_latents.push((t.index, self.encode(policy, &tm)?));
        }
        let n = self.geometry.n_agents;
        // Ranks among the agents heard this decision: an old position says nothing of who is
        // at this agent's point now.
        let rank = policy.selection().rank(
            self.me,
            me.pos,
            members.iter().filter(|m| m.index < n && m.age == 0).map(|m| (m.index, m.pos)),
        );
        Ok(Neighborhood {
            members: members.iter().map(|m| m.index).collect(),
            own_latent,
            target_latents,
            rank,
        })
    }
}

/// The agent's recurrent state and its last Q-values.
#[derive(Debug, Clone)]
pub struct Memory {
    pub h: Vec<f32>,
    pub c: Vec<f32>,
}

impl Memory {
    pub fn zeros(policy: &dgn_runtime::DgnPolicy) -> Memory {
        Memory {
            h: vec![0.0; policy.recurrent_size()],
            c: vec![0.0; policy.recurrent_size()],
        }
    }
}

/// What a decision used: the action, its Q-values, and the members it had to drop because
/// their latent did not arrive.
#[derive(Debug, Clone, PartialEq)]
pub struct Decided {
    pub action: Action,
    pub q: [f32; ACTION_COUNT],
    pub dropped: Vec<usize>,
}

/// Phase 2 -> decision: `latents` holds the phase-2 latents that arrived, by node index
/// (dequantized: [`QuantizedLatent::dequantize`]). Advances `memory` only on success.
pub fn decide(
    policy: &dgn_runtime::DgnPolicy,
    nb: &Neighborhood,
    me: usize,
    latents: &[(usize, Vec<f32>)],
    memory: &mut Memory,
) -> Result<Decided, PolicyFault> {
    let (k, hd) = (policy.neighborhood_size(), policy.latent_size());
    let mut lat = vec![0f32; k * hd];
    let mut mask = vec![false; k];
    let mut dropped = Vec::new();
    for (s, &u) in nb.members.iter().enumerate().take(k) {
        let value: Option<Vec<f32>> = if u == me {
            Some(nb.own_latent.clone())
        } else if let Some((_, l)) = nb.target_latents.iter().find(|(t, _)| *t == u) {
            Some(l.clone())
        } else {
            latents
                .iter()
                .find(|(n, _)| *n == u)
                .map(|(_, l)| l.clone())
        };
        match value {
            Some(v) if v.len() == hd => {
                lat[s * hd..(s + 1) * hd].copy_from_slice(&v);
                mask[s] = true;
            }
            _ => dropped.push(u),
        }
    }
    let (q, h, c) = policy.agent_step(&lat, &mask, &memory.h, &memory.c)?;
    *memory = Memory { h, c };
    let best = dgn_runtime::select::ranked(&q, nb.rank);
    let mut arr = [0f32; ACTION_COUNT];
    arr.copy_from_slice(&q[..ACTION_COUNT]);
    Ok(Decided {
        action: Action::from_index(best).unwrap_or(Action::HOLD),
        q: arr,
        dropped,
    })
}

//! What the agent heard on the mesh (its mesh view, not the browser view of [`crate::view`]):
//! everything it knows of the others.
//!
//! [`MeshView::receive`] takes each decoded mesh message: a SWARM_MESH_NODE is kept under its
//! decision index and round (phase 1: features, phase 2: latent) until the runtime takes that
//! round ([`MeshView::take_features`], [`MeshView::take_latents`]); one that arrives after its
//! round was taken, or for a decision already past, is *late* and counted, as is one from a
//! system id the mission does not list. A SWARM_MESH_TARGET updates what the agent believes of
//! that target when it is newer than what it holds (its position and the time it was true,
//! `now - age`), and is then relayed once, one hop more, while under [`MAX_HOPS`] (gossip: a
//! copy that is not newer stops there, so a beacon crosses the swarm once). A target the
//! mission briefs (`last_known`) is believed from the start ([`MeshView::brief`]). Time is passed in
//! (the runtime's clock), so the view is pure.

use super::dgn::HeardAgent;
use std::collections::BTreeMap;
use std::time::Duration;
use swarm_mesh::{Header, MeshMessage, NodeState, Phase, TargetPosition};

/// A target position travels at most this many relays.
pub const MAX_HOPS: u8 = 3;
/// Decisions whose rounds are kept at once.
pub const MAX_ROUNDS: usize = 4;

/// What the agent believes of one target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetBelief {
    /// degE7, degE7, MSL mm.
    pub at: [i32; 3],
    /// When the position was true, on the runtime's clock.
    pub true_at: Duration,
    /// When the ground radio itself was last heard (not relayed), if ever.
    pub heard_at: Option<Duration>,
    pub hops: u8,
}

/// Messages counted, not used.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ViewCounters {
    /// Node messages for a round already taken or a decision already past.
    pub late: u64,
    /// Node messages from a system id that is not one of the mission's agents.
    pub unknown_sender: u64,
    /// Target messages for a target the mission does not have.
    pub unknown_target: u64,
    /// Target copies relayed.
    pub relayed: u64,
}

#[derive(Default)]
struct Rounds {
    features: BTreeMap<usize, NodeState>,
    latents: BTreeMap<usize, Vec<f32>>,
    features_taken: bool,
    latents_taken: bool,
}

pub struct MeshView {
    me: usize,
    /// sysid -> agent node index, from the mission.
    agents: BTreeMap<u8, usize>,
    targets: Vec<Option<TargetBelief>>,
    rounds: BTreeMap<u32, Rounds>,
    /// Decisions before this one are past.
    oldest: u32,
    /// Each agent's latest phase-1 state and the decision it was heard in (kept only when
    /// `take_features` is asked for message ages).
    last_heard: BTreeMap<usize, (u32, NodeState)>,
    pub counters: ViewCounters,
}

impl MeshView {
    /// `agents[i]` is agent `i`'s system id (the mission's order); `me` the deciding agent.
    pub fn new(agents: &[u8], me: usize, target_count: usize) -> MeshView {
        MeshView {
            me,
            agents: agents.iter().enumerate().map(|(i, &s)| (s, i)).collect(),
            targets: vec![None; target_count],
            rounds: BTreeMap::new(),
            oldest: 0,
            last_heard: BTreeMap::new(),
            counters: ViewCounters::default(),
        }
    }

    /// Takes one message heard at `now`; returns the copy to relay, if any.
    pub fn receive(
        &mut self,
        now: Duration,
        header: Header,
        msg: MeshMessage,
    ) -> Option<TargetPosition> {
        match msg {
            MeshMessage::Node(n) => {
                let Some(&node) = self.agents.get(&header.system_id) else {
                    self.counters.unknown_sender += 1;
                    return None;
                };
                if node == self.me {
                    return None;
                }
                if n.decision < self.oldest {
                    self.counters.late += 1;
                    return None;
                }
                // A few decisions are kept at most (the current one and the next, with room for
                // clock skew): a sender far ahead can only evict its own future rounds.
                if !self.rounds.contains_key(&n.decision) && self.rounds.len() >= MAX_ROUNDS {
                    match self.rounds.last_key_value() {
                        Some((&last, _)) if last > n.decision => {
                            self.rounds.remove(&last);
                        }
                        _ => {
                            self.counters.late += 1;
                            return None;
                        }
                    }
                }
                let r = self.rounds.entry(n.decision).or_default();
                match n.phase {
                    Phase::Features if !r.features_taken => {
                        r.features.insert(node, n);
                    }
                    Phase::Latent if !r.latents_taken => {
                        let l = n.latent.dequantize();
                        r.latents.insert(node, l);
                        // Phase 2 repeats the features: a lost phase-1 message is made good.
                        if !r.features_taken {
                            r.features.entry(node).or_insert(NodeState {
                                phase: Phase::Features,
                                latent: swarm_mesh::QuantizedLatent {
                                    scale: 0.0,
                                    values: Vec::new(),
                                },
                                ..n
                            });
                        }
                    }
                    _ => self.counters.late += 1,
                }
                None
            }
            MeshMessage::Heartbeat => None,
            MeshMessage::Target(t) => {
                let Some(slot) = self.targets.get_mut(t.target as usize) else {
                    self.counters.unknown_target += 1;
                    return None;
                };
                let true_at = now.saturating_sub(Duration::from_millis(t.age_ms as u64));
                let first_hand = t.hops == 0;
                let newer = slot.is_none_or(|b| true_at > b.true_at);
                if let (true, Some(b)) = (first_hand, slot.as_mut()) {
                    b.heard_at = Some(now);
                }
                if !newer {
                    return None;
                }
                let heard_at = if first_hand {
                    Some(now)
                } else {
                    slot.and_then(|b| b.heard_at)
                };
                *slot = Some(TargetBelief {
                    at: [t.lat, t.lon, t.alt],
                    true_at,
                    heard_at,
                    hops: t.hops,
                });
                (t.hops < MAX_HOPS).then(|| {
                    self.counters.relayed += 1;
                    TargetPosition {
                        hops: t.hops + 1,
                        ..t
                    }
                })
            }
        }
    }

    /// Phase 1 of `decision` is over: the agents heard in it (age 0), then, with
    /// `max_age > 0`, every other agent last heard at most `max_age` decisions before, with
    /// the state it was heard with and its age (a policy that reads message ages keeps
    /// them). Older decisions are forgotten.
    pub fn take_features(&mut self, decision: u32, max_age: u32) -> Vec<HeardAgent> {
        self.oldest = decision;
        self.rounds = self.rounds.split_off(&decision);
        let r = self.rounds.entry(decision).or_default();
        r.features_taken = true;
        let fresh = std::mem::take(&mut r.features);
        if max_age > 0 {
            for (&node, state) in &fresh {
                self.last_heard.insert(node, (decision, state.clone()));
            }
        }
        let mut heard: Vec<HeardAgent> = fresh.into_iter().map(|(node, state)| HeardAgent { node, state, age: 0 }).collect();
        for (&node, (at, state)) in &self.last_heard {
            if *at < decision && decision - at <= max_age {
                heard.push(HeardAgent { node, state: state.clone(), age: decision - at });
            }
        }
        heard
    }

    /// Phase 2 of `decision` is over: the latents that arrived, by node.
    pub fn take_latents(&mut self, decision: u32) -> Vec<(usize, Vec<f32>)> {
        let r = self.rounds.entry(decision).or_default();
        r.latents_taken = true;
        std::mem::take(&mut r.latents).into_iter().collect()
    }

    /// Starts from the operator's briefing: target `k` stood at `at` when the mission began
    /// (mission time 0). Any beacon heard later is newer and replaces it; the briefing
    /// itself is never relayed (every agent has the mission) and makes no target a
    /// neighbour (it was not heard).
    pub fn brief(&mut self, k: usize, at: [i32; 3]) {
        if let Some(slot @ None) = self.targets.get_mut(k) {
            *slot = Some(TargetBelief { at, true_at: Duration::ZERO, heard_at: None, hops: MAX_HOPS });
        }
    }

    pub fn target(&self, k: usize) -> Option<TargetBelief> {
        self.targets.get(k).copied().flatten()
    }

    /// The targets heard first-hand within `window` before `now`: the agent's target
    /// neighbours.
    pub fn targets_heard(&self, now: Duration, window: Duration) -> Vec<(usize, [i32; 3])> {
        self.targets
            .iter()
            .enumerate()
            .filter_map(|(k, b)| {
                let b = (*b)?;
                let h = b.heard_at?;
                (now.saturating_sub(h) <= window).then_some((k, b.at))
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_mesh::QuantizedLatent;

    fn header(sysid: u8) -> Header {
        Header {
            sequence: 0,
            system_id: sysid,
            component_id: swarm_mesh::MESH_COMPONENT,
        }
    }

    fn node(decision: u32, phase: Phase) -> MeshMessage {
        let latent = if phase == Phase::Latent {
            QuantizedLatent::quantize(&[1.0, -1.0])
        } else {
            QuantizedLatent {
                scale: 0.0,
                values: vec![],
            }
        };
        MeshMessage::Node(NodeState {
            decision,
            lat: 1,
            lon: 2,
            alt: 0,
            targets: [[0; 3]; 2],
            phase,
            last_action: 4,
            degree: 1,
            latent,
        })
    }

    #[test]
    fn an_agent_missed_this_decision_is_kept_with_its_age_up_to_the_limit() {
        let mut v = MeshView::new(&[10, 11, 12], 0, 2);
        let t = Duration::ZERO;
        v.receive(t, header(11), node(5, Phase::Features));
        v.receive(t, header(12), node(5, Phase::Features));
        let ages = |h: &[HeardAgent]| h.iter().map(|h| (h.node, h.age)).collect::<Vec<_>>();
        assert_eq!(ages(&v.take_features(5, 2)), vec![(1, 0), (2, 0)]);
        v.receive(t, header(12), node(6, Phase::Features));
        assert_eq!(ages(&v.take_features(6, 2)), vec![(2, 0), (1, 1)], "agent 1 missed: kept, one decision old");
        assert_eq!(ages(&v.take_features(7, 2)), vec![(1, 2), (2, 1)]);
        assert_eq!(ages(&v.take_features(8, 2)), vec![(2, 2)], "three decisions old is past the limit");
        assert!(v.take_features(9, 0).is_empty(), "max_age 0: only this decision's");
    }

    #[test]
    fn rounds_are_kept_per_decision_and_late_messages_are_counted() {
        let mut v = MeshView::new(&[10, 11, 12], 0, 2);
        let t = Duration::ZERO;
        v.receive(t, header(11), node(5, Phase::Features));
        v.receive(t, header(12), node(6, Phase::Features));
        v.receive(t, header(99), node(5, Phase::Features));
        v.receive(t, header(10), node(5, Phase::Features));
        let heard = v.take_features(5, 0);
        assert_eq!(
            heard.iter().map(|h| h.node).collect::<Vec<_>>(),
            vec![1],
            "own echo and strangers are not heard"
        );
        assert_eq!(v.counters.unknown_sender, 1);
        v.receive(t, header(12), node(5, Phase::Features));
        v.receive(t, header(12), node(4, Phase::Latent));
        assert_eq!(
            v.counters.late, 2,
            "after its round, and for a past decision"
        );
        v.receive(t, header(11), node(5, Phase::Latent));
        assert_eq!(v.take_latents(5).len(), 1);
        assert_eq!(
            v.take_features(6, 0).len(),
            1,
            "the next decision's round was kept"
        );
    }

    #[test]
    fn target_gossip_keeps_the_newest_and_relays_it_once_within_the_hop_limit() {
        let mut v = MeshView::new(&[10, 11], 0, 2);
        let s = Duration::from_secs;
        let beacon = TargetPosition {
            age_ms: 0,
            lat: 5,
            lon: 6,
            alt: 0,
            target: 1,
            hops: 0,
        };
        assert_eq!(
            v.receive(s(10), header(50), MeshMessage::Target(beacon)),
            Some(TargetPosition { hops: 1, ..beacon })
        );
        // The same position relayed back by a neighbour: not newer, not relayed again.
        assert_eq!(
            v.receive(
                s(10),
                header(11),
                MeshMessage::Target(TargetPosition { hops: 1, ..beacon })
            ),
            None
        );
        // An older copy from far away: ignored.
        let old = TargetPosition {
            age_ms: 3000,
            lat: 7,
            lon: 8,
            alt: 0,
            target: 1,
            hops: 2,
        };
        assert_eq!(v.receive(s(11), header(11), MeshMessage::Target(old)), None);
        assert_eq!(v.target(1).unwrap().at, [5, 6, 0]);
        // A newer one at the hop limit is believed but not relayed.
        let far = TargetPosition {
            age_ms: 500,
            lat: 9,
            lon: 9,
            alt: 0,
            target: 1,
            hops: MAX_HOPS,
        };
        assert_eq!(v.receive(s(12), header(11), MeshMessage::Target(far)), None);
        assert_eq!(v.target(1).unwrap().true_at, Duration::from_millis(11_500));
        assert_eq!(
            v.targets_heard(s(12), s(3)),
            vec![(1, [9, 9, 0])],
            "heard first-hand at 10 s, within the window"
        );
        assert!(v.targets_heard(s(14), s(3)).is_empty());
        assert_eq!(
            v.receive(
                s(12),
                header(11),
                MeshMessage::Target(TargetPosition {
                    target: 7,
                    ..beacon
                })
            ),
            None
        );
        assert_eq!(v.counters.unknown_target, 1);
    }

    #[test]
    fn a_briefing_is_believed_until_a_beacon_is_heard_and_is_never_relayed_nor_a_neighbour() {
        let mut v = MeshView::new(&[10, 11], 0, 2);
        let s = Duration::from_secs;
        v.brief(1, [7, 8, 9]);
        assert_eq!(v.target(1).map(|b| (b.at, b.true_at, b.heard_at)), Some(([7, 8, 9], s(0), None)));
        assert!(v.target(0).is_none(), "only what was briefed");
        assert!(v.targets_heard(s(1), s(5)).is_empty(), "a briefed target was not heard: no neighbour");
        let beacon = TargetPosition { age_ms: 0, lat: 1, lon: 2, alt: 3, target: 1, hops: 0 };
        assert!(v.receive(s(60), header(100), MeshMessage::Target(beacon)).is_some(), "the beacon is newer, and relayed");
        assert_eq!(v.target(1).map(|b| b.at), Some([1, 2, 3]));
        v.brief(1, [7, 8, 9]);
        assert_eq!(v.target(1).map(|b| b.at), Some([1, 2, 3]), "a briefing never overwrites what was heard");
    }
}

//! The arbitration of a decision between the policy and the fallback, off the event loop.
//!
//! A decision is asked, not awaited: [`Hub::begin_decision`] snapshots the world and hands it
//! to the policy's worker and, on the same snapshot, to the fallback's, and the hub goes on
//! serving frames and ticks. The policy's answer is taken when it comes, if it comes within
//! the deadline (half a decision period). Otherwise (and for the agents the policy faulted on,
//! and while a late policy is still computing) the fallback decides; one still computing then
//! is waited for another half period, after which the agents it was to decide for hold (as
//! they do when the fallback's worker is still busy with an earlier decision, or lost). A late
//! answer is discarded. [`Hub::conclude`] takes the decision: waypoints, the separation of the
//! bands, the decisions log, the position targets queued.
//!
//! The hub calls in here from its event loop ([`super::fly`]): at a decision's time, on an
//! answer of either worker, at the deadline. Nothing here waits.

use super::record::{AgentLine, DecisionLine};
use super::worker::{Answer, Job};
use super::{decision, Hub};
use bridging::{Action, Decision, Point, PolicyFault, World};
use std::sync::Arc;
use tokio::time::Instant;

/// Whom a pending decision waits for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Awaiting {
    Policy,
    /// The policy's answer is in (or given up on) and some agents have no usable decision:
    /// the fallback's answer is awaited for them.
    Fallback,
}

/// A decision asked and not yet taken.
pub(super) struct Pending {
    pub(super) tick: usize,
    /// Wall-clock time it was asked (its latency in the report).
    asked: std::time::Instant,
    /// When the policy (or the fallback) is given up on.
    pub(super) deadline_at: Instant,
    awaiting: Awaiting,
    world: Arc<World>,
    /// Every agent's waypoint when the decision was asked.
    previous: Vec<Option<Point>>,
    /// The primary's decisions, once it answered (or its faults).
    decisions: Vec<Decision>,
    graph: Option<Arc<bridging::Graph>>,
    /// Whether every target was joined, and the share of target pairs connected, once known.
    linked: Option<(bool, f64)>,
    /// Whether the fallback's worker computes this decision too (it was free when asked).
    fallback_asked: bool,
    /// The fallback's answer, once in.
    fallback: Option<Answer>,
}

/// A decision taken: what the loop records of it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Taken {
    pub(super) tick: usize,
    /// Every target joined to every other through relaying agents.
    pub(super) linked: bool,
    /// The share of target pairs connected.
    pub(super) pairs_connected: f64,
}

impl Hub {
    /// Asks decision `tick`: the world is snapshot and handed to the policy's worker. Returns
    /// the decision when it is taken at once (no world to decide on, or nobody free to compute
    /// it), `None` when its answer is awaited.
    pub(super) fn begin_decision(&mut self, now: Instant, tick: usize) -> Option<Taken> {
        let mission = &self.cfg.mission;
        let world = match decision::snapshot(mission, &self.vehicles, &self.agents, &self.targets, tick, now, self.timing.max_position_age) {
            Ok(w) => Arc::new(w),
            Err(decision::NoWorld::TargetUnknown(k)) => {
                let why = format!("target T{}'s position is unknown or too old: agents hold", k + 1);
                tracing::warn!(tick, "{why}");
                let line = DecisionLine { tick, t: self.t(now), linked: false, pairs_connected: 0.0, targets: None, agents: Vec::new(), fallbacks: 0, held_back: 0, skipped: Some(why) };
                self.write_decision(line);
                return Some(Taken { tick, linked: false, pairs_connected: 0.0 });
            }
        };
        let previous: Vec<Option<Point>> = self.agents.iter().map(|&v| self.vehicles[v].waypoint).collect();
        // A diagnostic switch (training/README, "Flight against the task model"): with
        // SWARMCTL_DECIDE_ON_WAYPOINTS=1 the policy decides on the grid the task model's
        // agents stand on, each agent at the waypoint it has (nearly) reached; the coverage
        // stays that of the measured positions. Off by default.
        let (seen, measured) = if std::env::var_os("SWARMCTL_DECIDE_ON_WAYPOINTS").is_some_and(|v| v == "1") {
            (Arc::new(decision::on_waypoints(&world, &previous, mission.task.step)), Some(world.clone()))
        } else {
            (world.clone(), None)
        };
        let mut p = Pending {
            tick,
            asked: std::time::Instant::now(),
            deadline_at: now + self.deadline,
            awaiting: Awaiting::Policy,
            world: world.clone(),
            previous,
            decisions: Vec::new(),
            graph: None,
            linked: None,
            fallback_asked: false,
            fallback: None,
        };
        p.fallback_asked = self.fallback.start(Job { tick, world: seen.clone(), graph: None, measured: measured.clone() });
        if !p.fallback_asked {
            tracing::debug!(tick, "the fallback is still computing an earlier decision: not asked for this one");
        }
        if self.primary.start(Job { tick, world: seen, graph: None, measured }) {
            self.pending = Some(p);
            return None;
        }
        let fault = match self.primary.lost() {
            Some(why) => PolicyFault::Failed(why.to_string()),
            None => {
                self.deadline_missed += 1;
                tracing::warn!(tick, "the policy is still computing an earlier decision: the fallback decides");
                PolicyFault::Deadline
            }
        };
        p.decisions = vec![Err(fault); p.world.agents.len()];
        self.fall_back(p, now)
    }

    /// The policy's answer (`None`: it panicked). A late answer (of a decision the fallback
    /// already took) is discarded.
    pub(super) fn on_answer(&mut self, answer: Option<Answer>, now: Instant) -> Option<Taken> {
        let Some(mut p) = self.pending.take_if(|p| p.awaiting == Awaiting::Policy && answer.as_ref().is_none_or(|a| a.tick == p.tick)) else {
            if let Some(a) = answer {
                tracing::debug!(tick = a.tick, "the late answer of decision {} discarded", a.tick);
            }
            return None;
        };
        match answer {
            Some(a) => {
                p.decisions = a.decisions;
                p.graph = Some(a.graph);
                p.linked = Some((a.linked, a.pairs_connected));
            }
            None => {
                let why = self.primary.lost().unwrap_or("the policy failed").to_string();
                tracing::warn!(tick = p.tick, "{why}: the fallback decides from now on");
                p.decisions = vec![Err(PolicyFault::Failed(why)); p.world.agents.len()];
            }
        }
        self.fall_back(p, now)
    }

    /// The pending decision's deadline passed: the policy's goes to the fallback; when the
    /// fallback's passes too, the agents it was computing for hold.
    pub(super) fn on_deadline(&mut self, now: Instant) -> Option<Taken> {
        let mut p = self.pending.take()?;
        match p.awaiting {
            Awaiting::Policy => {
                self.deadline_missed += 1;
                tracing::warn!(tick = p.tick, "the policy missed its deadline of {:.0} ms: the fallback decides", self.deadline.as_secs_f64() * 1e3);
                p.decisions = vec![Err(PolicyFault::Deadline); p.world.agents.len()];
                self.fall_back(p, now)
            }
            Awaiting::Fallback => {
                tracing::warn!(tick = p.tick, "the fallback missed its deadline too: the agents it decides for hold");
                Some(self.conclude(p, now))
            }
        }
    }

    /// Decision `p` with the policy's decisions in: taken at once when every active agent
    /// has a usable one or the fallback's answer is in; otherwise the fallback's answer is
    /// awaited (another half period at most), or, when the fallback is not computing this
    /// decision, the agents without a decision hold.
    fn fall_back(&mut self, mut p: Pending, now: Instant) -> Option<Taken> {
        let needs = p.decisions.iter().enumerate().any(|(i, d)| d.is_err() && p.world.active[i]);
        if !needs || p.fallback.is_some() {
            return Some(self.conclude(p, now));
        }
        if p.fallback_asked {
            p.awaiting = Awaiting::Fallback;
            p.deadline_at = now + self.deadline;
            self.pending = Some(p);
            return None;
        }
        let why = self.fallback.lost().unwrap_or("it was still computing an earlier decision");
        tracing::warn!(tick = p.tick, "the fallback has no answer ({why}): the agents without a decision hold");
        Some(self.conclude(p, now))
    }

    /// The fallback's answer (`None`: it panicked). Kept with its decision until the
    /// policy's answer (or deadline) says whether it is needed; taken at once when it was
    /// awaited. One for no decision pending (already taken) is discarded.
    pub(super) fn on_fallback_answer(&mut self, answer: Option<Answer>, now: Instant) -> Option<Taken> {
        let Some(p) = self.pending.as_mut().filter(|p| p.fallback_asked && answer.as_ref().is_none_or(|a| a.tick == p.tick)) else {
            if let Some(a) = answer {
                tracing::debug!(tick = a.tick, "the fallback's answer of decision {}, taken already, discarded", a.tick);
            }
            return None;
        };
        match answer {
            Some(a) => p.fallback = Some(a),
            None => {
                tracing::warn!(tick = p.tick, "the fallback panicked: agents without a decision hold from now on");
                p.fallback_asked = false;
            }
        }
        if p.awaiting == Awaiting::Fallback {
            let p = self.pending.take().expect("pending");
            return Some(self.conclude(p, now));
        }
        None
    }

    /// Takes decision `p`: the fallback's decisions for the agents without a usable one
    /// (holding when it gave none, as [`bridging::policy::WithFallback::repair`] does),
    /// waypoints, the decisions log, the view, and the position targets sent; waypoints that
    /// would break a band's separation are held back ([`separation`]).
    fn conclude(&mut self, mut p: Pending, now: Instant) -> Taken {
        let world = p.world.clone();
        let n = world.agents.len();
        let mut scratch = None;
        if let Some(a) = p.fallback.take() {
            if p.graph.is_none() {
                p.linked = Some((a.linked, a.pairs_connected));
                p.graph = Some(a.graph);
            }
            scratch = Some(a.decisions);
        }
        // Neither worker answered: the graph was never built, and it is not built here.
        let (linked, pairs_connected) = p.linked.unwrap_or((false, 0.0));
        let mut fell_back = Vec::new();
        for (i, d) in p.decisions.iter_mut().enumerate() {
            if let Err(fault) = d {
                if world.active[i] {
                    self.fallbacks.push((i, fault.clone()));
                    fell_back.push(i);
                }
                *d = match scratch.as_ref().and_then(|s| s.get(i)) {
                    Some(Ok(a)) => Ok(*a),
                    _ => Ok(Action::HOLD),
                };
            }
        }
        let mut actions: Vec<Action> = p.decisions.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
        let mission = &self.cfg.mission;
        let mut waypoints = decision::waypoints(&mission.task, &mission.geofence, &world, &p.previous, &actions);
        let held = match &self.separation {
            Some(sep) => {
                let holds = decision::waypoints(&mission.task, &mission.geofence, &world, &p.previous, &vec![Action::HOLD; n]);
                sep.hold_back(&holds, &mut waypoints)
            }
            None => Vec::new(),
        };
        for &i in &held {
            // The agent holds: that is the action it flies, and the one its neighbours see.
            actions[i] = Action::HOLD;
        }
        if !held.is_empty() {
            tracing::debug!(tick = p.tick, held = held.len(), "waypoints held back to keep the bands' horizontal separation");
        }
        self.held_back += held.len();
        let mut line = DecisionLine {
            tick: p.tick,
            t: self.t(now),
            linked,
            pairs_connected,
            targets: Some(world.targets.iter().map(|t| [t.x, t.y]).collect()),
            agents: Vec::with_capacity(n),
            fallbacks: fell_back.len(),
            held_back: held.len(),
            skipped: None,
        };
        for (i, &v) in self.agents.iter().enumerate() {
            let wp = waypoints[i];
            let veh = &mut self.vehicles[v];
            if let Some(next) = wp {
                veh.waypoint = Some(next);
                veh.last_action = actions[i];
                self.counters[v].relaying_decisions += 1;
            }
            let pos = world.agents[i];
            line.agents.push(AgentLine {
                sysid: veh.id.sysid,
                network: veh.id.network,
                active: world.active[i],
                phase: veh.phase.clone(),
                pos: [pos.x, pos.y],
                action: actions[i].index(),
                waypoint: wp.map(|w| [w.x, w.y]),
                fallback: fell_back.binary_search(&i).is_ok(),
                held_back: held.binary_search(&i).is_ok(),
            });
        }
        self.write_decision(line);
        self.trajectory.push((world.agents.clone(), world.targets.clone(), linked));
        self.send_waypoints();
        self.decision_latency.push(p.asked.elapsed());
        Taken { tick: p.tick, linked, pairs_connected }
    }
}

//! The decision step: the vehicles' freshest positions become the task's world, the policy
//! decides, and every relaying agent gets a waypoint one step away.
//!
//! [`plan_tick`] is the pure core (graph, policy with fallback, waypoints clamped to the
//! geofence); [`snapshot`] builds its input from the vehicle table, taking only agents that
//! are really relaying ([`Phase::Relaying`]: GUIDED, armed, airborne, position fresh) into
//! the graph, so the coverage counts only what really flew. In the controller the policy runs
//! off the event loop ([`super::worker`]); the hub then turns its actions into waypoints with
//! [`waypoints`], as [`plan_tick`] does in one call, and holds back the waypoints that would
//! break a band's horizontal separation ([`super::separation`]).
//!
//! The world always has the mission's K targets ([`World`]; K = 2 is the paper's task) and
//! the policy decides with [`bridging::Policy::decide`] (a policy written for two targets
//! refuses other counts, and the fallback decides). "Linked" means every target
//! joined to every other through relaying agents ([`bridging::Graph::targets_joined`]; at
//! K = 2 the T1-T2 path).

use super::vehicle::{Phase, Vehicle};
use bridging::policy::WithFallback;
use bridging::world::apply_action;
use bridging::{Action, Decision, Graph, Point, World};
use std::time::Duration;
use swarm_mission::Mission;
use tokio::time::Instant;

/// One decision, as pure computation: what the policy chose and where each agent goes.
#[derive(Debug, Clone, PartialEq)]
pub struct TickPlan {
    /// Whether every target was joined to every other on the positions the decision used.
    pub linked: bool,
    /// The share of target pairs connected (1 or 0 with two targets).
    pub pairs_connected: f64,
    pub actions: Vec<Action>,
    /// The next waypoint of each active agent (map coordinates, inside the geofence).
    pub waypoints: Vec<Option<Point>>,
}

/// The decision step of the control loop: graph, policy (with per-agent fallback; a policy
/// slower than `deadline` has all its decisions replaced), then waypoints one step away from
/// the previous waypoint (if the agent reached it) or from where the agent is, clamped to the
/// geofence.
pub fn plan_tick(
    task: &bridging::TaskConfig,
    fence: &swarm_mission::Geofence,
    world: &World,
    previous: &[Option<Point>],
    policy: &mut WithFallback,
    deadline: Duration,
) -> TickPlan {
    let n = world.agents.len();
    let graph = world.graph(task.comm_range);
    let (linked, pairs_connected) = joined(&graph, world);
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); n];
    let started = std::time::Instant::now();
    policy.primary.decide(task, world, &graph, &mut out);
    if started.elapsed() > deadline {
        out.fill(Err(bridging::PolicyFault::Deadline));
    }
    policy.repair(task, world, &graph, &mut out);
    let actions: Vec<Action> = out.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
    let waypoints = waypoints(task, fence, world, previous, &actions);
    TickPlan { linked, pairs_connected, actions, waypoints }
}

/// Whether every target of `world` is joined to every other in `graph`, and the share of
/// target pairs that are (the coverage's smoother twin).
pub fn joined(graph: &Graph, world: &World) -> (bool, f64) {
    graph.targets_joined(world.agents.len(), world.target_count())
}

/// The next waypoint of every active agent for `actions`: one step from the previous
/// waypoint (if the agent reached it) or from where the agent is, clamped to the geofence.
pub fn waypoints(task: &bridging::TaskConfig, fence: &swarm_mission::Geofence, world: &World, previous: &[Option<Point>], actions: &[Action]) -> Vec<Option<Point>> {
    (0..world.agents.len())
        .map(|i| {
            world.active[i].then(|| {
                let measured = world.agents[i];
                let base = match previous[i] {
                    Some(w) if w.dist(measured) < task.step / 2.0 => w,
                    _ => measured,
                };
                fence.clamp(apply_action(task, base, actions[i]))
            })
        })
        .collect()
}

/// `world` with each active agent that is within half a step of its previous waypoint placed
/// on it: the positions the task model's agents always have when they decide (every step
/// arrives exactly). An agent farther off keeps its measured position.
pub fn on_waypoints(world: &World, previous: &[Option<Point>], step: f64) -> World {
    let mut w = world.clone();
    for (i, p) in w.agents.iter_mut().enumerate() {
        if let Some(wp) = previous.get(i).copied().flatten().filter(|wp| world.active[i] && wp.dist(*p) < step / 2.0) {
            *p = wp;
        }
    }
    w
}

/// Why a decision could not be taken.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NoWorld {
    /// A target's position is unknown or older than the limit.
    TargetUnknown(usize),
}

/// The world the policy sees at `now`: agent `i` is the vehicle with role `Agent(i)`, target
/// `k` the vehicle `targets[k]`. Agents not relaying are inactive (out of the graph) and
/// placed at their start.
pub fn snapshot(mission: &Mission, vehicles: &[Vehicle], agents: &[usize], targets: &[usize], tick: usize, now: Instant, max_age: Duration) -> Result<World, NoWorld> {
    let fresh = |v: &Vehicle| -> Option<Point> {
        let (g, _, at) = v.tel.position?;
        (now.duration_since(at) <= max_age).then(|| mission.frame.geo_to_map(g).clamp_unit())
    };
    let n = agents.len();
    let mut world = World {
        agents: Vec::with_capacity(n),
        last_actions: Vec::with_capacity(n),
        active: Vec::with_capacity(n),
        targets: Vec::with_capacity(targets.len()),
        t: tick,
    };
    for (i, &v) in agents.iter().enumerate() {
        let veh = &vehicles[v];
        let pos = fresh(veh);
        world.active.push(pos.is_some() && veh.phase == Phase::Relaying);
        world.agents.push(pos.unwrap_or(mission.task.agent_starts[i]));
        world.last_actions.push(veh.last_action);
    }
    for (k, &v) in targets.iter().enumerate() {
        world.targets.push(fresh(&vehicles[v]).ok_or(NoWorld::TargetUnknown(k))?);
    }
    Ok(world)
}

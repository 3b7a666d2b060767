//! The decision step: the vehicles' freshest positions become the task's world, the policy
//! decides, and every relaying agent gets a waypoint one step away.
//!
//! [`plan_tick`] is the pure core (graph, policy with fallback, waypoints clamped to the
//! geofence); [`snapshot`] builds its input from the vehicle table, taking only agents that
//! are really relaying ([`Phase::Relaying`]: GUIDED, armed, airborne, position fresh) into
//! the graph, so the coverage counts only what really flew. In the controller the policy runs
//! off the event loop ([`super::worker`]); the hub then turns its actions into waypoints with
//! [`waypoints`], as [`plan_tick`] does in one call.

use super::vehicle::{Phase, Vehicle};
use bridging::env::apply_action;
use bridging::policy::WithFallback;
use bridging::{Action, Decision, Point, World};
use std::time::Duration;
use swarm_mission::Mission;
use tokio::time::Instant;

/// One decision, as pure computation: what the policy chose and where each agent goes.
#[derive(Debug, Clone, PartialEq)]
pub struct TickPlan {
    /// Whether T1 and T2 were linked on the positions the decision used.
    pub linked: bool,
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
    let linked = graph.connected(n, n + 1);
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); n];
    let started = std::time::Instant::now();
    policy.primary.decide(task, world, &graph, &mut out);
    if started.elapsed() > deadline {
        out.fill(Err(bridging::PolicyFault::Deadline));
    }
    policy.repair(task, world, &graph, &mut out);
    let actions: Vec<Action> = out.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
    let waypoints = waypoints(task, fence, world, previous, &actions);
    TickPlan { linked, actions, waypoints }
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

/// Why a decision could not be taken.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum NoWorld {
    /// A target's position is unknown or older than the limit.
    TargetUnknown(usize),
}

/// The world the policy sees at `now`: agent `i` is the vehicle with role `Agent(i)`.
/// Agents not relaying are inactive (out of the graph) and placed at their start.
pub fn snapshot(mission: &Mission, vehicles: &[Vehicle], agents: &[usize], targets: [usize; 2], tick: usize, now: Instant, max_age: Duration) -> Result<World, NoWorld> {
    let fresh = |v: &Vehicle| -> Option<Point> {
        let (g, _, at) = v.tel.position?;
        (now.duration_since(at) <= max_age).then(|| mission.frame.geo_to_map(g).clamp_unit())
    };
    let n = agents.len();
    let mut world = World {
        agents: Vec::with_capacity(n),
        last_actions: Vec::with_capacity(n),
        active: Vec::with_capacity(n),
        targets: [Point::default(); 2],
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
        world.targets[k] = fresh(&vehicles[v]).ok_or(NoWorld::TargetUnknown(k))?;
    }
    Ok(world)
}

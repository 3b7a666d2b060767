//! Coverage as the task model scores it, from positions heard or simulated: whether the
//! agents join the targets within the mission's radio range. The ground truth of `sim`
//! ([`crate::sim`]) and the monitor's coverage as heard ([`crate::agent::monitor`]) both
//! score through it.

use bridging::{Action, World};
use swarm_mission::{Geo, Mission};

/// Whether a path of agents joins the targets within the mission's radio range.
pub fn linked(m: &Mission, agents: &[Geo], targets: &[Geo]) -> bool {
    let at = |g: &Geo| m.frame.geo_to_map(*g).clamp_unit();
    let world = World {
        agents: agents.iter().map(at).collect(),
        last_actions: vec![Action::HOLD; agents.len()],
        active: vec![true; agents.len()],
        targets: targets.iter().map(at).collect(),
        t: 0,
    };
    world.graph(m.task.comm_range).targets_joined(agents.len(), targets.len()).0
}

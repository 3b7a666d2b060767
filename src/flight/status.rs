//! The live one-line status of a flight: decision tick, link state, coverage so far, and
//! each agent's state under the same names as the report and the summary. A vehicle is
//! named by [`short_id`]: its system id, prefixed by its network when that is not 0. Past
//! [`LISTED_AGENTS`] agents the line counts the agents in each state instead (a thousand
//! `sysid:state` words are neither readable nor cheap to rebuild on every tick of the event
//! loop).

use super::vehicle::Vehicle;

pub struct Snapshot<'a> {
    pub tick: usize,
    pub episode_steps: usize,
    /// Every target joined to every other at the last decision (T1 and T2 linked, with two).
    pub linked: Option<bool>,
    pub covered: usize,
    /// K, the number of targets.
    pub targets: usize,
    pub stage: &'a str,
}

/// The most agents the status line names one by one.
pub const LISTED_AGENTS: usize = 24;

pub fn line(s: &Snapshot<'_>, vehicles: &[Vehicle]) -> String {
    let mut out = format!("{} | tick {}/{}", s.stage, s.tick, s.episode_steps);
    if s.targets > 2 {
        let k = s.targets;
        match s.linked {
            Some(true) => out.push_str(&format!(" | T1-T{k} joined  ")),
            Some(false) => out.push_str(&format!(" | T1-T{k} unjoined")),
            None => out.push_str(&format!(" | T1-T{k} --      ")),
        }
    } else {
        match s.linked {
            Some(true) => out.push_str(" | T1-T2 linked  "),
            Some(false) => out.push_str(" | T1-T2 unlinked"),
            None => out.push_str(" | T1-T2 --      "),
        }
    }
    if s.tick > 0 {
        out.push_str(&format!(" | coverage {:.0}%", 100.0 * s.covered as f64 / s.tick as f64));
    }
    let agents = vehicles.iter().filter(|v| v.agent().is_some());
    if agents.clone().count() <= LISTED_AGENTS {
        for v in agents {
            out.push_str(&format!(" | {}:{}", short_id(v.id.network, v.id.sysid), v.phase));
        }
        return out;
    }
    // State names in the order they are first met, each with its count.
    let mut counts: Vec<(&'static str, usize)> = Vec::new();
    for v in agents {
        let name = v.phase.name();
        match counts.iter_mut().find(|(n, _)| *n == name) {
            Some((_, c)) => *c += 1,
            None => counts.push((name, 1)),
        }
    }
    for (name, c) in counts {
        out.push_str(&format!(" | {name} {c}"));
    }
    out
}

/// A vehicle's identity in one short word: `SYSID` on network 0, `NET.SYSID` elsewhere.
pub fn short_id(network: u16, sysid: u8) -> String {
    if network == 0 {
        sysid.to_string()
    } else {
        format!("{network}.{sysid}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flight::vehicle::{Phase, Role};
    use swarm_mission::VehicleId;
    use tokio::time::Instant;

    fn swarm(n: usize, relaying: usize) -> Vec<Vehicle> {
        let now = Instant::now();
        let mut vs: Vec<Vehicle> = (0..n)
            .map(|i| {
                let mut v = Vehicle::new(VehicleId { network: (i / 250) as u16, sysid: (i % 250 + 1) as u8 }, 0, Role::Agent(i), now);
                if i < relaying {
                    v.phase = Phase::Relaying;
                }
                v
            })
            .collect();
        vs.push(Vehicle::new(VehicleId { network: 4, sysid: 1 }, 0, Role::Target(0), now));
        vs
    }

    fn snap() -> Snapshot<'static> {
        Snapshot { tick: 0, episode_steps: 100, linked: None, covered: 0, targets: 2, stage: "episode" }
    }

    #[test]
    fn a_small_swarm_is_listed_agent_by_agent() {
        let line = line(&snap(), &swarm(3, 2));
        assert!(line.ends_with(" | 1:relaying | 2:relaying | 3:waiting"), "{line}");
    }

    #[test]
    fn a_large_swarm_is_counted_by_state() {
        let line = line(&snap(), &swarm(1000, 998));
        assert!(line.ends_with(" | relaying 998 | waiting 2"), "{line}");
        assert!(!line.contains("3.250"), "{line}");
    }
}

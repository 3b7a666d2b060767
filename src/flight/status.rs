//! The live one-line status of a flight: decision tick, link state, coverage so far, and
//! each agent's state under the same names as the report and the summary. A vehicle is
//! named by [`short_id`]: its system id, prefixed by its network when that is not 0.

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
    for v in vehicles.iter().filter(|v| v.agent().is_some()) {
        out.push_str(&format!(" | {}:{}", short_id(v.id.network, v.id.sysid), v.phase));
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

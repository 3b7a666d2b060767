//! The runtime shaping of one vehicle's link: the link faults of a [`FaultConfig`] that
//! select it (loss, latency, jitter, cuts), applied frame by frame in both directions. Each
//! direction draws from its own generator seeded by the run's seed and the vehicle's place,
//! so that the same run loses and delays the very same frames. The fault file itself is
//! read and checked in `file`; [`crate::world`] shapes the vehicles' MAVLink links with it,
//! [`crate::mesh`] the mesh radio.

use super::{us, FaultConfig};
use bridging::rng::{derive_seed, TaskRng};
use std::collections::VecDeque;
use swarm_mission::VehicleId;

/// The link faults of one vehicle, with its own seeded generators.
#[derive(Debug)]
pub struct LinkShaper {
    loss: f64,
    latency_us: u64,
    jitter_us: u64,
    cuts: Vec<(u64, u64)>,
    up: TaskRng,
    down: TaskRng,
}

/// Direction of a frame on a link.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// From the ground station to the vehicle.
    Uplink,
    /// From the vehicle to the ground station.
    Downlink,
}

impl LinkShaper {
    /// The faults of the vehicle at `place` with identity `id`; `None` when its link is
    /// perfect (the common, fast case).
    pub fn for_vehicle(cfg: &FaultConfig, id: VehicleId, place: usize, seed: u64) -> Option<LinkShaper> {
        let mut s = LinkShaper {
            loss: 0.0,
            latency_us: 0,
            jitter_us: 0,
            cuts: Vec::new(),
            up: TaskRng::new(derive_seed(seed, place as u64, 0x11)),
            down: TaskRng::new(derive_seed(seed, place as u64, 0x12)),
        };
        // Several matching entries compose: losses combine, delays add.
        let mut keep = 1.0;
        for l in cfg.links.iter().filter(|l| l.vehicles.matches(id)) {
            keep *= 1.0 - l.loss_pct / 100.0;
            s.latency_us += us(l.latency_ms / 1000.0);
            s.jitter_us += us(l.jitter_ms / 1000.0);
        }
        s.loss = 1.0 - keep;
        for c in cfg.cuts.iter().filter(|c| c.vehicles.matches(id)) {
            s.cuts.push((us(c.at_s), c.restore_s.map(us).unwrap_or(u64::MAX)));
        }
        let idle = s.loss == 0.0 && s.latency_us == 0 && s.jitter_us == 0 && s.cuts.is_empty();
        (!idle).then_some(s)
    }

    pub fn is_cut(&self, now_us: u64) -> bool {
        self.cuts.iter().any(|&(a, b)| now_us >= a && now_us < b)
    }

    /// Whether a frame sent at `now_us` gets through, and when it arrives.
    pub fn admit(&mut self, now_us: u64, dir: Direction) -> Option<u64> {
        if self.is_cut(now_us) {
            return None;
        }
        let rng = match dir {
            Direction::Uplink => &mut self.up,
            Direction::Downlink => &mut self.down,
        };
        if self.loss > 0.0 && rng.unit() < self.loss {
            return None;
        }
        let jitter = if self.jitter_us > 0 { (rng.unit() * self.jitter_us as f64) as u64 } else { 0 };
        Some(now_us + self.latency_us + jitter)
    }
}

/// Frames delayed on a link, ordered by release time (then arrival order): what a
/// [`LinkShaper`] delays waits here until the simulated clock reaches its release. The
/// vehicles' links in [`crate::world`], the mesh radios' inboxes in [`crate::mesh`].
#[derive(Debug)]
pub(crate) struct DelayLine<T> {
    items: VecDeque<(u64, T)>,
}

impl<T> Default for DelayLine<T> {
    fn default() -> Self {
        DelayLine { items: VecDeque::new() }
    }
}

impl<T> DelayLine<T> {
    pub(crate) fn push(&mut self, release: u64, item: T) {
        // Usually appended at the back; jitter may need an earlier slot.
        let at = self.items.iter().rposition(|(r, _)| *r <= release).map(|i| i + 1).unwrap_or(0);
        self.items.insert(at, (release, item));
    }

    /// Whether nothing waits.
    pub(crate) fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    pub(crate) fn pop_due(&mut self, now: u64) -> Option<T> {
        if self.items.front().is_some_and(|(r, _)| *r <= now) {
            self.items.pop_front().map(|(_, t)| t)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fault::{LinkCut, Selector};

    #[test]
    fn a_cut_link_passes_nothing_until_it_is_restored() {
        let cfg = FaultConfig {
            cuts: vec![LinkCut { vehicles: Selector::All, at_s: 1.0, restore_s: Some(2.0) }],
            ..Default::default()
        };
        let mut s = LinkShaper::for_vehicle(&cfg, VehicleId { network: 0, sysid: 1 }, 0, 0).unwrap();
        assert_eq!(s.admit(500_000, Direction::Downlink), Some(500_000));
        assert_eq!(s.admit(1_500_000, Direction::Downlink), None);
        assert_eq!(s.admit(2_000_000, Direction::Uplink), Some(2_000_000));
    }
}

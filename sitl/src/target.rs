//! The ground targets' trajectory: the task model's `U_T`, advanced once per decision
//! period, scaled onto the mission's map and interpolated in between.
//!
//! K targets (`task.target_count`, two in the paper's task): the model is
//! [`TargetMotionSpec::build`], the very one the task model's environment steps, so the
//! rovers drive the evaluation's trajectories.
//!
//! At decision `k` (time `k * period`) the targets are at the model's `P_k`; between two
//! decisions they drive in a straight line from `P_k` to `P_{k+1}` at constant speed, so
//! that telemetry at 10 Hz shows smooth motion while the decision-level positions are
//! exactly the model's. Normalized `(x, y)` maps to `x * size_east` metres east and
//! `y * size_north` metres north of the map origin (its south-west corner), then to WGS84
//! through [`MapFrame`]. Called by [`crate::world`].

use bridging::{Point, TargetMotion, TargetMotionSpec, TaskConfig};
use swarm_mission::{Geo, MapFrame};

pub struct TargetTrack {
    motion: Box<dyn TargetMotion>,
    map: MapFrame,
    period_us: u64,
    /// Index of the decision the targets last passed.
    k: usize,
    /// Every target's `P_k`, T1 first.
    at_k: Vec<Point>,
    at_next: Vec<Point>,
    /// Simulated time at which the track's clock reads 0 (`None`: not started, the targets
    /// are parked at `P_0`).
    origin_us: Option<u64>,
}

impl std::fmt::Debug for TargetTrack {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TargetTrack").field("k", &self.k).field("at_k", &self.at_k).finish()
    }
}

impl TargetTrack {
    pub fn new(spec: &TargetMotionSpec, task: &TaskConfig, seed: u64, map: MapFrame, period_us: u64) -> TargetTrack {
        let mut motion = spec.build(task, seed);
        let at_k = motion.initial();
        let at_next = motion.advance(0, &at_k);
        TargetTrack { motion, map, period_us: period_us.max(1), k: 0, at_k, at_next, origin_us: Some(0) }
    }

    /// The same track, parked at `P_0` until [`start`](Self::start).
    pub fn parked(mut self) -> TargetTrack {
        self.origin_us = None;
        self
    }

    /// Starts a parked track at simulated time `now_us` (no-op once started).
    pub fn start(&mut self, now_us: u64) {
        self.origin_us.get_or_insert(now_us);
    }

    pub fn is_started(&self) -> bool {
        self.origin_us.is_some()
    }

    /// The track's own clock at simulated time `now_us` (0 while parked).
    fn clock(&self, now_us: u64) -> u64 {
        self.origin_us.map_or(0, |o| now_us.saturating_sub(o))
    }

    /// The decision-level positions `P_k` of the decision last passed at `now_us`.
    pub fn decision_positions(&mut self, now_us: u64) -> (usize, Vec<Point>) {
        let now_us = self.clock(now_us);
        self.catch_up(now_us);
        (self.k, self.at_k.clone())
    }

    /// K, the number of targets the track drives.
    pub fn target_count(&self) -> usize {
        self.at_k.len()
    }

    fn catch_up(&mut self, now_us: u64) {
        while now_us >= (self.k as u64 + 1) * self.period_us {
            self.k += 1;
            let next = self.motion.advance(self.k, &self.at_next);
            self.at_k = std::mem::replace(&mut self.at_next, next);
        }
    }

    /// Interpolated normalized positions at `now_us`.
    pub fn normalized_at(&mut self, now_us: u64) -> Vec<Point> {
        let now_us = self.clock(now_us);
        self.catch_up(now_us);
        let f = (now_us - self.k as u64 * self.period_us) as f64 / self.period_us as f64;
        self.at_k.iter().zip(&self.at_next).map(|(a, b)| a.lerp(*b, f)).collect()
    }

    /// WGS84 positions (at the map origin's altitude) and NED velocities at `now_us`.
    pub fn at(&mut self, now_us: u64) -> Vec<(Geo, [f64; 3])> {
        let p = self.normalized_at(now_us);
        // Parked targets stand still.
        let per_s = if self.is_started() { 1e6 / self.period_us as f64 } else { 0.0 };
        let [e, n] = self.map.size_m;
        p.iter()
            .zip(self.at_k.iter().zip(&self.at_next))
            .map(|(&at, (&from, &to))| {
                let d = to - from;
                (self.map.map_to_geo(at, 0.0), [d.y * n * per_s, d.x * e * per_s, 0.0])
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn targets_pass_through_the_models_positions_at_each_decision_and_move_smoothly_between() {
        let task = TaskConfig::paper(3);
        let map = MapFrame::new(Geo { lat: -35.363261, lon: 149.165230, alt: 584.0 }, [300.0, 300.0]);
        let mut reference = TargetMotionSpec::RandomWalk.build(&task, 7);
        let mut p = reference.initial();
        let mut track = TargetTrack::new(&TargetMotionSpec::RandomWalk, &task, 7, map, 3_000_000);
        for k in 0..5usize {
            assert_eq!(track.normalized_at(k as u64 * 3_000_000), p);
            let half = track.normalized_at(k as u64 * 3_000_000 + 1_500_000);
            let next = reference.advance(k, &p);
            assert!((half[0].x - (p[0].x + next[0].x) / 2.0).abs() < 1e-12);
            p = next;
        }
    }
}

#[cfg(test)]
mod parked {
    use super::*;

    #[test]
    fn a_parked_track_holds_the_first_positions_until_started_then_runs_from_there() {
        let task = TaskConfig::paper(3);
        let map = MapFrame::new(Geo { lat: -35.363261, lon: 149.165230, alt: 584.0 }, [300.0, 300.0]);
        let mut reference = TargetMotionSpec::RandomWalk.build(&task, 7);
        let p0 = reference.initial();
        let mut track = TargetTrack::new(&TargetMotionSpec::RandomWalk, &task, 7, map, 3_000_000).parked();
        for t in [0, 1_000_000, 60_000_000] {
            assert_eq!(track.normalized_at(t), p0);
            assert!(track.at(t).iter().all(|(_, v)| v == &[0.0, 0.0, 0.0]), "parked targets stand still");
        }
        let t0 = 53_470_000;
        track.start(t0);
        track.start(t0 + 1); // a second first waypoint changes nothing
        let mut p = p0;
        for k in 0..5usize {
            assert_eq!(track.decision_positions(t0 + k as u64 * 3_000_000), (k, p.clone()));
            p = reference.advance(k, &p);
        }
    }
}

#[cfg(test)]
mod k_targets {
    use super::*;

    #[test]
    fn a_track_of_k_targets_passes_through_every_targets_model_position() {
        let task = TaskConfig::paper_with_targets(6, 4);
        let map = MapFrame::new(Geo { lat: -35.363261, lon: 149.165230, alt: 584.0 }, [300.0, 300.0]);
        let mut reference = TargetMotionSpec::RandomWalk.build(&task, 3);
        let mut p = reference.initial();
        let mut track = TargetTrack::new(&TargetMotionSpec::RandomWalk, &task, 3, map, 1_000_000);
        assert_eq!(track.target_count(), 4);
        for k in 0..5usize {
            assert_eq!(track.decision_positions(k as u64 * 1_000_000), (k, p.clone()));
            assert_eq!(track.at(k as u64 * 1_000_000).len(), 4);
            p = reference.advance(k, &p);
        }
    }
}

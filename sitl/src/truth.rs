//! Ground truth: where every vehicle really is, sampled on the simulated clock.
//!
//! What the controllers believe is what their links told them; a run that has no ground
//! station (`swarmctl sim --onboard`) scores coverage from this instead: every vehicle's true
//! position and whether it is relaying (a copter in GUIDED, armed, off the ground), one
//! sample per period of simulated time. Asked for with [`crate::Sitl::record_truth`].

use crate::mode::CopterMode;
use crate::world::World;
use swarm_mission::Geo;

/// One vehicle in a sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TruthVehicle {
    pub geo: Geo,
    /// A copter in GUIDED, armed and airborne.
    pub relaying: bool,
}

/// Every vehicle at one instant, in place order.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthSample {
    pub t_us: u64,
    pub vehicles: Vec<TruthVehicle>,
}

/// Samples every `period_us` of simulated time.
#[derive(Debug, Clone)]
pub struct TruthRecorder {
    period_us: u64,
    next_us: u64,
    pub samples: Vec<TruthSample>,
}

/// At most this many samples are kept (a day at 1 Hz): a longer run keeps its first ones.
pub const MAX_TRUTH_SAMPLES: usize = 86_400;

impl TruthRecorder {
    pub fn new(period_us: u64) -> TruthRecorder {
        TruthRecorder {
            period_us: period_us.max(1),
            next_us: 0,
            samples: Vec::new(),
        }
    }

    /// Takes a sample if one is due at the world's time.
    pub fn observe(&mut self, world: &World) {
        let now = world.now_us();
        if now < self.next_us || self.samples.len() >= MAX_TRUTH_SAMPLES {
            return;
        }
        self.next_us = now - now % self.period_us + self.period_us;
        let vehicles = world
            .vehicles()
            .map(|v| TruthVehicle {
                geo: v.geo(),
                relaying: v.copter_mode() == Some(CopterMode::Guided)
                    && v.is_armed()
                    && !v.is_landed(),
            })
            .collect();
        self.samples.push(TruthSample {
            t_us: now,
            vehicles,
        });
    }
}

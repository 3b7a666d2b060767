//! Seeded randomness with arithmetic this crate owns.
//!
//! `rand`'s distributions may change their sampling algorithm between versions; a scenario
//! must not. So the task model draws raw words from ChaCha8 (a stable, specified stream) and
//! turns them into integers and floats here, with rejection sampling for unbiased ranges.

use rand_chacha::ChaCha8Rng;
use rand_core::{Rng, SeedableRng};

/// The generator behind every random choice of the task model.
#[derive(Debug, Clone)]
pub struct TaskRng(ChaCha8Rng);

impl TaskRng {
    pub fn new(seed: u64) -> Self {
        TaskRng(ChaCha8Rng::seed_from_u64(seed))
    }

    /// Uniform integer in `0..n` (`n > 0`), unbiased.
    pub fn below(&mut self, n: u32) -> u32 {
        assert!(n > 0, "below(0)");
        let zone = u32::MAX - (u32::MAX % n);
        loop {
            let v = self.0.next_u32();
            if v < zone {
                return v % n;
            }
        }
    }

    /// Uniform float in `[0, 1)` with 53 random bits.
    pub fn unit(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// SplitMix64: derives independent seeds (per scenario, per purpose) from one user seed.
pub fn derive_seed(seed: u64, index: u64, purpose: u64) -> u64 {
    let mut z = seed
        ^ index.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ purpose.wrapping_mul(0xD1B5_4A32_D192_ED03);
    for _ in 0..2 {
        z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut x = z;
        x = (x ^ (x >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        x = (x ^ (x >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z = x ^ (x >> 31);
    }
    z
}

/// Seed purposes, so that the targets and a random policy never share a stream.
pub mod purpose {
    pub const TARGETS: u64 = 1;
    pub const POLICY: u64 = 2;
}

//! The run's latency figures for the report: how long decisions took, and how long a frame
//! waited between its arrival at a link and its handling by the hub (the event loop's lag).
//!
//! Decisions are few (one per period), so their latencies are kept exactly. Frames are many
//! (about 17 per vehicle per second), so their lags go into a [`Histogram`] of fixed size with
//! logarithmic buckets (under 2.4 % wide): a quantile read from it is the upper edge of its
//! bucket, never below the true value. The maximum is kept exactly in both.

use serde::Serialize;
use std::time::Duration;

/// Quantiles of a latency, in milliseconds, as `report.json` records them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyMs {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
    /// How many latencies were measured.
    pub samples: u64,
}

/// The `q` quantile (nearest rank) of `samples`, exactly; `None` when there are none.
pub fn exact(samples: &[Duration]) -> Option<LatencyMs> {
    if samples.is_empty() {
        return None;
    }
    let mut s = samples.to_vec();
    s.sort();
    let at = |q: f64| ms(s[rank(q, s.len() as u64) as usize - 1]);
    Some(LatencyMs { p50: at(0.5), p99: at(0.99), max: ms(s[s.len() - 1]), samples: s.len() as u64 })
}

fn ms(d: Duration) -> f64 {
    d.as_secs_f64() * 1e3
}

/// The nearest rank (1-based) of quantile `q` among `n` samples.
fn rank(q: f64, n: u64) -> u64 {
    ((q * n as f64).ceil() as u64).clamp(1, n)
}

/// Buckets per decade of microseconds.
const PER_DECADE: f64 = 100.0;
/// From 1 µs to 1000 s: nine decades.
const BUCKETS: usize = 9 * PER_DECADE as usize + 1;

/// A latency histogram of fixed size: bucket `b` holds latencies up to `10^(b / 100)` µs.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Vec<u64>,
    n: u64,
    max: Duration,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram { counts: vec![0; BUCKETS], n: 0, max: Duration::ZERO }
    }
}

impl Histogram {
    pub fn record(&mut self, d: Duration) {
        let us = d.as_secs_f64() * 1e6;
        let b = if us <= 1.0 { 0 } else { ((us.log10() * PER_DECADE).ceil() as usize).min(BUCKETS - 1) };
        self.counts[b] += 1;
        self.n += 1;
        self.max = self.max.max(d);
    }

    pub fn len(&self) -> u64 {
        self.n
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    /// The upper edge of the bucket holding quantile `q`, in ms (at most the maximum).
    fn quantile_ms(&self, q: f64) -> f64 {
        let want = rank(q, self.n);
        let mut seen = 0;
        for (b, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= want {
                let edge_us = 10f64.powf(b as f64 / PER_DECADE);
                return (edge_us / 1e3).min(ms(self.max));
            }
        }
        ms(self.max)
    }

    /// p50, p99 and max; `None` when nothing was recorded.
    pub fn summary(&self) -> Option<LatencyMs> {
        (self.n > 0).then(|| LatencyMs { p50: self.quantile_ms(0.5), p99: self.quantile_ms(0.99), max: ms(self.max), samples: self.n })
    }
}

/// How long the event loop's handlers held it, by what woke it. While a handler runs, frames
/// wait: the lag's tail is what these hold the loop for.
#[derive(Debug, Clone, Default)]
pub struct Busy {
    /// Handling one batch of frames (at most [`super::FRAME_BATCH`]).
    pub frames: Histogram,
    /// A supervisor tick: commands, supervision, heartbeats, the status line, and a decision
    /// asked (the world's snapshot).
    pub ticks: Histogram,
    /// Taking a decision's answer, or its deadline: waypoints, the decisions log, the
    /// position targets queued.
    pub decisions: Histogram,
    /// Encoding and queuing a slice of the position targets (at most
    /// [`super::POSITION_TARGETS_PER_WAKE`]).
    pub sends: Histogram,
}

/// [`Busy`] as `report.json` records it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct BusyMs {
    pub frames: Option<LatencyMs>,
    pub ticks: Option<LatencyMs>,
    pub decisions: Option<LatencyMs>,
    pub sends: Option<LatencyMs>,
}

impl Busy {
    /// `None` when the loop handled nothing.
    pub fn summary(&self) -> Option<BusyMs> {
        let s = BusyMs { frames: self.frames.summary(), ticks: self.ticks.summary(), decisions: self.decisions.summary(), sends: self.sends.summary() };
        (s.frames.is_some() || s.ticks.is_some() || s.decisions.is_some() || s.sends.is_some()).then_some(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_quantiles_are_nearest_ranks() {
        let s: Vec<Duration> = (1..=100).map(Duration::from_millis).collect();
        let l = exact(&s).unwrap();
        assert_eq!((l.p50, l.p99, l.max, l.samples), (50.0, 99.0, 100.0, 100));
        assert_eq!(exact(&[]), None);
    }

    #[test]
    fn histogram_quantiles_are_within_a_bucket_above_the_truth() {
        let mut h = Histogram::default();
        for us in 1..=10_000u64 {
            h.record(Duration::from_micros(us));
        }
        let l = h.summary().unwrap();
        assert!(l.p50 >= 5.0 && l.p50 <= 5.0 * 1.024, "{l:?}");
        assert!(l.p99 >= 9.9 && l.p99 <= 10.0, "{l:?}");
        assert_eq!(l.max, 10.0);
        assert_eq!(l.samples, 10_000);
        assert_eq!(Histogram::default().summary(), None);
    }

    #[test]
    fn latencies_past_the_last_bucket_are_capped_by_the_exact_maximum() {
        let mut h = Histogram::default();
        h.record(Duration::from_secs(5000));
        h.record(Duration::ZERO);
        let l = h.summary().unwrap();
        assert_eq!(l.max, 5_000_000.0);
        assert!(l.p99 <= l.max);
        assert_eq!(l.p50, 0.001);
    }
}

//! Where an unheard target is: a grid filter over the map that follows the task's target walk
//! and what the swarm did not hear.
//!
//! Onboard, an agent knows a ground radio's position only from its beacons, first-hand or
//! relayed (or the operator's briefing). While no agent hears a radio, the last position gets
//! older, and the target walks on: the ground station, which reads every radio's telemetry,
//! never has this problem. Flown in lockstep, a briefed swarm spent up to 43 periods
//! bridging to where a radio had stood at launch (BENCHMARKS.md, "Where the onboard swarm
//! loses").
//!
//! [`TargetFilter`] keeps a probability for every cell of a grid at the task's step over the
//! unit map, and at every period that passes without news of the target:
//!
//! * *walks*: each cell's mass spreads equally over the moves of the task model's random walk
//!   ([`bridging::targets`]: one step in one of the eight directions, staying on the map);
//! * *listens*: the cells within radio range of an agent this agent knows the position of
//!   (itself and the agents it heard) keep only [`MISSED_BEACON`] of their mass: a target
//!   there would most likely have been heard;
//! * *keeps its partner*: with the partner target's position known, the cells outside the
//!   walk's separation band (`target_min_sep..=target_max_sep` from it) keep
//!   [`OUT_OF_BAND`] of theirs.
//!
//! A beacon newer than the filter's anchor (heard, relayed or briefed) resets it to that
//! position. [`TargetFilter::estimate`] is the point the agent then believes: the cell whose
//! [`ESTIMATE_RADIUS`] holds the most mass (ties: the one nearest the last position heard).
//! With nothing heard against it, that is the last position itself (the walk spreads evenly
//! around it); it moves only where the silence says the target is not.
//!
//! Pure and deterministic (f64 arithmetic in a fixed order): every agent with the same news
//! believes the same point, and lockstep flights replay exactly.

use bridging::Point;

/// The share of a cell's mass kept when an agent within radio range of it heard no beacon
/// in a period: with four beacons a period all are lost 0.8 % of the time at 30 % mesh loss,
/// and relays, bursts of loss and the target's own walk in and out of range make it likelier.
pub const MISSED_BEACON: f64 = 0.1;
/// The share kept by a cell outside the separation band from the partner target (the walk
/// never goes there, but the partner's position may itself be old).
pub const OUT_OF_BAND: f64 = 0.01;
/// The radius, as a share of the radio range, within which [`TargetFilter::estimate`] sums
/// the mass: the chain's end agent hears what is within range of it.
pub const ESTIMATE_RADIUS: f64 = 0.5;

/// Periods without news in which the last news is still believed as it is: a radio in range
/// whose two beacons of a period were both lost is most likely still where it was.
pub const HOLD_PERIODS: u32 = 2;

/// The believed point stays where it was (within two steps) while the mass around it is at
/// least this share of the best.
pub const KEEP_SHARE: f64 = 0.5;

/// The task's geometry the filter needs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackGeometry {
    /// How far a target walks in a period (map units), the grid's cell.
    pub step: f64,
    /// Radio range (map units).
    pub range: f64,
    /// The walk's separation from the partner target: at least / at most.
    pub min_sep: f64,
    pub max_sep: f64,
}

#[derive(Debug, Clone)]
pub struct TargetFilter {
    g: TrackGeometry,
    /// Cells per side: the centres are `0, step, 2 step, ...` up to 1.
    side: usize,
    p: Vec<f64>,
    /// The last position heard (or briefed), and the periods walked since.
    last: Point,
    walked: u32,
    /// The point believed since the last period ([`TargetFilter::estimate`]).
    believed: Point,
}

impl TargetFilter {
    /// Starts at `at`, as of now.
    pub fn new(g: TrackGeometry, at: Point) -> TargetFilter {
        let side = ((1.0 / g.step).round() as usize).max(1) + 1;
        let mut f = TargetFilter { g, side, p: vec![0.0; side * side], last: at, walked: 0, believed: at };
        f.reset(at);
        f
    }

    /// News of the target: it stood at `at` (map) a moment ago.
    pub fn reset(&mut self, at: Point) {
        self.p.iter_mut().for_each(|v| *v = 0.0);
        let c = self.cell_of(at);
        self.p[c] = 1.0;
        self.last = at;
        self.walked = 0;
        self.believed = at;
    }

    /// Periods walked since the last news.
    pub fn walked(&self) -> u32 {
        self.walked
    }

    fn centre(&self, c: usize) -> Point {
        Point::new((c % self.side) as f64 * self.g.step, (c / self.side) as f64 * self.g.step).clamp_unit()
    }

    fn cell_of(&self, at: Point) -> usize {
        let i = |v: f64| ((v.clamp(0.0, 1.0) / self.g.step).round() as usize).min(self.side - 1);
        i(at.y) * self.side + i(at.x)
    }

    /// One period without news: the walk, then what the swarm did not hear at `listeners`
    /// (map positions), then the band around the partner target when its position is known.
    pub fn period(&mut self, listeners: &[Point], partner: Option<Point>) {
        let n = self.side as i64;
        let mut next = vec![0.0; self.p.len()];
        for (c, &m) in self.p.iter().enumerate() {
            if m == 0.0 {
                continue;
            }
            let (x, y) = ((c as i64) % n, (c as i64) / n);
            // The walk's moves from this cell that stay on the map (no allocation: this runs
            // for every cell of two filters every period).
            let mut moves = [0usize; 8];
            let mut count = 0;
            for (dx, dy) in (-1..=1).flat_map(|dy| (-1..=1).map(move |dx| (dx, dy))).filter(|&d| d != (0, 0)) {
                let (u, v) = (x + dx, y + dy);
                if u >= 0 && u < n && v >= 0 && v < n {
                    moves[count] = (v * n + u) as usize;
                    count += 1;
                }
            }
            if count == 0 {
                next[c] += m;
                continue;
            }
            let share = m / count as f64;
            for &d in &moves[..count] {
                next[d] += share;
            }
        }
        for (c, v) in next.iter_mut().enumerate() {
            if *v == 0.0 {
                continue;
            }
            let at = self.centre(c);
            if listeners.iter().any(|l| l.dist(at) <= self.g.range) {
                *v *= MISSED_BEACON;
            }
            if let Some(q) = partner {
                let d = q.dist(at);
                if d < self.g.min_sep || d > self.g.max_sep {
                    *v *= OUT_OF_BAND;
                }
            }
        }
        let total: f64 = next.iter().sum();
        if total > 0.0 && total.is_finite() {
            next.iter_mut().for_each(|v| *v /= total);
            self.p = next;
        }
        self.walked += 1;
        if self.walked >= HOLD_PERIODS {
            self.believed = self.choose();
        }
    }

    /// The point believed: the last news itself for [`HOLD_PERIODS`] without any, then the
    /// cell whose neighbourhood of [`ESTIMATE_RADIUS`] times the radio range holds the most
    /// mass, kept near the point believed the period before while its neighbourhood holds at
    /// least [`KEEP_SHARE`] of that (so the swarm searches one place until the silence there
    /// rules it out, instead of swinging between two).
    pub fn estimate(&self) -> Point {
        self.believed
    }

    /// The mass within the estimate's radius of each cell.
    fn disc_mass(&self) -> Vec<f64> {
        let r = ESTIMATE_RADIUS * self.g.range;
        let reach = (r / self.g.step).floor() as i64;
        let n = self.side as i64;
        (0..self.p.len())
            .map(|c| {
                let (x, y) = ((c as i64) % n, (c as i64) / n);
                let at = self.centre(c);
                let mut sum = 0.0;
                for v in (y - reach).max(0)..=(y + reach).min(n - 1) {
                    for u in (x - reach).max(0)..=(x + reach).min(n - 1) {
                        let d = (v * n + u) as usize;
                        if self.p[d] > 0.0 && self.centre(d).dist(at) <= r {
                            sum += self.p[d];
                        }
                    }
                }
                sum
            })
            .collect()
    }

    fn choose(&self) -> Point {
        let mass = self.disc_mass();
        // The best cell of `cells` by mass; within a part in 1e9, the one nearest `near`.
        let best = |cells: &mut dyn Iterator<Item = usize>, near: Point| {
            let mut out: Option<(f64, f64, usize)> = None;
            for c in cells {
                let (m, d) = (mass[c], self.centre(c).dist(near));
                let better = match out {
                    None => true,
                    Some((s, e, _)) => m > s * (1.0 + 1e-9) || (m >= s * (1.0 - 1e-9) && d < e),
                };
                if better {
                    out = Some((m, d, c));
                }
            }
            out
        };
        let Some((top, _, anywhere)) = best(&mut (0..self.p.len()), self.last) else { return self.last };
        let prev = self.believed;
        let around = best(&mut (0..self.p.len()).filter(|&c| self.centre(c).dist(prev) <= 2.0 * self.g.step + 1e-9), prev);
        match around {
            Some((m, _, c)) if m >= KEEP_SHARE * top => self.centre(c),
            _ => self.centre(anywhere),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: TrackGeometry = TrackGeometry { step: 0.05, range: 0.25, min_sep: 0.5, max_sep: 0.7 };

    #[test]
    fn with_nothing_heard_against_it_the_last_position_stays_believed() {
        let at = Point::new(0.5, 0.5);
        let mut f = TargetFilter::new(G, at);
        assert_eq!(f.estimate(), at);
        for _ in 0..6 {
            f.period(&[], None);
            assert!(f.estimate().dist(at) < 1e-9, "{:?}", f.estimate());
        }
        let total: f64 = f.p.iter().sum();
        assert!((total - 1.0).abs() < 1e-9);
    }

    #[test]
    fn the_silence_of_an_agent_standing_there_moves_the_belief_away_from_it() {
        // Briefed at (0.66, 0.44); an agent at (0.6, 0.37) hears nothing for ten periods:
        // the target is not within range of it, so it is further out, on the far side.
        let last = Point::new(0.65, 0.45);
        let me = Point::new(0.6, 0.37);
        let mut f = TargetFilter::new(G, last);
        for _ in 0..10 {
            f.period(&[me], None);
        }
        let e = f.estimate();
        assert!(e.dist(me) > G.range, "believed at {e:?}, within range of the agent that heard nothing");
        assert!(e.x > last.x && e.y > last.y, "{e:?}: on the far side of the last position from the agent");
    }

    #[test]
    fn the_partner_keeps_the_belief_in_the_walks_separation_band() {
        // Briefed far from where the partner now is: the belief comes back into its band.
        let last = Point::new(0.35, 1.0);
        let partner = Point::new(0.4, 0.2);
        let mut f = TargetFilter::new(G, last);
        for _ in 0..8 {
            f.period(&[], Some(partner));
        }
        let d = f.estimate().dist(partner);
        assert!((G.min_sep..=G.max_sep + G.step).contains(&d), "{:?} is {d} from the partner", f.estimate());
    }

    #[test]
    fn news_resets_it() {
        let mut f = TargetFilter::new(G, Point::new(0.2, 0.2));
        for _ in 0..5 {
            f.period(&[Point::new(0.2, 0.2)], None);
        }
        assert_eq!(f.walked(), 5);
        let at = Point::new(0.8, 0.3);
        f.reset(at);
        assert_eq!((f.walked(), f.estimate()), (0, at));
    }
}

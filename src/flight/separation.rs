//! Horizontal separation within an altitude band, kept when actions become waypoints.
//!
//! A mission with `bands:` lets several agents fly at one altitude as long as they stay
//! horizontally apart (`bands.min_horizontal_separation_m`). The policy does not know about
//! bands, so the hub checks every decision's waypoints here before sending them: a waypoint
//! that would bring an agent closer than the separation to another agent of its band, and
//! closer than it would be if the agent held, is **held back**: the agent holds (its waypoint
//! is where a hold action puts it) and the hub counts it (`waypoints_held_back` in the
//! report). Agents of different bands, or agents with their own layer (no band), never
//! constrain each other; agents out of the graph (no waypoint) are not known where they are
//! and are not checked.
//!
//! The check is between the points the agents are sent to (each agent's final waypoint, or
//! its hold point while it is still to be decided), not along the paths between: the agents
//! are decided one after the other in agent order, each against the others' latest points,
//! so the waypoints sent are pairwise at least the separation apart, except for pairs that
//! already were closer and that a move does not bring closer still (agents that start too
//! close may move apart). A spatial grid of cells of the separation's side keeps this
//! O(N·k) for N agents with k band-neighbours each. Pure: called by the hub in [`super`]
//! after [`super::decision::waypoints`].

use bridging::Point;
use std::collections::HashMap;
use swarm_mission::Mission;

/// The bands of a mission's agents and the distance to keep, in map coordinates scaled to
/// metres.
#[derive(Debug, Clone)]
pub struct Separation {
    /// Each agent's band; `None`: its own layer, never constrained.
    band_of: Vec<Option<usize>>,
    /// Metres.
    min_m: f64,
    /// The map's east and north extent, metres (normalized coordinates to metres).
    size_m: [f64; 2],
}

impl Separation {
    /// The mission's separation, or `None` when it has no bands (every agent its own layer).
    pub fn of(mission: &Mission) -> Option<Separation> {
        let bands = mission.bands.as_ref()?;
        Some(Separation::new(mission.agents.iter().map(|a| a.band).collect(), bands.min_horizontal_separation_m, mission.frame.size_m))
    }

    pub fn new(band_of: Vec<Option<usize>>, min_m: f64, size_m: [f64; 2]) -> Separation {
        Separation { band_of, min_m, size_m }
    }

    fn metres(&self, p: Point) -> (f64, f64) {
        (p.x * self.size_m[0], p.y * self.size_m[1])
    }

    fn dist_m(&self, a: Point, b: Point) -> f64 {
        let (ax, ay) = self.metres(a);
        let (bx, by) = self.metres(b);
        (ax - bx).hypot(ay - by)
    }

    fn cell(&self, band: usize, p: Point) -> (usize, i64, i64) {
        let (x, y) = self.metres(p);
        (band, (x / self.min_m).floor() as i64, (y / self.min_m).floor() as i64)
    }

    /// Holds back the waypoints that would break the separation (module docs): `waypoints[i]`
    /// becomes `holds[i]` for each agent `i` held back. `holds[i]` is where agent `i` goes if
    /// it holds (`None` for an agent out of the graph, as in `waypoints`). Returns the agents
    /// held back, in order.
    pub fn hold_back(&self, holds: &[Option<Point>], waypoints: &mut [Option<Point>]) -> Vec<usize> {
        let mut held = Vec::new();
        if !(self.min_m.is_finite() && self.min_m > 0.0) {
            return held;
        }
        let band = |i: usize| self.band_of.get(i).copied().flatten();
        // Each banded agent's latest point: its hold point until it is decided.
        let mut claim: Vec<Option<Point>> = holds.iter().enumerate().map(|(i, h)| h.filter(|p| p.is_finite() && band(i).is_some())).collect();
        let mut grid: HashMap<(usize, i64, i64), Vec<usize>> = HashMap::new();
        for (i, c) in claim.iter().enumerate() {
            if let (Some(p), Some(b)) = (c, band(i)) {
                grid.entry(self.cell(b, *p)).or_default().push(i);
            }
        }
        for i in 0..waypoints.len().min(claim.len()) {
            let (Some(b), Some(hold), Some(want)) = (band(i), claim[i], waypoints[i]) else { continue };
            if want == hold || !want.is_finite() {
                continue;
            }
            let (_, cx, cy) = self.cell(b, want);
            let mut breaks = false;
            'cells: for dx in -1..=1 {
                for dy in -1..=1 {
                    for &j in grid.get(&(b, cx + dx, cy + dy)).map(Vec::as_slice).unwrap_or(&[]) {
                        let Some(other) = claim[j].filter(|_| j != i) else { continue };
                        let d = self.dist_m(want, other);
                        if d < self.min_m && d < self.dist_m(hold, other) {
                            breaks = true;
                            break 'cells;
                        }
                    }
                }
            }
            if breaks {
                waypoints[i] = Some(hold);
                held.push(i);
                continue;
            }
            let (from, to) = (self.cell(b, hold), self.cell(b, want));
            if from != to {
                if let Some(list) = grid.get_mut(&from) {
                    list.retain(|&j| j != i);
                }
                grid.entry(to).or_default().push(i);
            }
            claim[i] = Some(want);
        }
        held
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 100 m x 100 m map: 0.01 is one metre.
    fn sep(bands: Vec<Option<usize>>) -> Separation {
        Separation::new(bands, 10.0, [100.0, 100.0])
    }

    fn p(x_m: f64, y_m: f64) -> Option<Point> {
        Some(Point::new(x_m / 100.0, y_m / 100.0))
    }

    fn near(a: Option<Point>, b: Option<Point>) -> bool {
        match (a, b) {
            (Some(a), Some(b)) => a.dist(b) < 1e-12,
            _ => a.is_none() && b.is_none(),
        }
    }

    #[test]
    fn a_waypoint_that_brings_two_agents_of_one_band_too_close_is_held_back() {
        let s = sep(vec![Some(0), Some(0)]);
        let holds = [p(20.0, 50.0), p(40.0, 50.0)];
        // Agent 0 would move to 8 m from agent 1 (which holds).
        let mut wps = [p(32.0, 50.0), p(40.0, 50.0)];
        assert_eq!(s.hold_back(&holds, &mut wps), vec![0]);
        assert!(near(wps[0], holds[0]) && near(wps[1], holds[1]));
    }

    #[test]
    fn agents_of_different_bands_or_without_a_band_are_not_constrained() {
        let s = sep(vec![Some(0), Some(1), None]);
        let holds = [p(20.0, 50.0), p(40.0, 50.0), p(60.0, 50.0)];
        let mut wps = [p(39.0, 50.0), p(59.0, 50.0), p(41.0, 50.0)];
        let want = wps;
        assert!(s.hold_back(&holds, &mut wps).is_empty());
        assert!(wps.iter().zip(&want).all(|(a, b)| near(*a, *b)));
    }

    #[test]
    fn an_agent_checks_against_where_the_agents_before_it_were_sent() {
        let s = sep(vec![Some(0), Some(0)]);
        let holds = [p(20.0, 50.0), p(50.0, 50.0)];
        // Agent 0 moves to 30 m (22 m from agent 1's hold point: fine); agent 1 would then come
        // to 5 m of agent 0's new waypoint, though 15 m from where agent 0 was.
        let mut wps = [p(30.0, 50.0), p(35.0, 50.0)];
        assert_eq!(s.hold_back(&holds, &mut wps), vec![1]);
        assert!(near(wps[0], p(30.0, 50.0)) && near(wps[1], holds[1]));
    }

    #[test]
    fn agents_already_too_close_may_move_apart() {
        let s = sep(vec![Some(0), Some(0)]);
        let holds = [p(20.0, 50.0), p(25.0, 50.0)];
        let mut wps = [p(17.0, 50.0), p(28.0, 50.0)];
        assert!(s.hold_back(&holds, &mut wps).is_empty(), "moving apart is never held back");
        let mut closer = [p(22.0, 50.0), p(25.0, 50.0)];
        assert_eq!(s.hold_back(&holds, &mut closer), vec![0]);
    }

    #[test]
    fn the_waypoints_sent_keep_the_separation_across_a_crowded_band() {
        // 60 agents of one band on a 6 x 10 lattice 12 m apart, each sent 5 m in a direction
        // drawn from its index: no two waypoints end closer than 10 m unless they were already.
        let n = 60;
        let s = Separation::new(vec![Some(0); n], 10.0, [200.0, 200.0]);
        let holds: Vec<Option<Point>> = (0..n).map(|i| Some(Point::new((20.0 + 12.0 * (i % 6) as f64) / 200.0, (20.0 + 12.0 * (i / 6) as f64) / 200.0))).collect();
        let mut wps: Vec<Option<Point>> = holds
            .iter()
            .enumerate()
            .map(|(i, h)| {
                let a = i as f64 * 2.399;
                h.map(|h| Point::new(h.x + 5.0 * a.cos() / 200.0, h.y + 5.0 * a.sin() / 200.0))
            })
            .collect();
        let held = s.hold_back(&holds, &mut wps);
        assert!(!held.is_empty() && held.len() < n, "some but not all held back: {}", held.len());
        for i in 0..n {
            for j in i + 1..n {
                let (a, b) = (wps[i].unwrap(), wps[j].unwrap());
                assert!(s.dist_m(a, b) >= 10.0 - 1e-9, "agents {i} and {j} sent {} m apart", s.dist_m(a, b));
            }
        }
    }

    #[test]
    fn agents_out_of_the_graph_are_neither_moved_nor_checked() {
        let s = sep(vec![Some(0), Some(0)]);
        let holds = [None, p(40.0, 50.0)];
        let mut wps = [None, p(41.0, 50.0)];
        assert!(s.hold_back(&holds, &mut wps).is_empty());
        assert!(wps[0].is_none());
    }
}

//! The local fallback: what an agent flies when its policy errs or the mesh is silent,
//! from nothing but its own position, the agents it heard and what it knows of the targets.
//!
//! The rule (no global information): for each of the two targets, the agent takes the
//! nearest node it knows of *on that target's side* (a heard agent closer to that target than
//! the agent itself is, or the target itself when none is), and moves one step toward the
//! midpoint of those two nodes, per axis (an axis within half a step of the midpoint holds).
//! A chain of agents doing this spreads evenly between the targets, each keeping its two
//! chain neighbours at equal distance, which is what a relay chain needs.
//!
//! An agent that does not know both targets' positions (no beacon, first-hand or relayed, ever
//! reached it) searches: it flies a ring of [`RING_POINTS`] points at [`RING_RADIUS`] around
//! the map's centre, starting at the point its index in the mission gives it (so the agents
//! start spread around the ring) and going on to the next whenever it is within a step of
//! the current one. The map and the index are the mission's, the same on every agent: this
//! too needs nothing global. ([`Search`] keeps the ring point.)

use bridging::{Action, Point};

/// The fallback action of an agent at `me`, with heard agents at `heard` and the targets
/// believed at `targets` (`None`: never heard of); `step` is the task's step length.
pub fn local_fallback(
    me: Point,
    heard: &[Point],
    targets: [Option<Point>; 2],
    step: f64,
    search: &mut Search,
) -> Action {
    let sign = |d: f64| {
        if d > step / 2.0 {
            1
        } else if d < -step / 2.0 {
            -1
        } else {
            0
        }
    };
    let go = |goal: Point| Action::from_signs(sign(goal.x - me.x), sign(goal.y - me.y));
    let [Some(t1), Some(t2)] = targets else {
        return go(search.waypoint(me, step));
    };
    let toward = |t: Point| -> Point {
        let mine = me.dist(t);
        heard
            .iter()
            .copied()
            .filter(|p| p.dist(t) < mine)
            .min_by(|a, b| me.dist(*a).total_cmp(&me.dist(*b)))
            .unwrap_or(t)
    };
    let (a, b) = (toward(t1), toward(t2));
    go(Point::new((a.x + b.x) / 2.0, (a.y + b.y) / 2.0))
}

/// Ring points of the search.
pub const RING_POINTS: usize = 8;
/// The search ring's radius, normalized map units.
pub const RING_RADIUS: f64 = 0.3;

/// Where an agent is on its search ring.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Search {
    point: usize,
}

impl Search {
    /// Agent `index` of `n` starts at its share of the ring.
    pub fn new(index: usize, n: usize) -> Search {
        Search {
            point: index * RING_POINTS / n.max(1),
        }
    }

    fn at(&self) -> Point {
        let a = std::f64::consts::TAU * (self.point % RING_POINTS) as f64 / RING_POINTS as f64;
        Point::new(0.5 + RING_RADIUS * a.cos(), 0.5 + RING_RADIUS * a.sin())
    }

    /// The ring point to fly to from `me`, moving on to the next one once this one is reached.
    pub fn waypoint(&mut self, me: Point, step: f64) -> Point {
        if me.dist(self.at()) <= step {
            self.point = (self.point + 1) % RING_POINTS;
        }
        self.at()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agent_between_two_neighbours_moves_to_their_midpoint_and_holds_there() {
        let t = [Some(Point::new(0.0, 0.5)), Some(Point::new(1.0, 0.5))];
        // Neighbours at 0.2 (towards T1) and 0.8 (towards T2): the midpoint is 0.5.
        let heard = [Point::new(0.2, 0.5), Point::new(0.8, 0.5)];
        let s = &mut Search::new(0, 3);
        assert_eq!(
            local_fallback(Point::new(0.3, 0.5), &heard, t, 0.05, s),
            Action::from_signs(1, 0)
        );
        assert_eq!(
            local_fallback(Point::new(0.51, 0.5), &heard, t, 0.05, s),
            Action::HOLD
        );
        // Alone: the midpoint of the targets.
        assert_eq!(
            local_fallback(Point::new(0.5, 0.9), &[], t, 0.05, s),
            Action::from_signs(0, -1)
        );
    }

    #[test]
    fn an_agent_that_does_not_know_both_targets_flies_its_search_ring() {
        // Agent 0 of 2 starts at ring point 0, (0.8, 0.5); agent 1 at point 4, (0.2, 0.5).
        let (mut a, mut b) = (Search::new(0, 2), Search::new(1, 2));
        assert_eq!(
            local_fallback(
                Point::new(0.5, 0.5),
                &[],
                [None, Some(Point::new(0.0, 0.0))],
                0.05,
                &mut a
            ),
            Action::from_signs(1, 0)
        );
        assert_eq!(
            local_fallback(Point::new(0.5, 0.5), &[], [None, None], 0.05, &mut b),
            Action::from_signs(-1, 0)
        );
        // At its point, it goes on to the next one, 45 degrees on: (0.71, 0.71).
        assert_eq!(
            local_fallback(Point::new(0.8, 0.5), &[], [None, None], 0.05, &mut a),
            Action::from_signs(-1, 1)
        );
    }
}

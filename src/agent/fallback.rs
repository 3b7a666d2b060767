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
//! reached it) searches, and the swarm searches as one formation: every agent flies the same
//! ring of [`RING_POINTS`] points at [`RING_RADIUS`] around the map's centre, offset by where
//! its base is from the centroid of the agents' bases, starting at the ring point nearest that
//! centroid and going on to the next whenever it is within a step of its own offset point.
//! Kept together, the agents hear one another, so a beacon one of them hears reaches all of
//! them by relay (spread around the ring, each found its own target and none knew both). The
//! bases and the map are the mission's, the same on every agent: this too needs nothing
//! global. ([`Search`] keeps the ring point and the offset.)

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

/// Where an agent is on its search ring, and its place in the formation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Search {
    point: usize,
    /// The agent's base less the bases' centroid.
    offset: Point,
}

impl Search {
    /// Agent `me` of the agents based at `bases` (the mission's, normalized map units).
    pub fn formation(bases: &[Point], me: usize) -> Search {
        let n = bases.len().max(1) as f64;
        let c = bases
            .iter()
            .fold(Point::new(0.0, 0.0), |a, b| Point::new(a.x + b.x / n, a.y + b.y / n));
        let mine = bases.get(me).copied().unwrap_or(c);
        let nearest = (0..RING_POINTS)
            .min_by(|&a, &b| {
                c.dist(ring_point(a)).total_cmp(&c.dist(ring_point(b)))
            })
            .unwrap_or(0);
        Search {
            point: nearest,
            offset: Point::new(mine.x - c.x, mine.y - c.y),
        }
    }

    fn at(&self) -> Point {
        let r = ring_point(self.point);
        Point::new(r.x + self.offset.x, r.y + self.offset.y)
    }

    /// The point to fly to from `me`, moving on to the next one once this one is reached.
    pub fn waypoint(&mut self, me: Point, step: f64) -> Point {
        if me.dist(self.at()) <= step {
            self.point = (self.point + 1) % RING_POINTS;
        }
        self.at()
    }
}

/// Ring point `i`, counter-clockwise from east of the map's centre.
fn ring_point(i: usize) -> Point {
    let a = std::f64::consts::TAU * (i % RING_POINTS) as f64 / RING_POINTS as f64;
    Point::new(0.5 + RING_RADIUS * a.cos(), 0.5 + RING_RADIUS * a.sin())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_agent_between_two_neighbours_moves_to_their_midpoint_and_holds_there() {
        let t = [Some(Point::new(0.0, 0.5)), Some(Point::new(1.0, 0.5))];
        // Neighbours at 0.2 (towards T1) and 0.8 (towards T2): the midpoint is 0.5.
        let heard = [Point::new(0.2, 0.5), Point::new(0.8, 0.5)];
        let s = &mut Search::formation(&[Point::new(0.8, 0.5)], 0);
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
    fn agents_that_do_not_know_both_targets_search_together_in_formation() {
        // Bases on a north-south line at x = 0.1, centroid (0.1, 0.5): the nearest ring
        // point is point 4, (0.2, 0.5); each agent flies it offset by its base's offset.
        let bases = [Point::new(0.1, 0.4), Point::new(0.1, 0.5), Point::new(0.1, 0.6)];
        let (mut a, mut c) = (Search::formation(&bases, 0), Search::formation(&bases, 2));
        assert_eq!(
            local_fallback(bases[0], &[], [None, Some(Point::new(0.0, 0.0))], 0.05, &mut a),
            Action::from_signs(1, 0),
            "toward (0.2, 0.4)"
        );
        assert_eq!(
            local_fallback(Point::new(0.1, 0.7), &[], [None, None], 0.05, &mut c),
            Action::from_signs(1, -1),
            "toward (0.2, 0.6)"
        );
        // At its point, it goes on to the next one, 45 degrees on: (0.29, 0.29) less 0.1.
        assert_eq!(
            local_fallback(Point::new(0.2, 0.4), &[], [None, None], 0.05, &mut a),
            Action::from_signs(1, -1)
        );
        let r = 0.3 * std::f64::consts::FRAC_1_SQRT_2;
        assert!(a.at().dist(Point::new(0.5 - r, 0.5 - r - 0.1)) < 1e-9, "{:?}", a.at());
    }
}

//! Points on the normalized map and the few geometric primitives the task model needs.
//!
//! A tiny `Copy` type rather than a linear-algebra crate: the core only adds, scales and
//! measures 2-D points, and keeping it dependency-free keeps the Python bindings and the SITL
//! light. The controller converts to and from WGS84 with nalgebra at its edge.

use serde::{Deserialize, Serialize};

/// A position on the normalized map (`[0,1]^2` for every valid state).
///
/// Written as `[x, y]` in YAML and JSON; `{x: .., y: ..}` is accepted too.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(from = "PointRepr", into = "[f64; 2]")]
pub struct Point {
    pub x: f64,
    pub y: f64,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum PointRepr {
    Pair([f64; 2]),
    Named { x: f64, y: f64 },
}

impl From<PointRepr> for Point {
    fn from(r: PointRepr) -> Point {
        match r {
            PointRepr::Pair([x, y]) | PointRepr::Named { x, y } => Point { x, y },
        }
    }
}

impl From<Point> for [f64; 2] {
    fn from(p: Point) -> [f64; 2] {
        [p.x, p.y]
    }
}

impl Point {
    pub const fn new(x: f64, y: f64) -> Self {
        Point { x, y }
    }

    /// Euclidean distance, the paper's `distance(u, v, t)`.
    pub fn dist(self, other: Point) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }

    /// Chebyshev (L-infinity) distance: the number of per-axis steps a move needs, times step.
    pub fn chebyshev(self, other: Point) -> f64 {
        (self.x - other.x).abs().max((self.y - other.y).abs())
    }

    pub fn lerp(self, other: Point, f: f64) -> Point {
        Point::new(self.x + (other.x - self.x) * f, self.y + (other.y - self.y) * f)
    }

    /// Clamp into the unit square: positions stay inside the map.
    pub fn clamp_unit(self) -> Point {
        Point::new(self.x.clamp(0.0, 1.0), self.y.clamp(0.0, 1.0))
    }

    pub fn is_finite(self) -> bool {
        self.x.is_finite() && self.y.is_finite()
    }

    pub fn in_unit_square(self) -> bool {
        (0.0..=1.0).contains(&self.x) && (0.0..=1.0).contains(&self.y)
    }
}

impl std::ops::Add for Point {
    type Output = Point;
    fn add(self, o: Point) -> Point {
        Point::new(self.x + o.x, self.y + o.y)
    }
}

impl std::ops::Sub for Point {
    type Output = Point;
    fn sub(self, o: Point) -> Point {
        Point::new(self.x - o.x, self.y - o.y)
    }
}

impl std::ops::Mul<f64> for Point {
    type Output = Point;
    fn mul(self, k: f64) -> Point {
        Point::new(self.x * k, self.y * k)
    }
}

/// An axis-aligned box `[lo, hi]`, used for reachable sets.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub lo: Point,
    pub hi: Point,
}

impl Rect {
    /// The box of half-width `half` around `c`, clipped to the unit square.
    pub fn around_clipped(c: Point, half: f64) -> Rect {
        Rect {
            lo: Point::new((c.x - half).max(0.0), (c.y - half).max(0.0)),
            hi: Point::new((c.x + half).min(1.0), (c.y + half).min(1.0)),
        }
    }

    pub fn project(&self, p: Point) -> Point {
        Point::new(p.x.clamp(self.lo.x, self.hi.x), p.y.clamp(self.lo.y, self.hi.y))
    }

    /// Euclidean distance from a point to the box (0 inside).
    pub fn dist_point(&self, p: Point) -> f64 {
        p.dist(self.project(p))
    }

    /// Euclidean distance between two boxes (0 when they overlap).
    pub fn dist_rect(&self, o: &Rect) -> f64 {
        let dx = (o.lo.x - self.hi.x).max(self.lo.x - o.hi.x).max(0.0);
        let dy = (o.lo.y - self.hi.y).max(self.lo.y - o.hi.y).max(0.0);
        dx.hypot(dy)
    }

    /// `min over p in box of w . p`, the box's (negated) support function.
    pub fn min_dot(&self, w: Point) -> f64 {
        let x = if w.x > 0.0 { self.lo.x } else { self.hi.x };
        let y = if w.y > 0.0 { self.lo.y } else { self.hi.y };
        w.x * x + w.y * y
    }

    /// The minimizer of [`Rect::min_dot`].
    pub fn argmin_dot(&self, w: Point) -> Point {
        Point::new(
            if w.x > 0.0 { self.lo.x } else { self.hi.x },
            if w.y > 0.0 { self.lo.y } else { self.hi.y },
        )
    }

    pub fn contains(&self, p: Point, tol: f64) -> bool {
        p.x >= self.lo.x - tol && p.x <= self.hi.x + tol && p.y >= self.lo.y - tol && p.y <= self.hi.y + tol
    }
}

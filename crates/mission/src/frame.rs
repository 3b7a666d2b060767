//! The map frame: normalized task coordinates <-> local ENU metres <-> WGS84.
//!
//! The map's `(0, 0)` corner is the mission origin; `x` grows east over `size_m[0]` metres and
//! `y` north over `size_m[1]`. Geodetic points go through ECEF (WGS84 ellipsoid) and the
//! east-north-up tangent plane at the origin, so the frame is exact in the plane's sense for
//! any map size; altitude is above the ellipsoid-like reference the mission's `alt` uses
//! (AMSL for ArduPilot), with height differences taken along the local up axis.

use bridging::Point;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

const WGS84_A: f64 = 6_378_137.0;
const WGS84_F: f64 = 1.0 / 298.257_223_563;

/// A WGS84 position: degrees, degrees, metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Geo {
    pub lat: f64,
    pub lon: f64,
    pub alt: f64,
}

impl Geo {
    /// As MAVLink's integer positions (and the swarm's mesh) carry it: latitude and longitude
    /// in degE7, altitude in millimetres, each rounded to the nearest.
    pub fn e7(self) -> [i32; 3] {
        [(self.lat * 1e7).round() as i32, (self.lon * 1e7).round() as i32, (self.alt * 1e3).round() as i32]
    }
}

fn ecef(g: Geo) -> Vector3<f64> {
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let (lat, lon) = (g.lat.to_radians(), g.lon.to_radians());
    let n = WGS84_A / (1.0 - e2 * lat.sin().powi(2)).sqrt();
    Vector3::new(
        (n + g.alt) * lat.cos() * lon.cos(),
        (n + g.alt) * lat.cos() * lon.sin(),
        (n * (1.0 - e2) + g.alt) * lat.sin(),
    )
}

fn geodetic(p: Vector3<f64>) -> Geo {
    // Bowring's iteration; converges to well under a millimetre in three rounds.
    let e2 = WGS84_F * (2.0 - WGS84_F);
    let lon = p.y.atan2(p.x);
    let r = p.x.hypot(p.y);
    let mut lat = p.z.atan2(r * (1.0 - e2));
    let mut alt = 0.0;
    for _ in 0..5 {
        let n = WGS84_A / (1.0 - e2 * lat.sin().powi(2)).sqrt();
        alt = r / lat.cos() - n;
        lat = p.z.atan2(r * (1.0 - e2 * n / (n + alt)));
    }
    Geo { lat: lat.to_degrees(), lon: lon.to_degrees(), alt }
}

/// The mission's map placed on Earth.
#[derive(Debug, Clone, PartialEq)]
pub struct MapFrame {
    pub origin: Geo,
    /// East and north extent of the map, metres.
    pub size_m: [f64; 2],
    origin_ecef: Vector3<f64>,
    /// Rows: east, north, up unit vectors in ECEF.
    enu: Matrix3<f64>,
}

impl MapFrame {
    pub fn new(origin: Geo, size_m: [f64; 2]) -> MapFrame {
        let (lat, lon) = (origin.lat.to_radians(), origin.lon.to_radians());
        let enu = Matrix3::new(
            -lon.sin(),
            lon.cos(),
            0.0,
            -lat.sin() * lon.cos(),
            -lat.sin() * lon.sin(),
            lat.cos(),
            lat.cos() * lon.cos(),
            lat.cos() * lon.sin(),
            lat.sin(),
        );
        MapFrame { origin, size_m, origin_ecef: ecef(origin), enu }
    }

    /// WGS84 -> (east, north, up) metres from the origin.
    pub fn geo_to_enu(&self, g: Geo) -> Vector3<f64> {
        self.enu * (ecef(g) - self.origin_ecef)
    }

    /// (east, north, up) metres from the origin -> WGS84.
    pub fn enu_to_geo(&self, enu: Vector3<f64>) -> Geo {
        geodetic(self.origin_ecef + self.enu.transpose() * enu)
    }

    /// A normalized map point at `up` metres above the origin's altitude -> WGS84.
    pub fn map_to_geo(&self, p: Point, up: f64) -> Geo {
        self.enu_to_geo(Vector3::new(p.x * self.size_m[0], p.y * self.size_m[1], up))
    }

    /// WGS84 -> normalized map point (not clamped: a vehicle can be outside the map).
    pub fn geo_to_map(&self, g: Geo) -> Point {
        let v = self.geo_to_enu(g);
        Point::new(v.x / self.size_m[0], v.y / self.size_m[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn map_points_round_trip_through_wgs84_to_the_millimetre() {
        let f = MapFrame::new(Geo { lat: -35.363261, lon: 149.165230, alt: 584.0 }, [400.0, 300.0]);
        for &(x, y) in &[(0.0, 0.0), (0.1, 0.42), (1.0, 1.0), (0.5, 0.25)] {
            let g = f.map_to_geo(Point::new(x, y), 20.0);
            let back = f.geo_to_map(g);
            assert!((back.x - x).abs() * 400.0 < 1e-3 && (back.y - y).abs() * 300.0 < 1e-3, "{x},{y} -> {back:?}");
            assert!((f.geo_to_enu(g).z - 20.0).abs() < 1e-3);
        }
        // 300 m north of the origin is about 0.0027 degrees of latitude.
        let n = f.map_to_geo(Point::new(0.0, 1.0), 0.0);
        assert!((n.lat - (-35.363261) - 300.0 / 111_000.0).abs() < 2e-5, "{n:?}");
    }
}

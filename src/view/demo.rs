//! `swarmctl view-demo`: a synthetic swarm of any size streamed to the live view, for the
//! browser benchmark (1000 vehicles) and the large-swarm screenshot, where `sim` cannot fly
//! that many (it serves one MAVLink network, 254 vehicles).
//!
//! Nothing here flies or talks MAVLink: agents random-walk over a 5 km square map with a
//! range that gives each a handful of neighbours, two targets circle, a decision is recorded
//! every second (linked as the graph says), and a fixed, seeded share of the agents shows
//! each special state (lost, pilot control, failsafe, fallback) so that every drawing path is
//! exercised. It goes through the same [`Publisher`] and server as a flight.

use super::publish::Publisher;
use super::state::{graph_of, Kind, MapInfo, Snapshot, VehicleView};
use bridging::Point;
use std::time::Duration;

/// The demo map's side, metres.
pub const SIZE_M: f64 = 5000.0;

/// SplitMix64: a small deterministic generator (no dependency for a demo).
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// The range (normalized) that gives `vehicles` uniformly placed nodes about six neighbours.
pub fn comm_range(vehicles: usize) -> f64 {
    (6.0 / (std::f64::consts::PI * vehicles.max(3) as f64)).sqrt().min(0.25)
}

pub fn map_info(vehicles: usize) -> MapInfo {
    let r = comm_range(vehicles);
    MapInfo {
        mission: format!("demo-{vehicles}-vehicles"),
        policy: "synthetic".into(),
        source: "demo".into(),
        size_m: [SIZE_M, SIZE_M],
        fence_m: [[0.02 * SIZE_M, 0.02 * SIZE_M], [0.98 * SIZE_M, 0.98 * SIZE_M]],
        comm_range: r,
        comm_range_m: r * SIZE_M,
        episode_steps: 600,
    }
}

/// The special state of agent `i`, if it has one: (phase, mode).
fn special(i: usize) -> Option<(&'static str, &'static str)> {
    match () {
        _ if i % 53 == 7 => Some(("lost", "GUIDED")),
        _ if i % 97 == 11 => Some(("pilot_control", "LOITER")),
        _ if i % 71 == 5 => Some(("failsafe", "RTL")),
        _ => None,
    }
}

/// Streams a synthetic swarm of `vehicles` (two of them targets) to `publisher` until `stop`
/// resolves or `duration` passes.
pub async fn stream(vehicles: usize, seed: u64, publisher: &mut Publisher, duration: Option<Duration>, stop: impl std::future::Future<Output = ()>) {
    tokio::pin!(stop);
    let agents = vehicles.saturating_sub(2).max(1);
    let mut rng = Rng(seed);
    let mut pos: Vec<Point> = (0..agents).map(|_| Point::new(0.05 + 0.9 * rng.next(), 0.05 + 0.9 * rng.next())).collect();
    let range = comm_range(vehicles);
    let start = tokio::time::Instant::now();
    let mut ticker = tokio::time::interval(Duration::from_millis(100));
    let mut next_decision = 1.0;
    let mut tick = 0usize;
    loop {
        let at = tokio::select! {
            _ = &mut stop => return,
            at = ticker.tick() => at,
        };
        let t = at.duration_since(start).as_secs_f64();
        if duration.is_some_and(|d| t >= d.as_secs_f64()) {
            publisher.publish_end(at, "the demo's duration passed");
            return;
        }
        for (i, p) in pos.iter_mut().enumerate() {
            if special(i).is_some_and(|(phase, _)| phase == "lost") {
                continue; // silent: stays where last heard
            }
            p.x = (p.x + (rng.next() - 0.5) * 0.004).clamp(0.03, 0.97);
            p.y = (p.y + (rng.next() - 0.5) * 0.004).clamp(0.03, 0.97);
        }
        let angle = t * 0.05;
        let targets = [Point::new(0.5 + 0.35 * angle.cos(), 0.5 + 0.35 * angle.sin()), Point::new(0.5 - 0.3 * angle.cos(), 0.5 - 0.3 * angle.sin())];
        let mut views: Vec<VehicleView> = pos
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let (phase, mode) = special(i).unwrap_or(("relaying", "GUIDED"));
                let lost = phase == "lost";
                VehicleView {
                    sysid: (i % 250 + 1) as u8,
                    network: (i / 250) as u16,
                    kind: Kind::Agent,
                    role: format!("agent {}", i + 1),
                    phase: phase.into(),
                    mode: Some(mode),
                    armed: true,
                    pos_m: Some([p.x * SIZE_M, p.y * SIZE_M]),
                    alt_m: Some(20.0 + (i % 8) as f64 * 5.0),
                    age_s: Some(if lost { 3.0 + t } else { 0.1 }),
                    in_graph: phase == "relaying",
                    lost,
                    overridden: phase == "pilot_control",
                    failsafe: phase == "failsafe",
                    fallback: false,
                    map: Some(*p),
                }
            })
            .collect();
        for (k, p) in targets.iter().enumerate() {
            views.push(VehicleView {
                sysid: 251 + k as u8,
                network: 0,
                kind: Kind::Target,
                role: format!("target T{}", k + 1),
                phase: "ready".into(),
                mode: None,
                armed: false,
                pos_m: Some([p.x * SIZE_M, p.y * SIZE_M]),
                alt_m: Some(0.0),
                age_s: Some(0.1),
                in_graph: true,
                lost: false,
                overridden: false,
                failsafe: false,
                fallback: false,
                map: Some(*p),
            });
        }
        let s = Snapshot { t, stage: "episode".into(), vehicles: views, ..Snapshot::empty() };
        if t >= next_decision {
            tick += 1;
            next_decision += 1.0;
            let (_, _, paths) = graph_of(&s, range);
            let fallback: Vec<(u16, u8)> = (0..agents).filter(|i| (i + tick) % 97 == 0).map(|i| ((i / 250) as u16, (i % 250 + 1) as u8)).collect();
            publisher.record_decision(tick, Some(!paths.is_empty()), fallback);
        }
        publisher.publish(at, s);
    }
}

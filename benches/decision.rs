//! Decision latency of the control loop: `cargo bench --bench decision`.
//!
//! One tick of `swarmctl fly`'s decision step for 3, 30 and 300 agents: the neighborhood
//! graph, the policy (with the per-agent fallback machinery), the waypoints, and the
//! `SET_POSITION_TARGET_GLOBAL_INT` frames for every agent (WGS84 conversion and MAVLink 2
//! encoding), exactly as `flight::plan_tick` and the sender do it. Agents stand on a
//! scattered layout between the targets; each configuration runs many ticks and reports the
//! median with min and max, all in one run.

use bridging::policy::{Hold, WithFallback};
use bridging::rng::TaskRng;
use bridging::{Action, Point, TaskConfig, World};
use std::time::{Duration, Instant};
use swarm_mission::{Geo, Geofence, MapFrame};
use swarmctl::flight::plan_tick;
use swarmctl::mav::{position_target, Encoder};

fn main() {
    let frame = MapFrame::new(Geo { lat: -35.363261, lon: 149.165230, alt: 584.0 }, [300.0, 300.0]);
    let fence = Geofence { min: Point::new(0.0, 0.0), max: Point::new(1.0, 1.0), min_altitude_m: 5.0, max_altitude_m: 60.0 };
    println!("decision tick latency (graph + policy + waypoints + MAVLink frames), median [min, max]");
    for n in [3usize, 30, 300] {
        let task = TaskConfig::paper(n);
        let mut rng = TaskRng::new(n as u64);
        let agents: Vec<Point> = (0..n).map(|_| Point::new(0.2 + 0.6 * rng.unit(), 0.2 + 0.6 * rng.unit())).collect();
        let world = World {
            agents,
            last_actions: vec![Action::HOLD; n],
            active: vec![true; n],
            targets: vec![Point::new(0.2, 0.3), Point::new(0.8, 0.6)],
            t: 1,
        };
        let previous = vec![None; n];
        for name in ["heuristic", "heuristic-paper", "hold"] {
            let primary = swarmctl::policies::builtin(name).expect("built-in");
            let mut policy = WithFallback::new(primary, Box::new(Hold));
            let mut enc = Encoder::new(255, 190, None);
            let reps = if n >= 300 && name == "heuristic" { 30 } else { 300 };
            let mut times = Vec::with_capacity(reps);
            let mut bytes = 0usize;
            for _ in 0..reps {
                let start = Instant::now();
                let plan = plan_tick(&task, &fence, &world, &previous, &mut policy, Duration::from_secs(10));
                for (i, wp) in plan.waypoints.iter().enumerate() {
                    if let Some(wp) = wp {
                        let g = frame.map_to_geo(*wp, 0.0);
                        bytes += enc.encode(&position_target((i % 254) as u8 + 1, 0, g.lat, g.lon, 20.0)).len();
                    }
                }
                times.push(start.elapsed());
            }
            times.sort();
            let med = times[times.len() / 2];
            println!(
                "  {n:>4} agents  {name:<16} {:>10.1} µs  [{:.1}, {:.1}]  ({:.2} µs per agent; {} bytes/tick)",
                med.as_secs_f64() * 1e6,
                times[0].as_secs_f64() * 1e6,
                times[times.len() - 1].as_secs_f64() * 1e6,
                med.as_secs_f64() * 1e6 / n as f64,
                bytes / reps
            );
        }
    }
}

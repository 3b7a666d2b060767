//! What the live view shows, as data: the [`Snapshot`] a source (the flight hub, a replay,
//! the synthetic demo) publishes, and the JSON [`render`]ed from it once for every browser.
//!
//! A snapshot is a compact copy of the state (one [`VehicleView`] per vehicle, the decision
//! record so far); it holds nothing of the hub's and costs O(vehicles) to build.
//! [`render`] adds what is derived (the links of the communication graph and the T1-T2 path,
//! computed exactly as the controller does: [`bridging::graph::Graph`] on normalized map
//! positions at the task's range, relays and targets only) and serializes the frame. It runs
//! in the view's own task ([`super::server`]), never in the hub.

use bridging::graph::Graph;
use bridging::Point;
use serde::Serialize;
use swarm_mission::Mission;

/// The most links a frame carries. A dense 1000-vehicle graph can have hundreds of thousands
/// of edges: beyond this many the frame says how many it left out (`links_total`) rather
/// than grow without bound.
pub const MAX_LINKS: usize = 20_000;

/// What does not change during a run: the map, the task's figures, where the data comes from.
#[derive(Debug, Clone, Serialize)]
pub struct MapInfo {
    pub mission: String,
    pub policy: String,
    /// `fly`, `sim`, `replay` or `demo`.
    pub source: String,
    /// The map's extent, metres east and north of its (0, 0) corner.
    pub size_m: [f64; 2],
    /// The geofence's corners (south-west, north-east), metres.
    pub fence_m: [[f64; 2]; 2],
    /// The communication range, normalized (the task's unit) and in metres along x.
    pub comm_range: f64,
    pub comm_range_m: f64,
    pub episode_steps: usize,
}

impl MapInfo {
    pub fn of_mission(mission: &Mission, policy: &str, source: &str) -> MapInfo {
        let [w, h] = mission.frame.size_m;
        let f = &mission.geofence;
        MapInfo {
            mission: mission.name.clone(),
            policy: policy.to_string(),
            source: source.to_string(),
            size_m: [w, h],
            fence_m: [[f.min.x * w, f.min.y * h], [f.max.x * w, f.max.y * h]],
            comm_range: mission.task.comm_range,
            comm_range_m: mission.task.comm_range * w,
            episode_steps: mission.task.episode_steps,
        }
    }
}

/// An agent or a target.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Kind {
    Agent,
    Target,
}

/// One vehicle as the view shows it.
#[derive(Debug, Clone, Serialize)]
pub struct VehicleView {
    pub sysid: u8,
    pub network: u16,
    pub kind: Kind,
    /// "agent 1", "target T2": as the report names it.
    pub role: String,
    /// The lifecycle state, under the report's names (`relaying`, `lost`, `failsafe`, ...).
    pub phase: String,
    /// The flight mode it last reported (ArduCopter's names), if it reported one.
    pub mode: Option<&'static str>,
    pub armed: bool,
    /// Metres east and north of the map's (0, 0) corner, if a position was ever heard.
    #[serde(serialize_with = "centimetres_pair")]
    pub pos_m: Option<[f64; 2]>,
    /// Altitude above home, metres.
    #[serde(serialize_with = "centimetres")]
    pub alt_m: Option<f64>,
    /// Mission seconds since anything was heard from it.
    #[serde(serialize_with = "centimetres")]
    pub age_s: Option<f64>,
    /// In the communication graph now: an agent relaying, or a target with a fresh position.
    pub in_graph: bool,
    /// Silent for the lost timeout (out of the graph until heard again).
    pub lost: bool,
    /// Taken over by its pilot (released, never commanded again).
    pub overridden: bool,
    /// Released to a failsafe, or reporting a failsafe state in its heartbeat.
    pub failsafe: bool,
    /// Its last decision came from the fallback policy.
    pub fallback: bool,
    /// The normalized map position the graph is computed on.
    #[serde(skip)]
    pub map: Option<Point>,
}

/// Two decimals are all a map in metres needs: a 1000-vehicle frame is a third smaller.
fn round2(x: f64) -> f64 {
    (x * 100.0).round() / 100.0
}

fn centimetres<S: serde::Serializer>(v: &Option<f64>, s: S) -> Result<S::Ok, S::Error> {
    v.map(round2).serialize(s)
}

fn centimetres_t<S: serde::Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
    round2(*v).serialize(s)
}

fn centimetres_pair<S: serde::Serializer>(v: &Option<[f64; 2]>, s: S) -> Result<S::Ok, S::Error> {
    v.map(|[x, y]| [round2(x), round2(y)]).serialize(s)
}

/// The whole state at one instant, as a source publishes it.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// Mission seconds since the start.
    #[serde(serialize_with = "centimetres_t")]
    pub t: f64,
    /// `preflight`, `launch`, `episode`, `ending`, then `done` once the run is over.
    pub stage: String,
    /// The last decision's tick (0 before the first).
    pub tick: usize,
    /// Whether T1 and T2 were linked at the last decision; `None` before it.
    pub linked: Option<bool>,
    /// Decisions so far that were linked.
    pub covered: usize,
    /// One character per decision so far: `1` linked, `0` not, `-` no decision taken.
    pub coverage: String,
    /// Why the run ended, once it has.
    pub end_reason: Option<String>,
    pub vehicles: Vec<VehicleView>,
}

impl Snapshot {
    /// The state before anything is known.
    pub fn empty() -> Snapshot {
        Snapshot { t: 0.0, stage: "starting".into(), tick: 0, linked: None, covered: 0, coverage: String::new(), end_reason: None, vehicles: Vec::new() }
    }
}

/// A rendered frame: the snapshot, the map, and what is derived from the positions.
#[derive(Serialize)]
struct Frame<'a> {
    seq: u64,
    map: &'a MapInfo,
    #[serde(flatten)]
    snapshot: &'a Snapshot,
    /// Pairs of indices into `vehicles`: the edges of the communication graph now.
    links: Vec<[u32; 2]>,
    /// How many edges the graph has (more than `links` holds when it hit [`MAX_LINKS`]).
    links_total: usize,
    /// Shortest paths through the graph now, as indices into `vehicles`: one from each
    /// target to the first target (in the mission's order) of its connected component, so
    /// with two targets the T1-T2 path when they are joined, and with K targets the paths
    /// that join them (K - 1 of them when all are joined).
    paths: Vec<Vec<u32>>,
}

/// The graph of the vehicles in it, on their normalized positions: `(links, total, paths)`.
pub fn graph_of(s: &Snapshot, range: f64) -> (Vec<[u32; 2]>, usize, Vec<Vec<u32>>) {
    let positions: Vec<Point> = s.vehicles.iter().map(|v| v.map.unwrap_or(Point::new(f64::NAN, f64::NAN))).collect();
    let active: Vec<bool> = s.vehicles.iter().map(|v| v.in_graph && v.map.is_some_and(|p| p.x.is_finite() && p.y.is_finite())).collect();
    let g = Graph::build(&positions, &active, range);
    let mut links = Vec::new();
    let mut total = 0usize;
    for u in 0..g.node_count() {
        for &v in g.neighbors(u) {
            if (v as usize) > u {
                total += 1;
                if links.len() < MAX_LINKS {
                    links.push([u as u32, v]);
                }
            }
        }
    }
    let targets: Vec<usize> = s.vehicles.iter().enumerate().filter(|(i, v)| v.kind == Kind::Target && active[*i]).map(|(i, _)| i).collect();
    let label = g.component_labels();
    let mut paths = Vec::new();
    for (j, &b) in targets.iter().enumerate() {
        // The first target before it in the same component, if any: one path per join.
        if let Some(&a) = targets[..j].iter().find(|&&a| label[a] == label[b]) {
            if let Some(p) = g.shortest_path(a, b) {
                paths.push(p.into_iter().map(|i| i as u32).collect());
            }
        }
    }
    (links, total, paths)
}

/// The JSON frame of `s`, numbered `seq`.
pub fn render(seq: u64, map: &MapInfo, s: &Snapshot) -> String {
    let (links, links_total, paths) = graph_of(s, map.comm_range);
    let frame = Frame { seq, map, snapshot: s, links, links_total, paths };
    // Plain data (strings, finite or null numbers): serialization cannot fail; a frame that
    // somehow did would show as a gap, never as a panic.
    serde_json::to_string(&frame).unwrap_or_else(|_| "null".into())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vehicle(sysid: u8, kind: Kind, x: f64, in_graph: bool) -> VehicleView {
        VehicleView {
            sysid,
            network: 0,
            kind,
            role: String::new(),
            phase: "relaying".into(),
            mode: Some("GUIDED"),
            armed: true,
            pos_m: Some([x * 100.0, 50.0]),
            alt_m: Some(20.0),
            age_s: Some(0.1),
            in_graph,
            lost: false,
            overridden: false,
            failsafe: false,
            fallback: false,
            map: Some(Point::new(x, 0.5)),
        }
    }

    #[test]
    fn the_path_runs_from_t1_to_t2_through_relays_in_range_only() {
        let mut s = Snapshot::empty();
        // T1 at 0.0, relays at 0.2 and 0.4, T2 at 0.6; range 0.25.
        s.vehicles = vec![vehicle(1, Kind::Agent, 0.2, true), vehicle(2, Kind::Agent, 0.4, true), vehicle(101, Kind::Target, 0.0, true), vehicle(102, Kind::Target, 0.6, true)];
        let (links, total, paths) = graph_of(&s, 0.25);
        assert_eq!(total, 3);
        assert_eq!(links.len(), 3);
        assert_eq!(paths, vec![vec![2, 0, 1, 3]]);
        // A relay out of the graph (lost, released) breaks the path and loses its links.
        s.vehicles[1].in_graph = false;
        let (links, _, paths) = graph_of(&s, 0.25);
        assert_eq!(links, vec![[0, 2]]);
        assert!(paths.is_empty());
    }

    #[test]
    fn with_k_targets_each_joined_target_has_a_path_to_the_first_of_its_component() {
        let mut s = Snapshot::empty();
        // Range 0.25. T1 0.0 -- relay 0.2 -- T2 0.4; T3 at 0.6 joined to T2 directly; T4 at
        // 0.9 out of everyone's range but T5's at 1.0: two components, three paths.
        s.vehicles = vec![
            vehicle(1, Kind::Agent, 0.2, true),
            vehicle(101, Kind::Target, 0.0, true),
            vehicle(102, Kind::Target, 0.4, true),
            vehicle(103, Kind::Target, 0.6, true),
            vehicle(104, Kind::Target, 0.9, true),
            vehicle(105, Kind::Target, 1.0, true),
        ];
        let (_, _, paths) = graph_of(&s, 0.25);
        assert_eq!(paths, vec![vec![1, 0, 2], vec![1, 0, 2, 3], vec![4, 5]]);
    }

    #[test]
    fn a_frame_is_json_with_the_map_the_state_and_the_graph() {
        let map = MapInfo { mission: "m".into(), policy: "p".into(), source: "sim".into(), size_m: [100.0, 100.0], fence_m: [[0.0, 0.0], [100.0, 100.0]], comm_range: 0.25, comm_range_m: 25.0, episode_steps: 10 };
        let mut s = Snapshot::empty();
        // T1 and T2 0.3 apart (out of range), the agent half-way: the path goes through it.
        s.vehicles = vec![vehicle(1, Kind::Agent, 0.15, true), vehicle(101, Kind::Target, 0.0, true), vehicle(102, Kind::Target, 0.3, true)];
        s.tick = 3;
        s.coverage = "01-".into();
        let v: serde_json::Value = serde_json::from_str(&render(7, &map, &s)).unwrap();
        assert_eq!(v["seq"], 7);
        assert_eq!(v["tick"], 3);
        assert_eq!(v["map"]["size_m"][0], 100.0);
        assert_eq!(v["vehicles"].as_array().unwrap().len(), 3);
        assert_eq!(v["vehicles"][1]["kind"], "target");
        assert!(v["vehicles"][0].get("map").is_none(), "the normalized position stays server-side");
        assert_eq!(v["paths"], serde_json::json!([[1, 0, 2]]));
        assert_eq!(v["links_total"], 2);
    }

    #[test]
    fn a_vehicle_never_heard_is_in_no_link() {
        let mut s = Snapshot::empty();
        let mut silent = vehicle(1, Kind::Agent, 0.0, true);
        silent.map = None;
        silent.pos_m = None;
        s.vehicles = vec![silent, vehicle(101, Kind::Target, 0.0, true), vehicle(102, Kind::Target, 0.1, true)];
        let (links, _, paths) = graph_of(&s, 0.25);
        assert_eq!(links, vec![[1, 2]]);
        assert_eq!(paths, vec![vec![1, 2]]);
    }
}

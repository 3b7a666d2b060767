//! The onboard mode (issue 11), one binary. Modules:
//!
//! * `parity`: with a perfect mesh, an agent's onboard DGN decision equals the ground
//!   station's per-agent DGN decision on the same positions, tick by tick; and what the int8
//!   latents of the mesh change.
//! * `construction`: an agent's decisions use nothing but its FC link and the mesh.
//! * `e2e`: `swarmctl sim --onboard` flies the 3-agent mission to its end.

use bridging::{Action, Env, Graph, Point, Policy, TaskConfig, World, ACTION_COUNT};
use std::path::Path;
use swarm_mesh::{NodeState, Phase, QuantizedLatent};
use swarmctl::agent::dgn::{self, Geometry, HeardAgent, Memory, Round};
use swarm_mission::{MapFrame, Mission};

fn bundle() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/policies/dgn"))
}

fn mission() -> Mission {
    Mission::load(concat!(env!("CARGO_MANIFEST_DIR"), "/missions/paper-3-agents.yaml")).unwrap()
}

/// A map point as a flight controller reports it: degE7, degE7, MSL mm.
fn report(frame: &MapFrame, p: Point, up: f64) -> [i32; 3] {
    let g = frame.map_to_geo(p, up);
    [(g.lat * 1e7).round() as i32, (g.lon * 1e7).round() as i32, (g.alt * 1e3).round() as i32]
}

mod parity {
    use super::*;

    /// One tick seen both ways: the ground station's world (positions as it maps the
    /// reports) and every agent's perfect-mesh view of it.
    struct Tick {
        world: World,
        graph: Graph,
        reports: Vec<[i32; 3]>,
    }

    fn tick(frame: &MapFrame, env_world: &World, range: f64) -> Tick {
        let n = env_world.agents.len();
        let mut reports = Vec::new();
        for (i, p) in env_world.agents.iter().enumerate() {
            reports.push(report(frame, *p, 20.0 + 5.0 * i as f64));
        }
        for t in env_world.targets.iter() {
            reports.push(report(frame, *t, 0.0));
        }
        let at: Vec<Point> = reports.iter().map(|r| dgn::to_map(frame, *r)).collect();
        let world = World { agents: at[..n].to_vec(), last_actions: env_world.last_actions.clone(), active: env_world.active.clone(), targets: [at[n], at[n + 1]], t: env_world.t };
        let graph = world.graph(range);
        Tick { world, graph, reports }
    }

    fn state(t: &Tick, i: usize, n: usize) -> NodeState {
        let r = t.reports[i];
        NodeState {
            decision: t.world.t as u32,
            lat: r[0],
            lon: r[1],
            alt: r[2],
            targets: [t.reports[n], t.reports[n + 1]],
            phase: Phase::Features,
            last_action: t.world.last_actions[i].index() as u8,
            degree: t.graph.neighbors(i).len() as u8,
            latent: QuantizedLatent { scale: 0.0, values: Vec::new() },
        }
    }

    /// Whether every agent in range of each target in `i`'s neighbourhood is also in range of
    /// `i` (then the agent's own computation of those targets' latents is the ground
    /// station's: module docs of `swarmctl::agent::dgn`).
    fn proxies_exact(t: &Tick, i: usize, n: usize) -> bool {
        t.graph.neighbors(i).iter().map(|&u| u as usize).filter(|&u| u >= n).all(|target| {
            t.graph.neighbors(target).iter().map(|&u| u as usize).all(|a| a == i || t.graph.neighbors(i).iter().any(|&v| v as usize == a))
        })
    }

    /// Runs `scenarios` episodes of the paper's task with the ground station's DGN deciding
    /// (and the environment moving by its actions); at every tick every agent also decides
    /// onboard from a perfect mesh (it hears exactly its graph neighbours). Returns
    /// `(decisions, equal, decisions with exact target proxies, equal among those)`.
    fn compare(scenarios: u64, quantized: bool) -> (usize, usize, usize, usize) {
        let m = mission();
        let cfg = TaskConfig::paper(3);
        let n = 3;
        let mut gcs = dgn_runtime::DgnPolicy::load_for_task(bundle(), &cfg).unwrap();
        let agents: Vec<dgn_runtime::DgnPolicy> = (0..n).map(|_| dgn_runtime::DgnPolicy::load_for_task(bundle(), &cfg).unwrap()).collect();
        let geometry = Geometry { frame: m.frame.clone(), n_agents: n, range: cfg.comm_range, k: gcs.neighborhood_size(), observation: gcs.observation() };
        let (mut total, mut equal, mut exact, mut equal_exact) = (0, 0, 0, 0);
        for seed in 0..scenarios {
            let mut env = Env::new(cfg.clone(), seed).unwrap();
            gcs.reset(seed);
            let mut memories: Vec<Memory> = agents.iter().map(Memory::zeros).collect();
            while !env.is_done() {
                let t = tick(&m.frame, env.world(), cfg.comm_range);
                let mut out = vec![Ok(Action::HOLD); n];
                gcs.decide(&cfg, &t.world, &t.graph, &mut out);
                let ground: Vec<Action> = out.iter().map(|d| d.clone().unwrap()).collect();
                // Phase 1 on a perfect mesh: each agent hears its graph neighbours.
                let states: Vec<NodeState> = (0..n).map(|i| state(&t, i, n)).collect();
                let mut rounds = Vec::new();
                for i in 0..n {
                    let heard: Vec<HeardAgent> = t.graph.neighbors(i).iter().map(|&u| u as usize).filter(|&u| u < n).map(|u| HeardAgent { node: u, state: states[u].clone() }).collect();
                    let targets_heard: Vec<(usize, [i32; 3])> = t.graph.neighbors(i).iter().map(|&u| u as usize).filter(|&u| u >= n).map(|u| (u - n, t.reports[u])).collect();
                    let round = Round { geometry: &geometry, me: i, own: &states[i], heard: &heard, targets_heard: &targets_heard, targets_known: [t.reports[n], t.reports[n + 1]] };
                    rounds.push(round.latent(&agents[i]).unwrap());
                }
                // Phase 2: each agent's latent reaches its neighbours (int8 on the wire, or exact).
                for i in 0..n {
                    let latents: Vec<(usize, Vec<f32>)> = t
                        .graph
                        .neighbors(i)
                        .iter()
                        .map(|&u| u as usize)
                        .filter(|&u| u < n)
                        .map(|u| {
                            let l = &rounds[u].own_latent;
                            (u, if quantized { QuantizedLatent::quantize(l).dequantize() } else { l.clone() })
                        })
                        .collect();
                    let d = dgn::decide(&agents[i], &rounds[i], i, &latents, &mut memories[i]).unwrap();
                    assert!(d.dropped.is_empty(), "a perfect mesh drops no neighbour");
                    total += 1;
                    let same = d.action == ground[i];
                    equal += same as usize;
                    if proxies_exact(&t, i, n) {
                        exact += 1;
                        equal_exact += same as usize;
                        if !quantized {
                            // Not only the argmax: the very Q-values.
                            let q: [f32; ACTION_COUNT] = gcs.last_q_values()[i].unwrap();
                            assert_eq!(d.q, q, "seed {seed} tick {} agent {i}: onboard Q-values differ from the ground station's", t.world.t);
                        }
                    }
                }
                env.step(&ground);
            }
        }
        (total, equal, exact, equal_exact)
    }

    #[test]
    fn with_a_perfect_mesh_onboard_decisions_equal_the_ground_stations_tick_by_tick() {
        let (total, equal, exact, equal_exact) = compare(10, false);
        eprintln!("parity, exact latents: {equal}/{total} decisions equal; {equal_exact}/{exact} where every target's neighbours are heard");
        assert_eq!(total, 10 * 100 * 3);
        assert_eq!(equal_exact, exact, "where the target proxies are exact, every decision is the ground station's");
        assert!(exact * 10 >= total * 9, "the target proxies are exact for most decisions on the paper's task: {exact}/{total}");
    }

    #[test]
    fn int8_latents_on_the_mesh_change_few_decisions() {
        let (total, equal, exact, equal_exact) = compare(10, true);
        eprintln!("parity, int8 latents: {equal}/{total} decisions equal; {equal_exact}/{exact} where the target proxies are exact");
        assert!(equal_exact * 100 >= exact * 95, "int8 latents with a per-message scale keep at least 95 % of decisions: {equal_exact}/{exact}");
    }
}

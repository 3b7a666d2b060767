//! Tick latency at swarm scale: `cargo bench -p bridging --bench scale`.
//!
//! For 3, 30, 300, 1000 and 3000 agents, one decision tick of the task model (the
//! neighbourhood graph of agents and targets, then the policy's decisions for every agent),
//! timed over the ticks of seeded episodes: `heuristic` (two targets; bottleneck permutations
//! up to 8 agents, O(n^3) Hungarian above), `heuristic-tree` with two and with 20 targets,
//! and the graph alone, built through the spatial grid and by all pairs. The task is
//! `missions/swarm-1000.yaml`'s (range 0.05, step 0.005: 200 m and 20 m on 4 km) with the
//! agents' bases uniform over the map, so neighbourhoods stay about as large at every size.
//! Prints p50, p99 and max per configuration, all in one run; a configuration stops taking
//! samples after [`BUDGET`] (at least one tick), and the sample count is printed.

use bridging::heuristic::RelayHeuristic;
use bridging::relay_tree::TreeRelayHeuristic;
use bridging::rng::TaskRng;
use bridging::{Action, Decision, Env, Graph, Point, Policy, TaskConfig};
use std::time::{Duration, Instant};

/// Time spent sampling one configuration (after the first tick).
const BUDGET: Duration = Duration::from_secs(4);

fn task(n: usize, k: usize) -> TaskConfig {
    let mut rng = TaskRng::new(n as u64);
    TaskConfig {
        agent_starts: (0..n).map(|_| Point::new(rng.unit(), rng.unit())).collect(),
        comm_range: 0.05,
        step: 0.005,
        target_min_sep: 0.08,
        target_max_sep: 0.3,
        ..TaskConfig::paper_with_targets(n, k)
    }
}

struct Figures {
    samples: usize,
    p50: Duration,
    p99: Duration,
    max: Duration,
}

fn figures(mut t: Vec<Duration>) -> Figures {
    t.sort();
    let at = |q: f64| t[((t.len() - 1) as f64 * q).round() as usize];
    Figures { samples: t.len(), p50: at(0.5), p99: at(0.99), max: *t.last().unwrap() }
}

fn show(d: Duration) -> String {
    let us = d.as_secs_f64() * 1e6;
    if us < 1000.0 {
        format!("{us:.1} µs")
    } else if us < 1e6 {
        format!("{:.2} ms", us / 1000.0)
    } else {
        format!("{:.2} s", us / 1e6)
    }
}

/// Ticks (graph + decide) of `policy` over episodes of `cfg`, within the budget.
fn ticks(policy: &mut dyn Policy, cfg: &TaskConfig) -> Figures {
    let mut times = Vec::new();
    let start = Instant::now();
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); cfg.n_agents()];
    'episodes: for seed in 0.. {
        let mut env = Env::new(cfg.clone(), seed).unwrap();
        policy.reset(seed);
        while !env.is_done() {
            let t0 = Instant::now();
            let graph = env.world().graph(cfg.comm_range);
            policy.decide(cfg, env.world(), &graph, &mut out);
            times.push(t0.elapsed());
            let acts: Vec<Action> = out.iter().map(|d| *d.as_ref().unwrap_or(&Action::HOLD)).collect();
            env.step(&acts);
            if start.elapsed() > BUDGET {
                break 'episodes;
            }
        }
    }
    figures(times)
}

/// The graph alone over one episode's states, by `build`.
fn graphs(cfg: &TaskConfig, build: fn(&[Point], &[bool], f64) -> Graph) -> Figures {
    let mut env = Env::new(cfg.clone(), 0).unwrap();
    let mut policy = TreeRelayHeuristic;
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); cfg.n_agents()];
    let mut times = Vec::new();
    let start = Instant::now();
    while !env.is_done() && (times.is_empty() || start.elapsed() < BUDGET) {
        let nodes = env.world().node_positions();
        let t0 = Instant::now();
        let g = build(&nodes, &[], cfg.comm_range);
        times.push(t0.elapsed());
        std::hint::black_box(g);
        policy.decide(cfg, env.world(), env.graph(), &mut out);
        let acts: Vec<Action> = out.iter().map(|d| *d.as_ref().unwrap_or(&Action::HOLD)).collect();
        env.step(&acts);
    }
    figures(times)
}

fn main() {
    println!("tick latency (graph + decisions for every agent), p50 / p99 / max (samples)");
    println!("| agents | what | p50 | p99 | max | ticks |");
    println!("|---|---|---|---|---|---|");
    for n in [3usize, 30, 300, 1000, 3000] {
        let rows: Vec<(&str, Figures)> = vec![
            ("graph, grid (2 targets)", graphs(&task(n, 2), Graph::build)),
            ("graph, all pairs (2 targets)", graphs(&task(n, 2), Graph::build_brute_force)),
            ("heuristic, 2 targets", ticks(&mut RelayHeuristic, &task(n, 2))),
            ("heuristic-tree, 2 targets", ticks(&mut TreeRelayHeuristic, &task(n, 2))),
            ("heuristic-tree, 20 targets", ticks(&mut TreeRelayHeuristic, &task(n, 20))),
        ];
        for (what, f) in rows {
            println!("| {n} | {what} | {} | {} | {} | {} |", show(f.p50), show(f.p99), show(f.max), f.samples);
        }
    }
}

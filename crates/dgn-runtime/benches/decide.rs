//! Microseconds per agent per decision of the tract runtime on the shipped bundle (or
//! `DGN_BUNDLE`), for 3 agents on the paper's scenarios; prints the relay heuristic beside it.
//!
//!     cargo bench --workspace --bench decide   (or --profile dev: tract optimized, our crates not)
//!
//! One decision = every node's encoder call + every agent's agent call (what one radio round
//! costs the swarm), divided by the number of agents. Also prints the two model calls alone.
//!
//! Then the swarm-scale table: one decision's latency (p50, p99, max) at 3, 30, 300, 1000 and
//! 3000 agents, per agent (`Execution::PerAgent`: a batch-1 run per node and per agent) and
//! batched (`Execution::Batched`: one run of each model for the swarm), side by side on the
//! same states. The shipped bundle states exactly 3 agents: this bench loads it past that
//! check on purpose (`load_for_task_with(.., true)`), the figures are of the runtime, not of
//! the policy's quality. `DGN_SCALE_SIZES=3,30` picks the sizes.

use bridging::heuristic::RelayHeuristic;
use bridging::{Action, Decision, Env, Policy, TaskConfig};
use dgn_runtime::{DgnPolicy, Execution};
use std::path::{Path, PathBuf};
use std::time::Instant;

fn bundle_dir() -> PathBuf {
    std::env::var_os("DGN_BUNDLE")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../policies/dgn"))
}

/// Runs `episodes` episodes, timing only `decide`; returns microseconds per agent-decision.
fn time_decide(p: &mut dyn Policy, cfg: &TaskConfig, episodes: u64) -> f64 {
    let n = cfg.n_agents();
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); n];
    let mut total = 0.0;
    let mut count = 0usize;
    for i in 0..episodes {
        let mut env = Env::new(cfg.clone(), bridging::rng::derive_seed(7, i, 0)).unwrap();
        p.reset(i);
        while !env.is_done() {
            let t = Instant::now();
            p.decide(cfg, env.world(), env.graph(), &mut out);
            total += t.elapsed().as_secs_f64();
            count += n;
            let acts: Vec<Action> = out.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
            env.step(&acts);
        }
    }
    total * 1e6 / count as f64
}

/// Decision latencies (seconds) of `p` over the first `ticks` states of seeded episodes on
/// `cfg`, sampled for about `budget` seconds (at least 3 ticks).
fn latencies(p: &mut DgnPolicy, cfg: &TaskConfig, budget: f64) -> Vec<f64> {
    let n = cfg.n_agents();
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); n];
    let mut samples = Vec::new();
    let started = Instant::now();
    let mut episode = 0;
    'outer: loop {
        let mut env = Env::new(cfg.clone(), bridging::rng::derive_seed(11, episode, 0)).unwrap();
        p.reset(episode);
        while !env.is_done() {
            let t = Instant::now();
            p.decide(cfg, env.world(), env.graph(), &mut out);
            samples.push(t.elapsed().as_secs_f64());
            let acts: Vec<Action> = out.iter().map(|d| d.clone().unwrap_or(Action::HOLD)).collect();
            env.step(&acts);
            if samples.len() >= 3 && started.elapsed().as_secs_f64() > budget {
                break 'outer;
            }
        }
        episode += 1;
    }
    samples
}

fn quantiles(mut s: Vec<f64>) -> (f64, f64, f64, usize) {
    s.sort_by(f64::total_cmp);
    let at = |q: f64| s[((q * s.len() as f64).ceil() as usize).clamp(1, s.len()) - 1];
    (at(0.5), at(0.99), s[s.len() - 1], s.len())
}

fn fmt_ms(s: f64) -> String {
    let ms = s * 1e3;
    if ms < 1.0 {
        format!("{:.1} µs", ms * 1e3)
    } else {
        format!("{ms:.2} ms")
    }
}

fn scale_table() {
    let sizes: Vec<usize> = std::env::var("DGN_SCALE_SIZES")
        .ok()
        .map(|s| s.split(',').filter_map(|x| x.trim().parse().ok()).collect())
        .unwrap_or_else(|| vec![3, 30, 300, 1000, 3000]);
    println!();
    println!("| agents | execution | p50 | p99 | max | ticks | per-agent p50 / batched p50 |");
    println!("|---|---|---|---|---|---|---|");
    for n in sizes {
        let cfg = TaskConfig::paper(n);
        let budget = 4.0;
        let mut per = DgnPolicy::load_for_task_with(&bundle_dir(), &cfg, true).expect("bundle");
        let mut bat = DgnPolicy::load_for_task_with(&bundle_dir(), &cfg, true).expect("bundle");
        bat.set_execution(Execution::Batched);
        // Plans for the batch size are built on the first decision: not timed.
        let mut out: Vec<Decision> = vec![Ok(Action::HOLD); n];
        let env = Env::new(cfg.clone(), 0).unwrap();
        bat.decide(&cfg, env.world(), env.graph(), &mut out);
        per.decide(&cfg, env.world(), env.graph(), &mut out);
        let b = quantiles(latencies(&mut bat, &cfg, budget));
        let a = quantiles(latencies(&mut per, &cfg, budget));
        for (name, q) in [("per agent", a), ("batched", b)] {
            let ratio = if name == "batched" { format!("{:.1}x", a.0 / b.0) } else { String::new() };
            println!("| {n} | {name} | {} | {} | {} | {} | {ratio} |", fmt_ms(q.0), fmt_ms(q.1), fmt_ms(q.2), q.3);
        }
    }
}

fn main() {
    if std::env::var_os("DGN_SCALE_ONLY").is_some() {
        scale_table();
        return;
    }
    let cfg = TaskConfig::paper(3);
    let mut dgn = DgnPolicy::load_for_task(&bundle_dir(), &cfg).expect("bundle");
    // Warm up, then measure.
    time_decide(&mut dgn, &cfg, 2);
    let episodes = 20;
    let us = time_decide(&mut dgn, &cfg, episodes);
    let heur = time_decide(&mut RelayHeuristic, &cfg, episodes);

    let (k, h, l) = (dgn.neighborhood_size(), dgn.latent_size(), dgn.recurrent_size());
    let raw = vec![[0.5f32; 9]; k];
    let mask = vec![true; k];
    let reps = 20_000;
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(dgn.encode(&raw, &mask).unwrap());
    }
    let enc = t.elapsed().as_secs_f64() * 1e6 / reps as f64;
    let lat = vec![0.1f32; k * h];
    let st = vec![0.0f32; l];
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(dgn.agent_step(&lat, &mask, &st, &st).unwrap());
    }
    let agent = t.elapsed().as_secs_f64() * 1e6 / reps as f64;
    println!("bundle: {} (K = {k}, H = {h}, LSTM = {l})", bundle_dir().display());
    println!("dgn (tract)        {us:8.2} us per agent per decision  ({episodes} episodes x 100 decisions x 3 agents)");
    println!("  encoder.onnx call {enc:7.2} us   (every node, agents and targets, once per decision)");
    println!("  agent.onnx call   {agent:7.2} us   (every agent, once per decision)");
    println!("heuristic (relay)  {heur:8.2} us per agent per decision (centralized, for scale)");
    scale_table();
}

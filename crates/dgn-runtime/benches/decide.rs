//! Microseconds per agent per decision of the tract runtime on the shipped bundle (or
//! `DGN_BUNDLE`), for 3 agents on the paper's scenarios; prints the relay heuristic beside it.
//!
//!     cargo bench -p dgn-runtime --bench decide
//!
//! One decision = every node's encoder call + every agent's agent call (what one radio round
//! costs the swarm), divided by the number of agents. Also prints the two model calls alone.

use bridging::heuristic::RelayHeuristic;
use bridging::{Action, Decision, Env, Policy, TaskConfig};
use dgn_runtime::DgnPolicy;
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

fn main() {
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
}

//! Evaluates a bundle on the paper's protocol, next to the heuristics and the oracle bound,
//! until `swarmctl eval` takes over:
//!
//!     cargo run --release -p dgn-runtime --example eval_bundle -- policies/dgn [--seed 0] [--scenarios 100] [--json out.json]
//!
//! Scenario `i` of seed `s` uses `bridging::rng::derive_seed(s, i, 0)` as the Env seed;
//! coverage is the share of the 100 scored steps with a T1-T2 path; return is the paper's
//! reward summed over the episode.

use bridging::heuristic::{PaperHeuristic, PaperReading, RelayHeuristic};
use bridging::{Action, Decision, Env, Policy, TaskConfig};
use dgn_runtime::DgnPolicy;
use std::time::Instant;

struct Score {
    name: String,
    coverage: Vec<f64>,
    returns: Vec<f64>,
    faults: usize,
    seconds: f64,
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let m = v.iter().sum::<f64>() / v.len() as f64;
    let var = v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / v.len() as f64;
    (m, var.sqrt())
}

fn run(policy: &mut dyn Policy, cfg: &TaskConfig, seed: u64, scenarios: u64) -> Score {
    let n = cfg.n_agents();
    let mut s = Score { name: policy.name(), coverage: vec![], returns: vec![], faults: 0, seconds: 0.0 };
    let t0 = Instant::now();
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); n];
    for i in 0..scenarios {
        let env_seed = bridging::rng::derive_seed(seed, i, 0);
        let mut env = Env::new(cfg.clone(), env_seed).unwrap();
        policy.reset(env_seed);
        let (mut linked, mut ret) = (0usize, 0.0);
        while !env.is_done() {
            policy.decide(cfg, env.world(), env.graph(), &mut out);
            let acts: Vec<Action> = out
                .iter()
                .map(|d| d.clone().unwrap_or_else(|_| { s.faults += 1; Action::HOLD }))
                .collect();
            let o = env.step(&acts);
            linked += o.reward.linked as usize;
            ret += o.reward.total;
        }
        s.coverage.push(100.0 * linked as f64 / cfg.episode_steps as f64);
        s.returns.push(ret);
    }
    s.seconds = t0.elapsed().as_secs_f64();
    s
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mut dir = None;
    let (mut seed, mut scenarios, mut json) = (0u64, 100u64, None);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        match a.as_str() {
            "--seed" => seed = it.next().expect("--seed N").parse().expect("seed"),
            "--scenarios" => scenarios = it.next().expect("--scenarios N").parse().expect("scenarios"),
            "--json" => json = Some(it.next().expect("--json FILE").clone()),
            d => dir = Some(d.to_string()),
        }
    }
    let dir = dir.unwrap_or_else(|| "policies/dgn".into());
    let cfg = TaskConfig::paper(3);
    let mut dgn = match DgnPolicy::load_for_task(dir.as_ref(), &cfg) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    };
    let scores = vec![
        run(&mut dgn, &cfg, seed, scenarios),
        run(&mut RelayHeuristic, &cfg, seed, scenarios),
        run(&mut PaperHeuristic::new(PaperReading::Interior), &cfg, seed, scenarios),
    ];
    let bound: Vec<f64> = (0..scenarios)
        .map(|i| {
            let traj = bridging::env::target_trajectory(&cfg, bridging::rng::derive_seed(seed, i, 0));
            bridging::oracle::coverage_bound(&cfg, &traj).coverage_pct()
        })
        .collect();
    println!("{scenarios} scenarios, seed {seed} (Env seed of scenario i = derive_seed({seed}, i, 0)), 3 agents");
    println!("{:<22} {:>10} {:>8} {:>12} {:>10} {:>8}", "policy", "coverage%", "std", "return", "std", "faults");
    let mut rows = Vec::new();
    for s in &scores {
        let (c, cs) = mean_std(&s.coverage);
        let (r, rs) = mean_std(&s.returns);
        println!("{:<22} {:>10.2} {:>8.2} {:>12.1} {:>10.1} {:>8}", s.name, c, cs, r, rs, s.faults);
        rows.push(serde_json::json!({"policy": s.name, "coverage_pct": c, "coverage_std": cs, "return_mean": r,
            "return_std": rs, "faults": s.faults, "seconds": s.seconds}));
    }
    let (b, bs) = mean_std(&bound);
    println!("{:<22} {:>10.2} {:>8.2}", "oracle bound", b, bs);
    if let Some(path) = json {
        let doc = serde_json::json!({"protocol": format!("{scenarios} scenarios, Env seed derive_seed({seed}, i, 0), TaskConfig::paper(3)"),
            "seed": seed, "scenarios": scenarios, "policies": rows, "oracle_bound_pct": b});
        std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap() + "\n").unwrap();
    }
}

//! Benchmark of the evaluation protocol: `cargo bench --bench eval`.
//!
//! Times 100 episodes (the paper's protocol) per policy, and the oracle bound over the same
//! 100 scenarios, each repeated and reported as the median with min and max, side by side in
//! one run so the ratios hold on a noisy shared machine. Prints figures; asserts nothing.

use bridging::env::target_trajectory;
use bridging::oracle::coverage_bound;
use bridging::TaskConfig;
use std::time::{Duration, Instant};
use swarmctl::eval::{run_episode, scenario_seed};

fn median(mut v: Vec<Duration>) -> (Duration, Duration, Duration) {
    v.sort();
    (v[v.len() / 2], v[0], v[v.len() - 1])
}

fn main() {
    let reps: usize = std::env::var("BENCH_REPS").ok().and_then(|s| s.parse().ok()).unwrap_or(21);
    let episodes = 100;
    println!("eval benchmark: {episodes} episodes of 100 decisions, 3 agents, {reps} repetitions (median [min, max])");
    let cfg = TaskConfig::paper(3);
    let seeds: Vec<u64> = (0..episodes).map(|i| scenario_seed(0, i)).collect();
    let mut rows: Vec<(String, Duration)> = Vec::new();
    for name in ["heuristic", "heuristic-paper", "random", "hold"] {
        let mut policy = swarmctl::policies::builtin(name).expect("built-in");
        let mut times = Vec::with_capacity(reps);
        let mut checksum = 0.0;
        for _ in 0..reps {
            let start = Instant::now();
            for &s in &seeds {
                checksum += run_episode(policy.as_mut(), &cfg, s, false).coverage_pct;
            }
            times.push(start.elapsed());
        }
        let (med, lo, hi) = median(times);
        println!("  {name:<18} {:>9.2} ms  [{:.2}, {:.2}]  ({:.2} µs per decision tick; checksum {checksum:.1})",
            med.as_secs_f64() * 1e3, lo.as_secs_f64() * 1e3, hi.as_secs_f64() * 1e3,
            med.as_secs_f64() * 1e6 / (episodes * 100) as f64);
        rows.push((name.to_string(), med));
    }
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps {
        let start = Instant::now();
        let mut total = 0usize;
        for &s in &seeds {
            total += coverage_bound(&cfg, &target_trajectory(&cfg, s)).feasible_steps;
        }
        std::hint::black_box(total);
        times.push(start.elapsed());
    }
    let (med, lo, hi) = median(times);
    println!("  {:<18} {:>9.2} ms  [{:.2}, {:.2}]", "oracle bound", med.as_secs_f64() * 1e3, lo.as_secs_f64() * 1e3, hi.as_secs_f64() * 1e3);
    rows.push(("oracle bound".into(), med));
    let base = rows[0].1.as_secs_f64();
    println!("ratios to heuristic: {}", rows.iter().map(|(n, d)| format!("{n} {:.2}x", d.as_secs_f64() / base)).collect::<Vec<_>>().join(", "));
}

//! `cargo bench -p swarm-sitl`: 1000 copters for 10 s (the figure in BENCHMARKS.md), and
//! 100 for comparison in the same run. Set SITL_BENCH_SECONDS to change the duration.

fn main() {
    let seconds = std::env::var("SITL_BENCH_SECONDS").ok().and_then(|s| s.parse().ok()).unwrap_or(10.0);
    for n in [100, 1000] {
        match swarm_sitl::bench::measure(n, seconds, false) {
            Ok(r) => println!("{r}"),
            Err(e) => {
                eprintln!("bench with {n} vehicles failed: {e:#}");
                std::process::exit(1);
            }
        }
    }
}

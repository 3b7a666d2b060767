//! The paper's evaluation protocol at K = 2, pinned: the figures of the `swarmctl eval` table
//! in README.md (seed 0, 3 agents, 100 scenarios) recomputed from the task model alone.
//!
//! Scenario `i` is seeded `derive_seed(0, i, 0)`, as `swarmctl eval` does (src/eval.rs).
//! The pinned values are integer counts of linked steps and the table's printed figures, so a
//! change anywhere in the targets' motion, the graph, the reward, the heuristics or the oracle
//! that would move a published number fails here. The figures were first computed when the
//! task model had a two-target environment of its own beside the K-target one; the one
//! environment of any K must keep reproducing them.

use bridging::env::target_trajectory;
use bridging::heuristic::{PaperHeuristic, PaperReading, RelayHeuristic};
use bridging::oracle::coverage_bound;
use bridging::policy::{Hold, Random};
use bridging::rng::derive_seed;
use bridging::relay_tree::TreeRelayHeuristic;
use bridging::{Action, Decision, Env, Policy, TaskConfig};

struct Row {
    covered: usize,
    coverage: String,
    ret: String,
}

fn stat(xs: &[f64]) -> (f64, f64) {
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt())
}

/// The protocol: 100 scenarios of 100 decisions, a fault holding.
fn evaluate(policy: &mut dyn Policy, cfg: &TaskConfig) -> Row {
    let (mut cov, mut ret, mut covered) = (Vec::new(), Vec::new(), 0);
    for i in 0..100u64 {
        let seed = derive_seed(0, i, 0);
        let mut env = Env::new(cfg.clone(), seed).unwrap();
        policy.reset(seed);
        let mut out: Vec<Decision> = vec![Ok(Action::HOLD); cfg.n_agents()];
        let (mut linked, mut total) = (0usize, 0.0);
        while !env.is_done() {
            policy.decide(cfg, env.world(), env.graph(), &mut out);
            let acts: Vec<Action> = out.iter().map(|d| *d.as_ref().unwrap_or(&Action::HOLD)).collect();
            let r = env.step(&acts).reward;
            linked += r.linked as usize;
            total += r.total;
        }
        covered += linked;
        cov.push(100.0 * linked as f64 / cfg.episode_steps as f64);
        ret.push(total);
    }
    let (c, cs) = stat(&cov);
    let (r, rs) = stat(&ret);
    Row { covered, coverage: format!("{c:.2} ± {cs:.2}"), ret: format!("{r:.1} ± {rs:.1}") }
}

/// The README's table (seed 0, 3 agents), with the linked steps over all 100 scenarios.
const GOLDEN: [(&str, usize, &str, &str); 5] = [
    ("heuristic", 9294, "92.94 ± 3.59", "9297.6 ± 357.8"),
    ("heuristic-paper", 6934, "69.34 ± 7.23", "6954.1 ± 718.8"),
    ("heuristic-paper-literal", 243, "2.43 ± 2.62", "284.7 ± 261.2"),
    ("random", 61, "0.61 ± 1.57", "73.5 ± 163.4"),
    ("hold", 95, "0.95 ± 3.20", "120.7 ± 326.5"),
];

fn builtin_policies() -> Vec<Box<dyn Policy>> {
    vec![
        Box::new(RelayHeuristic),
        Box::new(PaperHeuristic::new(PaperReading::Interior)),
        Box::new(PaperHeuristic::new(PaperReading::Literal)),
        Box::new(Random::default()),
        Box::new(Hold),
    ]
}

#[test]
fn the_two_target_eval_table_of_the_readme_is_reproduced_exactly() {
    let cfg = TaskConfig::paper(3);
    for (mut p, (name, covered, coverage, ret)) in builtin_policies().into_iter().zip(GOLDEN) {
        assert_eq!(p.name(), name);
        let r = evaluate(p.as_mut(), &cfg);
        assert_eq!((r.covered, r.coverage.as_str(), r.ret.as_str()), (covered, coverage, ret), "{name}");
    }
    let (mut b, mut f, mut feas) = (Vec::new(), Vec::new(), 0);
    for i in 0..100u64 {
        let bound = coverage_bound(&cfg, &target_trajectory(&cfg, derive_seed(0, i, 0)));
        feas += bound.feasible_steps;
        b.push(bound.coverage_pct());
        f.extend(bound.first_feasible.map(|t| t as f64));
    }
    let (bm, bs) = stat(&b);
    let (fm, fs) = stat(&f);
    assert_eq!((feas, format!("{bm:.2} ± {bs:.2}"), format!("{fm:.1} ± {fs:.1}")), (9355, "93.55 ± 3.48".into(), "7.5 ± 3.5".into()));
}

#[test]
fn heuristic_tree_at_two_targets_gives_the_heuristics_row() {
    let cfg = TaskConfig::paper(3);
    let r = evaluate(&mut TreeRelayHeuristic, &cfg);
    let (_, covered, coverage, ret) = GOLDEN[0];
    assert_eq!((r.covered, r.coverage.as_str(), r.ret.as_str()), (covered, coverage, ret));
}

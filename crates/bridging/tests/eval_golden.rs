//! The paper's evaluation protocol at K = 2, pinned: the figures of the `swarmctl eval` table
//! in README.md (seed 0, 3 agents, 100 scenarios) recomputed from the task model alone.
//!
//! Scenario `i` is seeded `derive_seed(0, i, 0)`, as `swarmctl eval` does (src/eval.rs).
//! The pinned values are integer counts of linked steps and the table's printed figures, so a
//! change anywhere in the targets' motion, the graph, the reward, the heuristics or the oracle
//! that would move a published number fails here.

use bridging::env::target_trajectory;
use bridging::heuristic::{PaperHeuristic, PaperReading, RelayHeuristic};
use bridging::oracle::coverage_bound;
use bridging::policy::{Hold, Random};
use bridging::rng::derive_seed;
use bridging::relay_tree::TreeRelayHeuristic;
use bridging::{Action, Decision, Env, EnvK, Policy, TaskConfig};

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

/// The protocol through the two-target `Env` (`k = false`) or the K-target `EnvK` and
/// `decide_k` (`k = true`).
fn evaluate_with(policy: &mut dyn Policy, cfg: &TaskConfig, k: bool) -> Row {
    let (mut cov, mut ret, mut covered) = (Vec::new(), Vec::new(), 0);
    for i in 0..100u64 {
        let seed = derive_seed(0, i, 0);
        let (mut pair, mut many) = (Env::new(cfg.clone(), seed).unwrap(), EnvK::new(cfg.clone(), seed).unwrap());
        policy.reset(seed);
        let mut out: Vec<Decision> = vec![Ok(Action::HOLD); cfg.n_agents()];
        let (mut linked, mut total) = (0usize, 0.0);
        while !pair.is_done() {
            if k {
                policy.decide_k(cfg, many.world(), many.graph(), &mut out);
            } else {
                policy.decide(cfg, pair.world(), pair.graph(), &mut out);
            }
            let acts: Vec<Action> = out.iter().map(|d| *d.as_ref().unwrap_or(&Action::HOLD)).collect();
            let (a, b) = (pair.step(&acts).reward, many.step(&acts).reward);
            let r = if k { b } else { a };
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

fn evaluate(policy: &mut dyn Policy, cfg: &TaskConfig) -> Row {
    evaluate_with(policy, cfg, false)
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
fn the_k_target_path_at_k_two_gives_the_same_table_and_heuristic_tree_the_heuristics_row() {
    let cfg = TaskConfig::paper(3);
    for (mut p, (name, covered, coverage, ret)) in builtin_policies().into_iter().zip(GOLDEN) {
        let r = evaluate_with(p.as_mut(), &cfg, true);
        assert_eq!((r.covered, r.coverage.as_str(), r.ret.as_str()), (covered, coverage, ret), "{name} through EnvK");
    }
    let r = evaluate_with(&mut TreeRelayHeuristic, &cfg, true);
    let (_, covered, coverage, ret) = GOLDEN[0];
    assert_eq!((r.covered, r.coverage.as_str(), r.ret.as_str()), (covered, coverage, ret));
}

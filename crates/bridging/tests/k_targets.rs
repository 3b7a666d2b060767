//! Property tests of the K-target task model.
//!
//! Modules (sections):
//! - graph: the grid-built graph is the all-pairs graph, on random and clustered layouts.
//! - two targets: `heuristic-tree` at K = 2 and up to 64 agents decides exactly as
//!   `heuristic`, which refuses other counts (the README's two-target table is pinned by
//!   eval_golden.rs).
//! - bound: any placement that joins all targets is accepted by the K-target oracle; no
//!   policy (heuristic, heuristic-tree, random, hold) joins the targets at a step the bound
//!   rules out.

use bridging::env::target_trajectory;
use bridging::geometry::Rect;
use bridging::heuristic::RelayHeuristic;
use bridging::oracle::{coverage_bound, join_feasible, Verdict};
use bridging::policy::{Hold, Random};
use bridging::relay_tree::TreeRelayHeuristic;
use bridging::rng::TaskRng;
use bridging::{Action, Decision, Env, Graph, Point, Policy, PolicyFault, TaskConfig, World};
use proptest::prelude::*;

fn point() -> impl Strategy<Value = Point> {
    (0.0..=1.0f64, 0.0..=1.0f64).prop_map(|(x, y)| Point::new(x, y))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn the_grid_graph_is_the_all_pairs_graph_on_random_layouts(
        ps in prop::collection::vec(point(), 0..200),
        r in 0.001..1.5f64,
        off in prop::collection::vec(any::<bool>(), 0..200),
    ) {
        prop_assert_eq!(Graph::build(&ps, &off, r), Graph::build_brute_force(&ps, &off, r));
    }

    #[test]
    fn the_grid_graph_is_the_all_pairs_graph_on_clustered_layouts_and_grid_lines(
        seed in any::<u64>(),
        n in 17usize..400,
        r in prop::sample::select(vec![0.01, 0.05, 0.1, 0.25, 0.3]),
    ) {
        // Points on a lattice of pitch r (pairs exactly at the range, on cell borders) and in
        // tight clusters.
        let mut rng = TaskRng::new(seed);
        let ps: Vec<Point> = (0..n)
            .map(|i| match i % 3 {
                0 => Point::new((rng.below(8) as f64 * r).min(1.0), (rng.below(8) as f64 * r).min(1.0)),
                1 => Point::new(0.5 + 0.01 * rng.unit(), 0.5 + 0.01 * rng.unit()),
                _ => Point::new(rng.unit(), rng.unit()),
            })
            .collect();
        prop_assert_eq!(Graph::build(&ps, &[], r), Graph::build_brute_force(&ps, &[], r));
    }

    #[test]
    fn the_tree_heuristic_is_the_two_target_heuristic_up_to_64_agents(
        agents in prop::collection::vec(point(), 1..=64),
        t1 in point(),
        t2 in point(),
        lost in any::<u64>(),
    ) {
        let n = agents.len();
        let cfg = TaskConfig::paper(n);
        let active: Vec<bool> = (0..n).map(|i| n == 1 || (lost >> (i % 64)) & 7 != 0).collect();
        let world = World { agents, last_actions: vec![Action::HOLD; n], active, targets: vec![t1, t2], t: 3 };
        let g = world.graph(cfg.comm_range);
        let (mut a, mut b): (Vec<Decision>, Vec<Decision>) = (vec![Ok(Action::HOLD); n], vec![Ok(Action::HOLD); n]);
        RelayHeuristic.decide(&cfg, &world, &g, &mut a);
        TreeRelayHeuristic.decide(&cfg, &world, &g, &mut b);
        prop_assert_eq!(a, b);
    }

    #[test]
    fn the_k_target_oracle_accepts_every_placement_that_joins_the_targets(
        targets in prop::collection::vec(point(), 3..6),
        centres in prop::collection::vec(point(), 1..16),
        half in 0.0..0.4f64,
        picks in prop::collection::vec((0.0..=1.0f64, 0.0..=1.0f64), 16),
    ) {
        let boxes: Vec<Rect> = centres.iter().map(|&c| Rect::around_clipped(c, half)).collect();
        let placed: Vec<Point> = boxes.iter().zip(&picks).map(|(b, &(u, v))| Point::new(b.lo.x + u * (b.hi.x - b.lo.x), b.lo.y + v * (b.hi.y - b.lo.y))).collect();
        let mut nodes = placed.clone();
        nodes.extend(&targets);
        let g = Graph::build(&nodes, &[], 0.25);
        if g.targets_joined(placed.len(), targets.len()).0 {
            prop_assert_ne!(join_feasible(&targets, &centres, half, &boxes, 0.25), Verdict::Infeasible);
        }
    }
}

/// Linked (all targets joined) per scored step of one episode with K targets.
fn joined_steps(policy: &mut dyn Policy, cfg: &TaskConfig, seed: u64) -> Vec<bool> {
    let mut env = Env::new(cfg.clone(), seed).unwrap();
    policy.reset(seed);
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); cfg.n_agents()];
    let mut linked = Vec::new();
    while !env.is_done() {
        policy.decide(cfg, env.world(), env.graph(), &mut out);
        let acts: Vec<Action> = out.iter().map(|d| *d.as_ref().unwrap_or(&Action::HOLD)).collect();
        linked.push(env.step(&acts).reward.linked);
    }
    linked
}

#[test]
fn no_policy_joins_k_targets_at_a_step_the_bound_rules_out() {
    let mut checked = 0;
    for (k, sep) in [(3, [0.5, 0.7]), (4, [0.3, 0.6]), (5, [0.2, 0.5])] {
        // (8 agents would cost 8! permutations per tick in the unoptimized test build.)
        for n in [2, 3, 5, 6, 14, 20, 70] {
            let cfg = TaskConfig { target_min_sep: sep[0], target_max_sep: sep[1], ..TaskConfig::paper_with_targets(n, k) };
            let mut policies: Vec<Box<dyn Policy>> = vec![Box::new(TreeRelayHeuristic), Box::new(RelayHeuristic), Box::new(Random::default()), Box::new(Hold)];
            for seed in 0..4u64 {
                let traj = target_trajectory(&cfg, seed);
                let bound = coverage_bound(&cfg, &traj);
                let ruled_out: Vec<bool> = (1..=cfg.episode_steps)
                    .map(|t| {
                        let half = t as f64 * cfg.step;
                        let boxes: Vec<Rect> = cfg.agent_starts.iter().map(|&s| Rect::around_clipped(s, half)).collect();
                        join_feasible(&traj[t], &cfg.agent_starts, half, &boxes, cfg.comm_range) == Verdict::Infeasible
                    })
                    .collect();
                assert_eq!(ruled_out.iter().filter(|&&r| !r).count(), bound.feasible_steps);
                for p in policies.iter_mut() {
                    let linked = joined_steps(p.as_mut(), &cfg, seed);
                    for (t, &l) in linked.iter().enumerate() {
                        if l {
                            assert!(!ruled_out[t], "k={k} n={n} seed={seed} {} joined at step {}, which the bound rules out", p.name(), t + 1);
                            checked += 1;
                        }
                    }
                }
            }
        }
    }
    // The test must have seen joined steps to mean anything.
    assert!(checked > 500, "only {checked} joined steps checked");
}

#[test]
fn the_tree_heuristic_joins_more_targets_than_holding_and_stays_under_the_bound() {
    let cfg = TaskConfig { target_min_sep: 0.2, target_max_sep: 0.5, ..TaskConfig::paper_with_targets(12, 4) };
    let (mut tree, mut hold, mut feasible) = (0, 0, 0);
    for seed in 0..10u64 {
        tree += joined_steps(&mut TreeRelayHeuristic, &cfg, seed).iter().filter(|&&l| l).count();
        hold += joined_steps(&mut Hold, &cfg, seed).iter().filter(|&&l| l).count();
        feasible += coverage_bound(&cfg, &target_trajectory(&cfg, seed)).feasible_steps;
    }
    assert!(tree > 2 * hold + 100, "tree {tree} hold {hold}");
    assert!(tree <= feasible);
}


#[test]
fn a_two_target_policy_refuses_more_targets_for_every_agent_and_says_why() {
    let cfg = TaskConfig::paper_with_targets(4, 3);
    let env = Env::new(cfg.clone(), 1).unwrap();
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); 4];
    RelayHeuristic.decide(&cfg, env.world(), env.graph(), &mut out);
    let refusal = Err(PolicyFault::Failed("heuristic decides for two targets only, not 3".into()));
    assert_eq!(out, vec![refusal; 4]);
    TreeRelayHeuristic.decide(&cfg, env.world(), env.graph(), &mut out);
    assert!(out.iter().all(Result::is_ok));
}

//! Property tests of the task model: graph, path, reward, target constraints, the oracle's
//! soundness, and reproducibility.
//!
//! Modules:
//! - `graph`: edges exactly at the range, symmetric; paths agree with a union-find.
//! - `reward`: the overall reward is the paper's case split of its components.
//! - `targets`: the random walk keeps the targets in the map and 0.5-0.7 apart, always.
//! - `env`: agents stay in the map whatever they do; same seed, same episode.
//! - `oracle`: any linking placement found by sampling is accepted by the oracle; no policy
//!   beats the bound.
//! - `neighborhood`: a bounded neighborhood is the node and its k - 1 nearest, by the
//!   definition (a full sort by distance, ties by index), ties included.

use bridging::env::target_trajectory;
use bridging::world::apply_action;
use bridging::geometry::Rect;
use bridging::heuristic::{PaperHeuristic, PaperReading, RelayHeuristic};
use bridging::oracle::{coverage_bound, link_feasible, Verdict};
use bridging::reward::reward;
use bridging::{Action, Decision, Env, Graph, Point, Policy, TaskConfig, World};
use proptest::prelude::*;

fn point() -> impl Strategy<Value = Point> {
    (0.0..=1.0f64, 0.0..=1.0f64).prop_map(|(x, y)| Point::new(x, y))
}

fn find(parent: &mut [usize], mut v: usize) -> usize {
    while parent[v] != v {
        parent[v] = parent[parent[v]];
        v = parent[v];
    }
    v
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn graph_has_an_edge_exactly_when_nodes_are_within_range(ps in prop::collection::vec(point(), 2..12), r in 0.05..0.6f64) {
        let g = Graph::build(&ps, &[], r);
        for u in 0..ps.len() {
            for v in 0..ps.len() {
                if u != v {
                    prop_assert_eq!(g.has_edge(u, v), ps[u].dist(ps[v]) <= r);
                    prop_assert_eq!(g.has_edge(u, v), g.has_edge(v, u));
                }
            }
        }
    }

    #[test]
    fn paths_and_components_agree_with_union_find(ps in prop::collection::vec(point(), 2..14), r in 0.05..0.5f64) {
        let g = Graph::build(&ps, &[], r);
        let mut parent: Vec<usize> = (0..ps.len()).collect();
        for u in 0..ps.len() {
            for v in (u + 1)..ps.len() {
                if ps[u].dist(ps[v]) <= r {
                    let (a, b) = (find(&mut parent, u), find(&mut parent, v));
                    parent[a] = b;
                }
            }
        }
        let mut sizes = std::collections::HashMap::new();
        for v in 0..ps.len() {
            *sizes.entry(find(&mut parent, v)).or_insert(0usize) += 1;
        }
        prop_assert_eq!(g.largest_component(), *sizes.values().max().unwrap());
        let (a, b) = (0, ps.len() - 1);
        let same = find(&mut parent, a) == find(&mut parent, b);
        match g.shortest_path(a, b) {
            Some(path) => {
                prop_assert!(same);
                prop_assert_eq!(path[0], a);
                prop_assert_eq!(*path.last().unwrap(), b);
                for w in path.windows(2) {
                    prop_assert!(ps[w[0]].dist(ps[w[1]]) <= r);
                }
            }
            None => prop_assert!(!same),
        }
    }

    #[test]
    fn reward_is_the_papers_case_split(agents in prop::collection::vec(point(), 1..6), t1 in point(), t2 in point()) {
        let n = agents.len();
        let world = World { agents: agents.clone(), last_actions: vec![Action::HOLD; n], active: vec![true; n], targets: vec![t1, t2], t: 0 };
        let g = world.graph(0.25);
        let r = reward(&world, &g, 100.0);
        prop_assert_eq!(r.linked, g.connected(n, n + 1));
        prop_assert!((r.base - g.largest_component() as f64 / (n + 2) as f64).abs() < 1e-12);
        let c = agents.iter().fold(Point::default(), |s, p| s + *p) * (1.0 / n as f64);
        prop_assert!((r.centroid_penalty - c.dist(t1.lerp(t2, 0.5))).abs() < 1e-12);
        if r.linked {
            prop_assert_eq!(r.total, 100.0);
        } else {
            prop_assert!((r.total - (r.base - r.centroid_penalty)).abs() < 1e-12);
        }
    }

    #[test]
    fn random_walk_keeps_targets_in_the_map_and_in_their_separation_band(seed in any::<u64>()) {
        let cfg = TaskConfig::paper(3);
        for ts in target_trajectory(&cfg, seed) {
            let [a, b] = ts[..] else { panic!("{} targets", ts.len()) };
            prop_assert!(a.in_unit_square() && b.in_unit_square());
            let d = a.dist(b);
            prop_assert!((0.5..=0.7).contains(&d), "separation {}", d);
        }
    }

    #[test]
    fn agents_stay_in_the_map_whatever_they_do(seed in any::<u64>(), actions in prop::collection::vec(0usize..9, 300)) {
        let cfg = TaskConfig::paper(3);
        let mut env = Env::new(cfg.clone(), seed).unwrap();
        for chunk in actions.chunks(3) {
            let acts: Vec<Action> = chunk.iter().map(|&i| Action::from_index(i).unwrap()).collect();
            let before = env.world().agents.clone();
            env.step(&acts);
            for (i, p) in env.world().agents.iter().enumerate() {
                prop_assert!(p.in_unit_square());
                prop_assert_eq!(*p, apply_action(&cfg, before[i], acts[i]));
                prop_assert!(p.chebyshev(before[i]) <= cfg.step + 1e-12);
            }
        }
    }

    #[test]
    fn oracle_accepts_every_placement_that_links(t1 in point(), t2 in point(), centres in prop::collection::vec(point(), 1..4), half in 0.0..0.4f64, picks in prop::collection::vec((0.0..=1.0f64, 0.0..=1.0f64), 3)) {
        let boxes: Vec<Rect> = centres.iter().map(|&c| Rect::around_clipped(c, half)).collect();
        let placed: Vec<Point> = boxes.iter().zip(&picks).map(|(b, &(u, v))| Point::new(b.lo.x + u * (b.hi.x - b.lo.x), b.lo.y + v * (b.hi.y - b.lo.y))).collect();
        let mut nodes = placed.clone();
        nodes.extend([t1, t2]);
        let g = Graph::build(&nodes, &[], 0.25);
        if g.connected(placed.len(), placed.len() + 1) {
            prop_assert_ne!(link_feasible(t1, t2, &boxes, 0.25), Verdict::Infeasible);
        }
    }
}

fn coverage_of(policy: &mut dyn Policy, cfg: &TaskConfig, seed: u64) -> (usize, Vec<bool>) {
    let mut env = Env::new(cfg.clone(), seed).unwrap();
    policy.reset(seed);
    let mut out: Vec<Decision> = vec![Ok(Action::HOLD); cfg.n_agents()];
    let mut linked = Vec::new();
    while !env.is_done() {
        policy.decide(cfg, env.world(), env.graph(), &mut out);
        let acts: Vec<Action> = out.iter().map(|d| *d.as_ref().unwrap()).collect();
        linked.push(env.step(&acts).reward.linked);
    }
    (linked.iter().filter(|&&l| l).count(), linked)
}

#[test]
fn no_policy_links_a_step_the_oracle_rules_out() {
    for n in [2, 3, 5] {
        let cfg = TaskConfig::paper(n);
        let mut policies: Vec<Box<dyn Policy>> = vec![Box::new(RelayHeuristic), Box::new(PaperHeuristic::new(PaperReading::Interior))];
        for seed in 0..40u64 {
            let bound = coverage_bound(&cfg, &target_trajectory(&cfg, seed));
            for p in policies.iter_mut() {
                let (covered, linked) = coverage_of(p.as_mut(), &cfg, seed);
                assert!(covered <= bound.feasible_steps, "n={n} seed={seed} {}: {covered} > {}", p.name(), bound.feasible_steps);
                if let Some(first) = bound.first_feasible {
                    assert!(linked[..first - 1].iter().all(|&l| !l), "linked before step {first}");
                }
            }
        }
    }
}

#[test]
fn the_same_seed_replays_the_same_episode_and_another_seed_does_not() {
    let cfg = TaskConfig::paper(3);
    let a = coverage_of(&mut RelayHeuristic, &cfg, 7).1;
    let b = coverage_of(&mut RelayHeuristic, &cfg, 7).1;
    assert_eq!(a, b);
    assert_eq!(target_trajectory(&cfg, 7), target_trajectory(&cfg, 7));
    assert_ne!(target_trajectory(&cfg, 7), target_trajectory(&cfg, 8));
}

#[test]
fn scenario_seeds_are_pinned_across_machines_and_versions() {
    // Golden values: if this fails, every published figure would silently change.
    let cfg = TaskConfig::paper(3);
    let t = target_trajectory(&cfg, bridging::rng::derive_seed(0, 0, 0));
    let fmt = |p: Point| format!("{:.6},{:.6}", p.x, p.y);
    assert_eq!(format!("{} {}", fmt(t[0][0]), fmt(t[0][1])), GOLDEN_T0);
}

const GOLDEN_T0: &str = "0.882989,0.327421 0.656347,0.818706";

/// Points on a coarse lattice, so that equal distances (ties) are common.
fn lattice_point() -> impl Strategy<Value = Point> {
    (0..6u32, 0..6u32).prop_map(|(x, y)| Point::new(x as f64 * 0.05, y as f64 * 0.05))
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    #[test]
    fn a_bounded_neighborhood_is_the_node_and_its_nearest_by_the_definition(
        agents in prop::collection::vec(lattice_point(), 1..40),
        t1 in lattice_point(),
        t2 in lattice_point(),
        k in 0usize..10,
    ) {
        let n = agents.len();
        let world = World { agents, last_actions: vec![Action::HOLD; n], active: vec![true; n], targets: vec![t1, t2], t: 0 };
        let g = world.graph(0.12);
        let pos = world.node_positions();
        for v in 0..world.node_count() {
            let all = bridging::observation::Neighborhood::of(&g, v).members;
            let want = if all.len() > k {
                let mut others = all[1..].to_vec();
                others.sort_by(|&a, &b| pos[v].dist(pos[a]).total_cmp(&pos[v].dist(pos[b])).then(a.cmp(&b)));
                others.truncate(k.saturating_sub(1));
                others.sort_unstable();
                std::iter::once(v).chain(others).collect()
            } else {
                all
            };
            prop_assert_eq!(bridging::observation::Neighborhood::bounded(&world, &g, v, k).members, want);
        }
    }
}

//! The paper's evaluation protocol: every policy faces the same seeded scenarios.
//!
//! Scenario `i` of seed `s` is the task environment seeded with
//! `bridging::rng::derive_seed(s, i, 0)`: the targets' initial positions and their whole
//! random walk follow from it, and policies with randomness are reset with it too. For each
//! scenario the oracle ([`bridging::oracle`]) bounds the coverage any policy could reach.
//! Statistics are the mean and the population standard deviation over scenarios.
//!
//! With K targets (`TaskConfig::target_count`) episodes run on the same [`Env`] through
//! [`Policy::decide`], the coverage counts the steps at which all targets are connected,
//! the *pairs* figure the share of connected target pairs, and the bound is
//! [`coverage_bound`]'s K-target one. K = 2 is the paper's protocol (the bridging crate's
//! tests pin the README's table).
//!
//! Pure computation: no files, no terminal. The CLI prints, plots and shows progress.

use bridging::env::target_trajectory;
use bridging::oracle::{coverage_bound, Bound};
use bridging::rng::derive_seed;
use bridging::{Action, Decision, Env, Point, Policy, TaskConfig};
use serde::Serialize;

/// Mean and population standard deviation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Stat {
    pub mean: f64,
    pub std: f64,
}

impl Stat {
    pub fn of(xs: &[f64]) -> Stat {
        if xs.is_empty() {
            return Stat { mean: f64::NAN, std: f64::NAN };
        }
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        Stat { mean, std: var.sqrt() }
    }
}

/// The seed of scenario `index` in an evaluation seeded with `seed`.
pub fn scenario_seed(seed: u64, index: usize) -> u64 {
    derive_seed(seed, index as u64, 0)
}

/// Everything that happened in one episode, positions included when recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub coverage_pct: f64,
    pub total_return: f64,
    /// Per scored step (t = 1..=T): was there a T1-T2 path (all targets connected)?
    pub linked: Vec<bool>,
    /// The share of target pairs connected, averaged over the scored steps, in percent.
    pub pairs_pct: f64,
    /// Agent-decisions the policy could not make (faults), which held instead.
    pub faults: usize,
    /// Positions at t = 0..=T, if recorded.
    pub trajectory: Option<Trajectory>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// `agents[t][i]`.
    pub agents: Vec<Vec<Point>>,
    /// `targets[t][k]`.
    pub targets: Vec<Vec<Point>>,
}

/// Runs one episode of `policy` on scenario `seed`.
pub fn run_episode(policy: &mut dyn Policy, task: &TaskConfig, seed: u64, record: bool) -> Episode {
    let mut env = Env::new(task.clone(), seed).expect("the evaluation validated the task");
    policy.reset(seed);
    let n = task.n_agents();
    let mut decisions: Vec<Decision> = vec![Ok(Action::HOLD); n];
    let mut actions = vec![Action::HOLD; n];
    let mut linked = Vec::with_capacity(task.episode_steps);
    let mut total_return = 0.0;
    let mut pairs = 0.0;
    let mut faults = 0;
    let mut traj = record.then(|| Trajectory {
        agents: vec![env.world().agents.clone()],
        targets: vec![env.world().targets.clone()],
    });
    while !env.is_done() {
        policy.decide(task, env.world(), env.graph(), &mut decisions);
        for (a, d) in actions.iter_mut().zip(&decisions) {
            *a = match d {
                Ok(a) => *a,
                Err(_) => {
                    faults += 1;
                    Action::HOLD
                }
            };
        }
        let out = env.step(&actions);
        total_return += out.reward.total;
        pairs += out.reward.pairs_linked;
        linked.push(out.reward.linked);
        if let Some(t) = traj.as_mut() {
            t.agents.push(env.world().agents.clone());
            t.targets.push(env.world().targets.clone());
        }
    }
    let covered = linked.iter().filter(|&&l| l).count();
    Episode {
        coverage_pct: 100.0 * covered as f64 / linked.len() as f64,
        total_return,
        pairs_pct: 100.0 * pairs / linked.len() as f64,
        linked,
        faults,
        trajectory: traj,
    }
}

/// One policy's results over all scenarios.
#[derive(Debug, Clone, Serialize)]
pub struct PolicyResult {
    pub policy: String,
    pub coverage_pct: Stat,
    /// The share of target pairs connected (equal to the coverage with two targets).
    pub pairs_pct: Stat,
    #[serde(rename = "return")]
    pub total_return: Stat,
    /// Agent-decisions that faulted (and held) over all episodes.
    pub faults: usize,
    /// Mean coverage as a share of the oracle bound's mean.
    pub share_of_bound: f64,
    #[serde(skip)]
    pub episodes: Vec<Episode>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub episodes: usize,
    pub seed: u64,
    pub agents: usize,
    pub targets: usize,
    pub oracle_bound_pct: Stat,
    /// Mean earliest step at which a link is physically possible.
    pub oracle_first_feasible_step: Stat,
    /// Steps the oracle counted feasible without a certificate (expected 0).
    pub oracle_undecided_steps: usize,
    pub results: Vec<PolicyResult>,
    #[serde(skip)]
    pub bounds: Vec<Bound>,
}

/// What to evaluate.
pub struct Plan {
    pub task: TaskConfig,
    pub episodes: usize,
    pub seed: u64,
    /// Episodes (from the first) whose trajectories are kept for plots.
    pub record: usize,
    /// Instead of the protocol's scenarios: the one scenario of this seed (`episodes` is 1).
    /// What `swarmctl sim` flies for a mission is the scenario of its targets' seed.
    pub only_scenario: Option<u64>,
}

impl Plan {
    /// The protocol's `episodes` scenarios of `seed`.
    pub fn protocol(task: TaskConfig, episodes: usize, seed: u64, record: usize) -> Plan {
        Plan { task, episodes, seed, record, only_scenario: None }
    }

    /// The scenario seeds, in order.
    pub fn scenario_seeds(&self) -> Vec<u64> {
        match self.only_scenario {
            Some(s) => vec![s],
            None => (0..self.episodes).map(|i| scenario_seed(self.seed, i)).collect(),
        }
    }
}

/// Runs `policies` over the plan's scenarios; `tick(policy, done)` is called after every
/// episode, with the policy's name and how many of its episodes are done.
pub fn evaluate(plan: &Plan, policies: Vec<Box<dyn Policy>>, mut tick: impl FnMut(&str, usize)) -> Report {
    let seeds = plan.scenario_seeds();
    let bounds: Vec<Bound> = seeds
        .iter()
        .map(|&s| coverage_bound(&plan.task, &target_trajectory(&plan.task, s)))
        .collect();
    let bound_pct: Vec<f64> = bounds.iter().map(Bound::coverage_pct).collect();
    let oracle = Stat::of(&bound_pct);
    let first: Vec<f64> = bounds.iter().filter_map(|b| b.first_feasible.map(|t| t as f64)).collect();
    let mut results = Vec::new();
    for mut policy in policies {
        let name = policy.name();
        let mut episodes = Vec::with_capacity(seeds.len());
        for (i, &s) in seeds.iter().enumerate() {
            episodes.push(run_episode(policy.as_mut(), &plan.task, s, i < plan.record));
            tick(&name, i + 1);
        }
        let cov: Vec<f64> = episodes.iter().map(|e| e.coverage_pct).collect();
        let ret: Vec<f64> = episodes.iter().map(|e| e.total_return).collect();
        let pairs: Vec<f64> = episodes.iter().map(|e| e.pairs_pct).collect();
        let coverage = Stat::of(&cov);
        results.push(PolicyResult {
            policy: name,
            coverage_pct: coverage,
            pairs_pct: Stat::of(&pairs),
            total_return: Stat::of(&ret),
            faults: episodes.iter().map(|e| e.faults).sum(),
            share_of_bound: if oracle.mean > 0.0 { coverage.mean / oracle.mean } else { f64::NAN },
            episodes,
        });
    }
    Report {
        episodes: seeds.len(),
        seed: plan.only_scenario.unwrap_or(plan.seed),
        agents: plan.task.n_agents(),
        targets: plan.task.target_count,
        oracle_bound_pct: oracle,
        oracle_first_feasible_step: Stat::of(&first),
        oracle_undecided_steps: bounds.iter().map(|b| b.undecided).sum(),
        results,
        bounds,
    }
}

/// The report as the table `swarmctl eval` prints: the paper's columns with two targets, and
/// the pairs-connected share beside the coverage with more.
pub fn format_table(report: &Report, task: &TaskConfig) -> String {
    if report.targets != 2 {
        return format_table_k(report, task);
    }
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} scenarios, seed {}, {} agents (range {}, step {}, {} decisions per episode)\n",
        report.episodes, report.seed, report.agents, task.comm_range, task.step, task.episode_steps
    );
    let _ = writeln!(s, "{:<26} {:>18} {:>22} {:>9}", "policy", "coverage % (±std)", "return (±std)", "of bound");
    for r in &report.results {
        let _ = writeln!(
            s,
            "{:<26} {:>10.2} ± {:<5.2} {:>11.1} ± {:<8.1} {:>8.1}%",
            r.policy,
            r.coverage_pct.mean,
            r.coverage_pct.std,
            r.total_return.mean,
            r.total_return.std,
            100.0 * r.share_of_bound
        );
    }
    oracle_footer(&mut s, report, 10, "link");
    s
}

/// The tables' last lines: the oracle's bound (its figure `width` wide, as the policies'
/// coverage column), the earliest step it could `event` ("link", "join"), undecided steps.
fn oracle_footer(s: &mut String, report: &Report, width: usize, event: &str) {
    use std::fmt::Write;
    let _ = writeln!(
        s,
        "{:<26} {:>width$.2} ± {:<5.2}   (earliest possible {event}: step {:.1} ± {:.1})",
        "oracle upper bound",
        report.oracle_bound_pct.mean,
        report.oracle_bound_pct.std,
        report.oracle_first_feasible_step.mean,
        report.oracle_first_feasible_step.std
    );
    if report.oracle_undecided_steps > 0 {
        let _ = writeln!(s, "note: {} oracle steps were undecided and counted as feasible", report.oracle_undecided_steps);
    }
}

/// [`format_table`] for K > 2 targets: coverage is the share of steps with all targets
/// connected, `pairs` the share of target pairs connected.
fn format_table_k(report: &Report, task: &TaskConfig) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} scenarios, seed {}, {} agents, {} targets (range {}, step {}, {} decisions per episode)\n",
        report.episodes, report.seed, report.agents, report.targets, task.comm_range, task.step, task.episode_steps
    );
    let _ = writeln!(s, "{:<26} {:>19} {:>18} {:>22} {:>9}", "policy", "all joined % (±std)", "pairs % (±std)", "return (±std)", "of bound");
    for r in &report.results {
        let _ = writeln!(
            s,
            "{:<26} {:>11.2} ± {:<5.2} {:>10.2} ± {:<5.2} {:>11.1} ± {:<8.1} {:>8.1}%",
            r.policy,
            r.coverage_pct.mean,
            r.coverage_pct.std,
            r.pairs_pct.mean,
            r.pairs_pct.std,
            r.total_return.mean,
            r.total_return.std,
            100.0 * r.share_of_bound
        );
    }
    oracle_footer(&mut s, report, 11, "join");
    s
}

//! `swarmctl eval`: which policies are compared, each loaded (behind its fallback) and checked
//! for the task, run through the paper's protocol ([`crate::eval`]), printed as a table or
//! JSON and drawn (`--plots`).
//!
//! The CLI only parses the flags into [`EvalOptions`]; everything the command decides is
//! here, checked before any scenario runs.

use crate::eval::{self, Plan};
use crate::exit::Failure;
use crate::plot;
use crate::policies::{self, LoadOptions};
use anyhow::Context;
use bridging::{Policy, TaskConfig};
use std::path::{Path, PathBuf};
use swarm_mission::Mission;

/// The learned policy shipped with swarmctl, compared by default when it is present under
/// the working directory.
pub const SHIPPED_POLICY: &str = policies::SHIPPED_DIR;

/// Policies `swarmctl eval` compares when none is named (plus [`SHIPPED_POLICY`]).
pub const DEFAULT_POLICIES: [&str; 5] = ["heuristic", "heuristic-paper", "heuristic-paper-literal", "random", "hold"];

/// Policies `swarmctl eval --targets K` compares for K > 2 when none is named: those that
/// decide for any number of targets.
pub const DEFAULT_POLICIES_K: [&str; 3] = ["heuristic-tree", "random", "hold"];

/// Where the evaluated task comes from.
#[derive(Debug, Clone)]
pub enum TaskSource {
    /// A mission file's task (`--mission`); its targets' seed is the `--mission-scenario`.
    Mission(PathBuf),
    /// The paper's task with `agents` agents and `targets` targets (`--agents`, `--targets`).
    Paper { agents: usize, targets: usize },
}

/// What `swarmctl eval` was asked (parsed, not yet validated).
#[derive(Debug, Clone)]
pub struct EvalOptions {
    /// The policies named (`--policy`, repeatable); none: the defaults ([`default_policies`]).
    pub policies: Vec<String>,
    pub fallback: Option<String>,
    pub episodes: usize,
    pub seed: u64,
    pub task: TaskSource,
    /// Only the scenario `swarmctl sim` flies for the mission (needs [`TaskSource::Mission`]).
    pub mission_scenario: bool,
    pub json: bool,
    /// Where the SVG figures go (`--plots DIR`).
    pub plots: Option<PathBuf>,
    pub load: LoadOptions,
}

/// Runs `swarmctl eval`: validates everything, then evaluates, prints and draws.
pub fn eval_command(opts: EvalOptions) -> Result<(), Failure> {
    // Validate everything before any work.
    if opts.episodes == 0 {
        return Err(Failure::Invalid("swarmctl eval: --episodes must be at least 1".into()));
    }
    let (task, mission_seed) = task_of(&opts.task)?;
    let names = if opts.policies.is_empty() {
        let (names, left_out) = default_policies(&task, &opts.load);
        if let Some(why) = left_out {
            eprintln!("swarmctl eval: {why}");
        }
        names
    } else {
        opts.policies.clone()
    };
    let loaded = load_compared(&names, opts.fallback.as_deref(), &task, &opts.load)?;
    let mut plan = Plan::protocol(task.clone(), opts.episodes, opts.seed, if opts.plots.is_some() { 3 } else { 0 });
    if opts.mission_scenario {
        // `--mission` is required with it (clap): the scenario its `sim` flies.
        plan.only_scenario = mission_seed;
        plan.episodes = 1;
    }
    let mut progress = crate::progress::EvalProgress::stderr(loaded.len(), plan.episodes);
    let report = eval::evaluate(&plan, loaded, |policy, done| progress.tick(policy, done));
    progress.finish();

    if let Some(dir) = &opts.plots {
        if let Err(e) = write_plots(dir, &report, &task) {
            return Err(Failure::Runtime(format!("swarmctl eval: {e:#}")));
        }
    }
    if opts.json {
        match serde_json::to_string(&report) {
            Ok(s) => println!("{s}"),
            Err(e) => {
                return Err(Failure::Runtime(format!("swarmctl eval: cannot encode the report: {e}")));
            }
        }
    } else {
        print!("{}", eval::format_table(&report, &task));
        if let Some(dir) = &opts.plots {
            println!("\nfigures written to {}", dir.display());
        }
    }
    Ok(())
}

/// The task evaluated, checked, and the mission's targets' seed when it came from a mission.
fn task_of(source: &TaskSource) -> Result<(TaskConfig, Option<u64>), Failure> {
    let (task, mission_seed) = match source {
        TaskSource::Mission(path) => match Mission::load(path) {
            Ok(m) => (m.task, Some(m.target_seed)),
            Err(e) => {
                return Err(Failure::Invalid(e.to_string()));
            }
        },
        &TaskSource::Paper { agents, targets } => {
            if agents == 0 || agents > 4096 {
                return Err(Failure::Invalid(format!("swarmctl eval: --agents {agents} is not in 1..=4096")));
            }
            if !(2..=bridging::config::MAX_TARGETS).contains(&targets) {
                return Err(Failure::Invalid(format!("swarmctl eval: --targets {targets} is not in 2..={}", bridging::config::MAX_TARGETS)));
            }
            (TaskConfig::paper_with_targets(agents, targets), None)
        }
    };
    if let Err(e) = task.validate() {
        return Err(Failure::Invalid(format!("swarmctl eval: invalid task: {e}")));
    }
    Ok((task, mission_seed))
}

/// The policies compared on `task` when none is named: [`DEFAULT_POLICIES_K`] with more than
/// two targets; otherwise [`DEFAULT_POLICIES`] and, second, [`SHIPPED_POLICY`] when it is
/// present and was trained on the task's swarm size (or `load` allows untrained sizes).
/// The second value says why the shipped policy was left out, if it was.
pub fn default_policies(task: &TaskConfig, load: &LoadOptions) -> (Vec<String>, Option<String>) {
    if task.target_count != 2 {
        return (DEFAULT_POLICIES_K.iter().map(|s| s.to_string()).collect(), None);
    }
    let mut v: Vec<String> = DEFAULT_POLICIES.iter().map(|s| s.to_string()).collect();
    let mut left_out = None;
    let shipped = Path::new(SHIPPED_POLICY);
    if shipped.join("manifest.json").is_file() {
        // Compared by default only on the swarm sizes it was trained for (naming it with
        // --policy outside them is refused with exit 3, unless --allow-untrained-size).
        let covers = dgn_runtime::Manifest::load(shipped).map(|m| load.allow_untrained_size || m.check_size(shipped, task).is_ok()).unwrap_or(true);
        if covers {
            v.insert(1, SHIPPED_POLICY.to_string());
        } else {
            left_out = Some(format!("{SHIPPED_POLICY} left out: it was not trained on {} agents (--allow-untrained-size includes it)", task.n_agents()));
        }
    }
    (v, left_out)
}

/// Loads every policy named, each behind `fallback` when one is given; a two-target policy
/// on a task with more targets is refused (exit 2), a policy that does not load with exit 3.
pub fn load_compared(names: &[String], fallback: Option<&str>, task: &TaskConfig, load: &LoadOptions) -> Result<Vec<Box<dyn Policy>>, Failure> {
    let mut loaded = Vec::new();
    for name in names {
        let mut primary = match policies::load(name, task, load) {
            Ok(p) => p,
            Err(e) => {
                return Err(Failure::Policy(format!("swarmctl eval: {e}")));
            }
        };
        if let Some(why) = policies::refuses_k_targets(primary.as_mut(), task, eval::scenario_seed(0, 0)) {
            return Err(Failure::Invalid(format!("swarmctl eval: {why}; with {} targets use {}", task.target_count, DEFAULT_POLICIES_K.join(", "))));
        }
        loaded.push(match fallback {
            None => primary,
            Some(f) => match policies::load(f, task, load) {
                Ok(fb) => Box::new(bridging::policy::WithFallback::new(primary, fb)),
                Err(e) => {
                    return Err(Failure::Policy(format!("swarmctl eval: fallback: {e}")));
                }
            },
        });
    }
    Ok(loaded)
}

/// `--plots DIR`: each policy's trajectories and the coverage comparison, as SVG.
fn write_plots(dir: &Path, report: &eval::Report, task: &TaskConfig) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create the plot directory {}", dir.display()))?;
    for r in &report.results {
        let eps: Vec<(usize, &eval::Episode)> = r.episodes.iter().enumerate().filter(|(_, e)| e.trajectory.is_some()).collect();
        let path = dir.join(format!("trajectories-{}.svg", plot::file_name_of(&r.policy)));
        std::fs::write(&path, plot::trajectories(&r.policy, &eps, task)).with_context(|| format!("cannot write {}", path.display()))?;
    }
    let path = dir.join("coverage.svg");
    std::fs::write(&path, plot::coverage(report)).with_context(|| format!("cannot write {}", path.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn more_than_two_targets_default_to_the_k_target_policies() {
        let (names, left_out) = default_policies(&TaskConfig::paper_with_targets(3, 3), &LoadOptions::default());
        assert_eq!(names, DEFAULT_POLICIES_K.map(String::from));
        assert_eq!(left_out, None);
    }

    #[test]
    fn a_two_target_policy_is_refused_on_three_targets() {
        let task = TaskConfig::paper_with_targets(3, 3);
        let e = load_compared(&["heuristic".into()], None, &task, &LoadOptions::default()).err().expect("refused");
        assert!(matches!(&e, Failure::Invalid(m) if m.contains("heuristic-tree")), "{e:?}");
        assert_eq!(load_compared(&["heuristic-tree".into()], Some("hold"), &task, &LoadOptions::default()).unwrap().len(), 1);
    }
}

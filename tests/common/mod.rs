//! What the integration tests share; each test binary of `tests/` includes it (`mod common;`).
//!
//! - [`swarmctl`], [`swarmctl_command`]: the `swarmctl` binary this test run built, run from
//!   the repository ([`repo`]), where the shipped missions and policies are.
//! - [`scratch`]: a fresh directory for one test.
//! - [`paper_mission`], [`paper_mission_of`]: the paper's 3-agent mission, as shipped or cut
//!   to a few decisions.
//! - [`scripted_flight`]: the controller's configuration for that mission flown against
//!   in-memory vehicles (`flight_clock`, `fuzz_inbound`).

// Each test binary uses some of these, none all of them.
#![allow(dead_code)]

use std::path::PathBuf;
use std::process::{Command, Output};
use swarm_mission::Mission;
use swarmctl::flight::{FlightConfig, Timing};
use swarmctl::link::LinkTx;
use swarmctl::tlog::Tlog;

/// The shipped mission of the paper's protocol: 3 agents, 2 targets.
pub const PAPER_MISSION: &str = "missions/paper-3-agents.yaml";

/// The repository (the package's root).
pub fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The `swarmctl` binary, to run in the repository (change the directory to run it elsewhere).
pub fn swarmctl_command() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_swarmctl"));
    c.current_dir(repo());
    c
}

/// Runs `swarmctl ARGS` in the repository to its end.
pub fn swarmctl(args: &[&str]) -> Output {
    swarmctl_command().args(args).output().expect("swarmctl runs")
}

/// A fresh, empty scratch directory for one test, named after the test binary, this process
/// and `name`.
pub fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("swarmctl-{}-{}-{name}", env!("CARGO_CRATE_NAME"), std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// [`PAPER_MISSION`], as shipped.
pub fn paper_mission() -> Mission {
    Mission::load(repo().join(PAPER_MISSION)).unwrap()
}

/// [`PAPER_MISSION`] with an episode of `steps` decisions (100 as shipped).
pub fn paper_mission_of(steps: usize) -> Mission {
    let text = std::fs::read_to_string(repo().join(PAPER_MISSION)).unwrap();
    let text = text.replace("episode_steps: 100", &format!("episode_steps: {steps}"));
    Mission::parse(&text, std::path::Path::new(PAPER_MISSION)).unwrap()
}

/// The controller's configuration for `mission` (the paper's: three agents, two targets) flown
/// over `links`, one per vehicle: the agents on links 0 to 2, the targets on 3 and 4. It
/// holds (policy `hold`, no fallback) in real time with the default timing, no time limit,
/// no record; tests change what they exercise.
pub fn scripted_flight(mission: Mission, links: Vec<LinkTx>) -> FlightConfig {
    FlightConfig {
        agent_links: vec![0, 1, 2],
        target_links: vec![3, 4],
        links,
        forwards: Vec::new(),
        policy: Box::new(bridging::policy::Hold),
        fallback: None,
        time_scale: 1.0,
        max_duration: None,
        allow_missing: false,
        timing: Timing::default(),
        signing: None,
        tlog: Tlog::disabled(),
        decisions: None,
        status: None,
        observer: None,
        mission,
    }
}

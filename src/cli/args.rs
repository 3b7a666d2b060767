//! The command line as clap parses it: [`Cli`], one [`Command`] per subcommand and its flags,
//! raw (each as typed, with its help text). Nothing is checked here beyond what clap checks
//! (types, required and conflicting flags); [`super`] validates the values and dispatches.

use clap::{Args, Parser, Subcommand};
use std::path::PathBuf;

#[derive(Parser, Debug)]
#[command(name = "swarmctl", version, about = "MAVLink ground-control swarm controller for dynamic network bridging")]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Evaluate policies on the paper's protocol: seeded scenarios, coverage and return.
    Eval(EvalArgs),
    /// Mission file tools.
    #[command(subcommand)]
    Mission(MissionCommand),
    /// Fly a mission's vehicles over their MAVLink links.
    Fly(FlyArgs),
    /// Fly a mission against the bundled SITL, in-process over loopback MAVLink.
    Sim(SimArgs),
    /// Fly one UAV onboard (its companion computer): its own flight controller over --fc,
    /// the other agents heard over the mesh radio (--mesh); no ground station.
    Agent(AgentArgs),
    /// Broadcast a ground radio's (target's) position on the mesh, from its MAVLink
    /// GLOBAL_POSITION_INT: what the onboard agents need to know where the targets are.
    Beacon(BeaconArgs),
    /// Watch an onboard swarm from the ground: the vehicles' telemetry links and the mesh,
    /// coverage as heard; commands nothing (the end action only with --end-on-exit).
    Monitor(MonitorArgs),
    /// Play a recorded run directory in the live view (--serve), or draw its figure again (--svg).
    Replay(ReplayArgs),
    /// Stream a synthetic swarm of any size to the live view (its benchmark and large-swarm demo).
    ViewDemo(ViewDemoArgs),
}

#[derive(Args, Debug)]
pub struct ReplayArgs {
    /// A run directory (runs/MISSION-...) with report.json, decisions.jsonl and traffic.tlog.
    pub run_dir: PathBuf,
    /// Serve the replay in the live view at ADDR (HOST:PORT; port 0 picks a free one).
    #[arg(long, value_name = "ADDR")]
    pub serve: Option<String>,
    /// Mission seconds played per second (default: as the run was flown, its speedup).
    #[arg(long, value_name = "X")]
    pub speed: Option<f64>,
    /// Draw the run's trajectory.svg again from its record.
    #[arg(long)]
    pub svg: bool,
    /// The mission the run flew: needed for runs whose report does not record the map.
    #[arg(long, value_name = "FILE")]
    pub mission: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct ViewDemoArgs {
    /// Vehicles in the synthetic swarm, two of them targets.
    #[arg(long, default_value_t = 1000)]
    pub vehicles: usize,
    /// Serve the live view at ADDR (HOST:PORT; port 0 picks a free one).
    #[arg(long, value_name = "ADDR")]
    pub serve: String,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Stop after this many seconds (default: at Ctrl-C).
    #[arg(long, value_name = "SECS")]
    pub seconds: Option<f64>,
}

/// The default mission of `swarmctl sim`.
pub const DEFAULT_MISSION: &str = "missions/paper-3-agents.yaml";

#[derive(Args, Debug, Clone)]
pub struct FlightArgs {
    /// Policy: a built-in name or a bundle directory (default: the mission's). With
    /// `sim --episodes`, may be given more than once: each policy flies every scenario.
    #[arg(long = "policy", value_name = "NAME")]
    pub policy: Vec<String>,
    /// Decides for an agent whose policy errs, returns non-finite values or misses its deadline.
    #[arg(long)]
    pub fallback: Option<String>,
    /// Stop (with the end action) after this many seconds of mission time.
    #[arg(long, value_name = "SECS")]
    pub max_duration: Option<f64>,
    /// Fly even if some agents are missing or unhealthy at preflight.
    #[arg(long)]
    pub allow_missing: bool,
    /// Seconds to wait for every vehicle to be present and ready: 3D fix, EKF, prearm checks
    /// (default 120; ArduCopter refuses to arm for about 40 s after boot).
    #[arg(long, value_name = "SECS")]
    pub preflight_timeout: Option<f64>,
    /// Where to keep the record (default runs/MISSION-TIMESTAMP).
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// No live view, no summary.
    #[arg(long)]
    pub quiet: bool,
    /// Print the JSON report on stdout.
    #[arg(long)]
    pub json: bool,
    /// MAVLink 2 signing key file (32 bytes or 64 hex digits): sign output, drop unsigned input.
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// Relay every vehicle's traffic to another ground station (MAVProxy, QGroundControl)
    /// and its traffic back, as MAVProxy's `--out` does: `udp:HOST:PORT`. Repeatable.
    #[arg(long = "forward", value_name = "ADDR")]
    pub forwards: Vec<String>,
    /// Fly a learned policy on a swarm size outside the range its manifest was trained and
    /// validated on (refused with exit 3 otherwise).
    #[arg(long)]
    pub allow_untrained_size: bool,
    /// Run a learned policy's models once per node and once per agent, batch 1, as separate
    /// vehicles would, instead of once per decision for the whole swarm (the same decisions).
    #[arg(long)]
    pub per_agent_runs: bool,
    /// Serve a live view of the flight to a browser at ADDR (HOST:PORT, e.g. 127.0.0.1:8080;
    /// port 0 picks a free one): read-only, every asset in the binary.
    #[arg(long, value_name = "ADDR")]
    pub serve: Option<String>,
    /// Add one action to the live view: End mission (every vehicle gets its end action, as
    /// with Ctrl-C), behind a two-step confirmation.
    #[arg(long, requires = "serve")]
    pub serve_control: bool,
}

#[derive(Args, Debug)]
pub struct FlyArgs {
    #[arg(long)]
    pub mission: PathBuf,
    #[command(flatten)]
    pub flight: FlightArgs,
}

#[derive(Args, Debug)]
pub struct SimArgs {
    /// Mission file (default missions/paper-3-agents.yaml).
    #[arg(long)]
    pub mission: Option<PathBuf>,
    /// Simulated seconds per second, for the SITL and the controller alike (1 = real time).
    #[arg(long, default_value_t = 20.0)]
    pub speedup: f64,
    /// Fault injection YAML for the SITL (packet loss, latency, link cuts, failures).
    #[arg(long, value_name = "FILE")]
    pub faults: Option<PathBuf>,
    /// Seed of the simulated targets' motion (default: the mission's).
    #[arg(long)]
    pub seed: Option<u64>,
    /// One virtual clock for the SITL and the controller: the flight runs as fast as the CPU
    /// allows, and the same mission, policy, seed and fault file fly the same flight on any
    /// machine (the same decisions.jsonl, tlog and report, wall-clock fields aside). Only
    /// for missions whose every vehicle is `link: sim`. With --serve, held to --speedup.
    #[arg(long)]
    pub lockstep: bool,
    /// Fly the N scenarios that `swarmctl eval --mission M --mission-scenario` scores for
    /// targets' seeds --seed, --seed + 1, ... (default seed: the mission's), in lockstep,
    /// and print flown, ground-truth and task-model coverage side by side, per --policy.
    #[arg(long, value_name = "N")]
    pub episodes: Option<usize>,
    /// Flights at a time with --episodes (default: one per core).
    #[arg(long, value_name = "J", requires = "episodes")]
    pub jobs: Option<usize>,
    /// Distributed: one onboard agent per simulated UAV (each with only its own FC link and
    /// the SITL's emulated mesh radio), no ground station; coverage from the SITL's ground
    /// truth. Takes --policy, --max-duration, --preflight-timeout, --json, --quiet.
    #[arg(long)]
    pub onboard: bool,
    /// With --onboard: every agent starts knowing where the ground radios stand at launch,
    /// as an operator would brief them (the mission's `last_known`; here, the simulated
    /// radios' start positions). Without it, an agent knows a radio only once the swarm
    /// has heard it.
    #[arg(long, requires = "onboard")]
    pub brief_targets: bool,
    #[command(flatten)]
    pub flight: FlightArgs,
}

#[derive(Args, Debug)]
pub struct MonitorArgs {
    /// The mission file (the same as the agents'); its links are the vehicles' telemetry.
    #[arg(long)]
    pub mission: PathBuf,
    /// A mesh link to listen on, passively: udpbcast:ADDR:PORT (binds PORT).
    #[arg(long, value_name = "LINK")]
    pub mesh: Option<String>,
    /// On exit (Ctrl-C or --max-duration), send every agent the mission's end action
    /// (RTL or LAND). Without it, stopping the monitor only stops listening.
    #[arg(long)]
    pub end_on_exit: bool,
    /// Stop after this many seconds (of mission time).
    #[arg(long, value_name = "SECS")]
    pub max_duration: Option<f64>,
    /// Print the report as one JSON object.
    #[arg(long)]
    pub json: bool,
    #[arg(long, short)]
    pub quiet: bool,
    /// Simulated seconds per second, for a SITL run faster than real time (as the agents').
    #[arg(long, value_name = "X", default_value_t = 1.0)]
    pub speedup: f64,
    /// MAVLink 2 signing key file for the mesh (32 raw bytes or 64 hex digits; the same on
    /// every agent, beacon and monitor of the swarm): what is sent is signed, what is unsigned
    /// or wrongly signed is refused.
    #[arg(long, value_name = "FILE")]
    pub mesh_signing_key: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct BeaconArgs {
    /// The mission file (the same as the agents').
    #[arg(long)]
    pub mission: PathBuf,
    /// The target's system id (one of the mission's targets).
    #[arg(long)]
    pub sysid: u8,
    /// Where the target's MAVLink arrives (default: the mission's link for it).
    #[arg(long, value_name = "LINK")]
    pub from: Option<String>,
    /// The mesh radio's network, as for `swarmctl agent`.
    #[arg(long, value_name = "LINK")]
    pub mesh: String,
    /// Stop after this many seconds (of mission time; default: until Ctrl-C).
    #[arg(long, value_name = "SECS")]
    pub max_duration: Option<f64>,
    /// MAVLink 2 signing key file for the mesh (32 raw bytes or 64 hex digits; the same on
    /// every agent, beacon and monitor of the swarm): what is sent is signed, what is unsigned
    /// or wrongly signed is refused.
    #[arg(long, value_name = "FILE")]
    pub mesh_signing_key: Option<PathBuf>,
    /// Simulated seconds per second, for a SITL run faster than real time (swarm-sitl
    /// --speedup X): every agent and beacon of the swarm must be given the same X. 1 in the field.
    #[arg(long, value_name = "X", default_value_t = 1.0)]
    pub speedup: f64,
}

#[derive(Args, Debug)]
pub struct AgentArgs {
    /// The mission file (the same on every UAV).
    #[arg(long)]
    pub mission: PathBuf,
    /// This UAV's system id (one of the mission's agents).
    #[arg(long)]
    pub sysid: u8,
    /// The flight controller's link: serial:/dev/ttyAMA0:921600, udpin:0.0.0.0:14550, tcp:HOST:PORT, ...
    #[arg(long, value_name = "LINK")]
    pub fc: String,
    /// The mesh radio's network: udpbcast:ADDR:PORT (broadcast on the mesh LAN) or udpout:HOST:PORT.
    #[arg(long, value_name = "LINK")]
    pub mesh: String,
    /// DGN bundle directory, or `dgn` for the shipped one (default: the mission's policy).
    #[arg(long)]
    pub policy: Option<String>,
    /// Stop (with the end action) after this many seconds.
    #[arg(long, value_name = "SECS")]
    pub max_duration: Option<f64>,
    /// Seconds to wait for the flight controller to be present and ready (default 120).
    #[arg(long, value_name = "SECS")]
    pub preflight_timeout: Option<f64>,
    /// MAVLink 2 signing key file for the FC link.
    #[arg(long, value_name = "FILE")]
    pub signing_key: Option<PathBuf>,
    /// MAVLink 2 signing key file for the mesh (32 raw bytes or 64 hex digits; the same on
    /// every agent, beacon and monitor of the swarm): what is sent is signed, what is unsigned
    /// or wrongly signed is refused.
    #[arg(long, value_name = "FILE")]
    pub mesh_signing_key: Option<PathBuf>,
    /// Write the FC link's traffic to this .tlog.
    #[arg(long, value_name = "FILE")]
    pub tlog: Option<PathBuf>,
    /// Print the JSON report on stdout.
    #[arg(long)]
    pub json: bool,
    /// Fly a learned policy on a swarm size outside the range its manifest was trained on.
    #[arg(long)]
    pub allow_untrained_size: bool,
    /// Simulated seconds per second, for a SITL run faster than real time (swarm-sitl
    /// --speedup X): every agent and beacon of the swarm must be given the same X. 1 in the field.
    #[arg(long, value_name = "X", default_value_t = 1.0)]
    pub speedup: f64,
}

#[derive(Subcommand, Debug)]
pub enum MissionCommand {
    /// Validate mission files and SITL fault files (a top-level `faults:` key): exit 0 when
    /// valid, 2 with FILE:LINE:COLUMN errors otherwise.
    Check {
        #[arg(required = true)]
        files: Vec<PathBuf>,
    },
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// A built-in policy (heuristic, heuristic-paper, heuristic-paper-literal, heuristic-tree,
    /// random, hold) or a policy bundle directory; repeat to compare. Default: every built-in
    /// but heuristic-tree, and the shipped learned policy policies/dgn when run from the
    /// repository; with more than two targets, heuristic-tree, random and hold.
    #[arg(long = "policy", value_name = "NAME_OR_BUNDLE")]
    pub policies: Vec<String>,
    /// Per-agent fallback for decisions a policy cannot make (default: hold).
    #[arg(long, value_name = "NAME")]
    pub fallback: Option<String>,
    /// Number of seeded scenarios (the paper: 100).
    #[arg(long, default_value_t = 100)]
    pub episodes: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Number of agents (the paper: 3).
    #[arg(long, default_value_t = 3)]
    pub agents: usize,
    /// Number of targets K to join (the paper: 2). With more, coverage is the share of steps
    /// at which all targets are connected, and the table adds the share of connected pairs.
    #[arg(long, default_value_t = 2)]
    pub targets: usize,
    /// Take the task (agents' bases, range, step, episode length, targets and their motion)
    /// from a mission file.
    #[arg(long, value_name = "FILE", conflicts_with_all = ["agents", "targets"])]
    pub mission: Option<PathBuf>,
    /// Evaluate only the scenario that `swarmctl sim` (or `fly` against `swarm-sitl`) flies for
    /// the mission, the one of its targets' seed: the task model's figure for that run
    /// (`sim --json` reports it as `eval_coverage_pct_same_seed`).
    #[arg(long, requires = "mission", conflicts_with_all = ["episodes", "seed"])]
    pub mission_scenario: bool,
    /// Print the results as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Write SVG figures (trajectories per policy, coverage comparison) into DIR.
    #[arg(long, value_name = "DIR")]
    pub plots: Option<PathBuf>,
    /// Evaluate a learned policy on a swarm size outside the range its manifest was trained
    /// and validated on (refused with exit 3 otherwise).
    #[arg(long)]
    pub allow_untrained_size: bool,
    /// Run a learned policy's models once per node and once per agent, batch 1, as separate
    /// vehicles would, instead of once per decision for the whole swarm (the same decisions).
    #[arg(long)]
    pub per_agent_runs: bool,
}

//! The live view in a browser (`--serve ADDR` on `fly`, `sim`, `replay` and `view-demo`): a
//! map of the mission in metres with the geofence, every vehicle with its state, the links of
//! the communication graph, the T1-T2 path, trails, the coverage strip.
//!
//! The boundary: a source publishes [`state::Snapshot`]s through a [`publish::Publisher`]
//! (latest value wins, never blocks); the [`server`] renders each one once to JSON (adding the
//! graph and the path) and serves the embedded page, the state and its event stream. The
//! flight hub knows the view only as its [`crate::flight::Observer`], which the publisher
//! implements (in [`crate::flight::FlightConfig::observer`]): it publishes at each decision and at most
//! [`publish::DEFAULT_RATE_HZ`] times a second between them, and nothing here can slow it.
//! [`replay`] plays a run directory through the same publisher; [`demo`] makes a synthetic
//! swarm of any size, for the browser benchmark and the large-swarm screenshot.
//!
//! The page itself (`page/`: `index.html`, `view.js`, `view.css`) is embedded with
//! `include_str!` and draws on one `<canvas>`; it exposes `window.swarmView` for tests.

pub mod demo;
pub mod publish;
pub mod replay;
pub mod server;
pub mod state;

pub use publish::Publisher;
pub use server::{ServeError, ViewServer};
pub use state::{MapInfo, Snapshot};

/// `--serve ADDR` and `--serve-control`, as given.
#[derive(Debug, Clone)]
pub struct ServeOptions {
    pub addr: String,
    pub control: bool,
}

/// Binds the view at `opts.addr` for `map` and announces it on stderr; returns the publisher
/// to hand to the source and the server to stop at the end.
pub async fn start(opts: &ServeOptions, map: MapInfo) -> Result<(Publisher, ViewServer), ServeError> {
    let (publisher, snapshots) = Publisher::new(publish::DEFAULT_RATE_HZ);
    let server = server::start(&opts.addr, map, snapshots, opts.control).await?;
    let control = if opts.control { " (with the End mission action)" } else { " (read-only)" };
    eprintln!("swarmctl: live view at http://{}/{control}", server.addr);
    Ok((publisher, server))
}

/// `swarmctl replay`, validated by the CLI.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub run_dir: std::path::PathBuf,
    pub serve: Option<String>,
    pub speed: Option<f64>,
    pub svg: bool,
    pub mission: Option<std::path::PathBuf>,
}

fn runtime() -> Result<tokio::runtime::Runtime, Failure> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .map_err(|e| Failure::Runtime(format!("swarmctl: cannot start the runtime: {e}")))
}


use crate::exit::Failure;

/// `swarmctl replay RUN_DIR`: loads and checks the run, then draws its figure (`--svg`) and/or
/// plays it in the live view (`--serve`), serving the final state until Ctrl-C or SIGTERM
/// ([`crate::shutdown::signal`]; exit 0).
pub fn replay_command(o: ReplayOptions) -> Result<(), Failure> {
    let mission = match &o.mission {
        Some(p) => Some(swarm_mission::Mission::load(p).map_err(|e| Failure::Invalid(e.to_string()))?),
        None => None,
    };
    let run = replay::Run::load(&o.run_dir, mission.as_ref()).map_err(|e| Failure::Invalid(format!("swarmctl replay: {e}")))?;
    for w in &run.warnings {
        eprintln!("swarmctl replay: warning: {w}");
    }
    if o.svg {
        let path = run.dir.join("trajectory.svg");
        std::fs::write(&path, run.trajectory_svg()).map_err(|e| Failure::Runtime(format!("swarmctl replay: cannot write {}: {e}", path.display())))?;
        println!("{}", path.display());
    }
    let Some(addr) = o.serve else { return Ok(()) };
    let speed = o.speed.unwrap_or(run.time_scale);
    runtime()?.block_on(async {
        // Listening before the address is announced: a signal from then on stops the replay.
        let stop = crate::shutdown::signal();
        tokio::pin!(stop);
        let (mut publisher, server) = start(&ServeOptions { addr, control: false }, run.map_info()).await.map_err(|e| Failure::Link(format!("swarmctl replay: {e}")))?;
        eprintln!("swarmctl replay: {} decisions over {:.0} mission seconds, at {speed} mission seconds per second", run.decisions.len(), run.end_t());
        if run.play(&mut publisher, speed, &mut stop).await == replay::Played::ToTheEnd {
            eprintln!("swarmctl replay: over; serving the final state until Ctrl-C or SIGTERM");
            stop.await;
        }
        drop(publisher);
        server.stop(std::time::Duration::from_secs(2)).await;
        Ok(())
    })
}

/// `swarmctl view-demo`: the synthetic swarm in the live view until `duration`, Ctrl-C or
/// SIGTERM ([`crate::shutdown::signal`]; exit 0).
pub fn demo_command(vehicles: usize, seed: u64, addr: &str, duration: Option<std::time::Duration>) -> Result<(), Failure> {
    runtime()?.block_on(async {
        // Listening before the address is announced: a signal from then on stops the demo.
        let stop = crate::shutdown::signal();
        let (mut publisher, server) = start(&ServeOptions { addr: addr.to_string(), control: false }, demo::map_info(vehicles)).await.map_err(|e| Failure::Link(format!("swarmctl view-demo: {e}")))?;
        demo::stream(vehicles, seed, &mut publisher, duration, stop).await;
        drop(publisher);
        server.stop(std::time::Duration::from_secs(2)).await;
        Ok(())
    })
}

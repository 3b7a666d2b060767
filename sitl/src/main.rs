//! `swarm-sitl`: run the bundled SITL from the command line.
//!
//! Arguments are parsed in two stages: clap reads the raw flags, [`build_config`] turns
//! them (and a mission file, and a faults file) into a checked [`SitlConfig`]. At start the
//! binary prints one JSON line per vehicle with its actual ports (and, with `--mesh`, its
//! mesh radio's), then `READY`, so that a harness using OS-chosen ports (`--tcp-base 0
//! --udp-base 0`) knows where to connect.
//!
//! Logs (mode changes, status texts, failsafes, scheduled faults) go to stderr through
//! `tracing`; `RUST_LOG=swarm_sitl=debug` adds every command answered and every new peer.
//!
//! Exit codes: 0 after `--duration` or a clean stop; 1 on a runtime error (a port already
//! in use, a socket failure); 2 on bad arguments or configuration.

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand};
use std::net::{IpAddr, SocketAddr, ToSocketAddrs};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use swarm_sitl::fault::{BatteryFault, GpsLoss, LinkCut, LinkFault, ModeChange, ModeRef, Reboot, Selector, TelemetryStop, VehicleFailure, VehicleRef};
use swarm_sitl::mode::CopterMode;
use swarm_sitl::{BatteryLevel, Failure, Geo, Sitl, SitlConfig, StopHandle, CMAC};

#[derive(Parser, Debug)]
#[command(name = "swarm-sitl", version, about = "A kinematic MAVLink SITL emulating a swarm of ArduCopters or PX4 copters (see sitl/README.md)")]
struct Cli {
    #[command(subcommand)]
    command: Option<Cmd>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(Subcommand, Debug)]
enum Cmd {
    /// Scale benchmark: N vehicles sending telemetry to a local sink, in real time.
    Bench {
        #[arg(long, default_value_t = 1000)]
        vehicles: usize,
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Also serve TCP on OS-chosen ports (one listener per vehicle).
        #[arg(long)]
        tcp: bool,
    },
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// Copters to simulate (ignored with --mission).
    #[arg(long, default_value_t = 1)]
    vehicles: usize,
    /// Ground targets moved by the task model's U_T: 0 or 2.
    #[arg(long, default_value_t = 0)]
    targets: usize,
    /// South-west corner of the map and base of the swarm: LAT,LON,ALT (AMSL).
    #[arg(long, value_parser = parse_geo)]
    origin: Option<Geo>,
    /// Place vehicles from a mission file (its `sim` agents and targets).
    #[arg(long)]
    mission: Option<PathBuf>,
    /// Seed of the fault generators, and of the targets without --mission.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    speedup: f64,
    /// Address the listening sockets bind to.
    #[arg(long, default_value = "127.0.0.1")]
    bind: IpAddr,
    /// TCP port of place 0; place i serves base + 10*i (ArduPilot's convention, the default
    /// 5760). 0: OS-chosen.
    #[arg(long)]
    tcp_base: Option<u16>,
    /// Serve no TCP.
    #[arg(long)]
    no_tcp: bool,
    /// UDP port of place 0; place i listens on base + i. 0: OS-chosen.
    #[arg(long)]
    udp_base: Option<u16>,
    /// Every vehicle sends to this GCS address from its own UDP socket (network k: port + k).
    #[arg(long = "out", value_name = "udp:HOST:PORT")]
    out: Vec<String>,
    /// The autopilot every copter answers as: ardupilot (ArduCopter 4.5, the default) or px4
    /// (PX4 v1.15: its modes, OFFBOARD, parameters, failsafes; see sitl/README.md). With px4
    /// and no port flag, PX4 SITL's ports (--px4-ports).
    #[arg(long, default_value = "ardupilot", value_name = "AUTOPILOT")]
    autopilot: swarm_sitl::Autopilot,
    /// One vehicle's autopilot, VEHICLE=AUTOPILOT (e.g. 2=px4; a mixed swarm). Wins over
    /// --autopilot.
    #[arg(long = "autopilot-for", value_name = "VEHICLE=AUTOPILOT")]
    autopilot_for: Vec<String>,
    /// PX4 SITL's ports: no TCP; place i listens on UDP 18570+i and sends to the GCS at
    /// 127.0.0.1:14550 and to the offboard API (MAVSDK, MAVROS) at 127.0.0.1:14540+i.
    #[arg(long)]
    px4_ports: bool,
    /// PX4's offboard API link at another base: place i also sends to HOST:PORT+i.
    #[arg(long = "offboard-out", value_name = "udp:HOST:PORT")]
    offboard_out: Option<String>,
    /// A parameter for every copter, NAME=VALUE (e.g. FS_GCS_ENABLE=1).
    #[arg(long = "param", value_name = "NAME=VALUE")]
    params: Vec<String>,
    /// Simulated seconds after boot before the GPS gets its fix.
    #[arg(long, default_value_t = 2.0)]
    gps_lock: f64,
    /// Simulated seconds after boot before the EKF uses the GPS (home set, arming possible):
    /// every copter's SIM_EKF_READY_S. ArduCopter takes about 40.
    #[arg(long, default_value_t = swarm_sitl::config::DEFAULT_EKF_READY_S)]
    ekf_ready: f64,
    /// Faults from a YAML file (a `faults:` section, see sitl/README.md).
    #[arg(long)]
    faults: Option<PathBuf>,
    /// Packet loss on every link, percent.
    #[arg(long)]
    loss: Option<f64>,
    /// Latency on every link, milliseconds.
    #[arg(long)]
    latency: Option<f64>,
    /// Jitter on every link, milliseconds.
    #[arg(long)]
    jitter: Option<f64>,
    /// Cut a vehicle's link: VEHICLE@FROM[-TO] (seconds), e.g. 2@10-20.
    #[arg(long = "cut")]
    cuts: Vec<String>,
    /// Fail a vehicle: VEHICLE@T:silent or VEHICLE@T:fall.
    #[arg(long = "fail")]
    fails: Vec<String>,
    /// GPS loss: VEHICLE@FROM[-TO].
    #[arg(long = "gps-loss")]
    gps_loss: Vec<String>,
    /// A pilot's RC mode switch: VEHICLE@T:MODE, e.g. 2@60:LOITER.
    #[arg(long = "mode-change")]
    mode_changes: Vec<String>,
    /// Battery failsafe: VEHICLE@T or VEHICLE@T:critical.
    #[arg(long = "battery")]
    battery: Vec<String>,
    /// Autopilot reboot: VEHICLE@T, down 2 s, or VEHICLE@T:DOWN_S.
    #[arg(long = "reboot")]
    reboots: Vec<String>,
    /// Telemetry streams stop (HEARTBEAT goes on): VEHICLE@T.
    #[arg(long = "telemetry-stop")]
    telemetry_stops: Vec<String>,
    /// Stop after this many wall-clock seconds.
    #[arg(long)]
    duration: Option<f64>,
    /// MAVLink 2 signing key file (32 raw bytes or 64 hex digits), as swarmctl's: every
    /// vehicle signs what it sends and refuses unsigned or wrongly signed frames.
    #[arg(long, value_name = "FILE")]
    signing_key: Option<std::path::PathBuf>,
    /// Emulate the mesh radio of the onboard mode (needs --mission: its comm_range is the
    /// radio's range): one UDP socket per copter's radio and per target's ground radio, each
    /// vehicle's line giving it as "mesh" (`swarmctl agent --mesh udpout:ADDR`).
    #[arg(long)]
    mesh: bool,
    /// With --mesh: the ground radios send only what is written to their sockets (run a
    /// `swarmctl beacon` per target, as in the field) instead of beaconing the targets
    /// themselves.
    #[arg(long, requires = "mesh")]
    external_beacons: bool,
}

fn parse_geo(s: &str) -> Result<Geo, String> {
    let v: Vec<f64> = s.split(',').map(|x| x.trim().parse::<f64>()).collect::<Result<_, _>>().map_err(|_| format!("`{s}`: expected LAT,LON,ALT"))?;
    match v[..] {
        [lat, lon, alt] if lat.abs() <= 90.0 && lon.abs() <= 180.0 && alt.is_finite() => Ok(Geo { lat, lon, alt }),
        _ => Err(format!("`{s}`: expected LAT,LON,ALT with |LAT| <= 90 and |LON| <= 180")),
    }
}

fn parse_out(s: &str) -> Result<SocketAddr> {
    let rest = s.strip_prefix("udp:").or_else(|| s.strip_prefix("udpout:")).unwrap_or(s);
    rest.to_socket_addrs()
        .with_context(|| format!("--out {s}: expected udp:HOST:PORT"))?
        .next()
        .with_context(|| format!("--out {s}: host has no address"))
}

/// `VEHICLE@FROM[-TO]` -> (vehicle, from, to).
fn parse_window(flag: &str, s: &str) -> Result<(VehicleRef, f64, Option<f64>)> {
    let err = || format!("--{flag} {s}: expected VEHICLE@FROM[-TO], e.g. 2@10-20 or 1:3@5");
    let (v, t) = s.split_once('@').with_context(err)?;
    let vehicle: VehicleRef = v.parse().map_err(anyhow::Error::msg).with_context(err)?;
    let (from, to) = match t.split_once('-') {
        Some((a, b)) => (a.parse::<f64>().with_context(err)?, Some(b.parse::<f64>().with_context(err)?)),
        None => (t.parse::<f64>().with_context(err)?, None),
    };
    Ok((vehicle, from, to))
}

fn build_config(a: &RunArgs) -> Result<SitlConfig> {
    let mission = match &a.mission {
        Some(path) => Some(swarm_mission::Mission::load(path).map_err(|e| anyhow::anyhow!("{e}"))?),
        None => None,
    };
    let mut cfg = match &mission {
        Some(m) => swarm_sitl::mission::config_from_mission(m, a.seed),
        None => {
            if a.targets != 0 && a.targets != 2 {
                bail!("--targets {}: the task has two targets; use 0 or 2", a.targets);
            }
            SitlConfig::swarm(a.vehicles, a.targets == 2, a.origin.unwrap_or(CMAC), a.seed)
        }
    };
    if a.mesh {
        let Some(m) = &mission else { bail!("--mesh needs --mission: the mesh radio's range is the mission's comm_range") };
        let mut spec = swarm_sitl::mission::mesh_from_mission(m);
        spec.sitl_beacons = !a.external_beacons;
        cfg.mesh = Some(spec);
    }
    cfg.speedup = a.speedup;
    cfg.gps_lock_s = a.gps_lock;
    cfg.ekf_ready_s = a.ekf_ready;
    cfg.set_autopilot(a.autopilot);
    for f in &a.autopilot_for {
        let err = || format!("--autopilot-for {f}: expected VEHICLE=AUTOPILOT, e.g. 2=px4");
        let (v, ap) = f.split_once('=').with_context(err)?;
        let v: swarm_sitl::fault::VehicleRef = v.parse().map_err(anyhow::Error::msg).with_context(err)?;
        let ap: swarm_sitl::Autopilot = ap.parse().map_err(anyhow::Error::msg).with_context(err)?;
        let Some(spec) = cfg.vehicles.iter_mut().find(|s| s.id == v.0 && s.kind == swarm_sitl::VehicleKind::Copter) else {
            bail!("--autopilot-for {f}: no copter {} in this run", v.0);
        };
        spec.autopilot = ap;
    }
    let port_flags = a.tcp_base.is_some() || a.no_tcp || a.udp_base.is_some() || !a.out.is_empty();
    if a.px4_ports || (a.autopilot == swarm_sitl::Autopilot::Px4 && !port_flags) {
        cfg.use_px4_ports();
    }
    cfg.endpoints.bind = a.bind;
    if a.tcp_base.is_some() || a.no_tcp || !a.px4_ports && cfg.offboard_out.is_none() {
        cfg.endpoints.tcp_base = (!a.no_tcp).then_some(a.tcp_base.unwrap_or(5760));
    }
    if a.udp_base.is_some() {
        cfg.endpoints.udp_base = a.udp_base;
    }
    if !a.out.is_empty() {
        cfg.endpoints.out = a.out.iter().map(|s| parse_out(s)).collect::<Result<_>>()?;
    }
    if let Some(o) = &a.offboard_out {
        cfg.offboard_out = Some(parse_out(o).context("--offboard-out")?);
    }
    for p in &a.params {
        let (name, value) = p.split_once('=').with_context(|| format!("--param {p}: expected NAME=VALUE"))?;
        let value: f32 = value.trim().parse().with_context(|| format!("--param {p}: `{value}` is not a number"))?;
        cfg.params.push((name.trim().to_string(), value));
    }
    if let Some(path) = &a.signing_key {
        let bytes = std::fs::read(path).with_context(|| format!("--signing-key {}", path.display()))?;
        let key = swarm_sitl::mav_signing::Key::from_file_bytes(&bytes).map_err(|e| anyhow::anyhow!("--signing-key {}: {e}", path.display()))?;
        cfg.signing_key = Some(key);
    }
    if let Some(path) = &a.faults {
        cfg.faults = swarm_sitl::FaultConfig::load(path)?;
    }
    if a.loss.is_some() || a.latency.is_some() || a.jitter.is_some() {
        cfg.faults.links.push(LinkFault {
            vehicles: Selector::All,
            loss_pct: a.loss.unwrap_or(0.0),
            latency_ms: a.latency.unwrap_or(0.0),
            jitter_ms: a.jitter.unwrap_or(0.0),
        });
    }
    for c in &a.cuts {
        let (v, at_s, restore_s) = parse_window("cut", c)?;
        cfg.faults.cuts.push(LinkCut { vehicles: Selector::Some(vec![v]), at_s, restore_s });
    }
    for g in &a.gps_loss {
        let (v, at_s, restore_s) = parse_window("gps-loss", g)?;
        cfg.faults.gps_loss.push(GpsLoss { vehicles: Selector::Some(vec![v]), at_s, restore_s });
    }
    for f in &a.fails {
        let err = || format!("--fail {f}: expected VEHICLE@T:silent or VEHICLE@T:fall");
        let (w, kind) = f.rsplit_once(':').with_context(err)?;
        let kind = match kind {
            "silent" => Failure::Silent,
            "fall" => Failure::Fall,
            _ => bail!(err()),
        };
        let (vehicle, at_s, _) = parse_window("fail", w)?;
        cfg.faults.failures.push(VehicleFailure { vehicle, at_s, kind });
    }
    for m in &a.mode_changes {
        let err = || format!("--mode-change {m}: expected VEHICLE@T:MODE, e.g. 2@60:LOITER");
        let (w, mode) = m.rsplit_once(':').with_context(err)?;
        let mode = CopterMode::parse(mode).filter(|m| m.is_simulated()).with_context(err)?;
        let (vehicle, at_s, _) = parse_window("mode-change", w)?;
        cfg.faults.mode_changes.push(ModeChange { vehicle, at_s, mode: ModeRef(mode) });
    }
    for b in &a.battery {
        let (w, level) = match b.rsplit_once(':') {
            Some((w, "critical")) => (w, BatteryLevel::Critical),
            Some((w, "low")) => (w, BatteryLevel::Low),
            _ => (b.as_str(), BatteryLevel::Low),
        };
        let (vehicle, at_s, _) = parse_window("battery", w)?;
        cfg.faults.battery.push(BatteryFault { vehicle, at_s, level });
    }
    for r in &a.reboots {
        let err = || format!("--reboot {r}: expected VEHICLE@T or VEHICLE@T:DOWN_S");
        let (w, down_s) = match r.split_once('@').and_then(|(_, t)| t.split_once(':')).map(|(_, d)| d) {
            Some(d) => (&r[..r.len() - d.len() - 1], d.parse::<f64>().ok().with_context(err)?),
            None => (r.as_str(), swarm_sitl::fault::DEFAULT_REBOOT_DOWN_S),
        };
        let (vehicle, at_s, _) = parse_window("reboot", w)?;
        cfg.faults.reboots.push(Reboot { vehicle, at_s, down_s });
    }
    for t in &a.telemetry_stops {
        let (vehicle, at_s, _) = parse_window("telemetry-stop", t)?;
        cfg.faults.telemetry_stops.push(TelemetryStop { vehicle, at_s });
    }
    cfg.validate().context("invalid configuration")?;
    Ok(cfg)
}

fn run(a: &RunArgs) -> Result<()> {
    let cfg = build_config(a).map_err(|e| Exit::Usage(format!("{e:#}")))?;
    let kinds: Vec<_> = cfg.vehicles.iter().map(|v| v.kind).collect();
    let autopilots: Vec<_> = cfg.vehicles.iter().map(|v| (v.kind == swarm_sitl::VehicleKind::Copter).then_some(v.autopilot)).collect();
    let mut sitl = Sitl::bind(cfg).context("starting the SITL")?;
    for ep in sitl.endpoints() {
        let line = serde_json::json!({
            "place": ep.place,
            "network": ep.id.network,
            "sysid": ep.id.sysid,
            "kind": kinds[ep.place],
            "autopilot": autopilots[ep.place],
            "tcp": ep.tcp.map(|a| a.to_string()),
            "udp": ep.udp.map(|a| a.to_string()),
            "out": ep.out.iter().map(|a| a.to_string()).collect::<Vec<_>>(),
            "mesh": sitl.mesh_endpoints().iter().find(|m| m.place == ep.place).map(|m| m.addr.to_string()),
        });
        println!("{line}");
    }
    println!("READY");
    let stop = StopHandle::new();
    if let Some(d) = a.duration {
        let s = stop.clone();
        let deadline = Instant::now() + Duration::from_secs_f64(d.max(0.0));
        std::thread::spawn(move || {
            while Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(50));
            }
            s.stop();
        });
    }
    sitl.run(&stop).context("running the SITL")?;
    Ok(())
}

#[derive(Debug, thiserror::Error)]
enum Exit {
    #[error("{0}")]
    Usage(String),
}

fn main() {
    let cli = Cli::parse();
    // Logs go to stderr: stdout carries the endpoint lines a harness reads.
    let filter = tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("swarm_sitl=info"));
    // Colours only on a terminal (and not with NO_COLOR set): a redirected log holds no escapes.
    // Each line names its target (`swarm_sitl::...`), so it reads apart from a controller's.
    let colour = std::io::IsTerminal::is_terminal(&std::io::stderr()) && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty());
    tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(colour).with_target(true).init();
    let r = match &cli.command {
        Some(Cmd::Bench { vehicles, seconds, tcp }) => swarm_sitl::bench::measure(*vehicles, *seconds, *tcp).map(|report| {
            println!("{report}");
        }),
        None => run(&cli.run),
    };
    if let Err(e) = r {
        eprintln!("swarm-sitl: {e:#}");
        let code = if e.downcast_ref::<Exit>().is_some() { 2 } else { 1 };
        std::process::exit(code);
    }
}

//! `swarmctl beacon`: a ground radio's beacon in the field, what the SITL does for simulated
//! targets ([`swarm_sitl::mesh`]).
//!
//! A target of the mission (a ground station the swarm bridges) reports its position over
//! MAVLink (GLOBAL_POSITION_INT from its own GPS, on the link the mission gives it); the beacon
//! broadcasts it on the mesh as SWARM_MESH_TARGET, first-hand (hops 0) with its age,
//! [`swarm_mesh::BEACONS_PER_PERIOD`] times a decision period, as the target's own system id. A position older than [`MAX_AGE`] is not
//! beaconed (the agents keep the last one they heard, with its age). [`run_beacon`]'s inputs
//! are its arguments: the link's frames, the mesh socket, the clock.

use super::mesh_link::MeshSocket;
use crate::link::LinkEvent;
use mavlink::dialects::ardupilotmega::MavMessage;
use std::time::Duration;
use swarm_mesh::{Header, MeshMessage, TargetPosition, MESH_COMPONENT};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// A position older than this (mission time) is not beaconed.
pub const MAX_AGE: Duration = Duration::from_secs(10);

/// What a beacon did.
#[derive(Debug, Clone, Default, PartialEq, Eq, serde::Serialize)]
pub struct BeaconReport {
    pub positions_heard: u64,
    pub beacons_sent: u64,
    /// Beacon times skipped for want of a fresh position.
    pub skipped: u64,
}

/// Beacons target `target` (system id `sysid`) every `period` until `shutdown` or the link
/// closes; `time_scale` is the simulated seconds per second (1 in the field).
pub async fn run_beacon(
    sysid: u8,
    target: u8,
    mut events: mpsc::Receiver<LinkEvent>,
    mesh: MeshSocket,
    period: Duration,
    time_scale: f64,
    mut seal: super::seal::Seal,
    shutdown: impl std::future::Future<Output = ()>,
) -> BeaconReport {
    tokio::pin!(shutdown);
    let mut report = BeaconReport::default();
    let mut last: Option<([i32; 3], Instant)> = None;
    let mut tick = tokio::time::interval(period.max(Duration::from_millis(1)));
    tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Delay);
    let mut sequence = 0u8;
    loop {
        tokio::select! {
            _ = &mut shutdown => break,
            ev = events.recv() => {
                let Some(ev) = ev else { break };
                if let MavMessage::GLOBAL_POSITION_INT(p) = &ev.inbound.message {
                    if u32::from(ev.inbound.header.system_id) == u32::from(sysid) && !(p.lat == 0 && p.lon == 0) {
                        last = Some(([p.lat, p.lon, p.alt], ev.at));
                        report.positions_heard += 1;
                    }
                }
            }
            _ = tick.tick() => {
                let now = Instant::now();
                let fresh = last.map(|(at, t)| (at, now.saturating_duration_since(t).mul_f64(time_scale))).filter(|(_, age)| *age <= MAX_AGE);
                let Some((at, age)) = fresh else {
                    report.skipped += 1;
                    continue;
                };
                sequence = sequence.wrapping_add(1);
                let msg = TargetPosition { age_ms: age.as_millis().min(u32::MAX as u128) as u32, lat: at[0], lon: at[1], alt: at[2], target, hops: 0 };
                let bytes = seal.encode(Header { sequence, system_id: sysid, component_id: MESH_COMPONENT }, &MeshMessage::Target(msg));
                if mesh.socket.send_to(&bytes, mesh.dest).await.is_ok() {
                    report.beacons_sent += 1;
                }
            }
        }
    }
    report
}

/// What `swarmctl beacon` was asked.
pub struct BeaconOptions {
    pub mission: std::path::PathBuf,
    pub sysid: u8,
    /// Where the target's MAVLink arrives (default: the mission's link for it).
    pub from: Option<String>,
    pub mesh: String,
    /// Mission time after which it stops (none: until Ctrl-C).
    pub max_duration: Option<std::time::Duration>,
    /// Simulated seconds per second (a SITL's speedup; 1 in the field).
    pub speedup: f64,
    /// The mesh signing key file ([`super::seal`]): every beacon signed.
    pub mesh_signing_key: Option<std::path::PathBuf>,
}

/// Runs a beacon until Ctrl-C or SIGTERM (exit 130) or `max_duration`, and says what it sent.
pub fn beacon_command(opts: BeaconOptions) -> Result<BeaconReport, crate::exit::Failure> {
    use crate::exit::Failure;
    let mission = swarm_mission::Mission::load(&opts.mission).map_err(|e| Failure::Invalid(e.to_string()))?;
    let (k, t) = mission.targets.iter().enumerate().find(|(_, t)| t.id.sysid == opts.sysid).ok_or_else(|| {
        let ids: Vec<String> = mission.targets.iter().map(|t| t.id.sysid.to_string()).collect();
        Failure::Invalid(format!("swarmctl beacon: --sysid {}: not a target of {} (its targets: {})", opts.sysid, opts.mission.display(), ids.join(", ")))
    })?;
    let link = match &opts.from {
        Some(s) => swarm_mission::Link::parse(s).map_err(|e| Failure::Invalid(format!("swarmctl beacon: --from: {e}")))?,
        None => t.link.clone(),
    };
    if link.is_sim() {
        return Err(Failure::Invalid("swarmctl beacon: the target's link is `sim`: give --from LINK (simulated targets beacon from the SITL)".into()));
    }
    let mesh_link: super::mesh_link::MeshLink = opts.mesh.parse().map_err(|e| Failure::Invalid(format!("swarmctl beacon: --mesh {e}")))?;
    let period = (mission.decision_period / swarm_mesh::BEACONS_PER_PERIOD).div_f64(opts.speedup);
    let mesh_signing = crate::mav::load_optional_signing_key(opts.mesh_signing_key.as_deref()).map_err(|e| Failure::Invalid(format!("swarmctl beacon: --mesh-signing-key: {e}")))?;
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build().map_err(|e| Failure::Runtime(format!("swarmctl: cannot start the runtime: {e}")))?;
    let (r, signalled) = runtime.block_on(async {
        let mesh = mesh_link.open().await.map_err(|e| Failure::Link(format!("swarmctl beacon: --mesh {mesh_link}: {e}")))?;
        let (tx, rx) = mpsc::channel(256);
        let link = crate::link::open(0, &link, None, tx, std::sync::Arc::new(crate::link::LinkStats::default()), 16).await.map_err(|e| Failure::Link(format!("swarmctl beacon: {e}")))?;
        // A GCS heartbeat every second, as MAVProxy sends, so that a UDP endpoint learns
        // where to send the target's telemetry; from the monitor's system id, which no
        // vehicle's GCS failsafe watches.
        let mut enc = crate::mav::Encoder::new(super::monitor::monitor_sysid(&mission), mission.gcs_compid, None);
        let beat = Duration::from_secs(1).div_f64(opts.speedup);
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(beat);
            loop {
                tick.tick().await;
                link.send(None, enc.encode(&crate::mav::gcs_heartbeat()));
            }
        });
        let limit = opts.max_duration.map(|d| d.div_f64(opts.speedup));
        let shutdown = crate::shutdown::Shutdown::new(limit);
        let signalled = shutdown.signalled();
        let r = run_beacon(opts.sysid, k as u8, rx, mesh, period, opts.speedup, super::seal::Seal::new(mesh_signing), shutdown.wait()).await;
        Ok::<_, Failure>((r, signalled.get()))
    })?;
    eprintln!("swarmctl beacon: {} positions heard, {} beacons sent, {} skipped (no fresh position)", r.positions_heard, r.beacons_sent, r.skipped);
    // Stopped by a signal (not its time limit): 130.
    if signalled {
        return Err(Failure::Interrupted);
    }
    Ok(r)
}

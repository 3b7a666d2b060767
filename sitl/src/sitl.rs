//! The SITL runtime: a [`World`] behind real sockets, run in real time or stepped.
//!
//! [`Sitl::bind`] validates a config, builds the world and binds every vehicle's sockets
//! (port 0 gives OS-chosen ports; [`Sitl::endpoints`] reports the actual addresses).
//! Then either:
//!
//! * **real time**: [`Sitl::run`] loops until its [`StopHandle`] is triggered, advancing the
//!   simulated clock at `speedup` times the wall clock (a stall of the whole process drops
//!   the lost time rather than catching up: see [`MAX_STALL_US`]), sleeping in `poll(2)` between
//!   physics steps so that input is read as soon as it arrives; [`Sitl::spawn`] does it on
//!   its own thread (what `swarmctl sim` uses from async code);
//! * **stepped**: [`Sitl::step`] / [`Sitl::advance_to`] read whatever input is queued on
//!   the sockets, advance the world by exactly that much simulated time and send the
//!   resulting telemetry, without any sleep: tests drive the world from outside and two
//!   runs with the same seed and inputs produce the same bytes.

use crate::config::{ConfigError, SitlConfig};
use crate::transport::{LinkError, Transports, VehicleEndpoint};
use crate::mesh::{MeshEndpoint, MeshRadio};
use crate::truth::{TruthRecorder, TruthSample};
use crate::world::World;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

#[derive(Debug, thiserror::Error)]
pub enum SitlError {
    #[error("invalid SITL configuration: {0}")]
    Config(#[from] ConfigError),
    #[error(transparent)]
    Link(#[from] LinkError),
    #[error("cannot bind the mesh radios: {0}")]
    Mesh(std::io::Error),
}

/// A lag of simulated time behind the wall clock beyond which the SITL drops the lost time
/// instead of catching up: 2 s of simulated time (100 ms of wall time at `--speedup 20`),
/// well inside ArduCopter's 5 s GCS failsafe timeout, above the loop's ordinary delays.
pub const MAX_STALL_US: u64 = 2_000_000;

/// Stops a running [`Sitl`]; cheap to clone, safe to trigger from any thread.
#[derive(Debug, Clone, Default)]
pub struct StopHandle(Arc<AtomicBool>);

impl StopHandle {
    pub fn new() -> StopHandle {
        StopHandle::default()
    }
    pub fn stop(&self) {
        self.0.store(true, Ordering::SeqCst);
    }
    pub fn is_stopped(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }
}

pub struct Sitl {
    world: World,
    transports: Transports,
    /// The emulated mesh radio, when the config asks for one.
    mesh: Option<MeshRadio>,
    /// Ground truth, when asked for ([`Sitl::record_truth`]).
    truth: Option<TruthRecorder>,
    speedup: f64,
    step_us: u64,
}

/// A SITL running on its own thread.
pub struct SitlHandle {
    pub stop: StopHandle,
    endpoints: Vec<VehicleEndpoint>,
    thread: JoinHandle<Result<Sitl, SitlError>>,
}

impl SitlHandle {
    pub fn endpoints(&self) -> &[VehicleEndpoint] {
        &self.endpoints
    }

    /// Stops the run and gives the SITL back (for inspection of its world).
    pub fn shutdown(self) -> Result<Sitl, SitlError> {
        self.stop.stop();
        match self.thread.join() {
            Ok(r) => r,
            Err(p) => std::panic::resume_unwind(p),
        }
    }
}

impl Sitl {
    pub fn bind(config: SitlConfig) -> Result<Sitl, SitlError> {
        let world = World::new(&config)?;
        let transports = Transports::bind(&config.endpoints, config.out_port_per_network, config.signing_key.as_ref(), &world)?;
        let mesh = match &config.mesh {
            Some(spec) => Some(MeshRadio::bind(spec, config.endpoints.bind, &world, &config.faults, config.seed).map_err(SitlError::Mesh)?),
            None => None,
        };
        Ok(Sitl { world, transports, mesh, truth: None, speedup: config.speedup, step_us: config.physics_step_ms as u64 * 1000 })
    }

    /// The actual addresses of every vehicle, in place order.
    pub fn endpoints(&self) -> &[VehicleEndpoint] {
        self.transports.endpoints()
    }

    /// Samples every vehicle's true position every `period` of simulated time from now on
    /// ([`crate::truth`]).
    pub fn record_truth(&mut self, period: Duration) {
        self.truth = Some(TruthRecorder::new(period.as_micros() as u64));
    }

    /// The ground truth recorded so far.
    pub fn truth(&self) -> &[TruthSample] {
        self.truth.as_ref().map(|t| t.samples.as_slice()).unwrap_or(&[])
    }

    /// The copters' mesh radios (empty without a mesh).
    pub fn mesh_endpoints(&self) -> &[MeshEndpoint] {
        self.mesh.as_ref().map(|m| m.endpoints()).unwrap_or(&[])
    }

    /// The mesh's counters, when there is one.
    pub fn mesh_stats(&self) -> Option<&crate::mesh::MeshStats> {
        self.mesh.as_ref().map(|m| m.stats())
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn world_mut(&mut self) -> &mut World {
        &mut self.world
    }

    /// Frames the vehicles refused by signing, by reason (`mav_signing::Rejection::ALL`
    /// order).
    pub fn signing_refusals(&self) -> [u64; mav_signing::Rejection::ALL.len()] {
        self.transports.signing_refusals()
    }

    /// Whether the vehicle at `place` signs what it sends.
    pub fn signs(&self, place: usize) -> bool {
        self.transports.signs(place)
    }

    /// The physics step, the simulated time one step of the real-time loop advances.
    pub fn physics_step(&self) -> Duration {
        Duration::from_micros(self.step_us)
    }

    /// UDP datagrams the vehicles' sockets and the mesh radios have received and sent so far
    /// (what a lockstep driver counts against its peers' own counts).
    pub fn datagrams(&self) -> crate::transport::DatagramCounts {
        let mut d = self.transports.datagrams();
        if let Some(m) = &self.mesh {
            let r = m.datagrams();
            d.received += r.received;
            d.sent += r.sent;
        }
        d
    }

    /// UDP datagrams sent so far by the vehicle at `place`'s own socket and its mesh radio:
    /// what reached (or was lost to) whoever talks to that vehicle alone, such as an onboard
    /// agent.
    pub fn datagrams_sent_by(&self, place: usize) -> u64 {
        self.transports.datagrams_sent_by(place) + self.mesh.as_ref().map_or(0, |m| m.datagrams_sent_by(place))
    }

    /// Stepped mode: reads whatever input is queued on every socket, without advancing the
    /// world (the frames are handled at the world's present time).
    pub fn receive_queued(&mut self) {
        self.transports.receive(&mut self.world, true);
        if let Some(m) = &mut self.mesh {
            m.receive();
        }
    }

    /// Like [`receive_queued`](Self::receive_queued), but reads only the sockets one `poll`
    /// finds readable: one system call instead of one per socket, for large swarms.
    pub fn receive_ready(&mut self) -> Result<(), SitlError> {
        if self.transports.wait(Duration::ZERO)? {
            self.transports.receive(&mut self.world, false);
        }
        // The mesh radios' few sockets are read as they are (not in the poll set).
        if let Some(m) = &mut self.mesh {
            m.receive();
        }
        Ok(())
    }

    /// Stepped mode: reads queued input, advances the world by `dt`, sends the output.
    pub fn step(&mut self, dt: Duration) {
        self.transports.receive(&mut self.world, true);
        self.advance(dt);
    }

    /// Stepped mode: [`step`](Self::step) without reading the sockets first (for a driver
    /// that has read them itself, [`receive_queued`](Self::receive_queued)).
    pub fn advance(&mut self, dt: Duration) {
        self.world.step(dt.as_micros() as u64);
        // What a rebooting vehicle sent before it went down still leaves; then its links drop.
        self.transports.send(&mut self.world);
        self.transports.apply_link_resets(&mut self.world);
        if let Some(m) = &mut self.mesh {
            m.pump(&self.world);
        }
        if let Some(t) = &mut self.truth {
            t.observe(&self.world);
        }
    }

    /// Stepped mode: like [`step`](Self::step) up to simulated time `t` since start.
    pub fn advance_to(&mut self, t: Duration) {
        let now = self.world.now_us();
        let t = t.as_micros() as u64;
        if t > now {
            self.step(Duration::from_micros(t - now));
        }
    }

    /// Real time: runs until `stop` is triggered.
    pub fn run(&mut self, stop: &StopHandle) -> Result<(), SitlError> {
        let mut wall0 = Instant::now();
        let mut sim0 = self.world.now_us();
        let step = self.step_us;
        while !stop.is_stopped() {
            let elapsed = wall0.elapsed().as_secs_f64();
            let mut sim_now = sim0 + (elapsed * self.speedup * 1e6) as u64;
            if sim_now > self.world.now_us() + MAX_STALL_US {
                // The whole process stalled (a loaded machine): everything that talks to the
                // vehicles stalled with it, so catching up would fire their failsafes (no GCS
                // heartbeat for FS_GCS_TIMEOUT) for a silence nobody caused. Simulated time
                // stands still instead: the lost wall time is dropped.
                let dropped = sim_now - self.world.now_us() - step;
                tracing::debug!(dropped_ms = dropped / 1000, "the SITL stalled: simulated time dropped, not caught up");
                wall0 = Instant::now();
                sim0 = self.world.now_us() + step;
                sim_now = sim0;
            }
            let next = self.world.now_us() + step;
            if sim_now >= next {
                // Catch up in whole steps (a short delay of the loop), never more than a
                // second per loop.
                let target = sim_now.min(self.world.now_us() + 1_000_000);
                let whole = (target - self.world.now_us()) / step * step;
                self.world.step(whole);
                self.transports.send(&mut self.world);
                self.transports.apply_link_resets(&mut self.world);
                if let Some(m) = &mut self.mesh {
                    m.pump(&self.world);
                }
                if let Some(t) = &mut self.truth {
                    t.observe(&self.world);
                }
                // Even a run that is behind reads its input, without waiting.
                if self.transports.wait(Duration::ZERO)? {
                    self.transports.receive(&mut self.world, false);
                }
                continue;
            }
            let wait_s = (next - sim_now) as f64 / 1e6 / self.speedup;
            let timeout = Duration::from_secs_f64(wait_s.min(0.1)).max(Duration::from_millis(1));
            if self.transports.wait(timeout)? {
                self.transports.receive(&mut self.world, false);
            }
            // The mesh sockets are not in the poll set: what an agent sent waits at most one
            // physics step (the radio's own slot time, in effect).
            if let Some(m) = &mut self.mesh {
                m.pump(&self.world);
            }
        }
        Ok(())
    }

    /// Real time on a new thread.
    pub fn spawn(mut self) -> SitlHandle {
        let stop = StopHandle::new();
        let endpoints = self.endpoints().to_vec();
        let s = stop.clone();
        let thread = std::thread::Builder::new()
            .name("swarm-sitl".into())
            .spawn(move || {
                self.run(&s)?;
                Ok(self)
            })
            .expect("spawning the SITL thread");
        SitlHandle { stop, endpoints, thread }
    }
}

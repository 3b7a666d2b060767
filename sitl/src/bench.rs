//! The scale benchmark: N copters in one process sending their default telemetry (position
//! and attitude at 10 Hz) in real time over UDP to a local sink, for a fixed wall time.
//! Prints vehicles, frames and datagrams per second, the simulated-to-wall time ratio, and
//! the CPU used by the SITL thread (the sink runs on another thread and is not counted).
//! Run by `swarm-sitl bench` and by `cargo bench -p swarm-sitl`.

use crate::config::{Endpoints, SitlConfig, CMAC};
use crate::sitl::{Sitl, StopHandle};
use std::net::UdpSocket;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct BenchReport {
    pub vehicles: usize,
    pub wall_s: f64,
    pub sim_s: f64,
    pub frames_per_s: f64,
    pub datagrams_received_per_s: f64,
    pub bytes_per_s: f64,
    /// CPU time of the SITL thread over wall time, percent of one core.
    pub sitl_cpu_pct: f64,
}

impl std::fmt::Display for BenchReport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "vehicles {} | wall {:.1} s, simulated {:.1} s (real-time factor {:.3}) | {:.0} msgs/s sent, {:.0} datagrams/s received by the sink, {:.2} MB/s | SITL thread CPU {:.1}% of one core",
            self.vehicles,
            self.wall_s,
            self.sim_s,
            self.sim_s / self.wall_s,
            self.frames_per_s,
            self.datagrams_received_per_s,
            self.bytes_per_s / 1e6,
            self.sitl_cpu_pct
        )
    }
}

fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_THREAD_CPUTIME_ID is always available
    // on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

pub fn measure(vehicles: usize, seconds: f64, tcp: bool) -> anyhow::Result<BenchReport> {
    let sink = UdpSocket::bind("127.0.0.1:0")?;
    sink.set_read_timeout(Some(Duration::from_millis(100)))?;
    let sink_addr = sink.local_addr()?;
    let received = Arc::new(AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    // One sink port per network (network k sends to port + k): bind the extra ones too.
    let networks = vehicles.div_ceil(crate::config::VEHICLES_PER_NETWORK);
    let mut sinks = vec![sink];
    for k in 1..networks {
        let s = UdpSocket::bind(("127.0.0.1", sink_addr.port() + k as u16))?;
        s.set_read_timeout(Some(Duration::from_millis(100)))?;
        sinks.push(s);
    }
    let mut threads = Vec::new();
    for s in sinks {
        let (r, d) = (received.clone(), done.clone());
        threads.push(std::thread::spawn(move || {
            let mut buf = [0u8; 2048];
            while !d.load(Ordering::Relaxed) {
                if s.recv_from(&mut buf).is_ok() {
                    r.fetch_add(1, Ordering::Relaxed);
                }
            }
        }));
    }
    let mut cfg = SitlConfig::swarm(vehicles, false, CMAC, 0);
    cfg.endpoints = Endpoints { tcp_base: tcp.then_some(0), udp_base: None, out: vec![sink_addr], ..Endpoints::loopback_any() };
    let mut sitl = Sitl::bind(cfg)?;
    let stop = StopHandle::new();
    let s2 = stop.clone();
    let timer = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_secs_f64(seconds));
        s2.stop();
    });
    let t0 = Instant::now();
    let cpu0 = thread_cpu_s();
    sitl.run(&stop)?;
    let cpu = thread_cpu_s() - cpu0;
    let wall = t0.elapsed().as_secs_f64();
    timer.join().ok();
    done.store(true, Ordering::Relaxed);
    for t in threads {
        t.join().ok();
    }
    let st = sitl.world().stats;
    Ok(BenchReport {
        vehicles,
        wall_s: wall,
        sim_s: sitl.world().now_us() as f64 * 1e-6,
        frames_per_s: st.frames_out as f64 / wall,
        datagrams_received_per_s: received.load(Ordering::Relaxed) as f64 / wall,
        bytes_per_s: st.bytes_out as f64 / wall,
        sitl_cpu_pct: 100.0 * cpu / wall,
    })
}

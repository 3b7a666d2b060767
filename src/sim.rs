//! What `swarmctl sim` adds to `fly`: the bundled SITL, started in-process on loopback, its
//! fault file, and nothing else (the flight itself is exactly `fly`'s code path).
//!
//! The SITL is linked only with the `sim` cargo feature (on by default): a
//! `cargo build --no-default-features` binary flies real vehicles and does not contain the
//! simulator at all; there, [`load_faults`] and [`start`] say so instead of running.

use crate::exit::Failure;
#[cfg(feature = "sim")]
use crate::link::{self, LinkStats};
use crate::link::{LinkEvent, LinkTx};
use std::path::Path;
use std::sync::Arc;
use swarm_mission::Mission;
use tokio::sync::mpsc;

#[cfg(feature = "sim")]
pub type Faults = swarm_sitl::fault::FaultConfig;
#[cfg(not(feature = "sim"))]
#[derive(Debug, Clone, Default)]
pub struct Faults;

/// A running SITL; [`Running::stop`] ends it.
pub struct Running {
    #[cfg(feature = "sim")]
    handle: swarm_sitl::sitl::SitlHandle,
}

impl Running {
    pub fn stop(self) {
        #[cfg(feature = "sim")]
        let _ = self.handle.shutdown();
    }
}

#[cfg(not(feature = "sim"))]
fn no_sim() -> Failure {
    Failure::Invalid("this swarmctl was built without the `sim` feature (the bundled SITL): rebuild with default features to use `sim`".into())
}

/// Reads and checks a fault file (`FILE:LINE:COLUMN` errors), or no faults.
pub fn load_faults(path: Option<&Path>) -> Result<Faults, Failure> {
    #[cfg(feature = "sim")]
    {
        match path {
            None => Ok(Faults::default()),
            Some(p) => swarm_sitl::fault::FaultConfig::load(p).map_err(|e| Failure::Invalid(e.to_string())),
        }
    }
    #[cfg(not(feature = "sim"))]
    {
        match path {
            None => Ok(Faults),
            Some(_) => Err(no_sim()),
        }
    }
}

/// Starts the SITL for the mission's `link: sim` vehicles at `speedup`, every simulated
/// vehicle sending to one loopback `udpin` socket of the controller, served as link `id`.
pub async fn start(
    mission: &Mission,
    speedup: f64,
    faults: Faults,
    id: usize,
    signing: Option<crate::mav::SigningKey>,
    events: mpsc::Sender<LinkEvent>,
) -> Result<(LinkTx, Running), Failure> {
    #[cfg(feature = "sim")]
    {
        let sock = tokio::net::UdpSocket::bind("127.0.0.1:0")
            .await
            .map_err(|e| Failure::Link(format!("swarmctl sim: cannot bind a loopback UDP port: {e}")))?;
        let local = sock.local_addr().map_err(|e| Failure::Link(format!("swarmctl sim: {e}")))?;
        let mut cfg = swarm_sitl::mission::config_from_mission(mission, mission.target_seed);
        cfg.speedup = speedup;
        cfg.faults = faults;
        // The same key on both sides: the vehicles sign and verify as the controller does.
        cfg.signing_key = signing.clone();
        // As a field operator would: if the controller vanishes, the copters return home.
        cfg.params.push(("FS_GCS_ENABLE".into(), 1.0));
        cfg.endpoints = swarm_sitl::config::Endpoints {
            bind: std::net::IpAddr::V4(std::net::Ipv4Addr::LOCALHOST),
            tcp_base: None,
            udp_base: Some(0),
            out: vec![local],
        };
        let sitl = swarm_sitl::sitl::Sitl::bind(cfg).map_err(|e| Failure::Link(format!("swarmctl sim: cannot start the SITL: {e}")))?;
        let tx = link::attach_udp(id, format!("udpin:{local}"), sock, signing, events, Arc::new(LinkStats::default()));
        Ok((tx, Running { handle: sitl.spawn() }))
    }
    #[cfg(not(feature = "sim"))]
    {
        let _ = (mission, speedup, faults, id, signing, events);
        Err(no_sim())
    }
}

//! The mesh radios' sockets: one UDP socket per radio, with [`MeshAir`] behind them. A
//! copter's socket is its companion computer's side of the radio (what `swarmctl agent
//! --mesh` talks to); a ground radio's is the target's (what `swarmctl beacon --mesh` writes
//! to, and `swarmctl monitor --mesh` may listen on).
//!
//! A datagram written to a radio's socket is transmitted from that vehicle's position; what
//! reaches the radio is sent to every address that wrote to its socket (at most
//! [`MAX_LISTENERS`], the most recent kept), as a radio's Ethernet port would. Sockets are
//! non-blocking; [`MeshRadio::pump`] reads everything queued, lets the ground radios beacon
//! (when [`MeshSpec::sitl_beacons`]) and sends what is due, and is called by [`crate::Sitl`]
//! after every step. A socket error drops that datagram, never the run.
//!
//! Reading and transmitting are two steps: [`MeshRadio::receive`] takes what is queued on the
//! sockets (a stepped driver calls it before the world steps, with the vehicles' sockets), and
//! the next [`MeshRadio::pump`] transmits it at the world's time then, exactly as if it had
//! been read there. The radios count the datagrams they read and sent
//! ([`MeshRadio::datagrams`]), as the vehicles' sockets do, for `swarmctl sim --onboard
//! --lockstep`.

use super::{MeshAir, MeshSpec};
use crate::world::World;
use bridging::Point;
use std::io::ErrorKind;
use std::net::{IpAddr, SocketAddr, UdpSocket};
use swarm_mission::{MapFrame, VehicleId};

/// Addresses a radio's socket delivers to.
pub const MAX_LISTENERS: usize = 4;
/// The largest datagram read from a companion computer.
const MAX_DATAGRAM: usize = 2048;

/// A mesh radio, as bound.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MeshEndpoint {
    pub id: VehicleId,
    pub place: usize,
    pub addr: SocketAddr,
    /// A ground radio (a target's), not a copter's.
    pub ground: bool,
}

struct Port {
    socket: UdpSocket,
    listeners: Vec<SocketAddr>,
    /// Datagrams this radio delivered to its listeners.
    sent: u64,
}

pub struct MeshRadio {
    air: MeshAir,
    map: MapFrame,
    ports: Vec<Option<Port>>,
    endpoints: Vec<MeshEndpoint>,
    buf: Vec<u8>,
    /// Read, not yet transmitted: (the radio's place, the datagram).
    pending: Vec<(usize, Vec<u8>)>,
    datagrams: crate::transport::DatagramCounts,
}

impl MeshRadio {
    /// Binds a socket on `bind` (port 0: OS-chosen) for every copter of `world` and every
    /// ground radio of `spec`.
    pub fn bind(spec: &MeshSpec, bind: IpAddr, world: &World, faults: &crate::FaultConfig, seed: u64) -> std::io::Result<MeshRadio> {
        let mut ports = Vec::with_capacity(world.len());
        let mut endpoints = Vec::new();
        let mut radios = Vec::with_capacity(world.len());
        let mut beacons = Vec::new();
        for place in 0..world.len() {
            let v = world.vehicle(place);
            let ground = spec.ground_radios.iter().find(|(_, id)| *id == v.id);
            if ground.is_none() && v.kind != crate::VehicleKind::Copter {
                radios.push(None);
                ports.push(None);
                continue;
            }
            if let (Some(&(target, _)), true) = (ground, spec.sitl_beacons) {
                beacons.push((place, target));
            }
            let socket = UdpSocket::bind(SocketAddr::new(bind, 0))?;
            socket.set_nonblocking(true)?;
            endpoints.push(MeshEndpoint { id: v.id, place, addr: socket.local_addr()?, ground: ground.is_some() });
            radios.push(Some((v.id, true)));
            ports.push(Some(Port { socket, listeners: Vec::new(), sent: 0 }));
        }
        let air = MeshAir::new(spec.range, &radios, &beacons, (spec.beacon_period_s * 1e6) as u64, faults, seed);
        Ok(MeshRadio { air, map: spec.map(), ports, endpoints, buf: vec![0; MAX_DATAGRAM], pending: Vec::new(), datagrams: Default::default() })
    }

    /// Every radio's address (copters' and ground radios'), in place order.
    pub fn endpoints(&self) -> &[MeshEndpoint] {
        &self.endpoints
    }

    pub fn stats(&self) -> &super::MeshStats {
        &self.air.stats
    }

    /// Datagrams the radios' sockets have read and sent so far.
    pub fn datagrams(&self) -> crate::transport::DatagramCounts {
        self.datagrams
    }

    /// Datagrams the radio at `place` has delivered to its listeners so far.
    pub fn datagrams_sent_by(&self, place: usize) -> u64 {
        self.ports.get(place).and_then(Option::as_ref).map_or(0, |p| p.sent)
    }

    /// Reads what the companion computers sent, to be transmitted by the next
    /// [`pump`](Self::pump).
    pub fn receive(&mut self) {
        for place in 0..self.ports.len() {
            let Some(port) = &mut self.ports[place] else { continue };
            loop {
                match port.socket.recv_from(&mut self.buf) {
                    Ok((n, from)) => {
                        self.datagrams.received += 1;
                        if !port.listeners.contains(&from) {
                            if port.listeners.len() == MAX_LISTENERS {
                                port.listeners.remove(0);
                            }
                            port.listeners.push(from);
                        }
                        self.pending.push((place, self.buf[..n].to_vec()));
                    }
                    Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                    // ICMP port unreachable from a listener that went away, and the like.
                    Err(_) => break,
                }
            }
        }
    }

    /// Reads what the companion computers sent, transmits it with what was read before,
    /// beacons, delivers what is due.
    pub fn pump(&mut self, world: &World) {
        self.receive();
        let now = world.now_us();
        // As GLOBAL_POSITION_INT reports them (the ground station's view of a target).
        let geo: Vec<(i32, i32, i32)> = world
            .vehicles()
            .map(|v| {
                let [lat, lon, alt] = v.geo().e7();
                (lat, lon, alt)
            })
            .collect();
        let positions: Vec<Option<Point>> = world.vehicles().map(|v| Some(self.map.geo_to_map(v.geo()))).collect();
        for (place, bytes) in std::mem::take(&mut self.pending) {
            self.air.transmit(now, place, &bytes, &positions);
        }
        self.air.beacon(now, &geo, &positions);
        for place in 0..self.ports.len() {
            let due = self.air.take_due(now, place);
            let Some(port) = &mut self.ports[place] else { continue };
            for d in &due {
                for l in &port.listeners {
                    if port.socket.send_to(d, l).is_ok() {
                        self.datagrams.sent += 1;
                        port.sent += 1;
                    }
                }
            }
        }
    }
}

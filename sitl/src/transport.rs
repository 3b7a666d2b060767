//! The transports: real sockets carrying each vehicle's MAVLink.
//!
//! Every vehicle has its own sockets, like one ArduPilot SITL instance: a TCP listener
//! (ArduPilot's `5760 + 10 * i`, any number of clients), and a UDP socket that listens on its
//! own port, remembers every peer that wrote to it (a peer table with last-seen times, so
//! several ground stations each get the telemetry), and sends to the configured GCS
//! addresses (`--out`). Frames from a peer are decoded here ([`crate::codec`]) and handed
//! to the world for the vehicle whose socket they arrived on; outgoing frames are packed
//! into datagrams of at most [`MAX_DATAGRAM`] bytes. All sockets are non-blocking;
//! [`Transports::wait`] sleeps in `poll(2)` until one is readable or a deadline passes.
//! Nothing here panics on network input, and a failing peer is dropped, never fatal.
//!
//! MAVLink 2 signing is done here too, per vehicle, as ArduPilot does it
//! (`GCS_Signing.cpp`): a vehicle with a key (from [`crate::config::SitlConfig::signing_key`],
//! or set at run time by SETUP_SIGNING) signs every frame it sends (link id
//! [`SIGNING_LINK_ID`], timestamps from the wall clock, as ArduPilot's from GPS time) and
//! accepts only frames correctly signed with that key and newer than the last of their
//! stream ([`mav_signing`]), except unsigned RADIO_STATUS and RADIO, which a telemetry radio
//! injects itself. Refusals are counted by reason ([`Transports::signing_refusals`]). An
//! all-zero key in SETUP_SIGNING turns signing off. Unlike ArduPilot, no channel is exempt
//! (ArduPilot trusts its USB port, channel 0, unsigned); a reboot forgets the streams, not
//! the key.

use crate::codec::{self, Frame, FrameReader, Payload};
use mav_signing::{Key, Rejection, Signer};
use mavlink::dialects::ardupilotmega::MavMessage;
use crate::config::Endpoints;
use crate::world::World;
use std::io::{ErrorKind, Read, Write};
use std::net::{IpAddr, SocketAddr, TcpListener, TcpStream, UdpSocket};
use std::os::fd::AsRawFd;
use std::time::Duration;

/// Largest UDP datagram we send (several frames per datagram, as ArduPilot does).
pub const MAX_DATAGRAM: usize = 1400;
/// UDP peers remembered per vehicle.
const MAX_UDP_PEERS: usize = 8;
/// A UDP peer silent this long (simulated µs) no longer gets telemetry.
const UDP_PEER_TIMEOUT_US: u64 = 30_000_000;
/// Unsent bytes kept per TCP client before the oldest output is dropped.
const MAX_TCP_BACKLOG: usize = 256 * 1024;
/// The link id a signing vehicle puts in its signatures (ArduPilot: the channel number;
/// 1 is a first telemetry port, SERIAL1).
pub const SIGNING_LINK_ID: u8 = 1;
/// Message ids a signing ArduPilot accepts unsigned: RADIO_STATUS and RADIO, which a
/// telemetry radio inserts into the stream itself.
const UNSIGNED_ACCEPTED: [u32; 2] = [109, 166];

/// The addresses a vehicle actually serves.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VehicleEndpoint {
    pub id: swarm_mission::VehicleId,
    pub place: usize,
    pub tcp: Option<SocketAddr>,
    /// The UDP socket's local address (listening and sending).
    pub udp: Option<SocketAddr>,
    /// Where it sends telemetry unasked.
    pub out: Vec<SocketAddr>,
}

#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("vehicle at place {place}: cannot bind {what} {addr}: {source}")]
    Bind { place: usize, what: &'static str, addr: SocketAddr, source: std::io::Error },
    #[error("poll: {0}")]
    Poll(std::io::Error),
}

struct TcpClient {
    stream: TcpStream,
    reader: FrameReader,
    backlog: Vec<u8>,
}

struct VehicleSockets {
    udp: Option<UdpSocket>,
    peers: Vec<(SocketAddr, u64)>,
    out: Vec<SocketAddr>,
    tcp: Option<TcpListener>,
    clients: Vec<TcpClient>,
    signing: VehicleSigning,
    /// UDP datagrams sent (for a lockstep driver whose peers may stop reading one by one).
    sent: u64,
}

/// One vehicle's signing: its key's state, and what it refused.
#[derive(Default)]
struct VehicleSigning {
    /// `None` while the vehicle has no key.
    signer: Option<Signer>,
    /// Frames refused, by [`Rejection::index`].
    refused: [u64; Rejection::ALL.len()],
}

impl VehicleSigning {
    /// Whether a received frame gets to the vehicle, by the signing rules above. Takes a
    /// SETUP_SIGNING addressed to the vehicle (`sysid`) into account, and returns `false`
    /// for it (the message is the transports' business, not the flight code's).
    fn admit(&mut self, frame: &Frame, sysid: u8) -> bool {
        if let Some(signer) = &mut self.signer {
            signer.observe_clock(mav_signing::timestamp_now());
            let verdict = match &frame.signed {
                Some(bytes) => signer.verify(bytes),
                None if UNSIGNED_ACCEPTED.contains(&frame.message_id) => Ok(()),
                None => Err(Rejection::Unsigned),
            };
            if let Err(why) = verdict {
                self.refused[why.index()] += 1;
                return false;
            }
        }
        if let Payload::Message(MavMessage::SETUP_SIGNING(s)) = &frame.payload {
            if s.target_system == sysid || s.target_system == 0 {
                let key = Key(s.secret_key);
                self.signer = if key.is_zero() && s.initial_timestamp == 0 {
                    tracing::info!(sysid, "SETUP_SIGNING: signing off");
                    None
                } else {
                    tracing::info!(sysid, "SETUP_SIGNING: signing on");
                    Some(Signer::new(key, SIGNING_LINK_ID, s.initial_timestamp.max(mav_signing::timestamp_now())))
                };
            }
            return false;
        }
        true
    }

    /// Signs every frame of `out` in place, when the vehicle has a key.
    fn sign(&mut self, out: &mut crate::vehicle::Outbox, scratch: &mut Vec<u8>) {
        let Some(signer) = &mut self.signer else { return };
        signer.observe_clock(mav_signing::timestamp_now());
        let mut signed = crate::vehicle::Outbox::default();
        for f in out.frames() {
            scratch.clear();
            scratch.extend_from_slice(f);
            codec::sign(scratch, signer);
            signed.bytes.extend_from_slice(scratch);
            signed.ends.push(signed.bytes.len());
        }
        *out = signed;
    }
}

pub struct Transports {
    vehicles: Vec<VehicleSockets>,
    endpoints: Vec<VehicleEndpoint>,
    scratch: FrameReader,
    datagram: Vec<u8>,
    pollfds: Vec<libc::pollfd>,
    /// For each pollfd: (place, what) with what 0 = UDP, 1 = listener, 2+k = client k.
    pollmap: Vec<(usize, usize)>,
    /// UDP datagrams read from every vehicle socket, and sent by them, since the start: what
    /// a driver that steps the SITL and its peers in lockstep counts to know that nothing is
    /// still on its way through the kernel.
    datagrams: DatagramCounts,
}

/// Datagrams through a SITL's UDP sockets, both ways.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DatagramCounts {
    pub received: u64,
    pub sent: u64,
}

fn bind_err(place: usize, what: &'static str, addr: SocketAddr) -> impl FnOnce(std::io::Error) -> LinkError {
    move |source| LinkError::Bind { place, what, addr, source }
}

impl Transports {
    /// Binds every vehicle's sockets.
    pub fn bind(ep: &Endpoints, out_port_per_network: bool, signing_key: Option<&Key>, world: &World) -> Result<Transports, LinkError> {
        let mut vehicles = Vec::with_capacity(world.len());
        let mut endpoints = Vec::with_capacity(world.len());
        for place in 0..world.len() {
            let id = world.vehicle(place).id;
            let tcp = match ep.tcp_base {
                None => None,
                Some(base) => {
                    let port = if base == 0 { 0 } else { base + 10 * place as u16 };
                    let addr = SocketAddr::new(ep.bind, port);
                    let l = TcpListener::bind(addr).map_err(bind_err(place, "TCP", addr))?;
                    l.set_nonblocking(true).map_err(bind_err(place, "TCP", addr))?;
                    Some(l)
                }
            };
            let out: Vec<SocketAddr> = ep
                .out
                .iter()
                .map(|a| {
                    let offset = if out_port_per_network { id.network } else { 0 };
                    SocketAddr::new(a.ip(), a.port().wrapping_add(offset))
                })
                // PX4 SITL's offboard API link, per vehicle (SitlConfig::offboard_out).
                .chain(world.extra_out(place))
                .collect();
            let udp_addr = match ep.udp_base {
                Some(base) => Some(SocketAddr::new(ep.bind, if base == 0 { 0 } else { base + place as u16 })),
                // Only sending: an ephemeral port on an address that can reach the GCS.
                None if !out.is_empty() => {
                    let ip = if out.iter().all(|a| a.ip().is_loopback()) { ep.bind } else { unspecified(ep.bind) };
                    Some(SocketAddr::new(ip, 0))
                }
                None => None,
            };
            let udp = match udp_addr {
                None => None,
                Some(addr) => {
                    let s = UdpSocket::bind(addr).map_err(bind_err(place, "UDP", addr))?;
                    s.set_nonblocking(true).map_err(bind_err(place, "UDP", addr))?;
                    Some(s)
                }
            };
            endpoints.push(VehicleEndpoint {
                id,
                place,
                tcp: tcp.as_ref().and_then(|l| l.local_addr().ok()),
                udp: udp.as_ref().and_then(|s| s.local_addr().ok()),
                out: out.clone(),
            });
            let signer = signing_key.map(|k| Signer::new(k.clone(), SIGNING_LINK_ID, mav_signing::timestamp_now()));
            let signing = VehicleSigning { signer, ..VehicleSigning::default() };
            vehicles.push(VehicleSockets { udp, peers: Vec::new(), out, tcp, clients: Vec::new(), signing, sent: 0 });
        }
        Ok(Transports {
            vehicles,
            endpoints,
            scratch: FrameReader::new(),
            datagram: Vec::with_capacity(MAX_DATAGRAM),
            pollfds: Vec::new(),
            pollmap: Vec::new(),
            datagrams: DatagramCounts::default(),
        })
    }

    /// UDP datagrams received and sent so far.
    pub fn datagrams(&self) -> DatagramCounts {
        self.datagrams
    }

    /// UDP datagrams the vehicle at `place` has sent so far (to every peer and GCS address).
    pub fn datagrams_sent_by(&self, place: usize) -> u64 {
        self.vehicles.get(place).map_or(0, |v| v.sent)
    }

    pub fn endpoints(&self) -> &[VehicleEndpoint] {
        &self.endpoints
    }

    /// Frames refused by signing on every vehicle, by reason ([`Rejection::ALL`] order).
    pub fn signing_refusals(&self) -> [u64; Rejection::ALL.len()] {
        let mut all = [0; Rejection::ALL.len()];
        for v in &self.vehicles {
            for (a, n) in all.iter_mut().zip(v.signing.refused) {
                *a += n;
            }
        }
        all
    }

    /// Whether the vehicle at `place` signs (has a key).
    pub fn signs(&self, place: usize) -> bool {
        self.vehicles.get(place).is_some_and(|v| v.signing.signer.is_some())
    }

    /// The autopilot at `place` rebooted: its TCP clients are disconnected (they reconnect
    /// to the same listener, as to a restarted ArduPilot SITL) and its UDP peer table is
    /// forgotten (a GCS is learned again when it next writes; `--out` addresses stay).
    pub fn reset_links(&mut self, place: usize) {
        if let Some(v) = self.vehicles.get_mut(place) {
            for c in &v.clients {
                let _ = c.stream.shutdown(std::net::Shutdown::Both);
            }
            v.clients.clear();
            v.peers.clear();
            // The key is in storage; the streams were in RAM.
            if let Some(s) = &v.signing.signer {
                v.signing.signer = Some(Signer::new(s.key().clone(), SIGNING_LINK_ID, s.timestamp()));
            }
        }
    }

    /// Applies the world's pending link resets (reboots).
    pub fn apply_link_resets(&mut self, world: &mut World) {
        for place in world.take_link_resets() {
            self.reset_links(place);
        }
    }

    /// Sleeps until a socket is readable or `timeout` passes. Returns whether any is.
    pub fn wait(&mut self, timeout: Duration) -> Result<bool, LinkError> {
        self.pollfds.clear();
        self.pollmap.clear();
        for (place, v) in self.vehicles.iter().enumerate() {
            let mut add = |fd: i32, what: usize| {
                self.pollfds.push(libc::pollfd { fd, events: libc::POLLIN, revents: 0 });
                self.pollmap.push((place, what));
            };
            if let Some(u) = &v.udp {
                add(u.as_raw_fd(), 0);
            }
            if let Some(l) = &v.tcp {
                add(l.as_raw_fd(), 1);
            }
            for (k, c) in v.clients.iter().enumerate() {
                add(c.stream.as_raw_fd(), 2 + k);
            }
        }
        let ms = timeout.as_millis().min(i32::MAX as u128) as i32;
        // SAFETY: `pollfds` is a valid, exclusively borrowed array of `len` pollfd structs
        // for the duration of the call, and every fd in it is owned by a live socket.
        let r = unsafe { libc::poll(self.pollfds.as_mut_ptr(), self.pollfds.len() as libc::nfds_t, ms) };
        if r < 0 {
            let e = std::io::Error::last_os_error();
            return if e.kind() == ErrorKind::Interrupted { Ok(false) } else { Err(LinkError::Poll(e)) };
        }
        Ok(r > 0)
    }

    /// Reads whatever is waiting on the sockets `wait` found readable (or on every socket
    /// when `all`), hands the frames to the world, accepts new TCP clients.
    pub fn receive(&mut self, world: &mut World, all: bool) {
        let mut ready: Vec<(usize, usize)> = Vec::new();
        if all {
            for (place, v) in self.vehicles.iter().enumerate() {
                ready.push((place, 0));
                ready.push((place, 1));
                for k in 0..v.clients.len() {
                    ready.push((place, 2 + k));
                }
            }
        } else {
            for (pfd, m) in self.pollfds.iter().zip(&self.pollmap) {
                if pfd.revents != 0 {
                    ready.push(*m);
                }
            }
        }
        let mut dead: Vec<(usize, usize)> = Vec::new();
        for (place, what) in ready {
            match what {
                0 => self.receive_udp(place, world),
                1 => self.accept(place),
                k => {
                    if !self.receive_tcp(place, k - 2, world) {
                        dead.push((place, k - 2));
                    }
                }
            }
        }
        // Remove closed clients, highest index first so the others keep their index.
        dead.sort_unstable();
        for (place, k) in dead.into_iter().rev() {
            if k < self.vehicles[place].clients.len() {
                self.vehicles[place].clients.remove(k);
            }
        }
    }

    fn receive_udp(&mut self, place: usize, world: &mut World) {
        let now = world.now_us();
        let v = &mut self.vehicles[place];
        let Some(sock) = &v.udp else { return };
        let mut buf = [0u8; 2048];
        // Bounded, so one flooding peer cannot starve the loop.
        for _ in 0..256 {
            let (n, from) = match sock.recv_from(&mut buf) {
                Ok(x) => x,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                // ICMP port-unreachable from an --out GCS that is not up yet, and the like.
                Err(_) => continue,
            };
            self.datagrams.received += 1;
            self.scratch.push(&buf[..n]);
            let mut any = false;
            let sysid = self.endpoints[place].id.sysid;
            self.scratch.finish_datagram(|frame| {
                if v.signing.admit(&frame, sysid) {
                    any = true;
                    world.deliver(place, frame);
                }
            });
            if any {
                match v.peers.iter_mut().find(|(a, _)| *a == from) {
                    Some(p) => p.1 = now,
                    None => {
                        if v.peers.len() >= MAX_UDP_PEERS {
                            // Forget the peer heard from longest ago.
                            if let Some(i) = v.peers.iter().enumerate().min_by_key(|(_, p)| p.1).map(|(i, _)| i) {
                                v.peers.remove(i);
                            }
                        }
                        tracing::debug!(place, %from, "new UDP peer");
                        v.peers.push((from, now));
                    }
                }
            }
        }
    }

    fn accept(&mut self, place: usize) {
        let v = &mut self.vehicles[place];
        let Some(l) = &v.tcp else { return };
        for _ in 0..16 {
            match l.accept() {
                Ok((stream, from)) => {
                    tracing::debug!(place, %from, "TCP client connected");
                    if stream.set_nonblocking(true).is_ok() {
                        let _ = stream.set_nodelay(true);
                        v.clients.push(TcpClient { stream, reader: FrameReader::new(), backlog: Vec::new() });
                    }
                }
                Err(_) => break,
            }
        }
    }

    /// Returns false when the client is gone.
    fn receive_tcp(&mut self, place: usize, k: usize, world: &mut World) -> bool {
        let sysid = self.endpoints[place].id.sysid;
        let v = &mut self.vehicles[place];
        let Some(c) = v.clients.get_mut(k) else { return true };
        let mut buf = [0u8; 4096];
        for _ in 0..64 {
            match c.stream.read(&mut buf) {
                Ok(0) => return false,
                Ok(n) => {
                    c.reader.push(&buf[..n]);
                    while let Some(frame) = c.reader.next_frame() {
                        if v.signing.admit(&frame, sysid) {
                            world.deliver(place, frame);
                        }
                    }
                }
                Err(e) if e.kind() == ErrorKind::WouldBlock => return true,
                Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                Err(_) => return false,
            }
        }
        true
    }

    /// Sends every vehicle's waiting frames to its peers, GCS addresses and TCP clients.
    pub fn send(&mut self, world: &mut World) {
        let now = world.now_us();
        let places: Vec<usize> = world.places_with_output().collect();
        let mut scratch = Vec::with_capacity(codec::MAX_FRAME);
        for place in places {
            let out = world.take_output(place);
            let v = &mut self.vehicles[place];
            v.signing.sign(out, &mut scratch);
            v.peers.retain(|(_, seen)| now.saturating_sub(*seen) < UDP_PEER_TIMEOUT_US);
            if let Some(sock) = &v.udp {
                if !v.peers.is_empty() || !v.out.is_empty() {
                    // Pack whole frames into datagrams.
                    let mut start = 0;
                    self.datagram.clear();
                    let mut sent = 0u64;
                    let mut flush = |dg: &mut Vec<u8>| {
                        if dg.is_empty() {
                            return;
                        }
                        for (addr, _) in &v.peers {
                            sent += u64::from(sock.send_to(dg, addr).is_ok());
                        }
                        for addr in &v.out {
                            if !v.peers.iter().any(|(a, _)| a == addr) {
                                sent += u64::from(sock.send_to(dg, addr).is_ok());
                            }
                        }
                        dg.clear();
                    };
                    for &end in &out.ends {
                        let f = &out.bytes[start..end];
                        if self.datagram.len() + f.len() > MAX_DATAGRAM {
                            flush(&mut self.datagram);
                        }
                        self.datagram.extend_from_slice(f);
                        start = end;
                    }
                    flush(&mut self.datagram);
                    self.datagrams.sent += sent;
                    v.sent += sent;
                }
            }
            v.clients.retain_mut(|c| {
                if !c.backlog.is_empty() || !out.bytes.is_empty() {
                    c.backlog.extend_from_slice(&out.bytes);
                    if c.backlog.len() > MAX_TCP_BACKLOG {
                        // A client that does not read loses its oldest output, not the link.
                        let excess = c.backlog.len() - MAX_TCP_BACKLOG;
                        c.backlog.drain(..excess);
                    }
                    loop {
                        if c.backlog.is_empty() {
                            break;
                        }
                        match c.stream.write(&c.backlog) {
                            Ok(0) => return false,
                            Ok(n) => {
                                c.backlog.drain(..n);
                            }
                            Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                            Err(e) if e.kind() == ErrorKind::Interrupted => continue,
                            Err(_) => return false,
                        }
                    }
                }
                true
            });
            out.clear();
        }
    }
}

fn unspecified(ip: IpAddr) -> IpAddr {
    match ip {
        IpAddr::V4(_) => IpAddr::V4(std::net::Ipv4Addr::UNSPECIFIED),
        IpAddr::V6(_) => IpAddr::V6(std::net::Ipv6Addr::UNSPECIFIED),
    }
}

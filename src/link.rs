//! Links to vehicles: one tokio task per opened transport, a peer table per shared socket.
//!
//! Every link delivers the frames it decodes to one channel ([`LinkEvent`]) and takes
//! frames to send from its own channel ([`LinkTx`]). A `udpin` socket may serve a whole
//! swarm: it keeps a peer table keyed by system id (with the source address and the time it
//! was last heard), so a command for sysid 7 goes to the address sysid 7 last spoke from, not
//! to whoever spoke last. A sysid's address moves only after the old address has been silent
//! for [`PEER_MOVE_AFTER`]: a frame claiming a known vehicle from another address meanwhile
//! is dropped and counted (`rejected_spoofed`), so nobody redirects a vehicle's commands by
//! claiming its system id. `udpout` sends to one fixed address.
//!
//! Links heal: `tcp` reconnects and `serial` reopens with a backoff (0.5 s doubling to
//! 8 s) when the connection drops (an autopilot reboot drops TCP clients); `tcpin` accepts a
//! new client when the old one leaves (one client at a time, as a GCS link). Frames to send
//! while a link is down or its queue is full are dropped and counted per link
//! ([`LinkStats::dropped_outbound`]). Each link is opened once however many vehicles use it.
//! Links never panic on input: undecodable bytes are skipped by [`crate::mav::Decoder`].

use crate::mav::{Decoder, Inbound, SigningKey};
use mav_signing::Rejection;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::sync::Arc;
use std::time::Duration;
use swarm_mission::Link;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::sync::mpsc;
use tokio::time::Instant;

/// A frame from a link.
#[derive(Debug, Clone)]
pub struct LinkEvent {
    pub link: usize,
    pub at: Instant,
    pub inbound: Inbound,
}

/// Bytes to send on a link: to one system id (routed by the peer table), or to every peer.
#[derive(Debug, Clone)]
pub struct Outgoing {
    pub to: Option<u8>,
    pub bytes: Vec<u8>,
}

/// The sending side of an opened link.
#[derive(Debug, Clone)]
pub struct LinkTx {
    pub id: usize,
    pub name: String,
    tx: mpsc::Sender<Outgoing>,
    pub stats: Arc<LinkStats>,
}

/// Frames a link's outbound queue holds at least before it drops (and counts) new ones.
pub const OUTBOUND_QUEUE: usize = 4096;
/// Frames the controller may queue for one vehicle at once: its stream requests (7), the
/// parameter reads (3), a command, a position target and the heartbeat, with room to spare.
pub const FRAMES_PER_VEHICLE: usize = 16;

/// The outbound queue of a link that serves `vehicles`: a burst to all of them at once (the
/// stream requests of a whole network heard at the same moment) never drops.
pub fn outbound_queue_for(vehicles: usize) -> usize {
    vehicles.saturating_mul(FRAMES_PER_VEHICLE).clamp(OUTBOUND_QUEUE, MAX_OUTBOUND_QUEUE)
}

/// The largest outbound queue (65 536 vehicles' worth): a bound on memory whatever a mission
/// declares, and far below what tokio's channels accept.
pub const MAX_OUTBOUND_QUEUE: usize = 1 << 20;

impl LinkTx {
    /// An in-memory link: what is sent comes out of the returned receiver (for tests and
    /// for embedding the controller in another program).
    pub fn channel(id: usize, name: &str) -> (LinkTx, mpsc::Receiver<Outgoing>) {
        let (tx, rx) = mpsc::channel(OUTBOUND_QUEUE);
        (LinkTx { id, name: name.to_string(), tx, stats: Arc::new(LinkStats::default()) }, rx)
    }

    /// Queues `bytes` for `to` (or all peers); false (and counted) if the queue is full or
    /// the link has closed.
    pub fn send(&self, to: Option<u8>, bytes: Vec<u8>) -> bool {
        let ok = self.tx.try_send(Outgoing { to, bytes }).is_ok();
        if !ok {
            self.stats.dropped_outbound.fetch_add(1, Relaxed);
        }
        ok
    }
}

/// A link that could not be opened. Maps to exit code 5.
#[derive(Debug, thiserror::Error)]
#[error("cannot open link {link}: {reason}")]
pub struct OpenError {
    pub link: String,
    pub reason: String,
}

/// Counters a link keeps, read at the end of a run.
#[derive(Debug)]
pub struct LinkStats {
    /// Frames refused by signing, by reason ([`Rejection::index`]).
    pub rejected_signing: [AtomicU64; Rejection::ALL.len()],
    /// Frames refused by signing, by the system id they claimed (unverified, but it tells an
    /// operator whose frames they were: "never heard" is not the same as "heard, refused").
    pub rejected_signing_by_sysid: [AtomicU64; 256],
    /// Frames that claimed a known system id from another address (see [`PEER_MOVE_AFTER`]).
    pub rejected_spoofed: AtomicU64,
    /// Frames not sent: the queue was full or the link was down.
    pub dropped_outbound: AtomicU64,
    /// Times a `tcp`/`serial` link reconnected or a `tcpin` link accepted a new client.
    pub reconnects: AtomicU64,
    /// UDP datagrams read from the socket, and sent on it (every destination counted): what
    /// `swarmctl sim --lockstep` compares with the SITL's own counts to know that nothing is
    /// still on its way between them.
    pub datagrams_in: AtomicU64,
    pub datagrams_out: AtomicU64,
    /// Set by the owner when it reads no more for good (an onboard agent whose flight ended,
    /// its sockets closed): a lockstep driver stops waiting for what is still sent to it.
    pub closed: std::sync::atomic::AtomicBool,
}

impl Default for LinkStats {
    fn default() -> LinkStats {
        LinkStats {
            rejected_signing: std::array::from_fn(|_| AtomicU64::new(0)),
            rejected_signing_by_sysid: std::array::from_fn(|_| AtomicU64::new(0)),
            rejected_spoofed: AtomicU64::new(0),
            dropped_outbound: AtomicU64::new(0),
            reconnects: AtomicU64::new(0),
            datagrams_in: AtomicU64::new(0),
            datagrams_out: AtomicU64::new(0),
            closed: std::sync::atomic::AtomicBool::new(false),
        }
    }
}

impl LinkStats {
    /// Adds what `decoder` refused since the last call.
    pub fn count_rejections(&self, decoder: &mut Decoder) {
        for (sysid, why) in decoder.take_refused() {
            self.rejected_signing[why.index()].fetch_add(1, Relaxed);
            self.rejected_signing_by_sysid[sysid as usize].fetch_add(1, Relaxed);
        }
    }

    /// Frames refused by signing, all reasons together.
    pub fn rejected_signing_total(&self) -> u64 {
        self.rejected_signing.iter().map(|c| c.load(Relaxed)).sum()
    }
}

/// Opens `link` as link number `id`, with an outbound queue of `queue` frames
/// ([`outbound_queue_for`]). Frames go to `events`; the returned [`LinkTx`] sends.
pub async fn open(
    id: usize,
    link: &Link,
    signing: Option<SigningKey>,
    events: mpsc::Sender<LinkEvent>,
    stats: Arc<LinkStats>,
    queue: usize,
) -> Result<LinkTx, OpenError> {
    let name = link.to_string();
    let err = |reason: String| OpenError { link: name.clone(), reason };
    let (tx, rx) = mpsc::channel::<Outgoing>(queue.max(1));
    let out = LinkTx { id, name: name.clone(), tx, stats: stats.clone() };
    match link {
        Link::Sim => return Err(err("`sim` links are resolved by `swarmctl sim`; `fly` needs a real address".into())),
        Link::UdpIn { host, port } => {
            let sock = UdpSocket::bind(addr(host, *port)).await.map_err(|e| err(e.to_string()))?;
            tokio::spawn(udp_task(id, sock, None, rx, events, signing, stats));
        }
        Link::UdpOut { host, port } => {
            let remote: SocketAddr = tokio::net::lookup_host(addr(host, *port))
                .await
                .map_err(|e| err(e.to_string()))?
                .next()
                .ok_or_else(|| err("the host has no address".into()))?;
            let local = if remote.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" };
            let sock = UdpSocket::bind(local).await.map_err(|e| err(e.to_string()))?;
            tokio::spawn(udp_task(id, sock, Some(remote), rx, events, signing, stats));
        }
        Link::TcpOut { host, port } => {
            let target = addr(host, *port);
            // The first connection must succeed (a typo'd address is an error, exit 5);
            // later drops are healed by reconnecting.
            let stream = connect_tcp(&target).await.map_err(err)?;
            let connect = move || {
                let target = target.clone();
                async move { connect_tcp(&target).await }
            };
            tokio::spawn(serve_reconnecting(id, stream, connect, name.clone(), rx, events, signing, stats));
        }
        Link::TcpIn { host, port } => {
            let listener = TcpListener::bind(addr(host, *port)).await.map_err(|e| err(e.to_string()))?;
            tokio::spawn(async move {
                let mut rx = rx;
                let mut decoder = Decoder::new(signing.as_ref());
                let mut first = true;
                // One client at a time, as a GCS link; when it leaves, the next is accepted.
                loop {
                    let accepted = tokio::select! {
                        a = listener.accept() => a,
                        closed = drain_while_down(&mut rx, &stats) => { if closed { return; } continue; }
                    };
                    let Ok((stream, peer)) = accepted else { continue };
                    if !first {
                        stats.reconnects.fetch_add(1, Relaxed);
                    }
                    first = false;
                    tracing::info!(%peer, "tcpin: client connected");
                    let _ = stream.set_nodelay(true);
                    let (r, w) = stream.into_split();
                    if let Ended::Closed = stream_task(id, r, w, &mut rx, &events, &mut decoder, &stats).await {
                        return;
                    }
                    tracing::warn!(%peer, "tcpin: client left; waiting for the next");
                }
            });
        }
        Link::Serial { device, baud } => {
            let open_port = {
                let (device, baud) = (device.clone(), *baud);
                move || {
                    let (device, baud) = (device.clone(), baud);
                    async move {
                        use tokio_serial::SerialPortBuilderExt;
                        tokio_serial::new(&device, baud).open_native_async().map_err(|e| e.to_string())
                    }
                }
            };
            let port = open_port().await.map_err(err)?;
            tokio::spawn(serve_reconnecting(id, port, open_port, name.clone(), rx, events, signing, stats));
        }
    }
    Ok(out)
}

/// Serves a stream link (`tcp`, `serial`) from its first connection on; when it drops,
/// `connect` is retried with a backoff ([`reconnect`]) and the link goes on.
#[allow(clippy::too_many_arguments)]
async fn serve_reconnecting<S, F, Fut>(
    id: usize,
    first: S,
    connect: F,
    name: String,
    mut rx: mpsc::Receiver<Outgoing>,
    events: mpsc::Sender<LinkEvent>,
    signing: Option<SigningKey>,
    stats: Arc<LinkStats>,
) where
    S: AsyncRead + AsyncWrite + Send + 'static,
    F: Fn() -> Fut,
    Fut: std::future::Future<Output = Result<S, String>>,
{
    let mut next = Some(first);
    let mut decoder = Decoder::new(signing.as_ref());
    loop {
        let s = match next.take() {
            Some(s) => s,
            None => match reconnect(&mut rx, &stats, &connect).await {
                Some(s) => s,
                None => return,
            },
        };
        let (r, w) = tokio::io::split(s);
        if let Ended::Closed = stream_task(id, r, w, &mut rx, &events, &mut decoder, &stats).await {
            return;
        }
        tracing::warn!(link = %name, "connection lost: reconnecting");
    }
}

async fn connect_tcp(target: &str) -> Result<TcpStream, String> {
    let stream = tokio::time::timeout(Duration::from_secs(5), TcpStream::connect(target))
        .await
        .map_err(|_| "connection timed out after 5 s".to_string())?
        .map_err(|e| e.to_string())?;
    let _ = stream.set_nodelay(true);
    Ok(stream)
}

/// Backoff between reconnection attempts.
const BACKOFF_FIRST: Duration = Duration::from_millis(500);
const BACKOFF_MAX: Duration = Duration::from_secs(8);

/// Retries `connect` with a growing backoff until it succeeds; frames queued meanwhile are
/// dropped and counted. `None` when the controller has closed the link.
async fn reconnect<T, F, Fut>(rx: &mut mpsc::Receiver<Outgoing>, stats: &LinkStats, connect: F) -> Option<T>
where
    F: Fn() -> Fut,
    Fut: std::future::Future<Output = Result<T, String>>,
{
    let mut wait = BACKOFF_FIRST;
    loop {
        let sleep = tokio::time::sleep(wait);
        tokio::pin!(sleep);
        loop {
            tokio::select! {
                _ = &mut sleep => break,
                closed = drain_while_down(rx, stats) => if closed { return None; },
            }
        }
        match connect().await {
            Ok(t) => {
                stats.reconnects.fetch_add(1, Relaxed);
                return Some(t);
            }
            Err(e) => tracing::debug!("reconnect failed: {e}; next try in {:?}", (wait * 2).min(BACKOFF_MAX)),
        }
        wait = (wait * 2).min(BACKOFF_MAX);
    }
}

/// Takes one outbound frame while the link is down (dropped and counted); true once the
/// controller has closed the link.
async fn drain_while_down(rx: &mut mpsc::Receiver<Outgoing>, stats: &LinkStats) -> bool {
    match rx.recv().await {
        Some(_) => {
            stats.dropped_outbound.fetch_add(1, Relaxed);
            false
        }
        None => true,
    }
}

/// Serves an already bound UDP socket as a `udpin` link (used by `sim`, which must know the
/// port before the SITL starts sending to it).
pub fn attach_udp(
    id: usize,
    name: String,
    sock: UdpSocket,
    signing: Option<SigningKey>,
    events: mpsc::Sender<LinkEvent>,
    stats: Arc<LinkStats>,
    queue: usize,
) -> LinkTx {
    let (tx, rx) = mpsc::channel::<Outgoing>(queue.max(1));
    tokio::spawn(udp_task(id, sock, None, rx, events, signing, stats.clone()));
    LinkTx { id, name, tx, stats }
}

fn addr(host: &str, port: u16) -> String {
    if host.contains(':') {
        format!("[{host}]:{port}")
    } else {
        format!("{host}:{port}")
    }
}

/// Datagrams a UDP link reads before it yields to the other tasks (the hub among them, on
/// the controller's one thread), and the most it reads with one system call ([`Inbox`]).
pub const RECV_BURST: usize = 16;

/// How long a peer may stay silent before the table forgets its address.
pub const PEER_EXPIRY: Duration = Duration::from_secs(60);
/// How long a vehicle's address must have been silent before a frame from another address
/// may take its place in the peer table (a vehicle that really moved, e.g. after a reboot
/// with a new source port, is heard again from the new address after this).
pub const PEER_MOVE_AFTER: Duration = Duration::from_secs(3);
/// The most system ids one socket's peer table holds (one network's sysid space).
pub const MAX_PEERS: usize = 255;

async fn udp_task(
    id: usize,
    sock: UdpSocket,
    fixed: Option<SocketAddr>,
    mut rx: mpsc::Receiver<Outgoing>,
    events: mpsc::Sender<LinkEvent>,
    signing: Option<SigningKey>,
    stats: Arc<LinkStats>,
) {
    let mut decoder = Decoder::new(signing.as_ref());
    let mut peers = Peers::default();
    // A link to one remote (`udpout`) hears one vehicle, a `udpin` link a whole swarm: only
    // the latter reads in batches, and only it pays for a batch's buffers (1 MiB).
    let mut inbox = Inbox::new(if fixed.is_some() { 1 } else { RECV_BATCH });
    let mut frames = Vec::new();
    let mut since_yield = 0;
    // Which side goes first when both are ready: they take turns, so that neither a flood of
    // telemetry nor a burst of commands holds the other off, and the order is the same on
    // every run with the same input (an unbiased select picks at random, and a lockstep run
    // would not replay).
    let mut out_first = false;
    loop {
        let wake = if out_first {
            tokio::select! {
                biased;
                out = rx.recv() => UdpWake::Out(out),
                r = inbox.next(&sock) => UdpWake::In(r),
            }
        } else {
            tokio::select! {
                biased;
                r = inbox.next(&sock) => UdpWake::In(r),
                out = rx.recv() => UdpWake::Out(out),
            }
        };
        match wake {
            UdpWake::In(r) => {
                out_first = true;
                let Ok((slot, n, from)) = r else { continue };
                stats.datagrams_in.fetch_add(1, Relaxed);
                since_yield += 1;
                if since_yield == RECV_BURST {
                    // Let the hub take what this socket queued before reading on: a burst read
                    // to the end would hold every frame of it behind the last.
                    since_yield = 0;
                    tokio::task::yield_now().await;
                }
                frames.clear();
                decoder.push(&inbox.slot(slot)[..n], false, &mut frames);
                stats.count_rejections(&mut decoder);
                let now = Instant::now();
                for f in frames.drain(..) {
                    if fixed.is_none() {
                        let Ok(sysid) = u8::try_from(f.header.system_id) else { continue };
                        if !peers.admit(sysid, from, now) {
                            stats.rejected_spoofed.fetch_add(1, Relaxed);
                            tracing::debug!(sysid, %from, "frame claims a vehicle that speaks from another address: dropped");
                            continue;
                        }
                    }
                    if events.send(LinkEvent { link: id, at: now, inbound: f }).await.is_err() {
                        return;
                    }
                }
            }
            UdpWake::Out(out) => {
                out_first = false;
                let Some(out) = out else { return };
                let now = Instant::now();
                peers.expire(now);
                let targets: Vec<SocketAddr> = match (fixed, out.to) {
                    (Some(remote), _) => vec![remote],
                    (None, Some(sysid)) => match peers.get(sysid) {
                        Some(p) => vec![p],
                        None => {
                            // Not heard yet (or forgotten): nowhere to send it.
                            stats.dropped_outbound.fetch_add(1, Relaxed);
                            Vec::new()
                        }
                    },
                    (None, None) => peers.addresses(),
                };
                for t in targets {
                    if sock.send_to(&out.bytes, t).await.is_err() {
                        stats.dropped_outbound.fetch_add(1, Relaxed);
                    } else {
                        stats.datagrams_out.fetch_add(1, Relaxed);
                    }
                }
            }
        }
    }
}

/// What woke a UDP link's task: a datagram (its [`Inbox`] slot, length and source), or
/// something to send.
enum UdpWake {
    In(std::io::Result<(usize, usize, SocketAddr)>),
    Out(Option<Outgoing>),
}

/// The largest datagram a UDP link reads whole (a longer one is cut, as by `recv_from` into
/// a buffer of this size).
const MAX_DATAGRAM: usize = 65_536;

/// Datagrams one read of a UDP link's socket takes at most: [`RECV_BURST`] with
/// `recvmmsg`, one without.
#[cfg(target_os = "linux")]
const RECV_BATCH: usize = RECV_BURST;
#[cfg(not(target_os = "linux"))]
const RECV_BATCH: usize = 1;

/// Datagrams a UDP link has read from its socket and not yet handled, read [`RECV_BATCH`]
/// at a time with one `recvmmsg(2)` on Linux (one `recv_from` elsewhere). A swarm's
/// telemetry arrives as one datagram per vehicle per report, each from the vehicle's own
/// socket: the kernel's cost of entering and leaving a system call was a good part of the
/// controller's reading them one by one. The task handles them one at a time, in the order
/// the socket received them, exactly as if each had been read on its own.
struct Inbox {
    /// One buffer of [`MAX_DATAGRAM`] bytes per datagram a read takes (1..=[`RECV_BATCH`]).
    bufs: Vec<u8>,
    /// Slot, length and source of each datagram read, in order.
    got: Vec<(usize, usize, SocketAddr)>,
    /// The next one to hand out.
    next: usize,
}

impl Inbox {
    /// An inbox that reads up to `batch` datagrams at a time (clamped to 1..=[`RECV_BATCH`]).
    fn new(batch: usize) -> Inbox {
        let batch = batch.clamp(1, RECV_BATCH);
        Inbox { bufs: vec![0; batch * MAX_DATAGRAM], got: Vec::with_capacity(batch), next: 0 }
    }

    /// The next datagram: `(slot, length, source)`. Reads the socket only when every datagram
    /// read before has been handed out. Cancel-safe: nothing is taken until it returns.
    async fn next(&mut self, sock: &UdpSocket) -> std::io::Result<(usize, usize, SocketAddr)> {
        while self.next == self.got.len() {
            self.next = 0;
            self.got.clear();
            let (bufs, got) = (&mut self.bufs, &mut self.got);
            sock.async_io(tokio::io::Interest::READABLE, || recv_batch(sock, bufs, got)).await?;
        }
        self.next += 1;
        Ok(self.got[self.next - 1])
    }

    /// The buffer of the datagram in `slot`.
    fn slot(&self, slot: usize) -> &[u8] {
        &self.bufs[slot * MAX_DATAGRAM..(slot + 1) * MAX_DATAGRAM]
    }
}

/// Reads up to one datagram per [`MAX_DATAGRAM`] slot of `bufs` (at most [`RECV_BATCH`])
/// waiting on `sock` with one system call, their slots, lengths and sources into `got` (empty on entry); `WouldBlock`
/// when none is waiting.
#[cfg(target_os = "linux")]
fn recv_batch(sock: &UdpSocket, bufs: &mut [u8], got: &mut Vec<(usize, usize, SocketAddr)>) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    // SAFETY: all-zero bytes are valid values of these plain C structs.
    let mut addrs: [libc::sockaddr_storage; RECV_BATCH] = unsafe { std::mem::zeroed() };
    let mut iovs: [libc::iovec; RECV_BATCH] = unsafe { std::mem::zeroed() };
    let mut msgs: [libc::mmsghdr; RECV_BATCH] = unsafe { std::mem::zeroed() };
    let batch = bufs.len() / MAX_DATAGRAM;
    assert!((1..=RECV_BATCH).contains(&batch) && bufs.len() == batch * MAX_DATAGRAM);
    let base = bufs.as_mut_ptr();
    for (k, ((iov, msg), addr)) in iovs.iter_mut().zip(msgs.iter_mut()).zip(addrs.iter_mut()).take(batch).enumerate() {
        iov.iov_base = base.wrapping_add(k * MAX_DATAGRAM).cast();
        iov.iov_len = MAX_DATAGRAM;
        msg.msg_hdr.msg_name = (addr as *mut libc::sockaddr_storage).cast();
        msg.msg_hdr.msg_namelen = std::mem::size_of::<libc::sockaddr_storage>() as libc::socklen_t;
        msg.msg_hdr.msg_iov = iov;
        msg.msg_hdr.msg_iovlen = 1;
    }
    // SAFETY: every message points at its own iovec (one buffer of MAX_DATAGRAM bytes inside
    // `bufs`, which is batch * MAX_DATAGRAM long) and its own address storage, all of
    // which outlive the call; the fd is owned by `sock`. MSG_DONTWAIT: the socket is tokio's
    // (non-blocking already), and a blocking call would stall the runtime.
    let n = unsafe { libc::recvmmsg(sock.as_raw_fd(), msgs.as_mut_ptr(), batch as libc::c_uint, libc::MSG_DONTWAIT, std::ptr::null_mut()) };
    if n < 0 {
        return Err(std::io::Error::last_os_error());
    }
    for (k, (msg, addr)) in msgs.iter().zip(&addrs).take(n as usize).enumerate() {
        // A datagram longer than its buffer is cut to it, as recv_from would; one from an
        // address that is not IP (which a UDP socket cannot receive) is skipped.
        if let Some(from) = sockaddr(addr) {
            got.push((k, (msg.msg_len as usize).min(MAX_DATAGRAM), from));
        }
    }
    Ok(())
}

/// The source address `recvmmsg` wrote, if IPv4 or IPv6.
#[cfg(target_os = "linux")]
fn sockaddr(a: &libc::sockaddr_storage) -> Option<SocketAddr> {
    let a: *const libc::sockaddr_storage = a;
    // SAFETY: the family says which struct the kernel wrote; sockaddr_storage is large and
    // aligned enough for either.
    match unsafe { (*a).ss_family } as libc::c_int {
        libc::AF_INET => {
            let a = unsafe { &*a.cast::<libc::sockaddr_in>() };
            Some(SocketAddr::from((a.sin_addr.s_addr.to_ne_bytes(), u16::from_be(a.sin_port))))
        }
        libc::AF_INET6 => {
            let a = unsafe { &*a.cast::<libc::sockaddr_in6>() };
            let ip = std::net::Ipv6Addr::from(a.sin6_addr.s6_addr);
            Some(SocketAddr::V6(std::net::SocketAddrV6::new(ip, u16::from_be(a.sin6_port), a.sin6_flowinfo, a.sin6_scope_id)))
        }
        _ => None,
    }
}

/// One datagram at a time where `recvmmsg` is not there.
#[cfg(not(target_os = "linux"))]
fn recv_batch(sock: &UdpSocket, bufs: &mut [u8], got: &mut Vec<(usize, usize, SocketAddr)>) -> std::io::Result<()> {
    let (n, from) = sock.try_recv_from(&mut bufs[..MAX_DATAGRAM])?;
    got.push((0, n, from));
    Ok(())
}

/// A `udpin` socket's peer table: the address each system id speaks from and when it was
/// last heard. It is looked up for every frame received, so it is indexed by system id
/// rather than hashed.
pub struct Peers {
    by_sysid: Box<[Option<(SocketAddr, Instant)>; 256]>,
    len: usize,
}

impl Default for Peers {
    fn default() -> Peers {
        Peers { by_sysid: Box::new([None; 256]), len: 0 }
    }
}

impl Peers {
    /// Where `sysid` was last heard from.
    pub fn get(&self, sysid: u8) -> Option<SocketAddr> {
        self.by_sysid[usize::from(sysid)].map(|(addr, _)| addr)
    }

    /// Every peer's address, sorted, each once.
    fn addresses(&self) -> Vec<SocketAddr> {
        let mut v: Vec<SocketAddr> = self.by_sysid.iter().flatten().map(|p| p.0).collect();
        v.sort();
        v.dedup();
        v
    }

    /// Forgets the peers silent for [`PEER_EXPIRY`].
    fn expire(&mut self, now: Instant) {
        for p in self.by_sysid.iter_mut() {
            if p.is_some_and(|(_, seen)| now.duration_since(seen) >= PEER_EXPIRY) {
                *p = None;
                self.len -= 1;
            }
        }
    }

    /// The peer-table rule: a new sysid takes the address it speaks from (while the table
    /// has room); a known sysid keeps its address until that address has been silent for
    /// [`PEER_MOVE_AFTER`]. Returns whether the frame is admitted.
    pub fn admit(&mut self, sysid: u8, from: SocketAddr, now: Instant) -> bool {
        match &mut self.by_sysid[usize::from(sysid)] {
            Some((addr, seen)) if *addr == from => {
                *seen = now;
                true
            }
            Some((addr, seen)) => {
                if now.duration_since(*seen) >= PEER_MOVE_AFTER {
                    tracing::warn!(sysid, old = %addr, new = %from, "vehicle heard from a new address after {:.1} s of silence: commands follow it", now.duration_since(*seen).as_secs_f64());
                    *addr = from;
                    *seen = now;
                    true
                } else {
                    false
                }
            }
            None => {
                if self.len >= MAX_PEERS {
                    self.expire(now);
                    if self.len >= MAX_PEERS {
                        return false;
                    }
                }
                self.by_sysid[usize::from(sysid)] = Some((from, now));
                self.len += 1;
                true
            }
        }
    }
}

/// Why a stream connection ended.
enum Ended {
    /// The connection dropped (EOF, error): the link may reconnect.
    Dropped,
    /// The controller closed the link (or stopped listening): the task ends.
    Closed,
}

async fn stream_task<R, W>(
    id: usize,
    mut r: R,
    mut w: W,
    rx: &mut mpsc::Receiver<Outgoing>,
    events: &mpsc::Sender<LinkEvent>,
    decoder: &mut Decoder,
    stats: &LinkStats,
) -> Ended
where
    R: AsyncRead + Unpin,
    W: AsyncWrite + Unpin,
{
    let mut buf = vec![0u8; 8192];
    let mut frames = Vec::new();
    loop {
        tokio::select! {
            n = r.read(&mut buf) => {
                let n = match n { Ok(0) | Err(_) => return Ended::Dropped, Ok(n) => n };
                frames.clear();
                decoder.push(&buf[..n], true, &mut frames);
                stats.count_rejections(decoder);
                let now = Instant::now();
                for f in frames.drain(..) {
                    if events.send(LinkEvent { link: id, at: now, inbound: f }).await.is_err() {
                        return Ended::Closed;
                    }
                }
            }
            out = rx.recv() => {
                let Some(out) = out else { return Ended::Closed };
                if w.write_all(&out.bytes).await.is_err() {
                    stats.dropped_outbound.fetch_add(1, Relaxed);
                    return Ended::Dropped;
                }
            }
        }
    }
}


/// A simulated network's link is its own socket; a real link is opened once however many
/// vehicles use it.
pub fn link_key(l: &swarm_mission::Link, network: u16) -> String {
    if l.is_sim() {
        format!("sim:{network}")
    } else {
        l.to_string()
    }
}

/// Opens every vehicle's link once (`all_links`: each vehicle's link and network, `served`:
/// how many vehicles each [`link_key`] serves); links already in `by_name` (the SITL's) are
/// reused. Returns each vehicle's index into `links`. `fly`, `sim` and `monitor` open their
/// links through it.
pub async fn open_links(
    all_links: &[(Link, u16)],
    served: &std::collections::HashMap<String, usize>,
    links: &mut Vec<LinkTx>,
    by_name: &mut std::collections::HashMap<String, usize>,
    signing: Option<crate::mav::SigningKey>,
    events_tx: &tokio::sync::mpsc::Sender<LinkEvent>,
) -> Result<Vec<usize>, OpenError> {
    let mut resolved: Vec<usize> = Vec::new();
    for (l, net) in all_links {
        let key = link_key(l, *net);
        if let Some(&i) = by_name.get(&key) {
            resolved.push(i);
            continue;
        }
        let id = links.len();
        let st = std::sync::Arc::new(LinkStats::default());
        let queue = outbound_queue_for(served.get(&key).copied().unwrap_or(1));
        let tx = open(id, l, signing.clone(), events_tx.clone(), st, queue).await?;
        links.push(tx);
        by_name.insert(l.to_string(), id);
        resolved.push(id);
    }
    Ok(resolved)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn a_sysid_claimed_from_another_address_does_not_move_the_peer_until_the_owner_is_silent() {
        let owner: SocketAddr = "127.0.0.1:5001".parse().unwrap();
        let stranger: SocketAddr = "127.0.0.1:6666".parse().unwrap();
        let mut peers = Peers::default();
        let t0 = Instant::now();
        assert!(peers.admit(1, owner, t0));
        assert!(!peers.admit(1, stranger, t0 + Duration::from_millis(100)));
        assert!(peers.admit(1, owner, t0 + Duration::from_secs(1)));
        assert!(!peers.admit(1, stranger, t0 + Duration::from_secs(3)), "the owner spoke 2 s ago");
        assert_eq!(peers.get(1), Some(owner));
        // The owner silent for the move limit: a vehicle that really moved is followed.
        assert!(peers.admit(1, stranger, t0 + Duration::from_secs(1) + PEER_MOVE_AFTER));
        assert_eq!(peers.get(1), Some(stranger));
    }

    #[test]
    fn outbound_queues_grow_with_the_vehicles_they_serve() {
        assert_eq!(outbound_queue_for(3), OUTBOUND_QUEUE);
        assert_eq!(outbound_queue_for(254), OUTBOUND_QUEUE, "one network fits the minimum");
        assert_eq!(outbound_queue_for(1000), 1000 * FRAMES_PER_VEHICLE);
        assert_eq!(outbound_queue_for(usize::MAX), MAX_OUTBOUND_QUEUE);
    }

    #[tokio::test(start_paused = true)]
    async fn the_peer_table_is_bounded() {
        let mut peers = Peers::default();
        let t0 = Instant::now();
        for s in 0..=254u8 {
            assert!(peers.admit(s, format!("127.0.0.1:{}", 1000 + s as u16).parse().unwrap(), t0));
        }
        assert_eq!(peers.addresses().len(), MAX_PEERS);
        assert!(!peers.admit(255, "127.0.0.1:9".parse().unwrap(), t0));
        // Once the others have been silent long enough, a newcomer takes a forgotten place.
        assert!(peers.admit(255, "127.0.0.1:9".parse().unwrap(), t0 + PEER_EXPIRY));
        assert_eq!(peers.addresses(), vec!["127.0.0.1:9".parse().unwrap()]);
    }
}

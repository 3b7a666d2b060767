//! Links to vehicles: one tokio task per opened transport, a peer table per shared socket.
//!
//! Every link delivers the frames it decodes to one channel ([`LinkEvent`]) and takes
//! frames to send from its own channel ([`LinkTx`]). A `udpin` socket may serve a whole
//! swarm: it keeps a peer table keyed by system id (with the source address and the time it
//! was last heard), so a command for sysid 7 goes to the address sysid 7 last spoke from, not
//! to whoever spoke last. `udpout` sends to one fixed address; `tcp` connects out, `tcpin`
//! accepts one connection at a time; `serial` opens a tty with tokio-serial. Each link is
//! opened once however many vehicles use it. Links never panic on input: undecodable bytes
//! are skipped by [`crate::mav::Decoder`].

use crate::mav::{Decoder, Inbound};
use mavlink::SigningData;
use std::collections::HashMap;
use std::net::SocketAddr;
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
}

impl LinkTx {
    /// An in-memory link: what is sent comes out of the returned receiver (for tests and
    /// for embedding the controller in another program).
    pub fn channel(id: usize, name: &str) -> (LinkTx, mpsc::Receiver<Outgoing>) {
        let (tx, rx) = mpsc::channel(4096);
        (LinkTx { id, name: name.to_string(), tx }, rx)
    }

    /// Queues `bytes` for `to` (or all peers); false if the link has closed.
    pub fn send(&self, to: Option<u8>, bytes: Vec<u8>) -> bool {
        self.tx.try_send(Outgoing { to, bytes }).is_ok()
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
#[derive(Debug, Default)]
pub struct LinkStats {
    pub rejected_unsigned: std::sync::atomic::AtomicU64,
}

/// Opens `link` as link number `id`. Frames go to `events`; the returned [`LinkTx`] sends.
pub async fn open(
    id: usize,
    link: &Link,
    signing: Option<Arc<SigningData>>,
    events: mpsc::Sender<LinkEvent>,
    stats: Arc<LinkStats>,
) -> Result<LinkTx, OpenError> {
    let name = link.to_string();
    let err = |reason: String| OpenError { link: name.clone(), reason };
    let (tx, rx) = mpsc::channel::<Outgoing>(1024);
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
            let stream = tokio::time::timeout(Duration::from_secs(5), TcpStream::connect(addr(host, *port)))
                .await
                .map_err(|_| err("connection timed out after 5 s".into()))?
                .map_err(|e| err(e.to_string()))?;
            let _ = stream.set_nodelay(true);
            let (r, w) = stream.into_split();
            tokio::spawn(stream_task(id, r, w, rx, events, signing, stats));
        }
        Link::TcpIn { host, port } => {
            let listener = TcpListener::bind(addr(host, *port)).await.map_err(|e| err(e.to_string()))?;
            tokio::spawn(async move {
                // One client at a time, as a GCS link: the first to connect is served.
                if let Ok((stream, _)) = listener.accept().await {
                    let (r, w) = stream.into_split();
                    stream_task(id, r, w, rx, events, signing, stats).await;
                }
            });
        }
        Link::Serial { device, baud } => {
            use tokio_serial::SerialPortBuilderExt;
            let port = tokio_serial::new(device, *baud).open_native_async().map_err(|e| err(e.to_string()))?;
            let (r, w) = tokio::io::split(port);
            tokio::spawn(stream_task(id, r, w, rx, events, signing, stats));
        }
    }
    Ok(LinkTx { id, name, tx })
}

/// Serves an already bound UDP socket as a `udpin` link (used by `sim`, which must know the
/// port before the SITL starts sending to it).
pub fn attach_udp(
    id: usize,
    name: String,
    sock: UdpSocket,
    signing: Option<Arc<SigningData>>,
    events: mpsc::Sender<LinkEvent>,
    stats: Arc<LinkStats>,
) -> LinkTx {
    let (tx, rx) = mpsc::channel::<Outgoing>(1024);
    tokio::spawn(udp_task(id, sock, None, rx, events, signing, stats));
    LinkTx { id, name, tx }
}

fn addr(host: &str, port: u16) -> String {
    if host.contains(':') {
        format!("[{host}]:{port}")
    } else {
        format!("{host}:{port}")
    }
}

/// How long a peer may stay silent before the table forgets its address.
const PEER_EXPIRY: Duration = Duration::from_secs(60);

async fn udp_task(
    id: usize,
    sock: UdpSocket,
    fixed: Option<SocketAddr>,
    mut rx: mpsc::Receiver<Outgoing>,
    events: mpsc::Sender<LinkEvent>,
    signing: Option<Arc<SigningData>>,
    stats: Arc<LinkStats>,
) {
    use std::sync::atomic::Ordering::Relaxed;
    let mut decoder = Decoder::new(signing);
    let mut peers: HashMap<u8, (SocketAddr, Instant)> = HashMap::new();
    let mut buf = vec![0u8; 65_536];
    let mut frames = Vec::new();
    loop {
        tokio::select! {
            r = sock.recv_from(&mut buf) => {
                let Ok((n, from)) = r else { continue };
                frames.clear();
                decoder.push(&buf[..n], false, &mut frames);
                stats.rejected_unsigned.store(decoder.rejected_unsigned, Relaxed);
                let now = Instant::now();
                for f in frames.drain(..) {
                    if let Ok(sysid) = u8::try_from(f.header.system_id) {
                        peers.insert(sysid, (from, now));
                    }
                    if events.send(LinkEvent { link: id, at: now, inbound: f }).await.is_err() {
                        return;
                    }
                }
            }
            out = rx.recv() => {
                let Some(out) = out else { return };
                let now = Instant::now();
                peers.retain(|_, (_, seen)| now.duration_since(*seen) < PEER_EXPIRY);
                let targets: Vec<SocketAddr> = match (fixed, out.to) {
                    (Some(remote), _) => vec![remote],
                    (None, Some(sysid)) => peers.get(&sysid).map(|p| vec![p.0]).unwrap_or_default(),
                    (None, None) => {
                        let mut v: Vec<SocketAddr> = peers.values().map(|p| p.0).collect();
                        v.sort();
                        v.dedup();
                        v
                    }
                };
                for t in targets {
                    let _ = sock.send_to(&out.bytes, t).await;
                }
            }
        }
    }
}

async fn stream_task<R, W>(
    id: usize,
    mut r: R,
    mut w: W,
    mut rx: mpsc::Receiver<Outgoing>,
    events: mpsc::Sender<LinkEvent>,
    signing: Option<Arc<SigningData>>,
    stats: Arc<LinkStats>,
) where
    R: AsyncRead + Unpin + Send + 'static,
    W: AsyncWrite + Unpin + Send + 'static,
{
    use std::sync::atomic::Ordering::Relaxed;
    let mut decoder = Decoder::new(signing);
    let mut buf = vec![0u8; 8192];
    let mut frames = Vec::new();
    loop {
        tokio::select! {
            n = r.read(&mut buf) => {
                let n = match n { Ok(0) | Err(_) => return, Ok(n) => n };
                frames.clear();
                decoder.push(&buf[..n], true, &mut frames);
                stats.rejected_unsigned.store(decoder.rejected_unsigned, Relaxed);
                let now = Instant::now();
                for f in frames.drain(..) {
                    if events.send(LinkEvent { link: id, at: now, inbound: f }).await.is_err() {
                        return;
                    }
                }
            }
            out = rx.recv() => {
                let Some(out) = out else { return };
                if w.write_all(&out.bytes).await.is_err() {
                    return;
                }
            }
        }
    }
}

//! The agent's mesh transport: one UDP socket on the mesh radio's IP network.
//!
//! `--mesh udpout:HOST:PORT` sends to one address from an ephemeral port and hears what comes
//! back on it (the bundled SITL's radio, or a radio that forwards to its last sender);
//! `--mesh udpbcast:ADDR:PORT` binds PORT on every interface with SO_BROADCAST and sends to the
//! broadcast address ADDR:PORT, so every companion on the mesh network hears every other (and
//! itself: the view ignores its own system id). The port is bound with SO_REUSEADDR, so
//! several processes of one host share it and each hears every broadcast (a ground station
//! running `swarmctl beacon` and `swarmctl monitor` side by side). Datagrams only; nothing
//! else is read.

use crate::link::LinkStats;
use std::net::SocketAddr;
use std::sync::Arc;
use tokio::net::UdpSocket;

/// Where the agent's mesh broadcasts go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MeshLink {
    /// To one address (a radio's socket), replies on the same socket.
    UdpOut(SocketAddr),
    /// To a broadcast address, listening on its port.
    UdpBroadcast(SocketAddr),
}

impl std::str::FromStr for MeshLink {
    type Err = String;
    fn from_str(s: &str) -> Result<MeshLink, String> {
        let (kind, rest) = s
            .split_once(':')
            .ok_or_else(|| format!("`{s}`: expected udpout:HOST:PORT or udpbcast:ADDR:PORT"))?;
        let addr: SocketAddr = rest.parse().map_err(|e| format!("`{s}`: `{rest}` is not an IP address and port ({e}); expected udpout:HOST:PORT or udpbcast:ADDR:PORT"))?;
        match kind {
            "udpout" => Ok(MeshLink::UdpOut(addr)),
            "udpbcast" => Ok(MeshLink::UdpBroadcast(addr)),
            _ => Err(format!("`{s}`: `{kind}` is not a mesh link; expected udpout:HOST:PORT or udpbcast:ADDR:PORT")),
        }
    }
}

impl std::fmt::Display for MeshLink {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MeshLink::UdpOut(a) => write!(f, "udpout:{a}"),
            MeshLink::UdpBroadcast(a) => write!(f, "udpbcast:{a}"),
        }
    }
}

/// An opened mesh link.
pub struct MeshSocket {
    pub socket: UdpSocket,
    pub dest: SocketAddr,
    /// Where the datagrams read and sent are counted (`datagrams_in`/`datagrams_out`: what
    /// `sim --onboard --lockstep` compares with the SITL's radios).
    pub counts: Arc<LinkStats>,
}

impl MeshSocket {
    /// Counts into `counts` (shared with the agent's FC link) instead of its own.
    pub fn counted_in(self, counts: Arc<LinkStats>) -> MeshSocket {
        MeshSocket { counts, ..self }
    }
}

impl MeshLink {
    pub async fn open(&self) -> std::io::Result<MeshSocket> {
        match *self {
            MeshLink::UdpOut(dest) => {
                let local = if dest.is_ipv4() {
                    "0.0.0.0:0"
                } else {
                    "[::]:0"
                };
                let socket = UdpSocket::bind(local).await?;
                Ok(MeshSocket { socket, dest, counts: Arc::default() })
            }
            MeshLink::UdpBroadcast(dest) => {
                let socket = broadcast_socket(dest.port())?;
                Ok(MeshSocket { socket, dest, counts: Arc::default() })
            }
        }
    }
}

/// A UDP socket on `0.0.0.0:port` that sends broadcasts and shares its port with the other
/// sockets of this host bound the same way (SO_REUSEADDR: on Linux each of them receives every
/// broadcast datagram).
fn broadcast_socket(port: u16) -> std::io::Result<UdpSocket> {
    use socket2::{Domain, Protocol, Socket, Type};
    let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))?;
    socket.set_reuse_address(true)?;
    socket.set_broadcast(true)?;
    socket.set_nonblocking(true)?;
    socket.bind(&SocketAddr::new(std::net::Ipv4Addr::UNSPECIFIED.into(), port).into())?;
    UdpSocket::from_std(socket.into())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    /// Two agents of one host on the same udpbcast port (loopback's broadcast address) each
    /// hear the other's datagram and their own, as on a mesh LAN.
    #[tokio::test]
    async fn udpbcast_sockets_of_one_host_share_the_port_and_hear_every_broadcast() {
        // An OS-chosen port, held open by a third socket bound the same way.
        let holder = broadcast_socket(0).expect("bind a broadcast socket");
        let port = holder.local_addr().unwrap().port();
        let link: MeshLink = format!("udpbcast:127.255.255.255:{port}").parse().unwrap();
        let a = link.open().await.expect("first agent's mesh socket");
        let b = link.open().await.expect("second agent's mesh socket, same port");
        a.socket.send_to(b"from a", a.dest).await.unwrap();
        for (name, sock) in [("a", &a.socket), ("b", &b.socket), ("holder", &holder)] {
            let mut buf = [0u8; 16];
            let (n, _) = tokio::time::timeout(Duration::from_secs(5), sock.recv_from(&mut buf))
                .await
                .unwrap_or_else(|_| panic!("{name} heard nothing within 5 s"))
                .unwrap();
            assert_eq!(&buf[..n], b"from a", "{name}");
        }
    }

    #[test]
    fn mesh_links_parse_and_refuse_with_what_is_accepted() {
        assert_eq!("udpout:127.0.0.1:14600".parse::<MeshLink>(), Ok(MeshLink::UdpOut("127.0.0.1:14600".parse().unwrap())));
        assert_eq!("udpbcast:10.42.0.255:14600".parse::<MeshLink>().unwrap().to_string(), "udpbcast:10.42.0.255:14600");
        let e = "tcp:1.2.3.4:5".parse::<MeshLink>().unwrap_err();
        assert!(e.contains("expected udpout:HOST:PORT or udpbcast:ADDR:PORT"), "{e}");
        let e = "udpbcast:nowhere".parse::<MeshLink>().unwrap_err();
        assert!(e.contains("is not an IP address and port"), "{e}");
    }
}

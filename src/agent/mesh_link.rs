//! The agent's mesh transport: one UDP socket on the mesh radio's IP network.
//!
//! `--mesh udpout:HOST:PORT` sends to one address from an ephemeral port and hears what comes
//! back on it (the bundled SITL's radio, or a radio that forwards to its last sender);
//! `--mesh udpbcast:ADDR:PORT` binds PORT on every interface with SO_BROADCAST and sends to the
//! broadcast address ADDR:PORT, so every companion on the mesh network hears every other (and
//! itself: the view ignores its own system id). Datagrams only; nothing else is read.

use std::net::SocketAddr;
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
                Ok(MeshSocket { socket, dest })
            }
            MeshLink::UdpBroadcast(dest) => {
                let socket = UdpSocket::bind(SocketAddr::new(
                    std::net::Ipv4Addr::UNSPECIFIED.into(),
                    dest.port(),
                ))
                .await?;
                socket.set_broadcast(true)?;
                Ok(MeshSocket { socket, dest })
            }
        }
    }
}

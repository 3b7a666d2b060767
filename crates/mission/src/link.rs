//! Link addresses, written as MAVProxy and the mavlink crate write them.
//!
//! `sim` (a vehicle of the bundled SITL), `udpin:HOST:PORT` (listen), `udpout:HOST:PORT`
//! (send to), `tcp:HOST:PORT` or `tcpout:HOST:PORT` (connect to), `tcpin:HOST:PORT`
//! (listen), `serial:DEVICE:BAUD`. IPv6 hosts go in brackets: `udpin:[::1]:14550`.

use serde::Serialize;
use std::fmt;

#[derive(Debug, Clone, PartialEq, Eq, Hash, Serialize)]
#[serde(into = "String")]
pub enum Link {
    Sim,
    UdpIn { host: String, port: u16 },
    UdpOut { host: String, port: u16 },
    TcpOut { host: String, port: u16 },
    TcpIn { host: String, port: u16 },
    Serial { device: String, baud: u32 },
}

/// What a link string must look like.
pub const ACCEPTED_LINKS: &str =
    "sim, udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT (tcpout:), tcpin:HOST:PORT or serial:DEVICE:BAUD";

/// Longest link string accepted, in bytes (serial device paths under `/dev/serial/by-id/`
/// run to about 100).
pub const MAX_LINK_BYTES: usize = 256;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("link `{input}`: {problem}; expected {ACCEPTED_LINKS}")]
pub struct LinkError {
    pub input: String,
    pub problem: String,
}

impl Link {
    pub fn parse(s: &str) -> Result<Link, LinkError> {
        let err = |problem: &str| LinkError { input: printable(s), problem: problem.to_string() };
        if s.len() > MAX_LINK_BYTES {
            return Err(err(&format!("{} bytes long, more than the {MAX_LINK_BYTES} accepted", s.len())));
        }
        if s.chars().any(char::is_control) {
            return Err(err("it contains a control character"));
        }
        if s == "sim" {
            return Ok(Link::Sim);
        }
        let (scheme, rest) = s.split_once(':').ok_or_else(|| err("no scheme"))?;
        match scheme {
            "udpin" | "udpout" | "udp" | "tcp" | "tcpout" | "tcpin" => {
                let (host, port) = split_host_port(rest).ok_or_else(|| err("expected HOST:PORT after the scheme"))?;
                let port: u16 = port.parse().map_err(|_| err("the port must be a number in 1..=65535"))?;
                if port == 0 {
                    return Err(err("the port must be a number in 1..=65535"));
                }
                if host.is_empty() {
                    return Err(err("the host is empty"));
                }
                let host = host.to_string();
                Ok(match scheme {
                    "udpin" | "udp" => Link::UdpIn { host, port },
                    "udpout" => Link::UdpOut { host, port },
                    "tcpin" => Link::TcpIn { host, port },
                    _ => Link::TcpOut { host, port },
                })
            }
            "serial" => {
                let (device, baud) = rest.rsplit_once(':').ok_or_else(|| err("expected serial:DEVICE:BAUD"))?;
                let baud: u32 = baud.parse().map_err(|_| err("the baud rate must be a number such as 57600 or 115200"))?;
                if device.is_empty() || baud == 0 {
                    return Err(err("expected serial:DEVICE:BAUD with a device path and a positive baud rate"));
                }
                Ok(Link::Serial { device: device.to_string(), baud })
            }
            _ => Err(err(&format!("unknown scheme `{scheme}`"))),
        }
    }

    pub fn is_sim(&self) -> bool {
        matches!(self, Link::Sim)
    }
}

/// `s` with control characters escaped, cut to [`MAX_LINK_BYTES`] characters.
fn printable(s: &str) -> String {
    s.chars().take(MAX_LINK_BYTES).map(|c| if c.is_control() { c.escape_default().collect() } else { c.to_string() }).collect()
}

fn split_host_port(s: &str) -> Option<(&str, &str)> {
    if let Some(rest) = s.strip_prefix('[') {
        let (host, after) = rest.split_once(']')?;
        Some((host, after.strip_prefix(':')?))
    } else {
        s.rsplit_once(':')
    }
}

impl fmt::Display for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let hp = |f: &mut fmt::Formatter<'_>, scheme: &str, host: &str, port: u16| {
            if host.contains(':') {
                write!(f, "{scheme}:[{host}]:{port}")
            } else {
                write!(f, "{scheme}:{host}:{port}")
            }
        };
        match self {
            Link::Sim => write!(f, "sim"),
            Link::UdpIn { host, port } => hp(f, "udpin", host, *port),
            Link::UdpOut { host, port } => hp(f, "udpout", host, *port),
            Link::TcpOut { host, port } => hp(f, "tcp", host, *port),
            Link::TcpIn { host, port } => hp(f, "tcpin", host, *port),
            Link::Serial { device, baud } => write!(f, "serial:{device}:{baud}"),
        }
    }
}

impl From<Link> for String {
    fn from(l: Link) -> String {
        l.to_string()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_documented_form_parses_and_prints_back() {
        for s in ["sim", "udpin:0.0.0.0:14550", "udpout:127.0.0.1:14555", "tcp:127.0.0.1:5760", "tcpin:[::1]:5762", "serial:/dev/ttyUSB0:57600"] {
            assert_eq!(Link::parse(s).unwrap().to_string(), s);
        }
        assert_eq!(Link::parse("tcpout:h:1").unwrap(), Link::TcpOut { host: "h".into(), port: 1 });
    }

    #[test]
    fn bad_links_say_what_is_accepted() {
        let long = format!("serial:/dev/{}:57600", "x".repeat(MAX_LINK_BYTES));
        for s in ["", "udpin:14550", "udp:host:99999", "serial:/dev/ttyUSB0", "carrier-pigeon:1:2", "serial:/dev/tty\0S0:57600", "udpin:lo\ncalhost:1", &long] {
            let e = Link::parse(s).unwrap_err().to_string();
            assert!(e.contains("expected sim, udpin:HOST:PORT"), "{e}");
        }
    }
}

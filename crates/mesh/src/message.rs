//! The two messages of the mesh dialect (`message_definitions/swarmctl.xml`), their wire
//! layout, and the latent's quantization.
//!
//! Written by hand against the XML: fields in MAVLink 2 wire order (sorted by type size,
//! stable), little-endian, CRC_EXTRA as MAVLink's generator computes it. The test
//! `tests/dialect.rs` recomputes both from the XML, so the file and the code cannot drift.
//! Decoding checks every field's range ([`crate::Reject::BadField`]); a value that passes is
//! safe to index with (an action is `0..=8`, a latent at most [`MAX_LATENT`] long).

use crate::frame::{self, Header, RawFrame, Reject};

/// SWARM_MESH_NODE's message id.
pub const NODE_ID: u32 = 44000;
/// SWARM_MESH_TARGET's message id.
pub const TARGET_ID: u32 = 44001;
/// CRC_EXTRA of SWARM_MESH_NODE (checked against the XML by `tests/dialect.rs`).
pub const NODE_CRC_EXTRA: u8 = 92;
/// CRC_EXTRA of SWARM_MESH_TARGET.
pub const TARGET_CRC_EXTRA: u8 = 52;
/// SWARM_MESH_NODE's full payload length.
pub const NODE_LEN: usize = 44 + 4 + MAX_LATENT;
/// SWARM_MESH_TARGET's full payload length.
pub const TARGET_LEN: usize = 18;
/// The longest latent a node message carries.
pub const MAX_LATENT: usize = 64;
/// The component id the mesh messages are sent from (MAV_COMP_ID_ONBOARD_COMPUTER).
pub const MESH_COMPONENT: u8 = 191;
/// common.xml's HEARTBEAT: every MAVLink component sends one at 1 Hz, and an agent does so on
/// the mesh too (MAV_TYPE_ONBOARD_CONTROLLER), which also tells a radio that keeps a peer
/// table (the bundled SITL's) where to deliver before the agent has anything else to say.
pub const HEARTBEAT_ID: u32 = 0;
pub const HEARTBEAT_CRC_EXTRA: u8 = 50;
pub const HEARTBEAT_LEN: usize = 9;
/// MAV_TYPE_ONBOARD_CONTROLLER, MAV_AUTOPILOT_INVALID, MAV_STATE_ACTIVE.
const HEARTBEAT_PAYLOAD: [u8; HEARTBEAT_LEN] = [0, 0, 0, 0, 18, 8, 0, 4, 3];

/// Which of DGN's two rounds a node message belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Round 1: the node's own features.
    Features = 1,
    /// Round 2: features and the node's first-layer latent.
    Latent = 2,
}

/// A latent quantized to int8 with one scale for the message: `value = q[i] * scale`,
/// `scale = max|x| / 127`, round to nearest. The error per entry is at most `scale / 2`.
#[derive(Debug, Clone, PartialEq)]
pub struct QuantizedLatent {
    pub scale: f32,
    pub values: Vec<i8>,
}

impl QuantizedLatent {
    /// Quantizes `x` (at most [`MAX_LATENT`] entries are kept; non-finite entries count as 0).
    pub fn quantize(x: &[f32]) -> QuantizedLatent {
        let x = &x[..x.len().min(MAX_LATENT)];
        let max = x.iter().filter(|v| v.is_finite()).fold(0f32, |m, v| m.max(v.abs()));
        if max == 0.0 {
            return QuantizedLatent { scale: 0.0, values: vec![0; x.len()] };
        }
        let scale = max / 127.0;
        let values = x.iter().map(|v| if v.is_finite() { (v / scale).round().clamp(-127.0, 127.0) as i8 } else { 0 }).collect();
        QuantizedLatent { scale, values }
    }

    pub fn dequantize(&self) -> Vec<f32> {
        self.values.iter().map(|&q| q as f32 * self.scale).collect()
    }
}

/// SWARM_MESH_NODE: one agent's broadcast of one round of one decision period.
#[derive(Debug, Clone, PartialEq)]
pub struct NodeState {
    pub decision: u32,
    pub lat: i32,
    pub lon: i32,
    /// MSL, mm.
    pub alt: i32,
    /// The two targets the node observes (node features 5-8): `[lat, lon]` degE7, `alt` mm.
    pub targets: [[i32; 3]; 2],
    pub phase: Phase,
    pub last_action: u8,
    pub degree: u8,
    /// Empty in phase 1.
    pub latent: QuantizedLatent,
}

/// SWARM_MESH_TARGET: a ground radio's position, first-hand or relayed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TargetPosition {
    pub age_ms: u32,
    pub lat: i32,
    pub lon: i32,
    /// MSL, mm.
    pub alt: i32,
    pub target: u8,
    pub hops: u8,
}

/// A message of the mesh dialect.
#[derive(Debug, Clone, PartialEq)]
pub enum MeshMessage {
    Node(NodeState),
    Target(TargetPosition),
    /// A HEARTBEAT: who is on the mesh (its fields are not kept).
    Heartbeat,
}

/// `(crc_extra, encoded_len)` of a message id of this dialect.
pub fn lookup(msg_id: u32) -> Option<(u8, usize)> {
    match msg_id {
        NODE_ID => Some((NODE_CRC_EXTRA, NODE_LEN)),
        TARGET_ID => Some((TARGET_CRC_EXTRA, TARGET_LEN)),
        HEARTBEAT_ID => Some((HEARTBEAT_CRC_EXTRA, HEARTBEAT_LEN)),
        _ => None,
    }
}

fn i32_at(p: &[u8], at: usize) -> i32 {
    i32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}

impl MeshMessage {
    pub fn id(&self) -> u32 {
        match self {
            MeshMessage::Node(_) => NODE_ID,
            MeshMessage::Target(_) => TARGET_ID,
            MeshMessage::Heartbeat => HEARTBEAT_ID,
        }
    }

    /// The full payload, in wire order.
    pub fn payload(&self) -> Vec<u8> {
        match self {
            MeshMessage::Node(n) => {
                let mut p = Vec::with_capacity(NODE_LEN);
                p.extend_from_slice(&n.decision.to_le_bytes());
                for v in [n.lat, n.lon, n.alt, n.targets[0][0], n.targets[0][1], n.targets[0][2], n.targets[1][0], n.targets[1][1], n.targets[1][2]] {
                    p.extend_from_slice(&v.to_le_bytes());
                }
                p.extend_from_slice(&n.latent.scale.to_le_bytes());
                let len = n.latent.values.len().min(MAX_LATENT);
                p.extend_from_slice(&[n.phase as u8, n.last_action, n.degree, len as u8]);
                p.extend(n.latent.values[..len].iter().map(|&q| q as u8));
                p.resize(NODE_LEN, 0);
                p
            }
            MeshMessage::Target(t) => {
                let mut p = Vec::with_capacity(TARGET_LEN);
                p.extend_from_slice(&t.age_ms.to_le_bytes());
                p.extend_from_slice(&t.lat.to_le_bytes());
                p.extend_from_slice(&t.lon.to_le_bytes());
                p.extend_from_slice(&t.alt.to_le_bytes());
                p.extend_from_slice(&[t.target, t.hops]);
                p
            }
            MeshMessage::Heartbeat => HEARTBEAT_PAYLOAD.to_vec(),
        }
    }

    /// One MAVLink 2 frame carrying this message.
    pub fn encode(&self, header: Header) -> Vec<u8> {
        let (extra, _) = lookup(self.id()).expect("our own ids are in the table");
        frame::encode(header, self.id(), extra, &self.payload())
    }

    /// The message of a checked frame, its fields range-checked.
    pub fn parse(frame: &RawFrame) -> Result<MeshMessage, Reject> {
        let p = &frame.payload;
        match frame.msg_id {
            NODE_ID if p.len() == NODE_LEN => {
                let phase = match p[44] {
                    1 => Phase::Features,
                    2 => Phase::Latent,
                    _ => return Err(Reject::BadField),
                };
                let (last_action, degree, len) = (p[45], p[46], p[47] as usize);
                let scale = f32::from_le_bytes([p[40], p[41], p[42], p[43]]);
                if last_action > 8 || len > MAX_LATENT || !scale.is_finite() || scale < 0.0 || (phase == Phase::Features && len != 0) {
                    return Err(Reject::BadField);
                }
                Ok(MeshMessage::Node(NodeState {
                    decision: u32::from_le_bytes([p[0], p[1], p[2], p[3]]),
                    lat: i32_at(p, 4),
                    lon: i32_at(p, 8),
                    alt: i32_at(p, 12),
                    targets: [[i32_at(p, 16), i32_at(p, 20), i32_at(p, 24)], [i32_at(p, 28), i32_at(p, 32), i32_at(p, 36)]],
                    phase,
                    last_action,
                    degree,
                    latent: QuantizedLatent { scale, values: p[48..48 + len].iter().map(|&b| b as i8).collect() },
                }))
            }
            TARGET_ID if p.len() == TARGET_LEN => Ok(MeshMessage::Target(TargetPosition {
                age_ms: u32::from_le_bytes([p[0], p[1], p[2], p[3]]),
                lat: i32_at(p, 4),
                lon: i32_at(p, 8),
                alt: i32_at(p, 12),
                target: p[16],
                hops: p[17],
            })),
            HEARTBEAT_ID if p.len() == HEARTBEAT_LEN => Ok(MeshMessage::Heartbeat),
            _ => Err(Reject::UnknownMessage),
        }
    }
}

/// [`decode`] for a receiver that checks signatures: every message with its sender and the
/// range of its frame's bytes in `data` (signed or not: the caller checks and refuses).
pub fn decode_signed(data: &[u8], rejected: &mut [u64; 6]) -> Vec<(Header, MeshMessage, std::ops::Range<usize>)> {
    frame::decode_signed_datagram(data, lookup, rejected)
        .into_iter()
        .filter_map(|(f, at)| match MeshMessage::parse(&f) {
            Ok(m) => Some((f.header, m, at)),
            Err(r) => {
                rejected[r.index()] += 1;
                None
            }
        })
        .collect()
}

/// Decodes a datagram into the mesh messages it holds, with their senders; rejected
/// candidates are counted into `rejected` (by [`Reject::index`]). Signed frames are refused.
pub fn decode(data: &[u8], rejected: &mut [u64; 6]) -> Vec<(Header, MeshMessage)> {
    frame::decode_datagram(data, lookup, rejected)
        .into_iter()
        .filter_map(|f| match MeshMessage::parse(&f) {
            Ok(m) => Some((f.header, m)),
            Err(r) => {
                rejected[r.index()] += 1;
                None
            }
        })
        .collect()
}

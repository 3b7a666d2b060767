//! MAVLink 2 framing for the mesh dialect: bytes <-> (header, payload), checked.
//!
//! What lives here: the MAVLink 2 frame layout (`0xFD`, length, flags, sequence, system and
//! component id, 24-bit message id, payload, CRC-16/MCRF4XX seeded with the message's
//! CRC_EXTRA), the CRC itself, and [`decode_datagram`], which finds every valid frame in a
//! datagram. What does not: the messages' fields ([`crate::message`]). Nothing here panics on
//! input: a truncated frame, a bad checksum, a frame too long for its message or a message
//! of another dialect is a [`Reject`], counted by the caller, and the scan goes on at the
//! next byte, so garbage before a frame never hides it.
//!
//! Signed frames (incompatibility flag 0x01) are refused by [`decode_datagram`]: a receiver
//! that cannot check a signature must not trust the frame. A receiver that can (the agents
//! with a mesh signing key) takes them through [`decode_signed_datagram`], which hands back
//! each frame's bytes for the signature check and accepts no other flag. MAVLink 1 frames
//! are refused too: the messages' ids do not fit in one byte.

/// MAVLink 2 start-of-frame marker.
pub const STX_V2: u8 = 0xFD;
/// Header bytes before the payload (marker included).
pub const HEADER_LEN: usize = 10;
/// Checksum bytes after the payload.
pub const CRC_LEN: usize = 2;
/// MAVLink 2's signing incompatibility flag.
pub const IFLAG_SIGNED: u8 = 0x01;
/// The largest frame this dialect writes or reads.
pub const MAX_FRAME_LEN: usize = HEADER_LEN + 255 + CRC_LEN;

/// Who sent a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Header {
    pub sequence: u8,
    pub system_id: u8,
    pub component_id: u8,
}

/// Why bytes at a frame marker were not a frame of this dialect.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// Fewer bytes than the header says the frame has.
    Truncated,
    /// The checksum does not match (corruption, or another dialect's message with our id).
    BadCrc,
    /// A message id this dialect does not define.
    UnknownMessage,
    /// A payload longer than the message's encoded length.
    Oversize,
    /// Incompatibility flags this receiver does not support (signing included).
    UnsupportedFlags,
    /// A field out of its range (an action above 8, a latent longer than 64, a bad phase).
    BadField,
}

impl Reject {
    pub const ALL: [Reject; 6] = [Reject::Truncated, Reject::BadCrc, Reject::UnknownMessage, Reject::Oversize, Reject::UnsupportedFlags, Reject::BadField];
    pub fn index(self) -> usize {
        Reject::ALL.iter().position(|r| *r == self).unwrap_or(0)
    }
}

/// CRC-16/MCRF4XX ("X.25" in MAVLink's sources), one byte at a time.
pub fn crc_accumulate(crc: u16, byte: u8) -> u16 {
    let mut tmp = byte ^ (crc & 0xFF) as u8;
    tmp ^= tmp << 4;
    let tmp = tmp as u16;
    (crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)
}

/// The CRC of `bytes` from MAVLink's seed 0xFFFF.
pub fn crc(bytes: &[u8]) -> u16 {
    bytes.iter().fold(0xFFFF, |c, &b| crc_accumulate(c, b))
}

/// Writes one MAVLink 2 frame: `payload` is the full encoded payload; trailing zeros are
/// cut as MAVLink 2 requires (at least one byte is kept).
pub fn encode(header: Header, msg_id: u32, crc_extra: u8, payload: &[u8]) -> Vec<u8> {
    let mut len = payload.len();
    while len > 1 && payload[len - 1] == 0 {
        len -= 1;
    }
    let len = len.min(255);
    let mut out = Vec::with_capacity(HEADER_LEN + len + CRC_LEN);
    out.extend_from_slice(&[STX_V2, len as u8, 0, 0, header.sequence, header.system_id, header.component_id]);
    out.extend_from_slice(&msg_id.to_le_bytes()[..3]);
    out.extend_from_slice(&payload[..len]);
    let c = crc_accumulate(crc(&out[1..]), crc_extra);
    out.extend_from_slice(&c.to_le_bytes());
    out
}

/// A checked frame: header, message id and the payload zero-extended to the message's
/// encoded length.
#[derive(Debug, Clone, PartialEq)]
pub struct RawFrame {
    pub header: Header,
    pub msg_id: u32,
    pub payload: Vec<u8>,
}

/// Checks the frame starting at `data[0]` (a marker). `lookup` gives a message id's
/// `(crc_extra, encoded_len)`. On success also returns the frame's length in bytes. Signed
/// frames are refused ([`Reject::UnsupportedFlags`]).
pub fn check(data: &[u8], lookup: impl Fn(u32) -> Option<(u8, usize)>) -> Result<(RawFrame, usize), Reject> {
    check_frame(data, lookup, false)
}

/// [`check`], accepting the signing flag (and no other) when `signed_ok`; the signature
/// itself is the caller's to check, over the frame's bytes.
pub fn check_frame(data: &[u8], lookup: impl Fn(u32) -> Option<(u8, usize)>, signed_ok: bool) -> Result<(RawFrame, usize), Reject> {
    if data.len() < HEADER_LEN {
        return Err(Reject::Truncated);
    }
    let len = data[1] as usize;
    let incompat = data[2];
    let signed = incompat & IFLAG_SIGNED != 0;
    let total = HEADER_LEN + len + CRC_LEN + if signed { 13 } else { 0 };
    if data.len() < total {
        return Err(Reject::Truncated);
    }
    let msg_id = u32::from_le_bytes([data[7], data[8], data[9], 0]);
    let (extra, encoded_len) = lookup(msg_id).ok_or(Reject::UnknownMessage)?;
    let body_end = HEADER_LEN + len;
    let want = u16::from_le_bytes([data[body_end], data[body_end + 1]]);
    if crc_accumulate(crc(&data[1..body_end]), extra) != want {
        return Err(Reject::BadCrc);
    }
    if incompat != 0 && !(signed_ok && incompat == IFLAG_SIGNED) {
        return Err(Reject::UnsupportedFlags);
    }
    if len > encoded_len {
        return Err(Reject::Oversize);
    }
    let mut payload = data[HEADER_LEN..body_end].to_vec();
    payload.resize(encoded_len, 0);
    let header = Header { sequence: data[4], system_id: data[5], component_id: data[6] };
    Ok((RawFrame { header, msg_id, payload }, total))
}

/// Every valid frame in one datagram, and the rejections met on the way (by
/// [`Reject::index`]). A candidate that fails costs one byte and the scan goes on.
pub fn decode_datagram(data: &[u8], lookup: impl Fn(u32) -> Option<(u8, usize)>, rejected: &mut [u64; 6]) -> Vec<RawFrame> {
    scan(data, lookup, rejected, false).into_iter().map(|(f, _)| f).collect()
}

/// [`decode_datagram`] for a receiver that checks signatures: signed frames are taken too,
/// each with the range of its bytes in `data` (what [`mav_signing`]-style verification
/// reads). Unsigned frames are returned as well: refusing them is the caller's policy.
pub fn decode_signed_datagram(data: &[u8], lookup: impl Fn(u32) -> Option<(u8, usize)>, rejected: &mut [u64; 6]) -> Vec<(RawFrame, std::ops::Range<usize>)> {
    scan(data, lookup, rejected, true)
}

fn scan(data: &[u8], lookup: impl Fn(u32) -> Option<(u8, usize)>, rejected: &mut [u64; 6], signed_ok: bool) -> Vec<(RawFrame, std::ops::Range<usize>)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < data.len() {
        let Some(off) = data[i..].iter().position(|&b| b == STX_V2) else { break };
        i += off;
        match check_frame(&data[i..], &lookup, signed_ok) {
            Ok((frame, len)) => {
                out.push((frame, i..i + len));
                i += len;
            }
            Err(r) => {
                rejected[r.index()] += 1;
                i += 1;
            }
        }
    }
    out
}

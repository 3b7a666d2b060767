//! MAVLink framing: bytes in, checked frames out; messages in, bytes out.
//!
//! This module is the only place that looks at raw MAVLink bytes. [`FrameReader`] scans a
//! byte stream (a TCP connection, or one UDP datagram at a time) for MAVLink 1 and 2 frames,
//! checks each frame's CRC with the dialect's CRC_EXTRA and decodes the payload; anything
//! else (noise, wrong CRCs, truncated frames, unknown message ids, unknown incompatibility
//! flags, values the dialect cannot represent) is skipped and counted, never an error and
//! never a panic. A signed frame is decoded like any other and keeps its bytes
//! ([`Frame::signed`]) for the signature check, which is the transports' ([`crate::transport`],
//! with the vehicle's key). [`encode`] writes MAVLink 2 frames; [`sign`] signs one.
//!
//! `COMMAND_LONG` and `COMMAND_INT` are decoded here by hand into [`Command`], and
//! `COMMAND_ACK` is encoded by hand, because the generated `MavCmd` enum cannot hold a
//! command id the dialect does not know, and ArduPilot answers such a command with
//! `MAV_RESULT_UNSUPPORTED` rather than silence. Callers: [`crate::transport`] (decoding) and
//! [`crate::vehicle`] (encoding, through [`crate::world`]).

use mavlink::dialects::ardupilotmega::MavMessage;
use mavlink::{Message, MavlinkVersion};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const V1_HEADER: usize = 6;
const V2_HEADER: usize = 10;
const SIGNATURE_LEN: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;
/// Longest frame: MAVLink 2 header, 255 payload bytes, CRC, signature.
pub const MAX_FRAME: usize = V2_HEADER + 255 + 2 + SIGNATURE_LEN;
/// A stream reader keeps at most this much unparsed data; beyond it the oldest bytes are
/// dropped (a peer streaming garbage cannot make us grow without bound).
const MAX_BUFFERED: usize = 16 * 1024;

pub const COMMAND_INT_ID: u32 = 75;
pub const COMMAND_LONG_ID: u32 = 76;
pub const COMMAND_ACK_ID: u32 = 77;
const COMMAND_INT_CRC: u8 = 158;
const COMMAND_LONG_CRC: u8 = 152;
const COMMAND_ACK_CRC: u8 = 143;

/// A command from COMMAND_LONG or COMMAND_INT, with the command id kept as a number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Command {
    pub command: u16,
    pub target_system: u8,
    pub target_component: u8,
    /// param1..param7. For COMMAND_INT, params 5 and 6 are `x` and `y` (degrees * 1e7 for
    /// global frames) and param 7 is `z`.
    pub params: [f32; 7],
    /// COMMAND_INT only: the integer x and y, and the frame.
    pub int_xy: Option<(i32, i32, u8)>,
}

/// The decoded content of one frame.
// Frames live for one hand-over; boxing the message would cost an allocation per frame.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone)]
pub enum Payload {
    Message(MavMessage),
    Command(Command),
    /// COMMAND_ACK, decoded by hand like the commands (a GCS-side reader needs it).
    Ack(Ack),
}

/// One checked frame.
#[derive(Debug, Clone)]
pub struct Frame {
    pub version: MavlinkVersion,
    pub sequence: u8,
    pub system_id: u8,
    pub component_id: u8,
    pub message_id: u32,
    pub payload: Payload,
    /// The whole frame as it came, when it was signed (what the signature check needs);
    /// `None` for an unsigned frame.
    pub signed: Option<Box<[u8]>>,
}

impl Frame {
    /// The system this frame is addressed to, if it names one (0 means broadcast).
    pub fn target_system(&self) -> Option<u8> {
        match &self.payload {
            Payload::Command(c) => Some(c.target_system),
            Payload::Message(m) => m.target_system_id(),
            Payload::Ack(a) => Some(a.target_system),
        }
    }
}

/// Counters of what a reader threw away, for logs and tests.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Discards {
    /// Bytes skipped while looking for a start-of-frame marker.
    pub noise_bytes: u64,
    /// Frames whose CRC did not match (or whose message id the dialect does not know).
    pub bad_crc: u64,
    /// Frames with a valid CRC whose payload the dialect refused (e.g. an invalid enum).
    pub undecodable: u64,
    /// Frames with incompatibility flags other than "signed" (e.g. 32-bit system ids).
    pub unsupported: u64,
}

/// Scans bytes for MAVLink frames. Feed it with [`push`](Self::push), drain it with
/// [`next_frame`](Self::next_frame).
#[derive(Debug, Default)]
pub struct FrameReader {
    buf: Vec<u8>,
    pub discards: Discards,
}

impl FrameReader {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
        if self.buf.len() > MAX_BUFFERED {
            let excess = self.buf.len() - MAX_BUFFERED;
            self.buf.drain(..excess);
            self.discards.noise_bytes += excess as u64;
        }
    }

    /// Drops whatever is buffered.
    pub fn clear(&mut self) {
        self.discards.noise_bytes += self.buf.len() as u64;
        self.buf.clear();
    }

    /// The end of a UDP datagram (frames never span datagrams): what is still buffered can
    /// never complete, so a marker that announced more bytes than came was noise; skip it
    /// and look for frames after it. Calls `f` for every frame found, then empties the
    /// buffer.
    pub fn finish_datagram(&mut self, mut f: impl FnMut(Frame)) {
        loop {
            while let Some(frame) = self.next_frame() {
                f(frame);
            }
            if self.buf.is_empty() {
                return;
            }
            self.buf.drain(..1);
            self.discards.noise_bytes += 1;
        }
    }

    /// The next complete, valid frame, or `None` when more bytes are needed.
    pub fn next_frame(&mut self) -> Option<Frame> {
        loop {
            let start = match self.buf.iter().position(|&b| b == STX_V1 || b == STX_V2) {
                Some(i) => i,
                None => {
                    self.discards.noise_bytes += self.buf.len() as u64;
                    self.buf.clear();
                    return None;
                }
            };
            if start > 0 {
                self.buf.drain(..start);
                self.discards.noise_bytes += start as u64;
            }
            match parse_frame(&self.buf) {
                Scan::Incomplete => return None,
                Scan::Skip(reason) => {
                    self.count(reason);
                    self.buf.drain(..1);
                }
                Scan::Frame(frame, len) => {
                    self.buf.drain(..len);
                    match frame {
                        Ok(f) => return Some(f),
                        Err(reason) => self.count(reason),
                    }
                }
            }
        }
    }

    fn count(&mut self, reason: Reject) {
        match reason {
            Reject::Crc => self.discards.bad_crc += 1,
            Reject::Undecodable => self.discards.undecodable += 1,
            Reject::Unsupported => self.discards.unsupported += 1,
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Reject {
    Crc,
    Undecodable,
    Unsupported,
}

#[allow(clippy::large_enum_variant)]
enum Scan {
    Incomplete,
    /// Not a frame at this marker: skip one byte and resynchronise.
    Skip(Reject),
    /// A well-delimited frame of this many bytes (valid CRC), decoded or refused.
    Frame(Result<Frame, Reject>, usize),
}

fn parse_frame(buf: &[u8]) -> Scan {
    let v2 = buf[0] == STX_V2;
    let header = if v2 { V2_HEADER } else { V1_HEADER };
    if buf.len() < header {
        return Scan::Incomplete;
    }
    let len = buf[1] as usize;
    let (iflags, seq, sys, comp, msgid) = if v2 {
        (buf[2], buf[4], buf[5], buf[6], u32::from_le_bytes([buf[7], buf[8], buf[9], 0]))
    } else {
        (0, buf[2], buf[3], buf[4], buf[5] as u32)
    };
    if iflags & !IFLAG_SIGNED != 0 {
        return Scan::Skip(Reject::Unsupported);
    }
    let signed = iflags & IFLAG_SIGNED != 0;
    let total = header + len + 2 + if signed { SIGNATURE_LEN } else { 0 };
    if buf.len() < total {
        return Scan::Incomplete;
    }
    let Some(extra) = extra_crc(msgid) else {
        return Scan::Skip(Reject::Crc);
    };
    let crc = mav_signing::crc::frame_crc(&buf[1..header + len], extra);
    let got = u16::from_le_bytes([buf[header + len], buf[header + len + 1]]);
    if crc != got {
        return Scan::Skip(Reject::Crc);
    }
    let version = if v2 { MavlinkVersion::V2 } else { MavlinkVersion::V1 };
    let body = &buf[header..header + len];
    let payload = match msgid {
        COMMAND_LONG_ID => Payload::Command(decode_command_long(body)),
        COMMAND_INT_ID => Payload::Command(decode_command_int(body)),
        COMMAND_ACK_ID => {
            let p: [u8; 10] = padded(body);
            Payload::Ack(Ack { command: u16::from_le_bytes([p[0], p[1]]), result: p[2], target_system: p[8], target_component: p[9] })
        }
        _ => match MavMessage::parse(version, msgid, body) {
            Ok(m) => Payload::Message(m),
            Err(_) => return Scan::Frame(Err(Reject::Undecodable), total),
        },
    };
    Scan::Frame(
        Ok(Frame {
            version,
            sequence: seq,
            system_id: sys,
            component_id: comp,
            message_id: msgid,
            payload,
            signed: signed.then(|| buf[..total].into()),
        }),
        total,
    )
}

fn extra_crc(msgid: u32) -> Option<u8> {
    match msgid {
        COMMAND_LONG_ID => Some(COMMAND_LONG_CRC),
        COMMAND_INT_ID => Some(COMMAND_INT_CRC),
        COMMAND_ACK_ID => Some(COMMAND_ACK_CRC),
        // The dialect knows the id iff it can build a default message for it.
        id => MavMessage::default_message_from_id(id).map(|_| MavMessage::extra_crc(id)),
    }
}

/// MAVLink 2 truncates trailing zero bytes of a payload; restore them.
fn padded<const N: usize>(body: &[u8]) -> [u8; N] {
    let mut p = [0u8; N];
    let n = body.len().min(N);
    p[..n].copy_from_slice(&body[..n]);
    p
}

fn f32_at(p: &[u8], at: usize) -> f32 {
    f32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}

fn i32_at(p: &[u8], at: usize) -> i32 {
    i32::from_le_bytes([p[at], p[at + 1], p[at + 2], p[at + 3]])
}

fn decode_command_long(body: &[u8]) -> Command {
    // Wire order: param1..param7 (f32), command (u16), target_system, target_component,
    // confirmation.
    let p: [u8; 33] = padded(body);
    let mut params = [0f32; 7];
    for (k, v) in params.iter_mut().enumerate() {
        *v = f32_at(&p, 4 * k);
    }
    Command {
        command: u16::from_le_bytes([p[28], p[29]]),
        target_system: p[30],
        target_component: p[31],
        params,
        int_xy: None,
    }
}

fn decode_command_int(body: &[u8]) -> Command {
    // Wire order: param1..param4 (f32), x (i32), y (i32), z (f32), command (u16),
    // target_system, target_component, frame, current, autocontinue.
    let p: [u8; 35] = padded(body);
    let (x, y) = (i32_at(&p, 16), i32_at(&p, 20));
    Command {
        command: u16::from_le_bytes([p[28], p[29]]),
        target_system: p[30],
        target_component: p[31],
        params: [f32_at(&p, 0), f32_at(&p, 4), f32_at(&p, 8), f32_at(&p, 12), x as f32, y as f32, f32_at(&p, 24)],
        int_xy: Some((x, y, p[32])),
    }
}

/// Signs the unsigned MAVLink 2 frame `frame` (as [`encode`] writes it) with `signer`.
/// Returns false, leaving the frame as it is, for a frame that is not one.
pub fn sign(frame: &mut Vec<u8>, signer: &mut mav_signing::Signer) -> bool {
    if frame.len() < V2_HEADER + 2 || frame[0] != STX_V2 {
        return false;
    }
    let msgid = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
    match extra_crc(msgid) {
        Some(extra) => signer.sign(frame, extra),
        None => false,
    }
}

/// Who sends a frame: system, component, and the sender's running sequence number.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Sender {
    pub system_id: u8,
    pub component_id: u8,
}

/// Appends one MAVLink 2 frame carrying `msg` to `out`.
pub fn encode(out: &mut Vec<u8>, sender: Sender, sequence: u8, msg: &MavMessage) {
    let mut payload = [0u8; 255];
    let n = msg.ser(MavlinkVersion::V2, &mut payload);
    let id = msg.message_id();
    write_v2(out, sender, sequence, id, MavMessage::extra_crc(id), &payload[..n]);
}

/// A COMMAND_ACK for any command id, including those the dialect does not know.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Ack {
    pub command: u16,
    pub result: u8,
    pub target_system: u8,
    pub target_component: u8,
}

pub fn encode_ack(out: &mut Vec<u8>, sender: Sender, sequence: u8, ack: &Ack) {
    // command (u16), result (u8), then the extensions progress (u8), result_param2 (i32),
    // target_system, target_component.
    let c = ack.command.to_le_bytes();
    let p = [c[0], c[1], ack.result, 0, 0, 0, 0, 0, ack.target_system, ack.target_component];
    write_v2(out, sender, sequence, COMMAND_ACK_ID, COMMAND_ACK_CRC, &p);
}

fn write_v2(out: &mut Vec<u8>, sender: Sender, sequence: u8, id: u32, extra: u8, payload: &[u8]) {
    // MAVLink 2 payload truncation: drop trailing zeros, but keep at least one byte.
    let mut n = payload.len();
    while n > 1 && payload[n - 1] == 0 {
        n -= 1;
    }
    let start = out.len();
    let idb = id.to_le_bytes();
    out.extend_from_slice(&[STX_V2, n as u8, 0, 0, sequence, sender.system_id, sender.component_id, idb[0], idb[1], idb[2]]);
    out.extend_from_slice(&payload[..n]);
    let crc = mav_signing::crc::frame_crc(&out[start + 1..], extra);
    out.extend_from_slice(&crc.to_le_bytes());
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::*;

    fn heartbeat() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA {
            custom_mode: 4,
            mavtype: MavType::MAV_TYPE_QUADROTOR,
            autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            system_status: MavState::MAV_STATE_STANDBY,
            mavlink_version: 3,
        })
    }

    #[test]
    fn an_encoded_frame_reads_back_one_byte_at_a_time() {
        let mut bytes = Vec::new();
        encode(&mut bytes, Sender { system_id: 7, component_id: 1 }, 42, &heartbeat());
        let mut r = FrameReader::new();
        let mut frames = Vec::new();
        for b in &bytes {
            r.push(std::slice::from_ref(b));
            frames.extend(r.next_frame());
        }
        assert_eq!(frames.len(), 1);
        assert_eq!((frames[0].system_id, frames[0].sequence), (7, 42));
        assert!(matches!(frames[0].payload, Payload::Message(MavMessage::HEARTBEAT(_))));
    }

    #[test]
    fn a_mavlink1_command_is_read_like_a_mavlink2_one() {
        // COMMAND_LONG as pymavlink writes it with MAVLink 1: STX 0xFE, len 33, seq, sys, comp, id 76.
        let mut p = vec![0u8; 33];
        p[0..4].copy_from_slice(&1.0f32.to_le_bytes());
        p[28..30].copy_from_slice(&400u16.to_le_bytes());
        p[30] = 1;
        p[31] = 1;
        let mut bytes = vec![0xFE, 33, 9, 255, 190, 76];
        bytes.extend_from_slice(&p);
        let crc = mavlink::calculate_crc(&bytes[1..], 152);
        bytes.extend_from_slice(&crc.to_le_bytes());
        let mut r = FrameReader::new();
        r.push(&bytes);
        let f = r.next_frame().unwrap();
        assert_eq!(f.version, MavlinkVersion::V1);
        assert_eq!((f.system_id, f.sequence), (255, 9));
        assert!(matches!(f.payload, Payload::Command(c) if c.command == 400 && c.params[0] == 1.0 && c.target_system == 1));
    }

    #[test]
    fn a_frame_with_a_flipped_bit_is_skipped_and_the_next_one_is_found() {
        let mut bytes = Vec::new();
        let s = Sender { system_id: 1, component_id: 1 };
        encode(&mut bytes, s, 0, &heartbeat());
        bytes[12] ^= 0x10;
        encode(&mut bytes, s, 1, &heartbeat());
        let mut r = FrameReader::new();
        r.push(&bytes);
        let f = r.next_frame().expect("second frame");
        assert_eq!(f.sequence, 1);
        assert!(r.next_frame().is_none());
        assert_eq!(r.discards.bad_crc, 1);
    }

    #[test]
    fn an_ack_for_a_command_the_dialect_does_not_know_parses_with_pymavlinks_layout() {
        let mut bytes = Vec::new();
        let ack = Ack { command: 31999, result: 3, target_system: 255, target_component: 190 };
        encode_ack(&mut bytes, Sender { system_id: 1, component_id: 1 }, 0, &ack);
        // Header, payload [cmd lo, cmd hi, result, progress, param2 x4, sys, comp], CRC.
        assert_eq!(bytes[1], 10);
        assert_eq!(&bytes[10..13], &[0xFF, 0x7C, 3]);
        let mut r = FrameReader::new();
        r.push(&bytes);
        // The generated decoder would refuse the unknown MavCmd; ours keeps the number.
        let f = r.next_frame().unwrap();
        assert!(matches!(f.payload, Payload::Ack(a) if a == ack));
    }

    proptest::proptest! {
        #[test]
        fn any_bytes_in_any_pieces_never_panic_and_valid_frames_survive_the_noise(
            noise in proptest::collection::vec(proptest::num::u8::ANY, 0..600),
            cut in 1usize..64,
            sysid in 1u8..=254,
        ) {
            let mut bytes = noise.clone();
            encode(&mut bytes, Sender { system_id: sysid, component_id: 1 }, 3, &heartbeat());
            let real = |f: &Frame| f.system_id == sysid && f.sequence == 3 && f.message_id == 0;
            // As one datagram.
            let mut r = FrameReader::new();
            let mut got = Vec::new();
            r.push(&bytes);
            r.finish_datagram(|f| got.push(f));
            proptest::prop_assert!(got.iter().any(real));
            // As a stream in pieces, followed by more traffic (here: zeros), so that a fake
            // header in the noise that swallowed the frame's start is eventually refuted.
            bytes.extend_from_slice(&[0u8; MAX_FRAME]);
            let mut r = FrameReader::new();
            let mut got = Vec::new();
            for piece in bytes.chunks(cut) {
                r.push(piece);
                while let Some(f) = r.next_frame() {
                    got.push(f);
                }
            }
            // Noise may by chance contain a valid frame, but the real one is always found.
            proptest::prop_assert!(got.iter().any(real));
        }
    }
}

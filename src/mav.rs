//! MAVLink on the wire: frames in and out, and the messages a GCS sends.
//!
//! Decoding accepts MAVLink 1 and 2 and keeps each frame's raw bytes (for the `.tlog`);
//! frames with a bad CRC or an unknown id are skipped by the crate's reader and never reach
//! the controller. Encoding always writes MAVLink 2, signed when a key is configured. With
//! signing on, incoming unsigned or badly signed frames are dropped and counted
//! ([`Decoder::rejected_unsigned`]). The message builders follow ArduPilot's conventions
//! (ArduCopter mode numbers, `MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`, position-only type mask).

// ArduPilot still speaks the MAVLink definitions that the standard has since deprecated
// (MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, REQUEST_DATA_STREAM): we use them on purpose.
#![allow(deprecated)]

use mavlink::dialects::ardupilotmega::*;
use mav_signing::{Rejection, Signer};
use mavlink::{MavHeader, MavlinkVersion, Message};

/// ArduCopter flight modes (HEARTBEAT.custom_mode).
pub mod copter_mode {
    pub const STABILIZE: u32 = 0;
    pub const AUTO: u32 = 3;
    pub const GUIDED: u32 = 4;
    pub const LOITER: u32 = 5;
    pub const RTL: u32 = 6;
    pub const LAND: u32 = 9;
    pub const SMART_RTL: u32 = 21;

    pub fn name(mode: u32) -> &'static str {
        match mode {
            0 => "STABILIZE",
            1 => "ACRO",
            2 => "ALT_HOLD",
            3 => "AUTO",
            4 => "GUIDED",
            5 => "LOITER",
            6 => "RTL",
            7 => "CIRCLE",
            9 => "LAND",
            16 => "POSHOLD",
            17 => "BRAKE",
            21 => "SMART_RTL",
            _ => "UNKNOWN",
        }
    }
}

/// A decoded frame with the bytes it came in.
#[derive(Debug, Clone)]
pub struct Inbound {
    pub header: MavHeader,
    pub message: MavMessage,
    pub raw: Vec<u8>,
}

/// A MAVLink 2 signing key (32 bytes), read from a key file.
pub use mav_signing::Key as SigningKey;

/// Reads a key file holding the 32-byte key itself: raw, or as 64 hexadecimal digits.
/// (A MAVProxy passphrase is not a key: give the SHA-256 of it, as MAVProxy does.)
pub fn load_signing_key(path: &std::path::Path) -> Result<SigningKey, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read signing key {}: {e}", path.display()))?;
    SigningKey::from_file_bytes(&bytes).map_err(|e| format!("signing key {}: {e}", path.display()))
}

/// [`load_signing_key`] of an optional key file (a `--signing-key`-style flag not given: none).
pub fn load_optional_signing_key(path: Option<&std::path::Path>) -> Result<Option<SigningKey>, String> {
    path.map(load_signing_key).transpose()
}

/// Rejected frames by reason, indexed by [`Rejection::index`].
pub type Rejections = [u64; Rejection::ALL.len()];

/// Turns bytes (one datagram, or a chunk of a stream) into frames.
pub struct Decoder {
    buf: Vec<u8>,
    /// With a key: this link's verifier (its own stream table, so timestamps are checked
    /// per link).
    signing: Option<Signer>,
    /// Frames dropped because signing is on and they did not pass, by reason.
    pub rejected: Rejections,
    /// The same frames since the last [`take_refused`](Self::take_refused): the system id
    /// each claimed, and why it was refused (at most [`MAX_REFUSED_KEPT`] kept).
    refused: Vec<(u8, Rejection)>,
}

/// Refusals a decoder keeps for its caller between two `take_refused` calls.
pub const MAX_REFUSED_KEPT: usize = 4096;

impl Decoder {
    pub fn new(key: Option<&SigningKey>) -> Decoder {
        let signing = key.map(|k| Signer::new(k.clone(), 0, mav_signing::timestamp_now()));
        Decoder { buf: Vec::new(), signing, rejected: [0; Rejection::ALL.len()], refused: Vec::new() }
    }

    /// The refusals since the last call (claimed system id, reason).
    pub fn take_refused(&mut self) -> std::vec::Drain<'_, (u8, Rejection)> {
        self.refused.drain(..)
    }

    /// Frames dropped by signing, all reasons together.
    pub fn rejected_total(&self) -> u64 {
        self.rejected.iter().sum()
    }

    /// Decodes every complete frame in `bytes` (plus what a previous call left over when
    /// `stream` is true: a frame split across reads is kept for the next call).
    ///
    /// Framing is done here, in one pass: at each MAVLink 1 or 2 marker the header gives the
    /// frame's exact length; the crate then checks that slice alone (CRC, known message). A
    /// candidate that is not a valid frame costs one byte and the scan goes on, so garbage
    /// (a stray marker included) never hides the valid frames after it. In a stream, a
    /// candidate that runs past the end waits for the next read; in a datagram it is skipped.
    pub fn push(&mut self, bytes: &[u8], stream: bool, out: &mut Vec<Inbound>) {
        let owned;
        let data: &[u8] = if stream {
            self.buf.extend_from_slice(bytes);
            owned = std::mem::take(&mut self.buf);
            &owned
        } else {
            bytes
        };
        let mut i = 0usize;
        let mut keep_from = data.len();
        while i < data.len() {
            let Some(off) = data[i..].iter().position(|&b| b == STX_V1 || b == STX_V2) else { break };
            i += off;
            let complete = frame_len(&data[i..]).filter(|len| i + len <= data.len());
            let Some(len) = complete else {
                if stream {
                    keep_from = i;
                    break;
                }
                i += 1;
                continue;
            };
            let frame = &data[i..i + len];
            match parse_exact(frame) {
                Some(raw) => {
                    if let Some(inb) = self.accept(raw, frame) {
                        out.push(inb);
                    }
                    i += len;
                }
                None => i += 1,
            }
        }
        if stream {
            // Keep the unconsumed tail (a partial frame) for the next read, bounded.
            let mut tail = data[keep_from.min(data.len())..].to_vec();
            if tail.len() > MAX_PENDING {
                tail.drain(..tail.len() - MAX_FRAME);
            }
            self.buf = tail;
        }
    }

    fn accept(&mut self, raw: Checked<'_>, bytes: &[u8]) -> Option<Inbound> {
        if let Some(signer) = &mut self.signing {
            signer.observe_clock(mav_signing::timestamp_now());
            if let Err(why) = signer.verify(bytes) {
                self.rejected[why.index()] += 1;
                if self.refused.len() < MAX_REFUSED_KEPT {
                    self.refused.push((u8::try_from(raw.header.system_id).unwrap_or(0), why));
                }
                return None;
            }
        }
        let message = MavMessage::parse(raw.version, raw.message_id, raw.payload).ok()?;
        Some(Inbound { header: raw.header, message, raw: bytes.to_vec() })
    }
}

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
/// The longest MAVLink frame: 10 header + 255 payload + 2 CRC + 13 signature bytes.
pub const MAX_FRAME: usize = 280;
/// The most bytes a stream decoder keeps between reads (beyond that, only the last
/// [`MAX_FRAME`] bytes are kept).
pub const MAX_PENDING: usize = 4096;

/// The length of the frame whose marker is `data[0]`, once its header is there.
pub fn frame_len(data: &[u8]) -> Option<usize> {
    match *data.first()? {
        STX_V1 => Some(6 + *data.get(1)? as usize + 2),
        STX_V2 => {
            let len = *data.get(1)? as usize;
            let signed = *data.get(2)? & 0x01 != 0;
            Some(10 + len + 2 + if signed { 13 } else { 0 })
        }
        _ => None,
    }
}

/// A frame whose CRC checked: its header, message id and payload, borrowed from the bytes.
struct Checked<'a> {
    version: MavlinkVersion,
    header: MavHeader,
    message_id: u32,
    payload: &'a [u8],
}

/// MAVLink 2's incompatibility flag for a signed frame, the only one accepted (a frame with
/// another, such as the 32-bit system id extension, is not one of ours).
const IFLAG_SIGNED: u8 = 0x01;

/// `frame` as one valid frame of the dialect, or `None`: exactly the frames that the mavlink
/// crate's reader accepts as filling the slice (its marker, length and incompatibility flags,
/// and the CRC with the message's CRC_EXTRA, 0 for an id the dialect does not know), checked
/// in place without the reader's buffer and copies (a test compares the two on every kind of
/// frame and on noise).
fn parse_exact(frame: &[u8]) -> Option<Checked<'_>> {
    // Bytes between the marker and the payload.
    let (version, header_len, signature_len) = match *frame.first()? {
        STX_V1 => (MavlinkVersion::V1, 5, 0),
        STX_V2 => match *frame.get(2)? {
            0 => (MavlinkVersion::V2, 9, 0),
            IFLAG_SIGNED => (MavlinkVersion::V2, 9, 13),
            _ => return None,
        },
        _ => return None,
    };
    let crc_at = 1 + header_len + *frame.get(1)? as usize;
    if frame.len() != crc_at + 2 + signature_len {
        return None;
    }
    let (sequence, system_id, component_id, message_id) = match version {
        MavlinkVersion::V1 => (frame[2], u32::from(frame[3]), frame[4], u32::from(frame[5])),
        MavlinkVersion::V2 => (frame[4], u32::from(frame[5]), frame[6], u32::from_le_bytes([frame[7], frame[8], frame[9], 0])),
    };
    let expected = u16::from_le_bytes([frame[crc_at], frame[crc_at + 1]]);
    (mav_signing::crc::frame_crc(&frame[1..crc_at], MavMessage::extra_crc(message_id)) == expected).then(|| Checked {
        version,
        header: MavHeader { system_id, component_id, sequence },
        message_id,
        payload: &frame[1 + header_len..crc_at],
    })
}

/// Encodes GCS frames: MAVLink 2, one sequence counter, optional signing.
pub struct Encoder {
    pub sysid: u8,
    pub compid: u8,
    seq: u8,
    signing: Option<Signer>,
}

impl Encoder {
    /// With a key, every frame is signed (link id 0; timestamps from the system clock, never
    /// going back).
    pub fn new(sysid: u8, compid: u8, key: Option<&SigningKey>) -> Encoder {
        let signing = key.map(|k| Signer::new(k.clone(), 0, mav_signing::timestamp_now()));
        Encoder { sysid, compid, seq: 0, signing }
    }

    pub fn encode(&mut self, msg: &MavMessage) -> Vec<u8> {
        let header = MavHeader { system_id: self.sysid as u32, component_id: self.compid, sequence: self.seq };
        self.seq = self.seq.wrapping_add(1);
        let mut out = Vec::with_capacity(64);
        let _ = mavlink::write_v2_msg(&mut out, header, msg);
        if let Some(signer) = &mut self.signing {
            signer.observe_clock(mav_signing::timestamp_now());
            signer.sign(&mut out, MavMessage::extra_crc(msg.message_id()));
        }
        out
    }
}

// ---- Messages a GCS sends ----

pub fn gcs_heartbeat() -> MavMessage {
    MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    })
}

pub fn command_long(target: u8, command: MavCmd, confirmation: u8, params: [f32; 7]) -> MavMessage {
    MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
        param1: params[0],
        param2: params[1],
        param3: params[2],
        param4: params[3],
        param5: params[4],
        param6: params[5],
        param7: params[6],
        command,
        target_system: target,
        target_component: 1,
        confirmation,
    })
}

/// `SET_POSITION_TARGET_GLOBAL_INT`: go to `(lat, lon)` at `rel_alt` metres above home,
/// position only (velocities, accelerations and yaw ignored).
pub fn position_target(target: u8, time_boot_ms: u32, lat: f64, lon: f64, rel_alt: f32) -> MavMessage {
    MavMessage::SET_POSITION_TARGET_GLOBAL_INT(SET_POSITION_TARGET_GLOBAL_INT_DATA {
        time_boot_ms,
        lat_int: (lat * 1e7).round() as i32,
        lon_int: (lon * 1e7).round() as i32,
        alt: rel_alt,
        type_mask: POSITION_ONLY,
        target_system: target,
        target_component: 1,
        coordinate_frame: MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        ..Default::default()
    })
}

/// Position-only type mask (0x0DF8): ignore velocity, acceleration, yaw and yaw rate.
pub const POSITION_ONLY: PositionTargetTypemask = PositionTargetTypemask::from_bits_truncate(
    PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VX_IGNORE.bits()
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VY_IGNORE.bits()
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_VZ_IGNORE.bits()
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AX_IGNORE.bits()
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AY_IGNORE.bits()
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_AZ_IGNORE.bits()
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_IGNORE.bits()
        | PositionTargetTypemask::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE.bits(),
);

/// `PARAM_REQUEST_READ` of one parameter by name (index -1).
pub fn param_request_read(target: u8, name: &str) -> MavMessage {
    let mut id = [0u8; 16];
    for (d, c) in id.iter_mut().zip(name.bytes()) {
        *d = c;
    }
    MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
        param_index: -1,
        target_system: target,
        target_component: 1,
        param_id: id.into(),
    })
}

/// The legacy stream request, for autopilots that refuse SET_MESSAGE_INTERVAL.
pub fn request_data_stream(target: u8, stream: MavDataStream, rate_hz: u16) -> MavMessage {
    MavMessage::REQUEST_DATA_STREAM(REQUEST_DATA_STREAM_DATA {
        req_message_rate: rate_hz,
        target_system: target,
        target_component: 1,
        req_stream_id: stream,
        start_stop: 1,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_split_stream_frames_are_reassembled() {
        let mut enc = Encoder::new(255, 190, None);
        let a = enc.encode(&gcs_heartbeat());
        let b = enc.encode(&command_long(3, MavCmd::MAV_CMD_COMPONENT_ARM_DISARM, 0, [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]));
        let mut all = a.clone();
        all.extend_from_slice(&b);
        let mut dec = Decoder::new(None);
        let mut out = Vec::new();
        let cut = a.len() + 5;
        dec.push(&all[..cut], true, &mut out);
        assert_eq!(out.len(), 1);
        dec.push(&all[cut..], true, &mut out);
        assert_eq!(out.len(), 2);
        assert_eq!(out[1].raw, b);
        assert!(matches!(out[1].message, MavMessage::COMMAND_LONG(ref c) if c.target_system == 3));
        assert_eq!(out[0].header.system_id, 255);
    }

    #[test]
    fn noise_and_corrupted_frames_are_skipped() {
        let mut enc = Encoder::new(1, 1, None);
        let good = enc.encode(&gcs_heartbeat());
        let mut bad = good.clone();
        let n = bad.len();
        bad[n - 1] ^= 0xFF;
        let mut data = vec![0x00, 0xFD, 0x13, 0x37];
        data.extend_from_slice(&bad);
        data.extend_from_slice(&good);
        let mut out = Vec::new();
        Decoder::new(None).push(&data, false, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].raw, good);
    }

    proptest::proptest! {
        #[test]
        fn random_and_mutated_bytes_never_panic_the_decoder(
            noise in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..600),
            flips in proptest::collection::vec((0usize..600, proptest::prelude::any::<u8>()), 0..8),
            cut in 0usize..600,
        ) {
            let mut enc = Encoder::new(1, 1, None);
            let mut data = noise.clone();
            data.extend(enc.encode(&gcs_heartbeat()));
            data.extend(enc.encode(&position_target(2, 0, -35.0, 149.0, 20.0)));
            for (i, b) in flips {
                if let Some(x) = data.get_mut(i) {
                    *x ^= b;
                }
            }
            let mut out = Vec::new();
            Decoder::new(None).push(&data, false, &mut out);
            let mut stream = Decoder::new(Some(&SigningKey([1; 32])));
            let cut = cut.min(data.len());
            stream.push(&data[..cut], true, &mut out);
            stream.push(&data[cut..], true, &mut out);
        }
    }

    /// What the mavlink crate's reader makes of `frame` as a whole (the check that
    /// [`parse_exact`] stands in for): header, message id and payload.
    fn by_the_crates_reader(frame: &[u8]) -> Option<(MavlinkVersion, MavHeader, u32, Vec<u8>)> {
        use mavlink::MAVLinkMessageRaw;
        let mut reader = mavlink::MavlinkReader::with_capacity(MAX_FRAME + 8, frame);
        let raw = reader.read_any_raw_message::<MavMessage>().ok()?;
        let bytes = match &raw {
            MAVLinkMessageRaw::V1(m) => m.raw_bytes(),
            MAVLinkMessageRaw::V2(m) => m.raw_bytes(),
        };
        let header = MavHeader { system_id: raw.system_id(), component_id: raw.component_id(), sequence: raw.sequence() };
        (bytes == frame).then(|| (raw.version(), header, raw.message_id(), raw.payload().to_vec()))
    }

    fn checked(frame: &[u8]) -> Option<(MavlinkVersion, MavHeader, u32, Vec<u8>)> {
        parse_exact(frame).map(|c| (c.version, c.header, c.message_id, c.payload.to_vec()))
    }

    proptest::proptest! {
        /// The checksum both sides use is the mavlink crate's, on any bytes.
        #[test]
        fn the_frame_checksum_is_the_mavlink_crates(
            data in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..300),
            extra in proptest::prelude::any::<u8>(),
        ) {
            proptest::prop_assert_eq!(mav_signing::crc::frame_crc(&data, extra), mavlink::calculate_crc(&data, extra));
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(2048))]
        /// Frames of both versions, signed or not (or with other incompatibility flags), known ids and unknown, with bytes flipped
        /// and lengths cut or extended: `parse_exact` accepts exactly what the crate's reader
        /// accepts as the whole slice, with the same fields.
        #[test]
        fn frames_are_checked_as_the_mavlink_crates_reader_checks_them(
            v1 in proptest::prelude::any::<bool>(),
            incompat in proptest::prop_oneof![proptest::prelude::Just(0u8), proptest::prelude::Just(IFLAG_SIGNED), proptest::prelude::any::<u8>()],
            message_id in proptest::prop_oneof![proptest::prelude::Just(0u32), proptest::prelude::Just(33), proptest::prelude::Just(76), 0u32..300, proptest::prelude::any::<u32>()],
            payload in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..60),
            flips in proptest::collection::vec((0usize..90, proptest::prelude::any::<u8>()), 0..3),
            resize in -3i32..4,
        ) {
            let extra = MavMessage::extra_crc(message_id);
            let mut f = if v1 {
                vec![STX_V1, payload.len() as u8, 7, 2, 1, message_id as u8]
            } else {
                let id = message_id.to_le_bytes();
                vec![STX_V2, payload.len() as u8, incompat, 0, 7, 2, 1, id[0], id[1], id[2]]
            };
            f.extend_from_slice(&payload);
            let crc = mavlink::calculate_crc(&f[1..], extra);
            f.extend_from_slice(&crc.to_le_bytes());
            if incompat & IFLAG_SIGNED != 0 && !v1 {
                f.extend_from_slice(&[9u8; 13]);
            }
            for (i, b) in flips {
                if let Some(x) = f.get_mut(i) {
                    *x ^= b;
                }
            }
            let n = (f.len() as i32 + resize).max(0) as usize;
            f.resize(n, 0);
            proptest::prop_assert_eq!(checked(&f), by_the_crates_reader(&f));
        }
    }

    #[test]
    fn with_signing_frames_are_dropped_and_counted_by_reason() {
        let key = SigningKey([7u8; 32]);
        let mut signed = Encoder::new(1, 1, Some(&key));
        let mut other_key = Encoder::new(1, 1, Some(&SigningKey([8u8; 32])));
        let mut plain = Encoder::new(1, 1, None);
        let first = signed.encode(&gcs_heartbeat());
        let mut data = plain.encode(&gcs_heartbeat());
        data.extend(other_key.encode(&gcs_heartbeat()));
        data.extend(&first);
        data.extend(&first); // replayed
        let mut dec = Decoder::new(Some(&key));
        let mut out = Vec::new();
        dec.push(&data, false, &mut out);
        assert_eq!(out.len(), 1);
        assert_eq!(out[0].raw, first);
        assert_eq!(dec.rejected[Rejection::Unsigned.index()], 1);
        assert_eq!(dec.rejected[Rejection::BadSignature.index()], 1);
        assert_eq!(dec.rejected[Rejection::Replayed.index()], 1);
        assert_eq!(dec.rejected_total(), 3);
    }

    #[test]
    fn refusals_kept_for_the_link_are_bounded_while_the_counts_go_on() {
        let key = SigningKey([7u8; 32]);
        let mut dec = Decoder::new(Some(&key));
        let frame = Encoder::new(9, 1, None).encode(&gcs_heartbeat());
        let mut data = Vec::new();
        for _ in 0..MAX_REFUSED_KEPT + 50 {
            data.extend_from_slice(&frame);
        }
        let mut out = Vec::new();
        dec.push(&data, false, &mut out);
        assert!(out.is_empty());
        assert_eq!(dec.rejected_total(), (MAX_REFUSED_KEPT + 50) as u64);
        assert_eq!(dec.take_refused().len(), MAX_REFUSED_KEPT);
        assert_eq!(dec.take_refused().len(), 0);
    }

    #[test]
    fn signed_frames_are_what_the_mavlink_crate_verifies() {
        // The crate's own verifier is the reference for the signature's bytes.
        let key = SigningKey([3u8; 32]);
        let frame = Encoder::new(255, 190, Some(&key)).encode(&gcs_heartbeat());
        let mut reader = mavlink::MavlinkReader::with_capacity(MAX_FRAME + 8, &frame[..]);
        let Ok(mavlink::MAVLinkMessageRaw::V2(raw)) = reader.read_any_raw_message::<MavMessage>() else { panic!("not a v2 frame") };
        let reference = mavlink::SigningData::from_config(mavlink::SigningConfig::new(key.0, 0, false, false));
        assert!(reference.verify_signature(&raw));
    }
}

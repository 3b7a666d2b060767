//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>) on raw
//! frames, shared by the controller (`swarmctl`) and the bundled SITL (`swarm-sitl`).
//!
//! A [`Signer`] holds one secret key, the link id it signs with, its signing timestamp and
//! the last timestamp accepted from each stream (a stream is a (link id, system, component)
//! triple). [`Signer::sign`] turns an unsigned MAVLink 2 frame into a signed one;
//! [`Signer::verify`] checks a received frame and, when it refuses one, says why
//! ([`Rejection`]), so a report can count unsigned frames, wrong keys and replays apart.
//!
//! The rules are those of the C library that ArduPilot and pymavlink follow
//! (`mavlink_signature_check`): a frame is accepted when its signature matches and its
//! timestamp is newer than the last one accepted on its stream; a stream not seen before is
//! accepted only if its timestamp is no more than a minute older than the signer's own. The
//! signer's timestamp (10 µs units since 2015-01-01 00:00 UTC) never goes back: it is the
//! largest of the clock it is given ([`Signer::observe_clock`]), the newest accepted
//! timestamp, and one more than the last frame it signed.
//!
//! This crate does no I/O and reads no clock: callers pass the time in (the controller and
//! the SITL read the wall clock at their socket edge; tests pass whatever they need).
//!
//! It also has the frame checksum that both check and write ([`crc`]).

pub mod crc;

use sha2::{Digest, Sha256};
use std::collections::HashMap;

/// MAVLink 2 start-of-frame marker.
const STX_V2: u8 = 0xFD;
/// MAVLink 2 header length, marker included.
const HEADER: usize = 10;
/// The incompatibility flag that says a frame carries a signature.
pub const IFLAG_SIGNED: u8 = 0x01;
/// Link id, 48-bit timestamp and 48-bit signature.
pub const SIGNATURE_LEN: usize = 13;
/// A new stream may start at most this far (10 µs units: one minute) behind the signer's
/// timestamp, as in the C library.
pub const NEW_STREAM_WINDOW: u64 = 6_000_000;
/// Streams remembered per signer. Only correctly signed frames create a stream, so only a
/// key holder can fill the table; once full, frames of further streams are refused
/// ([`Rejection::TooManyStreams`]) rather than letting an old stream be forgotten (which
/// would re-open it to replays), as the C library does with its 16.
pub const MAX_STREAMS: usize = 4096;
/// Seconds from the Unix epoch to 2015-01-01 00:00:00 UTC, MAVLink signing's epoch.
const EPOCH_2015_S: u64 = 1_420_070_400;

/// A 32-byte secret key.
#[derive(Clone, PartialEq, Eq)]
pub struct Key(pub [u8; 32]);

impl std::fmt::Debug for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Key(..)") // never print a secret
    }
}

impl Key {
    /// Reads a key as swarmctl's `--signing-key` files hold it: 32 raw bytes, or 64
    /// hexadecimal digits (surrounding whitespace allowed).
    pub fn from_file_bytes(bytes: &[u8]) -> Result<Key, String> {
        if let Ok(k) = <[u8; 32]>::try_from(bytes) {
            return Ok(Key(k));
        }
        let text = std::str::from_utf8(bytes).map(str::trim).unwrap_or("");
        if text.len() == 64 && text.bytes().all(|b| b.is_ascii_hexdigit()) {
            let mut k = [0u8; 32];
            for (i, byte) in k.iter_mut().enumerate() {
                *byte = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|e| e.to_string())?;
            }
            return Ok(Key(k));
        }
        Err(format!("expected 32 raw bytes or 64 hexadecimal digits, found {} bytes", bytes.len()))
    }

    /// The key MAVProxy's `signing setup PASSPHRASE` and pymavlink derive: SHA-256 of the
    /// passphrase.
    pub fn from_passphrase(passphrase: &str) -> Key {
        Key(Sha256::digest(passphrase.as_bytes()).into())
    }

    /// An all-zero key, which ArduPilot reads as "signing off".
    pub fn is_zero(&self) -> bool {
        self.0.iter().all(|&b| b == 0)
    }
}

/// Why a received frame was refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rejection {
    /// No signature: a MAVLink 1 frame, or a MAVLink 2 frame without the signed flag.
    Unsigned,
    /// A signature that does not match: another key, or a damaged frame.
    BadSignature,
    /// Correctly signed, but not newer than the last frame accepted on its stream: a replay
    /// (or a sender whose clock went back).
    Replayed,
    /// Correctly signed, a stream not seen before, but more than a minute older than this
    /// signer's timestamp: an old recording played back.
    TooOld,
    /// Correctly signed, a new stream, but [`MAX_STREAMS`] streams are already known.
    TooManyStreams,
}

impl Rejection {
    pub const ALL: [Rejection; 5] =
        [Rejection::Unsigned, Rejection::BadSignature, Rejection::Replayed, Rejection::TooOld, Rejection::TooManyStreams];

    /// The name reports use (snake case).
    pub fn name(self) -> &'static str {
        match self {
            Rejection::Unsigned => "unsigned",
            Rejection::BadSignature => "bad_signature",
            Rejection::Replayed => "replayed",
            Rejection::TooOld => "too_old",
            Rejection::TooManyStreams => "too_many_streams",
        }
    }

    /// Index into [`Rejection::ALL`] (for counter arrays).
    pub fn index(self) -> usize {
        self as usize
    }
}

/// The signing timestamp for a wall-clock time in microseconds since the Unix epoch.
pub fn timestamp_from_unix_us(unix_us: u64) -> u64 {
    unix_us.saturating_sub(EPOCH_2015_S * 1_000_000) / 10
}

/// The signing timestamp for the system clock now (0 if the clock is before 2015).
pub fn timestamp_now() -> u64 {
    let us = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0);
    timestamp_from_unix_us(us)
}

/// A signed frame's parts, read from its bytes.
struct Signed<'a> {
    /// Everything the signature covers: marker to CRC, then link id and timestamp.
    covered: &'a [u8],
    link_id: u8,
    timestamp: u64,
    value: &'a [u8],
    system_id: u8,
    component_id: u8,
}

/// `frame` as a signed MAVLink 2 frame, if it is one whose length adds up.
fn signed_parts(frame: &[u8]) -> Option<Signed<'_>> {
    if frame.len() < HEADER + 2 + SIGNATURE_LEN || frame[0] != STX_V2 || frame[2] & IFLAG_SIGNED == 0 {
        return None;
    }
    let len = frame[1] as usize;
    if frame.len() != HEADER + len + 2 + SIGNATURE_LEN {
        return None;
    }
    let sig = HEADER + len + 2;
    let mut ts = [0u8; 8];
    ts[..6].copy_from_slice(&frame[sig + 1..sig + 7]);
    Some(Signed {
        covered: &frame[..sig + 7],
        link_id: frame[sig],
        timestamp: u64::from_le_bytes(ts),
        value: &frame[sig + 7..],
        system_id: frame[5],
        component_id: frame[6],
    })
}

fn signature(key: &Key, covered: &[u8]) -> [u8; 6] {
    let mut h = Sha256::new();
    h.update(key.0);
    h.update(covered);
    let d = h.finalize();
    let mut out = [0u8; 6];
    out.copy_from_slice(&d[..6]);
    out
}

/// Signs outgoing frames and checks incoming ones with one key (see the module doc).
#[derive(Debug, Clone)]
pub struct Signer {
    key: Key,
    link_id: u8,
    timestamp: u64,
    streams: HashMap<(u8, u8, u8), u64>,
}

impl Signer {
    /// A signer for `key` that signs as `link_id`, starting at `timestamp`.
    pub fn new(key: Key, link_id: u8, timestamp: u64) -> Signer {
        Signer { key, link_id, timestamp, streams: HashMap::new() }
    }

    pub fn key(&self) -> &Key {
        &self.key
    }

    /// The signer's timestamp now (the next frame is signed with it).
    pub fn timestamp(&self) -> u64 {
        self.timestamp
    }

    /// Moves the timestamp up to `timestamp` (a clock reading); never back.
    pub fn observe_clock(&mut self, timestamp: u64) {
        self.timestamp = self.timestamp.max(timestamp);
    }

    /// Streams known (bounded by [`MAX_STREAMS`]).
    pub fn streams(&self) -> usize {
        self.streams.len()
    }

    /// Signs `frame` in place: one unsigned MAVLink 2 frame (marker, header, payload, CRC)
    /// whose message has CRC_EXTRA `crc_extra`. Sets the signed flag, recomputes the CRC
    /// (the flag is part of the checked header) and appends the signature. A frame that is
    /// not an unsigned MAVLink 2 frame of consistent length is left as it is and `false`
    /// returned.
    pub fn sign(&mut self, frame: &mut Vec<u8>, crc_extra: u8) -> bool {
        if frame.len() < HEADER + 2 || frame[0] != STX_V2 || frame[2] & IFLAG_SIGNED != 0 {
            return false;
        }
        let len = frame[1] as usize;
        if frame.len() != HEADER + len + 2 {
            return false;
        }
        frame[2] |= IFLAG_SIGNED;
        let crc = crc_x25(&frame[1..HEADER + len], crc_extra);
        frame[HEADER + len..].copy_from_slice(&crc.to_le_bytes());
        frame.push(self.link_id);
        frame.extend_from_slice(&self.timestamp.to_le_bytes()[..6]);
        let value = signature(&self.key, frame);
        frame.extend_from_slice(&value);
        self.timestamp += 1;
        true
    }

    /// Checks one received frame (its CRC already checked by the caller). On acceptance the
    /// frame's stream remembers its timestamp and the signer's timestamp moves up to it.
    pub fn verify(&mut self, frame: &[u8]) -> Result<(), Rejection> {
        let Some(s) = signed_parts(frame) else { return Err(Rejection::Unsigned) };
        if signature(&self.key, s.covered) != s.value {
            return Err(Rejection::BadSignature);
        }
        let stream = (s.link_id, s.system_id, s.component_id);
        match self.streams.get(&stream) {
            Some(&last) if s.timestamp <= last => return Err(Rejection::Replayed),
            Some(_) => {}
            None if s.timestamp + NEW_STREAM_WINDOW < self.timestamp => return Err(Rejection::TooOld),
            None if self.streams.len() >= MAX_STREAMS => return Err(Rejection::TooManyStreams),
            None => {}
        }
        self.streams.insert(stream, s.timestamp);
        self.timestamp = self.timestamp.max(s.timestamp);
        Ok(())
    }
}

/// MAVLink's CRC-16/MCRF4XX (X.25) over `bytes`, then the message's CRC_EXTRA.
pub fn crc_x25(bytes: &[u8], crc_extra: u8) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in bytes.iter().chain(std::iter::once(&crc_extra)) {
        let mut tmp = b ^ (crc & 0xFF) as u8;
        tmp ^= tmp << 4;
        crc = (crc >> 8) ^ ((tmp as u16) << 8) ^ ((tmp as u16) << 3) ^ ((tmp as u16) >> 4);
    }
    crc
}

#[cfg(test)]
mod tests {
    use super::*;

    /// HEARTBEAT (id 0, CRC_EXTRA 50) from system 1, component 1, sequence 0, MAVLink 2,
    /// payload truncated to 9 bytes: custom_mode 0, type 2 (quadrotor), autopilot 3
    /// (ArduPilot), base_mode 0x51, system_status 3, mavlink_version 3.
    fn heartbeat() -> Vec<u8> {
        let mut f = vec![0xFD, 9, 0, 0, 0, 1, 1, 0, 0, 0, 0, 0, 0, 0, 2, 3, 0x51, 3, 3];
        let crc = crc_x25(&f[1..], 50);
        f.extend_from_slice(&crc.to_le_bytes());
        f
    }

    fn key(b: u8) -> Key {
        Key([b; 32])
    }

    #[test]
    fn a_frame_signed_with_the_key_is_accepted_once() {
        let mut tx = Signer::new(key(7), 3, 1000);
        let mut rx = Signer::new(key(7), 0, 1000);
        let mut f = heartbeat();
        assert!(tx.sign(&mut f, 50));
        assert_eq!(f.len(), heartbeat().len() + SIGNATURE_LEN);
        assert_eq!(f[2] & IFLAG_SIGNED, IFLAG_SIGNED);
        assert_eq!(u16::from_le_bytes([f[19], f[20]]), crc_x25(&f[1..19], 50), "CRC covers the signed flag");
        assert_eq!(rx.verify(&f), Ok(()));
        assert_eq!(rx.verify(&f), Err(Rejection::Replayed), "the same frame twice is a replay");
    }

    #[test]
    fn each_rejection_names_its_reason() {
        let mut tx = Signer::new(key(7), 3, 1000);
        let mut rx = Signer::new(key(7), 0, 1000);
        assert_eq!(rx.verify(&heartbeat()), Err(Rejection::Unsigned));

        let mut wrong = Signer::new(key(8), 3, 1000);
        let mut f = heartbeat();
        wrong.sign(&mut f, 50);
        assert_eq!(rx.verify(&f), Err(Rejection::BadSignature));

        let mut damaged = heartbeat();
        tx.sign(&mut damaged, 50);
        damaged[12] ^= 0x40;
        assert_eq!(rx.verify(&damaged), Err(Rejection::BadSignature));

        let mut first = heartbeat();
        let mut second = heartbeat();
        tx.sign(&mut first, 50);
        tx.sign(&mut second, 50);
        assert_eq!(rx.verify(&second), Ok(()));
        assert_eq!(rx.verify(&first), Err(Rejection::Replayed), "an older timestamp on a known stream");

        let mut old = Signer::new(key(7), 9, 10);
        let mut rec = heartbeat();
        old.sign(&mut rec, 50);
        rx.observe_clock(10 + NEW_STREAM_WINDOW + 1);
        assert_eq!(rx.verify(&rec), Err(Rejection::TooOld), "a new stream a minute behind");
    }

    #[test]
    fn the_stream_table_is_bounded() {
        let mut rx = Signer::new(key(1), 0, 0);
        for n in 0..MAX_STREAMS + 3 {
            let mut tx = Signer::new(key(1), (n % 256) as u8, 5);
            let mut f = heartbeat();
            f[5] = (n / 256) as u8; // a distinct system id per 256 link ids
            let crc = crc_x25(&f[1..19], 50);
            f[19..21].copy_from_slice(&crc.to_le_bytes());
            tx.sign(&mut f, 50);
            let r = rx.verify(&f);
            if n < MAX_STREAMS {
                assert_eq!(r, Ok(()), "stream {n}");
            } else {
                assert_eq!(r, Err(Rejection::TooManyStreams));
            }
        }
        assert_eq!(rx.streams(), MAX_STREAMS);
    }

    #[test]
    fn the_timestamp_never_goes_back() {
        let mut s = Signer::new(key(1), 0, 500);
        s.observe_clock(100);
        assert_eq!(s.timestamp(), 500);
        let mut f = heartbeat();
        s.sign(&mut f, 50);
        assert_eq!(s.timestamp(), 501);
        s.observe_clock(900);
        assert_eq!(s.timestamp(), 900);
    }

    #[test]
    fn frames_that_are_not_unsigned_mavlink2_are_not_signed() {
        let mut s = Signer::new(key(1), 0, 0);
        let mut v1 = vec![0xFE, 0, 0, 1, 1, 0, 0, 0];
        assert!(!s.sign(&mut v1, 50));
        let mut short = heartbeat();
        short.pop();
        assert!(!s.sign(&mut short, 50));
        let mut twice = heartbeat();
        assert!(s.sign(&mut twice, 50));
        let before = twice.clone();
        assert!(!s.sign(&mut twice, 50));
        assert_eq!(twice, before);
        assert_eq!(s.verify(&[]), Err(Rejection::Unsigned));
    }

    #[test]
    fn keys_read_from_files_and_passphrases() {
        assert_eq!(Key::from_file_bytes(&[5u8; 32]), Ok(key(5)));
        let hex = "0a".repeat(32) + "\n";
        assert_eq!(Key::from_file_bytes(hex.as_bytes()), Ok(key(10)));
        assert!(Key::from_file_bytes(b"short").unwrap_err().contains("found 5 bytes"));
        // pymavlink: hashlib.sha256(b"swarm").digest()
        let k = Key::from_passphrase("swarm");
        assert_eq!(k.0[..4], [0x44, 0xeb, 0x92, 0xb4]);
        assert!(!k.is_zero() && Key([0; 32]).is_zero());
        assert_eq!(format!("{:?}", k), "Key(..)");
    }
}

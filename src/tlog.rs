//! The run directory's `.tlog`: every MAVLink frame in or out, as pymavlink writes it.
//!
//! Format (MAVProxy / pymavlink `mavlogdump.py`): for each frame, an 8-byte big-endian
//! timestamp in microseconds since the Unix epoch, then the frame's bytes unchanged.
//! [`read`] parses one back (for `swarmctl replay`), with an error at the first byte that is
//! not part of a frame.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

pub struct Tlog {
    out: Option<BufWriter<File>>,
    pub frames: u64,
}

impl Tlog {
    pub fn create(path: &Path) -> std::io::Result<Tlog> {
        Ok(Tlog { out: Some(BufWriter::new(File::create(path)?)), frames: 0 })
    }

    /// A log that writes nothing (runs without a run directory).
    pub fn disabled() -> Tlog {
        Tlog { out: None, frames: 0 }
    }

    pub fn record(&mut self, frame: &[u8]) {
        let Some(out) = self.out.as_mut() else { return };
        let us = SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(0);
        if out.write_all(&us.to_be_bytes()).and_then(|_| out.write_all(frame)).is_ok() {
            self.frames += 1;
        }
    }

    pub fn flush(&mut self) {
        if let Some(out) = self.out.as_mut() {
            let _ = out.flush();
        }
    }
}

/// Why a tlog cannot be read back: the file, the byte offset and the frame number.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{path}: byte {offset} (frame {frame}): {message}")]
pub struct ReadError {
    pub path: String,
    pub offset: usize,
    pub frame: usize,
    pub message: String,
}

/// Every frame of a tlog's bytes, with its timestamp (microseconds since the Unix epoch).
/// `path` names the file in errors. A file cut off inside a record, a record whose frame does
/// not start with a MAVLink marker, or a frame that fails its CRC is an error at that byte.
pub fn read(bytes: &[u8], path: &Path) -> Result<Vec<(u64, crate::mav::Inbound)>, ReadError> {
    let mut out = Vec::new();
    let mut decoder = crate::mav::Decoder::new(None);
    let mut at = 0usize;
    let mut frames = Vec::new();
    while at < bytes.len() {
        let frame_no = out.len() + 1;
        let fail = |message: String| ReadError { path: path.display().to_string(), offset: at, frame: frame_no, message };
        let rest = &bytes[at..];
        if rest.len() < 8 {
            return Err(fail(format!("truncated: {} bytes where an 8-byte timestamp should start a record (the run ended while writing it)", rest.len())));
        }
        let us = u64::from_be_bytes(rest[..8].try_into().unwrap_or([0; 8]));
        let frame = &rest[8..];
        let Some(len) = crate::mav::frame_len(frame) else {
            return Err(match frame.first() {
                None | Some(0xFE) | Some(0xFD) => fail("truncated: the record's frame header is cut off (the run ended while writing it)".into()),
                Some(b) => fail(format!("expected a MAVLink frame marker (0xFE or 0xFD) after the timestamp, found 0x{b:02X}: not a tlog, or corrupt")),
            });
        };
        if frame.len() < len {
            return Err(fail(format!("truncated: a {len}-byte frame with {} bytes left (the run ended while writing it)", frame.len())));
        }
        frames.clear();
        decoder.push(&frame[..len], false, &mut frames);
        match frames.pop() {
            Some(inb) if frames.is_empty() => out.push((us, inb)),
            _ => return Err(fail(format!("the {len}-byte record is not a valid MAVLink frame of the ardupilotmega dialect (bad CRC or unknown message)"))),
        }
        at += 8 + len;
    }
    Ok(out)
}

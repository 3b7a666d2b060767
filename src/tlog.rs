//! The run directory's `.tlog`s: every MAVLink frame in or out, as pymavlink writes it, one
//! file per MAVLink network. The controller writes them from its journal thread
//! ([`crate::flight::journal`]), never from the event loop.
//!
//! Format (MAVProxy / pymavlink `mavlogdump.py`): for each frame, an 8-byte big-endian
//! timestamp in microseconds since the Unix epoch, then the frame's bytes unchanged.
//! [`read`] parses one back (for `swarmctl replay`), with an error at the first byte that is
//! not part of a frame.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// The `.tlog` files of a run, one per MAVLink network: a tlog has no field for the network,
/// and two networks reuse the same system ids. Network 0 writes the file given to
/// [`Tlog::create`] (`traffic.tlog`), network `k` the file beside it named by
/// [`path_for_network`] (`traffic-net{k}.tlog`), created when its first frame comes.
pub struct Tlog {
    /// Network 0's file; `None` for a log that writes nothing.
    base: Option<PathBuf>,
    files: BTreeMap<u16, BufWriter<File>>,
    /// Networks whose file could not be created (their frames are not logged), with why.
    pub failed: BTreeMap<u16, String>,
    /// Frames written, every network together.
    pub frames: u64,
    /// Where the records' timestamps come from.
    pub clock: StampClock,
}

/// Where a run's tlog timestamps come from: a Unix time at one instant of the runtime's
/// clock, plus the runtime clock's time since. In real time the runtime's clock is the wall
/// clock, so the stamps are the wall clock's; under `sim --lockstep` it is virtual, and a
/// fixed origin ([`StampClock::starting_at`]) makes the same flight write the same bytes.
#[derive(Debug, Clone, Copy)]
pub struct StampClock {
    unix_us: u64,
    at: tokio::time::Instant,
}

impl StampClock {
    /// The wall clock's Unix time, now.
    pub fn wall() -> StampClock {
        StampClock::starting_at(now_us())
    }

    /// `unix_us` now, then the runtime clock's time on from it.
    pub fn starting_at(unix_us: u64) -> StampClock {
        StampClock { unix_us, at: tokio::time::Instant::now() }
    }

    /// Microseconds since the Unix epoch, on this clock.
    pub fn now_us(&self) -> u64 {
        self.unix_us.saturating_add(tokio::time::Instant::now().saturating_duration_since(self.at).as_micros() as u64)
    }
}

/// Network `network`'s tlog beside `base`: `base` itself for network 0, `STEM-netK.EXT`
/// for network K.
pub fn path_for_network(base: &Path, network: u16) -> PathBuf {
    if network == 0 {
        return base.to_path_buf();
    }
    let stem = base.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let name = match base.extension() {
        Some(ext) => format!("{stem}-net{network}.{}", ext.to_string_lossy()),
        None => format!("{stem}-net{network}"),
    };
    base.with_file_name(name)
}

/// Microseconds since the Unix epoch, as a tlog record's timestamp.
pub fn now_us() -> u64 {
    SystemTime::now().duration_since(UNIX_EPOCH).map(|d| d.as_micros() as u64).unwrap_or(0)
}

impl Tlog {
    /// Creates network 0's file at `path` now (so a bad run directory fails before flying).
    pub fn create(path: &Path) -> std::io::Result<Tlog> {
        let mut files = BTreeMap::new();
        files.insert(0, BufWriter::new(File::create(path)?));
        Ok(Tlog { base: Some(path.to_path_buf()), files, failed: BTreeMap::new(), frames: 0, clock: StampClock::wall() })
    }

    /// A log that writes nothing (runs without a run directory).
    pub fn disabled() -> Tlog {
        Tlog { base: None, files: BTreeMap::new(), failed: BTreeMap::new(), frames: 0, clock: StampClock::wall() }
    }

    /// The same log, stamped from `clock`.
    pub fn with_clock(mut self, clock: StampClock) -> Tlog {
        self.clock = clock;
        self
    }

    pub fn is_enabled(&self) -> bool {
        self.base.is_some()
    }

    /// Writes `frame` of `network`, stamped `us` (microseconds since the Unix epoch).
    pub fn record_at(&mut self, network: u16, us: u64, frame: &[u8]) {
        let Some(base) = self.base.as_ref() else { return };
        if self.failed.contains_key(&network) {
            return;
        }
        if !self.files.contains_key(&network) {
            let path = path_for_network(base, network);
            match File::create(&path) {
                Ok(f) => {
                    self.files.insert(network, BufWriter::new(f));
                }
                Err(e) => {
                    tracing::warn!(network, "cannot create {}: {e}; this network's frames are not logged", path.display());
                    self.failed.insert(network, format!("{}: {e}", path.display()));
                    return;
                }
            }
        }
        let Some(out) = self.files.get_mut(&network) else { return };
        if out.write_all(&us.to_be_bytes()).and_then(|_| out.write_all(frame)).is_ok() {
            self.frames += 1;
        }
    }

    /// Writes `frame` of network 0, stamped now.
    pub fn record(&mut self, frame: &[u8]) {
        self.record_at(0, now_us(), frame);
    }

    pub fn flush(&mut self) {
        for out in self.files.values_mut() {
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_network_has_its_own_tlog_beside_network_zeros() {
        let base = Path::new("runs/r/traffic.tlog");
        assert_eq!(path_for_network(base, 0), base);
        assert_eq!(path_for_network(base, 3), Path::new("runs/r/traffic-net3.tlog"));
    }

    #[test]
    fn frames_of_two_networks_go_to_two_files_that_read_back() {
        let dir = std::env::temp_dir().join(format!("swarmctl-tlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let base = dir.join("traffic.tlog");
        let mut log = Tlog::create(&base).unwrap();
        let mut enc = crate::mav::Encoder::new(255, 190, None);
        let hb = enc.encode(&crate::mav::gcs_heartbeat());
        log.record_at(0, 1, &hb);
        log.record_at(2, 2, &hb);
        log.record_at(2, 3, &hb);
        log.flush();
        assert_eq!(log.frames, 3);
        let zero = read(&std::fs::read(&base).unwrap(), &base).unwrap();
        let two_path = path_for_network(&base, 2);
        let two = read(&std::fs::read(&two_path).unwrap(), &two_path).unwrap();
        assert_eq!((zero.len(), two.len()), (1, 2));
        assert_eq!(two[1].0, 3);
        let _ = std::fs::remove_dir_all(&dir);
    }
}

//! The run directory's `.tlog`: every MAVLink frame in or out, as pymavlink writes it.
//!
//! Format (MAVProxy / pymavlink `mavlogdump.py`): for each frame, an 8-byte big-endian
//! timestamp in microseconds since the Unix epoch, then the frame's bytes unchanged.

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

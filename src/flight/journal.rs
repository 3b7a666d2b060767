//! Record-keeping off the hot path: the `.tlog`s and `decisions.jsonl` are written by one
//! thread of their own, fed through a bounded queue.
//!
//! The hub hands every frame (stamped on arrival, so the tlog keeps the real times) and every
//! [`DecisionLine`] to [`Journal`] and goes on: nothing on the event loop waits for the disk
//! or serializes JSON. When the queue is full (a disk slower than the swarm) the record is
//! dropped and counted ([`Written::frames_dropped`], [`Written::decisions_dropped`] in the
//! report) rather than stall the controller. Without a run directory no thread is started.

use super::record::DecisionLine;
use crate::tlog::{StampClock, Tlog};
use std::io::Write;
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::thread::JoinHandle;

/// Records the journal queue holds before new ones are dropped: the traffic of 1000 vehicles
/// for about 4 s at the 17 frames a second each sends with the streams the controller asks
/// for (1.5 s at the bundled SITL's default 43), a few MB.
pub const JOURNAL_QUEUE: usize = 65_536;

/// How long the writer pauses after writing what was queued (a few hundred frames at 1000
/// vehicles, far below [`JOURNAL_QUEUE`]).
pub const WRITER_PAUSE: std::time::Duration = std::time::Duration::from_millis(5);

enum Entry {
    Frame { network: u16, us: u64, bytes: Vec<u8> },
    Decision(DecisionLine),
}

/// What the journal wrote and dropped, read at the end of the run.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Written {
    pub frames_logged: u64,
    pub frames_dropped: u64,
    pub decisions_dropped: u64,
    /// Networks whose tlog could not be created, with why.
    pub tlog_failures: Vec<String>,
}

pub struct Journal {
    tx: Option<SyncSender<Entry>>,
    writer: Option<JoinHandle<(u64, Vec<String>)>>,
    frames_dropped: u64,
    decisions_dropped: u64,
    /// The tlog's clock: frames are stamped on it as they are handed over.
    clock: StampClock,
}

impl Journal {
    /// Starts the writer thread for `tlog` and `decisions` (none when both write nothing).
    pub fn start(mut tlog: Tlog, mut decisions: Option<Box<dyn Write + Send>>) -> Journal {
        let clock = tlog.clock;
        if !tlog.is_enabled() && decisions.is_none() {
            return Journal { tx: None, writer: None, frames_dropped: 0, decisions_dropped: 0, clock };
        }
        let (tx, rx) = sync_channel::<Entry>(JOURNAL_QUEUE);
        let writer = std::thread::Builder::new().name("swarmctl-journal".into()).spawn(move || {
            let mut write = |entry: Entry| match entry {
                Entry::Frame { network, us, bytes } => tlog.record_at(network, us, &bytes),
                Entry::Decision(line) => {
                    if let (Some(w), Ok(s)) = (decisions.as_mut(), serde_json::to_string(&line)) {
                        let _ = writeln!(w, "{s}");
                    }
                }
            };
            while let Ok(first) = rx.recv() {
                write(first);
                // Drain what queued meanwhile, then pause: a writer parked on an empty queue is
                // woken (a futex call and a context switch on the hub's thread) by every frame
                // handed to it; one that comes back every WRITER_PAUSE takes them in batches.
                while let Ok(entry) = rx.try_recv() {
                    write(entry);
                }
                std::thread::sleep(WRITER_PAUSE);
            }
            tlog.flush();
            if let Some(w) = decisions.as_mut() {
                let _ = w.flush();
            }
            (tlog.frames, tlog.failed.values().cloned().collect())
        });
        match writer {
            Ok(writer) => Journal { tx: Some(tx), writer: Some(writer), frames_dropped: 0, decisions_dropped: 0, clock },
            Err(e) => {
                tracing::warn!("cannot start the journal thread: {e}; nothing is logged");
                Journal { tx: None, writer: None, frames_dropped: 0, decisions_dropped: 0, clock }
            }
        }
    }

    fn push(&mut self, entry: Entry) -> bool {
        match self.tx.as_ref().map(|tx| tx.try_send(entry)) {
            None | Some(Ok(())) => true,
            Some(Err(TrySendError::Full(_))) | Some(Err(TrySendError::Disconnected(_))) => false,
        }
    }

    /// Logs `bytes`, a frame of `network`, stamped now.
    pub fn frame(&mut self, network: u16, bytes: &[u8]) {
        if self.tx.is_some() && !self.push(Entry::Frame { network, us: self.clock.now_us(), bytes: bytes.to_vec() }) {
            self.frames_dropped += 1;
        }
    }

    /// Logs one decision line.
    pub fn decision(&mut self, line: DecisionLine) {
        if self.tx.is_some() && !self.push(Entry::Decision(line)) {
            self.decisions_dropped += 1;
        }
    }

    /// Closes the queue and waits for the writer to write what is queued and flush. Blocks:
    /// call it off the event loop (the hub does, from the blocking pool, after the flight).
    pub fn finish(mut self) -> Written {
        self.tx = None;
        let (frames_logged, tlog_failures) = match self.writer.take().map(|w| w.join()) {
            Some(Ok(r)) => r,
            Some(Err(_)) => (0, vec!["the journal thread panicked".into()]),
            None => (0, Vec::new()),
        };
        Written { frames_logged, frames_dropped: self.frames_dropped, decisions_dropped: self.decisions_dropped, tlog_failures }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::{Arc, Mutex};

    /// A decisions sink that can be read after the journal has closed it.
    #[derive(Clone, Default)]
    struct Shared(Arc<Mutex<Vec<u8>>>);
    impl Write for Shared {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            self.0.lock().unwrap().extend_from_slice(b);
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    fn line(tick: usize) -> DecisionLine {
        DecisionLine { tick, t: tick as f64, linked: true, pairs_connected: 1.0, targets: None, agents: Vec::new(), fallbacks: 0, held_back: 0, skipped: None }
    }

    #[test]
    fn decisions_queued_before_the_finish_are_all_written_in_order() {
        let out = Shared::default();
        let mut j = Journal::start(Tlog::disabled(), Some(Box::new(out.clone())));
        for t in 1..=100 {
            j.decision(line(t));
        }
        let w = j.finish();
        assert_eq!(w.decisions_dropped, 0);
        let text = String::from_utf8(out.0.lock().unwrap().clone()).unwrap();
        let ticks: Vec<u64> = text.lines().map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["tick"].as_u64().unwrap()).collect();
        assert_eq!(ticks, (1..=100).collect::<Vec<u64>>());
    }

    /// A sink that blocks until released, as a stalled disk does.
    struct Stalled(std::sync::mpsc::Receiver<()>);
    impl Write for Stalled {
        fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
            let _ = self.0.recv_timeout(std::time::Duration::from_secs(30));
            Ok(b.len())
        }
        fn flush(&mut self) -> std::io::Result<()> {
            Ok(())
        }
    }

    #[test]
    fn a_stalled_disk_drops_and_counts_records_instead_of_blocking_the_caller() {
        let (release, stalled) = std::sync::mpsc::channel();
        let mut j = Journal::start(Tlog::disabled(), Some(Box::new(Stalled(stalled))));
        let extra = 1000;
        for t in 0..JOURNAL_QUEUE + extra {
            j.decision(line(t));
        }
        // The stalled writer holds at most one line beyond the queue.
        let dropped = j.decisions_dropped;
        assert!(dropped == extra as u64 || dropped == extra as u64 - 1, "{dropped}");
        drop(release);
        let w = j.finish();
        assert_eq!(w.decisions_dropped, dropped);
    }
}

//! The one way every command is told to stop: Ctrl-C (SIGINT), SIGTERM (what `systemctl
//! stop`, `docker stop` and `kill` send), or an optional time limit. Each command takes the
//! future [`Shutdown::wait`] gives as an argument (as mini-redis's server does), and reacts to
//! it as to Ctrl-C: `fly`, `sim`, `agent` send every vehicle its end action first, `monitor
//! --end-on-exit` its end action; a command stopped by a signal then exits 130 ([`Shutdown::signalled`]),
//! one stopped by its time limit as it would have anyway. `replay --serve` and `view-demo`,
//! which command nothing and run until told ([`signal`]), stop their server and exit 0.
//!
//! Ctrl-C and SIGTERM are listened for from [`Shutdown::new`] on (inside the runtime), so a
//! signal that comes before the command first waits is not lost and does not kill the process.

use std::future::Future;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

/// A command's stop: the signals, and the time limit if it has one.
pub struct Shutdown {
    limit: Option<Duration>,
    signalled: Arc<AtomicBool>,
    #[cfg(unix)]
    term: Option<tokio::signal::unix::Signal>,
    /// Ctrl-C (SIGINT), as [`tokio::signal::ctrl_c`] listens for it, but from [`Shutdown::new`] on.
    #[cfg(unix)]
    int: Option<tokio::signal::unix::Signal>,
}

/// Whether a [`Shutdown`] fired on a signal (not on its time limit); readable after it.
#[derive(Clone, Debug, Default)]
pub struct Signalled(Arc<AtomicBool>);

impl Signalled {
    pub fn get(&self) -> bool {
        self.0.load(Ordering::Relaxed)
    }
}

impl Shutdown {
    /// Listens for Ctrl-C and SIGTERM from now on, and for `limit` (on the runtime's clock)
    /// once waited on. Must be called inside a tokio runtime.
    pub fn new(limit: Option<Duration>) -> Shutdown {
        #[cfg(unix)]
        use tokio::signal::unix::{signal, SignalKind};
        Shutdown {
            limit,
            signalled: Arc::new(AtomicBool::new(false)),
            #[cfg(unix)]
            term: signal(SignalKind::terminate()).ok(),
            #[cfg(unix)]
            int: signal(SignalKind::interrupt()).ok(),
        }
    }

    /// What tells, afterwards, whether the stop was a signal.
    pub fn signalled(&self) -> Signalled {
        Signalled(self.signalled.clone())
    }

    /// Resolves at Ctrl-C, SIGTERM or the time limit, whichever comes first.
    pub fn wait(self) -> impl Future<Output = ()> {
        let Shutdown { limit, signalled, #[cfg(unix)] mut term, #[cfg(unix)] mut int } = self;
        async move {
            let limit = async {
                match limit {
                    Some(d) => tokio::time::sleep(d).await,
                    None => std::future::pending().await,
                }
            };
            #[cfg(unix)]
            let term = async {
                match term.as_mut() {
                    Some(t) => {
                        t.recv().await;
                    }
                    None => std::future::pending().await,
                }
            };
            #[cfg(unix)]
            let ctrl_c = async {
                match int.as_mut() {
                    Some(i) => {
                        i.recv().await;
                    }
                    // Not registered at new (it failed): as tokio's own Ctrl-C would.
                    None => {
                        let _ = tokio::signal::ctrl_c().await;
                    }
                }
            };
            #[cfg(not(unix))]
            let term = std::future::pending::<()>();
            #[cfg(not(unix))]
            let ctrl_c = tokio::signal::ctrl_c();
            tokio::select! {
                _ = ctrl_c => signalled.store(true, Ordering::Relaxed),
                _ = term => signalled.store(true, Ordering::Relaxed),
                _ = limit => {}
            }
        }
    }
}

/// Resolves at Ctrl-C or SIGTERM (no time limit): a command that runs until told.
pub fn signal() -> impl Future<Output = ()> {
    Shutdown::new(None).wait()
}

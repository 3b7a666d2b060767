//! The log setup of the `swarmctl` binary.
//!
//! Logs go to stderr. `SWARMCTL_LOG` (or `RUST_LOG`) sets the filter, default `warn`
//! (`SWARMCTL_LOG=info` shows every vehicle's state changes, `debug` the reasons behind them;
//! `SWARMCTL_LOG=swarmctl=debug,swarm_sitl=warn` filters per component).
//!
//! Every line names the component that wrote it, as its tracing target: `swarmctl::...` for
//! the controller, `swarm_sitl::...` for the bundled SITL (which runs in-process in `sim`).
//! Colours are used only when stderr is a terminal and `NO_COLOR` is unset or empty, so a
//! redirected or piped log holds no ANSI escape codes.

use std::io::IsTerminal;

/// The filter's environment variables, in order of precedence.
pub const FILTER_VARS: [&str; 2] = ["SWARMCTL_LOG", "RUST_LOG"];
/// The filter when neither variable is set.
pub const DEFAULT_FILTER: &str = "warn";

/// Whether log lines on stderr should carry ANSI colours: only on a terminal, and never when
/// `NO_COLOR` is set to a non-empty value (<https://no-color.org>).
pub fn use_colour() -> bool {
    colour_choice(std::io::stderr().is_terminal(), std::env::var_os("NO_COLOR").as_deref())
}

/// [`use_colour`] on explicit inputs.
pub fn colour_choice(stderr_is_terminal: bool, no_color: Option<&std::ffi::OsStr>) -> bool {
    stderr_is_terminal && no_color.is_none_or(|v| v.is_empty())
}

/// The filter string from the environment, or [`DEFAULT_FILTER`].
pub fn filter_from_env() -> String {
    FILTER_VARS.iter().find_map(|v| std::env::var(v).ok()).unwrap_or_else(|| DEFAULT_FILTER.into())
}

/// Installs the stderr subscriber (once; later calls do nothing).
pub fn init() {
    let filter = filter_from_env();
    let colour = use_colour();
    let installed = tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::new(&filter))
        .with_writer(std::io::stderr)
        .with_ansi(colour)
        .with_target(true)
        .try_init()
        .is_ok();
    if installed {
        tracing::debug!(filter = %filter, colour, "logging to stderr");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::ffi::OsStr;

    #[test]
    fn colour_only_on_a_terminal_without_no_color() {
        assert!(colour_choice(true, None));
        assert!(colour_choice(true, Some(OsStr::new(""))));
        assert!(!colour_choice(true, Some(OsStr::new("1"))));
        assert!(!colour_choice(false, None));
        assert!(!colour_choice(false, Some(OsStr::new(""))));
    }
}

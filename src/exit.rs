//! The exit-code contract of the `swarmctl` binary, in one place: every way a command can
//! fail is a [`Failure`], and [`Failure::code`] is the only mapping to exit codes (the
//! README's table; `main.rs` repeats it for readers of the binary).

/// Exit code of a command that succeeded.
pub const EXIT_OK: u8 = 0;

/// Why a command did not succeed. Displays as the message for stderr.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Failure {
    /// The run failed: nothing flew, every link closed, a landing was not confirmed, or a
    /// runtime error (I/O). Exit 1.
    #[error("{0}")]
    Runtime(String),
    /// Bad arguments or a file that does not validate. Exit 2.
    #[error("{0}")]
    Invalid(String),
    /// A policy could not be loaded. Exit 3.
    #[error("{0}")]
    Policy(String),
    /// Preflight refused to fly. Exit 4.
    #[error("{0}")]
    Preflight(String),
    /// A link could not be opened. Exit 5.
    #[error("{0}")]
    Link(String),
    /// Interrupted (Ctrl-C, SIGTERM), after every vehicle got its end action. Exit 130.
    #[error("interrupted: every agent was sent its end action")]
    Interrupted,
}

impl Failure {
    pub fn code(&self) -> u8 {
        match self {
            Failure::Runtime(_) => 1,
            Failure::Invalid(_) => 2,
            Failure::Policy(_) => 3,
            Failure::Preflight(_) => 4,
            Failure::Link(_) => 5,
            Failure::Interrupted => 130,
        }
    }
}

impl Failure {
    /// How a flight ended, as the exit-code contract has it: a preflight refusal (4), an
    /// interruption after the end action (130), a run that failed (1), or success. `who` names
    /// the command in the message (`swarmctl`, `swarmctl agent`).
    pub fn of_flight(report: &crate::flight::FlightReport, who: &str) -> Result<(), Failure> {
        if let Some(why) = &report.preflight_error {
            return Err(Failure::Preflight(format!("{who}: preflight refused: {why}")));
        }
        if report.interrupted {
            return Err(Failure::Interrupted);
        }
        if let Some(why) = &report.failure {
            return Err(Failure::Runtime(format!("{who}: the run failed: {why}")));
        }
        Ok(())
    }

    /// The same failure, its message led by `who: ` (the command that reports it).
    pub fn prefixed(&self, who: &str) -> Failure {
        let p = |m: &String| format!("{who}: {m}");
        match self {
            Failure::Runtime(m) => Failure::Runtime(p(m)),
            Failure::Invalid(m) => Failure::Invalid(p(m)),
            Failure::Policy(m) => Failure::Policy(p(m)),
            Failure::Preflight(m) => Failure::Preflight(p(m)),
            Failure::Link(m) => Failure::Link(p(m)),
            Failure::Interrupted => Failure::Interrupted,
        }
    }
}

/// The exit code of a command's result, printing the failure (if any) on stderr.
pub fn report(result: Result<(), Failure>) -> u8 {
    match result {
        Ok(()) => EXIT_OK,
        Err(f) => {
            eprintln!("{f}");
            f.code()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_failure_has_its_documented_code() {
        let all = [
            (Failure::Runtime(String::new()), 1),
            (Failure::Invalid(String::new()), 2),
            (Failure::Policy(String::new()), 3),
            (Failure::Preflight(String::new()), 4),
            (Failure::Link(String::new()), 5),
            (Failure::Interrupted, 130),
        ];
        for (f, code) in all {
            assert_eq!(f.code(), code, "{f:?}");
        }
    }
}

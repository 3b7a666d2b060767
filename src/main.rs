//! The `swarmctl` binary: parses arguments, runs the library, maps errors to exit codes.
//!
//! Exit-code contract (also in the README):
//!
//! | code | meaning |
//! |---|---|
//! | 0 | success |
//! | 1 | the run failed at runtime (I/O error, vehicle error during flight) |
//! | 2 | invalid input: bad arguments, a mission file that does not validate |
//! | 3 | a policy could not be loaded (missing or invalid bundle) |
//! | 4 | preflight refused: a vehicle is missing or unhealthy (`fly`, `sim`) |
//! | 5 | a link could not be opened (`fly`, `sim`) |
//! | 130 | interrupted (Ctrl-C / SIGTERM), after every vehicle got its end action |

use std::process::ExitCode;

fn main() -> ExitCode {
    let code = swarmctl::cli::main();
    ExitCode::from(code)
}

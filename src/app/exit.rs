//! How a command ends: the one place exit codes are chosen.

use std::process::ExitCode;

/// The meaning of adaptmc's exit codes, as `adaptmc --help` prints it.
pub const MEANINGS: &str = "\
Exit codes:
  0    done; every verdict passed (gate, nightly), the run is complete (status), the row
       matches (replay)
  1    done, and the answer is no: a rule failed or was inconclusive, a run directory is
       incomplete, a replayed row differs
  2    bad input or an error (a message on stderr names it); nothing is half-written
  130  interrupted by SIGINT, 143 by SIGTERM (run, nightly): complete parts are kept";

/// How a command ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    /// Done, and every verdict passed.
    Ok,
    /// Done, and the answer is no: a failed gate, an incomplete run, a replay that differs.
    Failed,
    /// Bad input or an error.
    Error,
    /// Stopped by this signal.
    Interrupted(usize),
}

impl From<Exit> for ExitCode {
    fn from(exit: Exit) -> ExitCode {
        match exit {
            Exit::Ok => ExitCode::SUCCESS,
            Exit::Failed => ExitCode::from(1),
            Exit::Error => ExitCode::from(2),
            // As a shell reports a process the signal ended: 130 for SIGINT, 143 for SIGTERM.
            Exit::Interrupted(signal) => {
                ExitCode::from(u8::try_from(128 + signal).unwrap_or(u8::MAX))
            }
        }
    }
}

impl From<adaptmc::gate::Overall> for Exit {
    fn from(outcome: adaptmc::gate::Overall) -> Exit {
        match outcome {
            adaptmc::gate::Overall::Passed => Exit::Ok,
            adaptmc::gate::Overall::Failed => Exit::Failed,
            adaptmc::gate::Overall::Error => Exit::Error,
        }
    }
}

//! The adaptmc command: parse, run, exit.

mod app;
mod cli;

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    end_quietly_on_a_closed_pipe();
    app::main(cli::Cli::parse())
}

/// Output into a closed pipe (`adaptmc gate DIR --json | head -1`) ends the process as SIGPIPE
/// ends other Unix tools, quietly. Rust ignores SIGPIPE before `main`, which makes the write an
/// error that the print macros panic on. Every file of a run is written whole under a
/// temporary name first, so a run ended this way leaves what SIGKILL leaves: complete parts to
/// resume. The SIGINT and SIGTERM handlers `adaptmc run` installs are not touched.
#[cfg(unix)]
fn end_quietly_on_a_closed_pipe() {
    // SAFETY: signal(2) with SIG_DFL installs no handler; it runs first in main, before any
    // other thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn end_quietly_on_a_closed_pipe() {}

//! The adaptmc command: parse, run, map the outcome to an exit code.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let cli = adaptmc::cli::Cli::parse();
    match adaptmc::app::run(cli) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(adaptmc::app::EXIT_ERROR)
        }
    }
}

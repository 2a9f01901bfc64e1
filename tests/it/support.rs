//! Helpers shared by the integration tests.

use std::process::{Command, Output};

/// Runs the adaptmc binary with `args`.
pub fn adaptmc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_adaptmc"))
        .args(args)
        .output()
        .expect("the adaptmc binary runs")
}

/// Runs adaptmc, expects success and parses its standard output as JSON.
pub fn adaptmc_json(args: &[&str]) -> serde_json::Value {
    let out = adaptmc(args);
    assert!(
        out.status.success(),
        "adaptmc {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

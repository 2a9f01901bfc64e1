//! `adaptmc status` and `adaptmc merge`: what a run directory holds, and the merge of its
//! shards.

use anyhow::Result;

use super::EXIT_OK;
use crate::run::{self, RunState};

pub fn status(dir: &std::path::Path) -> Result<u8> {
    let state = RunState::read(dir)?;
    println!("{}: {}", dir.display(), state.describe(dir));
    Ok(state.exit_code())
}

pub fn merge(dir: &std::path::Path) -> Result<u8> {
    let (manifest, merged) = run::merge(dir)?;
    println!(
        "merged {}: {} runs in {} part{}; summary.parquet and comparisons.parquet written\n",
        dir.display(),
        manifest.runs_kept(),
        manifest.parts.len(),
        if manifest.parts.len() == 1 { "" } else { "s" }
    );
    super::run::print_summary(&merged.summaries);
    Ok(EXIT_OK)
}

//! `adaptmc status` and `adaptmc merge`: what a run directory holds, and the merge of its
//! shards.

use anyhow::Result;

use super::EXIT_OK;
use crate::run::{self, RunState};
use crate::text::count;

pub fn status(dir: &std::path::Path) -> Result<u8> {
    let state = RunState::read(dir)?;
    println!("{}: {}", dir.display(), state.describe(dir));
    Ok(state.exit_code())
}

pub fn merge(dir: &std::path::Path) -> Result<u8> {
    let (manifest, merged) = run::merge(dir)?;
    println!(
        "merged {}: {} in {}; summary.parquet and comparisons.parquet written\n",
        dir.display(),
        count(manifest.runs_kept(), "run"),
        count(manifest.parts.len(), "part")
    );
    super::run::print_summary(&merged.summaries);
    Ok(EXIT_OK)
}

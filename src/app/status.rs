//! `adaptmc status` and `adaptmc merge`: what a run directory holds, and the merge of its
//! shards.

use anyhow::Result;

use super::Exit;
use super::progress::Progress;
use adaptmc::run::{self, RunState};
use adaptmc::text::count;

pub fn status(dir: &std::path::Path) -> Result<Exit> {
    let state = RunState::read(dir)?;
    if let RunState::Whole { manifest, .. } = &state
        && state.is_complete()
    {
        // A complete run's rows are checked against its manifest, as every reader does (its
        // parts' checksums were verified by `read`).
        run::status::check_rows(dir, manifest)?;
    }
    println!("{}: {}", dir.display(), state.describe(dir));
    Ok(if !state.damage().is_empty() {
        Exit::Error
    } else if state.is_complete() {
        Exit::Ok
    } else {
        Exit::Failed
    })
}

pub fn merge(dir: &std::path::Path) -> Result<Exit> {
    let (manifest, merged) = run::merge(dir, &Progress::new(true))?;
    println!(
        "merged {}: {} in {}; summary.parquet and comparisons.parquet written\n",
        dir.display(),
        count(manifest.runs_kept(), "run"),
        count(manifest.parts.len(), "part")
    );
    super::run::print_summary(&merged.summaries);
    Ok(Exit::Ok)
}

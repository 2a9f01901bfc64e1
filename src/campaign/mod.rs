//! Campaigns: the campaign file, its resolution into checked settings, and the scenarios it
//! samples. Data flows one way: file text → [`file::CampaignFile`] → [`Campaign`] →
//! [`Scenario`]s → [`crate::sim::Flight`]s.

pub mod dist;
pub mod file;
mod resolve;
pub mod sampler;
mod scenario;

pub use resolve::{Campaign, CommandPlan, Dispersion, FailureCriteria, NamedController};
pub use scenario::{COMMAND_KINDS, Scenario};

use std::path::Path;

/// The most scenarios a campaign flies.
pub const MAX_SAMPLES: usize = 100_000_000;

/// An error in a campaign file, located as precisely as the error allows.
#[derive(Debug, thiserror::Error)]
#[error("{file}{}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct CampaignError {
    pub file: String,
    pub line: Option<usize>,
    pub message: String,
}

impl CampaignError {
    pub fn new(
        file: &str,
        source: &str,
        span: Option<std::ops::Range<usize>>,
        message: String,
    ) -> Self {
        CampaignError {
            file: file.to_string(),
            line: span.map(|s| line_of(source, s.start)),
            message,
        }
    }
}

/// 1-based line of a byte offset.
fn line_of(source: &str, offset: usize) -> usize {
    source[..offset.min(source.len())].matches('\n').count() + 1
}

/// Reads and resolves the campaign file at `path`.
pub fn load(path: &Path) -> Result<Campaign, CampaignError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| CampaignError {
        file: name.clone(),
        line: None,
        message: format!("cannot read the campaign file: {e}"),
    })?;
    Campaign::from_toml(&name, &text)
}

//! `manifest.json`: what a run directory holds and where it came from.

use serde::{Deserialize, Serialize};

/// Provenance and status of a campaign run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub campaign: String,
    pub run_id: String,
    pub seed: u64,
    pub samples: usize,
    pub sampler: String,
    pub controllers: Vec<String>,
    pub runs: usize,
    pub tool: String,
    pub tool_version: String,
    /// The campaign file as given on the command line, and the SHA-256 of its text.
    pub campaign_file: String,
    pub campaign_sha256: String,
    pub started_utc: String,
    pub finished_utc: Option<String>,
    /// "partial" while running or when interrupted, "complete" once every row is written.
    pub status: String,
    pub threads: usize,
    /// Parquet files of the runs table, relative to the run directory.
    pub runs_files: Vec<String>,
}

pub const STATUS_PARTIAL: &str = "partial";
pub const STATUS_COMPLETE: &str = "complete";

impl Manifest {
    /// Key-value provenance stored in the footer of every Parquet file.
    pub fn parquet_metadata(&self, campaign_text: &str) -> Vec<parquet::file::metadata::KeyValue> {
        use parquet::file::metadata::KeyValue;
        vec![
            KeyValue::new("adaptmc.campaign".into(), self.campaign.clone()),
            KeyValue::new("adaptmc.run_id".into(), self.run_id.clone()),
            KeyValue::new("adaptmc.seed".into(), self.seed.to_string()),
            KeyValue::new("adaptmc.samples".into(), self.samples.to_string()),
            KeyValue::new("adaptmc.version".into(), self.tool_version.clone()),
            KeyValue::new(
                "adaptmc.campaign_sha256".into(),
                self.campaign_sha256.clone(),
            ),
            KeyValue::new("adaptmc.campaign_toml".into(), campaign_text.to_string()),
        ]
    }
}

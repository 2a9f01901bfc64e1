//! `manifest.json`: what a run directory holds and where it came from, part by part with each
//! part's scenarios, rows, size and SHA-256. A shard of a run keeps its own manifest under
//! `shards/`; the merge of every shard writes the run's.

use std::ops::Range;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::dir;

/// Provenance and status of a campaign run, or of one shard of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub campaign: String,
    pub run_id: String,
    pub seed: u64,
    pub samples: usize,
    pub sampler: String,
    pub controllers: Vec<String>,
    /// Runs of the whole campaign (samples × controllers).
    pub runs: usize,
    pub tool: String,
    pub tool_version: String,
    /// The campaign file as given on the command line, and the SHA-256 of its text.
    pub campaign_file: String,
    pub campaign_sha256: String,
    pub started_utc: String,
    pub finished_utc: Option<String>,
    /// "partial" while running or when interrupted, "complete" once every part is written (and,
    /// for a whole run, its summary).
    pub status: String,
    pub threads: usize,
    /// The shard this manifest describes; none for a whole run.
    pub shard: Option<Shard>,
    /// The scenarios this manifest's writer flies, first and end (exclusive).
    pub scenarios: [usize; 2],
    /// The most scenarios a part holds; parts start at multiples of it unless an interruption
    /// cut one short.
    pub part_scenarios: usize,
    /// The parts of the runs table written so far, in scenario order.
    pub parts: Vec<Part>,
}

/// One of `count` disjoint shards of a campaign's scenarios.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// The scenarios of this shard among `samples`: contiguous, so that every controller of
    /// a scenario flies in one shard.
    pub fn scenarios(self, samples: usize) -> Range<usize> {
        let at = |k: usize| (k as u128 * samples as u128 / self.count as u128) as usize;
        at(self.index)..at(self.index + 1)
    }

    /// The shard's manifest and lock files, relative to the run directory.
    pub fn manifest_file(self) -> String {
        format!("shards/{}-of-{}.json", self.index, self.count)
    }

    pub fn lock_file(self) -> String {
        format!("shards/.{}-of-{}.lock", self.index, self.count)
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// A complete Parquet file of the runs table: every run of its scenarios, every controller.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Part {
    /// Relative to the run directory.
    pub file: String,
    /// First and end (exclusive) scenario.
    pub scenarios: [usize; 2],
    pub rows: usize,
    pub bytes: u64,
    pub sha256: String,
}

impl Part {
    /// The file name of the part of scenarios `first..end`: names sort in scenario order.
    pub fn file_for(first: usize, end: usize) -> String {
        format!("runs/part-{first:09}-{end:09}.parquet")
    }
}

pub const STATUS_PARTIAL: &str = "partial";
pub const STATUS_COMPLETE: &str = "complete";

/// What is wrong with a part on disk.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Damage {
    pub file: String,
    pub problem: String,
}

impl std::fmt::Display for Damage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.file, self.problem)
    }
}

impl Manifest {
    pub fn is_complete(&self) -> bool {
        self.status == STATUS_COMPLETE
    }

    /// Runs in the parts written.
    pub fn runs_kept(&self) -> usize {
        self.parts.iter().map(|p| p.rows).sum()
    }

    /// Runs this manifest's writer flies.
    pub fn runs_owned(&self) -> usize {
        (self.scenarios[1] - self.scenarios[0]) * self.controllers.len()
    }

    /// The writer's scenarios that no part holds, as ranges in order.
    pub fn missing(&self) -> Vec<Range<usize>> {
        let mut held: Vec<[usize; 2]> = self.parts.iter().map(|p| p.scenarios).collect();
        held.sort();
        let mut missing = Vec::new();
        let mut at = self.scenarios[0];
        for [first, end] in held {
            if first > at {
                missing.push(at..first);
            }
            at = at.max(end);
        }
        if at < self.scenarios[1] {
            missing.push(at..self.scenarios[1]);
        }
        missing
    }

    /// Checks every part against the disk: present, of its size and its SHA-256.
    pub fn verify(&self, dir: &Path) -> Vec<Damage> {
        self.parts
            .iter()
            .filter_map(|p| {
                let problem = match dir::digest(&dir.join(&p.file)) {
                    Err(e) if e.kind() == std::io::ErrorKind::NotFound => "missing".to_string(),
                    Err(e) => format!("cannot read: {e}"),
                    Ok((bytes, _)) if bytes != p.bytes => {
                        format!(
                            "{bytes} bytes where the manifest says {}: truncated or changed",
                            p.bytes
                        )
                    }
                    Ok((_, sha)) if sha != p.sha256 => format!(
                        "SHA-256 {sha} where the manifest says {}: its bytes changed",
                        p.sha256
                    ),
                    Ok(_) => return None,
                };
                Some(Damage {
                    file: p.file.clone(),
                    problem,
                })
            })
            .collect()
    }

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_every_scenario_once() {
        for samples in [0, 1, 7, 100, 1001] {
            for count in 1..9 {
                let mut next = 0;
                for index in 0..count {
                    let r = Shard { index, count }.scenarios(samples);
                    assert_eq!(r.start, next);
                    next = r.end;
                }
                assert_eq!(next, samples);
            }
        }
    }

    #[test]
    fn missing_scenarios_are_the_gaps_between_parts() {
        let part = |first, end| Part {
            file: Part::file_for(first, end),
            scenarios: [first, end],
            rows: 0,
            bytes: 0,
            sha256: String::new(),
        };
        let mut m = Manifest {
            campaign: "c".into(),
            run_id: "r".into(),
            seed: 1,
            samples: 100,
            sampler: "random".into(),
            controllers: vec!["a".into()],
            runs: 100,
            tool: "adaptmc".into(),
            tool_version: "0".into(),
            campaign_file: "c.toml".into(),
            campaign_sha256: String::new(),
            started_utc: String::new(),
            finished_utc: None,
            status: STATUS_PARTIAL.into(),
            threads: 1,
            shard: None,
            scenarios: [10, 100],
            part_scenarios: 256,
            parts: Vec::new(),
        };
        m.parts = vec![part(20, 30), part(10, 15), part(40, 100)];
        assert_eq!(m.missing(), vec![15..20, 30..40]);
        m.parts.clear();
        assert_eq!(m.missing(), vec![10..100]);
        m.parts = vec![part(10, 100)];
        assert!(m.missing().is_empty());
    }
}

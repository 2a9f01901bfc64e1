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

/// The most shards a run is split in.
pub const MAX_SHARDS: usize = 1_000_000;

impl Shard {
    /// Why this is not a shard of a run of `samples` scenarios: a count of 1 to
    /// [`MAX_SHARDS`] and at most `samples` (each shard flies a scenario at least), an index
    /// below the count.
    pub fn problem(self, samples: usize) -> Option<String> {
        let Shard { index, count } = self;
        if count == 0 || count > MAX_SHARDS {
            Some(format!(
                "shard {index}/{count}: a run is split in 1 to {MAX_SHARDS} shards"
            ))
        } else if count > samples {
            Some(format!(
                "shard {index}/{count}: {} cannot be split in {count} shards; use at most {samples}",
                crate::text::count(samples, "scenario")
            ))
        } else if index >= count {
            Some(format!(
                "shard {index}/{count}: shards of {count} are numbered 0 to {}",
                count - 1
            ))
        } else {
            None
        }
    }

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
#[derive(Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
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

/// The log a writer appends each part to, one JSON line a part, beside its manifest file
/// (`manifest.parts.jsonl`, `shards/0-of-4.parts.jsonl`): a part costs a line, not a rewrite
/// of the manifest. The manifest takes the log's parts in when its writer opens it again and
/// when the run (or shard) completes, and the log goes.
pub fn log_file(manifest_file: &Path) -> std::path::PathBuf {
    manifest_file.with_extension("parts.jsonl")
}

impl Manifest {
    /// What makes this manifest impossible for adaptmc to have written, before any part is
    /// read: names that are not plain, counts that do not multiply out, a shard outside its
    /// split, parts not named for their scenarios (so never a path out of `runs/`), parts
    /// that overlap or hold another number of rows than their scenarios times the
    /// controllers, or a complete manifest with scenarios in no part. Parts in scenario order.
    pub fn problem(&self) -> Option<String> {
        let plain = |what: &str, name: &str| {
            crate::text::path_name_problem(name)
                .map(|p| format!("{what} {:?} {p}", crate::text::printable(name).as_ref()))
        };
        if let Some(p) = plain("campaign", &self.campaign) {
            return Some(p);
        }
        if let Some((what, v)) = [
            ("run_id", &self.run_id),
            ("campaign_file", &self.campaign_file),
        ]
        .into_iter()
        .find(|(_, v)| v.chars().any(char::is_control))
        {
            return Some(format!(
                "{what} {:?} holds a control character",
                crate::text::printable(v).as_ref()
            ));
        }
        if self.controllers.is_empty() {
            return Some("it lists no controller".into());
        }
        for (k, c) in self.controllers.iter().enumerate() {
            if let Some(p) = plain("controller", c) {
                return Some(p);
            }
            if self.controllers[..k].contains(c) {
                return Some(format!("controller {c} is listed twice"));
            }
        }
        if !(1..=crate::campaign::MAX_SAMPLES).contains(&self.samples) {
            return Some(format!(
                "samples is {}, not 1 to {}",
                self.samples,
                crate::campaign::MAX_SAMPLES
            ));
        }
        let controllers = self.controllers.len();
        let runs = self.samples * controllers;
        if self.runs != runs {
            return Some(format!(
                "runs is {} where samples x controllers is {runs}",
                self.runs
            ));
        }
        let own = match self.shard {
            Some(shard) => {
                if let Some(p) = shard.problem(self.samples) {
                    return Some(p);
                }
                shard.scenarios(self.samples)
            }
            None => 0..self.samples,
        };
        if self.scenarios != [own.start, own.end] {
            return Some(format!(
                "its writer's scenarios are {} to {} where {} flies {} to {}",
                self.scenarios[0],
                self.scenarios[1],
                self.shard
                    .map_or("the run".to_string(), |s| format!("shard {s}")),
                own.start,
                own.end
            ));
        }
        if self.part_scenarios == 0 {
            return Some("part_scenarios is 0".into());
        }
        if ![STATUS_PARTIAL, STATUS_COMPLETE].contains(&self.status.as_str()) {
            return Some(format!(
                "status {:?} is neither {STATUS_PARTIAL} nor {STATUS_COMPLETE}",
                crate::text::printable(&self.status).as_ref()
            ));
        }
        let mut at = own.start;
        for p in &self.parts {
            let [first, end] = p.scenarios;
            let file = crate::text::printable(&p.file);
            if !(first < end && own.start <= first && end <= own.end) {
                return Some(format!(
                    "part {file} holds scenarios {first} to {end}, not within {} to {}",
                    own.start, own.end
                ));
            }
            if p.file != Part::file_for(first, end) {
                return Some(format!(
                    "part {file:?} of scenarios {first} to {end} is not named {}: a part is a plain file of runs/ named for its scenarios",
                    Part::file_for(first, end)
                ));
            }
            if first < at {
                return Some(format!(
                    "part {file} overlaps the part before it: scenario {first} would count twice"
                ));
            }
            let rows = (end - first) * controllers;
            if p.rows != rows {
                return Some(format!(
                    "part {file} says {} rows where its {} x {} hold {rows}",
                    p.rows,
                    crate::text::count(end - first, "scenario"),
                    crate::text::count(controllers, "controller")
                ));
            }
            at = end;
        }
        if self.is_complete() && !self.missing().is_empty() {
            return Some(format!(
                "it says complete, but scenarios {} are in no part",
                super::status::ranges_text(&self.missing())
            ));
        }
        None
    }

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

    /// Checks every part against the disk: present, a regular file (not a link, a FIFO or a
    /// device) in a real `runs/` directory, of its size and its SHA-256.
    pub fn verify(&self, dir: &Path) -> Vec<Damage> {
        let runs_is_real = std::fs::symlink_metadata(dir.join("runs")).is_ok_and(|m| m.is_dir());
        self.parts
            .iter()
            .filter_map(|p| {
                let problem = if runs_is_real {
                    check_part(&dir.join(&p.file), p)?
                } else {
                    "runs/ is missing or not a directory (a link?): parts are read from the run's own runs/ only".to_string()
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

/// What is wrong with the file at `path` as the part `p`, if anything; the file's type is
/// looked at before it is opened, so that a FIFO or a device is never read.
fn check_part(path: &Path, p: &Part) -> Option<String> {
    match std::fs::symlink_metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Some("missing".into()),
        Err(e) => return Some(format!("cannot read: {e}")),
        Ok(m) if !m.file_type().is_file() => {
            return Some(
                "not a regular file (a link, a FIFO or a device): parts are plain files".into(),
            );
        }
        Ok(m) if m.len() != p.bytes => {
            return Some(format!(
                "{} bytes where the manifest says {}: truncated or changed",
                m.len(),
                p.bytes
            ));
        }
        Ok(_) => {}
    }
    match dir::digest(path) {
        Err(e) => Some(format!("cannot read: {e}")),
        Ok((bytes, _)) if bytes != p.bytes => Some(format!(
            "{bytes} bytes where the manifest says {}: truncated or changed",
            p.bytes
        )),
        Ok((_, sha)) if sha != p.sha256 => Some(format!(
            "SHA-256 {sha} where the manifest says {}: its bytes changed",
            p.sha256
        )),
        Ok(_) => None,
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

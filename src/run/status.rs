//! What a run directory holds, checked against the disk: a whole run (complete or partial) or
//! shards not yet merged, each part verified by size and SHA-256.

use std::ops::Range;
use std::path::{Path, PathBuf};

use super::manifest::{Damage, Manifest, Shard};
use super::{RunError, read_manifest, read_manifest_file};
use crate::table::TableError;
use crate::table::read::{column, read_columns};
use crate::text;
use arrow::array::{Int64Array, StringArray};

/// The state of a run directory.
#[derive(Clone, Debug)]
pub enum RunState {
    /// A whole run (unsharded, or shards merged).
    Whole {
        manifest: Box<Manifest>,
        damage: Vec<Damage>,
    },
    /// Shards of `count`, not merged yet: each shard's manifest if it started.
    Sharded {
        count: usize,
        shards: Vec<(Shard, Option<Manifest>)>,
        damage: Vec<Damage>,
    },
}

/// The scenarios of a part's file name (`part-000000000-000000256.parquet`, or its temporary
/// name), if it is one.
pub fn part_range(name: &str) -> Option<[usize; 2]> {
    let name = match name.strip_prefix('.').and_then(|n| n.strip_suffix(".tmp")) {
        // A temporary name: `.NAME.PID.tmp`.
        Some(n) => n.rsplit_once('.').map_or(n, |(n, _pid)| n),
        None => name,
    };
    let core = name.strip_prefix("part-")?.strip_suffix(".parquet")?;
    let (a, b) = core.split_once('-')?;
    Some([a.parse().ok()?, b.parse().ok()?])
}

/// The manifests of the shards under `dir/shards`, by file.
pub fn shard_manifests(dir: &Path) -> Result<Vec<(PathBuf, Manifest)>, RunError> {
    let shards = dir.join("shards");
    let Ok(entries) = std::fs::read_dir(&shards) else {
        return Ok(Vec::new());
    };
    let mut files: Vec<PathBuf> = entries
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            p.extension().is_some_and(|e| e == "json")
                && !p
                    .file_name()
                    .is_some_and(|n| n.to_string_lossy().starts_with('.'))
        })
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|f| read_manifest_file(&f).map(|m| (f, m)))
        .collect()
}

/// "12 to 40, 100 to 255": scenario ranges for people (inclusive).
pub fn ranges_text(ranges: &[Range<usize>]) -> String {
    let shown: Vec<String> = ranges
        .iter()
        .take(5)
        .map(|r| {
            if r.len() == 1 {
                r.start.to_string()
            } else {
                format!("{} to {}", r.start, r.end - 1)
            }
        })
        .collect();
    let more = ranges.len().saturating_sub(shown.len());
    if more > 0 {
        format!(
            "{} and {}",
            shown.join(", "),
            text::count(more, "more range")
        )
    } else {
        shown.join(", ")
    }
}

impl RunState {
    /// Reads `dir`'s manifests and verifies every part they list.
    pub fn read(dir: &Path) -> Result<RunState, RunError> {
        if dir.join("manifest.json").exists() {
            let manifest = read_manifest(dir)?;
            let damage = manifest.verify(dir);
            return Ok(RunState::Whole {
                manifest: Box::new(manifest),
                damage,
            });
        }
        let manifests = shard_manifests(dir)?;
        let Some((_, first)) = manifests.first() else {
            // No manifest at all: say so as `read_manifest` does.
            return Err(read_manifest(dir).expect_err("there is no manifest"));
        };
        let count = first.shard.map_or(1, |s| s.count);
        let mut damage = Vec::new();
        let mut shards: Vec<(Shard, Option<Manifest>)> = (0..count)
            .map(|index| (Shard { index, count }, None))
            .collect();
        for (path, m) in manifests {
            let file = path.display().to_string();
            match m.shard {
                Some(s) if s.count == count && s.index < count => {
                    damage.extend(m.verify(dir));
                    shards[s.index].1 = Some(m);
                }
                _ => damage.push(Damage {
                    file,
                    problem: format!("not a shard of the {count}-way split of the others"),
                }),
            }
        }
        Ok(RunState::Sharded {
            count,
            shards,
            damage,
        })
    }

    pub fn damage(&self) -> &[Damage] {
        match self {
            RunState::Whole { damage, .. } | RunState::Sharded { damage, .. } => damage,
        }
    }

    /// An error naming the damage, when a part is damaged.
    pub fn refuse_damaged(&self, dir: &Path) -> Result<(), RunError> {
        if self.damage().is_empty() {
            return Ok(());
        }
        Err(RunError::Damaged(format!(
            "{} is damaged:\n{}",
            dir.display(),
            self.describe(dir)
        )))
    }

    /// Whether every part is in and the summary written.
    pub fn is_complete(&self) -> bool {
        matches!(self, RunState::Whole { manifest, .. } if manifest.is_complete())
            && self.damage().is_empty()
    }

    /// What `adaptmc status` says of `dir`: a line a state and what to do next.
    pub fn describe(&self, dir: &Path) -> String {
        let d = dir.display();
        let mut lines = Vec::new();
        let damage = self.damage();
        if !damage.is_empty() {
            let n = damage.len();
            lines.push(format!(
                "damaged: {n} file{} listed in the manifest do{} not match it",
                if n == 1 { "" } else { "s" },
                if n == 1 { "es" } else { "" }
            ));
            lines.extend(damage.iter().map(|x| format!("  {x}")));
            if let RunState::Whole { manifest: m, .. } = self {
                lines.push(format!(
                    "fly {} again with: adaptmc run {} --out {d} --resume{}",
                    if n == 1 {
                        "its scenarios"
                    } else {
                        "their scenarios"
                    },
                    text::printable(&m.campaign_file),
                    overrides(m)
                ));
                return lines.join("\n");
            }
        }
        match self {
            RunState::Whole { manifest: m, .. } => {
                let parts = text::count(m.parts.len(), "part");
                if m.is_complete() {
                    lines.push(format!(
                        "complete: {} ({} x {}) in {parts}{}",
                        text::count(m.runs_kept(), "run"),
                        text::count(m.samples, "scenario"),
                        text::count(m.controllers.len(), "controller"),
                        if damage.is_empty() {
                            ", checksums verified"
                        } else {
                            ""
                        }
                    ));
                } else {
                    let missing = m.missing();
                    lines.push(format!(
                        "partial: {} of {} kept in {parts}{}",
                        m.runs_kept(),
                        text::count(m.runs, "run"),
                        if missing.is_empty() {
                            "; every part is in, the summary is not written".to_string()
                        } else {
                            format!("; scenarios missing: {}", ranges_text(&missing))
                        }
                    ));
                    lines.push(format!(
                        "resume with: adaptmc run {} --out {d} --resume{}",
                        text::printable(&m.campaign_file),
                        overrides(m)
                    ));
                }
            }
            RunState::Sharded { count, shards, .. } => {
                let done = shards
                    .iter()
                    .filter(|(_, m)| m.as_ref().is_some_and(Manifest::is_complete))
                    .count();
                lines.push(format!(
                    "sharded: {done} of {} complete, not merged",
                    text::count(*count, "shard")
                ));
                for (shard, m) in shards {
                    let state = match m {
                        None => "not started".to_string(),
                        Some(m) if m.is_complete() => {
                            format!("complete, {}", text::count(m.runs_kept(), "run"))
                        }
                        Some(m) => format!(
                            "partial, {} of {}; scenarios missing: {}",
                            m.runs_kept(),
                            text::count(m.runs_owned(), "run"),
                            ranges_text(&m.missing())
                        ),
                    };
                    lines.push(format!("  shard {shard}: {state}"));
                }
                let any = shards.iter().find_map(|(_, m)| m.as_ref());
                if done == *count {
                    lines.push(format!("merge with: adaptmc merge {d}"));
                } else if let Some(m) = any {
                    lines.push(format!(
                        "finish a shard with: adaptmc run {} --out {d} --shard K/{count} --resume{}",
                        text::printable(&m.campaign_file),
                        overrides(m)
                    ));
                }
            }
        }
        lines.join("\n")
    }
}

/// The flags a resume needs besides the campaign file: `--samples` and `--seed` are kept in
/// the manifest, and given again in case they were overridden.
fn overrides(m: &Manifest) -> String {
    format!(" --samples {} --seed {}", m.samples, m.seed)
}

/// A complete, intact run's manifest and the paths of its parts; otherwise an error saying
/// what is incomplete or damaged. `gate`, `replay` and the nightly's baselines read runs
/// through it.
pub fn open_complete(dir: &Path) -> Result<(Manifest, Vec<PathBuf>), RunError> {
    let state = RunState::read(dir)?;
    state.refuse_damaged(dir)?;
    match state {
        RunState::Whole { manifest, .. } if manifest.is_complete() => {
            check_rows(dir, &manifest)?;
            let parts = manifest.parts.iter().map(|p| dir.join(&p.file)).collect();
            Ok((*manifest, parts))
        }
        other => Err(RunError::Incomplete(format!(
            "{} is not a complete run:\n{}",
            dir.display(),
            other.describe(dir)
        ))),
    }
}

/// Checks the rows of every part against the manifest: as many as it says, each a scenario
/// of the part and a controller of the run, each scenario and controller once. With the
/// manifest's own checks ([`Manifest::problem`]) this proves the runs table holds every
/// scenario of the run exactly once per controller.
pub fn check_rows(dir: &Path, manifest: &Manifest) -> Result<(), RunError> {
    let controllers = &manifest.controllers;
    for part in &manifest.parts {
        let path = dir.join(&part.file);
        let [first, end] = part.scenarios;
        let mut seen = vec![false; (end - first) * controllers.len()];
        let mut rows = 0usize;
        let wrong = |what: String| {
            TableError::Invalid(format!(
                "{}: {what}, where the manifest lists scenarios {first} to {} with {}",
                path.display(),
                end - 1,
                text::count(controllers.len(), "controller")
            ))
        };
        // `failed` and `outcome` are read for their nulls only, which read_columns refuses.
        let columns = ["scenario", "controller", "failed", "outcome"];
        let read = read_columns(&path, &columns, |b| {
            let scenario = column::<Int64Array>(b, "scenario")?;
            let controller = column::<StringArray>(b, "controller")?;
            for i in 0..b.num_rows() {
                rows += 1;
                let s = scenario.value(i);
                let name = controller.value(i);
                let k = usize::try_from(s)
                    .ok()
                    .filter(|s| (first..end).contains(s))
                    .ok_or_else(|| wrong(format!("row {rows} is of scenario {s}")))?;
                let c = controllers.iter().position(|n| n == name).ok_or_else(|| {
                    wrong(format!(
                        "row {rows} is of controller {:?}",
                        text::printable(name).as_ref()
                    ))
                })?;
                let at = (k - first) * controllers.len() + c;
                if std::mem::replace(&mut seen[at], true) {
                    return Err(wrong(format!(
                        "scenario {s} with controller {name} is in more than one row"
                    )));
                }
            }
            Ok(())
        });
        let problem = match read {
            Err(e) => Some(e.to_string()),
            Ok(()) if rows != part.rows => Some(format!(
                "{} holds {rows} rows where the manifest says {}",
                path.display(),
                part.rows
            )),
            Ok(()) => None,
        };
        if let Some(problem) = problem {
            return Err(RunError::Damaged(format!(
                "{problem}: the file was changed after adaptmc wrote it; fly the run again into a new --out"
            )));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn part_names_give_their_scenarios() {
        assert_eq!(
            part_range("part-000000256-000000512.parquet"),
            Some([256, 512])
        );
        assert_eq!(
            part_range(".part-000000000-000000010.parquet.4242.tmp"),
            Some([0, 10])
        );
        assert_eq!(part_range("summary.parquet"), None);
        assert_eq!(part_range("part-a-b.parquet"), None);
    }

    #[test]
    fn ranges_read_inclusively() {
        assert_eq!(ranges_text(&[3..4, 10..20]), "3, 10 to 19");
    }
}

//! The summary and comparisons of a run, computed from its parts on disk a column at a time
//! (never every run in memory), and the run's final manifest. A whole run merges itself when
//! its last part is in; sharded runs are merged by the last shard to finish, or by
//! `adaptmc merge`.

use std::path::{Path, PathBuf};

use arrow::array::{Array, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};

use super::dir::{self, Lock, Op, io_error};
use super::manifest::{Manifest, STATUS_COMPLETE, STATUS_PARTIAL};
use super::status::RunState;
use super::{Events, RunError, utc_now};
use crate::campaign::Campaign;
use crate::metrics::Outcome;
use crate::summary::{
    ControllerSummary, Counts, METRICS, PAIRED_METRICS, PairComparison, compare_pairs,
    metric_quantiles,
};
use crate::table::TableError;
use crate::table::read::{column, read_columns};
use crate::text;

/// A run's summary and paired comparisons.
#[derive(Clone, Debug)]
pub struct Merged {
    pub summaries: Vec<ControllerSummary>,
    pub comparisons: Vec<PairComparison>,
}

/// `adaptmc merge DIR`: once every shard (or every part of a whole run) is in and intact,
/// writes the summary, the comparisons and the run's manifest, complete.
pub fn merge(dir: &Path, events: &dyn Events) -> Result<(Manifest, Merged), RunError> {
    let _lock = Lock::take(
        &dir.join(".lock"),
        &format!("run directory {}", dir.display()),
    )?;
    dir::remove_temporaries(dir, &super::RUN_FILES)?;
    let mut manifest = whole_manifest(dir)?;
    let merged = finish(dir, &mut manifest, events)?;
    Ok((manifest, merged))
}

/// The manifest of the whole run in `dir`, from its shards when it has not been merged;
/// an error when a part is missing or damaged.
fn whole_manifest(dir: &Path) -> Result<Manifest, RunError> {
    let state = RunState::read(dir)?;
    state.refuse_damaged(dir)?;
    let incomplete = |state: &RunState| {
        RunError::Incomplete(format!(
            "{} cannot be merged yet:\n{}",
            dir.display(),
            state.describe(dir)
        ))
    };
    match &state {
        RunState::Whole { manifest, .. } => {
            if !manifest.missing().is_empty() {
                return Err(incomplete(&state));
            }
            Ok((**manifest).clone())
        }
        RunState::Sharded { shards, .. } => {
            let done: Vec<&Manifest> = shards
                .iter()
                .filter_map(|(_, m)| m.as_ref().filter(|m| m.is_complete()))
                .collect();
            if done.len() != shards.len() {
                return Err(incomplete(&state));
            }
            same_run(done.iter().copied(), dir)?;
            let mut whole = done[0].clone();
            whole.shard = None;
            whole.scenarios = [0, whole.samples];
            whole.status = STATUS_PARTIAL.into();
            whole.parts = done.iter().flat_map(|m| m.parts.clone()).collect();
            whole.parts.sort_by_key(|p| p.scenarios);
            whole.started_utc = done
                .iter()
                .map(|m| m.started_utc.clone())
                .min()
                .expect("a shard");
            if let Some(problem) = whole.problem().or_else(|| {
                let missing = whole.missing();
                (!missing.is_empty()).then(|| {
                    format!(
                        "scenarios {} are in no shard's part",
                        super::status::ranges_text(&missing)
                    )
                })
            }) {
                return Err(RunError::Damaged(format!(
                    "{}: its shards do not make one run: {problem}",
                    dir.display()
                )));
            }
            Ok(whole)
        }
    }
}

/// Shards of one run agree on everything but their own scenarios and parts.
fn same_run<'m>(shards: impl Iterator<Item = &'m Manifest>, dir: &Path) -> Result<(), RunError> {
    let identity = |m: &Manifest| {
        [
            ("campaign", m.campaign.clone()),
            ("campaign_sha256", m.campaign_sha256.clone()),
            ("seed", m.seed.to_string()),
            ("samples", m.samples.to_string()),
            ("sampler", m.sampler.clone()),
            ("controllers", m.controllers.join(", ")),
            ("shard count", m.shard.map_or(0, |s| s.count).to_string()),
            ("run_id", m.run_id.clone()),
        ]
    };
    let mut shards = shards;
    let Some(first) = shards.next() else {
        return Ok(());
    };
    for other in shards {
        for ((what, a), (_, b)) in identity(first).into_iter().zip(identity(other)) {
            if a != b {
                let name = |m: &Manifest| m.shard.map_or_else(String::new, |s| s.to_string());
                return Err(RunError::Damaged(format!(
                    "{}: shards {} and {} are of different runs: {what} {} there, {} here; fly shard {} again into a directory of its own run",
                    dir.display(),
                    name(first),
                    name(other),
                    text::printable(&a),
                    text::printable(&b),
                    name(other)
                )));
            }
        }
    }
    Ok(())
}

/// Merges a whole run whose writer (holding its lock) has flown every part.
pub(super) fn merge_whole(
    dir: &Path,
    manifest: &mut Manifest,
    events: &dyn Events,
) -> Result<Merged, RunError> {
    finish(dir, manifest, events)
}

/// Merges a sharded run if every shard is complete and no one has merged it yet. Every shard
/// calls this after saving its manifest complete, and waits for the run's lock: the checks are
/// one after another, so the last of them sees every shard complete, even when shards finish
/// together (with a lock merely tried, two shards finishing at once could each see the other
/// incomplete, and neither would merge).
pub(super) fn merge_if_last(dir: &Path, events: &dyn Events) -> Result<Option<Merged>, RunError> {
    let _lock = Lock::wait(
        &dir.join(".lock"),
        &format!("run directory {}", dir.display()),
    )?;
    if dir.join("manifest.json").exists() {
        return Ok(None);
    }
    dir::remove_temporaries(dir, &super::RUN_FILES)?;
    let state = RunState::read(dir)?;
    let RunState::Sharded { shards, .. } = &state else {
        return Ok(None);
    };
    if !shards
        .iter()
        .all(|(_, m)| m.as_ref().is_some_and(Manifest::is_complete))
    {
        return Ok(None);
    }
    let mut manifest = whole_manifest(dir)?;
    finish(dir, &mut manifest, events).map(Some)
}

/// Writes the summary and comparisons of `manifest`'s parts, then the manifest, complete.
fn finish(dir: &Path, manifest: &mut Manifest, events: &dyn Events) -> Result<Merged, RunError> {
    let source = dir.join("campaign.toml");
    let text = dir::read_text(&source).map_err(|e| io_error(Op::Read, &source, &e))?;
    let campaign = Campaign::from_toml(&source.display().to_string(), &text)
        .map_err(|e| RunError::Damaged(e.to_string()))?;
    if campaign.sha256 != manifest.campaign_sha256 {
        return Err(RunError::Damaged(format!(
            "{} does not match the manifest's campaign_sha256: the run directory was changed",
            source.display()
        )));
    }
    super::status::check_rows(dir, manifest)?;
    let parts: Vec<PathBuf> = manifest.parts.iter().map(|p| dir.join(&p.file)).collect();
    let merged = summarize(&parts, &manifest.controllers, campaign.confidence)?;
    let metadata = manifest.parquet_metadata(&text);
    let batch =
        crate::table::summary::batch(&manifest.campaign, &manifest.run_id, &merged.summaries)?;
    let bytes = crate::table::summary::to_parquet(&batch, metadata.clone())?;
    dir::write_atomic(&dir.join("summary.parquet"), &bytes)?;
    let batch = crate::table::summary::comparisons_batch(
        &manifest.campaign,
        &manifest.run_id,
        &manifest.campaign_sha256,
        &merged.comparisons,
    )?;
    let bytes = crate::table::summary::to_parquet(&batch, metadata)?;
    dir::write_atomic(&dir.join("comparisons.parquet"), &bytes)?;
    manifest.status = STATUS_COMPLETE.into();
    manifest.finished_utc = Some(utc_now());
    let json = serde_json::to_string_pretty(&manifest).expect("a manifest serializes");
    dir::write_atomic(&dir.join("manifest.json"), json.as_bytes())?;
    super::remove_log(&dir.join("manifest.json"))?;
    if let Err(e) = dir::point_latest(dir, &manifest.campaign) {
        events.warning(&format!(
            "the run is complete, but its latest link was not updated: {e}"
        ));
    }
    Ok(merged)
}

/// A numeric column as floats (null where a metric does not apply, integers converted).
fn floats(batch: &RecordBatch, name: &str) -> Result<Vec<Option<f64>>, TableError> {
    let array = batch
        .column_by_name(name)
        .ok_or_else(|| TableError::Invalid(format!("no column {name}")))?;
    if let Some(a) = array.as_any().downcast_ref::<Float64Array>() {
        return Ok(a.iter().collect());
    }
    if let Some(a) = array.as_any().downcast_ref::<Int64Array>() {
        return Ok(a.iter().map(|v| v.map(|v| v as f64)).collect());
    }
    Err(TableError::Invalid(format!("column {name} is not numeric")))
}

/// The summary of every controller and the paired comparisons of the runs in `parts` (in
/// scenario order), reading a few columns at a time.
fn summarize(
    parts: &[PathBuf],
    controllers: &[String],
    confidence: f64,
) -> Result<Merged, RunError> {
    let mut counts = vec![Counts::default(); controllers.len()];
    // The controller of each row, in order.
    let mut of_row: Vec<u16> = Vec::new();
    for path in parts {
        let bad = |what: String| TableError::Invalid(format!("{}: {what}", path.display()));
        read_columns(
            path,
            &["controller", "failed", "outcome", "delay_margin_censored"],
            |b| {
                let controller = column::<StringArray>(b, "controller")?;
                let failed = column::<BooleanArray>(b, "failed")?;
                let outcome = column::<StringArray>(b, "outcome")?;
                let censored = column::<BooleanArray>(b, "delay_margin_censored")?;
                for i in 0..b.num_rows() {
                    let name = controller.value(i);
                    let c = controllers
                        .iter()
                        .position(|n| n == name)
                        .ok_or_else(|| bad(format!("controller {name} is not in the manifest")))?;
                    let o = Outcome::ALL
                        .into_iter()
                        .find(|o| o.as_str() == outcome.value(i))
                        .ok_or_else(|| bad(format!("unknown outcome {}", outcome.value(i))))?;
                    let cens = censored.is_valid(i) && censored.value(i);
                    counts[c].add(failed.value(i), o, cens);
                    of_row.push(c as u16);
                }
                Ok(())
            },
        )?;
    }
    let mut quantiles: Vec<Vec<Vec<Option<f64>>>> = vec![Vec::new(); controllers.len()];
    let mut paired: Vec<[Vec<f64>; PAIRED_METRICS.len()]> =
        vec![Default::default(); controllers.len()];
    for name in METRICS {
        let mut values: Vec<Vec<Option<f64>>> = counts
            .iter()
            .map(|c| Vec::with_capacity(c.runs() as usize))
            .collect();
        let mut row = 0;
        for path in parts {
            read_columns(path, &[name], |b| {
                for v in floats(b, name)? {
                    let c = of_row.get(row).ok_or_else(|| {
                        TableError::Invalid(format!(
                            "{}: more rows than at first read",
                            path.display()
                        ))
                    })?;
                    values[usize::from(*c)].push(v);
                    row += 1;
                }
                Ok(())
            })?;
        }
        for (c, v) in values.into_iter().enumerate() {
            let present: Vec<f64> = v.iter().flatten().copied().collect();
            quantiles[c].push(metric_quantiles(name, &present));
            if let Some(k) = PAIRED_METRICS.iter().position(|p| *p == name) {
                paired[c][k] = v.iter().map(|v| v.unwrap_or(f64::NAN)).collect();
            }
        }
    }
    let summaries = counts
        .iter()
        .zip(controllers)
        .zip(quantiles)
        .map(|((c, name), q)| c.finish(name, confidence, q))
        .collect();
    let comparisons = compare_pairs(controllers, &counts, &paired);
    Ok(Merged {
        summaries,
        comparisons,
    })
}

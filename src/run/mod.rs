//! The campaign runner: flies every scenario with every controller in parallel (rayon) and
//! writes the runs table in parts of at most [`PART_SCENARIOS`] scenarios, each complete before
//! it gets its name and recorded in the manifest with its rows and SHA-256. A run interrupted
//! (by a signal through [`RunOptions::stop`], a full disk or a kill) keeps its complete parts and
//! resumes where it stopped; a run can be split in shards flown by separate processes into one
//! directory and merged. The parts, their rows and the summary do not depend on the thread
//! count, on interruptions or on sharding.

pub mod baseline;
pub mod dir;
pub mod manifest;
mod merge;
pub mod status;

pub use manifest::{Manifest, Shard};
pub use merge::{Merged, merge};
pub use status::{RunState, open_complete};

use std::ops::Range;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;

use crate::campaign::sampler::Sampler;
use crate::campaign::{Campaign, Scenario};
use crate::metrics::{RunMetrics, measure, measure_all_on};
use crate::sim::kernel::Isa;
use crate::sim::{Flight, Observer};
use crate::table::TableError;
use crate::table::runs::{Row, RunsWriter};
use dir::{Lock, Op, io_error};
use manifest::{Part, STATUS_COMPLETE, STATUS_PARTIAL};

/// Errors of a campaign run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("cannot {op} {path}: {message}")]
    Io {
        op: &'static str,
        path: String,
        message: String,
    },
    #[error(transparent)]
    Table(#[from] TableError),
    #[error("{0}")]
    Invalid(String),
    /// Another process writes the directory.
    #[error("{0}")]
    Busy(String),
    /// A signal stopped the run; its complete parts are kept.
    #[error("interrupted: {kept} of {} kept", crate::text::count(*total, "run"))]
    Interrupted {
        signal: usize,
        kept: usize,
        total: usize,
    },
    /// The run directory is incomplete (exit 1 for `status`).
    #[error("{0}")]
    Incomplete(String),
    /// The run directory's files do not match its manifest.
    #[error("{0}")]
    Damaged(String),
}

/// How a run is carried out.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The run directory; a new run needs it missing or empty.
    pub out: PathBuf,
    /// The run's identifier (a resumed run keeps the one it started with).
    pub run_id: String,
    /// Worker threads; all cores when `None`.
    pub threads: Option<usize>,
    /// Finish the run in `out` that an interruption stopped.
    pub resume: bool,
    /// Fly only this shard of the scenarios.
    pub shard: Option<Shard>,
    /// Becomes non-zero (the signal's number) when the run must stop: the blocks in flight
    /// finish, their complete scenarios are written, and the run returns
    /// [`RunError::Interrupted`].
    pub stop: Option<Arc<AtomicUsize>>,
}

impl RunOptions {
    /// A new, whole run into `out`.
    pub fn new(out: PathBuf, run_id: String) -> Self {
        RunOptions {
            out,
            run_id,
            threads: None,
            resume: false,
            shard: None,
            stop: None,
        }
    }

    fn stopped(&self) -> usize {
        self.stop.as_ref().map_or(0, |s| s.load(Ordering::Relaxed))
    }
}

/// What a run tells its caller while it goes: the library prints nothing, the command line
/// shows these. Every method may be called from any worker thread.
pub trait Events: Sync {
    /// `runs` more of the `total` runs this process flies are done.
    fn flown(&self, _runs: u64, _total: u64) {}
    /// Something the caller should know that does not stop the run.
    fn warning(&self, _text: &str) {}
}

/// Events nobody watches.
pub struct Silent;

impl Events for Silent {}

/// What a run reports.
#[derive(Clone, Debug)]
pub struct RunReport {
    pub out: PathBuf,
    /// The manifest of what this process wrote (its shard's, for a shard).
    pub manifest: Manifest,
    /// Runs flown by this process (a resumed run flies only what was missing).
    pub flown: usize,
    /// The summary and comparisons, once every shard is in (always for a whole run).
    pub merged: Option<Merged>,
    pub elapsed_s: f64,
}

/// The most scenarios a part of the runs table holds.
pub const PART_SCENARIOS: usize = 256;

/// Scenarios flown together per worker thread (several parts when parts are small).
const SCENARIOS_PER_THREAD: usize = 64;

/// What one (scenario, controller) run gives: its metrics, the first failure criterion it
/// broke, and its delay margin (ms, censored) when the campaign searches it.
#[derive(Clone, Debug, PartialEq)]
pub struct RunResult {
    pub metrics: RunMetrics,
    pub failure: Option<String>,
    pub delay_margin: Option<(f64, bool)>,
}

impl RunResult {
    /// A metric by name, the delay margin included.
    pub fn value(&self, name: &str) -> Option<f64> {
        match name {
            "delay_margin_ms" => self.delay_margin.map(|(m, _)| m),
            _ => self.metrics.get(name),
        }
    }
}

/// Flies one scenario with one controller, and searches its delay margin if asked; `also`
/// sees the samples of the run (a trace, or `()`).
pub fn fly_one(
    campaign: &Campaign,
    scenario: &Scenario,
    controller: usize,
    also: &mut impl Observer,
) -> RunResult {
    let flight = campaign.flight(scenario, controller);
    let metrics = measure(&flight, &campaign.sim, also);
    judge(campaign, std::slice::from_ref(&flight), vec![metrics])
        .pop()
        .expect("one run")
}

/// Flown runs' failure verdicts, and their delay margins (searched together) when the
/// campaign asks for them.
fn judge(campaign: &Campaign, flights: &[Flight], metrics: Vec<RunMetrics>) -> Vec<RunResult> {
    let margins: Vec<Option<(f64, bool)>> = match &campaign.delay_margin {
        Some(search) => crate::margin::search_all(flights, &campaign.sim, search)
            .into_iter()
            .map(|found| Some((found.margin_s * 1e3, found.censored)))
            .collect(),
        None => vec![None; flights.len()],
    };
    metrics
        .into_iter()
        .zip(margins)
        .map(|(metrics, delay_margin)| RunResult {
            failure: campaign.failure.evaluate(&metrics),
            metrics,
            delay_margin,
        })
        .collect()
}

/// Flies the scenarios `indices` with every controller: each controller's flights in blocks
/// of the kernel's width, the blocks in parallel. Gives each scenario's runs (in controller
/// order), or `None` for a scenario some of whose blocks did not fly because the run was
/// told to stop.
fn fly_scenarios(
    campaign: &Campaign,
    sampler: &Sampler,
    indices: &[usize],
    progress: &(dyn Fn(u64) + Sync),
    options: &RunOptions,
) -> Vec<(Scenario, Option<Vec<RunResult>>)> {
    let isa = Isa::preferred();
    let width = isa.width();
    let controllers = campaign.controllers.len();
    let scenarios: Vec<Scenario> = indices
        .par_iter()
        .map(|&i| campaign.scenario(sampler, i))
        .collect();
    let blocks: Vec<(usize, usize)> = (0..controllers)
        .flat_map(|c| (0..scenarios.len()).step_by(width).map(move |b| (c, b)))
        .collect();
    let flown: Vec<Option<Vec<RunResult>>> = blocks
        .par_iter()
        .map(|&(c, first)| {
            if options.stopped() != 0 {
                return None;
            }
            let end = (first + width).min(scenarios.len());
            let flights: Vec<Flight> = scenarios[first..end]
                .iter()
                .map(|s| campaign.flight(s, c))
                .collect();
            let metrics = measure_all_on(isa, &flights, &campaign.sim);
            let runs = judge(campaign, &flights, metrics);
            progress(runs.len() as u64);
            Some(runs)
        })
        .collect();
    let mut grid: Vec<Option<RunResult>> = vec![None; scenarios.len() * controllers];
    for (&(c, first), runs) in blocks.iter().zip(flown) {
        for (k, run) in runs.into_iter().flatten().enumerate() {
            grid[(first + k) * controllers + c] = Some(run);
        }
    }
    let mut grid = grid.into_iter();
    scenarios
        .into_iter()
        .map(|s| {
            let runs: Vec<Option<RunResult>> = grid.by_ref().take(controllers).collect();
            let all = runs.iter().all(Option::is_some);
            (s, all.then(|| runs.into_iter().flatten().collect()))
        })
        .collect()
}

/// `ranges` cut at the multiples of `size`, so that parts start where an uninterrupted run's
/// would.
fn pieces(ranges: &[Range<usize>], size: usize) -> Vec<Range<usize>> {
    let mut out = Vec::new();
    for r in ranges {
        let mut at = r.start;
        while at < r.end {
            let end = ((at / size + 1) * size).min(r.end);
            out.push(at..end);
            at = end;
        }
    }
    out
}

/// The process writing a run directory (or one shard of it): its lock and its manifest.
struct Writer<'c> {
    campaign: &'c Campaign,
    out: PathBuf,
    manifest_file: PathBuf,
    manifest: Manifest,
    /// Held until the writer is dropped.
    _lock: Lock,
}

impl<'c> Writer<'c> {
    /// Opens `options.out` for writing: a new run (the directory missing or empty, or for a
    /// shard, holding only shards of the same campaign), or with `resume`, the interrupted
    /// run there, its parts verified and anything incomplete removed.
    fn open(
        campaign: &'c Campaign,
        options: &RunOptions,
        threads: usize,
        events: &dyn Events,
    ) -> Result<Self, RunError> {
        let out = options.out.clone();
        let create = |p: &Path| std::fs::create_dir_all(p).map_err(|e| io_error(Op::Create, p, &e));
        create(&out)?;
        let (manifest_file, lock) = match options.shard {
            None => {
                let lock = Lock::take(
                    &out.join(".lock"),
                    &format!("run directory {}", out.display()),
                )?;
                (out.join("manifest.json"), lock)
            }
            Some(shard) => {
                create(&out.join("shards"))?;
                let lock = Lock::take(
                    &out.join(shard.lock_file()),
                    &format!("shard {shard} of {}", out.display()),
                )?;
                (out.join(shard.manifest_file()), lock)
            }
        };
        let fresh = || new_manifest(campaign, options, threads);
        let existing = if manifest_file.exists() {
            Some(read_manifest_file(&manifest_file)?)
        } else {
            None
        };
        let manifest = match (existing, options.resume) {
            (Some(m), true) => {
                check_same_run(&m, campaign, &out)?;
                m
            }
            (Some(_), false) => {
                return Err(RunError::Invalid(format!(
                    "{} already holds {}; add --resume to finish it, or choose another --out",
                    out.display(),
                    if options.shard.is_some() {
                        "this shard of a run"
                    } else {
                        "a run"
                    }
                )));
            }
            (None, _) => {
                match options.shard {
                    None => ensure_empty(&out)?,
                    Some(shard) => check_sibling_shards(&out, campaign, shard)?,
                }
                fresh()
            }
        };
        create(&out.join("runs"))?;
        let campaign_file = out.join("campaign.toml");
        if !campaign_file.exists() {
            dir::write_atomic(&campaign_file, campaign.source.as_bytes())?;
        }
        let mut writer = Writer {
            campaign,
            out,
            manifest_file,
            manifest,
            _lock: lock,
        };
        writer.manifest.threads = threads;
        writer.drop_incomplete(events)?;
        writer.save()?;
        Ok(writer)
    }

    /// Removes the parts that fail verification and the files of this writer's scenarios
    /// that its manifest does not list (temporary files, parts a kill left unrecorded).
    fn drop_incomplete(&mut self, events: &dyn Events) -> Result<(), RunError> {
        let damaged = self.manifest.verify(&self.out);
        for d in &damaged {
            events.warning(&format!("dropping {d}; its scenarios fly again"));
        }
        if !damaged.is_empty() {
            self.manifest.status = STATUS_PARTIAL.into();
        }
        self.manifest
            .parts
            .retain(|p| damaged.iter().all(|d| d.file != p.file));
        let listed: std::collections::BTreeSet<String> =
            self.manifest.parts.iter().map(|p| p.file.clone()).collect();
        let runs = self.out.join("runs");
        let entries = std::fs::read_dir(&runs).map_err(|e| io_error(Op::Read, &runs, &e))?;
        let [first, end] = self.manifest.scenarios;
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some([a, b]) = status::part_range(&name) else {
                continue;
            };
            let ours = a >= first && b <= end;
            if ours && !listed.contains(&format!("runs/{name}")) {
                let path = entry.path();
                std::fs::remove_file(&path).map_err(|e| io_error(Op::Write, &path, &e))?;
            }
        }
        Ok(())
    }

    fn save(&self) -> Result<(), RunError> {
        let text = serde_json::to_string_pretty(&self.manifest).expect("a manifest serializes");
        dir::write_atomic(&self.manifest_file, text.as_bytes())
    }

    /// Writes the runs of `flown` (consecutive scenarios, every controller) as one part and
    /// records it.
    fn write_part(&mut self, flown: &[(Scenario, Vec<RunResult>)]) -> Result<(), RunError> {
        let campaign = self.campaign;
        let first = flown[0].0.index;
        let end = first + flown.len();
        let file = Part::file_for(first, end);
        let path = self.out.join(&file);
        let tmp = dir::temporary(&path);
        let metadata = self.manifest.parquet_metadata(&campaign.source);
        let written = (|| -> Result<(u64, String, usize), RunError> {
            let sink = dir::HashingFile::create(&tmp)?;
            let mut writer = RunsWriter::new(sink, metadata)?;
            let mut rows = Vec::with_capacity(flown.len() * campaign.controllers.len());
            for (scenario, results) in flown {
                for (c, result) in results.iter().enumerate() {
                    rows.push(Row {
                        campaign: &campaign.name,
                        run_id: &self.manifest.run_id,
                        seed: campaign.seed,
                        scenario,
                        controller: &campaign.controllers[c].name,
                        command_kind: campaign.command.kind.name(),
                        reset_threshold: campaign.reset_threshold(scenario, c),
                        metrics: &result.metrics,
                        failure: result.failure.clone(),
                        delay_margin: result.delay_margin,
                    });
                }
            }
            writer.write(&rows).map_err(|e| on_file(e, &path))?;
            let sink = writer.close().map_err(|e| on_file(e, &path))?;
            let (bytes, sha256) = sink.finish().map_err(|e| io_error(Op::Write, &path, &e))?;
            Ok((bytes, sha256, rows.len()))
        })();
        let (bytes, sha256, rows) = match written {
            Ok(w) => w,
            Err(e) => {
                let _ = std::fs::remove_file(&tmp);
                return Err(e);
            }
        };
        dir::publish(&tmp, &path)?;
        self.manifest.parts.push(Part {
            file,
            scenarios: [first, end],
            rows,
            bytes,
            sha256,
        });
        self.manifest.parts.sort_by_key(|p| p.scenarios);
        self.save()
    }
}

/// A Parquet error while writing `path`, naming it.
fn on_file(e: TableError, path: &Path) -> RunError {
    match e {
        TableError::Parquet(p) => RunError::Io {
            op: "write",
            path: path.display().to_string(),
            message: p.to_string(),
        },
        other => other.into(),
    }
}

fn new_manifest(campaign: &Campaign, options: &RunOptions, threads: usize) -> Manifest {
    let scenarios = match options.shard {
        Some(shard) => shard.scenarios(campaign.samples),
        None => 0..campaign.samples,
    };
    Manifest {
        campaign: campaign.name.clone(),
        run_id: options.run_id.clone(),
        seed: campaign.seed,
        samples: campaign.samples,
        sampler: campaign.sampler.to_string(),
        controllers: campaign
            .controllers
            .iter()
            .map(|c| c.name.clone())
            .collect(),
        runs: campaign.runs(),
        tool: "adaptmc".into(),
        tool_version: env!("CARGO_PKG_VERSION").into(),
        campaign_file: campaign.source_name.clone(),
        campaign_sha256: campaign.sha256.clone(),
        started_utc: utc_now(),
        finished_utc: None,
        status: STATUS_PARTIAL.into(),
        threads,
        shard: options.shard,
        scenarios: [scenarios.start, scenarios.end],
        part_scenarios: PART_SCENARIOS,
        parts: Vec::new(),
    }
}

/// A resumed (or sibling) manifest must be of this campaign file, seed and sample count.
fn check_same_run(m: &Manifest, campaign: &Campaign, out: &Path) -> Result<(), RunError> {
    let mut differs = Vec::new();
    if m.campaign_sha256 != campaign.sha256 {
        differs.push(format!(
            "the campaign file's SHA-256 ({} there, {} in {})",
            short(&m.campaign_sha256),
            short(&campaign.sha256),
            campaign.source_name
        ));
    }
    if m.seed != campaign.seed {
        differs.push(format!(
            "the seed ({} there, {} here)",
            m.seed, campaign.seed
        ));
    }
    if m.samples != campaign.samples {
        differs.push(format!(
            "the number of scenarios ({} there, {} here)",
            m.samples, campaign.samples
        ));
    }
    if differs.is_empty() {
        return Ok(());
    }
    Err(RunError::Invalid(format!(
        "{} is a run of another campaign: {} differ{}; resume it with the campaign file, --seed and --samples it started with",
        out.display(),
        differs.join(", "),
        if differs.len() == 1 { "s" } else { "" }
    )))
}

/// The first 12 hex digits of a SHA-256, as messages show it.
pub fn short(sha: &str) -> &str {
    &sha[..sha.len().min(12)]
}

/// A new whole run's directory holds nothing but its lock.
fn ensure_empty(out: &Path) -> Result<(), RunError> {
    let entries = std::fs::read_dir(out).map_err(|e| io_error(Op::Read, out, &e))?;
    let other = entries.flatten().any(|e| e.file_name() != ".lock");
    if other {
        return Err(RunError::Invalid(format!(
            "{} already holds files; choose another --out or remove it (or add --resume to finish the run in it)",
            out.display()
        )));
    }
    Ok(())
}

/// A new shard joins a directory that holds only shards of the same campaign, seed, samples
/// and shard count.
fn check_sibling_shards(out: &Path, campaign: &Campaign, shard: Shard) -> Result<(), RunError> {
    if out.join("manifest.json").exists() {
        return Err(RunError::Invalid(format!(
            "{} holds a whole run, not shards; choose another --out",
            out.display()
        )));
    }
    for (path, m) in status::shard_manifests(out)? {
        check_same_run(&m, campaign, out)?;
        if m.shard.map(|s| s.count) != Some(shard.count) {
            return Err(RunError::Invalid(format!(
                "{} holds shards of a {}-way split ({}), not of {}; every shard of a run needs the same count",
                out.display(),
                m.shard.map_or(0, |s| s.count),
                path.display(),
                shard.count
            )));
        }
    }
    Ok(())
}

/// Runs `campaign` into `options.out` (or its shard), and merges the run once every part is
/// in.
pub fn run(
    campaign: &Campaign,
    options: &RunOptions,
    events: &dyn Events,
) -> Result<RunReport, RunError> {
    let started = std::time::Instant::now();
    let sampler = campaign
        .sampler()
        .map_err(|e| RunError::Invalid(format!("campaign.sampler: {e}")))?;
    let threads = options.threads.unwrap_or_else(rayon::current_num_threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| {
            let threads = crate::text::count(threads, "thread");
            RunError::Invalid(format!("cannot start {threads}: {e}"))
        })?;
    let mut writer = Writer::open(campaign, options, threads, events)?;
    let controllers = campaign.controllers.len();
    let todo = pieces(
        &writer.manifest.missing(),
        writer.manifest.part_scenarios.max(1),
    );
    let total: usize = todo.iter().map(|r| r.len()).sum::<usize>() * controllers;
    let progress = |runs| events.flown(runs, total as u64);
    let per_batch =
        (SCENARIOS_PER_THREAD * threads).div_ceil(writer.manifest.part_scenarios.max(1));
    let mut flown_runs = 0;
    for batch in todo.chunks(per_batch.max(1)) {
        if options.stopped() != 0 {
            break;
        }
        let indices: Vec<usize> = batch.iter().flat_map(Clone::clone).collect();
        let flown =
            pool.install(|| fly_scenarios(campaign, &sampler, &indices, &progress, options));
        let mut flown = flown.into_iter().peekable();
        // Each piece's complete scenarios, in runs of consecutive ones, become parts.
        for piece in batch {
            let mut run: Vec<(Scenario, Vec<RunResult>)> = Vec::new();
            for _ in piece.clone() {
                let (scenario, results) = flown.next().expect("a scenario of the batch");
                match results {
                    Some(r) => run.push((scenario, r)),
                    None if run.is_empty() => {}
                    None => {
                        flown_runs += run.len() * controllers;
                        writer.write_part(&std::mem::take(&mut run))?;
                    }
                }
            }
            if !run.is_empty() {
                flown_runs += run.len() * controllers;
                writer.write_part(&run)?;
            }
        }
    }
    let signal = options.stopped();
    if signal != 0 && !writer.manifest.missing().is_empty() {
        return Err(RunError::Interrupted {
            signal,
            kept: writer.manifest.runs_kept(),
            total: writer.manifest.runs_owned(),
        });
    }
    let merged = match options.shard {
        None => Some(merge::merge_whole(
            &writer.out,
            &mut writer.manifest,
            events,
        )?),
        Some(_) => {
            writer.manifest.status = STATUS_COMPLETE.into();
            writer.manifest.finished_utc = Some(utc_now());
            writer.save()?;
            merge::merge_if_last(&writer.out, events)?
        }
    };
    Ok(RunReport {
        out: writer.out.clone(),
        manifest: writer.manifest.clone(),
        flown: flown_runs,
        merged,
        elapsed_s: started.elapsed().as_secs_f64(),
    })
}

/// Reads a manifest file.
pub fn read_manifest_file(path: &Path) -> Result<Manifest, RunError> {
    let text = std::fs::read_to_string(path).map_err(|e| io_error(Op::Read, path, &e))?;
    serde_json::from_str(&text).map_err(|e| {
        RunError::Damaged(format!(
            "{} is not a manifest of this adaptmc: {e}",
            path.display()
        ))
    })
}

/// Reads a run directory's manifest.
pub fn read_manifest(dir: &Path) -> Result<Manifest, RunError> {
    let path = dir.join("manifest.json");
    if !path.exists() {
        return Err(RunError::Invalid(format!(
            "{} has no manifest.json: is it a run directory of `adaptmc run`?{}",
            dir.display(),
            if dir.join("shards").is_dir() {
                " It holds shards not yet merged: see `adaptmc status`."
            } else {
                ""
            }
        )));
    }
    read_manifest_file(&path)
}

/// Current UTC time, RFC 3339 to the millisecond.
pub fn utc_now() -> String {
    jiff::Timestamp::now()
        .strftime("%Y-%m-%dT%H:%M:%S%.3fZ")
        .to_string()
}

/// A run id from the current UTC time with milliseconds, `20261214T031500.250Z`.
pub fn new_run_id() -> String {
    jiff::Timestamp::now()
        .strftime("%Y%m%dT%H%M%S%.3fZ")
        .to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::single_range_in_vec_init)]
    fn pieces_start_where_an_uninterrupted_runs_parts_do() {
        assert_eq!(pieces(&[0..600], 256), vec![0..256, 256..512, 512..600]);
        assert_eq!(
            pieces(&[100..300, 520..530], 256),
            vec![100..256, 256..300, 520..530]
        );
        assert!(pieces(&[], 256).is_empty());
    }
}

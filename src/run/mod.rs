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
use crate::text;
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
    /// shard, holding only shards of the same run), or with `resume`, the interrupted run
    /// there, its parts verified and anything incomplete removed. A directory refused is
    /// refused before anything is written into it.
    fn open(
        campaign: &'c Campaign,
        options: &RunOptions,
        threads: usize,
        events: &dyn Events,
    ) -> Result<Self, RunError> {
        let out = options.out.clone();
        let create = |p: &Path| std::fs::create_dir_all(p).map_err(|e| io_error(Op::Create, p, &e));
        let whole = out.join("manifest.json");
        match options.shard {
            // A run is there: resumed, or refused below with what to do.
            None if whole.exists() => {}
            None => ensure_empty(&out)?,
            Some(shard) => check_shard_directory(&out, campaign, shard)?,
        }
        create(&out)?;
        let what = format!("run directory {}", out.display());
        let (manifest_file, lock, joining) = match options.shard {
            None => (whole, Lock::take(&out.join(".lock"), &what)?, None),
            Some(shard) => {
                // The run's lock while this shard checks the directory and joins it (writes
                // its manifest): the check and the joining are one step, so shards of two
                // different runs cannot both join one directory.
                let joining = Lock::wait(&out.join(".lock"), &what)?;
                create(&out.join("shards"))?;
                let lock = Lock::take(
                    &out.join(shard.lock_file()),
                    &format!("shard {shard} of {}", out.display()),
                )?;
                check_shard_directory(&out, campaign, shard)?;
                (out.join(shard.manifest_file()), lock, Some(joining))
            }
        };
        let existing = if manifest_file.exists() {
            Some(read_manifest_file(&manifest_file)?)
        } else {
            None
        };
        let manifest = match (existing, options.resume) {
            (Some(m), true) => {
                check_same_run(&m, campaign, &out, false)?;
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
                if options.shard.is_none() {
                    ensure_empty(&out)?;
                }
                new_manifest(campaign, options, threads)
            }
        };
        // Under the locks that guard them, no other writer's temporary files are live.
        dir::remove_temporaries(&out, &RUN_FILES)?;
        let name = manifest_file
            .file_name()
            .map(|n| n.to_string_lossy().into_owned());
        if let (Some(name), Some(shards)) = (name, manifest_file.parent()) {
            dir::remove_temporaries(shards, &[&name])?;
        }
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
        drop(joining);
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

    /// Writes the manifest with every part so far, and drops the log they were in.
    fn save(&mut self) -> Result<(), RunError> {
        self.manifest.parts.sort_by_key(|p| p.scenarios);
        let text = serde_json::to_string_pretty(&self.manifest).expect("a manifest serializes");
        dir::write_atomic(&self.manifest_file, text.as_bytes())?;
        remove_log(&self.manifest_file)
    }

    /// Records a part written: a line appended to the manifest's log and synced, constant
    /// work whatever the number of parts before it.
    fn record(&mut self, part: Part) -> Result<(), RunError> {
        let log = manifest::log_file(&self.manifest_file);
        let mut line = serde_json::to_string(&part).expect("a part serializes");
        line.push('\n');
        let appended = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log)
            .and_then(|mut f| {
                std::io::Write::write_all(&mut f, line.as_bytes())?;
                f.sync_data()
            });
        appended.map_err(|e| io_error(Op::Write, &log, &e))?;
        self.manifest.parts.push(part);
        Ok(())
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
        self.record(Part {
            file,
            scenarios: [first, end],
            rows,
            bytes,
            sha256,
        })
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

/// A resumed (or sibling) manifest must be of this campaign file, seed, sample count and
/// sampler.
fn check_same_run(
    m: &Manifest,
    campaign: &Campaign,
    out: &Path,
    joining: bool,
) -> Result<(), RunError> {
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
    if m.sampler != campaign.sampler.to_string() {
        differs.push(format!(
            "the sampler ({} there, {} here)",
            text::printable(&m.sampler),
            campaign.sampler
        ));
    }
    if differs.is_empty() {
        return Ok(());
    }
    let (what, fix) = if joining {
        (
            "holds shards of another run",
            "every shard of a run needs the campaign file, --seed and --samples of the others, or choose another --out",
        )
    } else {
        (
            "is a run of another campaign",
            "resume it with the campaign file, --seed and --samples it started with",
        )
    };
    Err(RunError::Invalid(format!(
        "{} {what}: {} differ{}; {fix}",
        out.display(),
        differs.join(", "),
        if differs.len() == 1 { "s" } else { "" }
    )))
}

/// The first 12 hex digits of a SHA-256, as messages show it.
pub fn short(sha: &str) -> &str {
    &sha[..sha.len().min(12)]
}

/// A new whole run's directory is missing or holds nothing but its lock.
fn ensure_empty(out: &Path) -> Result<(), RunError> {
    let entries = match std::fs::read_dir(out) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(()),
        other => other.map_err(|e| io_error(Op::Read, out, &e))?,
    };
    let other = entries.flatten().any(|e| e.file_name() != ".lock");
    if other {
        return Err(RunError::Invalid(format!(
            "{} already holds files; choose another --out or remove it (or add --resume to finish the run in it)",
            out.display()
        )));
    }
    Ok(())
}

/// The files a whole run's writer (or its merge) writes at the top of its directory.
pub(super) const RUN_FILES: [&str; 4] = [
    "manifest.json",
    "summary.parquet",
    "comparisons.parquet",
    "campaign.toml",
];

/// A shard joins (or goes on in) a directory that is missing, or holds only
/// shards of its run: the same campaign file, seed, samples and shard count, no whole run, no
/// file that is not a shard's, and no part in its scenarios that its manifest does not list.
fn check_shard_directory(out: &Path, campaign: &Campaign, shard: Shard) -> Result<(), RunError> {
    let Ok(entries) = std::fs::read_dir(out) else {
        return Ok(());
    };
    let d = out.display();
    let foreign = |what: String| {
        RunError::Invalid(format!(
            "{d} {what}; a shard joins only a directory of its run's shards: choose another --out"
        ))
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        match name.as_str() {
            "manifest.json" => {
                return Err(foreign(
                    "holds a whole run (manifest.json), not shards".into(),
                ));
            }
            ".lock" | "campaign.toml" | "shards" | "runs" => {}
            // What a writer or merge killed at the top of the directory left: removed under
            // the run's lock.
            _ if RUN_FILES
                .iter()
                .any(|f| name.starts_with(&format!(".{f}.")) && name.ends_with(".tmp")) => {}
            other => {
                return Err(foreign(format!(
                    "holds {:?}, which is not a file of a sharded run",
                    text::printable(other).as_ref()
                )));
            }
        }
    }
    let toml = out.join("campaign.toml");
    if toml.exists() {
        let text = dir::read_text(&toml).map_err(|e| io_error(Op::Read, &toml, &e))?;
        if dir::hex(&<sha2::Sha256 as sha2::Digest>::digest(text.as_bytes())) != campaign.sha256 {
            return Err(foreign(format!(
                "holds shards of another campaign file (its campaign.toml is not {})",
                campaign.source_name
            )));
        }
    }
    let mut own_manifest = false;
    for (path, m) in status::shard_manifests(out)? {
        check_same_run(&m, campaign, out, m.shard != Some(shard))?;
        if m.shard.map(|s| s.count) != Some(shard.count) {
            return Err(RunError::Invalid(format!(
                "{d} holds shards of a {}-way split ({}), not of {}; every shard of a run needs the same count",
                m.shard.map_or(0, |s| s.count),
                path.display(),
                shard.count
            )));
        }
        own_manifest |= m.shard == Some(shard);
    }
    if own_manifest {
        // The shard started here before: `--resume` goes on with it (its leftovers, a part a
        // kill left unrecorded, are its own to remove), and without it the run is refused.
        return Ok(());
    }
    let mine = shard.scenarios(campaign.samples);
    let runs = out.join("runs");
    let Ok(entries) = std::fs::read_dir(&runs) else {
        return Ok(());
    };
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let ours = match status::part_range(&name) {
            Some([a, b]) => a < mine.end && b > mine.start,
            None => {
                return Err(foreign(format!(
                    "holds runs/{:?}, which is not a part of the runs table",
                    text::printable(&name).as_ref()
                )));
            }
        };
        if ours {
            return Err(foreign(format!(
                "holds runs/{name} in the scenarios of shard {shard}, which has not started there"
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

/// Reads a manifest file, with the parts its writer logged since it was written, and checks
/// it ([`Manifest::problem`]).
pub fn read_manifest_file(path: &Path) -> Result<Manifest, RunError> {
    let text = dir::read_text(path).map_err(|e| io_error(Op::Read, path, &e))?;
    let mut manifest: Manifest = serde_json::from_str(&text).map_err(|e| {
        RunError::Damaged(format!(
            "{} is not a manifest of this adaptmc: {e}",
            path.display()
        ))
    })?;
    let log = manifest::log_file(path);
    match dir::read_text(&log) {
        Ok(text) => {
            let known: std::collections::HashSet<Part> = manifest.parts.iter().cloned().collect();
            // The text after the last newline is empty, or a line a kill cut short: its part
            // was never recorded, and flies again.
            let complete = text.rsplit_once('\n').map_or("", |(lines, _)| lines);
            for (k, line) in complete.lines().enumerate() {
                let part: Part = serde_json::from_str(line).map_err(|e| {
                    RunError::Damaged(format!(
                        "{} line {}: not a part of this adaptmc: {e}",
                        log.display(),
                        k + 1
                    ))
                })?;
                if !known.contains(&part) {
                    manifest.parts.push(part);
                }
            }
        }
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(io_error(Op::Read, &log, &e)),
    }
    manifest.parts.sort_by_key(|p| p.scenarios);
    if let Some(problem) = manifest.problem() {
        return Err(RunError::Damaged(format!(
            "{}: {problem}; adaptmc did not write it so: fly the run again into a new --out",
            path.display()
        )));
    }
    Ok(manifest)
}

/// Removes the log of the manifest at `manifest_file` once the manifest holds its parts.
pub fn remove_log(manifest_file: &Path) -> Result<(), RunError> {
    let log = manifest::log_file(manifest_file);
    match std::fs::remove_file(&log) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(io_error(Op::Write, &log, &e)),
        _ => Ok(()),
    }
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
    fn a_part_costs_a_line_of_the_log_not_a_rewrite_of_the_manifest() {
        let dir = tempfile::tempdir().unwrap();
        let text = "[campaign]\nname = \"log\"\nsamples = 2000\nseed = 1\n\n[[controller]]\npreset = \"mrac\"\n";
        let campaign = Campaign::from_toml("log.toml", text).unwrap();
        let options = RunOptions::new(dir.path().join("run"), "r".into());
        let mut writer = Writer::open(&campaign, &options, 1, &Silent).unwrap();
        let file = writer.manifest_file.clone();
        let before = std::fs::read(&file).unwrap();
        let part = |k: usize| Part {
            file: Part::file_for(k, k + 1),
            scenarios: [k, k + 1],
            rows: 1,
            bytes: 0,
            sha256: String::new(),
        };
        for k in 0..1000 {
            writer.record(part(k)).unwrap();
        }
        assert_eq!(
            std::fs::read(&file).unwrap(),
            before,
            "the manifest was rewritten"
        );
        let log = manifest::log_file(&file);
        let lines = std::fs::read_to_string(&log).unwrap();
        assert_eq!(lines.lines().count(), 1000);
        assert_eq!(read_manifest_file(&file).unwrap().parts.len(), 1000);
        // A line a kill cut short records nothing; the lines before it stand.
        let mut f = std::fs::OpenOptions::new().append(true).open(&log).unwrap();
        std::io::Write::write_all(&mut f, b"{\"file\": \"runs/par").unwrap();
        let read = read_manifest_file(&file).unwrap();
        assert_eq!(read.parts, (0..1000).map(part).collect::<Vec<_>>());
        // Saved, the manifest holds every part and the log is gone.
        writer.save().unwrap();
        assert!(!log.exists());
        assert_eq!(read_manifest_file(&file).unwrap().parts.len(), 1000);
    }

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

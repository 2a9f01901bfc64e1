//! The campaign runner: flies every scenario with every controller in parallel (rayon) and
//! streams the rows to Parquet in row groups, in scenario order, so memory stays flat and the
//! output does not depend on the thread count.

pub mod manifest;
mod progress;

pub use manifest::Manifest;
pub use progress::Mode as ProgressMode;

use std::path::{Path, PathBuf};

use rayon::prelude::*;

use crate::campaign::{Campaign, Scenario};
use crate::metrics::{RunMetrics, measure, measure_all_on};
use crate::sim::kernel::Isa;
use crate::sim::{Flight, Observer};
use crate::summary::{Accumulator, ControllerSummary, PairComparison, compare_pairs};
use crate::table::TableError;
use crate::table::runs::{Row, RunsWriter};
use manifest::{STATUS_COMPLETE, STATUS_PARTIAL};

/// Errors of a campaign run.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error("{path}: {message}")]
    Output { path: String, message: String },
    #[error(transparent)]
    Table(#[from] TableError),
    #[error("{0}")]
    Invalid(String),
}

/// How a run is carried out.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// The run directory; it must not exist yet, or be empty.
    pub out: PathBuf,
    pub run_id: String,
    /// Worker threads; all cores when `None`.
    pub threads: Option<usize>,
    pub progress: ProgressMode,
}

/// What a finished run reports.
#[derive(Clone, Debug)]
pub struct RunReport {
    pub out: PathBuf,
    pub manifest: Manifest,
    pub summaries: Vec<ControllerSummary>,
    pub comparisons: Vec<PairComparison>,
    pub elapsed_s: f64,
}

/// File of the runs table inside the run directory.
pub const RUNS_FILE: &str = "runs/part-00000.parquet";

/// Scenarios flown between two row groups, per worker thread.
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

/// Flies every controller on `scenarios`: each controller's flights in blocks of the kernel's
/// width, the blocks in parallel. Results come in scenario-major order.
fn fly_chunk(
    campaign: &Campaign,
    scenarios: &[Scenario],
    progress: &progress::Progress,
) -> Vec<RunResult> {
    let isa = Isa::preferred();
    let width = isa.width();
    let controllers = campaign.controllers.len();
    let blocks: Vec<(usize, usize)> = (0..controllers)
        .flat_map(|c| (0..scenarios.len()).step_by(width).map(move |b| (c, b)))
        .collect();
    let flown: Vec<Vec<RunResult>> = blocks
        .par_iter()
        .map(|&(c, first)| {
            let end = (first + width).min(scenarios.len());
            let flights: Vec<Flight> = scenarios[first..end]
                .iter()
                .map(|s| campaign.flight(s, c))
                .collect();
            let metrics = measure_all_on(isa, &flights, &campaign.sim);
            let runs = judge(campaign, &flights, metrics);
            progress.advance(runs.len() as u64);
            runs
        })
        .collect();
    let mut grid: Vec<Option<RunResult>> = vec![None; scenarios.len() * controllers];
    for (&(c, first), runs) in blocks.iter().zip(flown) {
        for (k, run) in runs.into_iter().enumerate() {
            grid[(first + k) * controllers + c] = Some(run);
        }
    }
    grid.into_iter()
        .map(|r| r.expect("every run flown"))
        .collect()
}

/// Runs `campaign` into `options.out`.
pub fn run(campaign: &Campaign, options: &RunOptions) -> Result<RunReport, RunError> {
    let started = std::time::Instant::now();
    let sampler = campaign
        .sampler()
        .map_err(|e| RunError::Invalid(format!("campaign.sampler: {e}")))?;
    let threads = options.threads.unwrap_or_else(rayon::current_num_threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| RunError::Invalid(format!("cannot start {threads} threads: {e}")))?;
    let out = &options.out;
    prepare_dir(out)?;
    let mut manifest = Manifest {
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
        runs_files: vec![RUNS_FILE.into()],
    };
    write_file(&out.join("campaign.toml"), campaign.source.as_bytes())?;
    write_manifest(out, &manifest)?;

    let metadata = manifest.parquet_metadata(&campaign.source);
    let partial = out.join(format!("{RUNS_FILE}.partial"));
    let mut writer = RunsWriter::create(&partial, metadata.clone())?;
    let mut accumulators = vec![Accumulator::default(); campaign.controllers.len()];
    let progress = progress::Progress::new(options.progress, campaign.runs() as u64);
    let chunk = SCENARIOS_PER_THREAD * threads;
    let controllers = campaign.controllers.len();
    for first in (0..campaign.samples).step_by(chunk) {
        let last = (first + chunk).min(campaign.samples);
        let flown: Vec<(Scenario, Vec<RunResult>)> = pool.install(|| {
            let scenarios: Vec<Scenario> = (first..last)
                .into_par_iter()
                .map(|i| campaign.scenario(&sampler, i))
                .collect();
            let runs = fly_chunk(campaign, &scenarios, &progress);
            let mut runs = runs.into_iter();
            scenarios
                .into_iter()
                .map(|s| (s, runs.by_ref().take(controllers).collect()))
                .collect()
        });
        let mut rows = Vec::with_capacity(flown.len() * controllers);
        for (scenario, results) in &flown {
            for (c, result) in results.iter().enumerate() {
                accumulators[c].add(result);
                rows.push(Row {
                    campaign: &campaign.name,
                    run_id: &options.run_id,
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
        writer.write(&rows)?;
    }
    writer.close()?;
    progress.finish();
    std::fs::rename(&partial, out.join(RUNS_FILE)).map_err(|e| RunError::Output {
        path: partial.display().to_string(),
        message: e.to_string(),
    })?;

    let summaries: Vec<ControllerSummary> = accumulators
        .iter()
        .zip(&campaign.controllers)
        .map(|(a, c)| a.finish(&c.name, campaign.confidence))
        .collect();
    let batch = crate::table::summary::batch(&campaign.name, &options.run_id, &summaries)?;
    let bytes = crate::table::summary::to_parquet(&batch, metadata.clone())?;
    write_file(&out.join("summary.parquet"), &bytes)?;
    let names: Vec<String> = campaign
        .controllers
        .iter()
        .map(|c| c.name.clone())
        .collect();
    let comparisons = compare_pairs(&names, &accumulators);
    let batch = crate::table::summary::comparisons_batch(&comparisons)?;
    let bytes = crate::table::summary::to_parquet(&batch, metadata)?;
    write_file(&out.join("comparisons.parquet"), &bytes)?;
    manifest.finished_utc = Some(utc_now());
    manifest.status = STATUS_COMPLETE.into();
    write_manifest(out, &manifest)?;
    Ok(RunReport {
        out: out.clone(),
        manifest,
        summaries,
        comparisons,
        elapsed_s: started.elapsed().as_secs_f64(),
    })
}

/// Creates the run directory and its `runs/`; an existing non-empty directory is an error, so
/// a run never mixes its files with another's.
fn prepare_dir(out: &Path) -> Result<(), RunError> {
    let err = |message: String| RunError::Output {
        path: out.display().to_string(),
        message,
    };
    if out.exists() {
        let empty = std::fs::read_dir(out)
            .map_err(|e| err(e.to_string()))?
            .next()
            .is_none();
        if !empty {
            return Err(err(
                "already holds files; choose another --out or remove it".into(),
            ));
        }
    }
    std::fs::create_dir_all(out.join("runs")).map_err(|e| err(format!("cannot create: {e}")))
}

fn write_file(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    std::fs::write(path, bytes).map_err(|e| RunError::Output {
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

/// Writes the manifest atomically (a temporary file renamed over it).
pub fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<(), RunError> {
    let text = serde_json::to_string_pretty(manifest).expect("a manifest serializes");
    let tmp = dir.join("manifest.json.tmp");
    write_file(&tmp, text.as_bytes())?;
    std::fs::rename(&tmp, dir.join("manifest.json")).map_err(|e| RunError::Output {
        path: dir.display().to_string(),
        message: e.to_string(),
    })
}

/// Reads a run directory's manifest.
pub fn read_manifest(dir: &Path) -> Result<Manifest, RunError> {
    let path = dir.join("manifest.json");
    let text = std::fs::read_to_string(&path).map_err(|e| RunError::Output {
        path: path.display().to_string(),
        message: format!("{e}; is this a run directory of `adaptmc run`?"),
    })?;
    serde_json::from_str(&text).map_err(|e| RunError::Output {
        path: path.display().to_string(),
        message: format!("not a valid manifest: {e}"),
    })
}

/// Current UTC time, RFC 3339 to the millisecond.
pub fn utc_now() -> String {
    jiff::Timestamp::now()
        .strftime("%Y-%m-%dT%H:%M:%S%.3fZ")
        .to_string()
}

/// A run id from the current UTC time with milliseconds, `20261214T031500.250Z`, so that two
/// runs in one second differ.
pub fn new_run_id() -> String {
    jiff::Timestamp::now()
        .strftime("%Y%m%dT%H%M%S%.3fZ")
        .to_string()
}

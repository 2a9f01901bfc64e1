//! Command-line definitions (clap) and nothing else: values are checked here only for their
//! form (a finite number, a known name); `app` resolves them into settings.

use std::path::{Path, PathBuf};

use clap::builder::TypedValueParser;
use clap::{Args, Parser, Subcommand};

use adaptmc::law::{GAIN_KINDS, PRESETS, law_names, law_params};
use adaptmc::sim::Integrator;

/// Batch Monte Carlo robustness analysis of adaptive flight-control laws (MRAC and the optimal
/// control modification with covariance-adjusted or normalized adaptive gains).
#[derive(Debug, Parser)]
#[command(name = "adaptmc", version, about, long_about = None, after_help = crate::app::EXIT_CODES)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Run a campaign: sample its scenarios, fly every controller on each in parallel, and
    /// write the runs and summary tables (Parquet) to a run directory.
    Run(RunArgs),
    /// Say whether a run directory is complete, partial (which scenarios are missing) or
    /// sharded (which shards are missing), verifying every part's checksum: exit 0 complete and
    /// intact, 1 incomplete, 2 damaged.
    Status {
        /// A run directory written by `adaptmc run` (or `results/<campaign>/latest`).
        #[arg(value_parser = run_dir)]
        dir: PathBuf,
    },
    /// Write the summary and comparisons of a run whose shards are all complete (the last
    /// shard to finish does this itself), reading the parts' columns from disk.
    Merge {
        /// A run directory written by `adaptmc run --shard`.
        #[arg(value_parser = run_dir)]
        dir: PathBuf,
    },
    /// Check a campaign file without running it.
    Validate {
        /// The campaign file (TOML).
        file: PathBuf,
    },
    /// Fly one row of a finished run again, exactly, and compare it with the stored row.
    Replay(ReplayArgs),
    /// List the columns of the runs table with their units and meaning.
    Columns,
    /// Check a run against acceptance rules: PASS, FAIL or INCONCLUSIVE for each, exit code
    /// 0 when all pass, 1 when any fails or is inconclusive, 2 on error.
    Gate(GateArgs),
    /// How many runs demonstrate a failure rate below a limit at a confidence.
    Plan(PlanArgs),
    /// Run every campaign marked `nightly = true`, gate each against its rules and its
    /// baseline (the latest earlier night of the same campaign file and samples), write each
    /// campaign's HTML report beside its results (report.html, linking the baseline night's),
    /// and write the night's JUnit file. A campaign that does not load or run is an ERROR and the others
    /// still run. Exit code 0 when all pass, 1 when a rule fails or is inconclusive, 2 when a
    /// campaign is an ERROR.
    Nightly(NightlyArgs),
    /// Look at a stored run without flying it again: its summary, failure reasons, paired
    /// comparisons, gate verdicts (if gated) and worst scenarios with their replay commands.
    Show(ShowArgs),
    /// Fly one closed loop and print its metrics.
    Simulate(SimulateArgs),
    /// Time-delay margins of one controller: analytic, Γ → ∞ limit, and by simulation.
    Margin(MarginArgs),
    /// Reproduce a result of the paper.
    Reproduce(ReproduceArgs),
    /// Draw the paper's Figures 1 to 9 from adaptmc's own flights at td = 50 ms: the pitch-rate
    /// responses of its six controllers and the adaptive gain Γ(t) of the two covariance
    /// updates and the normalization, each as PNG and SVG.
    Figures(FiguresArgs),
    /// Write one self-contained HTML report of a run (inline SVG, nothing fetched): failure
    /// rates with their confidence intervals, CDFs of tracking error and delay margin, a
    /// robustness map per controller, paired comparisons, gate verdicts, the worst scenarios
    /// with their traces and replay commands, the campaign file and provenance.
    Report(ReportArgs),
    /// Time the simulator: run-steps per second of the batched kernel on all threads and on
    /// one, and of the same loop on blocks of one lane, on one controller at one delay (40 s at
    /// 1 ms, RK4, every metric of the runs table).
    Bench(BenchArgs),
}

#[derive(Debug, Args)]
pub struct BenchArgs {
    /// Controller preset to fly.
    #[arg(long, default_value = "ocm-cov", value_parser = clap::builder::PossibleValuesParser::new(PRESETS.map(|(n, _)| n)))]
    pub controller: String,
    /// Input time delay of every run (ms).
    #[arg(long, default_value_t = 50.0, value_parser = non_negative, allow_negative_numbers = true)]
    pub delay_ms: f64,
    /// Runs flown by the kernel (blocks of one lane fly a sixteenth, at least 8).
    #[arg(long, default_value_t = 512, value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
    pub runs: u64,
    #[command(flatten)]
    pub threads: Threads,
    /// Timings taken of each; the best is reported.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u64).range(1..=100))]
    pub repeat: u64,
    /// Instruction set of the kernel: avx512 (8 lanes), avx2 (4) or portable (2) [default: the
    /// widest the machine has, as campaigns use; ADAPTMC_ISA narrows it for every command].
    #[arg(long)]
    pub isa: Option<String>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct RunArgs {
    /// The campaign file (TOML), for example campaigns/smoke.toml.
    pub file: PathBuf,
    /// Run directory [default: results/<campaign>/<UTC time stamp>].
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Override the campaign's seed.
    #[arg(long)]
    pub seed: Option<u64>,
    #[command(flatten)]
    pub fly: FlyArgs,
    /// Finish the run in --out that was interrupted (a signal, a full disk, a kill): checks
    /// that the campaign file, seed and samples are the ones it started with, verifies its
    /// parts and flies only the missing scenarios.
    #[arg(long, requires = "out")]
    pub resume: bool,
    /// Fly only shard K of N (0 <= K < N) of the scenarios into --out, which every shard
    /// shares; the last shard to finish merges the run. Without the flag, the shard comes
    /// from SLURM_ARRAY_TASK_ID (less SLURM_ARRAY_TASK_MIN) of SLURM_ARRAY_TASK_COUNT, or from
    /// Kubernetes' JOB_COMPLETION_INDEX of ADAPTMC_SHARD_COUNT, when they are set.
    #[arg(long, value_name = "K/N", value_parser = parse_shard)]
    pub shard: Option<(u64, u64)>,
}

/// A file name ending in .png or .svg.
fn plot_file(text: &str) -> Result<PathBuf, String> {
    match Path::new(text).extension().and_then(|e| e.to_str()) {
        Some("png" | "svg") => Ok(PathBuf::from(text)),
        _ => Err(format!("{text:?}: give a plot file ending in .png or .svg")),
    }
}

/// A link: a relative path, or an http(s) URL; no other scheme (`javascript:`, `file:`, `data:`).
fn parse_href(text: &str) -> Result<String, String> {
    let scheme = text
        .split_once(':')
        .map(|(s, _)| s)
        .filter(|s| !s.contains(['/', '?', '#']));
    match scheme {
        Some(s) if !["http", "https"].contains(&s.to_ascii_lowercase().as_str()) => Err(format!(
            "{text:?}: give a path relative to the report (../2026-12-20/report.html) or an http(s) URL, not a {s}: link"
        )),
        _ if text.chars().any(char::is_control) => {
            Err(format!("{text:?}: a link holds no control characters"))
        }
        _ => Ok(text.to_string()),
    }
}

/// `K/N` with 0 <= K < N.
fn parse_shard(text: &str) -> Result<(u64, u64), String> {
    let bad = || format!("{text:?}: give the shard as K/N with 0 <= K < N, like 0/4");
    let (k, n) = text.split_once('/').ok_or_else(bad)?;
    let (k, n): (u64, u64) = (
        k.trim().parse().map_err(|_| bad())?,
        n.trim().parse().map_err(|_| bad())?,
    );
    if n == 0 || k >= n {
        return Err(bad());
    }
    Ok((k, n))
}

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A run directory written by `adaptmc run` (or `results/<campaign>/latest`).
    #[arg(value_parser = run_dir)]
    pub dir: PathBuf,
    /// Scenario index of the row.
    #[arg(long)]
    pub scenario: u64,
    /// Controller name of the row.
    #[arg(long)]
    pub controller: String,
    #[command(flatten)]
    pub files: TraceArgs,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct GateArgs {
    /// A run directory written by `adaptmc run` (or `results/<campaign>/latest`).
    #[arg(value_parser = run_dir)]
    pub dir: PathBuf,
    /// Rules file with [[gate]] tables [default: the run's campaign file's [[gate]] tables].
    #[arg(long, value_name = "FILE")]
    pub rules: Option<PathBuf>,
    /// Baseline run directory for `no_regression_vs` rules: a complete earlier run of the same
    /// campaign file and sample count. Without one, regression rules are SKIP.
    #[arg(long, value_name = "DIR", value_parser = run_dir)]
    pub baseline: Option<PathBuf>,
    /// Compare with a baseline of another campaign, campaign file or sample count (a warning
    /// names what differs) instead of refusing it.
    #[arg(long, requires = "baseline")]
    pub allow_foreign_baseline: bool,
    /// Make a missing --baseline an error when a rule checks regressions, instead of SKIP.
    #[arg(long)]
    pub require_baseline: bool,
    /// Decide failure-rate and regression rules with anytime-valid bounds, right however often
    /// the runs were looked at while they were flown (a run stopped once its gates were
    /// decided); quantile rules keep their fixed-n bounds.
    #[arg(long)]
    pub sequential: bool,
    /// Print JSON instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write JUnit XML to FILE as well.
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct FiguresArgs {
    /// Directory the figures are written to (created if missing).
    #[arg(long, value_name = "DIR", default_value = "figures")]
    pub out: PathBuf,
}

#[derive(Debug, Args)]
pub struct ReportArgs {
    /// A run directory written by `adaptmc run` (or `results/<campaign>/latest`).
    #[arg(value_parser = run_dir)]
    pub dir: PathBuf,
    /// The HTML file [default: <DIR>/report.html].
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// The two scenario parameters of the robustness map, as X,Y: runs-table columns such as
    /// delay_ms, theta_star_scale, step_rad [default: delay_ms,theta_star_scale].
    #[arg(long, value_name = "X,Y")]
    pub map: Option<String>,
    /// Metric the worst scenarios are ranked by (largest first; smallest first for
    /// delay_margin_ms and t_end_s).
    #[arg(long, default_value = "ise_theta")]
    pub worst_by: String,
    /// How many worst scenarios to show with their traces.
    #[arg(long, default_value_t = 3)]
    pub worst: usize,
    /// The previous night's report, linked from this one (a path relative to the report).
    #[arg(long, value_name = "HREF", value_parser = parse_href)]
    pub previous: Option<String>,
}

#[derive(Debug, Args)]
pub struct ShowArgs {
    /// A run directory written by `adaptmc run` (or `results/<campaign>/latest`).
    #[arg(value_parser = run_dir)]
    pub dir: PathBuf,
    /// Metric the worst scenarios are ranked by (largest first; smallest first for
    /// delay_margin_ms and t_end_s).
    #[arg(long, default_value = "ise_theta")]
    pub worst_by: String,
    /// How many worst scenarios to list.
    #[arg(long, default_value_t = 10)]
    pub worst: usize,
    /// Print JSON instead of tables.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct PlanArgs {
    /// The failure rate to demonstrate (upper bound), like 0.01.
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub max_rate: f64,
    /// One-sided confidence, like 0.9.
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub confidence: f64,
    /// Failures allowed among the runs.
    #[arg(long, default_value_t = 0)]
    pub allowed_failures: u64,
    /// A true failure rate to plan for: the expected runs to a decision when the gate is
    /// decided as the runs come in (`gate --sequential`), and its chances of PASS and FAIL.
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub rate: Option<f64>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, Args)]
pub struct NightlyArgs {
    /// Directory of campaign files.
    #[arg(long, default_value = "campaigns", value_name = "DIR")]
    pub campaigns: PathBuf,
    /// Root of the run directories: each night writes <results>/<campaign>/<date>/.
    #[arg(long, default_value = "results", value_name = "DIR")]
    pub results: PathBuf,
    /// JUnit XML file [default: <results>/nightly-<date>.xml, or nightly-<date>-2.xml, ... when
    /// an earlier run that date wrote one].
    #[arg(long, value_name = "FILE")]
    pub junit: Option<PathBuf>,
    /// The night's date, YYYY-MM-DD [default: today, UTC].
    #[arg(long)]
    pub date: Option<String>,
    /// Only this campaign (its name); repeat for several [default: every nightly campaign].
    #[arg(long, value_name = "NAME")]
    pub only: Vec<String>,
    #[command(flatten)]
    pub fly: FlyArgs,
}

/// How campaigns fly, for `run` and `nightly`.
#[derive(Debug, Clone, Args)]
pub struct FlyArgs {
    /// Scenarios to fly instead of the campaign's own `samples` (nightly: of every campaign, a
    /// quick night, whose baseline is an earlier night that flew as many, or else the latest
    /// one, with a warning).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    pub samples: Option<u64>,
    #[command(flatten)]
    pub threads: Threads,
    /// No progress bar or lines (run: print nothing but errors; nightly: only the summaries).
    #[arg(long)]
    pub quiet: bool,
}

/// Worker threads.
#[derive(Debug, Clone, Copy, Args)]
pub struct Threads {
    /// Worker threads, at most the CPUs this process may use [default: all of them].
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
    threads: Option<u64>,
}

impl Threads {
    /// The count asked for, at most this machine's CPUs; `None` for all of them.
    pub fn get(self) -> anyhow::Result<Option<usize>> {
        let Some(asked) = self.threads else {
            return Ok(None);
        };
        let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
        let asked = usize::try_from(asked).unwrap_or(usize::MAX);
        if asked > cpus {
            anyhow::bail!(
                "--threads {asked} is more than the {} this process may use: more threads than CPUs only slow a run down; give at most {cpus}, or leave --threads out for all of them",
                adaptmc::text::count(cpus, "CPU")
            );
        }
        Ok(Some(asked))
    }
}

/// The controller: a preset, optionally with parameters changed.
#[derive(Debug, Clone, Args)]
pub struct ControllerArgs {
    /// Controller preset (the paper's six configurations).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(PRESETS.map(|(n, _)| n)))]
    pub controller: String,
    /// Replace the preset's adaptive law.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(law_names()))]
    pub law: Option<String>,
    /// Replace the preset's gain adjustment (covariance: eq. 12; normalization: eqs. 41-42).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(GAIN_KINDS))]
    pub gain: Option<String>,
    /// Initial adaptive gain: Γ(0) = GAMMA·I.
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub gamma: Option<f64>,
    #[command(flatten)]
    pub law_params: LawParams,
    /// Covariance update weight η (eq. 12).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub eta: Option<f64>,
    /// Covariance forgetting factor β (eq. 12).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub beta: Option<f64>,
    /// Normalization weight R = NORM_R·I (eqs. 41-42; with the covariance gain, eq. 39).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub norm_r: Option<f64>,
    /// Projection bound R0 on the Frobenius norm of Γ (eq. 38, covariance gain): Γ holds while
    /// ‖Γ‖_F ≥ R0 and the update would raise it. Γ(0) = γ I has ‖Γ‖_F = γ √3 on the paper's
    /// aircraft (3000 I: 5196.2), and must be inside the bound, as must Γc.
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub projection_r0: Option<f64>,
    /// Reset Γ to Γc when ‖e‖ rises above this (eq. 40, covariance gain).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub reset_threshold: Option<f64>,
    /// Reset gain Γc = GAMMA_C·I (default Γ(0)).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub gamma_c: Option<f64>,
}

/// The laws' parameters as flags: a `--NAME` for every parameter of every law in
/// [`adaptmc::law::LAWS`], made from the laws' own parameter lists.
#[derive(Debug, Clone, Default)]
pub struct LawParams(pub Vec<(&'static str, f64)>);

impl clap::FromArgMatches for LawParams {
    fn from_arg_matches(matches: &clap::ArgMatches) -> Result<Self, clap::Error> {
        Ok(LawParams(
            law_params()
                .into_iter()
                .filter_map(|(p, _)| matches.get_one::<f64>(p.name).map(|v| (p.name, *v)))
                .collect(),
        ))
    }

    fn update_from_arg_matches(&mut self, matches: &clap::ArgMatches) -> Result<(), clap::Error> {
        *self = Self::from_arg_matches(matches)?;
        Ok(())
    }
}

impl Args for LawParams {
    fn augment_args(cmd: clap::Command) -> clap::Command {
        law_params().into_iter().fold(cmd, |cmd, (p, laws)| {
            cmd.arg(
                clap::Arg::new(p.name)
                    .long(p.name.replace('_', "-"))
                    .value_name(p.name.to_uppercase())
                    .value_parser(finite)
                    .allow_negative_numbers(true)
                    .help(format!("{} ({} law)", p.help, laws.join(", "))),
            )
        })
    }

    fn augment_args_for_update(cmd: clap::Command) -> clap::Command {
        Self::augment_args(cmd)
    }
}

/// The plant: the paper's aircraft with its uncertainty scaled.
#[derive(Debug, Clone, Args)]
pub struct PlantArgs {
    /// Multiplies the paper's uncertainty Θ* = [0.4, 0, -0.3071].
    #[arg(long, default_value_t = 1.0, value_parser = finite, allow_negative_numbers = true)]
    pub theta_star_scale: f64,
    /// Pitch-attitude step command amplitude (rad), applied at t = 0.
    #[arg(long, default_value_t = 0.1, value_parser = finite, allow_negative_numbers = true)]
    pub step_rad: f64,
    /// Sensor noise on the state the controller sees: one standard deviation a state
    /// (alpha, theta, q), like 0.0005,0.0005,0.001 (the nightly campaign's).
    #[arg(long, value_delimiter = ',', value_parser = finite, allow_negative_numbers = true, value_name = "STD,STD,STD")]
    pub noise_std: Option<Vec<f64>>,
    /// Seed of the sensor noise.
    #[arg(long, default_value_t = 1, requires = "noise_std")]
    pub noise_seed: u64,
}

/// How runs are integrated.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// Run length (s).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub duration_s: Option<f64>,
    /// Fixed integration step (s).
    #[arg(long, default_value_t = 0.001, value_parser = finite, allow_negative_numbers = true)]
    pub dt_s: f64,
    /// Fixed-step integrator.
    #[arg(long, default_value = "rk4", value_parser = clap::builder::PossibleValuesParser::new(Integrator::NAMES).map(|s| s.parse::<Integrator>().expect("listed")))]
    pub integrator: Integrator,
    /// Most sub-steps a step may be split into when the adaptive law is too stiff for dt (1:
    /// never split); beyond it the run stops as integrator_limit, with the dt it needs.
    #[arg(long, default_value_t = adaptmc::sim::SimConfig::MAX_SUBSTEPS, value_parser = clap::value_parser!(u32).range(1..))]
    pub max_substeps: u32,
    /// Longest an undecided run may fly (s): it flies again for twice as long, and so on up to
    /// this, until its verdict is decided. Default 4 times the duration; the duration itself
    /// never extends a run.
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub extend_until_decided_s: Option<f64>,
}

#[derive(Debug, Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub controller: ControllerArgs,
    #[command(flatten)]
    pub plant: PlantArgs,
    #[command(flatten)]
    pub sim: SimArgs,
    /// Input time delay td (ms).
    #[arg(long, default_value_t = 0.0, value_parser = non_negative, allow_negative_numbers = true)]
    pub delay_ms: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    #[command(flatten)]
    pub files: TraceArgs,
}

/// The files of one flight, for `simulate` and `replay`.
#[derive(Debug, Args)]
pub struct TraceArgs {
    /// Write the time history (t, x, xm, r, u, Θ, Γ) to FILE: .csv or .parquet.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
    /// Draw the run to FILE (.png or .svg): q, θ against θm, u and Γ, with the uncertainty's
    /// onset and changes, gain resets and the verdict's window marked.
    #[arg(long, value_name = "FILE", value_parser = plot_file)]
    pub plot: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct MarginArgs {
    #[command(flatten)]
    pub controller: ControllerArgs,
    #[command(flatten)]
    pub plant: PlantArgs,
    #[command(flatten)]
    pub sim: SimArgs,
    #[command(flatten)]
    pub search: SearchArgs,
    /// Skip the search by simulation (analytic margins only).
    #[arg(long)]
    pub no_search: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Settings of the margin search by simulation.
#[derive(Debug, Clone, Args)]
pub struct SearchArgs {
    /// Largest delay tried (ms).
    #[arg(long, default_value_t = 700.0, value_parser = positive, allow_negative_numbers = true)]
    pub max_ms: f64,
    /// Spacing of the first scan over delays (ms).
    #[arg(long, default_value_t = 10.0, value_parser = positive, allow_negative_numbers = true)]
    pub grid_ms: f64,
    /// Bisection stops when the bracket is narrower than this (ms).
    #[arg(long, default_value_t = 1.0, value_parser = positive, allow_negative_numbers = true)]
    pub resolution_ms: f64,
}

#[derive(Debug, Args)]
pub struct ReproduceArgs {
    #[command(subcommand)]
    pub what: Reproduce,
}

#[derive(Debug, Subcommand)]
pub enum Reproduce {
    /// Table 1: time-delay margins of the six controllers, beside the paper's.
    Table1 {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

/// A run directory, with `results/<campaign>/latest` read as the run it names.
fn run_dir(s: &str) -> Result<PathBuf, String> {
    adaptmc::run::dir::resolve_latest(std::path::Path::new(s))
}

fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("'{s}' is not finite; give a finite number"))
    }
}

fn non_negative(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} is negative; give a number >= 0"))
    }
}

fn positive(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not positive; give a number > 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn numbers_must_be_finite() {
        assert!(finite("NaN").is_err());
        assert!(finite("inf").is_err());
        assert!(non_negative("-1").is_err());
        assert!(positive("0").is_err());
        assert_eq!(positive("0.5"), Ok(0.5));
    }
}

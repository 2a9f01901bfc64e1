//! `adaptmc run` and `adaptmc validate`: a campaign file run, or only checked.

use std::path::{Path, PathBuf};

use anyhow::Result;

use super::EXIT_OK;
use crate::campaign::{self, Campaign};
use crate::cli::RunArgs;
use crate::gate::Rule;
use crate::metrics::Outcome;
use crate::run::{self, ProgressMode, RunOptions};
use crate::summary::{ControllerSummary, OUTCOMES, PairComparison};

/// Default root of run directories.
const RESULTS: &str = "results";

pub fn run(args: &RunArgs) -> Result<u8> {
    let (mut campaign, _) = load(&args.file)?;
    if let Some(samples) = args.samples {
        campaign.samples = samples as usize;
    }
    if let Some(seed) = args.seed {
        campaign.seed = seed;
    }
    // Check the sampler before anything is written (Sobol has a sample limit).
    campaign
        .sampler()
        .map_err(|e| anyhow::anyhow!("{}: campaign.sampler: {e}", args.file.display()))?;
    let run_id = run::new_run_id();
    let out = match &args.out {
        Some(dir) => dir.clone(),
        None => fresh_dir(&Path::new(RESULTS).join(&campaign.name).join(&run_id)),
    };
    if !args.quiet {
        eprintln!(
            "running {}: {} scenarios x {} controllers = {} runs into {}",
            campaign.name,
            campaign.samples,
            campaign.controllers.len(),
            campaign.runs(),
            out.display()
        );
    }
    let options = RunOptions {
        out,
        run_id,
        threads: args.threads.map(|t| t as usize),
        progress: if args.quiet {
            ProgressMode::Quiet
        } else {
            ProgressMode::Auto
        },
    };
    let report = run::run(&campaign, &options)?;
    if !args.quiet {
        println!(
            "results: {}\n{} runs in {:.1} s on {} threads ({:.0} runs/s)\n",
            report.out.display(),
            report.manifest.runs,
            report.elapsed_s,
            report.manifest.threads,
            report.manifest.runs as f64 / report.elapsed_s.max(1e-9)
        );
        print_summary(&report.summaries);
        println!();
        print_comparisons(&report.comparisons);
    }
    Ok(EXIT_OK)
}

/// Loads a campaign with its gate rules (checked against its controllers), and prints its
/// warnings.
pub(super) fn load(path: &Path) -> Result<(Campaign, Vec<Rule>)> {
    let campaign = campaign::load(path)?;
    let rules = crate::gate::resolve(&campaign.gates, &campaign.source_name, &campaign.source)?;
    let names: Vec<String> = campaign
        .controllers
        .iter()
        .map(|c| c.name.clone())
        .collect();
    crate::gate::check_controllers(&rules, &names)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    for warning in &campaign.warnings {
        eprintln!("warning: {}: {warning}", path.display());
    }
    Ok((campaign, rules))
}

/// `dir`, or `dir-2`, `dir-3`, ... when it exists (two runs in one second).
pub(super) fn fresh_dir(dir: &Path) -> PathBuf {
    let mut candidate = dir.to_path_buf();
    let mut k = 2;
    while candidate.exists() {
        candidate = PathBuf::from(format!("{}-{k}", dir.display()));
        k += 1;
    }
    candidate
}

/// The per-controller summary as a table.
pub(super) fn print_summary(summaries: &[ControllerSummary]) {
    let Some(first) = summaries.first() else {
        return;
    };
    let ci = format!("{:.0}% CI", first.confidence * 100.0);
    let labels = OUTCOMES.map(Outcome::label);
    let counts = |values: Vec<String>| {
        values
            .iter()
            .zip(labels)
            .map(|(v, l)| format!("{v:>w$}", w = l.len()))
            .collect::<Vec<_>>()
            .join(" ")
    };
    println!(
        "{:<18} {:>6} {:>8} {:>8} {:>19}  {}  {:>13} {:>13}",
        "controller",
        "runs",
        "failures",
        "rate",
        ci,
        labels.join(" "),
        "ise_theta p50",
        "max|th err| p99"
    );
    for s in summaries {
        let q = |metric: &str, suffix: &str| {
            s.quantile(metric, suffix)
                .map_or("-".to_string(), |v| format!("{v:.4e}"))
        };
        println!(
            "{:<18} {:>6} {:>8} {:>8.4} {:>19}  {}  {:>13} {:>13}",
            s.controller,
            s.runs,
            s.failures,
            s.failure_rate,
            format!("[{:.4}, {:.4}]", s.failure_rate_lower, s.failure_rate_upper),
            counts(s.outcomes.iter().map(u64::to_string).collect()),
            q("ise_theta", "p50"),
            q("max_abs_theta_error_rad", "p99"),
        );
    }
    if summaries
        .iter()
        .any(|s| s.quantile("delay_margin_ms", "p50").is_some())
    {
        println!(
            "\ndelay margin (ms)  {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}  censored",
            "min", "p05", "p10", "p50", "p90", "max"
        );
        for s in summaries {
            let q = |suffix| {
                s.quantile("delay_margin_ms", suffix)
                    .map_or("-".to_string(), |v| format!("{v:.1}"))
            };
            println!(
                "{:<18} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}  {:>8}",
                s.controller,
                q("min"),
                q("p05"),
                q("p10"),
                q("p50"),
                q("p90"),
                q("max"),
                s.delay_margin_censored
            );
        }
    }
}

/// The paired comparisons as a table.
fn print_comparisons(pairs: &[PairComparison]) {
    if pairs.is_empty() {
        return;
    }
    println!(
        "  {:<61} {:>7} {:>7} {:>10} {:>16} {:>15}",
        "paired on the same scenarios",
        "only a",
        "only b",
        "McNemar p",
        "median dmargin",
        "median dise"
    );
    let show =
        |v: Option<f64>, digits: usize| v.map_or("-".to_string(), |v| format!("{v:.digits$e}"));
    for p in pairs {
        println!(
            "  {:<61} {:>7} {:>7} {:>10.3e} {:>16} {:>15}",
            format!("a = {}, b = {}", p.a, p.b),
            p.only_a_failed,
            p.only_b_failed,
            p.mcnemar_p,
            show(p.median_diff_delay_margin_ms, 2),
            show(p.median_diff_ise_theta, 2)
        );
    }
}

pub fn validate(file: &Path) -> Result<u8> {
    let (c, rules) = load(file)?;
    c.sampler()
        .map_err(|e| anyhow::anyhow!("{}: campaign.sampler: {e}", file.display()))?;
    println!(
        "{}: ok\n  campaign {}: {} scenarios x {} controllers = {} runs, seed {}, sampler {}",
        file.display(),
        c.name,
        c.samples,
        c.controllers.len(),
        c.runs(),
        c.seed,
        c.sampler
    );
    println!(
        "  sim: {} s at dt {} s ({}), {} sampled dimensions",
        c.sim.duration_s,
        c.sim.dt_s,
        c.sim.integrator,
        c.dimensions()
    );
    for nc in &c.controllers {
        println!("  controller {}: {}", nc.name, nc.controller);
    }
    if let Some(search) = &c.delay_margin {
        println!(
            "  delay margin per run: search to {} ms, grid {} ms, resolution {} ms",
            search.max_s * 1e3,
            search.grid_s * 1e3,
            search.resolution_s * 1e3
        );
    }
    for rule in &rules {
        println!(
            "  gate {}: {} {}",
            rule.index,
            rule.controller.as_deref().unwrap_or("*"),
            rule.name.clone().unwrap_or_else(|| rule.describe())
        );
    }
    Ok(EXIT_OK)
}

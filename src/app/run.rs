//! `adaptmc run` and `adaptmc validate`: a campaign file run, or only checked.

use std::path::Path;

use anyhow::{Context, Result, bail};

use super::Exit;
use super::progress::Progress;
use crate::cli::RunArgs;
use adaptmc::campaign::{self, Campaign};
use adaptmc::gate::Rule;
use adaptmc::metrics::Outcome;
use adaptmc::run::{self, RunError, RunOptions, Shard};
use adaptmc::summary::{ControllerSummary, OUTCOMES, PairComparison};
use adaptmc::text::count;

/// Default root of run directories.
const RESULTS: &str = "results";

pub fn run(args: &RunArgs) -> Result<Exit> {
    let (mut campaign, _) = load(&args.file)?;
    if let Some(samples) = args.fly.samples {
        campaign.samples = samples as usize;
    }
    if let Some(seed) = args.seed {
        campaign.seed = seed;
    }
    // Check the sampler before anything is written (Sobol has a sample limit).
    campaign
        .sampler()
        .map_err(|e| anyhow::anyhow!("{}: campaign.sampler: {e}", args.file.display()))?;
    let shard = shard_of(args, campaign.samples)?;
    let threads = args.fly.threads.get()?;
    if shard.is_some() && args.out.is_none() {
        bail!("a shard needs --out DIR, the run directory every shard of the run writes into");
    }
    let mut run_id = run::new_run_id();
    let out = match &args.out {
        Some(dir) => dir.clone(),
        None => {
            let dir =
                run::dir::claim_fresh(&Path::new(RESULTS).join(&campaign.name).join(&run_id))?;
            run_id = dir
                .file_name()
                .map_or(run_id, |n| n.to_string_lossy().into_owned());
            dir
        }
    };
    if shard.is_some() {
        // Every shard of a run names it alike, whenever it starts.
        run_id = out
            .file_name()
            .map_or_else(|| "sharded".into(), |n| n.to_string_lossy().into_owned());
    }
    if !args.fly.quiet {
        let controllers = campaign.controllers.len();
        let what = match shard {
            Some(s) => {
                let range = s.scenarios(campaign.samples);
                format!(
                    "shard {s} of {}: scenarios {} to {} of {} x {} = {}",
                    campaign.name,
                    range.start,
                    range.end.saturating_sub(1),
                    campaign.samples,
                    count(controllers, "controller"),
                    count(range.len() * controllers, "run")
                )
            }
            None => format!(
                "{}: {} x {} = {}",
                campaign.name,
                count(campaign.samples, "scenario"),
                count(controllers, "controller"),
                count(campaign.runs(), "run")
            ),
        };
        eprintln!(
            "{} {what} into {}",
            if args.resume { "resuming" } else { "running" },
            out.display()
        );
    }
    let options = RunOptions {
        out: out.clone(),
        run_id,
        threads,
        resume: args.resume,
        shard,
        stop: Some(super::signals::watch()?),
    };
    let progress = Progress::new(args.fly.quiet);
    let report = run::run(&campaign, &options, &progress);
    progress.finish();
    let report = match report {
        Ok(report) => report,
        Err(RunError::Interrupted {
            signal,
            kept,
            total,
        }) => {
            let mut again = format!(
                "adaptmc run {} --out {} --resume",
                args.file.display(),
                out.display()
            );
            if let Some(s) = args.shard {
                again += &format!(" --shard {}/{}", s.0, s.1);
            }
            if let Some(n) = args.fly.samples {
                again += &format!(" --samples {n}");
            }
            if let Some(seed) = args.seed {
                again += &format!(" --seed {seed}");
            }
            eprintln!(
                "interrupted: {kept} of {} kept; resume with {again}",
                count(total, "run")
            );
            return Ok(Exit::Interrupted(signal));
        }
        Err(e) => return Err(e.into()),
    };
    if !args.fly.quiet {
        let rate = report.flown as f64 / report.elapsed_s.max(1e-9);
        let already = report.manifest.runs_owned().saturating_sub(report.flown);
        println!(
            "results: {}\n{} in {:.1} s on {} ({rate:.0} runs/s){}\n",
            report.out.display(),
            count(report.flown, "run"),
            report.elapsed_s,
            count(report.manifest.threads, "thread"),
            match already {
                0 => String::new(),
                1 => "; 1 run was already in the directory".to_string(),
                n => format!("; {n} runs were already in the directory"),
            }
        );
        match &report.merged {
            Some(merged) => {
                print_summary(&merged.summaries);
                println!();
                print_comparisons(&merged.comparisons);
            }
            None => println!(
                "shard {} done; the last shard to finish merges the run (adaptmc status {})",
                shard.map_or_else(String::new, |s| s.to_string()),
                out.display()
            ),
        }
    }
    Ok(Exit::Ok)
}

/// The shard to fly: `--shard`, or a Slurm array task, or a Kubernetes indexed job's
/// completion index; checked against the campaign's `samples`.
fn shard_of(args: &RunArgs, samples: usize) -> Result<Option<Shard>> {
    let Some((shard, from)) = shard_given(args)? else {
        return Ok(None);
    };
    if let Some(problem) = shard.problem(samples) {
        bail!("{problem} (from {from})");
    }
    Ok(Some(shard))
}

/// The shard asked for, and where it came from.
fn shard_given(args: &RunArgs) -> Result<Option<(Shard, &'static str)>> {
    if let Some((index, count)) = args.shard {
        let size = |v: u64| usize::try_from(v).unwrap_or(usize::MAX);
        let shard = Shard {
            index: size(index),
            count: size(count),
        };
        return Ok(Some((shard, "--shard")));
    }
    let var = |name: &str| std::env::var(name).ok().filter(|v| !v.trim().is_empty());
    let number = |name: &str, text: &str| -> Result<usize> {
        text.trim()
            .parse()
            .map_err(|_| anyhow::anyhow!("{name}={text:?} is not a whole number"))
    };
    if let (Some(id), Some(count)) = (var("SLURM_ARRAY_TASK_ID"), var("SLURM_ARRAY_TASK_COUNT")) {
        let id = number("SLURM_ARRAY_TASK_ID", &id)?;
        let count = number("SLURM_ARRAY_TASK_COUNT", &count)?;
        let min = match var("SLURM_ARRAY_TASK_MIN") {
            Some(min) => number("SLURM_ARRAY_TASK_MIN", &min)?,
            None => 0,
        };
        let max = match var("SLURM_ARRAY_TASK_MAX") {
            Some(max) => Some(number("SLURM_ARRAY_TASK_MAX", &max)?),
            None => None,
        };
        let steps = max.map(|max| max.checked_sub(min).map(|d| d + 1));
        if id < min || max.is_some_and(|max| id > max) || steps.is_some_and(|n| n != Some(count)) {
            bail!(
                "SLURM_ARRAY_TASK_ID={id} with SLURM_ARRAY_TASK_MIN={min}, SLURM_ARRAY_TASK_MAX={} and SLURM_ARRAY_TASK_COUNT={count} is not a shard: submit the array as --array=0-{} (task ids from MIN to MAX with step 1, COUNT of them)",
                max.map_or("unset".to_string(), |m| m.to_string()),
                count.saturating_sub(1)
            );
        }
        let shard = Shard {
            index: id - min,
            count,
        };
        return Ok(Some((
            shard,
            "SLURM_ARRAY_TASK_ID of SLURM_ARRAY_TASK_COUNT",
        )));
    }
    if let Some(index) = var("JOB_COMPLETION_INDEX") {
        let count = var("ADAPTMC_SHARD_COUNT").with_context(|| {
            "JOB_COMPLETION_INDEX is set (a Kubernetes indexed job) but ADAPTMC_SHARD_COUNT is not: \
             set it to the job's completions, as scripts/k8s/indexed-job.yaml does"
        })?;
        let shard = Shard {
            index: number("JOB_COMPLETION_INDEX", &index)?,
            count: number("ADAPTMC_SHARD_COUNT", &count)?,
        };
        return Ok(Some((shard, "JOB_COMPLETION_INDEX of ADAPTMC_SHARD_COUNT")));
    }
    Ok(None)
}

/// Loads a campaign with its gate rules (checked against its controllers), and prints its
/// warnings.
pub(super) fn load(path: &Path) -> Result<(Campaign, Vec<Rule>)> {
    let campaign = campaign::load(path)?;
    let rules = adaptmc::gate::resolve(&campaign.gates, &campaign.source_name, &campaign.source)?;
    let names: Vec<String> = campaign
        .controllers
        .iter()
        .map(|c| c.name.clone())
        .collect();
    adaptmc::gate::check_controllers(&rules, &names)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    for warning in &campaign.warnings {
        eprintln!("warning: {}: {warning}", path.display());
    }
    Ok((campaign, rules))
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
pub(super) fn print_comparisons(pairs: &[PairComparison]) {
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

pub fn validate(file: &Path) -> Result<Exit> {
    let (c, rules) = load(file)?;
    c.sampler()
        .map_err(|e| anyhow::anyhow!("{}: campaign.sampler: {e}", file.display()))?;
    println!(
        "{}: ok\n  campaign {}: {} x {} = {}, seed {}, sampler {}",
        file.display(),
        c.name,
        count(c.samples, "scenario"),
        count(c.controllers.len(), "controller"),
        count(c.runs(), "run"),
        c.seed,
        c.sampler
    );
    println!(
        "  sim: {} s at dt {} s ({}), {}",
        c.sim.duration_s,
        c.sim.dt_s,
        c.sim.integrator,
        count(c.dimensions(), "sampled dimension")
    );
    let isa = adaptmc::sim::kernel::Isa::preferred();
    println!(
        "  flies in {}",
        adaptmc::sim::kernel::path(&c.model.plant, isa)
    );
    for nc in &c.controllers {
        // A dispersed reset threshold replaces the controller's own in every run.
        let text = match (&c.dispersion.reset_threshold, nc.controller.gain.reset) {
            (Some(dist), Some(reset)) => nc.controller.describe_reset_threshold(&format!(
                "{}{dist} (dispersion.reset_threshold, in place of {})",
                if dist.is_fixed() { "" } else { "dispersed: " },
                reset.threshold
            )),
            _ => nc.controller.to_string(),
        };
        println!("  controller {}: {text}", nc.name);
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
    Ok(Exit::Ok)
}

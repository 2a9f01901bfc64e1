//! `adaptmc gate` and `adaptmc plan`: verdicts on a run, and how many runs a verdict needs.

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use serde_json::{Value, json};

use super::{Exit, json_number};
use crate::cli::{GateArgs, PlanArgs};
use adaptmc::campaign::file::GateSpec;
use adaptmc::gate::{self, Rule, Suite, Verdict, junit_xml};
use adaptmc::run::baseline::Identity;
use adaptmc::run::manifest::Manifest;
use adaptmc::run::open_complete;
use adaptmc::table::read::RunsTable;
use adaptmc::text::count;

/// A rules file: `[[gate]]` tables and nothing else.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RulesFile {
    #[serde(default)]
    gate: Vec<toml::Spanned<GateSpec>>,
}

/// The rules of a rules file, or of the `[[gate]]` tables of a campaign file.
pub(super) fn load_rules(path: &Path) -> Result<Vec<Rule>> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {name}"))?;
    let located = |e: toml::de::Error| {
        adaptmc::campaign::CampaignError::new(
            &name,
            &text,
            e.span(),
            e.message().trim().to_string(),
        )
    };
    let table: toml::Table = toml::from_str(&text).map_err(located)?;
    let specs = if table.contains_key("campaign") {
        adaptmc::campaign::Campaign::from_toml(&name, &text)?.gates
    } else {
        toml::from_str::<RulesFile>(&text).map_err(located)?.gate
    };
    if specs.is_empty() {
        bail!(
            "{name} has no [[gate]] rules; add one, like\n\n[[gate]]\nmetric = \"failure_rate\"\nmax = 0.01\nconfidence = 0.9"
        );
    }
    Ok(gate::resolve(&specs, &name, &text)?)
}

pub fn run(args: &GateArgs) -> Result<Exit> {
    let rules_path = args
        .rules
        .clone()
        .unwrap_or_else(|| args.dir.join("campaign.toml"));
    let rules = load_rules(&rules_path)?;
    let (manifest, parts) = open_complete(&args.dir)?;
    let current = RunsTable::read(&parts)?;
    let uses = gate::uses_baseline(&rules);
    let baseline = match &args.baseline {
        Some(dir) => {
            let (theirs, parts) = open_complete(dir).map_err(|e| {
                anyhow::anyhow!("--baseline: {e}\na baseline must be a complete run")
            })?;
            let differences = Identity::of(&manifest).differences(&Identity::of(&theirs));
            if !differences.is_empty() {
                let what = format!(
                    "--baseline {} is not a run like {}: {}",
                    dir.display(),
                    args.dir.display(),
                    differences.join("; ")
                );
                if !args.allow_foreign_baseline {
                    bail!(
                        "{what}\ncompare a run with an earlier run of the same campaign file and \
                         samples, or add --allow-foreign-baseline to compare anyway"
                    );
                }
                eprintln!("warning: {what} (compared anyway: --allow-foreign-baseline)");
            }
            if !uses {
                eprintln!(
                    "warning: --baseline {} is not used: no rule checks regressions \
                     (add one with no_regression_vs = \"baseline\")",
                    dir.display()
                );
            }
            Some(RunsTable::read(&parts)?)
        }
        None if uses && args.require_baseline => bail!(
            "the rules check regressions and --require-baseline is set: give --baseline DIR, \
             an earlier complete run of the same campaign"
        ),
        None => None,
    };
    let bounds = if args.sequential {
        gate::Bounds::Sequential
    } else {
        gate::Bounds::Fixed
    };
    let verdicts = gate::evaluate(
        &rules,
        &current,
        baseline.as_ref(),
        "give --baseline DIR",
        bounds,
    )?;
    for v in &verdicts {
        if let Some(w) = &v.warning {
            eprintln!("warning: {w}");
        }
    }
    if let Some(path) = &args.junit {
        let suite = Suite {
            campaign: manifest.campaign.clone(),
            name: format!("{} {}", manifest.campaign, manifest.run_id),
            verdicts: verdicts.clone(),
        };
        std::fs::write(path, junit_xml(&[suite]))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    let mut out = record(&args.dir, &manifest, args.baseline.as_deref(), &verdicts)?;
    out["bounds"] = json!(if args.sequential {
        "sequential"
    } else {
        "fixed"
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "gate {} ({})\n",
            args.dir.display(),
            count(rules.len(), "rule")
        );
        print_verdicts(&verdicts, &args.dir);
    }
    Ok(gate::overall(&verdicts).into())
}

/// The verdicts on the run at `dir` as JSON, also kept in the run directory as `gate.json`
/// (for `adaptmc show`; the last gate's verdicts).
pub(super) fn record(
    dir: &Path,
    manifest: &Manifest,
    baseline: Option<&Path>,
    verdicts: &[Verdict],
) -> Result<Value> {
    let out = json!({
        "run": dir.display().to_string(),
        "campaign": manifest.campaign,
        "run_id": manifest.run_id,
        "gated_utc": jiff::Timestamp::now().strftime("%Y-%m-%dT%H:%M:%SZ").to_string(),
        "baseline": baseline.map(|d| d.display().to_string()),
        "passed": gate::overall(verdicts) == gate::Overall::Passed,
        "verdicts": verdicts.iter().map(|v| verdict_json(v, dir)).collect::<Vec<_>>(),
    });
    let text = serde_json::to_string_pretty(&out)?;
    if let Err(e) = adaptmc::run::dir::write_atomic(&dir.join(GATE_FILE), text.as_bytes()) {
        eprintln!("warning: the verdicts were not kept in the run directory: {e}");
    }
    Ok(out)
}

/// The file in a run directory that keeps the last gate's verdicts.
pub(super) const GATE_FILE: &str = "gate.json";

/// The `adaptmc replay` command of a verdict's worst scenario in the run at `dir`.
fn replay_command(v: &Verdict, dir: &Path) -> Option<String> {
    v.worst.map(|k| {
        format!(
            "adaptmc replay {} --scenario {k} --controller {}",
            dir.display(),
            v.controller
        )
    })
}

pub(super) fn verdict_json(v: &Verdict, dir: &Path) -> Value {
    json!({
        "rule": v.rule,
        "label": v.label,
        "controller": v.controller,
        "status": v.status.to_string(),
        "value": v.value.map(json_number),
        "p_value": v.p_value.map(json_number),
        "bound": v.bound.map(json_number),
        "interval": v.interval.map(|b| b.map(json_number)),
        "limit": v.limit.map(json_number),
        "detail": v.detail,
        "newly_failing": v.newly_failing,
        "newly_passing": v.newly_passing,
        "replay": replay_command(v, dir),
        "warning": v.warning,
    })
}

/// The verdicts as a table; replay commands name the run at `dir`.
pub(super) fn print_verdicts(verdicts: &[Verdict], dir: &Path) {
    let width = verdicts
        .iter()
        .map(|v| v.label.len())
        .max()
        .unwrap_or(5)
        .max(5);
    println!(
        "  {:<4} {:<18} {:<width$} {:>10} {:>10} {:>10}  {:<12}",
        "rule", "controller", "check", "value", "bound", "limit", "status"
    );
    let show = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
    for v in verdicts {
        println!(
            "  {:<4} {:<18} {:<width$} {:>10} {:>10} {:>10}  {:<12}\n       {}",
            v.rule,
            v.controller,
            v.label,
            show(v.value),
            show(v.bound),
            show(v.limit),
            v.status.to_string(),
            v.detail
        );
        if let Some(command) = replay_command(v, dir) {
            println!("       worst newly failing: {command}");
        }
    }
}

pub fn plan(args: &PlanArgs) -> Result<Exit> {
    let runs = adaptmc::stats::runs_needed(args.max_rate, args.confidence, args.allowed_failures)
        .map_err(|e| {
        let text = e.to_string().replace("max_rate", "--max-rate");
        anyhow::anyhow!(text.replacen("confidence", "--confidence", 1))
    })?;
    if let Some(rate) = args.rate.filter(|r| !(0.0..=1.0).contains(r)) {
        bail!("--rate {rate} is not a failure rate; give one in [0, 1]");
    }
    let (limit, confidence) = (args.max_rate, args.confidence);
    // The sequential decision: with no failure, and at the rate asked for.
    let clean = adaptmc::sequential::runs_to_pass(limit, confidence);
    let at_rate = args
        .rate
        .map(|r| adaptmc::sequential::plan(r, limit, confidence, PLAN_CAP));
    let fixed_pass = args
        .rate
        .map(|r| adaptmc::stats::binomial_cdf(args.allowed_failures, runs, r));
    if args.json {
        let mut out = json!({
            "max_rate": args.max_rate,
            "confidence": args.confidence,
            "allowed_failures": args.allowed_failures,
            "runs": runs,
            "sequential_runs_without_failure": clean,
            "sequential_prior": adaptmc::sequential::Prior::for_limit(limit).to_string(),
        });
        if let (Some(r), Some(p), Some(f)) = (args.rate, at_rate, fixed_pass) {
            out["rate"] = json!(r);
            out["fixed_pass"] = json!(f);
            out["sequential"] = json!({
                "expected_runs": p.expected_runs,
                "pass": p.pass,
                "fail": p.fail,
                "undecided": p.undecided,
                "cap": PLAN_CAP,
            });
        }
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "{runs} runs with at most {} demonstrate a failure rate below {} at {}% \
             confidence (exact one-sided Clopper-Pearson)",
            count(args.allowed_failures as usize, "failure"),
            args.max_rate,
            args.confidence * 100.0
        );
        println!(
            "{clean} runs without a failure pass it with bounds valid at every run \
             (gate --sequential: anytime-valid, {} mixture)",
            adaptmc::sequential::Prior::for_limit(limit)
        );
        if let (Some(r), Some(p), Some(f)) = (args.rate, at_rate, fixed_pass) {
            println!(
                "at a true rate of {r}: the fixed plan flies {runs} runs and passes with chance \
                 {f:.4}; sequentially, {:.1} runs to a decision on average, PASS {:.4}, FAIL \
                 {:.4}, undecided after {PLAN_CAP} runs {:.4}",
                p.expected_runs, p.pass, p.fail, p.undecided
            );
        }
    }
    Ok(Exit::Ok)
}

/// The most runs `plan --rate` follows a sequential decision for.
const PLAN_CAP: u64 = 100_000;

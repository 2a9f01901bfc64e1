//! `adaptmc gate` and `adaptmc plan`: verdicts on a run, and how many runs a verdict needs.

use std::path::Path;

use anyhow::{Context, Result, bail};
use serde::Deserialize;
use serde_json::{Value, json};

use super::{EXIT_OK, json_number};
use crate::campaign::file::GateSpec;
use crate::cli::{GateArgs, PlanArgs};
use crate::gate::{self, MissingBaseline, Rule, Suite, Verdict, junit_xml};
use crate::run::open_complete;
use crate::table::read::RunsTable;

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
        crate::campaign::CampaignError::new(&name, &text, e.span(), e.message().trim().to_string())
    };
    let table: toml::Table = toml::from_str(&text).map_err(located)?;
    let specs = if table.contains_key("campaign") {
        crate::campaign::Campaign::from_toml(&name, &text)?.gates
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

pub fn run(args: &GateArgs) -> Result<u8> {
    let rules_path = args
        .rules
        .clone()
        .unwrap_or_else(|| args.dir.join("campaign.toml"));
    let rules = load_rules(&rules_path)?;
    let (manifest, parts) = open_complete(&args.dir)?;
    let current = RunsTable::read(&parts)?;
    let baseline = match &args.baseline {
        Some(dir) => Some(RunsTable::read(&open_complete(dir)?.1)?),
        None => None,
    };
    let verdicts = gate::evaluate(&rules, &current, baseline.as_ref(), MissingBaseline::Error)?;
    if let Some(path) = &args.junit {
        let suite = Suite {
            campaign: manifest.campaign.clone(),
            name: format!("{} {}", manifest.campaign, manifest.run_id),
            verdicts: verdicts.clone(),
        };
        std::fs::write(path, junit_xml(&[suite]))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if args.json {
        let out = json!({
            "run": args.dir.display().to_string(),
            "campaign": manifest.campaign,
            "run_id": manifest.run_id,
            "baseline": args.baseline.as_ref().map(|d| d.display().to_string()),
            "passed": gate::exit_code(&verdicts) == 0,
            "verdicts": verdicts.iter().map(verdict_json).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("gate {} ({} rules)\n", args.dir.display(), rules.len());
        print_verdicts(&verdicts);
    }
    Ok(gate::exit_code(&verdicts))
}

pub(super) fn verdict_json(v: &Verdict) -> Value {
    json!({
        "rule": v.rule,
        "label": v.label,
        "controller": v.controller,
        "status": v.status.to_string(),
        "value": v.value.map(json_number),
        "bound": v.bound.map(json_number),
        "limit": v.limit.map(json_number),
        "detail": v.detail,
    })
}

pub(super) fn print_verdicts(verdicts: &[Verdict]) {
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
    }
}

pub fn plan(args: &PlanArgs) -> Result<u8> {
    let runs = crate::stats::runs_needed(args.max_rate, args.confidence, args.allowed_failures)
        .map_err(|e| {
            let text = e.to_string().replace("max_rate", "--max-rate");
            anyhow::anyhow!(text.replacen("confidence", "--confidence", 1))
        })?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "max_rate": args.max_rate,
                "confidence": args.confidence,
                "allowed_failures": args.allowed_failures,
                "runs": runs,
            }))?
        );
    } else {
        println!(
            "{runs} runs with at most {} failures demonstrate a failure rate below {} at {}% \
             confidence (exact one-sided Clopper-Pearson)",
            args.allowed_failures,
            args.max_rate,
            args.confidence * 100.0
        );
    }
    Ok(EXIT_OK)
}

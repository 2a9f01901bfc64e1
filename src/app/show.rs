//! `adaptmc show`: a stored run looked at from its files alone: the summary `run` printed,
//! the failure reasons, the paired comparisons, the last gate's verdicts and the worst
//! scenarios with their replay commands.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result, bail};
use arrow::array::{Array, Float64Array, Int64Array, StringArray};
use serde_json::{Value, json};

use super::Exit;
use super::gate::GATE_FILE;
use super::run::{print_comparisons, print_summary};
use crate::cli::ShowArgs;
use adaptmc::run::open_complete;
use adaptmc::stats::Worst;
use adaptmc::summary::{ControllerSummary, METRICS, OUTCOMES, QUANTILES, worst_end};
use adaptmc::table::read::{column, read_columns};

/// One row of the runs table, as `show` lists it.
pub(super) struct Row {
    pub scenario: i64,
    pub controller: String,
    pub outcome: String,
    pub failure_reason: Option<String>,
    pub value: Option<f64>,
}

pub fn run(args: &ShowArgs) -> Result<Exit> {
    if !METRICS.contains(&args.worst_by.as_str()) {
        bail!(
            "--worst-by {}: not a metric of the runs table; use one of {}",
            args.worst_by,
            METRICS.join(", ")
        );
    }
    let dir = &args.dir;
    let (manifest, parts) = open_complete(dir)?;
    let summaries = adaptmc::table::summary::read(&dir.join("summary.parquet"))?;
    let comparisons = adaptmc::table::summary::read_comparisons(&dir.join("comparisons.parquet"))?;
    let rows = read_rows(&parts, &args.worst_by)?;
    let gate = read_gate(dir)?;
    let reasons = failure_reasons(&rows);
    let worst = worst(&rows, &args.worst_by, args.worst);
    let replay = |r: &Row| {
        format!(
            "adaptmc replay {} --scenario {} --controller {}",
            dir.display(),
            r.scenario,
            r.controller
        )
    };
    if args.json {
        let out = json!({
            "run": dir.display().to_string(),
            "campaign": manifest.campaign,
            "run_id": manifest.run_id,
            "campaign_sha256": manifest.campaign_sha256,
            "samples": manifest.samples,
            "controllers": manifest.controllers,
            "started_utc": manifest.started_utc,
            "finished_utc": manifest.finished_utc,
            "summary": summaries.iter().map(summary_json).collect::<Vec<_>>(),
            "failure_reasons": reasons
                .iter()
                .map(|(c, r)| json!({"controller": c, "reasons": r}))
                .collect::<Vec<_>>(),
            "comparisons": comparisons.iter().map(|p| json!({
                "controller_a": p.a,
                "controller_b": p.b,
                "scenarios": p.scenarios,
                "both_failed": p.both_failed,
                "only_a_failed": p.only_a_failed,
                "only_b_failed": p.only_b_failed,
                "mcnemar_p": p.mcnemar_p,
                "median_diff_delay_margin_ms": p.median_diff_delay_margin_ms,
                "median_diff_ise_theta": p.median_diff_ise_theta,
            })).collect::<Vec<_>>(),
            "gate": gate,
            "worst_by": args.worst_by,
            "worst": worst.iter().map(|r| json!({
                "scenario": r.scenario,
                "controller": r.controller,
                "value": r.value.map(number),
                "outcome": r.outcome,
                "failure_reason": r.failure_reason,
                "replay": replay(r),
            })).collect::<Vec<_>>(),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(Exit::Ok);
    }
    println!(
        "run {}: campaign {}, run {}, {} scenarios x {} controllers = {} runs\n  started {}, \
         finished {}, {} {}, campaign SHA-256 {}\n",
        dir.display(),
        manifest.campaign,
        manifest.run_id,
        manifest.samples,
        manifest.controllers.len(),
        manifest.runs,
        manifest.started_utc,
        manifest.finished_utc.as_deref().unwrap_or("-"),
        manifest.tool,
        manifest.tool_version,
        adaptmc::run::short(&manifest.campaign_sha256),
    );
    print_summary(&summaries);
    println!();
    print_comparisons(&comparisons);
    println!("\nfailure reasons");
    for (controller, counts) in &reasons {
        let text: Vec<String> = counts.iter().map(|(r, n)| format!("{r} {n}")).collect();
        println!(
            "  {controller:<18} {}",
            if text.is_empty() {
                "none".to_string()
            } else {
                text.join(", ")
            }
        );
    }
    match &gate {
        Some(g) => print_gate(g),
        None => println!(
            "\nnot gated yet (adaptmc gate {} keeps its verdicts in {GATE_FILE})",
            dir.display()
        ),
    }
    println!(
        "\n{} worst by {} ({})",
        worst.len(),
        args.worst_by,
        match worst_end(&args.worst_by) {
            Worst::High => "largest first",
            Worst::Low => "smallest first",
        }
    );
    for r in &worst {
        println!(
            "  {:>8} {:<18} {:>12} {:<20} {}",
            r.scenario,
            r.controller,
            r.value.map_or("-".to_string(), |v| format!("{v:.4e}")),
            r.failure_reason.as_deref().unwrap_or(&r.outcome),
            replay(r)
        );
    }
    Ok(Exit::Ok)
}

/// The rows of the runs table with the metric `by`.
pub(super) fn read_rows(parts: &[std::path::PathBuf], by: &str) -> Result<Vec<Row>> {
    let mut rows = Vec::new();
    for path in parts {
        read_columns(
            path,
            &["scenario", "controller", "outcome", "failure_reason", by],
            |b| {
                let scenario = column::<Int64Array>(b, "scenario")?;
                let controller = column::<StringArray>(b, "controller")?;
                let outcome = column::<StringArray>(b, "outcome")?;
                let reason = column::<StringArray>(b, "failure_reason")?;
                let metric = b.column_by_name(by).expect("read_columns checked it");
                let value = |i: usize| -> Option<f64> {
                    if !metric.is_valid(i) {
                        return None;
                    }
                    let any = metric.as_any();
                    any.downcast_ref::<Float64Array>()
                        .map(|a| a.value(i))
                        .or_else(|| any.downcast_ref::<Int64Array>().map(|a| a.value(i) as f64))
                };
                for i in 0..b.num_rows() {
                    rows.push(Row {
                        scenario: scenario.value(i),
                        controller: controller.value(i).to_string(),
                        outcome: outcome.value(i).to_string(),
                        failure_reason: reason.is_valid(i).then(|| reason.value(i).to_string()),
                        value: value(i),
                    });
                }
                Ok(())
            },
        )
        .with_context(|| format!("reading {}", path.display()))?;
    }
    Ok(rows)
}

/// Failed runs by controller and reason, in the order controllers first appear (every
/// controller listed, with no reasons when none failed).
fn failure_reasons(rows: &[Row]) -> Vec<(String, BTreeMap<String, u64>)> {
    let mut out: Vec<(String, BTreeMap<String, u64>)> = Vec::new();
    for r in rows {
        let i = match out.iter().position(|(c, _)| *c == r.controller) {
            Some(i) => i,
            None => {
                out.push((r.controller.clone(), BTreeMap::new()));
                out.len() - 1
            }
        };
        if let Some(reason) = &r.failure_reason {
            *out[i].1.entry(reason.clone()).or_default() += 1;
        }
    }
    out
}

/// The `n` rows worst by `metric` (NaN worst of all; rows where it does not apply left out).
pub(super) fn worst<'r>(rows: &'r [Row], metric: &str, n: usize) -> Vec<&'r Row> {
    let mut with: Vec<&Row> = rows.iter().filter(|r| r.value.is_some()).collect();
    let key = |r: &Row| r.value.expect("filtered");
    let high = worst_end(metric) == Worst::High;
    with.sort_by(|a, b| {
        let (x, y) = (key(a), key(b));
        let order = y.is_nan().cmp(&x.is_nan()).then_with(|| {
            if high {
                y.total_cmp(&x)
            } else {
                x.total_cmp(&y)
            }
        });
        order.then(a.scenario.cmp(&b.scenario))
    });
    with.truncate(n);
    with
}

/// The last gate's verdicts kept in the run directory, if it was gated.
pub(super) fn read_gate(dir: &Path) -> Result<Option<Value>> {
    let path = dir.join(GATE_FILE);
    match std::fs::read_to_string(&path) {
        Ok(text) => Ok(Some(
            serde_json::from_str(&text).with_context(|| format!("reading {}", path.display()))?,
        )),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

fn print_gate(g: &Value) {
    let text = |v: &Value| v.as_str().unwrap_or("-").to_string();
    println!(
        "\ngate verdicts ({}; baseline {}): {}",
        text(&g["gated_utc"]),
        g["baseline"].as_str().unwrap_or("none"),
        if g["passed"].as_bool() == Some(true) {
            "PASS"
        } else {
            "FAIL"
        }
    );
    for v in g["verdicts"].as_array().into_iter().flatten() {
        println!(
            "  {:<12} rule {} {:<18} {}\n       {}",
            text(&v["status"]),
            v["rule"],
            text(&v["controller"]),
            text(&v["label"]),
            text(&v["detail"])
        );
    }
}

/// A number for JSON, with ±∞ and NaN as the strings "inf", "-inf" and "NaN" (they are
/// values here, not gaps).
fn number(v: f64) -> Value {
    serde_json::Number::from_f64(v).map_or_else(
        || {
            Value::String(if v.is_nan() {
                "NaN".into()
            } else if v > 0.0 {
                "inf".into()
            } else {
                "-inf".into()
            })
        },
        Value::Number,
    )
}

fn summary_json(s: &ControllerSummary) -> Value {
    let mut quantiles = serde_json::Map::new();
    for (m, metric) in METRICS.iter().enumerate() {
        let values: serde_json::Map<String, Value> = QUANTILES
            .iter()
            .enumerate()
            .map(|(q, (suffix, _))| {
                (
                    suffix.to_string(),
                    s.quantiles[m][q].map_or(Value::Null, number),
                )
            })
            .collect();
        quantiles.insert(metric.to_string(), Value::Object(values));
    }
    let outcomes: serde_json::Map<String, Value> = OUTCOMES
        .iter()
        .zip(s.outcomes)
        .map(|(o, n)| (o.as_str().to_string(), n.into()))
        .collect();
    json!({
        "controller": s.controller,
        "runs": s.runs,
        "failures": s.failures,
        "failure_rate": number(s.failure_rate),
        "failure_rate_lower": number(s.failure_rate_lower),
        "failure_rate_upper": number(s.failure_rate_upper),
        "confidence": s.confidence,
        "outcomes": outcomes,
        "delay_margin_censored": s.delay_margin_censored,
        "quantiles": quantiles,
    })
}

//! The HTML report of a run (`adaptmc report`): one self-contained file, its figures inline
//! SVG, nothing fetched (no script, font, style sheet or image from anywhere), readable on a
//! phone and in print, every figure with words that say what it shows.
//!
//! This module turns a run's data into HTML; `app::report` reads the run directory and flies
//! the worst scenarios again for their traces.

use std::fmt::Write;

use serde_json::Value;

use crate::plot::{Data, Figure, Marker, Panel, PlotError, Series, escape};
use crate::run::manifest::Manifest;
use crate::summary::{ControllerSummary, PairComparison};
use crate::table::read::RunsTable;

/// Everything a report shows.
pub struct Report<'a> {
    /// The run directory as the user named it.
    pub dir: String,
    pub manifest: &'a Manifest,
    pub campaign_text: &'a str,
    pub summaries: &'a [ControllerSummary],
    pub comparisons: &'a [PairComparison],
    pub runs: &'a RunsTable,
    /// Each row's outcome, in the runs table's order.
    pub outcomes: &'a [String],
    /// The robustness map's two scenario columns (x, y).
    pub map: (String, String),
    /// The last gate's verdicts (`gate.json`), if gated.
    pub gate: Option<&'a Value>,
    pub worst_by: String,
    pub worst: Vec<Worst>,
    /// Link to the previous night's report.
    pub previous: Option<String>,
}

/// One of the worst runs, with its trace.
pub struct Worst {
    pub scenario: i64,
    pub controller: String,
    pub value: Option<f64>,
    pub outcome: String,
    pub replay: String,
    pub figure: Figure,
}

/// The tracking-error metric whose distribution the report shows.
pub const TRACKING_METRIC: &str = "ise_theta";
pub const MARGIN_METRIC: &str = "delay_margin_ms";

/// The report as one HTML document.
pub fn html(r: &Report) -> Result<String, PlotError> {
    let m = r.manifest;
    let mut body = String::new();
    let mut figure_no = 0;
    let mut add_figure = |body: &mut String, fig: &Figure| -> Result<(), PlotError> {
        figure_no += 1;
        let id = format!("fig{figure_no}");
        let svg = fig.to_inline_svg(&id)?;
        writeln!(
            body,
            "<figure id=\"{id}\">{svg}<figcaption><b>Figure {figure_no}.</b> {}</figcaption></figure>",
            escape(&fig.description)
        )
        .expect("writing to a string");
        Ok(())
    };

    // Header and provenance in brief.
    write!(
        body,
        "<header><h1>{} <small>run {}</small></h1>\n<p>{} scenarios × {} controllers = {} runs, \
         seed {}, {} sampling; started {}, finished {}. {} {}.</p>",
        escape(&m.campaign),
        escape(&m.run_id),
        m.samples,
        m.controllers.len(),
        m.runs,
        m.seed,
        escape(&m.sampler),
        escape(&m.started_utc),
        escape(m.finished_utc.as_deref().unwrap_or("-")),
        escape(&m.tool),
        escape(&m.tool_version),
    )
    .expect("writing to a string");
    if let Some(previous) = &r.previous {
        write!(
            body,
            "<p><a href=\"{}\">The previous night's report</a></p>",
            escape(previous)
        )
        .expect("writing to a string");
    }
    body.push_str("</header>\n");

    // Gate verdicts first: they are what a release manager reads.
    if let Some(g) = r.gate {
        body.push_str(&gate_section(g));
    }

    // Failure rates.
    body.push_str("<section><h2>Failure rates</h2>\n");
    body.push_str(&failure_table(r.summaries));
    add_figure(&mut body, &failure_figure(r.summaries))?;
    body.push_str("</section>\n");

    // Distributions.
    body.push_str("<section><h2>Distributions</h2>\n");
    for metric in [TRACKING_METRIC, MARGIN_METRIC] {
        match cdf_figure(r.runs, metric) {
            Some(fig) => add_figure(&mut body, &fig)?,
            None if metric == MARGIN_METRIC => body.push_str(
                "<p>No delay margins: this campaign does not search them (set <code>delay_margin = \
                 { max_ms = …, grid_ms = …, resolution_ms = … }</code> under \
                 <code>[metrics]</code>).</p>\n",
            ),
            None => writeln!(body, "<p>No run has a value of {metric}.</p>")
                .expect("writing to a string"),
        }
    }
    body.push_str("</section>\n");

    // Robustness maps.
    write!(
        body,
        "<section><h2>Robustness maps</h2>\n<p>Each run at its {} and {}, marked by its \
         outcome.</p>\n<div class=\"maps\">",
        escape(&r.map.0),
        escape(&r.map.1)
    )
    .expect("writing to a string");
    for controller in r.runs.controllers() {
        add_figure(&mut body, &map_figure(r, &controller))?;
    }
    body.push_str("</div></section>\n");

    // Paired comparisons.
    body.push_str("<section><h2>Paired comparisons</h2>\n");
    body.push_str(&comparison_table(r.comparisons));
    body.push_str("</section>\n");

    // Worst scenarios.
    writeln!(
        body,
        "<section><h2>Worst scenarios by {}</h2>",
        escape(&r.worst_by)
    )
    .expect("writing to a string");
    if r.worst.is_empty() {
        body.push_str("<p>No run has a value of this metric.</p>\n");
    }
    for w in &r.worst {
        write!(
            body,
            "<h3>Scenario {}, {}: {} = {}, {}</h3>\n<p>Fly it again: <code>{}</code></p>\n",
            w.scenario,
            escape(&w.controller),
            escape(&r.worst_by),
            w.value.map_or("-".to_string(), |v| format!("{v:.4e}")),
            escape(&w.outcome),
            escape(&w.replay)
        )
        .expect("writing to a string");
        add_figure(&mut body, &w.figure)?;
    }
    body.push_str("</section>\n");

    // Provenance.
    write!(
        body,
        "<section><h2>Campaign and provenance</h2>\n<table><tbody>\
         <tr><th>run directory</th><td><code>{}</code></td></tr>\
         <tr><th>campaign file</th><td><code>{}</code></td></tr>\
         <tr><th>campaign SHA-256</th><td><code>{}</code></td></tr>\
         <tr><th>seed</th><td>{}</td></tr>\
         <tr><th>threads</th><td>{}</td></tr>\
         <tr><th>tool</th><td>{} {}</td></tr>\
         </tbody></table>\n<pre>{}</pre></section>\n",
        escape(&r.dir),
        escape(&m.campaign_file),
        escape(&m.campaign_sha256),
        m.seed,
        m.threads,
        escape(&m.tool),
        escape(&m.tool_version),
        escape(r.campaign_text)
    )
    .expect("writing to a string");

    Ok(format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{} {}: adaptmc report</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<main>\n{body}</main>\n</body>\n</html>\n",
        escape(&m.campaign),
        escape(&m.run_id),
    ))
}

/// The page's style: one column that fits a phone, figures that scale, tables that scroll
/// inside themselves, and print without cut figures.
const STYLE: &str = "
body{font-family:system-ui,-apple-system,'Segoe UI',sans-serif;margin:0;color:#111;background:#fff;line-height:1.45}
main{max-width:1000px;margin:0 auto;padding:1rem}
h1 small{font-weight:normal;color:#444;font-size:.6em}
figure{margin:1rem 0;break-inside:avoid}
figure svg{display:block;width:100%;height:auto}
figcaption{font-size:.9rem;color:#333}
.maps{display:grid;grid-template-columns:repeat(auto-fit,minmax(min(100%,420px),1fr));gap:0 1rem}
.table{overflow-x:auto}
table{border-collapse:collapse;font-size:.9rem;margin:.5rem 0}
th,td{border-bottom:1px solid #ccc;padding:.25rem .5rem;text-align:left;vertical-align:top}
td.n{text-align:right;font-variant-numeric:tabular-nums}
code,pre{font-family:ui-monospace,'DejaVu Sans Mono',monospace;font-size:.85rem;overflow-wrap:anywhere}
pre{white-space:pre-wrap;background:#f5f5f5;padding:.5rem}
.PASS{color:#006b4f}.FAIL,.ERROR{color:#b34700;font-weight:bold}.INCONCLUSIVE{color:#8a5a00}
@media print{main{max-width:none}a{color:inherit}section{break-inside:auto}}
";

fn table(head: &[&str], rows: &[Vec<String>]) -> String {
    let mut out = String::from("<div class=\"table\"><table><thead><tr>");
    for h in head {
        write!(out, "<th>{}</th>", escape(h)).expect("writing to a string");
    }
    out.push_str("</tr></thead><tbody>");
    for row in rows {
        out.push_str("<tr>");
        for cell in row {
            let numeric = cell.trim_end_matches('%').trim().parse::<f64>().is_ok();
            let class = if numeric { " class=\"n\"" } else { "" };
            write!(out, "<td{class}>{}</td>", escape(cell)).expect("writing to a string");
        }
        out.push_str("</tr>");
    }
    out.push_str("</tbody></table></div>\n");
    out
}

fn percent(v: f64) -> String {
    if v.is_finite() {
        format!("{:.2} %", 100.0 * v)
    } else {
        "-".into()
    }
}

fn failure_table(summaries: &[ControllerSummary]) -> String {
    let confidence = summaries.first().map_or(0.95, |s| s.confidence);
    let rows: Vec<Vec<String>> = summaries
        .iter()
        .map(|s| {
            vec![
                s.controller.clone(),
                s.runs.to_string(),
                s.failures.to_string(),
                percent(s.failure_rate),
                format!(
                    "{} to {}",
                    percent(s.failure_rate_lower),
                    percent(s.failure_rate_upper)
                ),
            ]
        })
        .collect();
    let interval = format!("{:.0} % interval (Clopper–Pearson)", 100.0 * confidence);
    table(
        &["controller", "runs", "failed", "failure rate", &interval],
        &rows,
    )
}

fn failure_figure(summaries: &[ControllerSummary]) -> Figure {
    let names: Vec<String> = summaries.iter().map(|s| s.controller.clone()).collect();
    let intervals: Vec<(f64, f64, f64, f64)> = summaries
        .iter()
        .enumerate()
        .map(|(i, s)| {
            (
                i as f64,
                s.failure_rate_lower,
                s.failure_rate,
                s.failure_rate_upper,
            )
        })
        .collect();
    let high = summaries
        .iter()
        .map(|s| s.failure_rate_upper)
        .filter(|v| v.is_finite())
        .fold(0.0_f64, f64::max);
    let confidence = summaries.first().map_or(0.95, |s| s.confidence);
    let mut description = format!(
        "Failure rate of each controller with its two-sided {:.0} % Clopper–Pearson interval.",
        100.0 * confidence
    );
    for s in summaries {
        write!(
            description,
            " {}: {} of {} failed, {} ({} to {}).",
            s.controller,
            s.failures,
            s.runs,
            percent(s.failure_rate),
            percent(s.failure_rate_lower),
            percent(s.failure_rate_upper)
        )
        .expect("writing to a string");
    }
    Figure {
        title: "Failure rate per controller".into(),
        description,
        panels: vec![Panel {
            x_label: format!("failure rate ({:.0} % interval)", 100.0 * confidence),
            y_label: String::new(),
            x_range: Some((0.0, (high * 1.1).clamp(0.05, 1.0))),
            y_categories: Some(names.clone()),
            series: vec![Series {
                label: String::new(),
                color: 1,
                data: Data::Intervals(intervals),
            }],
            ..Panel::default()
        }],
        size: (900, (120 + 50 * names.len()) as u32),
    }
}

/// Markers and colours of the outcomes, in the order they are drawn.
fn outcome_style(outcome: &str, failed: bool) -> (usize, Marker) {
    match (failed, outcome) {
        (false, "bounded") => (3, Marker::Circle),
        (false, _) => (1, Marker::Square),
        (true, "diverged" | "non_finite") => (2, Marker::Cross),
        (true, _) => (4, Marker::Triangle),
    }
}

/// Empirical CDFs of one metric, a line per controller; `None` when no run has it.
fn cdf_figure(runs: &RunsTable, metric: &str) -> Option<Figure> {
    let column = runs.floats.get(metric)?;
    let mut series = Vec::new();
    let mut description = format!("Empirical cumulative distribution of {metric} per controller.");
    let mut all_positive = true;
    let (mut lo, mut hi) = (f64::INFINITY, 0.0_f64);
    for (k, controller) in runs.controllers().iter().enumerate() {
        let values: Vec<f64> = runs
            .rows_of(controller)
            .into_iter()
            .filter_map(|i| column[i])
            .collect();
        let mut finite: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        finite.sort_by(f64::total_cmp);
        if values.is_empty() {
            continue;
        }
        let n = values.len() as f64;
        let mut points = Vec::with_capacity(2 * finite.len());
        for (i, v) in finite.iter().enumerate() {
            points.push((*v, i as f64 / n));
            points.push((*v, (i + 1) as f64 / n));
        }
        all_positive &= finite.iter().all(|v| *v > 0.0);
        if let (Some(a), Some(b)) = (finite.first(), finite.last()) {
            lo = lo.min(*a);
            hi = hi.max(*b);
        }
        let median = finite.get(finite.len() / 2).copied().unwrap_or(f64::NAN);
        write!(
            description,
            " {controller}: {} runs, median {median:.4e}{}.",
            values.len(),
            match values.len() - finite.len() {
                0 => String::new(),
                k => format!(", {k} not finite (not drawn; the curve stops short of 1)"),
            }
        )
        .expect("writing to a string");
        series.push(Series {
            label: controller.clone(),
            color: k + 1,
            data: if k % 2 == 0 {
                Data::Line(points)
            } else {
                Data::Dashed(points)
            },
        });
    }
    if series.is_empty() {
        return None;
    }
    let log_x = all_positive && lo > 0.0 && hi / lo > 100.0;
    Some(Figure {
        title: format!("Distribution of {metric}"),
        description,
        panels: vec![Panel {
            x_label: if log_x {
                format!("{metric} (log scale)")
            } else {
                metric.to_string()
            },
            y_label: "fraction of runs ≤ x".into(),
            y_range: Some((0.0, 1.02)),
            log_x,
            series,
            ..Panel::default()
        }],
        size: (900, 440),
    })
}

/// The robustness map of one controller: its runs at the two map parameters, by outcome.
fn map_figure(r: &Report, controller: &str) -> Figure {
    let (xs, ys) = (&r.runs.floats[&r.map.0], &r.runs.floats[&r.map.1]);
    let rows = r.runs.rows_of(controller);
    // (outcome, failed, points)
    type Group = (String, bool, Vec<(f64, f64)>);
    let mut groups: Vec<Group> = Vec::new();
    for &i in &rows {
        let (Some(x), Some(y)) = (xs[i], ys[i]) else {
            continue;
        };
        let (outcome, failed) = (&r.outcomes[i], r.runs.failed[i]);
        match groups.iter_mut().find(|g| g.0 == *outcome && g.1 == failed) {
            Some(g) => g.2.push((x, y)),
            None => groups.push((outcome.clone(), failed, vec![(x, y)])),
        }
    }
    groups.sort_by(|a, b| a.1.cmp(&b.1).then(a.0.cmp(&b.0)));
    let mut description = format!(
        "Robustness map of {controller}: its {} runs at their {} (x) and {} (y).",
        rows.len(),
        r.map.0,
        r.map.1
    );
    let series = groups
        .into_iter()
        .map(|(outcome, failed, points)| {
            let label = format!("{outcome}{}", if failed { ", failed" } else { ", passed" });
            write!(description, " {label}: {} runs.", points.len()).expect("writing");
            let (color, marker) = outcome_style(&outcome, failed);
            Series {
                label,
                color,
                data: Data::Points(points, marker),
            }
        })
        .collect();
    Figure {
        title: format!("{controller}: outcome by {} and {}", r.map.0, r.map.1),
        description,
        panels: vec![Panel {
            x_label: r.map.0.clone(),
            y_label: r.map.1.clone(),
            series,
            ..Panel::default()
        }],
        size: (480, 420),
    }
}

fn comparison_table(comparisons: &[PairComparison]) -> String {
    if comparisons.is_empty() {
        return "<p>One controller: nothing to compare.</p>\n".into();
    }
    let num = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4e}"));
    let rows: Vec<Vec<String>> = comparisons
        .iter()
        .map(|p| {
            vec![
                format!("{} vs {}", p.a, p.b),
                p.scenarios.to_string(),
                p.both_failed.to_string(),
                p.only_a_failed.to_string(),
                p.only_b_failed.to_string(),
                format!("{:.4}", p.mcnemar_p),
                num(p.median_diff_delay_margin_ms),
                num(p.median_diff_ise_theta),
            ]
        })
        .collect();
    format!(
        "<p>Every two controllers on the same scenarios: runs where both failed, where only \
         one did, the exact McNemar p-value of the difference, and the median over scenarios \
         of a − b.</p>\n{}",
        table(
            &[
                "a vs b",
                "scenarios",
                "both failed",
                "only a",
                "only b",
                "McNemar p",
                "median Δ delay margin (ms)",
                "median Δ ise_theta",
            ],
            &rows,
        )
    )
}

fn gate_section(g: &Value) -> String {
    let text = |v: &Value| v.as_str().unwrap_or("-").to_string();
    let passed = g["passed"].as_bool() == Some(true);
    let mut out = format!(
        "<section><h2>Gate: <span class=\"{0}\">{0}</span></h2>\n<p>Gated {1}, baseline {2}.</p>\n",
        if passed { "PASS" } else { "FAIL" },
        escape(&text(&g["gated_utc"])),
        escape(g["baseline"].as_str().unwrap_or("none")),
    );
    out.push_str("<div class=\"table\"><table><thead><tr><th>verdict</th><th>rule</th><th>controller</th><th>detail</th></tr></thead><tbody>");
    for v in g["verdicts"].as_array().into_iter().flatten() {
        let status = text(&v["status"]);
        write!(
            out,
            "<tr><td class=\"{0}\">{0}</td><td>{1}</td><td>{2}</td><td>{3}</td></tr>",
            escape(&status),
            escape(&text(&v["label"])),
            escape(&text(&v["controller"])),
            escape(&text(&v["detail"])),
        )
        .expect("writing to a string");
    }
    out.push_str("</tbody></table></div></section>\n");
    out
}

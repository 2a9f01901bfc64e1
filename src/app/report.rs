//! `adaptmc report`: a run directory as one self-contained HTML file.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};

use super::Exit;
use super::replay::campaign_of;
use super::show::{read_gate, read_rows, worst};
use crate::cli::ReportArgs;
use adaptmc::plot::trace::{Events, figure};
use adaptmc::report::{Report, Worst, html};
use adaptmc::run::{fly_one, open_complete};
use adaptmc::summary::METRICS;
use adaptmc::table::Trace;
use adaptmc::table::read::RunsTable;
use adaptmc::table::runs::COLUMNS;

/// The report's file in the run directory unless `--out` names another.
pub const REPORT_FILE: &str = "report.html";

pub fn run(args: &ReportArgs) -> Result<Exit> {
    let out = run_quietly(args)?;
    println!(
        "report of {} written to {}",
        args.dir.display(),
        out.display()
    );
    Ok(Exit::Ok)
}

/// Writes the report (whole, or not at all) and says where.
pub fn run_quietly(args: &ReportArgs) -> Result<PathBuf> {
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| args.dir.join(REPORT_FILE));
    let text = render(args)?;
    adaptmc::run::dir::write_atomic(&out, text.as_bytes())
        .with_context(|| format!("writing the report to {}", out.display()))?;
    Ok(out)
}

/// The report of the run in `args.dir` as HTML.
pub fn render(args: &ReportArgs) -> Result<String> {
    let dir = args.dir.as_path();
    if !METRICS.contains(&args.worst_by.as_str()) {
        bail!(
            "--worst-by {}: not a metric of the runs table; use one of {}",
            args.worst_by,
            METRICS.join(", ")
        );
    }
    let (manifest, parts) = open_complete(dir)?;
    let runs = RunsTable::read(&parts)?;
    let map = map_columns(args.map.as_deref(), &runs)?;
    let summaries = adaptmc::table::summary::read(&dir.join("summary.parquet"))?;
    let comparisons = adaptmc::table::summary::read_comparisons(&dir.join("comparisons.parquet"))?;
    let gate = read_gate(dir)?;
    let campaign = campaign_of(dir, &manifest)?;
    let campaign_path = dir.join("campaign.toml");
    let campaign_text = std::fs::read_to_string(&campaign_path)
        .with_context(|| format!("reading {}", campaign_path.display()))?;
    let rows = read_rows(&parts, &args.worst_by)?;
    let outcomes: Vec<String> = rows.iter().map(|r| r.outcome.clone()).collect();
    let sampler = campaign.sampler()?;
    let plant = &campaign.model.plant;
    let worst = worst(&rows, &args.worst_by, args.worst)
        .into_iter()
        .map(|row| {
            let c = campaign
                .controllers
                .iter()
                .position(|c| c.name == row.controller)
                .with_context(|| {
                    format!(
                        "controller {} of the runs table is not in campaign.toml",
                        row.controller
                    )
                })?;
            let scenario = campaign.scenario(&sampler, row.scenario as usize);
            let mut trace = Some(Trace::new(&plant.state_names, plant.p(), plant.m()));
            let flown = fly_one(&campaign, &scenario, c, &mut trace);
            let trace = trace.expect("traced");
            let events = Events::of(&campaign.flight(&scenario, c), &flown.metrics);
            let title = format!(
                "scenario {}, {}: {}",
                row.scenario,
                row.controller,
                flown.metrics.outcome.as_str()
            );
            Ok(Worst {
                scenario: row.scenario,
                controller: row.controller.clone(),
                value: row.value,
                outcome: row.failure_reason.clone().map_or(row.outcome.clone(), |r| {
                    format!("{}, failed: {r}", row.outcome)
                }),
                replay: format!(
                    "adaptmc replay {} --scenario {} --controller {} --plot scenario-{}.svg",
                    dir.display(),
                    row.scenario,
                    row.controller,
                    row.scenario
                ),
                figure: figure(&trace, &title, &events),
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let report = Report {
        dir: dir.display().to_string(),
        manifest: &manifest,
        campaign_text: &campaign_text,
        summaries: &summaries,
        comparisons: &comparisons,
        runs: &runs,
        outcomes: &outcomes,
        map,
        gate: gate.as_ref(),
        worst_by: args.worst_by.clone(),
        worst,
        previous: args.previous.clone(),
    };
    Ok(html(&report)?)
}

/// The robustness map's two columns: `--map X,Y`, each a scenario parameter the runs table
/// holds as numbers.
fn map_columns(map: Option<&str>, runs: &RunsTable) -> Result<(String, String)> {
    let end = COLUMNS
        .iter()
        .position(|c| c.name == "ise_theta")
        .expect("a listed column");
    let choices: Vec<&str> = COLUMNS[..end]
        .iter()
        .map(|c| c.name)
        .filter(|n| runs.floats.contains_key(*n))
        .collect();
    let text = map.unwrap_or("delay_ms,theta_star_scale");
    let names: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y] = names[..] else {
        bail!("--map {text}: give two scenario columns as X,Y, like delay_ms,theta_star_scale");
    };
    for name in [x, y] {
        if !choices.contains(&name) {
            bail!(
                "--map {text}: {name} is not a numeric scenario column of this run; use two of {}",
                choices.join(", ")
            );
        }
    }
    Ok((x.to_string(), y.to_string()))
}

//! `adaptmc replay`: one row of a finished run flown again from its scenario, compared column
//! by column with the stored row.

use anyhow::{Context, Result, bail};
use serde_json::json;

use super::simulate::write_trace;
use super::{Exit, metrics_json};
use std::path::Path;

use crate::cli::ReplayArgs;
use adaptmc::campaign::Campaign;
use adaptmc::plot::trace::Events;
use adaptmc::run::manifest::Manifest;
use adaptmc::run::{fly_one, open_complete};
use adaptmc::table::Trace;
use adaptmc::table::read::same_values;
use adaptmc::table::runs::{COLUMNS, Row, batch, find_row};

/// The campaign a run directory flew: its copy of the campaign file, checked against the
/// manifest, with the run's samples and seed.
pub(super) fn campaign_of(dir: &Path, manifest: &Manifest) -> Result<Campaign> {
    let source_path = dir.join("campaign.toml");
    let text = std::fs::read_to_string(&source_path)
        .with_context(|| format!("reading {}", source_path.display()))?;
    let mut campaign = Campaign::from_toml(&source_path.display().to_string(), &text)?;
    if campaign.sha256 != manifest.campaign_sha256 {
        bail!(
            "{} does not match the manifest's campaign_sha256: the run directory was changed",
            source_path.display()
        );
    }
    campaign.samples = manifest.samples;
    campaign.seed = manifest.seed;
    Ok(campaign)
}

pub fn run(args: &ReplayArgs) -> Result<Exit> {
    let (manifest, parts) = open_complete(&args.dir)?;
    let campaign = campaign_of(&args.dir, &manifest)?;
    let c = campaign
        .controllers
        .iter()
        .position(|c| c.name == args.controller)
        .with_context(|| {
            let names: Vec<&str> = campaign
                .controllers
                .iter()
                .map(|c| c.name.as_str())
                .collect();
            format!(
                "--controller {} is not in this run; it has {}",
                args.controller,
                names.join(", ")
            )
        })?;
    let index = args.scenario as usize;
    if index >= campaign.samples {
        bail!(
            "--scenario {index} is out of range: this run has scenarios 0 to {}",
            campaign.samples - 1
        );
    }
    let sampler = campaign.sampler()?;
    let scenario = campaign.scenario(&sampler, index);
    let plant = &campaign.model.plant;
    let mut trace = (args.files.trace.is_some() || args.files.plot.is_some())
        .then(|| Trace::new(&plant.state_names, plant.p(), plant.m()));
    let result = fly_one(&campaign, &scenario, c, &mut trace);
    let metrics = &result.metrics;
    if let Some(trace) = &trace {
        let title = format!(
            "{}, scenario {index}, {}: {}",
            campaign.name,
            args.controller,
            metrics.outcome.as_str()
        );
        let events = Events::of(&campaign.flight(&scenario, c), metrics);
        write_trace(
            trace,
            args.files.trace.as_deref(),
            args.files.plot.as_deref(),
            &title,
            &events,
        )?;
    }
    let row = Row {
        campaign: &campaign.name,
        run_id: &manifest.run_id,
        seed: campaign.seed,
        scenario: &scenario,
        controller: &campaign.controllers[c].name,
        command_kind: campaign.command.kind.name(),
        reset_threshold: campaign.reset_threshold(&scenario, c),
        metrics,
        failure: result.failure.clone(),
        delay_margin: result.delay_margin,
    };
    let replayed = batch(&[row])?;
    let part = manifest
        .parts
        .iter()
        .zip(&parts)
        .find(|(p, _)| (p.scenarios[0]..p.scenarios[1]).contains(&{ index }))
        .map(|(_, path)| path);
    let stored = part
        .map(|path| find_row(path, index as i64, &args.controller))
        .transpose()?
        .flatten()
        .with_context(|| {
            format!(
                "no stored row for scenario {index}, controller {}",
                args.controller
            )
        })?;
    // By value and by name: a file another tool rewrote (pyarrow, Polars) holds the same
    // values in its own encoding, and perhaps in another column order.
    let mut differences: Vec<&str> = Vec::new();
    for (i, column) in COLUMNS.iter().enumerate() {
        let same = match stored.column_by_name(column.name) {
            Some(kept) => same_values(kept, replayed.column(i))?,
            None => false,
        };
        if !same {
            differences.push(column.name);
        }
    }
    if args.json {
        let mut out = metrics_json(metrics);
        for (key, value) in [
            ("scenario", json!(index)),
            ("controller", json!(args.controller)),
            ("failed", json!(result.failure.is_some())),
            (
                "delay_margin_ms",
                json!(result.delay_margin.map(|(m, _)| m)),
            ),
            ("matches_stored_row", json!(differences.is_empty())),
            ("differences", json!(differences)),
        ] {
            out.insert(key.into(), value);
        }
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!(
            "scenario {index}, controller {}: delay {} ms, theta* x {:.4}, step {:.4} rad\n",
            args.controller, scenario.delay_ms, scenario.theta_star_scale, scenario.step_rad
        );
        println!("  {:<24} {:>24} {:>24}", "column", "stored", "replayed");
        for column in COLUMNS {
            let show = |b: &arrow::array::RecordBatch| {
                b.column_by_name(column.name)
                    .and_then(|c| arrow::util::display::array_value_to_string(c, 0).ok())
                    .unwrap_or_else(|| "?".into())
            };
            let mark = if differences.contains(&column.name) {
                "  <- differs"
            } else {
                ""
            };
            println!(
                "  {:<24} {:>24} {:>24}{mark}",
                column.name,
                show(&stored),
                show(&replayed)
            );
        }
        if differences.is_empty() {
            println!("\nthe replay matches the stored row exactly");
        } else {
            println!("\nthe replay differs in: {}", differences.join(", "));
        }
    }
    Ok(if differences.is_empty() {
        Exit::Ok
    } else {
        Exit::Failed
    })
}

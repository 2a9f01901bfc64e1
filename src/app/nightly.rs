//! `adaptmc nightly`: every nightly campaign run into `<results>/<campaign>/<date>/`, gated
//! against its own rules and against the previous night's run, one JUnit file for all.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::gate::print_verdicts;
use crate::campaign::Campaign;
use crate::cli::NightlyArgs;
use crate::gate::{self, Check, MissingBaseline, Rule, Status, Suite, Verdict, junit_xml};
use crate::run::{self, ProgressMode, RunOptions, open_complete};
use crate::table::read::RunsTable;

pub fn run(args: &NightlyArgs) -> Result<u8> {
    let date = match &args.date {
        Some(d) => d
            .parse::<jiff::civil::Date>()
            .map_err(|e| anyhow::anyhow!("--date {d}: {e}; give YYYY-MM-DD"))?
            .to_string(),
        None => jiff::Timestamp::now().strftime("%Y-%m-%d").to_string(),
    };
    let nightly = nightly_campaigns(&args.campaigns)?;
    let mut suites = Vec::new();
    for (campaign, mut rules) in nightly {
        let root = args.results.join(&campaign.name);
        let baseline = previous_run(&root)?;
        if !rules
            .iter()
            .any(|r| matches!(r.check, Check::Regression { .. }))
        {
            rules.push(Rule {
                index: rules.len() + 1,
                name: Some("no regression vs the previous night".into()),
                controller: None,
                check: Check::Regression { confidence: 0.95 },
            });
        }
        let out = run::dir::claim_fresh(&root.join(&date))?;
        let options = RunOptions {
            threads: args.threads.map(|t| t as usize),
            progress: if args.quiet {
                ProgressMode::Quiet
            } else {
                ProgressMode::Auto
            },
            ..RunOptions::new(out.clone(), run::new_run_id())
        };
        run::run(&campaign, &options)?;
        let current = RunsTable::read(&open_complete(&out)?.1)?;
        let base = baseline
            .as_deref()
            .map(|b| -> Result<RunsTable> { Ok(RunsTable::read(&open_complete(b)?.1)?) })
            .transpose()?;
        let verdicts = gate::evaluate(&rules, &current, base.as_ref(), MissingBaseline::Skip)?;
        println!(
            "{}",
            summary_line(&campaign.name, &verdicts, baseline.as_deref(), &out)
        );
        if !args.quiet {
            print_verdicts(&verdicts);
            println!();
        }
        suites.push(Suite {
            campaign: campaign.name.clone(),
            name: format!("{} {date}", campaign.name),
            verdicts,
        });
    }
    let junit = args
        .junit
        .clone()
        .unwrap_or_else(|| args.results.join(format!("nightly-{date}.xml")));
    std::fs::create_dir_all(junit.parent().unwrap_or(Path::new(".")))
        .with_context(|| format!("creating the directory of {}", junit.display()))?;
    std::fs::write(&junit, junit_xml(&suites))
        .with_context(|| format!("writing {}", junit.display()))?;
    println!("junit: {}", junit.display());
    let all: Vec<Verdict> = suites.into_iter().flat_map(|s| s.verdicts).collect();
    Ok(gate::exit_code(&all))
}

/// The campaigns marked nightly in `dir`, each with its rules, all checked before any runs.
fn nightly_campaigns(dir: &Path) -> Result<Vec<(Campaign, Vec<Rule>)>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read the campaigns directory {}", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    let mut nightly = Vec::new();
    for file in files {
        let (campaign, rules) = super::run::load(&file)?;
        if campaign.nightly {
            nightly.push((campaign, rules));
        }
    }
    if nightly.is_empty() {
        bail!(
            "no campaign in {} has nightly = true; mark one in its [campaign] table",
            dir.display()
        );
    }
    Ok(nightly)
}

/// The latest complete run under `root` (by its manifest's start time), if any.
fn previous_run(root: &Path) -> Result<Option<PathBuf>> {
    let Ok(entries) = std::fs::read_dir(root) else {
        return Ok(None);
    };
    let mut runs: Vec<(String, PathBuf)> = entries
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter_map(|dir| {
            let (m, _) = open_complete(&dir).ok()?;
            Some((format!("{} {}", m.started_utc, m.run_id), dir))
        })
        .collect();
    runs.sort();
    Ok(runs.pop().map(|(_, dir)| dir))
}

fn summary_line(name: &str, verdicts: &[Verdict], baseline: Option<&Path>, out: &Path) -> String {
    let count = |s: Status| verdicts.iter().filter(|v| v.status == s).count();
    let verdict = if gate::exit_code(verdicts) == 0 {
        "PASS"
    } else {
        "FAIL"
    };
    format!(
        "nightly {name}: {verdict} ({} pass, {} fail, {} inconclusive, {} skipped); baseline {}; results {}",
        count(Status::Pass),
        count(Status::Fail),
        count(Status::Inconclusive),
        count(Status::Skip),
        baseline.map_or("none (first night)".to_string(), |b| b
            .display()
            .to_string()),
        out.display()
    )
}

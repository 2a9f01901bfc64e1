//! `adaptmc nightly`: every nightly campaign run into `<results>/<campaign>/<date>/`, gated
//! against its own rules and against the previous night's run, one JUnit file for all.

use std::io::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};

use super::Exit;
use super::gate::print_verdicts;
use super::progress::Progress;
use super::report::REPORT_FILE;
use crate::cli::{NightlyArgs, ReportArgs};
use adaptmc::campaign::Campaign;
use adaptmc::gate::{self, Check, Rule, Status, Suite, Verdict, junit_xml};
use adaptmc::run::baseline::{self, Identity};
use adaptmc::run::{self, RunOptions, open_complete};
use adaptmc::table::read::RunsTable;
use adaptmc::text::count;

pub fn run(args: &NightlyArgs) -> Result<Exit> {
    let date = match &args.date {
        Some(d) => d
            .parse::<jiff::civil::Date>()
            .map_err(|e| anyhow::anyhow!("--date {d}: {e}; give YYYY-MM-DD"))?
            .to_string(),
        None => jiff::Timestamp::now().strftime("%Y-%m-%d").to_string(),
    };
    // A bad --threads is the night's error, before any campaign flies.
    args.fly.threads.get()?;
    let mut suites = Vec::new();
    for entry in nightly_campaigns(&args.campaigns, &args.only)? {
        let suite = match entry {
            Ok((campaign, rules)) => {
                let name = campaign.name.clone();
                night(args, &date, campaign, rules).unwrap_or_else(|e| error(&name, &date, &e))
            }
            Err((file, e)) => {
                let name = file
                    .file_stem()
                    .map_or("campaign".into(), |s| s.to_string_lossy().into_owned());
                error(&name, &date, &e)
            }
        };
        suites.push(suite);
    }
    let junit = match &args.junit {
        Some(path) => {
            std::fs::create_dir_all(path.parent().unwrap_or(Path::new(".")))
                .with_context(|| format!("creating the directory of {}", path.display()))?;
            std::fs::write(path, junit_xml(&suites))
                .with_context(|| format!("writing {}", path.display()))?;
            path.clone()
        }
        None => write_fresh(&args.results, &date, &junit_xml(&suites))?,
    };
    println!("{}", night_line(&date, &suites));
    println!("junit: {}", junit.display());
    let all: Vec<Verdict> = suites.into_iter().flat_map(|s| s.verdicts).collect();
    Ok(gate::overall(&all).into())
}

/// One campaign's night: its run into `<results>/<campaign>/<date>`, gated against its rules
/// and its baseline night.
fn night(
    args: &NightlyArgs,
    date: &str,
    mut campaign: Campaign,
    mut rules: Vec<Rule>,
) -> Result<Suite> {
    if let Some(n) = args.fly.samples {
        campaign.samples = n as usize;
    }
    let root = args.results.join(&campaign.name);
    let tonight = Identity {
        campaign: campaign.name.clone(),
        sha256: campaign.sha256.clone(),
        samples: campaign.samples,
    };
    let chosen = baseline::previous_night(&root, date, &tonight);
    if let Some(c) = chosen.as_ref().filter(|c| !c.differences.is_empty()) {
        eprintln!(
            "warning: nightly {}: no earlier night flew this campaign file with {} scenarios; \
             the baseline {} differs: {}",
            campaign.name,
            campaign.samples,
            c.dir.display(),
            c.differences.join("; ")
        );
    }
    if !gate::uses_baseline(&rules) {
        rules.push(Rule {
            index: rules.len() + 1,
            name: Some("no regression vs the previous night".into()),
            controller: None,
            check: Check::Regression { confidence: 0.95 },
        });
    }
    let out = run::dir::claim_fresh(&root.join(date))?;
    let options = RunOptions {
        threads: args.fly.threads.get()?,
        ..RunOptions::new(out.clone(), run::new_run_id())
    };
    let progress = Progress::new(args.fly.quiet);
    let report = run::run(&campaign, &options, &progress);
    progress.finish();
    report?;
    let current = RunsTable::read(&open_complete(&out)?.1)?;
    let base = chosen
        .as_ref()
        .map(|c| -> Result<RunsTable> { Ok(RunsTable::read(&open_complete(&c.dir)?.1)?) })
        .transpose()?;
    let verdicts = gate::evaluate(
        &rules,
        &current,
        base.as_ref(),
        "no earlier complete night of this campaign (the first night)",
        gate::Bounds::Fixed,
    )?;
    super::gate::record(
        &out,
        &open_complete(&out)?.0,
        chosen.as_ref().map(|c| c.dir.as_path()),
        &verdicts,
    )?;
    for w in verdicts.iter().filter_map(|v| v.warning.as_ref()) {
        eprintln!("warning: nightly {}: {w}", campaign.name);
    }
    // The night's report, linking the baseline night's; the verdicts stand without it.
    let previous = chosen
        .as_ref()
        .map(|c| c.dir.join(REPORT_FILE))
        .filter(|p| p.is_file())
        .map(|p| relative_to_sibling(&p, &out));
    let report = ReportArgs {
        dir: out.clone(),
        out: None,
        map: None,
        worst_by: "ise_theta".into(),
        worst: 3,
        previous,
    };
    if let Err(e) = super::report::run_quietly(&report) {
        eprintln!("warning: nightly {}: no report: {e:#}", campaign.name);
    }
    println!(
        "{}",
        summary_line(
            &campaign.name,
            &verdicts,
            chosen.as_ref().map(|c| c.dir.as_path()),
            &out
        )
    );
    if !args.fly.quiet {
        print_verdicts(&verdicts, &out);
        println!();
    }
    Ok(Suite {
        campaign: campaign.name.clone(),
        name: format!("{} {date}", campaign.name),
        verdicts,
    })
}

/// `path` as a link from a file in `dir`: `../<night>/report.html` for another night of the
/// same campaign, else the path as it is.
fn relative_to_sibling(path: &Path, dir: &Path) -> String {
    let night = path.parent().filter(|p| p.parent() == dir.parent());
    match night.and_then(Path::file_name) {
        Some(name) => format!("../{}/{REPORT_FILE}", name.to_string_lossy()),
        None => path.display().to_string(),
    }
}

/// The night of a campaign that did not load or run: its ERROR line and suite.
fn error(name: &str, date: &str, e: &anyhow::Error) -> Suite {
    let message = format!("{e:#}");
    println!("nightly {name}: ERROR: {message}");
    Suite {
        campaign: name.to_string(),
        name: format!("{name} {date}"),
        verdicts: vec![Verdict::error(name, message)],
    }
}

/// A campaign of the night, or the file that would not load and why.
type Entry = std::result::Result<(Campaign, Vec<Rule>), (PathBuf, anyhow::Error)>;

/// The campaigns marked nightly in `dir` (only those named in `only`, when given), each with
/// its rules, and the files that do not load (their stem in `only`, when given).
fn nightly_campaigns(dir: &Path, only: &[String]) -> Result<Vec<Entry>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read the campaigns directory {}", dir.display()))?
        .filter_map(Result::ok)
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    let wanted = |name: &str| only.is_empty() || only.iter().any(|o| o == name);
    let mut entries = Vec::new();
    let mut nightly_names = Vec::new();
    for file in files {
        match super::run::load(&file) {
            Ok((campaign, rules)) if campaign.nightly => {
                nightly_names.push(campaign.name.clone());
                if wanted(&campaign.name) {
                    entries.push(Ok((campaign, rules)));
                }
            }
            Ok(_) => {}
            Err(e) => {
                let stem = file.file_stem().map(|s| s.to_string_lossy().into_owned());
                if stem.as_deref().is_some_and(wanted) {
                    entries.push(Err((file, e)));
                }
            }
        }
    }
    if let Some(missing) = only.iter().find(|o| !nightly_names.contains(o)) {
        let broken = entries.iter().any(|e| {
            e.as_ref()
                .err()
                .and_then(|(f, _)| f.file_stem())
                .is_some_and(|s| s.to_string_lossy() == missing.as_str())
        });
        if !broken {
            bail!(
                "--only {missing}: no campaign in {} named {missing} has nightly = true; the \
                 nightly campaigns are {}",
                dir.display(),
                if nightly_names.is_empty() {
                    "none".to_string()
                } else {
                    nightly_names.join(", ")
                }
            );
        }
    }
    if entries.is_empty() {
        bail!(
            "no campaign in {} has nightly = true; mark one in its [campaign] table",
            dir.display()
        );
    }
    Ok(entries)
}

/// Writes the night's JUnit file as `<results>/nightly-<date>.xml`, or `-2`, `-3`, ... when
/// an earlier run that night wrote one: each run keeps its own.
fn write_fresh(results: &Path, date: &str, xml: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(results).with_context(|| format!("creating {}", results.display()))?;
    for k in 1u32.. {
        let name = if k == 1 {
            format!("nightly-{date}.xml")
        } else {
            format!("nightly-{date}-{k}.xml")
        };
        let path = results.join(name);
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
        {
            Ok(mut f) => {
                f.write_all(xml.as_bytes())
                    .with_context(|| format!("writing {}", path.display()))?;
                return Ok(path);
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e).with_context(|| format!("writing {}", path.display())),
        }
    }
    unreachable!("some suffix is free")
}

fn summary_line(name: &str, verdicts: &[Verdict], baseline: Option<&Path>, out: &Path) -> String {
    let count = |s: Status| verdicts.iter().filter(|v| v.status == s).count();
    format!(
        "nightly {name}: {} ({} pass, {} fail, {} inconclusive, {} skipped); baseline {}; results {}",
        verdict_word(verdicts),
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

fn verdict_word(verdicts: &[Verdict]) -> &'static str {
    match gate::overall(verdicts) {
        gate::Overall::Passed => "PASS",
        gate::Overall::Failed => "FAIL",
        gate::Overall::Error => "ERROR",
    }
}

/// The night in one line: every campaign's verdict.
fn night_line(date: &str, suites: &[Suite]) -> String {
    let each: Vec<String> = suites
        .iter()
        .map(|s| format!("{} {}", s.campaign, verdict_word(&s.verdicts)))
        .collect();
    let all: Vec<Verdict> = suites.iter().flat_map(|s| s.verdicts.clone()).collect();
    format!(
        "night {date}: {} ({}: {})",
        verdict_word(&all),
        count(suites.len(), "campaign"),
        each.join(", ")
    )
}

//! Nights and stored runs as a release manager meets them: which night is the baseline, a
//! broken campaign among good ones, two nights on one date, and `show` and `latest`.

use std::path::Path;
use std::process::Output;

use crate::support::SMOKE;

/// Runs adaptmc in `root` (a temporary directory holding campaigns/ and results/).
fn adaptmc_in(root: &Path, args: &[&str]) -> Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_adaptmc"))
        .args(args)
        .current_dir(root)
        .output()
        .expect("the adaptmc binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// A root with campaigns/smoke.toml (the shipped smoke campaign, or `smoke` when given).
fn root_with_smoke(smoke: Option<&str>) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("campaigns")).unwrap();
    let text = smoke.map_or_else(|| std::fs::read_to_string(SMOKE).unwrap(), str::to_string);
    std::fs::write(dir.path().join(SMOKE), text).unwrap();
    dir
}

/// Flies the campaign file `file` (relative to `root`) with `samples` into `out`.
fn run_into(root: &Path, file: &str, samples: &str, out: &str) {
    let o = adaptmc_in(
        root,
        &["run", file, "--samples", samples, "--out", out, "--quiet"],
    );
    assert!(o.status.success(), "{}", text(&o.stderr));
}

fn nightly(root: &Path, date: &str, extra: &[&str]) -> Output {
    let mut args = vec!["nightly", "--quiet", "--date", date];
    args.extend_from_slice(extra);
    adaptmc_in(root, &args)
}

#[test]
fn a_night_compares_with_the_latest_earlier_like_night() {
    let dir = root_with_smoke(None);
    let root = dir.path();
    let changed = root.join("changed.toml");
    let smoke = std::fs::read_to_string(SMOKE).unwrap();
    std::fs::write(&changed, format!("{smoke}\n# a changed campaign file\n")).unwrap();
    run_into(
        root,
        "campaigns/smoke.toml",
        "50",
        "results/smoke/2026-12-10",
    );
    run_into(root, "changed.toml", "50", "results/smoke/2026-12-12");
    run_into(root, "campaigns/smoke.toml", "3", "results/smoke/tiny");
    run_into(
        root,
        "campaigns/smoke.toml",
        "50",
        "results/smoke/2026-12-20",
    );

    // The manual run, the later night and the changed file are passed over.
    let o = nightly(root, "2026-12-14", &[]);
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    assert!(out.contains("baseline results/smoke/2026-12-10;"), "{out}");
    let kept = std::fs::read_to_string(root.join("results/smoke/2026-12-14/gate.json")).unwrap();
    assert!(
        kept.contains("exact McNemar on the same scenarios"),
        "{kept}"
    );
    assert!(!err.contains("warning"), "{err}");

    // show on the night prints the summary `run` prints for the same campaign, and the
    // night's verdicts.
    let o = adaptmc_in(root, &["run", "campaigns/smoke.toml", "--out", "manual"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let printed = text(&o.stdout);
    let (_, tables) = printed.split_once("\n\n").unwrap();
    let o = adaptmc_in(root, &["show", "results/smoke/2026-12-14"]);
    let shown = text(&o.stdout);
    assert!(shown.contains(tables.trim_end()), "{tables}\n---\n{shown}");
    assert!(
        shown.contains("gate verdicts (")
            && shown.contains("baseline results/smoke/2026-12-10): PASS"),
        "{shown}"
    );
    assert!(
        shown.contains("failure reasons\n") && shown.contains("10 worst by ise_theta"),
        "{shown}"
    );

    // Without a like night, the nearest earlier one, with a warning naming what differs.
    for gone in ["2026-12-10", "2026-12-14"] {
        std::fs::remove_dir_all(root.join("results/smoke").join(gone)).unwrap();
    }
    let o = nightly(root, "2026-12-14", &[]);
    let (out, err) = (text(&o.stdout), text(&o.stderr));
    assert_eq!(o.status.code(), Some(0), "{out}{err}");
    assert!(out.contains("baseline results/smoke/2026-12-12;"), "{out}");
    assert!(
        err.contains(
            "warning: nightly smoke: no earlier night flew this campaign file with 50 scenarios"
        ) && err.contains("its campaign file differs (SHA-256"),
        "{err}"
    );

    // Another night on the same date keeps its own directory and JUnit file (the third).
    let o = nightly(root, "2026-12-14", &[]);
    assert_eq!(o.status.code(), Some(0), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    assert!(out.contains("results results/smoke/2026-12-14-2"), "{out}");
    assert!(
        out.contains("junit: results/nightly-2026-12-14-3.xml"),
        "{out}"
    );
    for earlier in ["nightly-2026-12-14.xml", "nightly-2026-12-14-2.xml"] {
        assert!(
            root.join("results").join(earlier).exists(),
            "{earlier} is kept"
        );
    }
}

#[test]
fn a_broken_campaign_is_an_error_and_the_others_still_fly() {
    let dir = root_with_smoke(None);
    let root = dir.path();
    let smoke = std::fs::read_to_string(SMOKE).unwrap();
    std::fs::write(
        root.join("campaigns/second.toml"),
        smoke.replacen("name = \"smoke\"", "name = \"second\"", 1),
    )
    .unwrap();
    std::fs::write(root.join("campaigns/broken.toml"), "[campaign]\nname = 1\n").unwrap();
    let o = nightly(root, "2026-12-14", &[]);
    let out = text(&o.stdout);
    assert_eq!(o.status.code(), Some(2), "{out}{}", text(&o.stderr));
    assert!(out.contains("nightly broken: ERROR: "), "{out}");
    assert!(
        out.contains("nightly second: PASS") && out.contains("nightly smoke: PASS"),
        "{out}"
    );
    assert!(
        out.contains(
            "night 2026-12-14: ERROR (3 campaigns: broken ERROR, second PASS, smoke PASS)"
        ),
        "{out}"
    );
    let xml = std::fs::read_to_string(root.join("results/nightly-2026-12-14.xml")).unwrap();
    let doc = roxmltree::Document::parse(&xml).unwrap();
    let errors: Vec<_> = doc
        .descendants()
        .filter(|n| n.has_tag_name("error"))
        .collect();
    assert_eq!(errors.len(), 1, "{xml}");
    assert!(
        errors[0]
            .attribute("message")
            .unwrap()
            .contains("broken.toml"),
        "{xml}"
    );
    assert_eq!(doc.root_element().attribute("errors"), Some("1"));
    let suites = doc
        .descendants()
        .filter(|n| n.has_tag_name("testsuite"))
        .count();
    assert_eq!(suites, 3);

    // --only flies the campaigns named (--samples as many scenarios as it says), and refuses
    // a name that is not a nightly campaign.
    let o = nightly(root, "2026-12-15", &["--samples", "4", "--only", "second"]);
    let out = text(&o.stdout);
    assert!(
        out.contains("nightly second: ") && !out.contains("nightly smoke"),
        "{out}"
    );
    let manifest =
        std::fs::read_to_string(root.join("results/second/2026-12-15/manifest.json")).unwrap();
    assert!(manifest.contains("\"samples\": 4,"), "{manifest}");
    assert!(!root.join("results/smoke/2026-12-15").exists());
    let e = text(&o.stderr);
    assert!(
        e.contains("the baseline results/second/2026-12-14 differs: it flew 50 scenarios, not 4"),
        "{e}"
    );
    let o = nightly(root, "2026-12-15", &["--only", "nosuch"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("--only nosuch: no campaign"),
        "{}",
        text(&o.stderr)
    );
}

#[test]
fn show_prints_what_run_printed_and_latest_names_the_last_complete_run() {
    let dir = root_with_smoke(None);
    let root = dir.path();
    let o = adaptmc_in(root, &["run", "campaigns/smoke.toml"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let printed = text(&o.stdout);
    let (_, tables) = printed
        .split_once("\n\n")
        .expect("a header, then the tables");
    let latest = "results/smoke/latest";
    // latest names the run in a file (a directory link would make globs read it twice).
    let named = |root: &Path| {
        let text = std::fs::read_to_string(root.join(latest)).expect("a latest file");
        format!("results/smoke/{}", text.trim())
    };
    let run = named(root);
    assert!(printed.contains(&format!("results: {run}\n")), "{printed}");

    let o = adaptmc_in(root, &["show", latest]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let shown = text(&o.stdout);
    assert!(
        shown.contains(tables.trim_end()),
        "run printed:\n{tables}\nshow printed:\n{shown}"
    );
    assert!(shown.contains("failure reasons"), "{shown}");
    assert!(shown.contains("not gated"), "{shown}");
    assert!(
        shown.contains("10 worst by ise_theta (largest first)"),
        "{shown}"
    );
    assert!(
        shown.contains(&format!("adaptmc replay {run} --scenario ")),
        "{shown}"
    );

    // latest works in gate (which keeps its verdicts for show) and replay.
    let o = adaptmc_in(root, &["gate", latest]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}{}",
        text(&o.stdout),
        text(&o.stderr)
    );
    assert!(
        text(&o.stdout).contains("SKIP"),
        "the regression rule: {}",
        text(&o.stdout)
    );
    let json: serde_json::Value =
        serde_json::from_slice(&adaptmc_in(root, &["show", latest, "--json"]).stdout).unwrap();
    assert_eq!(json["gate"]["passed"], true, "{json}");
    assert_eq!(json["summary"].as_array().unwrap().len(), 6);
    let worst = &json["worst"][0];
    let replay = worst["replay"].as_str().unwrap();
    let words: Vec<&str> = replay.split_whitespace().skip(1).collect();
    let o = adaptmc_in(root, &words);
    assert!(o.status.success(), "{replay}: {}", text(&o.stderr));
    // The worst by ise_theta is first: no row has a larger one.
    let top = worst["value"].as_f64().unwrap();
    for row in json["worst"].as_array().unwrap() {
        assert!(row["value"].as_f64().unwrap() <= top);
    }

    // A second run moves latest.
    let before = named(root);
    let o = adaptmc_in(
        root,
        &["run", "campaigns/smoke.toml", "--samples", "4", "--quiet"],
    );
    assert!(o.status.success());
    let after = named(root);
    assert_ne!(before, after);
    let o = adaptmc_in(root, &["show", latest, "--json"]);
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(json["samples"], 4);
    assert!(json["gate"].is_null(), "the new run is not gated");
}

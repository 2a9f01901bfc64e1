//! Gates, plans and nightly runs as release managers use them: exit codes, verdicts, JUnit.

use std::path::{Path, PathBuf};

use crate::support::{SMOKE, adaptmc, adaptmc_json, run_campaign};

fn run_smoke(root: &Path, name: &str, extra: &[&str]) -> PathBuf {
    run_campaign(SMOKE, &root.join(name), extra)
}

fn rules(root: &Path, text: &str) -> PathBuf {
    let path = root.join(format!("rules-{}.toml", text.len()));
    std::fs::write(&path, text).unwrap();
    path
}

fn gate(dir: &Path, rules: &Path, extra: &[&str]) -> (Option<i32>, serde_json::Value) {
    let mut args = vec![
        "gate",
        dir.to_str().unwrap(),
        "--rules",
        rules.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    let o = adaptmc(&args);
    let json = serde_json::from_slice(&o.stdout).unwrap_or(serde_json::Value::Null);
    (o.status.code(), json)
}

fn statuses(json: &serde_json::Value) -> Vec<String> {
    json["verdicts"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["status"].as_str().unwrap().to_string())
        .collect()
}

const PASSING: &str = r#"
[[gate]]
controller = "ocm-cov"
metric = "failure_rate"
max = 0.1
confidence = 0.9

[[gate]]
controller = "*"
metric = "max_abs_theta_error_rad"
quantile = 0.5
max = 0.05

[[gate]]
controller = "none"
metric = "max_abs_q"
quantile = 0.9
max = 1.0
confidence = 0.9
"#;

#[test]
fn a_campaign_built_to_pass_passes_and_one_built_to_fail_fails() {
    let dir = tempfile::tempdir().unwrap();
    let run = run_smoke(dir.path(), "run", &[]);
    let (code, json) = gate(&run, &rules(dir.path(), PASSING), &[]);
    assert_eq!(code, Some(0), "{json}");
    assert!(statuses(&json).iter().all(|s| s == "PASS"));
    assert_eq!(
        statuses(&json).len(),
        1 + 6 + 1,
        "a '*' rule gives one verdict per controller"
    );
    // 0 failures in 50 runs: the one-sided 90 % upper bound is 1 - 0.1^(1/50).
    let bound = json["verdicts"][0]["bound"].as_f64().unwrap();
    assert!(
        (bound - (1.0 - 0.1f64.powf(1.0 / 50.0))).abs() < 1e-12,
        "{bound}"
    );

    let failing = "[[gate]]\ncontroller = \"mrac\"\nmetric = \"failure_rate\"\nmax = 0.01\nconfidence = 0.9\n";
    let (code, json) = gate(&run, &rules(dir.path(), failing), &[]);
    assert_eq!(code, Some(1));
    assert_eq!(statuses(&json), vec!["FAIL"]);
}

#[test]
fn too_few_runs_are_inconclusive() {
    let dir = tempfile::tempdir().unwrap();
    let run = run_smoke(dir.path(), "run", &["--samples", "10"]);
    let text = "[[gate]]\ncontroller = \"ocm-cov\"\nmetric = \"failure_rate\"\nmax = 0.05\nconfidence = 0.9\n";
    let (code, json) = gate(&run, &rules(dir.path(), text), &[]);
    assert_eq!(code, Some(1));
    assert_eq!(statuses(&json), vec!["INCONCLUSIVE"]);
    let detail = json["verdicts"][0]["detail"].as_str().unwrap();
    assert!(
        detail.contains("45 runs with at most 0 failures would decide"),
        "{detail}"
    );
    // Without a confidence the same data passes on the point estimate.
    let point = "[[gate]]\ncontroller = \"ocm-cov\"\nmetric = \"failure_rate\"\nmax = 0.05\n";
    assert_eq!(gate(&run, &rules(dir.path(), point), &[]).0, Some(0));
}

#[test]
fn broken_rules_and_missing_files_exit_with_2() {
    let dir = tempfile::tempdir().unwrap();
    let run = run_smoke(dir.path(), "run", &["--samples", "4"]);
    let cases = [
        (
            "[[gate]]\nmetric = \"failure_rat\"\nmax = 0.1\n",
            "unknown metric \"failure_rat\"",
        ),
        (
            "[[gate]]\nmetric = \"failure_rate\"\nmax = 0.1\nmin = 0.0\n",
            "not both",
        ),
        (
            "[[gate]]\nmetric = \"failure_rate\"\nmax = 0.1\nconfidence = 1.5\n",
            "confidence must be in (0, 1)",
        ),
        (
            "[[gate]]\nmetric = \"max_abs_q\"\nmax = 0.1\n",
            "needs the quantile",
        ),
        (
            "[[gate]]\nmetric = \"failure_rate\"\nmaximum = 0.1\n",
            "unknown field `maximum`",
        ),
        (
            "[[gate]]\ncontroller = \"lqr\"\nmetric = \"failure_rate\"\nmax = 0.1\n",
            "controller 'lqr'",
        ),
        (
            "[[gate]]\nmetric = \"failure_rate\"\nmax = 1.5\n",
            "a failure rate is in [0, 1]",
        ),
        (
            "[[gate]]\nmetric = \"delay_margin_ms\"\nquantile = 0.05\nmin = 100.0\n",
            "[metrics] delay_margin",
        ),
        ("", "has no [[gate]] rules"),
    ];
    for (text, expected) in cases {
        let o = adaptmc(&[
            "gate",
            run.to_str().unwrap(),
            "--rules",
            rules(dir.path(), text).to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2), "{text}");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains(expected), "{text}: {stderr}");
    }
    let o = adaptmc(&["gate", dir.path().join("nowhere").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn junit_output_is_xml_and_names_each_rule() {
    let dir = tempfile::tempdir().unwrap();
    let run = run_smoke(dir.path(), "run", &[]);
    let text = format!(
        "{PASSING}\n[[gate]]\nname = \"mrac <= 1% & friends\"\ncontroller = \"mrac\"\nmetric = \"failure_rate\"\nmax = 0.01\n"
    );
    let junit = dir.path().join("gate.xml");
    let (code, _) = gate(
        &run,
        &rules(dir.path(), &text),
        &["--junit", junit.to_str().unwrap()],
    );
    assert_eq!(code, Some(1));
    let xml = std::fs::read_to_string(&junit).unwrap();
    let doc = roxmltree::Document::parse(&xml).expect("well-formed XML");
    let root = doc.root_element();
    assert_eq!(root.tag_name().name(), "testsuites");
    let cases: Vec<_> = doc
        .descendants()
        .filter(|n| n.has_tag_name("testcase"))
        .collect();
    assert_eq!(cases.len(), 1 + 6 + 1 + 1);
    for (rule, case) in [1, 2, 2, 2, 2, 2, 2, 3, 4].iter().zip(&cases) {
        assert!(
            case.attribute("name")
                .unwrap()
                .starts_with(&format!("rule {rule} "))
        );
    }
    let named = cases.last().unwrap();
    assert!(
        named
            .attribute("name")
            .unwrap()
            .contains("mrac <= 1% & friends")
    );
    assert!(named.children().any(|c| c.has_tag_name("failure")));
    assert_eq!(root.attribute("failures"), Some("1"));
}

#[test]
fn regression_against_a_baseline_is_an_exact_test() {
    let dir = tempfile::tempdir().unwrap();
    let base = run_smoke(dir.path(), "base", &[]);
    let same = run_smoke(dir.path(), "same", &[]);
    let text = "[[gate]]\nmetric = \"failure_rate\"\nno_regression_vs = \"baseline\"\n";
    let r = rules(dir.path(), text);
    let (code, json) = gate(&same, &r, &["--baseline", base.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{json}");
    assert!(
        json["verdicts"][0]["detail"]
            .as_str()
            .unwrap()
            .contains("McNemar")
    );
    // A campaign where "ocm-cov" is really MRAC fails more often on the same scenarios.
    let worse = dir.path().join("worse.toml");
    let text_worse = std::fs::read_to_string(SMOKE).unwrap().replacen(
        "name = \"ocm-cov\"\npreset = \"ocm-cov\"",
        "name = \"ocm-cov\"\npreset = \"mrac\"",
        1,
    );
    std::fs::write(&worse, text_worse).unwrap();
    let out = run_campaign(worse.to_str().unwrap(), &dir.path().join("worse-run"), &[]);
    // Its campaign file differs from the baseline's: refused unless asked for.
    let (code, _) = gate(&out, &r, &["--baseline", base.to_str().unwrap()]);
    assert_eq!(code, Some(2));
    let (code, json) = gate(
        &out,
        &r,
        &[
            "--baseline",
            base.to_str().unwrap(),
            "--allow-foreign-baseline",
        ],
    );
    assert_eq!(code, Some(1), "{json}");
    let cov = json["verdicts"]
        .as_array()
        .unwrap()
        .iter()
        .find(|v| v["controller"] == "ocm-cov")
        .unwrap();
    assert_eq!(cov["status"], "FAIL");
    assert!(cov["p_value"].as_f64().unwrap() < 0.05, "p-value {cov}");
    let rate = cov["value"].as_f64().unwrap();
    assert!(
        rate > 0.0 && rate <= 1.0,
        "the value is a failure rate: {cov}"
    );
    // The same scenarios were flown: paired, with the newly failing ones named and the worst
    // one's replay command, which replays.
    let newly: Vec<i64> = cov["newly_failing"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_i64().unwrap())
        .collect();
    assert!(!newly.is_empty(), "{cov}");
    let replay = cov["replay"].as_str().unwrap();
    assert!(
        replay.starts_with(&format!("adaptmc replay {}", out.display())),
        "{replay}"
    );
    let words: Vec<&str> = replay.split_whitespace().skip(1).collect();
    let o = adaptmc(&words);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn without_a_baseline_regression_rules_are_skipped_unless_one_is_required() {
    let dir = tempfile::tempdir().unwrap();
    let run = run_smoke(dir.path(), "run", &[]);
    let text = format!(
        "{PASSING}\n[[gate]]\nmetric = \"failure_rate\"\nno_regression_vs = \"baseline\"\n"
    );
    let r = rules(dir.path(), &text);
    let (code, json) = gate(&run, &r, &[]);
    assert_eq!(code, Some(0), "{json}");
    let skipped: Vec<&serde_json::Value> = json["verdicts"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|v| v["status"] == "SKIP")
        .collect();
    assert_eq!(skipped.len(), 6, "one per controller: {json}");
    assert!(
        skipped[0]["detail"]
            .as_str()
            .unwrap()
            .starts_with("no baseline")
    );
    let o = adaptmc(&[
        "gate",
        run.to_str().unwrap(),
        "--rules",
        r.to_str().unwrap(),
        "--require-baseline",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--require-baseline"));
    // A baseline no rule uses is named in a warning.
    let o = adaptmc(&[
        "gate",
        run.to_str().unwrap(),
        "--rules",
        rules(dir.path(), PASSING).to_str().unwrap(),
        "--baseline",
        run.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is not used: no rule checks regressions"));
}

#[test]
fn a_foreign_or_partial_baseline_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let text = "[[gate]]\nmetric = \"failure_rate\"\nno_regression_vs = \"baseline\"\n";
    let r = rules(dir.path(), text);
    let now = run_smoke(dir.path(), "now", &["--samples", "10"]);
    let fewer = run_smoke(dir.path(), "fewer", &["--samples", "6"]);
    let o = adaptmc(&[
        "gate",
        now.to_str().unwrap(),
        "--rules",
        r.to_str().unwrap(),
        "--baseline",
        fewer.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("it flew 6 scenarios, not 10"), "{stderr}");
    assert!(stderr.contains("--allow-foreign-baseline"), "{stderr}");
    // Allowed: compared unpaired (other scenario counts), with warnings.
    let o = adaptmc(&[
        "gate",
        now.to_str().unwrap(),
        "--rules",
        r.to_str().unwrap(),
        "--baseline",
        fewer.to_str().unwrap(),
        "--allow-foreign-baseline",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert!(
        json["verdicts"][0]["detail"]
            .as_str()
            .unwrap()
            .contains("Fisher exact, unpaired")
    );
    // The same seed and samples, but other Θ*: not paired (Fisher), with a warning.
    let smoke = std::fs::read_to_string(SMOKE).unwrap();
    let from = "theta_star_scale = { dist = \"uniform\", low = 0.5, high = 1.5 }";
    assert!(smoke.contains(from), "the smoke campaign disperses Θ* so");
    let other = dir.path().join("other-theta.toml");
    std::fs::write(&other, smoke.replace(from, &from.replace("0.5", "0.6"))).unwrap();
    let moved = run_campaign(
        other.to_str().unwrap(),
        &dir.path().join("moved"),
        &["--samples", "10"],
    );
    let o = adaptmc(&[
        "gate",
        moved.to_str().unwrap(),
        "--rules",
        r.to_str().unwrap(),
        "--baseline",
        now.to_str().unwrap(),
        "--allow-foreign-baseline",
        "--json",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    for v in json["verdicts"].as_array().unwrap() {
        let detail = v["detail"].as_str().unwrap();
        assert!(
            detail.contains(
                "Fisher exact, unpaired: 10 of 10 scenarios were flown with other parameters"
            ),
            "{detail}"
        );
        assert!(
            v["warning"].as_str().unwrap().contains("runs not paired"),
            "{v}"
        );
    }
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("warning: rule 1, ocm: runs not paired"),
        "{stderr}"
    );
    // A partial run (one shard of two) is no baseline.
    let partial = run_smoke(
        dir.path(),
        "partial",
        &["--samples", "10", "--shard", "0/2"],
    );
    let o = adaptmc(&[
        "gate",
        now.to_str().unwrap(),
        "--rules",
        r.to_str().unwrap(),
        "--baseline",
        partial.to_str().unwrap(),
        "--allow-foreign-baseline",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(stderr.contains("is not a complete run"), "{stderr}");
}

#[test]
fn plan_gives_the_exact_binomial_run_counts() {
    for (failures, runs) in [("0", 230), ("1", 388), ("2", 531)] {
        let out = adaptmc_json(&[
            "plan",
            "--max-rate",
            "0.01",
            "--confidence",
            "0.9",
            "--allowed-failures",
            failures,
            "--json",
        ]);
        assert_eq!(out["runs"], runs, "{failures} failures");
    }
    let o = adaptmc(&["plan", "--max-rate", "1.5", "--confidence", "0.9"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--max-rate"));
}

/// A run's gates decided again with anytime-valid bounds: the smoke run's 50 clean runs pass
/// "rate ≤ 5 % at 90 %" with Clopper–Pearson (45 suffice) but not sequentially, where the
/// bound needs more runs; the JSON names the bounds and gives both ends of each.
#[test]
fn sequential_bounds_need_more_runs_than_a_fixed_plan_and_say_so() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = run_smoke(tmp.path(), "smoke", &[]);
    let rule = rules(
        tmp.path(),
        "[[gate]]\ncontroller = \"ocm-cov\"\nmetric = \"failure_rate\"\nmax = 0.05\nconfidence = 0.9\n",
    );
    let (code, fixed) = gate(&dir, &rule, &[]);
    assert_eq!(
        (code, statuses(&fixed)),
        (Some(0), vec!["PASS".to_string()])
    );
    assert_eq!(fixed["bounds"], "fixed");
    let (code, sequential) = gate(&dir, &rule, &["--sequential"]);
    assert_eq!(
        (code, statuses(&sequential)),
        (Some(1), vec!["INCONCLUSIVE".to_string()])
    );
    assert_eq!(sequential["bounds"], "sequential");
    let verdict = &sequential["verdicts"][0];
    let upper = verdict["interval"][1].as_f64().unwrap();
    let want =
        adaptmc::sequential::upper_bound(0, 50, 0.9, adaptmc::sequential::Prior::matched(0.05));
    assert_eq!(upper, want);
    assert!(upper > 0.05, "{verdict}");
    assert!(
        verdict["detail"]
            .as_str()
            .unwrap()
            .contains("anytime-valid")
    );
    let plan = adaptmc_json(&[
        "plan",
        "--max-rate",
        "0.05",
        "--confidence",
        "0.9",
        "--json",
    ]);
    assert_eq!(plan["runs"], 45);
    let clean = plan["sequential_runs_without_failure"].as_u64().unwrap();
    assert!(clean > 50, "{plan}");
    assert_eq!(clean, adaptmc::sequential::runs_to_pass(0.05, 0.9));
}

/// Runs `adaptmc nightly` in `root` (which holds campaigns/); returns (exit code, stdout).
fn nightly(root: &Path, date: &str) -> (Option<i32>, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_adaptmc"))
        .args(["nightly", "--quiet", "--date", date])
        .current_dir(root)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stdout).to_string(),
    )
}

#[test]
fn nightly_finds_last_night_and_reports_regressions() {
    let dir = tempfile::tempdir().unwrap();
    let campaigns = dir.path().join("campaigns");
    std::fs::create_dir(&campaigns).unwrap();
    let smoke = std::fs::read_to_string(SMOKE).unwrap();
    std::fs::write(campaigns.join("smoke.toml"), &smoke).unwrap();
    // A campaign that is not nightly is left alone.
    std::fs::write(
        campaigns.join("other.toml"),
        smoke
            .replace("nightly = true", "nightly = false")
            .replace("name = \"smoke\"", "name = \"other\""),
    )
    .unwrap();

    let (code, out) = nightly(dir.path(), "2026-12-13");
    assert_eq!(code, Some(0), "{out}");
    assert!(
        out.contains("nightly smoke: PASS") && out.contains("baseline none (first night)"),
        "{out}"
    );
    assert!(!out.contains("nightly other"));

    let (code, out) = nightly(dir.path(), "2026-12-14");
    assert_eq!(code, Some(0), "{out}");
    assert!(out.contains("baseline results/smoke/2026-12-13"), "{out}");
    assert!(out.contains("0 fail, 0 inconclusive, 0 skipped"), "{out}");
    let junit = std::fs::read_to_string(dir.path().join("results/nightly-2026-12-14.xml")).unwrap();
    roxmltree::Document::parse(&junit).unwrap();
    assert!(junit.contains("no controller fails more often than in the baseline run"));

    // Night three: "ocm-cov" is now a worse law.
    let worse = smoke.replacen(
        "name = \"ocm-cov\"\npreset = \"ocm-cov\"",
        "name = \"ocm-cov\"\npreset = \"mrac\"",
        1,
    );
    assert_ne!(worse, smoke);
    std::fs::write(campaigns.join("smoke.toml"), worse).unwrap();
    let (code, out) = nightly(dir.path(), "2026-12-15");
    assert_eq!(code, Some(1), "{out}");
    assert!(
        out.contains("nightly smoke: FAIL") && out.contains("baseline results/smoke/2026-12-14"),
        "{out}"
    );
    assert!(
        dir.path()
            .join("results/smoke/2026-12-15/manifest.json")
            .exists()
    );
}

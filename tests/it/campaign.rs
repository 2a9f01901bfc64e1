//! Campaign runs end to end: the files they write, read back with the arrow-rs reader;
//! determinism across thread counts; replay; and errors in campaign files.

use std::fs::File;
use std::path::{Path, PathBuf};

use adaptmc::stats::clopper_pearson;
use arrow::array::{Array, BooleanArray, Float64Array, Int64Array, RecordBatch, StringArray};
use parquet::basic::Encoding;
use parquet::file::reader::{FileReader, SerializedFileReader};

use crate::support::{
    SMOKE, SMOKE_CONTROLLERS, adaptmc, adaptmc_json, column, parts, read, read_runs, run_campaign,
};

/// Runs `campaign` into a new directory under `root` with extra flags; returns the directory.
fn run(root: &Path, name: &str, campaign: &str, extra: &[&str]) -> PathBuf {
    run_campaign(campaign, &root.join(name), extra)
}

#[test]
fn runs_table_has_the_schema_rows_and_values() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(dir.path(), "a", SMOKE, &["--samples", "12"]);
    let runs = read_runs(&out);
    let controllers = SMOKE_CONTROLLERS;
    assert_eq!(runs.num_rows(), 12 * controllers.len());

    let schema = runs.schema();
    let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
    let expected: Vec<&str> = adaptmc::table::runs::COLUMNS
        .iter()
        .map(|c| c.name)
        .collect();
    assert_eq!(names, expected);
    for required in [
        "campaign",
        "run_id",
        "scenario",
        "controller",
        "delay_ms",
        "step_rad",
        "theta_star_scale",
        "ise_theta",
        "l2_e",
        "max_abs_e",
        "max_abs_theta_error_rad",
        "max_abs_q",
        "max_abs_u",
        "gamma_norm_final",
        "outcome",
        "failed",
        "t_end_s",
    ] {
        assert!(names.contains(&required), "missing {required}");
    }
    let unit = |name: &str| {
        schema
            .field_with_name(name)
            .unwrap()
            .metadata()
            .get("unit")
            .cloned()
    };
    assert_eq!(unit("delay_ms").as_deref(), Some("ms"));
    assert_eq!(unit("max_abs_q").as_deref(), Some("rad/s"));

    // Rows come in scenario order, every controller on every scenario.
    let scenario = column::<Int64Array>(&runs, "scenario");
    let controller = column::<StringArray>(&runs, "controller");
    for i in 0..runs.num_rows() {
        assert_eq!(scenario.value(i), (i / controllers.len()) as i64);
        assert_eq!(controller.value(i), controllers[i % controllers.len()]);
    }
    assert!(
        column::<StringArray>(&runs, "campaign")
            .iter()
            .all(|c| c == Some("smoke"))
    );
    // Common random numbers: all controllers of a scenario fly the same delay.
    let delay = column::<Float64Array>(&runs, "delay_ms");
    for s in 0..12 {
        let first = delay.value(s * controllers.len());
        assert!((0.0..=120.0).contains(&first));
        for c in 1..controllers.len() {
            assert_eq!(delay.value(s * controllers.len() + c), first);
        }
    }
    // The failure verdict agrees with its reason and with the criteria of smoke.toml.
    let failed = column::<BooleanArray>(&runs, "failed");
    let reason = column::<StringArray>(&runs, "failure_reason");
    let outcome = column::<StringArray>(&runs, "outcome");
    let theta_error = column::<Float64Array>(&runs, "max_abs_theta_error_rad");
    let undecided_reason = column::<StringArray>(&runs, "undecided_reason");
    let extended_because = column::<StringArray>(&runs, "extended_because");
    let t_end = column::<Float64Array>(&runs, "t_end_s");
    for i in 0..runs.num_rows() {
        assert_eq!(failed.value(i), reason.is_valid(i));
        let should_fail = outcome.value(i) != "bounded" || theta_error.value(i) > 0.05;
        assert_eq!(failed.value(i), should_fail, "row {i}");
        assert!(
            [
                "bounded",
                "growing_oscillation",
                "undecided",
                "diverged",
                "non_finite"
            ]
            .contains(&outcome.value(i))
        );
        // A reason exactly where the verdict is undecided; a run flown on flew longer.
        assert_eq!(
            undecided_reason.is_valid(i),
            outcome.value(i) == "undecided"
        );
        if extended_because.is_valid(i) && outcome.value(i) != "diverged" {
            assert!(t_end.value(i) > 20.0, "row {i}");
        }
    }
    // MRAC loses stability inside the dispersed delays; no adaptation does not.
    let failures = |name: &str| {
        (0..runs.num_rows())
            .filter(|&i| controller.value(i) == name && failed.value(i))
            .count()
    };
    assert!(failures("mrac") > 0);
    assert_eq!(failures("none"), 0);
}

#[test]
fn files_carry_provenance_and_dictionary_encoded_strings() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(dir.path(), "a", SMOKE, &["--samples", "4"]);
    let reader = SerializedFileReader::new(File::open(&parts(&out)[0]).unwrap()).unwrap();
    let meta = reader.metadata();
    let kv = meta.file_metadata().key_value_metadata().unwrap();
    let get = |k: &str| kv.iter().find(|e| e.key == k).and_then(|e| e.value.clone());
    let text = std::fs::read_to_string(SMOKE).unwrap();
    assert_eq!(get("adaptmc.campaign_toml").as_deref(), Some(text.as_str()));
    assert_eq!(get("adaptmc.seed").as_deref(), Some("20261214"));
    assert!(get("adaptmc.version").is_some());
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["status"], "complete");
    assert_eq!(manifest["samples"], 4);
    assert_eq!(
        get("adaptmc.campaign_sha256").unwrap(),
        manifest["campaign_sha256"]
    );
    let row_group = meta.row_group(0);
    let controller = row_group
        .columns()
        .iter()
        .find(|c| c.column_path().string() == "controller")
        .unwrap();
    assert!(
        controller
            .encodings()
            .any(|e| e == Encoding::RLE_DICTIONARY),
        "{:?}",
        controller.encodings().collect::<Vec<_>>()
    );
    assert!(matches!(
        controller.compression(),
        parquet::basic::Compression::ZSTD(_)
    ));
}

/// The rows without the run id (a time stamp).
fn rows_without_run_id(dir: &Path) -> RecordBatch {
    let batch = read_runs(dir);
    let i = batch.schema().index_of("run_id").unwrap();
    let mut batch = batch;
    batch.remove_column(i);
    batch
}

#[test]
fn rows_do_not_depend_on_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let one = run(
        dir.path(),
        "one",
        SMOKE,
        &["--samples", "20", "--threads", "1"],
    );
    let two = run(
        dir.path(),
        "two",
        SMOKE,
        &["--samples", "20", "--threads", "2"],
    );
    assert_eq!(rows_without_run_id(&one), rows_without_run_id(&two));
    // A different seed gives different scenarios, so the comparison can fail.
    let other = run(
        dir.path(),
        "other",
        SMOKE,
        &["--samples", "20", "--seed", "7"],
    );
    assert_ne!(rows_without_run_id(&one), rows_without_run_id(&other));
}

/// The parts of a run, and the row groups in each, are cut by scenario index alone: the same
/// files on one thread as on two.
#[test]
fn parts_and_their_row_groups_do_not_depend_on_the_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let layout = |threads: &str| {
        let out = run(
            dir.path(),
            &format!("threads-{threads}"),
            SMOKE,
            &["--samples", "300", "--threads", threads],
        );
        let manifest: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap())
                .unwrap();
        let listed: Vec<(String, serde_json::Value, u64)> = manifest["parts"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| {
                let file = p["file"].as_str().unwrap().to_string();
                (file, p["scenarios"].clone(), p["rows"].as_u64().unwrap())
            })
            .collect();
        let groups: Vec<Vec<i64>> = parts(&out)
            .iter()
            .map(|path| {
                let reader = SerializedFileReader::new(File::open(path).unwrap()).unwrap();
                let meta = reader.metadata();
                (0..meta.num_row_groups())
                    .map(|g| meta.row_group(g).num_rows())
                    .collect()
            })
            .collect();
        (listed, groups)
    };
    let (one, two) = (layout("1"), layout("2"));
    assert_eq!(one.0.len(), 2, "300 scenarios make two parts: {:?}", one.0);
    assert_eq!(one.0[0].2, 256 * 6);
    assert_eq!(one, two);
}

#[test]
fn replay_reproduces_rows_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(dir.path(), "a", SMOKE, &["--samples", "10"]);
    let runs = read_runs(&out);
    let outcome = column::<StringArray>(&runs, "outcome");
    let controller = column::<StringArray>(&runs, "controller");
    let scenario = column::<Int64Array>(&runs, "scenario");
    // A bounded row and a diverged one.
    let bounded = (0..runs.num_rows())
        .find(|&i| outcome.value(i) == "bounded")
        .unwrap();
    let diverged = (0..runs.num_rows())
        .find(|&i| outcome.value(i) == "diverged")
        .unwrap();
    for i in [bounded, diverged] {
        let s = scenario.value(i).to_string();
        let replay = adaptmc_json(&[
            "replay",
            out.to_str().unwrap(),
            "--scenario",
            &s,
            "--controller",
            controller.value(i),
            "--json",
        ]);
        assert_eq!(replay["matches_stored_row"], true, "{replay}");
        assert_eq!(replay["outcome"], outcome.value(i));
        let ise = column::<Float64Array>(&runs, "ise_theta").value(i);
        assert_eq!(
            replay["ise_theta"].as_f64().unwrap().to_bits(),
            ise.to_bits()
        );
    }
}

#[test]
fn summary_has_exact_failure_rate_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(dir.path(), "a", SMOKE, &["--samples", "30"]);
    let summary = read(&out.join("summary.parquet"));
    let runs = read_runs(&out);
    assert_eq!(summary.num_rows(), 6);
    let controller = column::<StringArray>(&summary, "controller");
    let n = column::<Int64Array>(&summary, "runs");
    let k = column::<Int64Array>(&summary, "failures");
    let rate = column::<Float64Array>(&summary, "failure_rate");
    let lower = column::<Float64Array>(&summary, "failure_rate_lower");
    let upper = column::<Float64Array>(&summary, "failure_rate_upper");
    let run_controller = column::<StringArray>(&runs, "controller");
    let run_failed = column::<BooleanArray>(&runs, "failed");
    for i in 0..summary.num_rows() {
        let name = controller.value(i);
        let failures = (0..runs.num_rows())
            .filter(|&j| run_controller.value(j) == name && run_failed.value(j))
            .count() as i64;
        assert_eq!(k.value(i), failures, "{name}");
        assert_eq!(n.value(i), 30);
        let (lo, hi) = clopper_pearson(failures as u64, 30, 0.95).unwrap();
        assert_eq!(lower.value(i), lo);
        assert_eq!(upper.value(i), hi);
        assert_eq!(rate.value(i), failures as f64 / 30.0);
    }
    for name in [
        "ise_theta_p50",
        "max_abs_q_p99",
        "max_abs_theta_error_rad_max",
    ] {
        assert!(summary.column_by_name(name).is_some(), "missing {name}");
    }
}

#[test]
fn run_prints_where_the_results_are_and_a_summary() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("r");
    let o = adaptmc(&[
        "run",
        SMOKE,
        "--samples",
        "6",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success());
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains(&format!("results: {}", out.display())),
        "{stdout}"
    );
    for name in ["ocm-cov", "ocm-norm", "failures", "95% CI"] {
        assert!(stdout.contains(name), "{stdout}");
    }
}

#[test]
fn a_run_never_writes_into_a_used_directory() {
    let dir = tempfile::tempdir().unwrap();
    let out = run(dir.path(), "a", SMOKE, &["--samples", "2"]);
    let o = adaptmc(&["run", SMOKE, "--out", out.to_str().unwrap(), "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("already holds a run; add --resume"),
        "{stderr}"
    );
    // A directory holding anything else is refused too.
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "mine").unwrap();
    let o = adaptmc(&["run", SMOKE, "--out", other.to_str().unwrap(), "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("already holds files"));
    assert_eq!(
        std::fs::read_dir(&other).unwrap().count(),
        1,
        "a refused run added a file"
    );
}

/// Writes a campaign with `extra` lines added to a minimal one; returns its path.
fn campaign_file(dir: &Path, body: &str) -> PathBuf {
    let path = dir.join("c.toml");
    std::fs::write(&path, body).unwrap();
    path
}

const MINIMAL: &str =
    "[campaign]\nname = \"t\"\nsamples = 4\nseed = 1\n\n[[controller]]\npreset = \"ocm\"\n";

#[test]
fn campaign_errors_name_the_file_line_key_and_fix() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "[dispersion]\ndelay_ms = { dist = \"uniform\", low = 50.0, high = 10.0 }\n",
            ":10: dispersion.delay_ms: uniform needs low < high",
        ),
        (
            "[dispersion]\ndelay_ms = { dist = \"normal\", mean = 50.0, std = 5.0 }\n",
            ":10: dispersion.delay_ms must be >= 0",
        ),
        ("[dispersion]\ndelay = 5\n", ":10: unknown field `delay`"),
        (
            "[command]\nkind = \"steps\"\n",
            "command.kind 'steps' is unknown: use one of step,",
        ),
        (
            "[sim]\ndt_s = 2.0\nduration_s = 1.0\n",
            "dt_s = 2 s is longer than the run (1 s)",
        ),
        (
            "[sim]\nduration_s = 40.0\nextend_until_decided_s = 20.0\n",
            ":11: [sim]: extend_until_decided_s = 20 must be a duration at least the run's (40 s)",
        ),
        (
            "[dispersion]\nreset_threshold = 0.01\n",
            "no controller has a gain reset",
        ),
        (
            "[[controller]]\npreset = \"ocm\"\n",
            "two controllers are named 'ocm'",
        ),
    ];
    for (extra, expected) in cases {
        let path = campaign_file(dir.path(), &format!("{MINIMAL}\n{extra}"));
        let o = adaptmc(&["validate", path.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(2), "{extra}");
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(stderr.contains("c.toml"), "{stderr}");
        assert!(stderr.contains(expected), "{extra}: {stderr}");
        // And a run of it writes nothing.
        let out = dir.path().join("never");
        let o = adaptmc(&[
            "run",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(o.status.code(), Some(2));
        assert!(!out.exists());
    }
}

#[test]
fn shipped_campaigns_validate() {
    for file in [
        "campaigns/smoke.toml",
        "campaigns/paper.toml",
        "campaigns/nightly.toml",
    ] {
        let o = adaptmc(&["validate", file]);
        assert!(
            o.status.success(),
            "{file}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let text = std::fs::read_to_string(file).unwrap();
        assert!(text.starts_with("# "), "{file} starts with a comment block");
    }
}

#[test]
fn every_feature_of_the_campaign_file_runs() {
    // Explicit plant, bias basis, pilot commands, onset and change of the uncertainty,
    // actuator limits, sensor noise, a reset law and a sigma-mod controller, LHS sampling.
    let dir = tempfile::tempdir().unwrap();
    let body = r#"
[campaign]
name = "features"
samples = 6
seed = 3
sampler = "lhs"

[sim]
duration_s = 5.0
dt_s = 0.002

[plant]
a = [[-0.7018, 0.0, 0.9761], [0.0, 0.0, 1.0], [-2.6923, 0.0, -0.7322]]
b = [[-0.0573], [0.0], [-3.5352]]
theta_star = [[0.4], [0.0], [-0.3071], [0.01]]
basis = "state-bias"
kx = [[0.76157, -0.63646, -0.51420]]
kr = [[-0.63646]]
state_names = ["alpha", "theta", "q"]
tracked = 1
rate = 2

[[controller]]
name = "reset"
law = "ocm"
gain = { kind = "covariance", eta = 0.4, reset_threshold = 0.01 }

[[controller]]
name = "sigma"
law = "sigma-mod"
sigma = 0.1
gamma = 1000.0

[dispersion]
theta_star = [{ dist = "normal", mean = 0.4, std = 0.05 }, 0.0, -0.3, { dist = "choice", values = [0.0, 0.02] }]
delay_ms = { dist = "log-uniform", low = 1.0, high = 80.0 }
reset_threshold = { dist = "uniform", low = 0.005, high = 0.02 }
uncertainty_onset_s = { dist = "uniform", low = 0.5, high = 1.5 }
change_at_s = 3.0
change_scale = { dist = "uniform", low = 0.5, high = 2.0 }
x0 = [0.0, 0.01, 0.0]

[command]
kind = "pilot"
hold_min_s = 0.5
hold_max_s = 1.5

[actuator]
position_limit_rad = 0.3
rate_limit_rad_s = 1.0

[noise]
std = [0.0001, 0.0001, 0.0002]
"#;
    let path = campaign_file(dir.path(), body);
    let out = run(dir.path(), "f", path.to_str().unwrap(), &[]);
    let runs = read_runs(&out);
    assert_eq!(runs.num_rows(), 12);
    let reset = column::<Float64Array>(&runs, "reset_threshold");
    assert!(
        reset.is_valid(0) && reset.is_null(1),
        "only the reset law has a threshold"
    );
    assert!((0.005..=0.02).contains(&reset.value(0)));
    assert_eq!(
        column::<StringArray>(&runs, "command_kind").value(0),
        "pilot"
    );
    let limit = column::<Float64Array>(&runs, "actuator_position_limit_rad");
    assert_eq!(limit.value(0), 0.3);
    let max_u = column::<Float64Array>(&runs, "max_abs_u");
    assert!((0..12).all(|i| max_u.value(i) <= 0.3));
    let replay = adaptmc_json(&[
        "replay",
        out.to_str().unwrap(),
        "--scenario",
        "5",
        "--controller",
        "reset",
        "--json",
    ]);
    assert_eq!(replay["matches_stored_row"], true, "{replay}");
}

/// Regression: a dispersed reset threshold replaced the controller's own in every run, while
/// `validate` printed the controller's.
#[test]
fn validate_shows_a_dispersed_reset_threshold_as_dispersed() {
    let o = adaptmc(&["validate", "campaigns/nightly.toml"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    let line = stdout
        .lines()
        .find(|l| l.contains("controller ocm-cov-reset:"))
        .unwrap_or_else(|| panic!("{stdout}"));
    assert!(
        line.contains(
            "reset above |e| dispersed: log-uniform in [0.005, 0.05] \
             (dispersion.reset_threshold, in place of 0.02)"
        ),
        "{line}"
    );
    // Controllers without a reset are shown as they are.
    assert!(
        stdout.contains(
            "controller ocm-cov: ocm (nu 0.2), covariance gain (gamma 3000, eta 0.4, beta 0)\n"
        ),
        "{stdout}"
    );
}

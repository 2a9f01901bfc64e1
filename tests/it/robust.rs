//! Run directories that cannot be fooled: shards of different runs, directories that are not
//! a run's, names that would become paths, shard counts past any machine, crafted manifests
//! and parts, and metrics of runs that blew up. Each gets exit 2 with a message naming the
//! problem (or, for the metrics, the right answer): never a panic, a hang, a file lost or two
//! runs mixed.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use arrow::array::{ArrayRef, BooleanArray, Float64Array, Int64Array, RecordBatch};
use arrow::compute::concat_batches;
use parquet::arrow::ArrowWriter;
use sha2::{Digest, Sha256};

use crate::support::{column, copy_dir, read, run_campaign};

const BIN: &str = env!("CARGO_BIN_EXE_adaptmc");

/// A campaign of two controllers and `samples` scenarios of 1 s, quick to fly; `dispersion`
/// adds lines to its `[dispersion]`.
fn campaign(dir: &Path, name: &str, samples: usize, dispersion: &str) -> PathBuf {
    let text = format!(
        r#"
[campaign]
name = "{name}"
samples = {samples}
seed = 1

[sim]
duration_s = 1.0

[[controller]]
preset = "mrac"

[[controller]]
preset = "ocm-cov"

[[gate]]
controller = "ocm-cov"
metric = "failure_rate"
max = 0.5

[dispersion]
theta_star_scale = {{ dist = "uniform", low = 0.5, high = 1.5 }}
delay_ms = {{ dist = "uniform", low = 0.0, high = 60.0 }}
{dispersion}
"#
    );
    let path = dir.join(format!("{name}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

/// adaptmc with `args` and `env` in `cwd`, killed after 60 s: a hang fails the test rather
/// than stalling it.
fn adaptmc_in(cwd: &Path, args: &[&str], env: &[(&str, &str)]) -> Output {
    let logs = tempfile::tempdir().unwrap();
    let (out, err) = (logs.path().join("out"), logs.path().join("err"));
    let mut child = Command::new(BIN)
        .args(args)
        .envs(env.iter().copied())
        .current_dir(cwd)
        .stdin(Stdio::null())
        .stdout(File::create(&out).unwrap())
        .stderr(File::create(&err).unwrap())
        .spawn()
        .unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > Duration::from_secs(60) {
            child.kill().unwrap();
            panic!("adaptmc {args:?} hung for 60 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    Output {
        status,
        stdout: std::fs::read(out).unwrap(),
        stderr: std::fs::read(err).unwrap(),
    }
}

fn adaptmc(args: &[&str]) -> Output {
    adaptmc_in(Path::new("."), args, &[])
}

/// Exit 2 with every one of `words` in the message (stderr, or stdout for `status`).
#[track_caller]
fn refused(o: &Output, words: &[&str]) -> String {
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&o.stderr),
        String::from_utf8_lossy(&o.stdout)
    );
    assert_eq!(o.status.code(), Some(2), "expected exit 2, got: {text}");
    for w in words {
        assert!(text.contains(w), "{w:?} not in: {text}");
    }
    text
}

#[test]
fn shards_of_different_runs_never_share_a_directory() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "mix", 12, "");
    let f = file.to_str().unwrap();
    let out = tmp.path().join("run");
    let o = out.to_str().unwrap();
    run_campaign(f, &out, &["--shard", "0/2", "--samples", "6"]);
    let other = |extra: &[&str]| {
        let mut args = vec!["run", f, "--out", o, "--shard", "1/2", "--quiet"];
        args.extend_from_slice(extra);
        adaptmc(&args)
    };
    refused(&other(&[]), &["number of scenarios (6 there, 12 here)"]);
    refused(&other(&["--samples", "6", "--seed", "2"]), &["seed"]);
    // Started at once into an empty directory, racing to join it: one joins, the other is
    // refused, and the directory never says complete.
    for k in 0..4 {
        let out = tmp.path().join(format!("race-{k}"));
        let o = out.to_str().unwrap();
        let spawn = |shard: &str, samples: &str| {
            Command::new(BIN)
                .args(["run", f, "--out", o, "--quiet", "--shard", shard])
                .args(["--samples", samples])
                .stderr(Stdio::piped())
                .spawn()
                .unwrap()
        };
        let (a, b) = (spawn("0/2", "6"), spawn("1/2", "12"));
        let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        assert!(
            !(a.status.success() && b.status.success()),
            "two shards of different runs both joined {o}"
        );
        assert_ne!(adaptmc(&["status", o]).status.code(), Some(0));
    }
}

/// Two shards flown alone, each into a directory of its own, then put together by hand: the
/// merge finds that they are not of one run.
#[test]
fn a_merge_checks_that_its_shards_are_one_run() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "merge", 12, "");
    let f = file.to_str().unwrap();
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    run_campaign(f, &a, &["--shard", "0/2"]);
    run_campaign(f, &b, &["--shard", "1/2", "--seed", "2"]);
    std::fs::copy(b.join("shards/1-of-2.json"), a.join("shards/1-of-2.json")).unwrap();
    for e in std::fs::read_dir(b.join("runs")).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), a.join("runs").join(e.file_name())).unwrap();
    }
    let text = refused(
        &adaptmc(&["merge", a.to_str().unwrap()]),
        &["different runs", "seed 1 there, 2 here"],
    );
    assert!(!a.join("manifest.json").exists(), "{text}");
    assert_eq!(
        adaptmc(&["gate", a.to_str().unwrap()]).status.code(),
        Some(2)
    );
}

#[test]
fn a_directory_that_is_not_the_runs_is_refused_before_anything_is_written() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "foreign", 12, "");
    let f = file.to_str().unwrap();
    let cases: [(&str, &str, &[&str]); 4] = [
        ("notes.txt", "--shard", &["notes.txt"]),
        (
            "runs/part-000000000-000000006.parquet",
            "--shard",
            &["part-000000000-000000006"],
        ),
        ("summary.parquet", "--shard", &["summary.parquet"]),
        ("notes.txt", "", &["already holds files"]),
    ];
    for (k, (name, how, words)) in cases.into_iter().enumerate() {
        let out = tmp.path().join(format!("dir-{k}"));
        let path = out.join(name);
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(&path, "the user's own").unwrap();
        let mut args = vec!["run", f, "--out", out.to_str().unwrap(), "--quiet"];
        if !how.is_empty() {
            args.extend([how, "0/2"]);
        }
        refused(&adaptmc(&args), words);
        assert_eq!(std::fs::read_to_string(&path).unwrap(), "the user's own");
        let mut left: Vec<String> = walk(&out);
        left.sort();
        let mut expected = vec![name.to_string()];
        if name.contains('/') {
            expected.insert(0, "runs".into());
        }
        assert_eq!(left, expected, "a refused run wrote into {}", out.display());
    }
}

/// Every path under `dir`, relative to it.
fn walk(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let e = e.unwrap();
        let name = e.file_name().to_string_lossy().into_owned();
        if e.file_type().unwrap().is_dir() {
            out.extend(walk(&e.path()).into_iter().map(|n| format!("{name}/{n}")));
        }
        out.push(name);
    }
    out
}

#[test]
fn names_that_would_become_paths_are_refused_and_never_printed_raw() {
    let tmp = tempfile::tempdir().unwrap();
    let dot = campaign(tmp.path(), "..", 6, "");
    let d = dot.to_str().unwrap();
    let text = refused(
        &adaptmc_in(tmp.path(), &["validate", d], &[]),
        &["campaign.name"],
    );
    assert!(text.contains("\"..\""), "{text}");
    refused(
        &adaptmc_in(tmp.path(), &["run", d, "--quiet"], &[]),
        &["campaign.name"],
    );
    std::fs::create_dir(tmp.path().join("nightly")).unwrap();
    let text = std::fs::read_to_string(&dot).unwrap();
    let marked = text.replace("seed = 1", "seed = 1\nnightly = true");
    std::fs::write(tmp.path().join("nightly/dot.toml"), marked).unwrap();
    let nightly = [
        "nightly",
        "--campaigns",
        "nightly",
        "--results",
        "res",
        "--quiet",
    ];
    let o = adaptmc_in(tmp.path(), &nightly, &[]);
    let text = refused(&o, &[]);
    assert!(text.contains("campaign.name"), "{text}");
    // Nothing but the night's JUnit file, which names the error.
    assert!(!tmp.path().join("results").exists());
    let written = walk(&tmp.path().join("res"));
    assert!(
        written.len() == 1 && written[0].ends_with(".xml"),
        "{written:?}"
    );
    let long = campaign(tmp.path(), &"a".repeat(65), 6, "");
    refused(
        &adaptmc(&["validate", long.to_str().unwrap()]),
        &["more than 64"],
    );
    let text = std::fs::read_to_string(campaign(tmp.path(), "esc", 6, ""))
        .unwrap()
        .replace(
            "preset = \"mrac\"",
            "preset = \"mrac\"\nname = \"a\\u001b[2Jb\"",
        );
    let esc = tmp.path().join("esc.toml");
    std::fs::write(&esc, text).unwrap();
    let text = refused(
        &adaptmc(&["validate", esc.to_str().unwrap()]),
        &["[[controller]] name"],
    );
    assert!(!text.contains('\u{1b}'), "{text:?}");
}

#[test]
fn shard_counts_and_indices_are_bounded_wherever_they_come_from() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "bounds", 12, "");
    let f = file.to_str().unwrap();
    let out = tmp.path().join("run");
    let o = out.to_str().unwrap();
    let run = |extra: &[&str], env: &[(&str, &str)]| {
        let mut args = vec!["run", f, "--out", o, "--quiet"];
        args.extend_from_slice(extra);
        adaptmc_in(tmp.path(), &args, env)
    };
    refused(
        &run(&["--shard", "0/18446744073709551615"], &[]),
        &["1 to 1000000"],
    );
    refused(&run(&["--shard", "0/13"], &[]), &["at most 12"]);
    let k8s = [
        ("JOB_COMPLETION_INDEX", "0"),
        ("ADAPTMC_SHARD_COUNT", "18446744073709551615"),
    ];
    refused(&run(&[], &k8s), &["ADAPTMC_SHARD_COUNT", "1 to 1000000"]);
    let below = [
        ("SLURM_ARRAY_TASK_ID", "0"),
        ("SLURM_ARRAY_TASK_MIN", "1"),
        ("SLURM_ARRAY_TASK_COUNT", "2"),
    ];
    refused(&run(&[], &below), &["SLURM_ARRAY_TASK_MIN=1"]);
    let above = [
        ("SLURM_ARRAY_TASK_ID", "3"),
        ("SLURM_ARRAY_TASK_MIN", "1"),
        ("SLURM_ARRAY_TASK_MAX", "2"),
        ("SLURM_ARRAY_TASK_COUNT", "2"),
    ];
    refused(&run(&[], &above), &["SLURM_ARRAY_TASK_MAX=2"]);
    refused(&run(&["--threads", "4096"], &[]), &["--threads 4096"]);
    assert!(!out.exists(), "a refused run created {o}");
    let report = ["report", o, "--previous", "javascript:alert(1)"];
    refused(&adaptmc(&report), &["javascript"]);
}

/// One complete run of 12 scenarios (one part), to be copied and damaged.
fn complete_run(tmp: &Path) -> PathBuf {
    let file = campaign(tmp, "crafted", 12, "");
    let out = tmp.join("complete");
    run_campaign(file.to_str().unwrap(), &out, &[]);
    out
}

fn manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap()
}

fn save_manifest(dir: &Path, m: &serde_json::Value) {
    std::fs::write(
        dir.join("manifest.json"),
        serde_json::to_string_pretty(m).unwrap(),
    )
    .unwrap();
}

/// Rewrites the only part of `dir` with `change` applied to its rows, and its size and
/// SHA-256 in the manifest to match, as a careless rewrite would.
fn rewrite_part(dir: &Path, change: impl Fn(&RecordBatch) -> RecordBatch) {
    let mut m = manifest(dir);
    let file = dir.join(m["parts"][0]["file"].as_str().unwrap());
    let batch = change(&read(&file));
    let mut bytes = Vec::new();
    let mut w = ArrowWriter::try_new(&mut bytes, batch.schema(), None).unwrap();
    w.write(&batch).unwrap();
    w.close().unwrap();
    std::fs::write(&file, &bytes).unwrap();
    m["parts"][0]["bytes"] = bytes.len().into();
    m["parts"][0]["sha256"] = adaptmc::run::dir::hex(&Sha256::digest(&bytes)).into();
    save_manifest(dir, &m);
}

/// `batch` with its column `name` replaced.
fn with_column(batch: &RecordBatch, name: &str, column: ArrayRef) -> RecordBatch {
    let schema = batch.schema();
    let mut columns = batch.columns().to_vec();
    let i = schema.index_of(name).unwrap();
    columns[i] = column;
    let fields: Vec<_> = schema
        .fields()
        .iter()
        .map(|f| f.as_ref().clone().with_nullable(true))
        .collect();
    RecordBatch::try_new(Arc::new(arrow::datatypes::Schema::new(fields)), columns).unwrap()
}

#[test]
fn crafted_manifests_and_parts_are_refused_by_every_reader() {
    let tmp = tempfile::tempdir().unwrap();
    let reference = complete_run(tmp.path());
    let outside = tmp.path().join("outside.parquet");
    std::fs::copy(
        reference.join(manifest(&reference)["parts"][0]["file"].as_str().unwrap()),
        &outside,
    )
    .unwrap();
    let part = |dir: &Path| dir.join("runs/part-000000000-000000012.parquet");
    type Craft = Box<dyn Fn(&Path)>;
    let edit = |f: fn(&mut serde_json::Value)| -> Craft {
        Box::new(move |dir| {
            let mut m = manifest(dir);
            f(&mut m);
            save_manifest(dir, &m);
        })
    };
    let outside_link = outside.clone();
    let cases: Vec<(&str, Craft, &str)> = vec![
        (
            "dev-zero",
            edit(|m| m["parts"][0]["file"] = "/dev/zero".into()),
            "is not named",
        ),
        (
            "dot-dot",
            edit(|m| m["parts"][0]["file"] = "runs/../../outside.parquet".into()),
            "is not named",
        ),
        (
            "symlink",
            Box::new(move |dir| {
                std::fs::remove_file(part(dir)).unwrap();
                std::os::unix::fs::symlink(&outside_link, part(dir)).unwrap();
            }),
            "not a regular file",
        ),
        (
            "fifo",
            Box::new(move |dir| {
                std::fs::remove_file(part(dir)).unwrap();
                let path = std::ffi::CString::new(part(dir).to_str().unwrap()).unwrap();
                // SAFETY: mkfifo(3) with a valid, NUL-terminated path.
                assert_eq!(unsafe { libc::mkfifo(path.as_ptr(), 0o644) }, 0);
            }),
            "not a regular file",
        ),
        (
            "listed-twice",
            edit(|m| {
                let p = m["parts"][0].clone();
                m["parts"].as_array_mut().unwrap().push(p);
            }),
            "overlaps",
        ),
        (
            "rows-overflow",
            edit(|m| m["parts"][0]["rows"] = u64::MAX.into()),
            "18446744073709551615 rows",
        ),
        (
            "runs-overflow",
            edit(|m| m["runs"] = u64::MAX.into()),
            "runs is",
        ),
        (
            "shard-count",
            edit(|m| {
                m["shard"] = serde_json::json!({"index": 0, "count": u64::MAX});
            }),
            "1 to 1000000",
        ),
        (
            "renamed-range",
            edit(|m| m["parts"][0]["scenarios"][1] = 6.into()),
            "is not named",
        ),
        (
            "no-parts",
            edit(|m| m["parts"] = serde_json::json!([])),
            "are in no part",
        ),
        (
            "duplicated-rows",
            Box::new(|dir| {
                rewrite_part(dir, |b| concat_batches(&b.schema(), [b, b]).unwrap());
            }),
            "more than one row",
        ),
        (
            "scenario-out-of-range",
            Box::new(|dir| {
                rewrite_part(dir, |b| {
                    let s = column::<Int64Array>(b, "scenario");
                    let moved: Int64Array = s.iter().map(|v| v.map(|v| v + 90)).collect();
                    with_column(b, "scenario", Arc::new(moved))
                });
            }),
            "is of scenario 90",
        ),
        (
            "null-failed",
            Box::new(|dir| {
                rewrite_part(dir, |b| {
                    let nulls = BooleanArray::from(vec![None::<bool>; b.num_rows()]);
                    with_column(b, "failed", Arc::new(nulls))
                });
            }),
            "column failed holds",
        ),
    ];
    for (name, craft, words) in cases {
        let dir = tmp.path().join(name);
        copy_dir(&reference, &dir);
        craft(&dir);
        let d = dir.to_str().unwrap();
        let report = dir.join("report.html");
        let commands: [Vec<&str>; 5] = [
            vec!["status", d],
            vec!["gate", d],
            vec!["show", d],
            vec!["report", d, "--out", report.to_str().unwrap()],
            vec!["replay", d, "--scenario", "0", "--controller", "mrac"],
        ];
        for args in commands {
            let o = adaptmc(&args);
            let text = refused(&o, &[]);
            assert!(
                text.contains(words),
                "{name}: {args:?}: {words:?} not in {text}"
            );
        }
    }
}

#[test]
fn runs_that_blow_up_at_once_have_infinite_errors_and_every_metric_gates() {
    let tmp = tempfile::tempdir().unwrap();
    // Without adaptation the plant's state overflows in the first step (non_finite); with
    // MRAC the law is too stiff to integrate at once (integrator_limit).
    let file = campaign(tmp.path(), "blown", 6, "x0 = [1e308, 1e308, 0.0]");
    let text = std::fs::read_to_string(&file)
        .unwrap()
        .replace("ocm-cov", "none");
    std::fs::write(&file, text).unwrap();
    let out = tmp.path().join("run");
    run_campaign(file.to_str().unwrap(), &out, &[]);
    let rows = crate::support::read_runs(&out);
    let outcome = column::<arrow::array::StringArray>(&rows, "outcome");
    let controller = column::<arrow::array::StringArray>(&rows, "controller");
    for i in 0..rows.num_rows() {
        let (expected, value) = match controller.value(i) {
            "none" => ("non_finite", f64::INFINITY),
            _ => ("integrator_limit", f64::NAN),
        };
        assert_eq!(outcome.value(i), expected);
        for name in ["ise_theta", "l2_e", "max_abs_e", "max_abs_q", "max_abs_u"] {
            let v = column::<Float64Array>(&rows, name).value(i);
            let same = if value.is_nan() {
                v.is_nan()
            } else {
                v == value
            };
            assert!(same, "{name} of {expected}: {v}");
        }
    }
    let rules = tmp.path().join("rules.toml");
    std::fs::write(
        &rules,
        "[[gate]]\nmetric = \"max_abs_e\"\nquantile = 0.5\nmax = 1.0\n",
    )
    .unwrap();
    let o = adaptmc(&[
        "gate",
        out.to_str().unwrap(),
        "--rules",
        rules.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
}

/// Every metric of the runs table is gateable by a quantile rule, counts included: each gives a
/// verdict, or where no run has a value (a limit cycle's amplitude when none cycles), says so.
#[test]
fn every_metric_of_the_runs_table_is_gateable() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "gateable", 6, "");
    let out = tmp.path().join("run");
    run_campaign(file.to_str().unwrap(), &out, &[]);
    let rules = tmp.path().join("rules.toml");
    for name in adaptmc::metrics::RunMetrics::NAMES {
        let rule = format!("[[gate]]\nmetric = \"{name}\"\nquantile = 0.5\nmax = 1e300\n");
        std::fs::write(&rules, rule).unwrap();
        let o = adaptmc(&[
            "gate",
            out.to_str().unwrap(),
            "--rules",
            rules.to_str().unwrap(),
        ]);
        let text = String::from_utf8_lossy(&o.stderr);
        match o.status.code() {
            Some(0 | 1) => {}
            Some(2) if text.contains("has no values") => {}
            code => panic!("{name}: exit {code:?}: {text}"),
        }
    }
}

#[test]
fn a_merge_leaves_no_temporary_file_behind() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "stale", 12, "");
    let f = file.to_str().unwrap();
    let out = tmp.path().join("run");
    run_campaign(f, &out, &["--shard", "0/2"]);
    for stale in [".manifest.json.4242.tmp", ".summary.parquet.4242.tmp"] {
        std::fs::write(out.join(stale), "left by a kill").unwrap();
    }
    run_campaign(f, &out, &["--shard", "1/2"]);
    assert_eq!(
        adaptmc(&["status", out.to_str().unwrap()]).status.code(),
        Some(0)
    );
    let hidden: Vec<String> = walk(&out)
        .into_iter()
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(hidden.is_empty(), "{hidden:?}");
}

/// A complete run of 12 scenarios made once for the property test, which copies it for each
/// case.
fn base_run() -> &'static Path {
    static BASE: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BASE.get_or_init(|| complete_run(&tempfile::tempdir().unwrap().keep()))
}

/// One change a careless script (or an attacker) makes to a run directory.
#[derive(Clone, Debug)]
enum Craft {
    /// A manifest field (a JSON pointer) set to a value.
    Field(&'static str, serde_json::Value),
    /// A byte of the part flipped, its size and SHA-256 in the manifest updated or not.
    Flip { at: usize, bit: u8, rehash: bool },
    /// The part cut to a share of its size, its size and SHA-256 updated.
    Cut(f64),
    /// A line appended to the manifest's log of parts.
    Log(String),
}

fn craft() -> impl proptest::strategy::Strategy<Value = Craft> {
    use proptest::prelude::*;
    use serde_json::json;
    let fields = prop::sample::select(vec![
        "/samples",
        "/runs",
        "/status",
        "/campaign",
        "/controllers",
        "/controllers/0",
        "/shard",
        "/scenarios",
        "/scenarios/1",
        "/part_scenarios",
        "/parts",
        "/parts/0/file",
        "/parts/0/scenarios",
        "/parts/0/scenarios/0",
        "/parts/0/rows",
        "/parts/0/bytes",
    ]);
    let values = prop::sample::select(vec![
        json!(0),
        json!(1),
        json!(-1),
        json!(6),
        json!(12),
        json!(24),
        json!(u64::MAX),
        json!(1e300),
        json!(""),
        json!(".."),
        json!("/dev/zero"),
        json!("runs/../campaign.toml"),
        json!("complete"),
        json!("a\u{1b}[2J"),
        json!([]),
        json!([0, 12]),
        json!([12, 0]),
        json!([0, u64::MAX]),
        json!(["mrac", "mrac"]),
        json!({"index": 0, "count": u64::MAX}),
        json!({"index": 3, "count": 2}),
        json!(null),
        json!(true),
    ]);
    let logs = prop::sample::select(vec![
        "".to_string(),
        "{}\n".to_string(),
        "not json\n".to_string(),
        r#"{"file": "runs/part-000000000-000000012.parquet", "scenarios": [0, 12], "rows": 24, "bytes": 1, "sha256": "x"}"#.to_string() + "\n",
        r#"{"file": "/dev/zero", "scenarios": [0, 12], "rows": 24, "bytes": 1, "sha256": "x"}"#.to_string() + "\n",
        r#"{"file": "runs/part-000000006-000000012.parquet", "scenarios": [6, 12], "rows": 12, "bytes": 0, "sha256": ""}"#.to_string(),
    ]);
    prop_oneof![
        (fields, values).prop_map(|(f, v)| Craft::Field(f, v)),
        (0usize..100_000, 0u8..8, any::<bool>()).prop_map(|(at, bit, rehash)| Craft::Flip {
            at,
            bit,
            rehash
        }),
        (0.0f64..1.0).prop_map(Craft::Cut),
        logs.prop_map(Craft::Log),
    ]
}

/// Applies `craft` to the run directory `dir`.
fn apply(dir: &Path, craft: &Craft) {
    let mut m = manifest(dir);
    let part = dir.join("runs/part-000000000-000000012.parquet");
    let rehash = |m: &mut serde_json::Value, bytes: &[u8]| {
        if let Some(p) = m.pointer_mut("/parts/0") {
            p["bytes"] = bytes.len().into();
            p["sha256"] = adaptmc::run::dir::hex(&Sha256::digest(bytes)).into();
        }
    };
    match craft {
        Craft::Field(pointer, value) => {
            if let Some(v) = m.pointer_mut(pointer) {
                *v = value.clone();
            }
        }
        Craft::Flip {
            at,
            bit,
            rehash: again,
        } => {
            let mut bytes = std::fs::read(&part).unwrap_or_default();
            if !bytes.is_empty() {
                let at = at % bytes.len();
                bytes[at] ^= 1 << bit;
                std::fs::write(&part, &bytes).unwrap();
                if *again {
                    rehash(&mut m, &bytes);
                }
            }
        }
        Craft::Cut(share) => {
            let mut bytes = std::fs::read(&part).unwrap_or_default();
            bytes.truncate((bytes.len() as f64 * share) as usize);
            std::fs::write(&part, &bytes).unwrap();
            rehash(&mut m, &bytes);
        }
        Craft::Log(line) => {
            let log = dir.join("manifest.parts.jsonl");
            let mut f = std::fs::OpenOptions::new()
                .create(true)
                .append(true)
                .open(log)
                .unwrap();
            std::io::Write::write_all(&mut f, line.as_bytes()).unwrap();
        }
    }
    save_manifest(dir, &m);
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig {
        cases: 64,
        ..proptest::prelude::ProptestConfig::default()
    })]

    /// Whatever is done to a run directory, every reader returns, with the run or with an
    /// error; none panics.
    #[test]
    fn no_reader_panics_on_a_crafted_run_directory(
        crafts in proptest::collection::vec(craft(), 1..4)
    ) {
        let tmp = tempfile::tempdir().unwrap();
        let dir = tmp.path().join("run");
        copy_dir(base_run(), &dir);
        for c in &crafts {
            apply(&dir, c);
        }
        if let Ok(state) = adaptmc::run::RunState::read(&dir) {
            let _ = state.describe(&dir);
        }
        if let Ok((_, parts)) = adaptmc::run::open_complete(&dir) {
            let _ = adaptmc::table::read::RunsTable::read(&parts);
        }
        let _ = adaptmc::run::merge(&dir, &adaptmc::run::Silent);
    }
}

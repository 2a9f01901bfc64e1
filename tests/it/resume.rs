//! Runs that survive: kills at any moment, SIGINT and SIGTERM, a full disk, two writers at
//! once, damaged parts, and shards flown as separate processes, each ending with the rows of
//! one uninterrupted run.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use arrow::array::{Array, Int64Array, RecordBatch, StringArray};
use arrow::compute::concat_batches;

use crate::support::{adaptmc, column, copy_dir, parts, read, run_campaign};

/// A campaign of two controllers whose runs take about a second on two cores, in parts of 256
/// scenarios (700 scenarios: three parts).
fn campaign(dir: &Path, sampler: &str, duration_s: f64) -> PathBuf {
    let text = format!(
        r#"
[campaign]
name = "resume"
samples = 700
seed = 7
sampler = "{sampler}"

[sim]
duration_s = {duration_s}

[[controller]]
preset = "mrac"

[[controller]]
preset = "ocm-cov"

[dispersion]
theta_star_scale = {{ dist = "uniform", low = 0.5, high = 1.5 }}
delay_ms = {{ dist = "uniform", low = 0.0, high = 120.0 }}
step_rad = {{ dist = "uniform", low = 0.02, high = 0.15 }}

[failure]
require_bounded = true

[[gate]]
controller = "ocm-cov"
metric = "failure_rate"
max = 0.5
confidence = 0.9
"#
    );
    let path = dir.join(format!("resume-{sampler}.toml"));
    std::fs::write(&path, text).unwrap();
    path
}

fn start(file: &Path, out: &Path, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_adaptmc"))
        .args([
            "run",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

fn run_ok(file: &Path, out: &Path, extra: &[&str]) {
    run_campaign(file.to_str().unwrap(), out, extra);
}

fn signal(child: &Child, name: &str) {
    // The run may have ended before the signal, so kill's own failure is no failure here.
    Command::new("kill")
        .args([&format!("-{name}"), &child.id().to_string()])
        .status()
        .unwrap();
}

/// Starts a run into `out`, kills it with SIGKILL after `after_ms`, checks what it left is
/// readable, resumes it, and checks it ends complete with the rows of `reference`.
fn kill_then_resume(file: &Path, out: &Path, after_ms: u64, reference: &Path) {
    let mut child = start(file, out, &["--quiet"]);
    std::thread::sleep(Duration::from_millis(after_ms));
    signal(&child, "KILL");
    child.wait().unwrap();
    if out.join("manifest.json").exists() {
        assert_readable(out);
    }
    run_ok(file, out, &["--resume"]);
    let (code, text) = status(out);
    assert_eq!(code, 0, "{text}");
    assert_same_run(out, reference);
}

/// Waits until the run in `out` has written its first part (so that a signal then lands in
/// the middle of the run on a machine of any speed), or has ended.
fn wait_for_first_part(child: &mut Child, out: &Path) {
    let deadline = std::time::Instant::now() + Duration::from_secs(120);
    let written = || {
        std::fs::read_dir(out.join("runs")).is_ok_and(|d| {
            d.flatten()
                .any(|e| e.path().extension().is_some_and(|x| x == "parquet"))
        })
    };
    while !written() && child.try_wait().unwrap().is_none() {
        assert!(
            std::time::Instant::now() < deadline,
            "no part written in 120 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Every row of the run in `dir` but its run id, in scenario and controller order: the files
/// a glob of `runs/*.parquet` finds, as a reader of a partial directory would take them.
fn rows(dir: &Path) -> RecordBatch {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.join("runs"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "parquet"))
        .collect();
    files.sort();
    let batches: Vec<RecordBatch> = files.iter().map(|f| read(f)).collect();
    let all = concat_batches(&batches[0].schema(), &batches).unwrap();
    let i = all.schema().index_of("run_id").unwrap();
    let mut all = all;
    all.remove_column(i);
    all
}

fn summary(dir: &Path, name: &str) -> RecordBatch {
    let mut b = read(&dir.join(name));
    if let Ok(i) = b.schema().index_of("run_id") {
        b.remove_column(i);
    }
    b
}

fn status(dir: &Path) -> (i32, String) {
    let o = adaptmc(&["status", dir.to_str().unwrap()]);
    (
        o.status.code().unwrap(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
    )
}

fn assert_same_run(a: &Path, b: &Path) {
    let (ra, rb) = (rows(a), rows(b));
    assert_eq!(
        ra.num_rows(),
        rb.num_rows(),
        "{} vs {}",
        a.display(),
        b.display()
    );
    assert!(
        ra == rb,
        "the rows of {} and {} differ",
        a.display(),
        b.display()
    );
    for table in ["summary.parquet", "comparisons.parquet"] {
        assert!(
            summary(a, table) == summary(b, table),
            "{table} of {} and {} differ",
            a.display(),
            b.display()
        );
    }
}

/// What a killed or interrupted directory must be: readable part by part, each part whole,
/// and its manifest partial (or complete, when the run finished first).
fn assert_readable(dir: &Path) {
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    let listed = parts(dir);
    for p in &listed {
        let b = read(p);
        let scenarios = column::<Int64Array>(&b, "scenario");
        assert_eq!(b.num_rows() % 2, 0, "{}: whole scenarios", p.display());
        assert!(!scenarios.is_empty());
    }
    let status = manifest["status"].as_str().unwrap();
    assert!(status == "partial" || status == "complete", "{status}");
}

#[test]
fn sigkill_at_any_moment_then_resume_gives_the_rows_of_an_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "sobol", 20.0);
    let reference = tmp.path().join("reference");
    run_ok(&file, &reference, &[]);
    for (k, after_ms) in [50u64, 300, 600, 900, 1200].into_iter().enumerate() {
        kill_then_resume(
            &file,
            &tmp.path().join(format!("killed-{k}")),
            after_ms,
            &reference,
        );
    }
}

#[test]
fn sigint_and_sigterm_keep_the_runs_flown_and_say_how_to_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "random", 20.0);
    let reference = tmp.path().join("reference");
    run_ok(&file, &reference, &["--threads", "1"]);
    for (name, code) in [("INT", 130), ("TERM", 143)] {
        let out = tmp.path().join(format!("sig{name}"));
        let mut child = start(&file, &out, &["--quiet"]);
        wait_for_first_part(&mut child, &out);
        signal(&child, name);
        let o = child.wait_with_output().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        if o.status.success() {
            // The run was done before the signal came.
            assert_same_run(&out, &reference);
            continue;
        }
        assert_eq!(o.status.code(), Some(code), "{stderr}");
        let line = stderr.lines().last().unwrap();
        assert!(
            line.starts_with("interrupted: ")
                && line.contains("runs kept; resume with adaptmc run"),
            "{stderr}"
        );
        assert!(line.ends_with("--resume"), "{line}");
        let (status_code, text) = status(&out);
        assert_eq!(status_code, 1, "{text}");
        assert!(text.contains("partial: "), "{text}");
        assert_readable(&out);
        let kept: usize = line["interrupted: ".len()..]
            .split(' ')
            .next()
            .unwrap()
            .parse()
            .unwrap();
        assert_eq!(rows(&out).num_rows(), kept);
        run_ok(&file, &out, &["--resume"]);
        assert_same_run(&out, &reference);
    }
}

#[test]
fn two_writers_of_one_directory_never_leave_a_wrong_complete_run() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "random", 1.0);
    for k in 0..50 {
        let out = tmp.path().join(format!("race-{k}"));
        let a = start(&file, &out, &["--samples", "8", "--seed", "1", "--quiet"]);
        let b = start(&file, &out, &["--samples", "8", "--seed", "2", "--quiet"]);
        let (a, b) = (a.wait_with_output().unwrap(), b.wait_with_output().unwrap());
        let finished = [&a, &b].iter().filter(|o| o.status.success()).count();
        assert_eq!(finished, 1, "one run finishes, the other is refused");
        for o in [&a, &b] {
            if !o.status.success() {
                let e = String::from_utf8_lossy(&o.stderr);
                assert_eq!(o.status.code(), Some(2));
                assert!(
                    e.contains("is being written by adaptmc PID") || e.contains("already holds"),
                    "{e}"
                );
            }
        }
        let manifest: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("manifest.json")).unwrap())
                .unwrap();
        assert_eq!(manifest["status"], "complete");
        let seed = manifest["seed"].as_i64().unwrap();
        let all = rows(&out);
        assert_eq!(all.num_rows(), 16);
        let seeds = column::<Int64Array>(&all, "seed");
        assert!(seeds.iter().all(|s| s == Some(seed)));
        assert_eq!(status(&out).0, 0);
    }
}

#[test]
fn a_damaged_part_is_found_by_status_refused_by_gate_and_flown_again_by_resume() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "lhs", 2.0);
    let reference = tmp.path().join("reference");
    run_ok(&file, &reference, &[]);
    type Damage = fn(&Path);
    let damages: [(&str, Damage); 3] = [
        ("truncated", |p| {
            let len = std::fs::metadata(p).unwrap().len();
            let f = std::fs::OpenOptions::new().write(true).open(p).unwrap();
            f.set_len(len / 2).unwrap();
        }),
        ("flipped", |p| {
            let mut bytes = std::fs::read(p).unwrap();
            bytes[1000] ^= 0x01;
            std::fs::write(p, bytes).unwrap();
        }),
        ("missing", |p| std::fs::remove_file(p).unwrap()),
    ];
    for (what, damage) in damages {
        let out = tmp.path().join(what);
        copy_dir(&reference, &out);
        let part = parts(&out)[1].clone();
        damage(&part);
        let (code, text) = status(&out);
        assert_eq!(code, 2, "{what}: {text}");
        assert!(
            text.contains("damaged") && text.contains("part-000000256-000000512"),
            "{text}"
        );
        let gate = adaptmc(&["gate", out.to_str().unwrap()]);
        assert_eq!(gate.status.code(), Some(2), "{what}");
        assert!(String::from_utf8_lossy(&gate.stderr).contains("is damaged"));
        let replay = adaptmc(&[
            "replay",
            out.to_str().unwrap(),
            "--scenario",
            "1",
            "--controller",
            "mrac",
        ]);
        assert_eq!(replay.status.code(), Some(2), "{what}");
        run_ok(&file, &out, &["--resume"]);
        assert_eq!(status(&out).0, 0);
        assert_same_run(&out, &reference);
    }
}

#[test]
fn shards_flown_as_separate_processes_give_the_rows_and_summary_of_one_for_every_sampler() {
    let tmp = tempfile::tempdir().unwrap();
    for sampler in ["random", "lhs", "sobol"] {
        let file = campaign(tmp.path(), sampler, 2.0);
        let reference = tmp.path().join(format!("one-{sampler}"));
        run_ok(&file, &reference, &[]);
        let sharded = tmp.path().join(format!("sharded-{sampler}"));
        let children: Vec<Child> = (0..3)
            .map(|k| {
                start(
                    &file,
                    &sharded,
                    &["--shard", &format!("{k}/3"), "--threads", "1", "--quiet"],
                )
            })
            .collect();
        for c in children {
            let o = c.wait_with_output().unwrap();
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        }
        let (code, text) = status(&sharded);
        assert_eq!(code, 0, "{sampler}: {text}");
        assert_same_run(&sharded, &reference);
        // Interrupted, then resumed: the same rows again.
        let resumed = tmp.path().join(format!("resumed-{sampler}"));
        kill_then_resume(&file, &resumed, 150, &reference);
    }
}

#[test]
fn an_unfinished_shard_leaves_the_run_unmerged_until_it_is_done() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "random", 1.0);
    let out = tmp.path().join("run");
    run_ok(&file, &out, &["--shard", "0/2"]);
    let (code, text) = status(&out);
    assert_eq!(code, 1, "{text}");
    assert!(
        text.contains("sharded: 1 of 2 shards complete") && text.contains("shard 1/2: not started"),
        "{text}"
    );
    let merge = adaptmc(&["merge", out.to_str().unwrap()]);
    assert_eq!(merge.status.code(), Some(2));
    let gate = adaptmc(&["gate", out.to_str().unwrap()]);
    assert_eq!(gate.status.code(), Some(2));
    // A shard of another split, or of another seed, is refused.
    let o = adaptmc(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--shard",
        "1/3",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("3"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = adaptmc(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--shard",
        "1/2",
        "--seed",
        "9",
        "--quiet",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("seed"));
    // The shard from Slurm's array variables.
    let o = Command::new(env!("CARGO_BIN_EXE_adaptmc"))
        .args([
            "run",
            file.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ])
        .env("SLURM_ARRAY_TASK_ID", "2")
        .env("SLURM_ARRAY_TASK_MIN", "1")
        .env("SLURM_ARRAY_TASK_COUNT", "2")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(status(&out).0, 0);
    let reference = tmp.path().join("one");
    run_ok(&file, &reference, &[]);
    assert_same_run(&out, &reference);
    let names = column::<StringArray>(&rows(&out), "controller").len();
    assert_eq!(names, 1400);
}

/// Two shards that finish together: the first checks whether every shard is in (holding the
/// run's lock) while the second saves itself complete. The second must wait for the lock and
/// merge, not give up because the lock is taken and leave a run no one merges.
#[test]
fn a_shard_finishing_while_another_checks_the_run_still_merges_it() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "random", 2.0);
    let out = tmp.path().join("run");
    run_ok(&file, &out, &["--shard", "0/2"]);
    let mut last = start(&file, &out, &["--shard", "1/2", "--quiet"]);
    // Once the second shard has joined the run (under the run's lock, released then), the
    // first shard's check, held open.
    let manifest = out.join("shards/1-of-2.json");
    for _ in 0..1200 {
        if manifest.exists() {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let lock = std::fs::File::open(out.join(".lock")).unwrap();
    lock.lock().unwrap();
    let complete =
        || std::fs::read_to_string(&manifest).is_ok_and(|t| t.contains("\"status\": \"complete\""));
    for _ in 0..1200 {
        if complete() {
            break;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(complete(), "shard 1/2 never saved itself complete");
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        last.try_wait().unwrap().is_none(),
        "shard 1/2 ended without waiting for the run's lock"
    );
    drop(lock);
    let o = last.wait_with_output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (code, text) = status(&out);
    assert_eq!(code, 0, "{text}");
    let reference = tmp.path().join("one");
    run_ok(&file, &reference, &[]);
    assert_same_run(&out, &reference);
}

/// A tmpfs of `kib` KiB at `dir`, if this process may mount one.
fn mount_tmpfs(dir: &Path, kib: u64) -> bool {
    std::fs::create_dir_all(dir).unwrap();
    Command::new("mount")
        .args([
            "-t",
            "tmpfs",
            "-o",
            &format!("size={kib}k"),
            "tmpfs",
            dir.to_str().unwrap(),
        ])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

#[test]
fn a_full_disk_stops_the_run_with_nothing_incomplete_and_resume_finishes_it() {
    let tmp = tempfile::tempdir().unwrap();
    let file = campaign(tmp.path(), "random", 2.0);
    let reference = tmp.path().join("reference");
    run_ok(&file, &reference, &[]);
    let part_bytes = std::fs::metadata(&parts(&reference)[0]).unwrap().len();
    let disk = tmp.path().join("disk");
    // Room for the first part and a little more, not for the second.
    if !mount_tmpfs(&disk, (part_bytes * 3 / 2).div_ceil(1024) + 16) {
        eprintln!(
            "skipped: cannot mount a tmpfs here (needs root); the full-disk test did not run"
        );
        return;
    }
    struct Unmount<'a>(&'a Path);
    impl Drop for Unmount<'_> {
        fn drop(&mut self) {
            let _ = Command::new("umount").arg(self.0).status();
        }
    }
    let _unmount = Unmount(&disk);
    let out = disk.join("run");
    let o = adaptmc(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("cannot write") && stderr.contains("No space left"),
        "{stderr}"
    );
    assert!(
        stderr.matches("No space left").count() == 1,
        "the cause once: {stderr}"
    );
    // Nothing incomplete under a final name: every part listed is whole, no temporary file
    // is left, no summary was written.
    let (code, text) = status(&out);
    assert_eq!(code, 1, "{text}");
    assert_readable(&out);
    for e in std::fs::read_dir(out.join("runs")).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(!name.ends_with(".tmp"), "{name} left behind");
    }
    assert!(!out.join("summary.parquet").exists());
    let grown = Command::new("mount")
        .args(["-o", "remount,size=64m", disk.to_str().unwrap()])
        .status()
        .unwrap();
    assert!(grown.success());
    run_ok(&file, &out, &["--resume"]);
    assert_same_run(&out, &reference);
}

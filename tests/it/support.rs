//! Helpers shared by the integration tests.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use arrow::array::RecordBatch;
use arrow::compute::concat_batches;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

/// Runs the adaptmc binary with `args`.
pub fn adaptmc(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_adaptmc"))
        .args(args)
        .output()
        .expect("the adaptmc binary runs")
}

/// The campaign the tests fly most: every controller of the paper, 20 s.
pub const SMOKE: &str = "campaigns/smoke.toml";

/// The smoke campaign's controllers, in its file's order.
pub const SMOKE_CONTROLLERS: [&str; 6] = [
    "none",
    "mrac",
    "ocm",
    "ocm-cov",
    "ocm-cov-beta0.5",
    "ocm-norm",
];

/// Runs the campaign file `campaign` into `out` quietly with `extra` flags, expects success,
/// and returns `out`.
pub fn run_campaign(campaign: &str, out: &Path, extra: &[&str]) -> PathBuf {
    let mut args = vec!["run", campaign, "--out", out.to_str().unwrap(), "--quiet"];
    args.extend_from_slice(extra);
    let o = adaptmc(&args);
    assert!(
        o.status.success(),
        "adaptmc {args:?} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    out.to_path_buf()
}

/// Runs adaptmc, expects success and parses its standard output as JSON.
pub fn adaptmc_json(args: &[&str]) -> serde_json::Value {
    let out = adaptmc(args);
    assert!(
        out.status.success(),
        "adaptmc {args:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("JSON on stdout")
}

/// A Parquet file read with the arrow-rs reader, as one batch.
pub fn read(path: &Path) -> RecordBatch {
    let reader = ParquetRecordBatchReaderBuilder::try_new(File::open(path).unwrap())
        .unwrap()
        .build()
        .unwrap();
    let batches: Vec<RecordBatch> = reader.map(Result::unwrap).collect();
    concat_batches(&batches[0].schema(), &batches).unwrap()
}

/// The part files of a run directory's runs table, in scenario order, as its manifest lists
/// them with, for a run not complete, those its log (`manifest.parts.jsonl`) adds.
pub fn parts(dir: &Path) -> Vec<std::path::PathBuf> {
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    let mut parts: Vec<serde_json::Value> = manifest["parts"].as_array().unwrap().clone();
    let log = std::fs::read_to_string(dir.join("manifest.parts.jsonl")).unwrap_or_default();
    // Complete lines only: a kill may cut the last one short.
    let complete = log.rsplit_once('\n').map_or("", |(lines, _)| lines);
    for line in complete.lines() {
        let part: serde_json::Value = serde_json::from_str(line).unwrap();
        if !parts.contains(&part) {
            parts.push(part);
        }
    }
    parts.sort_by_key(|p| p["scenarios"][0].as_u64());
    parts
        .iter()
        .map(|p| dir.join(p["file"].as_str().unwrap()))
        .collect()
}

/// A run directory's whole runs table, its parts concatenated in order.
pub fn read_runs(dir: &Path) -> RecordBatch {
    let batches: Vec<RecordBatch> = parts(dir).iter().map(|p| read(p)).collect();
    concat_batches(&batches[0].schema(), &batches).unwrap()
}

/// A column of `batch` by name, as its concrete array type.
pub fn column<'a, T: 'static>(batch: &'a RecordBatch, name: &str) -> &'a T {
    batch
        .column_by_name(name)
        .unwrap_or_else(|| panic!("no column {name}"))
        .as_any()
        .downcast_ref::<T>()
        .unwrap_or_else(|| panic!("column {name} has another type"))
}

/// A copy of the directory tree `from` at `to`.
pub fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        let target = to.join(e.file_name());
        if e.file_type().unwrap().is_dir() {
            copy_dir(&e.path(), &target);
        } else {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

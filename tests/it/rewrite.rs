//! Runs tables another tool rewrote, in its codec and its encoding, read as adaptmc's own:
//! `replay` matches every row and `gate` gives the same verdicts. (scripts/check-interop.sh
//! does the same with pyarrow itself.)

use std::path::Path;
use std::sync::Arc;

use arrow::array::{ArrayRef, RecordBatch};
use arrow::datatypes::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, GzipLevel, ZstdLevel};
use parquet::file::properties::WriterProperties;
use sha2::{Digest, Sha256};

use crate::support::{SMOKE, SMOKE_CONTROLLERS, adaptmc, read, run_campaign};

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        let target = to.join(path.file_name().unwrap());
        if path.is_dir() {
            copy_dir(&path, &target);
        } else {
            std::fs::copy(&path, &target).unwrap();
        }
    }
}

/// `batch` as pyarrow and Polars write it: list items named "element" in 64-bit large lists,
/// strings as dictionaries.
fn foreign(batch: &RecordBatch) -> RecordBatch {
    let element = Arc::new(Field::new("element", DataType::Float64, true));
    let (fields, columns): (Vec<Field>, Vec<ArrayRef>) = batch
        .schema()
        .fields()
        .iter()
        .zip(batch.columns())
        .map(|(field, column)| {
            let to = match field.data_type() {
                DataType::List(_) => DataType::LargeList(element.clone()),
                DataType::Utf8 => {
                    DataType::Dictionary(Box::new(DataType::Int32), Box::new(DataType::Utf8))
                }
                other => other.clone(),
            };
            let column = arrow::compute::cast(column, &to).unwrap();
            (field.as_ref().clone().with_data_type(to), column)
        })
        .unzip();
    let schema = Schema::new_with_metadata(fields, batch.schema().metadata().clone());
    RecordBatch::try_new(Arc::new(schema), columns).unwrap()
}

/// Copies run `from` to `to` with every part rewritten by [`foreign`] in `codec`, under its
/// name, and the manifest's sizes and checksums updated to match.
fn rewrite(from: &Path, to: &Path, codec: Compression) {
    copy_dir(from, to);
    let manifest_path = to.join("manifest.json");
    let mut manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&manifest_path).unwrap()).unwrap();
    for part in manifest["parts"].as_array_mut().unwrap() {
        let path = to.join(part["file"].as_str().unwrap());
        let batch = foreign(&read(&path));
        let properties = WriterProperties::builder().set_compression(codec).build();
        let mut bytes = Vec::new();
        let mut writer =
            ArrowWriter::try_new(&mut bytes, batch.schema(), Some(properties)).unwrap();
        writer.write(&batch).unwrap();
        writer.close().unwrap();
        std::fs::write(&path, &bytes).unwrap();
        let sha: String = Sha256::digest(&bytes)
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect();
        part["bytes"] = bytes.len().into();
        part["sha256"] = sha.into();
    }
    std::fs::write(manifest_path, manifest.to_string()).unwrap();
}

/// Regression: a runs file rewritten by pyarrow failed to read ("Disabled feature at compile
/// time: snap"), and one rewritten with zstd replayed as different in every list column.
#[test]
fn a_runs_table_rewritten_in_another_codec_and_encoding_reads_the_same() {
    let dir = tempfile::tempdir().unwrap();
    let original = run_campaign(SMOKE, &dir.path().join("original"), &["--samples", "3"]);
    let rules = dir.path().join("rules.toml");
    std::fs::write(
        &rules,
        "[[gate]]\nmetric = \"max_abs_q\"\nquantile = 0.5\nmax = 100.0\n\n\
         [[gate]]\nmetric = \"failure_rate\"\nno_regression_vs = \"baseline\"\n",
    )
    .unwrap();
    let verdicts = |run: &Path, baseline: &Path| {
        let o = adaptmc(&[
            "gate",
            run.to_str().unwrap(),
            "--rules",
            rules.to_str().unwrap(),
            "--baseline",
            baseline.to_str().unwrap(),
            "--json",
        ]);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        json["verdicts"].clone()
    };
    let expected = verdicts(&original, &original);
    let codecs = [
        ("snappy", Compression::SNAPPY),
        ("gzip", Compression::GZIP(GzipLevel::default())),
        ("lz4", Compression::LZ4_RAW),
        ("zstd", Compression::ZSTD(ZstdLevel::default())),
    ];
    for (name, codec) in codecs {
        let copy = dir.path().join(name);
        rewrite(&original, &copy, codec);
        let status = adaptmc(&["status", copy.to_str().unwrap()]);
        assert_eq!(status.status.code(), Some(0), "{name}: {status:?}");
        assert_eq!(verdicts(&copy, &original), expected, "{name}");
        assert_eq!(
            verdicts(&original, &copy),
            expected,
            "{name} as the baseline"
        );
        for scenario in ["0", "1", "2"] {
            for controller in SMOKE_CONTROLLERS {
                let o = adaptmc(&[
                    "replay",
                    copy.to_str().unwrap(),
                    "--scenario",
                    scenario,
                    "--controller",
                    controller,
                ]);
                assert_eq!(
                    o.status.code(),
                    Some(0),
                    "{name}: replay of scenario {scenario}, {controller}:\n{}{}",
                    String::from_utf8_lossy(&o.stdout),
                    String::from_utf8_lossy(&o.stderr)
                );
            }
        }
    }
}

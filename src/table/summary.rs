//! The summary table, one row per controller, as Parquet.

use std::sync::Arc;

use arrow::array::{Array, ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow::datatypes::{DataType, Field, Schema};
use std::path::Path;

use parquet::arrow::ArrowWriter;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use parquet::file::metadata::KeyValue;

use super::TableError;
use super::runs::properties;
use crate::summary::{ControllerSummary, METRICS, OUTCOMES, PairComparison, QUANTILES};

/// The summaries as a record batch; `campaign` and `run_id` fill their columns.
pub fn batch(
    campaign: &str,
    run_id: &str,
    summaries: &[ControllerSummary],
) -> Result<RecordBatch, TableError> {
    let mut fields = Vec::new();
    let mut arrays: Vec<ArrayRef> = Vec::new();
    let mut text = |name: &str, values: Vec<String>| {
        fields.push(Field::new(name, DataType::Utf8, false));
        arrays.push(Arc::new(StringArray::from(values)));
    };
    text("campaign", vec![campaign.to_string(); summaries.len()]);
    text("run_id", vec![run_id.to_string(); summaries.len()]);
    text(
        "controller",
        summaries.iter().map(|s| s.controller.clone()).collect(),
    );
    let mut int = |name: String, values: Vec<i64>| {
        fields.push(Field::new(name, DataType::Int64, false));
        arrays.push(Arc::new(Int64Array::from(values)));
    };
    int(
        "runs".into(),
        summaries.iter().map(|s| s.runs as i64).collect(),
    );
    int(
        "failures".into(),
        summaries.iter().map(|s| s.failures as i64).collect(),
    );
    for (i, outcome) in OUTCOMES.iter().enumerate() {
        int(
            format!("outcome_{}", outcome.as_str()),
            summaries.iter().map(|s| s.outcomes[i] as i64).collect(),
        );
    }
    int(
        "delay_margin_censored".into(),
        summaries
            .iter()
            .map(|s| s.delay_margin_censored as i64)
            .collect(),
    );
    let mut float = |name: String, values: Vec<Option<f64>>| {
        fields.push(Field::new(name, DataType::Float64, true));
        arrays.push(Arc::new(Float64Array::from(values)));
    };
    let finite = |v: f64| v.is_finite().then_some(v);
    float(
        "failure_rate".into(),
        summaries.iter().map(|s| finite(s.failure_rate)).collect(),
    );
    float(
        "failure_rate_lower".into(),
        summaries
            .iter()
            .map(|s| finite(s.failure_rate_lower))
            .collect(),
    );
    float(
        "failure_rate_upper".into(),
        summaries
            .iter()
            .map(|s| finite(s.failure_rate_upper))
            .collect(),
    );
    float(
        "confidence".into(),
        summaries.iter().map(|s| Some(s.confidence)).collect(),
    );
    for (m, metric) in METRICS.iter().enumerate() {
        for (q, (suffix, _)) in QUANTILES.iter().enumerate() {
            float(
                format!("{metric}_{suffix}"),
                summaries.iter().map(|s| s.quantiles[m][q]).collect(),
            );
        }
    }
    Ok(RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays)?)
}

/// The paired comparisons as a record batch, one row per pair of controllers, each with the
/// run it came from (so that a glob over many runs keeps it).
pub fn comparisons_batch(
    campaign: &str,
    run_id: &str,
    campaign_sha256: &str,
    pairs: &[PairComparison],
) -> Result<RecordBatch, TableError> {
    let text = |f: fn(&PairComparison) -> String| {
        Arc::new(StringArray::from(pairs.iter().map(f).collect::<Vec<_>>())) as ArrayRef
    };
    let same = |v: &str| Arc::new(StringArray::from(vec![v; pairs.len()])) as ArrayRef;
    let int = |f: fn(&PairComparison) -> u64| {
        Arc::new(Int64Array::from(
            pairs.iter().map(|p| f(p) as i64).collect::<Vec<_>>(),
        )) as ArrayRef
    };
    let float = |f: fn(&PairComparison) -> Option<f64>| {
        Arc::new(Float64Array::from(pairs.iter().map(f).collect::<Vec<_>>())) as ArrayRef
    };
    // (name, column, nullable)
    let columns: Vec<(&str, ArrayRef, bool)> = vec![
        ("campaign", same(campaign), false),
        ("run_id", same(run_id), false),
        ("campaign_sha256", same(campaign_sha256), false),
        ("controller_a", text(|p| p.a.clone()), false),
        ("controller_b", text(|p| p.b.clone()), false),
        ("scenarios", int(|p| p.scenarios), false),
        ("both_failed", int(|p| p.both_failed), false),
        ("only_a_failed", int(|p| p.only_a_failed), false),
        ("only_b_failed", int(|p| p.only_b_failed), false),
        ("mcnemar_p", float(|p| Some(p.mcnemar_p)), false),
        (
            "median_diff_delay_margin_ms",
            float(|p| p.median_diff_delay_margin_ms),
            true,
        ),
        (
            "median_diff_ise_theta",
            float(|p| p.median_diff_ise_theta),
            true,
        ),
    ];
    let fields: Vec<Field> = columns
        .iter()
        .map(|(name, array, nullable)| Field::new(*name, array.data_type().clone(), *nullable))
        .collect();
    let arrays = columns.into_iter().map(|(_, a, _)| a).collect();
    Ok(RecordBatch::try_new(Arc::new(Schema::new(fields)), arrays)?)
}

/// Writes a batch as Parquet bytes.
pub fn to_parquet(batch: &RecordBatch, metadata: Vec<KeyValue>) -> Result<Vec<u8>, TableError> {
    let mut out = Vec::new();
    let mut writer = ArrowWriter::try_new(&mut out, batch.schema(), Some(properties(metadata)))?;
    writer.write(batch)?;
    writer.close()?;
    Ok(out)
}

/// Every record batch of the Parquet file at `path`.
fn batches(path: &Path) -> Result<Vec<RecordBatch>, TableError> {
    let file = std::fs::File::open(path).map_err(|error| TableError::Io {
        op: "read",
        path: path.display().to_string(),
        error,
    })?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| TableError::Invalid(format!("{}: {e}", path.display())))?
        .build()?;
    Ok(reader.collect::<Result<Vec<_>, _>>()?)
}

/// A column of `batch` by name, as `T`.
fn typed<'b, T: 'static>(
    batch: &'b RecordBatch,
    path: &Path,
    name: &str,
) -> Result<&'b T, TableError> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| {
            TableError::Invalid(format!(
                "{}: no column {name} of the expected type: not a summary of this adaptmc",
                path.display()
            ))
        })
}

/// Reads a summary table written by [`batch`] back.
pub fn read(path: &Path) -> Result<Vec<ControllerSummary>, TableError> {
    let mut out = Vec::new();
    for b in batches(path)? {
        let text = |name| typed::<StringArray>(&b, path, name);
        let int = |name: &str| typed::<Int64Array>(&b, path, name);
        let float = |name: &str| typed::<Float64Array>(&b, path, name);
        let controller = text("controller")?;
        let (runs, failures) = (int("runs")?, int("failures")?);
        let censored = int("delay_margin_censored")?;
        let outcomes: Vec<&Int64Array> = OUTCOMES
            .iter()
            .map(|o| int(&format!("outcome_{}", o.as_str())))
            .collect::<Result<_, _>>()?;
        let rate = float("failure_rate")?;
        let (lower, upper) = (float("failure_rate_lower")?, float("failure_rate_upper")?);
        let confidence = float("confidence")?;
        let mut quantiles = Vec::new();
        for metric in METRICS {
            let columns: Vec<&Float64Array> = QUANTILES
                .iter()
                .map(|(suffix, _)| float(&format!("{metric}_{suffix}")))
                .collect::<Result<_, _>>()?;
            quantiles.push(columns);
        }
        let value = |a: &Float64Array, i: usize| a.is_valid(i).then(|| a.value(i));
        for i in 0..b.num_rows() {
            out.push(ControllerSummary {
                controller: controller.value(i).to_string(),
                runs: runs.value(i) as u64,
                failures: failures.value(i) as u64,
                failure_rate: value(rate, i).unwrap_or(f64::NAN),
                failure_rate_lower: value(lower, i).unwrap_or(f64::NAN),
                failure_rate_upper: value(upper, i).unwrap_or(f64::NAN),
                confidence: value(confidence, i).unwrap_or(f64::NAN),
                outcomes: std::array::from_fn(|k| outcomes[k].value(i) as u64),
                delay_margin_censored: censored.value(i) as u64,
                quantiles: quantiles
                    .iter()
                    .map(|m| m.iter().map(|q| value(q, i)).collect())
                    .collect(),
            });
        }
    }
    Ok(out)
}

/// Reads a comparisons table written by [`comparisons_batch`] back.
pub fn read_comparisons(path: &Path) -> Result<Vec<PairComparison>, TableError> {
    let mut out = Vec::new();
    for b in batches(path)? {
        let text = |name| typed::<StringArray>(&b, path, name);
        let int = |name| typed::<Int64Array>(&b, path, name);
        let float = |name| typed::<Float64Array>(&b, path, name);
        let (a, c) = (text("controller_a")?, text("controller_b")?);
        let scenarios = int("scenarios")?;
        let (both, only_a, only_b) = (
            int("both_failed")?,
            int("only_a_failed")?,
            int("only_b_failed")?,
        );
        let p = float("mcnemar_p")?;
        let (dm, di) = (
            float("median_diff_delay_margin_ms")?,
            float("median_diff_ise_theta")?,
        );
        let value = |x: &Float64Array, i: usize| x.is_valid(i).then(|| x.value(i));
        for i in 0..b.num_rows() {
            out.push(PairComparison {
                a: a.value(i).to_string(),
                b: c.value(i).to_string(),
                scenarios: scenarios.value(i) as u64,
                both_failed: both.value(i) as u64,
                only_a_failed: only_a.value(i) as u64,
                only_b_failed: only_b.value(i) as u64,
                mcnemar_p: p.value(i),
                median_diff_delay_margin_ms: value(dm, i),
                median_diff_ise_theta: value(di, i),
            });
        }
    }
    Ok(out)
}

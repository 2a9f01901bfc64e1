//! The summary table, one row per controller, as Parquet.

use std::sync::Arc;

use arrow::array::{ArrayRef, Float64Array, Int64Array, RecordBatch, StringArray};
use arrow::datatypes::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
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

/// The paired comparisons as a record batch, one row per pair of controllers.
pub fn comparisons_batch(pairs: &[PairComparison]) -> Result<RecordBatch, TableError> {
    let text = |f: fn(&PairComparison) -> String| {
        Arc::new(StringArray::from(pairs.iter().map(f).collect::<Vec<_>>())) as ArrayRef
    };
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

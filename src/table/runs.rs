//! The runs table, one row per (scenario, controller): its schema, defined once here with each
//! column's unit and meaning, and its Parquet writer, which appends a row group at a time.

use std::fs::File;
use std::io::Write;
use std::path::Path;
use std::sync::Arc;

use arrow::array::{
    ArrayRef, BooleanBuilder, Float64Builder, Int64Builder, ListBuilder, RecordBatch, StringBuilder,
};
use arrow::datatypes::{DataType, Field, Schema, SchemaRef};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::metadata::KeyValue;
use parquet::file::properties::{EnabledStatistics, WriterProperties};

use super::TableError;
use crate::campaign::Scenario;
use crate::metrics::{Metric, RunMetrics, Stored};

/// Everything one row says: the scenario, the controller and the run's metrics.
pub struct Row<'a> {
    pub campaign: &'a str,
    pub run_id: &'a str,
    pub seed: u64,
    pub scenario: &'a Scenario,
    pub controller: &'a str,
    pub command_kind: &'static str,
    /// The reset threshold this controller used, if it resets its gain.
    pub reset_threshold: Option<f64>,
    pub metrics: &'a RunMetrics,
    /// The first failure criterion the run broke, if any.
    pub failure: Option<String>,
    /// The delay margin found by search (ms) and whether it is censored at the search's
    /// maximum, when the campaign asks for it.
    pub delay_margin: Option<(f64, bool)>,
}

/// How a column gets its value from a row.
#[derive(Clone, Copy)]
pub enum Value {
    F64(fn(&Row) -> f64),
    OptF64(fn(&Row) -> Option<f64>),
    I64(fn(&Row) -> i64),
    Bool(fn(&Row) -> bool),
    OptBool(fn(&Row) -> Option<bool>),
    Str(fn(&Row) -> Option<String>),
    List(fn(&Row) -> Option<Vec<f64>>),
    /// A scalar metric of the run, stored as it declares.
    Metric(Metric),
}

/// A column of the runs table.
#[derive(Clone, Copy)]
pub struct Column {
    pub name: &'static str,
    /// Unit, stored in the field metadata under "unit"; empty for none.
    pub unit: &'static str,
    pub doc: &'static str,
    pub value: Value,
}

/// The column of scenario fingerprints.
pub const FINGERPRINT: &str = "scenario_fingerprint";

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// The scenario's columns, first in the table.
#[rustfmt::skip]
const SCENARIO: &[Column] = &[
    Column { name: "campaign", unit: "", doc: "campaign name", value: Value::Str(|r| Some(r.campaign.to_string())) },
    Column { name: "run_id", unit: "", doc: "identifier of the campaign run (its UTC start time)", value: Value::Str(|r| Some(r.run_id.to_string())) },
    Column { name: "seed", unit: "", doc: "campaign seed", value: Value::I64(|r| r.seed as i64) },
    Column { name: "scenario", unit: "", doc: "scenario index; every controller flies every scenario", value: Value::I64(|r| r.scenario.index as i64) },
    Column { name: "controller", unit: "", doc: "controller name from the campaign file", value: Value::Str(|r| Some(r.controller.to_string())) },
    Column { name: FINGERPRINT, unit: "", doc: "hash of every parameter the scenario was flown with (theta*, delay, command, initial states, noise and its seed, limits, changes): rows of two runs with equal fingerprints flew the same scenario, so gates pair them", value: Value::Str(|r| Some(r.scenario.fingerprint())) },
    Column { name: "theta_star_scale", unit: "", doc: "factor on the uncertainty theta*", value: Value::F64(|r| r.scenario.theta_star_scale) },
    Column { name: "theta_star", unit: "", doc: "theta* flown (scale times the nominal or dispersed theta*), column-major", value: Value::List(|r| Some(r.scenario.theta_star.clone())) },
    Column { name: "delay_ms", unit: "ms", doc: "input time delay", value: Value::F64(|r| r.scenario.delay_ms) },
    Column { name: "step_rad", unit: "rad", doc: "command amplitude (step size, doublet/square/sine/chirp amplitude, largest pilot hold)", value: Value::F64(|r| r.scenario.step_rad) },
    Column { name: "reset_threshold", unit: "", doc: "gain reset threshold on |e| (eq. 40); null for controllers without reset", value: Value::OptF64(|r| r.reset_threshold) },
    Column { name: "x0", unit: "state units", doc: "initial plant state", value: Value::List(|r| Some(r.scenario.x0.clone())) },
    Column { name: "xm0", unit: "state units", doc: "initial reference-model state", value: Value::List(|r| Some(r.scenario.xm0.clone())) },
    Column { name: "uncertainty_onset_s", unit: "s", doc: "time theta* appears (0: from the start)", value: Value::F64(|r| r.scenario.uncertainty_onset_s) },
    Column { name: "change_at_s", unit: "s", doc: "time of the second change of theta*; null when none", value: Value::OptF64(|r| r.scenario.change_at_s) },
    Column { name: "change_scale", unit: "", doc: "theta* after the change is theta* times this; null when none", value: Value::OptF64(|r| r.scenario.change_scale) },
    Column { name: "actuator_position_limit_rad", unit: "rad", doc: "actuator position limit; null when none", value: Value::OptF64(|r| r.scenario.position_limit_rad) },
    Column { name: "actuator_rate_limit_rad_s", unit: "rad/s", doc: "actuator rate limit; null when none", value: Value::OptF64(|r| r.scenario.rate_limit_rad_s) },
    Column { name: "noise_std", unit: "state units", doc: "sensor noise standard deviation of each state; null when none", value: Value::List(|r| r.scenario.noise_std.clone()) },
    Column { name: "command_kind", unit: "", doc: "step, doublet, square, sine, chirp or pilot", value: Value::Str(|r| Some(r.command_kind.to_string())) },
    Column { name: "command_start_s", unit: "s", doc: "command start time", value: Value::F64(|r| r.scenario.command_start_s) },
    Column { name: "command_width_s", unit: "s", doc: "doublet pulse width", value: Value::OptF64(|r| r.scenario.shape("width_s")) },
    Column { name: "command_period_s", unit: "s", doc: "square-wave period", value: Value::OptF64(|r| r.scenario.shape("period_s")) },
    Column { name: "command_frequency_hz", unit: "Hz", doc: "sine frequency", value: Value::OptF64(|r| r.scenario.shape("frequency_hz")) },
    Column { name: "command_f0_hz", unit: "Hz", doc: "chirp start frequency", value: Value::OptF64(|r| r.scenario.shape("f0_hz")) },
    Column { name: "command_f1_hz", unit: "Hz", doc: "chirp end frequency", value: Value::OptF64(|r| r.scenario.shape("f1_hz")) },
    Column { name: "command_sweep_s", unit: "s", doc: "chirp sweep duration", value: Value::OptF64(|r| r.scenario.shape("sweep_s")) },
    Column { name: "command_hold_min_s", unit: "s", doc: "shortest pilot hold", value: Value::OptF64(|r| r.scenario.shape("hold_min_s")) },
    Column { name: "command_hold_max_s", unit: "s", doc: "longest pilot hold", value: Value::OptF64(|r| r.scenario.shape("hold_max_s")) },
];

/// The columns among the metrics that are not metrics, each after the metric named.
#[rustfmt::skip]
const AMONG_METRICS: &[(&str, Column)] = &[
    ("rho_bound", Column { name: "rho_bound_note", unit: "", doc: "why rho_bound is null: the first condition of Theorem 1 the run breaks (not the ocm law, not a covariance gain, gain normalization, beta > 0, eta >= nu lambda_min, input delay, sensor noise, actuator limits, gain reset, the run stopped early); null when rho_bound is given", value: Value::Str(|r| r.metrics.rho_bound_note.map(str::to_string)) }),
    ("theta_error_norm_final", Column { name: "delay_margin_ms", unit: "ms", doc: "time-delay margin of this scenario and controller by simulation search; null unless [metrics] delay_margin is set", value: Value::OptF64(|r| r.delay_margin.map(|(m, _)| m)) }),
    ("theta_error_norm_final", Column { name: "delay_margin_censored", unit: "", doc: "no instability up to the search's max_ms: the margin is at least delay_margin_ms", value: Value::OptBool(|r| r.delay_margin.map(|(_, c)| c)) }),
    ("gamma_norm_final", Column { name: "theta_final", unit: "", doc: "adaptive parameters theta at the end, column-major", value: Value::List(|r| Some(r.metrics.theta_final.clone())) }),
    ("verdict_window_s", Column { name: "undecided_reason", unit: "", doc: "why the outcome is undecided: short_window, slow_growth (growth shown but less than twofold over the window), unresolved_rate (the rate's confidence interval holds both growth and boundedness), saturated (an input at its position limit for more than 5 % of the window, the loop not shown decaying) or gain_drift (the adaptive gain past every earlier value and doubled over the window); null otherwise", value: Value::Str(|r| r.metrics.undecided_reason.map(str::to_string)) }),
    ("resets", Column { name: "outcome", unit: "", doc: "bounded, limit_cycle, growing_oscillation (unstable), undecided, diverged, non_finite or integrator_limit", value: Value::Str(|r| Some(r.metrics.outcome.as_str().to_string())) }),
    ("resets", Column { name: "failed", unit: "", doc: "whether the run broke a [failure] criterion", value: Value::Bool(|r| r.failure.is_some()) }),
    ("resets", Column { name: "failure_reason", unit: "", doc: "the first criterion broken (an outcome or a metric name); null when the run passed", value: Value::Str(|r| r.failure.clone()) }),
    ("t_end_s", Column { name: "extended_because", unit: "", doc: "with [sim] extend_until_decided_s, why the run flew past the campaign's duration_s: the undecided_reason of its last shorter flight; null when it did not", value: Value::Str(|r| r.metrics.extended_because.map(str::to_string)) }),
];

/// The columns of the runs table, in order: the scenario's, then a column for each metric of
/// [`RunMetrics::METRICS`] (declared once, in `src/metrics/mod.rs`, in this order), with the
/// columns of [`AMONG_METRICS`] after the metric each names.
pub const COLUMNS: &[Column] = &{
    const COUNT: usize = SCENARIO.len() + RunMetrics::METRICS.len() + AMONG_METRICS.len();
    let mut out = [SCENARIO[0]; COUNT];
    let mut n = 0;
    while n < SCENARIO.len() {
        out[n] = SCENARIO[n];
        n += 1;
    }
    let mut i = 0;
    while i < RunMetrics::METRICS.len() {
        let m = RunMetrics::METRICS[i];
        out[n] = Column {
            name: m.name,
            unit: m.unit,
            doc: m.doc,
            value: Value::Metric(m),
        };
        n += 1;
        let mut j = 0;
        while j < AMONG_METRICS.len() {
            if same(AMONG_METRICS[j].0, m.name) {
                out[n] = AMONG_METRICS[j].1;
                n += 1;
            }
            j += 1;
        }
        i += 1;
    }
    assert!(n == COUNT, "a column of AMONG_METRICS follows no metric");
    out
};

/// `a == b`, in a constant.
const fn same(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

/// The Arrow schema of the runs table.
pub fn schema() -> SchemaRef {
    let fields: Vec<Field> = COLUMNS
        .iter()
        .map(|c| {
            let (data_type, nullable) = match c.value {
                Value::F64(_) => (DataType::Float64, false),
                Value::OptF64(_) => (DataType::Float64, true),
                Value::I64(_) => (DataType::Int64, false),
                Value::Bool(_) => (DataType::Boolean, false),
                Value::OptBool(_) => (DataType::Boolean, true),
                Value::Str(_) => (DataType::Utf8, true),
                Value::List(_) => (
                    DataType::List(Arc::new(Field::new("item", DataType::Float64, true))),
                    true,
                ),
                Value::Metric(m) => match m.stored {
                    Stored::Number => (DataType::Float64, false),
                    Stored::NumberOrNull => (DataType::Float64, true),
                    Stored::Count => (DataType::Int64, false),
                },
            };
            let mut field = Field::new(c.name, data_type, nullable);
            if !c.unit.is_empty() {
                field = field.with_metadata(std::collections::HashMap::from([(
                    "unit".to_string(),
                    c.unit.to_string(),
                )]));
            }
            field
        })
        .collect();
    Arc::new(Schema::new(fields))
}

/// Whether adaptmc writes a value in every row of the column `name`, so that a null there
/// means another tool changed the file: the columns the schema declares non-null, the names
/// and the outcome.
pub fn never_null(name: &str) -> bool {
    static NAMES: std::sync::LazyLock<Vec<String>> = std::sync::LazyLock::new(|| {
        let named = [
            "campaign",
            "run_id",
            "controller",
            "command_kind",
            "outcome",
        ];
        let schema = schema();
        let declared = schema.fields().iter().filter(|f| !f.is_nullable());
        declared
            .map(|f| f.name().clone())
            .chain(named.map(String::from))
            .collect()
    });
    NAMES.iter().any(|n| n == name)
}

/// The rows as one record batch.
pub fn batch(rows: &[Row<'_>]) -> Result<RecordBatch, TableError> {
    let arrays: Vec<ArrayRef> = COLUMNS
        .iter()
        .map(|c| -> ArrayRef {
            match c.value {
                Value::F64(f) => floats(rows, |r| Some(f(r))),
                Value::OptF64(f) => floats(rows, f),
                Value::I64(f) => integers(rows, f),
                Value::Metric(m) => {
                    let value = |r: &Row| (m.value)(r.metrics);
                    match m.stored {
                        Stored::Number => floats(rows, |r| Some(value(r))),
                        Stored::NumberOrNull => floats(rows, |r| finite(value(r))),
                        Stored::Count => integers(rows, |r| value(r) as i64),
                    }
                }
                Value::Bool(f) => {
                    let mut b = BooleanBuilder::with_capacity(rows.len());
                    rows.iter().for_each(|r| b.append_value(f(r)));
                    Arc::new(b.finish())
                }
                Value::OptBool(f) => {
                    let mut b = BooleanBuilder::with_capacity(rows.len());
                    rows.iter().for_each(|r| b.append_option(f(r)));
                    Arc::new(b.finish())
                }
                Value::Str(f) => {
                    let mut b = StringBuilder::new();
                    rows.iter().for_each(|r| b.append_option(f(r)));
                    Arc::new(b.finish())
                }
                Value::List(f) => {
                    let mut b = ListBuilder::new(Float64Builder::new());
                    for r in rows {
                        match f(r) {
                            Some(values) => {
                                b.values().append_slice(&values);
                                b.append(true);
                            }
                            None => b.append(false),
                        }
                    }
                    Arc::new(b.finish())
                }
            }
        })
        .collect();
    Ok(RecordBatch::try_new(schema(), arrays)?)
}

/// A Float64 column of `rows`, null where `f` gives `None`.
fn floats(rows: &[Row<'_>], f: impl Fn(&Row) -> Option<f64>) -> ArrayRef {
    let mut b = Float64Builder::with_capacity(rows.len());
    rows.iter().for_each(|r| b.append_option(f(r)));
    Arc::new(b.finish())
}

/// An Int64 column of `rows`.
fn integers(rows: &[Row<'_>], f: impl Fn(&Row) -> i64) -> ArrayRef {
    let mut b = Int64Builder::with_capacity(rows.len());
    rows.iter().for_each(|r| b.append_value(f(r)));
    Arc::new(b.finish())
}

/// Writer properties shared by adaptmc's tables: zstd, dictionary-encoded strings, statistics.
pub fn properties(metadata: Vec<KeyValue>) -> WriterProperties {
    WriterProperties::builder()
        .set_compression(Compression::ZSTD(
            ZstdLevel::try_new(3).expect("valid level"),
        ))
        .set_dictionary_enabled(true)
        .set_statistics_enabled(EnabledStatistics::Chunk)
        .set_key_value_metadata(Some(metadata))
        .build()
}

/// Appends rows to a Parquet file written to `W`, one row group per call to
/// [`RunsWriter::write`].
pub struct RunsWriter<W: Write + Send> {
    writer: ArrowWriter<W>,
}

impl<W: Write + Send> RunsWriter<W> {
    /// A runs table written to `sink`, with provenance `metadata` (key, value) in its footer.
    pub fn new(sink: W, metadata: Vec<KeyValue>) -> Result<Self, TableError> {
        let writer = ArrowWriter::try_new(sink, schema(), Some(properties(metadata)))?;
        Ok(RunsWriter { writer })
    }

    /// Writes `rows` as one row group.
    pub fn write(&mut self, rows: &[Row<'_>]) -> Result<(), TableError> {
        if rows.is_empty() {
            return Ok(());
        }
        self.writer.write(&batch(rows)?)?;
        self.writer.flush()?;
        Ok(())
    }

    /// Writes the footer and gives the sink back.
    pub fn close(self) -> Result<W, TableError> {
        Ok(self.writer.into_inner()?)
    }
}

/// The stored row of (`scenario`, `controller`) in a runs file, as a one-row batch.
pub fn find_row(
    path: &Path,
    scenario: i64,
    controller: &str,
) -> Result<Option<RecordBatch>, TableError> {
    use arrow::array::{Array, Int64Array, StringArray};
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let file = File::open(path).map_err(|source| TableError::Io {
        op: "read",
        path: path.display().to_string(),
        error: source,
    })?;
    let reader = ParquetRecordBatchReaderBuilder::try_new(file)?.build()?;
    for batch in reader {
        let batch = super::read::plain_batch(&batch?)?;
        let column = |name: &str| {
            batch
                .column_by_name(name)
                .ok_or_else(|| TableError::Invalid(format!("{}: no column {name}", path.display())))
        };
        let scenarios = column("scenario")?
            .as_any()
            .downcast_ref::<Int64Array>()
            .ok_or_else(|| TableError::Invalid("scenario is not Int64".into()))?;
        let controllers = column("controller")?
            .as_any()
            .downcast_ref::<StringArray>()
            .ok_or_else(|| TableError::Invalid("controller is not a string".into()))?;
        let hit = (0..batch.num_rows())
            .find(|&i| scenarios.value(i) == scenario && controllers.value(i) == controller);
        if let Some(i) = hit {
            return Ok(Some(batch.slice(i, 1)));
        }
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every metric has its column, as declared, in the declaration's order; and no two
    /// columns share a name.
    #[test]
    fn every_metric_has_its_column() {
        let schema = schema();
        let mut at = Vec::new();
        for m in RunMetrics::METRICS {
            let found: Vec<usize> = (0..COLUMNS.len())
                .filter(|&i| COLUMNS[i].name == m.name)
                .collect();
            let [i] = found[..] else {
                panic!("{}: {} columns", m.name, found.len());
            };
            let c = &COLUMNS[i];
            assert!(matches!(c.value, Value::Metric(v) if v.name == m.name));
            assert_eq!((c.unit, c.doc), (m.unit, m.doc), "{}", m.name);
            let field = schema.field(i);
            let stored = match (field.data_type(), field.is_nullable()) {
                (DataType::Float64, false) => Stored::Number,
                (DataType::Float64, true) => Stored::NumberOrNull,
                (DataType::Int64, false) => Stored::Count,
                other => panic!("{}: {other:?}", m.name),
            };
            assert_eq!(stored, m.stored, "{}", m.name);
            at.push(i);
        }
        assert!(
            at.is_sorted(),
            "metric columns out of the declaration's order"
        );
        for (i, c) in COLUMNS.iter().enumerate() {
            assert!(
                !COLUMNS[..i].iter().any(|d| d.name == c.name),
                "two columns {}",
                c.name
            );
        }
    }
}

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
use crate::metrics::RunMetrics;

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
pub enum Value {
    F64(fn(&Row) -> f64),
    OptF64(fn(&Row) -> Option<f64>),
    I64(fn(&Row) -> i64),
    Bool(fn(&Row) -> bool),
    OptBool(fn(&Row) -> Option<bool>),
    Str(fn(&Row) -> Option<String>),
    List(fn(&Row) -> Option<Vec<f64>>),
}

/// A column of the runs table.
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

/// The columns of the runs table, in order.
#[rustfmt::skip]
pub const COLUMNS: &[Column] = &[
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
    Column { name: "ise_theta", unit: "rad^2 s", doc: "integral of (theta_m - theta)^2 dt, the tracked state's squared error", value: Value::F64(|r| r.metrics.ise_theta) },
    Column { name: "l2_e", unit: "state units s^0.5", doc: "sqrt of the integral of e'e dt, e = xm - x", value: Value::F64(|r| r.metrics.l2_e) },
    Column { name: "max_abs_e", unit: "state units", doc: "largest |e_i| over time and states", value: Value::F64(|r| r.metrics.max_abs_e) },
    Column { name: "max_abs_theta_error_rad", unit: "rad", doc: "largest |theta_m - theta|", value: Value::F64(|r| r.metrics.max_abs_theta_error_rad) },
    Column { name: "max_abs_q", unit: "rad/s", doc: "largest |q|, the pitch rate (the plant's rate state)", value: Value::F64(|r| r.metrics.max_abs_q) },
    Column { name: "max_abs_u", unit: "rad", doc: "largest |u|, the elevator command after actuator limits", value: Value::F64(|r| r.metrics.max_abs_u) },
    Column { name: "max_abs_du_rad_s", unit: "rad/s", doc: "largest control rate |u_k - u_(k-1)| / dt", value: Value::F64(|r| r.metrics.max_abs_du_rad_s) },
    Column { name: "ultimate_bound_e", unit: "state units", doc: "ultimate-bound estimate: largest |e| over the last fifth of the run; null when it stopped early", value: Value::OptF64(|r| finite(r.metrics.ultimate_bound_e)) },
    Column { name: "rho_bound", unit: "state units", doc: "Theorem 1's ultimate bound rho (eq. 13) with the run's smallest lambda_min(gamma); null where the theorem does not cover the run", value: Value::OptF64(|r| finite(r.metrics.rho_bound)) },
    Column { name: "rho_bound_note", unit: "", doc: "why rho_bound is null: the first condition of Theorem 1 the run breaks (not the ocm law, not a covariance gain, gain normalization, beta > 0, eta >= nu lambda_min, input delay, sensor noise, actuator limits, gain reset, the run stopped early); null when rho_bound is given", value: Value::Str(|r| r.metrics.rho_bound_note.map(str::to_string)) },
    Column { name: "hf_index_q", unit: "", doc: "fraction of the energy of q above the reference model's bandwidth (2nd-order high-pass)", value: Value::OptF64(|r| finite(r.metrics.hf_index_q)) },
    Column { name: "hf_index_u", unit: "", doc: "fraction of the energy of u above the reference model's bandwidth", value: Value::OptF64(|r| finite(r.metrics.hf_index_u)) },
    Column { name: "theta_error_norm_final", unit: "", doc: "Frobenius norm of theta - theta* at the end", value: Value::F64(|r| r.metrics.theta_error_norm_final) },
    Column { name: "delay_margin_ms", unit: "ms", doc: "time-delay margin of this scenario and controller by simulation search; null unless [metrics] delay_margin is set", value: Value::OptF64(|r| r.delay_margin.map(|(m, _)| m)) },
    Column { name: "delay_margin_censored", unit: "", doc: "no instability up to the search's max_ms: the margin is at least delay_margin_ms", value: Value::OptBool(|r| r.delay_margin.map(|(_, c)| c)) },
    Column { name: "gamma_norm_final", unit: "", doc: "Frobenius norm of the adaptive gain the law used at the end", value: Value::F64(|r| r.metrics.gamma_norm_final) },
    Column { name: "theta_final", unit: "", doc: "adaptive parameters theta at the end, column-major", value: Value::List(|r| Some(r.metrics.theta_final.clone())) },
    Column { name: "oscillation_growth", unit: "", doc: "oscillation amplitude of e in the last fifth over the fifth before (descriptive: the outcome comes from the verdict); null when not measurable", value: Value::OptF64(|r| finite(r.metrics.oscillation_growth)) },
    Column { name: "growth_rate_per_s", unit: "1/s", doc: "the verdict's growth rate of a small perturbation (the twin's distance) over its evaluation window; null when the run stopped early", value: Value::OptF64(|r| finite(r.metrics.growth_rate_per_s)) },
    Column { name: "growth_rate_se_per_s", unit: "1/s", doc: "standard error of growth_rate_per_s: a rate is growth when it exceeds the growth threshold (the reference model's bandwidth / 1200; 0.0010 /s on the paper's aircraft) by 5.2 standard errors, and bounded when 1.44 standard errors above it stay below the threshold or ln 10 over the window; null when the run stopped early", value: Value::OptF64(|r| finite(r.metrics.growth_rate_se_per_s)) },
    Column { name: "verdict_window_s", unit: "s", doc: "length of the verdict's evaluation window: the span after the last plant change less its first quarter; null when the run stopped early", value: Value::OptF64(|r| finite(r.metrics.verdict_window_s)) },
    Column { name: "undecided_reason", unit: "", doc: "why the outcome is undecided: short_window, slow_growth (growth shown but less than twofold over the window), unresolved_rate (the rate's confidence interval holds both growth and boundedness), saturated (an input at its position limit for more than 5 % of the window, the loop not shown decaying) or gain_drift (the adaptive gain past every earlier value and doubled over the window); null otherwise", value: Value::Str(|r| r.metrics.undecided_reason.map(str::to_string)) },
    Column { name: "gamma_growth_per_s", unit: "1/s", doc: "growth of the adaptive gain over the evaluation window: (ln |gamma| at the end - ln |gamma| at the window's start) / window, Frobenius norms before normalization; null when the run stopped early", value: Value::OptF64(|r| finite(r.metrics.gamma_growth_per_s)) },
    Column { name: "theta_growth_per_s", unit: "1/s", doc: "growth of the adaptive parameters over the evaluation window, as gamma_growth_per_s of |theta|", value: Value::OptF64(|r| finite(r.metrics.theta_growth_per_s)) },
    Column { name: "saturated_share", unit: "", doc: "share of the evaluation window's samples with an input at its position limit; null when the run stopped early", value: Value::OptF64(|r| finite(r.metrics.saturated_share)) },
    Column { name: "limit_cycle_amplitude_rad", unit: "rad", doc: "amplitude of a limit cycle in the tracked state's error; null unless the outcome is limit_cycle", value: Value::OptF64(|r| finite(r.metrics.limit_cycle_amplitude_rad)) },
    Column { name: "limit_cycle_frequency_hz", unit: "Hz", doc: "frequency of a limit cycle; null unless the outcome is limit_cycle", value: Value::OptF64(|r| finite(r.metrics.limit_cycle_frequency_hz)) },
    Column { name: "stiffness_max_per_s", unit: "1/s", doc: "largest estimated |eigenvalue| of the loop's fast modes (the adaptive law's stiffness)", value: Value::F64(|r| r.metrics.stiffness_max_per_s) },
    Column { name: "substeps_max", unit: "", doc: "most sub-steps one step needed to integrate the law stably (1: never too stiff for dt)", value: Value::I64(|r| i64::from(r.metrics.substeps_max)) },
    Column { name: "dt_needed_s", unit: "s", doc: "with outcome integrator_limit, the step that would have integrated the law stably; null otherwise", value: Value::OptF64(|r| finite(r.metrics.dt_needed_s)) },
    Column { name: "resets", unit: "", doc: "gain resets that fired (eq. 40)", value: Value::I64(|r| i64::from(r.metrics.resets)) },
    Column { name: "outcome", unit: "", doc: "bounded, limit_cycle, growing_oscillation (unstable), undecided, diverged, non_finite or integrator_limit", value: Value::Str(|r| Some(r.metrics.outcome.as_str().to_string())) },
    Column { name: "failed", unit: "", doc: "whether the run broke a [failure] criterion", value: Value::Bool(|r| r.failure.is_some()) },
    Column { name: "failure_reason", unit: "", doc: "the first criterion broken (an outcome or a metric name); null when the run passed", value: Value::Str(|r| r.failure.clone()) },
    Column { name: "t_end_s", unit: "s", doc: "time the run ended: its duration (longer when it was extended), or when it diverged", value: Value::F64(|r| r.metrics.t_end_s) },
    Column { name: "extended_because", unit: "", doc: "with [sim] extend_until_decided_s, why the run flew past the campaign's duration_s: the undecided_reason of its last shorter flight; null when it did not", value: Value::Str(|r| r.metrics.extended_because.map(str::to_string)) },
];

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

/// The rows as one record batch.
pub fn batch(rows: &[Row<'_>]) -> Result<RecordBatch, TableError> {
    let arrays: Vec<ArrayRef> = COLUMNS
        .iter()
        .map(|c| -> ArrayRef {
            match c.value {
                Value::F64(f) => {
                    let mut b = Float64Builder::with_capacity(rows.len());
                    rows.iter().for_each(|r| b.append_value(f(r)));
                    Arc::new(b.finish())
                }
                Value::OptF64(f) => {
                    let mut b = Float64Builder::with_capacity(rows.len());
                    rows.iter().for_each(|r| b.append_option(f(r)));
                    Arc::new(b.finish())
                }
                Value::I64(f) => {
                    let mut b = Int64Builder::with_capacity(rows.len());
                    rows.iter().for_each(|r| b.append_value(f(r)));
                    Arc::new(b.finish())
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

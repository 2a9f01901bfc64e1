//! The time history of one run: t, x, xm, r, u, the delayed u, Θ, the gain Γ the law used,
//! the twin's log growth (the verdict's perturbation) and the stiffness estimate, one row a step, written as CSV or Parquet according to the file's extension.

use std::io::Write;
use std::path::Path;
use std::sync::Arc;

use arrow::array::{ArrayRef, Float64Array, RecordBatch};
use arrow::datatypes::{DataType, Field, Schema};
use parquet::arrow::ArrowWriter;
use parquet::basic::{Compression, ZstdLevel};
use parquet::file::properties::WriterProperties;

use super::TableError;
use crate::sim::{Observer, Sample};

/// Columns of a trace, filled sample by sample.
pub struct Trace {
    names: Vec<String>,
    columns: Vec<Vec<f64>>,
    /// Times of the samples that follow a gain reset (eq. 40).
    resets_s: Vec<f64>,
}

impl Trace {
    /// A trace for a plant with these state names, `p` inputs and `m` basis functions.
    pub fn new(state_names: &[String], p: usize, m: usize) -> Self {
        let mut names = vec!["t_s".to_string()];
        names.extend(state_names.iter().map(|s| format!("x_{s}")));
        names.extend(state_names.iter().map(|s| format!("xm_{s}")));
        names.push("r".into());
        let input = |prefix: &str, j: usize| {
            if p == 1 {
                prefix.to_string()
            } else {
                format!("{prefix}_{j}")
            }
        };
        names.extend((0..p).map(|j| input("u", j)));
        names.extend((0..p).map(|j| input("u_delayed", j)));
        for j in 0..p {
            names.extend((0..m).map(|i| input(&format!("theta_{i}"), j)));
        }
        for j in 0..m {
            names.extend((0..m).map(|i| format!("gamma_{i}{j}")));
        }
        names.push("twin_growth".into());
        names.push("stiffness_per_s".into());
        let columns = vec![Vec::new(); names.len()];
        Trace {
            names,
            columns,
            resets_s: Vec::new(),
        }
    }

    pub fn rows(&self) -> usize {
        self.columns[0].len()
    }

    /// The column of that name (`t_s`, `x_q`, `gamma_01`, …), if the trace has it.
    pub fn column(&self, name: &str) -> Option<&[f64]> {
        let i = self.names.iter().position(|n| n == name)?;
        Some(&self.columns[i])
    }

    /// Times of the samples that follow a gain reset (eq. 40).
    pub fn resets_s(&self) -> &[f64] {
        &self.resets_s
    }

    /// Writes the trace to `path`: Parquet for `.parquet`, CSV for `.csv`.
    pub fn write(&self, path: &Path) -> Result<(), TableError> {
        let io = |source| TableError::Io {
            op: "write",
            path: path.display().to_string(),
            error: source,
        };
        let bytes = match path.extension().and_then(|e| e.to_str()) {
            Some("csv") => self.to_csv(),
            Some("parquet") => self.to_parquet()?,
            _ => {
                return Err(TableError::Invalid(format!(
                    "trace file {} needs the extension .csv or .parquet",
                    path.display()
                )));
            }
        };
        std::fs::write(path, bytes).map_err(io)
    }

    /// The trace as CSV text, full precision.
    pub fn to_csv(&self) -> Vec<u8> {
        let mut out = Vec::new();
        writeln!(out, "{}", self.names.join(",")).expect("writing to memory");
        for row in 0..self.rows() {
            let line: Vec<String> = self.columns.iter().map(|c| c[row].to_string()).collect();
            writeln!(out, "{}", line.join(",")).expect("writing to memory");
        }
        out
    }

    /// The trace as a zstd-compressed Parquet file in memory.
    pub fn to_parquet(&self) -> Result<Vec<u8>, TableError> {
        let fields: Vec<Field> = self
            .names
            .iter()
            .map(|n| Field::new(n, DataType::Float64, false))
            .collect();
        let schema = Arc::new(Schema::new(fields));
        let arrays: Vec<ArrayRef> = self
            .columns
            .iter()
            .map(|c| Arc::new(Float64Array::from(c.clone())) as ArrayRef)
            .collect();
        let batch = RecordBatch::try_new(schema.clone(), arrays)?;
        let props = WriterProperties::builder()
            .set_compression(Compression::ZSTD(ZstdLevel::default()))
            .build();
        let mut out = Vec::new();
        let mut writer = ArrowWriter::try_new(&mut out, schema, Some(props))?;
        writer.write(&batch)?;
        writer.close()?;
        Ok(out)
    }
}

impl Observer for Trace {
    fn observe(&mut self, s: &Sample<'_>) {
        let values = std::iter::once(s.t)
            .chain(s.x.iter().copied())
            .chain(s.xm.iter().copied())
            .chain(std::iter::once(s.r))
            .chain(s.u.iter().copied())
            .chain(s.u_plant.iter().copied())
            .chain(s.theta.iter().copied())
            .chain(s.gamma.iter().map(|g| g * s.gamma_scale))
            .chain([s.twin_growth, s.stiffness]);
        for (column, v) in self.columns.iter_mut().zip(values) {
            column.push(v);
        }
        if s.reset {
            self.resets_s.push(s.t);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::preset;
    use crate::metrics::measure;
    use crate::model::Model;
    use crate::sim::{Command, Flight, Integrator, SimConfig};
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

    fn traced() -> Trace {
        let model = Model::gtm_pitch(1.0);
        let names = model.plant.state_names.clone();
        let flight = Flight::new(model, preset("ocm-cov").unwrap(), 0.05, Command::step(0.1));
        let config = SimConfig::new(1.0, 0.01, Integrator::Rk4).unwrap();
        let mut trace = Trace::new(&names, 1, 3);
        measure(&flight, &config, &mut trace);
        trace
    }

    #[test]
    fn parquet_trace_reads_back() {
        let trace = traced();
        let bytes = bytes::Bytes::from(trace.to_parquet().unwrap());
        let reader = ParquetRecordBatchReaderBuilder::try_new(bytes)
            .unwrap()
            .build()
            .unwrap();
        let batches: Vec<_> = reader.map(|b| b.unwrap()).collect();
        let rows: usize = batches.iter().map(|b| b.num_rows()).sum();
        assert_eq!(rows, 101);
        let schema = batches[0].schema();
        let names: Vec<&str> = schema.fields().iter().map(|f| f.name().as_str()).collect();
        assert_eq!(
            &names[..5],
            ["t_s", "x_alpha", "x_theta", "x_q", "xm_alpha"]
        );
        assert!(names.contains(&"gamma_22") && names.contains(&"u_delayed"));
        assert_eq!(names[names.len() - 2..], ["twin_growth", "stiffness_per_s"]);
        assert_eq!(names.len(), 1 + 3 + 3 + 1 + 1 + 1 + 3 + 9 + 2);
    }

    #[test]
    fn csv_trace_has_a_header_and_a_row_a_step() {
        let csv = String::from_utf8(traced().to_csv()).unwrap();
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines.len(), 102);
        assert!(lines[0].starts_with("t_s,x_alpha,x_theta,x_q,"));
        assert!(lines[101].starts_with("1,"));
    }
}

//! Reading a run directory's runs table back, for gates and comparisons.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use arrow::array::RecordBatch;
use arrow::array::{Array, BooleanArray, Float64Array, Int64Array, StringArray};
use arrow::datatypes::DataType;
use parquet::arrow::ProjectionMask;
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;

use super::TableError;
use super::runs::FINGERPRINT;

/// The columns of a runs table that verdicts need, for every row in file order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RunsTable {
    pub controller: Vec<String>,
    pub scenario: Vec<i64>,
    pub failed: Vec<bool>,
    /// Each row's scenario fingerprint; `None` in tables written before it was stored.
    pub fingerprint: Vec<Option<String>>,
    /// Every floating-point column by name; null as `None`.
    pub floats: BTreeMap<String, Vec<Option<f64>>>,
}

impl RunsTable {
    /// Reads the runs table from its part files, in order.
    pub fn read(parts: &[PathBuf]) -> Result<Self, TableError> {
        let mut table = RunsTable::default();
        for file in parts {
            table.append(file)?;
        }
        Ok(table)
    }

    fn append(&mut self, path: &Path) -> Result<(), TableError> {
        let bad = |what: &str| TableError::Invalid(format!("{}: {what}", path.display()));
        let file = File::open(path).map_err(|source| TableError::Io {
            op: "read",
            path: path.display().to_string(),
            error: source,
        })?;
        for batch in ParquetRecordBatchReaderBuilder::try_new(file)?.build()? {
            let batch = batch?;
            let typed = |name: &str| {
                batch
                    .column_by_name(name)
                    .ok_or_else(|| bad(&format!("no column {name}: not a runs table")))
            };
            let controller = typed("controller")?
                .as_any()
                .downcast_ref::<StringArray>()
                .ok_or_else(|| bad("controller is not a string column"))?;
            let scenario = typed("scenario")?
                .as_any()
                .downcast_ref::<Int64Array>()
                .ok_or_else(|| bad("scenario is not an Int64 column"))?;
            let failed = typed("failed")?
                .as_any()
                .downcast_ref::<BooleanArray>()
                .ok_or_else(|| bad("failed is not a boolean column"))?;
            let fingerprint = batch
                .column_by_name(FINGERPRINT)
                .and_then(|c| c.as_any().downcast_ref::<StringArray>());
            for i in 0..batch.num_rows() {
                self.controller.push(controller.value(i).to_string());
                self.scenario.push(scenario.value(i));
                self.failed.push(failed.value(i));
                self.fingerprint.push(
                    fingerprint
                        .filter(|f| f.is_valid(i))
                        .map(|f| f.value(i).to_string()),
                );
            }
            for (field, column) in batch.schema().fields().iter().zip(batch.columns()) {
                if field.data_type() != &DataType::Float64 {
                    continue;
                }
                let values = column
                    .as_any()
                    .downcast_ref::<Float64Array>()
                    .expect("a Float64 column");
                self.floats
                    .entry(field.name().clone())
                    .or_default()
                    .extend(values.iter());
            }
        }
        Ok(())
    }

    pub fn rows(&self) -> usize {
        self.controller.len()
    }

    /// Controller names in order of first appearance.
    pub fn controllers(&self) -> Vec<String> {
        let mut names: Vec<String> = Vec::new();
        for c in &self.controller {
            if !names.contains(c) {
                names.push(c.clone());
            }
        }
        names
    }

    /// Row indices of one controller.
    pub fn rows_of(&self, controller: &str) -> Vec<usize> {
        (0..self.rows())
            .filter(|&i| self.controller[i] == controller)
            .collect()
    }
}

/// Reads only the columns `names` of the Parquet file at `path`, batch by batch.
pub fn read_columns(
    path: &Path,
    names: &[&str],
    mut each: impl FnMut(&RecordBatch) -> Result<(), TableError>,
) -> Result<(), TableError> {
    let file = File::open(path).map_err(|source| TableError::Io {
        op: "read",
        path: path.display().to_string(),
        error: source,
    })?;
    let builder = ParquetRecordBatchReaderBuilder::try_new(file)
        .map_err(|e| TableError::Invalid(format!("{}: {e}", path.display())))?;
    let mask = ProjectionMask::columns(builder.parquet_schema(), names.iter().copied());
    for batch in builder.with_projection(mask).build()? {
        let batch = batch.map_err(|e| TableError::Invalid(format!("{}: {e}", path.display())))?;
        for name in names {
            if batch.column_by_name(name).is_none() {
                return Err(TableError::Invalid(format!(
                    "{}: no column {name}: not a runs table of this adaptmc",
                    path.display()
                )));
            }
        }
        each(&batch)?;
    }
    Ok(())
}

/// A column of `batch` as `T` (a column [`read_columns`] read).
pub fn column<'b, T: 'static>(batch: &'b RecordBatch, name: &str) -> Result<&'b T, TableError> {
    batch
        .column_by_name(name)
        .and_then(|c| c.as_any().downcast_ref::<T>())
        .ok_or_else(|| TableError::Invalid(format!("column {name} has the wrong type")))
}

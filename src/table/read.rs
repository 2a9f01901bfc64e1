//! Reading a run directory's runs table back, for gates and comparisons.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use arrow::array::{Array, ArrayRef, BooleanArray, Float64Array, Int64Array, StringArray};
use arrow::array::{RecordBatch, RecordBatchOptions};
use arrow::datatypes::{DataType, Field, Schema};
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
    /// Every numeric column by name (floating-point, and integer counts as floats); null as
    /// `None`.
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
            let batch = plain_batch(&batch?)?;
            check_never_null(&batch, path)?;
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
                let any = column.as_any();
                let values: Vec<Option<f64>> = if let Some(v) = any.downcast_ref::<Float64Array>() {
                    v.iter().collect()
                } else if let Some(v) = any.downcast_ref::<Int64Array>() {
                    // Counts (resets, substeps_max) are gated as numbers.
                    v.iter().map(|v| v.map(|v| v as f64)).collect()
                } else {
                    continue;
                };
                self.floats
                    .entry(field.name().clone())
                    .or_default()
                    .extend(values);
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
        let batch = plain_batch(&batch)?;
        check_never_null(&batch, path)?;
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

/// A null where adaptmc always writes a value ([`super::runs::never_null`]) is an error, never
/// read as a value (a null `failed` would read as false).
fn check_never_null(batch: &RecordBatch, path: &Path) -> Result<(), TableError> {
    for (field, column) in batch.schema().fields().iter().zip(batch.columns()) {
        if column.null_count() > 0 && super::runs::never_null(field.name()) {
            return Err(TableError::Invalid(format!(
                "{}: column {} holds {} where adaptmc always writes a value: the file was changed after adaptmc wrote it",
                path.display(),
                field.name(),
                crate::text::count(column.null_count(), "null")
            )));
        }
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

/// The type that `data_type`'s values have whatever the writer's encoding: a dictionary is its
/// values, large and view strings are strings, and every kind of list is a list of nullable
/// items named "item", as adaptmc writes them. Other tools rewrite adaptmc's tables with their
/// own choices (pyarrow names list items "element", Polars writes large strings and lists).
pub fn plain_type(data_type: &DataType) -> DataType {
    match data_type {
        DataType::Dictionary(_, values) => plain_type(values),
        DataType::LargeUtf8 | DataType::Utf8View => DataType::Utf8,
        DataType::List(item)
        | DataType::LargeList(item)
        | DataType::ListView(item)
        | DataType::LargeListView(item)
        | DataType::FixedSizeList(item, _) => DataType::List(Arc::new(Field::new(
            "item",
            plain_type(item.data_type()),
            true,
        ))),
        other => other.clone(),
    }
}

/// `array` as its [`plain_type`]: the same values in the encoding adaptmc writes.
pub fn plain(array: &ArrayRef) -> Result<ArrayRef, TableError> {
    let to = plain_type(array.data_type());
    if &to == array.data_type() {
        return Ok(array.clone());
    }
    Ok(arrow::compute::cast(array, &to)?)
}

/// Every column of `batch` as its [`plain_type`], so that readers see one type per column
/// whichever tool wrote the file.
pub fn plain_batch(batch: &RecordBatch) -> Result<RecordBatch, TableError> {
    let schema = batch.schema();
    if schema
        .fields()
        .iter()
        .all(|f| &plain_type(f.data_type()) == f.data_type())
    {
        return Ok(batch.clone());
    }
    let columns = batch
        .columns()
        .iter()
        .map(plain)
        .collect::<Result<Vec<_>, _>>()?;
    let fields: Vec<Field> = schema
        .fields()
        .iter()
        .map(|f| f.as_ref().clone().with_data_type(plain_type(f.data_type())))
        .collect();
    let schema = Schema::new_with_metadata(fields, schema.metadata().clone());
    let options = RecordBatchOptions::new().with_row_count(Some(batch.num_rows()));
    Ok(RecordBatch::try_new_with_options(
        Arc::new(schema),
        columns,
        &options,
    )?)
}

/// Whether `a` and `b` hold the same values, nulls in the same places, whatever their
/// encodings (offsets, dictionaries, list kinds, item names).
pub fn same_values(a: &ArrayRef, b: &ArrayRef) -> Result<bool, TableError> {
    let (a, b) = (plain(a)?, plain(b)?);
    Ok(a.data_type() == b.data_type() && a.to_data() == b.to_data())
}

#[cfg(test)]
mod tests {
    use super::*;
    use arrow::array::{DictionaryArray, LargeListArray, LargeStringArray, ListArray, StringArray};
    use arrow::datatypes::{Float64Type, Int32Type};

    fn list(values: &[Option<Vec<Option<f64>>>]) -> ListArray {
        ListArray::from_iter_primitive::<Float64Type, _, _>(values.iter().cloned())
    }

    #[test]
    fn equal_lists_compare_equal_in_any_encoding() {
        let rows = [Some(vec![Some(1.0), Some(-0.5)]), None, Some(vec![])];
        let ours: ArrayRef = Arc::new(list(&rows));
        let large: ArrayRef = Arc::new(LargeListArray::from_iter_primitive::<Float64Type, _, _>(
            rows.iter().cloned(),
        ));
        // pyarrow's item name and non-null items.
        let element = Arc::new(Field::new("element", DataType::Float64, false));
        let renamed: ArrayRef = Arc::new(
            ListArray::try_new(
                element,
                list(&rows).offsets().clone(),
                list(&rows).values().clone(),
                list(&rows).nulls().cloned(),
            )
            .unwrap(),
        );
        // The second row of a longer list: other offsets.
        let longer = list(&[Some(vec![Some(9.0)]), rows[0].clone()]);
        let sliced: ArrayRef = Arc::new(longer.slice(1, 1));
        for other in [&large, &renamed] {
            assert!(same_values(&ours, other).unwrap(), "{other:?}");
        }
        assert!(same_values(&ours.slice(0, 1), &sliced).unwrap());
        let changed: ArrayRef = Arc::new(list(&[Some(vec![Some(1.0), Some(-0.25)])]));
        assert!(!same_values(&ours.slice(0, 1), &changed).unwrap());
        let null: ArrayRef = Arc::new(list(&[None]));
        assert!(!same_values(&ours.slice(2, 1), &null).unwrap());
    }

    #[test]
    fn equal_strings_compare_equal_in_any_encoding() {
        let ours: ArrayRef = Arc::new(StringArray::from(vec![Some("ocm"), None, Some("ocm")]));
        let large: ArrayRef =
            Arc::new(LargeStringArray::from(vec![Some("ocm"), None, Some("ocm")]));
        let dictionary: ArrayRef = Arc::new(
            vec![Some("ocm"), None, Some("ocm")]
                .into_iter()
                .collect::<DictionaryArray<Int32Type>>(),
        );
        assert!(same_values(&ours, &large).unwrap());
        assert!(same_values(&ours, &dictionary).unwrap());
        let other: ArrayRef = Arc::new(StringArray::from(vec![Some("ocm"), None, Some("mrac")]));
        assert!(!same_values(&dictionary, &other).unwrap());
        let numbers: ArrayRef = Arc::new(Float64Array::from(vec![1.0, 2.0, 3.0]));
        assert!(!same_values(&ours, &numbers).unwrap());
    }

    #[test]
    fn a_plain_batch_keeps_names_nullability_and_metadata() {
        let field = Field::new("controller", DataType::LargeUtf8, false)
            .with_metadata([("unit".to_string(), "ms".to_string())]);
        let schema = Arc::new(Schema::new(vec![field]));
        let column: ArrayRef = Arc::new(LargeStringArray::from(vec!["ocm", "mrac"]));
        let batch = RecordBatch::try_new(schema, vec![column]).unwrap();
        let plain = plain_batch(&batch).unwrap();
        let field = plain.schema().field(0).clone();
        assert_eq!(field.name(), "controller");
        assert_eq!(field.data_type(), &DataType::Utf8);
        assert!(!field.is_nullable());
        assert_eq!(field.metadata().len(), 1);
        let names = plain
            .column(0)
            .as_any()
            .downcast_ref::<StringArray>()
            .unwrap();
        assert_eq!(names.value(1), "mrac");
    }
}

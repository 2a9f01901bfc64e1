//! A metric declared once reaches everything that lists metrics: the runs table of a real run,
//! the summary, gates, `adaptmc columns`, and the docs' table of the columns, which must be
//! what `adaptmc columns` prints (docs/adding-a-metric.md). `max_abs_e_window` is the example.

use arrow::array::{Array, Float64Array, StringArray};
use arrow::datatypes::DataType;

use crate::support::{SMOKE, adaptmc, column, read, read_runs, run_campaign};

/// The metric added as docs/adding-a-metric.md shows.
const NEW: &str = "max_abs_e_window";

/// The lines around the columns table in the docs.
const BEGIN: &str = "<!-- adaptmc columns -->";
const END: &str = "<!-- end adaptmc columns -->";

fn columns_output() -> String {
    let out = adaptmc(&["columns"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

#[test]
fn a_run_stores_the_window_peak_of_e_in_bounds() {
    let dir = tempfile::tempdir().unwrap();
    let run = run_campaign(SMOKE, &dir.path().join("run"), &["--samples", "2"]);
    let runs = read_runs(&run);
    let schema = runs.schema();
    let field = schema.field_with_name(NEW).expect("the new column");
    assert_eq!(field.data_type(), &DataType::Float64);
    assert!(field.is_nullable());
    assert_eq!(
        field.metadata().get("unit"),
        schema
            .field_with_name("max_abs_e")
            .unwrap()
            .metadata()
            .get("unit")
    );
    let window = column::<Float64Array>(&runs, NEW);
    let whole = column::<Float64Array>(&runs, "max_abs_e");
    let outcome = column::<StringArray>(&runs, "outcome");
    let mut completed = 0;
    for i in 0..runs.num_rows() {
        let stopped = ["diverged", "non_finite", "integrator_limit"].contains(&outcome.value(i));
        // Null exactly where the run stopped before its end, as the verdict's window metrics.
        assert_eq!(window.is_null(i), stopped, "row {i} ({})", outcome.value(i));
        if stopped {
            continue;
        }
        completed += 1;
        let (w, e) = (window.value(i), whole.value(i));
        assert!(w.is_finite() && w >= 0.0 && w <= e, "row {i}: {w} over {e}");
    }
    assert!(completed > 0, "no run of smoke completed");

    // The summary has its quantiles, and a gate can name it.
    let summary = read(&run.join("summary.parquet"));
    assert!(summary.column_by_name(&format!("{NEW}_p50")).is_some());
    let rules = dir.path().join("rules.toml");
    std::fs::write(
        &rules,
        format!("[[gate]]\nmetric = \"{NEW}\"\nquantile = 0.5\nmax = 1e9\n"),
    )
    .unwrap();
    let run = run.to_str().unwrap();
    let o = adaptmc(&["gate", run, "--rules", rules.to_str().unwrap()]);
    assert!(
        o.status.success(),
        "adaptmc gate --rules naming {NEW}: {:?}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn adaptmc_columns_lists_the_new_metric() {
    let out = columns_output();
    let row = out
        .lines()
        .find(|l| l.starts_with(&format!("| `{NEW}` |")))
        .unwrap_or_else(|| panic!("no row for {NEW} in:\n{out}"));
    assert!(
        row.starts_with(&format!("| `{NEW}` | state units | ")),
        "{row}"
    );
}

/// docs/runs-table.md holds the columns table between its marker lines, exactly as
/// `adaptmc columns` prints it.
#[test]
fn the_docs_table_of_columns_is_what_adaptmc_columns_prints() {
    let path = "docs/runs-table.md";
    let docs = std::fs::read_to_string(path).unwrap();
    let marked = |marker: &str| {
        let found: Vec<usize> = docs
            .match_indices(&format!("{marker}\n"))
            .map(|(i, _)| i)
            .filter(|&i| i == 0 || docs.as_bytes()[i - 1] == b'\n')
            .collect();
        assert_eq!(
            found.len(),
            1,
            "{path}: the line {marker} {} times",
            found.len()
        );
        found[0]
    };
    let (begin, end) = (marked(BEGIN) + BEGIN.len() + 1, marked(END));
    assert!(begin <= end, "{path}: {END} before {BEGIN}");
    let out = columns_output();
    assert!(
        docs[begin..end] == out,
        "{path} differs from `adaptmc columns` between its markers; regenerate it \
         (docs/adding-a-metric.md):\n--- {path}\n{}\n--- adaptmc columns\n{out}",
        &docs[begin..end]
    );
}

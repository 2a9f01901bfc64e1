//! The paper's Table 1 as `adaptmc reproduce table1` computes it.

use arrow::array::{Array, Float64Array, StringArray};

use crate::support::{adaptmc_json, column, read};

#[test]
fn table1_matches_the_paper_where_it_should() {
    let out = adaptmc_json(&["reproduce", "table1", "--json"]);
    let rows = out["rows"].as_array().unwrap();
    let margin = |name: &str| {
        let row = rows.iter().find(|r| r["controller"] == name).unwrap();
        (
            row["margin_ms"].as_f64().unwrap(),
            row["paper_ms"].as_f64().unwrap(),
        )
    };
    for name in ["mrac", "ocm", "ocm-norm"] {
        let (ours, paper) = margin(name);
        assert!(
            (ours - paper).abs() <= 10.0,
            "{name}: {ours} vs paper {paper}"
        );
    }
    let (none, _) = margin("none");
    assert!((none - 550.0).abs() <= 20.0, "none: {none}");
    // The covariance rows are reported, whatever they are; they must at least be margins.
    for name in ["ocm-cov", "ocm-cov-beta0.5"] {
        let (ours, _) = margin(name);
        assert!(ours > 0.0 && ours < 700.0, "{name}: {ours}");
    }
    assert_eq!(rows.len(), 6);
    assert_eq!(out["settings"]["dt_s"], 0.001);
}

#[test]
fn a_campaign_fixed_at_the_paper_point_gives_the_table1_margins() {
    let dir = tempfile::tempdir().unwrap();
    let controllers: String = adaptmc::law::PRESETS
        .iter()
        .map(|(c, _)| format!("[[controller]]\npreset = \"{c}\"\n\n"))
        .collect();
    // The reproduction's settings: 0.1 rad step, 60 s at 1 ms, RK4, 10 ms grid to 700 ms,
    // 1 ms resolution; dispersions all fixed at the paper's point.
    let campaign = format!(
        "[campaign]\nname = \"paper-point\"\nsamples = 1\nseed = 1\n\n[sim]\nduration_s = 60.0\n\
         dt_s = 0.001\n\n{controllers}[dispersion]\ntheta_star_scale = 1.0\ndelay_ms = 0.0\n\
         step_rad = 0.1\n\n[metrics]\ndelay_margin = {{ max_ms = 700.0, grid_ms = 10.0, resolution_ms = 1.0 }}\n"
    );
    let path = dir.path().join("paper-point.toml");
    std::fs::write(&path, campaign).unwrap();
    let out = dir.path().join("run");
    let o = crate::support::adaptmc(&[
        "run",
        path.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table = adaptmc_json(&["reproduce", "table1", "--json"]);
    let batch = read(&out.join("runs/part-00000.parquet"));
    let names = column::<StringArray>(&batch, "controller");
    let margins = column::<Float64Array>(&batch, "delay_margin_ms");
    assert_eq!(batch.num_rows(), 6);
    for row in table["rows"].as_array().unwrap() {
        let name = row["controller"].as_str().unwrap();
        let i = (0..6).find(|&i| names.value(i) == name).unwrap();
        assert!(margins.is_valid(i));
        assert_eq!(
            margins.value(i),
            row["margin_ms"].as_f64().unwrap(),
            "{name}"
        );
    }
}

//! The paper's Table 1 as `adaptmc reproduce table1` computes it.

use arrow::array::{Array, Float64Array, StringArray};

use crate::support::{adaptmc_json, column, read_runs, run_campaign};

#[test]
fn table1_pins_what_is_known() {
    let out = adaptmc_json(&["reproduce", "table1", "--json"]);
    let rows = out["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 6);
    assert_eq!(out["settings"]["dt_s"], 0.001);
    let row = |name: &str| rows.iter().find(|r| r["controller"] == name).unwrap();
    let ms = |name: &str, key: &str| row(name)[key].as_f64().unwrap();

    // The analytic margins of the reference (gtm-example.md): the non-adaptive loop on the
    // uncertain plant, 563.8 ms, and OCM's Γ → ∞ limit at ν = 0.2, 81.1 ms.
    let analytic = row("none")["analytic"]["delay_ms"].as_f64().unwrap();
    assert!((analytic - 563.8).abs() <= 0.5, "{analytic}");
    let limit = row("ocm")["ocm_limit"]["delay_ms"].as_f64().unwrap();
    assert!((limit - 81.1).abs() <= 0.5, "{limit}");
    // The simulation search finds the analytic margin of the linear loop to its resolution
    // plus the verdict's growth tolerance (0.001 /s, about 0.5 ms here).
    let searched = ms("none", "margin_ms");
    assert!(
        (searched - analytic).abs() <= 2.0,
        "{searched} vs {analytic}"
    );

    // The 10 ms scan's last stable delay equals the paper's value for MRAC, OCM and
    // normalization, as the README says.
    for name in ["mrac", "ocm", "ocm-norm"] {
        assert_eq!(ms(name, "grid_margin_ms"), ms(name, "paper_ms"), "{name}");
    }
    // Covariance with beta = 0 where independent checks found it (160 to 170 ms).
    let cov = ms("ocm-cov", "margin_ms");
    assert!((160.0..=170.0).contains(&cov), "{cov}");

    // And every row as the README states it.
    let readme =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md")).unwrap();
    let table = readme
        .split("$ adaptmc reproduce table1")
        .nth(1)
        .expect("the README shows reproduce table1");
    for r in rows {
        let name = r["controller"].as_str().unwrap();
        let line = table
            .lines()
            .find(|l| l.split_whitespace().next() == Some(name))
            .unwrap_or_else(|| panic!("README has no Table 1 row {name}"));
        // Columns are two or more spaces apart: controller, label, paper, adaptmc, grid, ...
        let fields: Vec<&str> = line
            .split("  ")
            .map(str::trim)
            .filter(|f| !f.is_empty())
            .collect();
        let stated: f64 = fields[3].trim_start_matches(">=").parse().unwrap();
        let margin = r["margin_ms"].as_f64().unwrap();
        assert!(
            (stated - margin).abs() < 0.051,
            "README says {stated} ms for {name}, reproduce gives {margin:.2}"
        );
    }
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
    let out = run_campaign(path.to_str().unwrap(), &dir.path().join("run"), &[]);
    let table = adaptmc_json(&["reproduce", "table1", "--json"]);
    let batch = read_runs(&out);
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

//! The paper's Table 1 as `adaptmc reproduce table1` computes it.

use crate::support::adaptmc_json;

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

//! Pictures as users meet them: `figures`, `simulate --plot`, `replay --plot`, `report`, and
//! the report nightly writes beside each night.

use std::path::Path;

use crate::support::{SMOKE, SMOKE_CONTROLLERS, adaptmc, run_campaign};

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

/// Width and height from a PNG's IHDR chunk.
fn png_size(path: &Path) -> (u32, u32) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(
        &bytes[..8],
        b"\x89PNG\r\n\x1a\n",
        "{} is a PNG",
        path.display()
    );
    let be = |i: usize| u32::from_be_bytes(bytes[i..i + 4].try_into().unwrap());
    (be(16), be(20))
}

#[test]
fn figures_writes_the_nine_figures_as_png_and_svg() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("figs");
    let o = adaptmc(&["figures", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let stdout = text(&o.stdout);
    assert_eq!(
        stdout.lines().filter(|l| l.contains("Fig. ")).count(),
        9,
        "{stdout}"
    );
    let mut names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names.len(), 18, "{names:?}");
    for n in 1..=9 {
        let stem = names
            .iter()
            .find(|f| f.starts_with(&format!("fig{n}-")))
            .map(|f| {
                f.trim_end_matches(".png")
                    .trim_end_matches(".svg")
                    .to_string()
            })
            .unwrap();
        assert_eq!(png_size(&out.join(format!("{stem}.png"))), (1000, 520));
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg"))).unwrap();
        assert!(svg.contains(&format!("<title>Fig. {n} - ")), "{stem}");
        assert!(svg.contains("<desc>") && svg.contains("t (s)"), "{stem}");
    }
    assert!(names.contains(&"fig2-pitch-rate-mrac.png".to_string()));
    assert!(names.contains(&"fig8-gain-ocm-cov-beta0.5.svg".to_string()));
}

#[test]
fn simulate_plots_the_run_with_its_events() {
    let dir = tempfile::tempdir().unwrap();
    let svg = dir.path().join("run.svg");
    let png = dir.path().join("run.png");
    let args = |plot: &Path| {
        vec![
            "simulate".to_string(),
            "--controller".into(),
            "ocm-cov".into(),
            "--reset-threshold".into(),
            "0.005".into(),
            "--delay-ms".into(),
            "50".into(),
            "--duration-s".into(),
            "10".into(),
            "--plot".into(),
            plot.display().to_string(),
        ]
    };
    for path in [&svg, &png] {
        let a = args(path);
        let o = adaptmc(&a.iter().map(String::as_str).collect::<Vec<_>>());
        assert!(o.status.success(), "{}", text(&o.stderr));
    }
    let text_svg = std::fs::read_to_string(&svg).unwrap();
    for word in [
        "q (rad/s)",
        "θ (rad)",
        "θm (reference)",
        "u at the plant",
        "Γ11",
        "gain reset",
        "verdict window",
    ] {
        assert!(text_svg.contains(word), "{word} in the plot");
    }
    assert!(
        text_svg.contains("<title>ocm-cov"),
        "titled by the controller"
    );
    assert_eq!(png_size(&png), (900, 1000));

    // A plot file of another kind is refused before anything flies or is written.
    let bad = dir.path().join("run.jpg");
    let o = adaptmc(&args(&bad).iter().map(String::as_str).collect::<Vec<_>>());
    assert_eq!(o.status.code(), Some(2));
    assert!(
        text(&o.stderr).contains("ending in .png or .svg"),
        "{}",
        text(&o.stderr)
    );
    assert!(!bad.exists());
}

/// A smoke run of 12 scenarios, gated, in a temporary directory.
fn gated_run() -> (tempfile::TempDir, std::path::PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let run = run_campaign(SMOKE, &dir.path().join("run"), &["--samples", "12"]);
    let o = adaptmc(&["gate", run.to_str().unwrap()]);
    assert!(o.status.code().unwrap() <= 1, "{}", text(&o.stderr));
    (dir, run)
}

#[test]
fn report_shows_the_run_in_one_self_contained_file() {
    let (dir, run) = gated_run();
    let o = adaptmc(&["report", run.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let html = std::fs::read_to_string(run.join("report.html")).unwrap();
    assert!(html.starts_with("<!DOCTYPE html>"));
    assert!(html.contains(r#"<meta name="viewport""#));
    // Nothing fetched: no script, style sheet, image or font from anywhere.
    for fetch in ["<script", "<link", "<img", "src=", "url(", "@import"] {
        assert!(!html.contains(fetch), "{fetch} in the report");
    }
    let without_svg_namespace = html.replace("xmlns=\"http://www.w3.org/2000/svg\"", "");
    assert!(
        !without_svg_namespace.contains("http"),
        "an address in the report"
    );
    // Every figure is an image with its own words.
    let figures = html.matches("<figure").count();
    let controllers = SMOKE_CONTROLLERS;
    // Failure rates, the tracking error's distribution (smoke searches no delay margins), a
    // map a controller, three worst scenarios.
    assert_eq!(figures, 1 + 1 + controllers.len() + 3, "figures");
    assert!(html.contains("No delay margins: this campaign does not search them"));
    assert_eq!(html.matches(r#"role="img""#).count(), figures);
    assert_eq!(html.matches("<figcaption>").count(), figures);
    for section in [
        "Failure rates",
        "Distribution of ise_theta",
        "Robustness maps",
        "Paired comparisons",
        "Worst scenarios by ise_theta",
        "Campaign and provenance",
        "Gate: ",
    ] {
        assert!(html.contains(section), "{section}");
    }
    for c in controllers {
        assert!(
            html.contains(&format!("{c}: outcome by delay_ms and theta_star_scale")),
            "{c}"
        );
    }
    // The campaign file, escaped, and the run's SHA-256.
    assert!(html.contains("[campaign]\nname = &quot;smoke&quot;"));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("manifest.json")).unwrap()).unwrap();
    assert!(html.contains(manifest["campaign_sha256"].as_str().unwrap()));

    // The replay command of the worst scenario works as written.
    let start = html.find("<code>adaptmc replay ").unwrap() + "<code>adaptmc ".len();
    let command = &html[start..start + html[start..].find("</code>").unwrap()];
    let args: Vec<&str> = command.split(' ').collect();
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_adaptmc"))
        .args(&args)
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(o.status.success(), "{command}: {}", text(&o.stderr));
    let plot = args[args.len() - 1];
    assert!(dir.path().join(plot).is_file(), "{command} wrote {plot}");
}

#[test]
fn report_options_and_bad_input() {
    let (dir, run) = gated_run();
    let out = dir.path().join("r.html");
    let o = adaptmc(&[
        "report",
        run.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--map",
        "step_rad,delay_ms",
        "--worst",
        "1",
        "--worst-by",
        "max_abs_q",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let html = std::fs::read_to_string(&out).unwrap();
    assert!(html.contains("mrac: outcome by step_rad and delay_ms"));
    assert!(html.contains("Worst scenarios by max_abs_q"));
    assert_eq!(html.matches("<h3>Scenario ").count(), 1);
    assert!(!run.join("report.html").exists(), "--out is where it goes");

    for (args, says) in [
        (
            vec!["--map", "delay_ms,bogus"],
            "bogus is not a numeric scenario column",
        ),
        (
            vec!["--map", "delay_ms"],
            "give two scenario columns as X,Y",
        ),
        (
            vec!["--map", "delay_ms,ise_theta"],
            "ise_theta is not a numeric scenario column",
        ),
        (
            vec!["--worst-by", "bogus"],
            "--worst-by bogus: not a metric",
        ),
    ] {
        let mut all = vec!["report", run.to_str().unwrap()];
        all.extend(args);
        let o = adaptmc(&all);
        assert_eq!(o.status.code(), Some(2), "{all:?}");
        assert!(
            text(&o.stderr).contains(says),
            "{all:?}: {}",
            text(&o.stderr)
        );
        assert!(
            !run.join("report.html").exists(),
            "nothing written on bad input"
        );
    }
    let o = adaptmc(&["report", dir.path().join("nothing").to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn nightly_writes_a_report_that_links_the_previous_night() {
    let dir = tempfile::tempdir().unwrap();
    let results = dir.path().join("results");
    for date in ["2026-12-10", "2026-12-11"] {
        let o = adaptmc(&[
            "nightly",
            "--results",
            results.to_str().unwrap(),
            "--only",
            "smoke",
            "--samples",
            "6",
            "--date",
            date,
            "--quiet",
        ]);
        assert!(o.status.code().unwrap() <= 1, "{}", text(&o.stderr));
    }
    let first = std::fs::read_to_string(results.join("smoke/2026-12-10/report.html")).unwrap();
    let second = std::fs::read_to_string(results.join("smoke/2026-12-11/report.html")).unwrap();
    assert!(
        !first.contains("previous night"),
        "the first night has none to link"
    );
    assert!(second.contains(r#"<a href="../2026-12-10/report.html">"#));
    assert!(second.contains("Gate: "), "the night's verdicts");
}

#[test]
fn report_of_a_campaign_with_delay_margins_shows_their_distribution() {
    let dir = tempfile::tempdir().unwrap();
    let smoke = std::fs::read_to_string(SMOKE).unwrap();
    let short = smoke.replace("duration_s = 20.0", "duration_s = 8.0");
    assert_ne!(short, smoke);
    let file = dir.path().join("margins.toml");
    std::fs::write(
        &file,
        format!(
            "{short}\n[metrics]\ndelay_margin = {{ max_ms = 300.0, grid_ms = 50.0, resolution_ms = 25.0 }}\n"
        ),
    )
    .unwrap();
    let run = run_campaign(
        file.to_str().unwrap(),
        &dir.path().join("run"),
        &["--samples", "4"],
    );
    let o = adaptmc(&[
        "report",
        run.to_str().unwrap(),
        "--worst-by",
        "delay_margin_ms",
        "--worst",
        "2",
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let html = std::fs::read_to_string(run.join("report.html")).unwrap();
    assert!(html.contains("<title id=\"fig3-title\">Distribution of delay_margin_ms</title>"));
    assert!(html.contains("Worst scenarios by delay_margin_ms"));
    assert!(!html.contains("No delay margins"));
    assert!(!html.contains("Gate: "), "not gated");
}

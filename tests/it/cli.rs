//! The command line as users call it: outputs, determinism, and errors for bad flags.

use crate::support::{SMOKE, adaptmc, adaptmc_json, run_campaign};

#[test]
fn simulate_json_has_the_documented_fields_and_is_stable() {
    let args = [
        "simulate",
        "--controller",
        "ocm-cov",
        "--delay-ms",
        "50",
        "--step-rad",
        "0.1",
        "--json",
    ];
    let a = adaptmc_json(&args);
    for key in [
        "ise_theta",
        "l2_e",
        "max_abs_q",
        "theta_final",
        "gamma_final",
        "outcome",
        "t_end_s",
    ] {
        assert!(a.get(key).is_some(), "missing {key} in {a}");
    }
    assert_eq!(a["outcome"], "bounded");
    assert_eq!(a["t_end_s"], 40.0);
    assert_eq!(a["theta_final"].as_array().unwrap().len(), 3);
    assert_eq!(a["gamma_final"].as_array().unwrap().len(), 3);
    let b = adaptmc_json(&args);
    for key in ["ise_theta", "l2_e", "max_abs_q", "gamma_norm_final"] {
        let (x, y) = (a[key].as_f64().unwrap(), b[key].as_f64().unwrap());
        assert!(
            (x - y).abs() <= 1e-12 * x.abs().max(1e-300),
            "{key}: {x} vs {y}"
        );
    }
    assert_eq!(a, b);
}

#[test]
fn simulate_reports_divergence_as_an_outcome() {
    let out = adaptmc_json(&[
        "simulate",
        "--controller",
        "mrac",
        "--delay-ms",
        "80",
        "--json",
    ]);
    assert_eq!(out["outcome"], "diverged");
    assert!(out["t_end_s"].as_f64().unwrap() < 40.0);
}

#[test]
fn simulate_writes_csv_and_parquet_traces() {
    let dir = tempfile::tempdir().unwrap();
    for ext in ["csv", "parquet"] {
        let path = dir.path().join(format!("trace.{ext}"));
        let out = adaptmc(&[
            "simulate",
            "--controller",
            "ocm",
            "--duration-s",
            "2",
            "--extend-until-decided-s",
            "2",
            "--trace",
            path.to_str().unwrap(),
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(std::fs::metadata(&path).unwrap().len() > 100);
    }
    let csv = std::fs::read_to_string(dir.path().join("trace.csv")).unwrap();
    assert_eq!(csv.lines().count(), 2002);
    // By default a run too short to decide (a 1.5 s window) flies on, and the trace is of
    // the flight that decided it.
    let path = dir.path().join("longer.csv");
    let out = adaptmc_json(&[
        "simulate",
        "--controller",
        "ocm",
        "--duration-s",
        "2",
        "--trace",
        path.to_str().unwrap(),
        "--json",
    ]);
    assert_eq!(out["extended_because"], "short_window");
    let flown = out["t_end_s"].as_f64().unwrap();
    assert!(flown > 2.0, "{out}");
    let csv = std::fs::read_to_string(&path).unwrap();
    assert_eq!(csv.lines().count(), (flown * 1e3).round() as usize + 2);
}

#[test]
fn margin_of_the_nominal_loop_is_the_analytic_value() {
    let out = adaptmc_json(&["margin", "--controller", "none", "--no-search", "--json"]);
    let td = out["analytic"]["delay_ms"].as_f64().unwrap();
    assert!((td - 563.8).abs() <= 0.5, "{td}");
    let wc = out["analytic"]["crossover_rad_s"].as_f64().unwrap();
    assert!((wc - 2.90).abs() < 0.01, "{wc}");
}

#[test]
fn margin_of_the_ocm_limit_at_nu_0_2() {
    let out = adaptmc_json(&["margin", "--controller", "ocm", "--no-search", "--json"]);
    let td = out["ocm_limit"]["delay_ms"].as_f64().unwrap();
    assert!((td - 81.1).abs() <= 0.5, "{td}");
    // The limit moves with ν as the reference values say: 113 ms at 0.3, 247 ms at 1.0.
    for (nu, expected) in [("0.3", 113.0), ("1.0", 247.0)] {
        let out = adaptmc_json(&[
            "margin",
            "--controller",
            "ocm",
            "--nu",
            nu,
            "--no-search",
            "--json",
        ]);
        let td = out["ocm_limit"]["delay_ms"].as_f64().unwrap();
        assert!((td - expected).abs() < 1.0, "nu {nu}: {td}");
    }
}

#[test]
fn margin_search_of_the_nominal_loop_agrees_with_the_analytic_margin() {
    let out = adaptmc_json(&["margin", "--controller", "none", "--json"]);
    let analytic = out["analytic"]["delay_ms"].as_f64().unwrap();
    let found = out["search"]["margin_ms"].as_f64().unwrap();
    let resolution = out["search"]["resolution_ms"].as_f64().unwrap();
    assert!(
        (found - analytic).abs() <= resolution + 0.5,
        "{found} vs {analytic}"
    );
}

/// Runs adaptmc with bad arguments: exit code 2, one message on stderr naming the problem.
fn rejects(args: &[&str], expected: &str) {
    let out = adaptmc(args);
    assert_eq!(out.status.code(), Some(2), "{args:?}");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(expected), "{args:?}: {stderr}");
    assert!(out.stdout.is_empty(), "{args:?} printed to stdout");
}

#[test]
fn bad_flags_exit_with_2_and_say_why() {
    let sim = ["simulate", "--controller", "ocm"];
    let with = |extra: &[&'static str]| [&sim[..], extra].concat();
    rejects(&with(&["--delay-ms", "-5"]), "negative");
    rejects(&with(&["--dt-s", "0"]), "--dt-s");
    rejects(&with(&["--dt-s", "-0.001"]), "--dt-s");
    rejects(
        &with(&["--dt-s", "2", "--duration-s", "1"]),
        "--dt-s = 2 s is longer than the run (1 s)",
    );
    rejects(&with(&["--step-rad", "NaN"]), "not finite");
    rejects(&with(&["--gamma", "inf"]), "not finite");
    rejects(&with(&["--delay-ms", "abc"]), "not a number");
    rejects(
        &with(&["--gamma", "-3"]),
        "--gamma must be a finite number > 0",
    );
    rejects(
        &with(&["--eta", "0.3"]),
        "eta applies to the covariance gain",
    );
    rejects(&with(&["--law", "sigma-mod"]), "needs a value for sigma");
    rejects(&["simulate", "--controller", "ocm-fast"], "ocm-fast");
    rejects(
        &["margin", "--controller", "ocm", "--grid-ms", "0"],
        "not positive",
    );
}

#[test]
fn a_broken_theorem_condition_is_warned_about() {
    let out = adaptmc(&[
        "simulate",
        "--controller",
        "ocm-cov",
        "--nu",
        "0.1",
        "--duration-s",
        "1",
    ]);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("warning") && stderr.contains("Theorem 1"),
        "{stderr}"
    );
}

#[test]
fn outcomes_tell_bounded_growing_and_diverged_apart() {
    // The nominal loop's margin is 563.8 ms: just past it the oscillation grows slowly.
    let outcome = |controller: &str, delay: &str| {
        let out = adaptmc_json(&[
            "simulate",
            "--controller",
            controller,
            "--delay-ms",
            delay,
            "--duration-s",
            "60",
            "--json",
        ]);
        out["outcome"].as_str().unwrap().to_string()
    };
    assert_eq!(outcome("none", "540"), "bounded");
    assert_eq!(outcome("none", "580"), "growing_oscillation");
    assert_eq!(outcome("mrac", "80"), "diverged");
}

#[test]
fn theorem_bound_is_reported_only_where_the_theorem_applies() {
    let run = |controller: &str, extra: &[&str]| {
        let mut args = vec!["simulate", "--controller", controller, "--json"];
        args.extend_from_slice(extra);
        adaptmc_json(&args)
    };
    // Theorem 1's case: OCM, covariance gain with beta = 0, no delay.
    let cov = run("ocm-cov", &[]);
    let rho = cov["rho_bound"].as_f64().unwrap();
    let observed = cov["ultimate_bound_e"].as_f64().unwrap();
    assert!(
        rho.is_finite() && observed < rho,
        "observed {observed}, rho {rho}"
    );
    assert!(cov["rho_bound_note"].is_null());
    // Everywhere else no bound, and the reason.
    for (controller, extra, why) in [
        ("ocm-cov", &["--delay-ms", "20"][..], "input delay"),
        ("ocm-cov-beta0.5", &[][..], "beta > 0"),
        ("ocm-cov", &["--eta", "0.6"][..], "eta >= nu lambda_min"),
        ("ocm-cov", &["--reset-threshold", "0.01"][..], "gain reset"),
        ("ocm", &[][..], "not a covariance gain"),
        ("mrac", &[][..], "not the ocm law"),
    ] {
        let out = run(controller, extra);
        assert!(out["rho_bound"].is_null(), "{controller} {extra:?}");
        assert_eq!(out["rho_bound_note"], why, "{controller} {extra:?}");
    }
}

#[test]
fn a_gain_outside_the_projection_bound_is_refused() {
    // Γ(0) = 3000 I has Frobenius norm 3000 √3 = 5196.15 on the aircraft's three states.
    let out = adaptmc(&[
        "simulate",
        "--controller",
        "ocm-cov",
        "--projection-r0",
        "5000",
    ]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--projection-r0")
            && stderr.contains("Frobenius")
            && stderr.contains("5196.15"),
        "{stderr}"
    );
    assert!(out.stdout.is_empty());
    // The reset's Γc too.
    let out = adaptmc(&[
        "simulate",
        "--controller",
        "ocm-cov",
        "--projection-r0",
        "6000",
        "--reset-threshold",
        "0.005",
        "--gamma-c",
        "4000",
    ]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("6928.2"));
}

#[test]
fn bench_reports_run_steps_per_second_and_the_kernels_agreement() {
    let b = adaptmc_json(&["bench", "--runs", "8", "--repeat", "1", "--json"]);
    for key in [
        "run_steps_per_s",
        "run_steps_per_s_one_thread",
        "run_steps_per_s_scalar",
        "runs_per_s",
    ] {
        let v = b[key]
            .as_f64()
            .unwrap_or_else(|| panic!("missing {key} in {b}"));
        assert!(v > 0.0 && v.is_finite(), "{key} = {v}");
    }
    assert!(
        ["avx512", "avx2", "portable"].contains(&b["isa"].as_str().unwrap()),
        "{b}"
    );
    assert_eq!(b["controller"], "ocm-cov");
    assert_eq!(b["steps_per_run"], 40_000.0);
    // The kernel and blocks of one lane fly the same runs, bit for bit.
    let agreement = b["largest_relative_difference_kernel_scalar"]
        .as_f64()
        .unwrap();
    assert_eq!(agreement, 0.0, "{b}");
    let bad = adaptmc(&["bench", "--isa", "sse9"]);
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("--isa") && err.contains("avx2"), "{err}");
}

/// Runs adaptmc with its standard output into a pipe whose reader takes `lines` lines, as
/// `adaptmc ... | head -n LINES` does, then closes it; returns how it exited and its stderr.
fn into_closed_pipe(args: &[&str], lines: usize) -> (std::process::ExitStatus, String) {
    use std::io::BufRead;
    use std::process::{Command, Stdio};
    let mut child = Command::new(env!("CARGO_BIN_EXE_adaptmc"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut reader = std::io::BufReader::new(child.stdout.take().unwrap());
    for _ in 0..lines {
        reader.read_line(&mut String::new()).unwrap();
    }
    drop(reader);
    let out = child.wait_with_output().unwrap();
    (
        out.status,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Regression: output into a pipe closed early (`adaptmc gate DIR --json | head -1`) panicked
/// with "failed printing to stdout: Broken pipe". It ends the process as SIGPIPE ends other
/// tools, quietly; and when the reader had all it asked for first, with the usual exit code.
#[test]
fn output_into_a_closed_pipe_ends_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let dir = tempfile::tempdir().unwrap();
    let run = run_campaign(SMOKE, &dir.path().join("run"), &["--samples", "2"]);
    let run = run.to_str().unwrap();
    let simulate = ["simulate", "--controller", "ocm-cov", "--duration-s", "2"];
    let commands: [&[&str]; 5] = [
        &["gate", run, "--baseline", run, "--json"],
        &["gate", run, "--baseline", run],
        &simulate,
        &["columns"],
        &["replay", run, "--scenario", "1", "--controller", "mrac"],
    ];
    for args in commands {
        // Its exit code when nothing closes its output (gate's 1: two scenarios decide little).
        let code = adaptmc(args).status.code();
        // Closed before the first line, and after one (`| head -1`).
        for lines in [0, 1] {
            let (status, stderr) = into_closed_pipe(args, lines);
            assert!(!stderr.contains("panicked"), "{args:?}: {stderr}");
            assert!(stderr.is_empty(), "{args:?} | head -{lines}: {stderr}");
            assert!(
                status.code() == code || status.signal() == Some(libc::SIGPIPE),
                "{args:?} | head -{lines}: {status:?}"
            );
        }
    }
}

/// Code compiled for an instruction set runs only where detection found it: asking for one
/// the machine lacks, by `bench --isa` or by ADAPTMC_ISA for any command, is an error with exit
/// 2. ADAPTMC_ISA=portable makes the machine lack AVX2 and AVX-512 for the process, so that
/// the refusal is checked on any machine; the machine's own missing sets are checked too.
#[test]
fn an_instruction_set_the_machine_lacks_is_an_error_at_every_entry_point() {
    use adaptmc::sim::kernel::Isa;
    let run = |isa: &str, args: &[&str]| {
        std::process::Command::new(env!("CARGO_BIN_EXE_adaptmc"))
            .env("ADAPTMC_ISA", isa)
            .args(args)
            .output()
            .expect("the adaptmc binary runs")
    };
    let bench = |asked: &'static str| vec!["bench", "--isa", asked, "--runs", "8", "--repeat", "1"];
    for asked in ["avx2", "avx512"] {
        let o = run("portable", &bench(asked));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{asked}: {err}");
        assert!(
            err.contains(&format!("this machine has no {asked}")),
            "{err}"
        );
    }
    let o = run("portable", &bench("portable"));
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let missing = ["avx512", "avx2"]
        .into_iter()
        .filter(|name| Isa::all().iter().all(|i| i.name() != *name));
    let out = tempfile::tempdir().unwrap();
    let dir = out.path().join("run");
    let commands: [&[&str]; 4] = [
        &["validate", SMOKE],
        &["run", SMOKE, "--out", dir.to_str().unwrap(), "--quiet"],
        &["simulate", "--controller", "mrac", "--duration-s", "1"],
        &["bench", "--runs", "8", "--repeat", "1"],
    ];
    for value in missing.chain(["neon"]) {
        for args in commands {
            let o = run(value, args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(
                o.status.code(),
                Some(2),
                "ADAPTMC_ISA={value} {args:?}: {err}"
            );
            assert!(err.contains("ADAPTMC_ISA"), "{err}");
            assert!(!dir.exists(), "a refused run wrote {}", dir.display());
        }
    }
}

//! `adaptmc simulate`: fly one closed loop, print its metrics, optionally write its trace.

use anyhow::{Context, Result};
use serde_json::json;

use super::{Exit, flight, metrics_json};
use crate::cli::SimulateArgs;
use adaptmc::metrics::{RunMetrics, measure};
use adaptmc::plot::trace::{Events, figure};
use adaptmc::table::Trace;

/// Default run length (s).
const DURATION_S: f64 = 40.0;

pub fn run(args: &SimulateArgs) -> Result<Exit> {
    let config = args.sim.config(DURATION_S)?;
    let (flight, controller) = flight(&args.controller, &args.plant, args.delay_ms)?;
    let plant = &flight.model.plant;
    let mut trace = (args.files.trace.is_some() || args.files.plot.is_some())
        .then(|| Trace::new(&plant.state_names, plant.p(), plant.m()));
    let metrics = measure(&flight, &config, &mut trace);
    if let Some(trace) = &trace {
        let title = format!(
            "{} ({controller}), delay {} ms: {}",
            args.controller.controller,
            args.delay_ms,
            metrics.outcome.as_str()
        );
        write_trace(
            trace,
            args.files.trace.as_deref(),
            args.files.plot.as_deref(),
            &title,
            &Events::of(&flight, &metrics),
        )?;
    }
    if args.json {
        let mut out = serde_json::Map::new();
        for (key, value) in [
            ("controller", json!(args.controller.controller)),
            ("law", json!(controller.to_string())),
            ("delay_ms", json!(args.delay_ms)),
            ("step_rad", json!(args.plant.step_rad)),
            ("theta_star_scale", json!(args.plant.theta_star_scale)),
            ("noise_std", json!(args.plant.noise_std)),
            ("duration_s", json!(config.duration_s)),
            ("dt_s", json!(config.dt_s)),
            ("integrator", json!(config.integrator.to_string())),
        ] {
            out.insert(key.into(), value);
        }
        out.extend(metrics_json(&metrics));
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_table(args, &controller.to_string(), &config, &metrics);
    }
    Ok(Exit::Ok)
}

fn print_table(
    args: &SimulateArgs,
    controller: &str,
    config: &adaptmc::sim::SimConfig,
    m: &RunMetrics,
) {
    println!(
        "{} = {controller}\ngtm-pitch, theta* x {}, step {} rad, delay {} ms{}, {} s at dt {} s ({})\n",
        args.controller.controller,
        args.plant.theta_star_scale,
        args.plant.step_rad,
        args.delay_ms,
        args.plant.noise_text(),
        config.duration_s,
        config.dt_s,
        config.integrator
    );
    let vector = |v: &[f64]| {
        let parts: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
        format!("[{}]", parts.join(", "))
    };
    let rows = [
        ("outcome", m.outcome.as_str().to_string(), ""),
        ("t_end_s", format!("{:.3}", m.t_end_s), "s"),
        ("ise_theta", format!("{:.6e}", m.ise_theta), "rad^2 s"),
        ("l2_e", format!("{:.6e}", m.l2_e), "sqrt(int e'e dt)"),
        ("max_abs_e", format!("{:.6e}", m.max_abs_e), ""),
        (
            "max_abs_theta_error_rad",
            format!("{:.6e}", m.max_abs_theta_error_rad),
            "rad",
        ),
        ("max_abs_q", format!("{:.6e}", m.max_abs_q), "rad/s"),
        ("max_abs_u", format!("{:.6e}", m.max_abs_u), "rad"),
        ("theta_final", vector(&m.theta_final), ""),
        (
            "gamma_norm_final",
            format!("{:.6e}", m.gamma_norm_final),
            "Frobenius",
        ),
        (
            "growth_rate_per_s",
            format!(
                "{:+.5} (standard error {:.5})",
                m.growth_rate_per_s, m.growth_rate_se_per_s
            ),
            "1/s, of a small perturbation",
        ),
        (
            "verdict_window_s",
            format!("{:.3}", m.verdict_window_s),
            "s",
        ),
        (
            "undecided_reason",
            m.undecided_reason.unwrap_or("-").to_string(),
            "",
        ),
        (
            "extended_because",
            m.extended_because.unwrap_or("-").to_string(),
            "why it flew past --duration-s",
        ),
        (
            "gamma_growth_per_s",
            format!("{:+.5}", m.gamma_growth_per_s),
            "1/s, of |Gamma| over the window",
        ),
        (
            "theta_growth_per_s",
            format!("{:+.5}", m.theta_growth_per_s),
            "1/s, of |Theta| over the window",
        ),
        (
            "saturated_share",
            format!("{:.4}", m.saturated_share),
            "of the window at an actuator limit",
        ),
        (
            "limit_cycle",
            if m.limit_cycle_amplitude_rad.is_nan() {
                "-".to_string()
            } else {
                format!(
                    "{:.6e} rad at {:.3} Hz",
                    m.limit_cycle_amplitude_rad, m.limit_cycle_frequency_hz
                )
            },
            "",
        ),
        (
            "oscillation_growth",
            format!("{:.4}", m.oscillation_growth),
            "last fifth / fifth before",
        ),
        ("resets", m.resets.to_string(), ""),
        (
            "stiffness_max_per_s",
            format!("{:.1}", m.stiffness_max_per_s),
            "1/s",
        ),
        ("substeps_max", m.substeps_max.to_string(), ""),
    ];
    for (name, value, unit) in rows {
        println!("  {name:<24} {value:<40} {unit}");
    }
    if !m.dt_needed_s.is_nan() {
        println!(
            "  {:<24} {:<40} s",
            "dt_needed_s",
            format!("{:.3e}", m.dt_needed_s)
        );
    }
    match m.rho_bound_note {
        Some(why) => println!("  {:<24} {:<40} ({why})", "rho_bound", "-"),
        None => println!(
            "  {:<24} {:<40} eq. 13",
            "rho_bound",
            format!("{:.6e}", m.rho_bound)
        ),
    }
}

/// Writes a run's time history (`--trace`, CSV or Parquet) and its plot (`--plot`, PNG or SVG).
pub(super) fn write_trace(
    trace: &Trace,
    table: Option<&std::path::Path>,
    plot: Option<&std::path::Path>,
    title: &str,
    events: &Events,
) -> Result<()> {
    if let Some(path) = table {
        trace
            .write(path)
            .with_context(|| format!("writing the trace to {}", path.display()))?;
    }
    if let Some(path) = plot {
        figure(trace, title, events)
            .write(path)
            .with_context(|| format!("writing the plot to {}", path.display()))?;
    }
    Ok(())
}

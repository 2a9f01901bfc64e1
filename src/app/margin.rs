//! `adaptmc margin`: every time-delay margin that applies to one controller.

use anyhow::Result;
use serde_json::{Value, json};

use super::{Exit, flight, json_number};
use crate::cli::MarginArgs;
use adaptmc::margin::{self, LinearMargin, Search, SearchResult};

/// Default run length of the search (s): the Table 1 settings.
const DURATION_S: f64 = 60.0;

pub fn run(args: &MarginArgs) -> Result<Exit> {
    let config = args.sim.config(DURATION_S)?;
    let search = Search {
        max_s: args.search.max_ms / 1e3,
        grid_s: args.search.grid_ms / 1e3,
        resolution_s: args.search.resolution_ms / 1e3,
    };
    search.validate()?;
    let (flight, controller) = flight(&args.controller, &args.plant, 0.0)?;
    let model = &flight.model;
    let analytic = match controller.law.adapts() {
        false => Some(margin::nominal_margin(model)?),
        true => None,
    };
    let limit = match controller.law.ocm_nu() {
        Some(nu) if nu > 0.0 => Some(margin::ocm_limit_margin(model, controller.law)?),
        _ => None,
    };
    let found = (!args.no_search).then(|| margin::search(&flight, &config, &search));

    if args.json {
        let out = json!({
            "controller": args.controller.controller,
            "law": controller.to_string(),
            "theta_star_scale": args.plant.theta_star_scale,
            "step_rad": args.plant.step_rad,
            "analytic": analytic.as_ref().map(linear_json),
            "ocm_limit": limit.as_ref().map(linear_json),
            "search": found.as_ref().map(|s| search_json(s, &search, &config)),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(Exit::Ok);
    }
    println!(
        "Time-delay margins of {} = {controller}\non gtm-pitch, theta* x {}{}\n",
        args.controller.controller,
        args.plant.theta_star_scale,
        args.plant.noise_text()
    );
    if let Some(m) = &analytic {
        println!("  analytic (frequency response)  {}", linear_text(m));
    }
    if let Some(m) = &limit {
        println!(
            "  OCM gamma -> inf limit         {}  (the linear loop OCM tends to as gamma grows)",
            linear_text(m)
        );
    }
    if let Some(s) = &found {
        let verdict = if s.censored {
            format!(">= {:.1} ms (no instability found)", s.margin_s * 1e3)
        } else {
            format!(
                "{:.1} ms  (first unstable {:.1} ms)",
                s.margin_s * 1e3,
                s.first_unstable_s.unwrap_or(0.0) * 1e3
            )
        };
        println!("  simulation search              {verdict}");
        println!(
            "\n  search: step {} rad, {} s runs at dt {} s ({}), bisection on a {} ms grid to {} \
             ms, then to {} ms; {}",
            args.plant.step_rad,
            config.duration_s,
            config.dt_s,
            config.integrator,
            args.search.grid_ms,
            args.search.max_ms,
            args.search.resolution_ms,
            adaptmc::text::count(s.trials.len(), "run")
        );
    }
    Ok(Exit::Ok)
}

fn linear_text(m: &LinearMargin) -> String {
    match (m.delay_s, m.crossover_rad_s) {
        (Some(td), Some(w)) => format!(
            "{:.1} ms  (crossover {w:.3} rad/s, phase margin {:.1} deg)",
            td * 1e3,
            m.phase_margin_deg.unwrap_or(f64::NAN)
        ),
        (Some(_), None) => "0 ms  (unstable without delay)".into(),
        _ => "infinite  (loop gain below 1 at every frequency)".into(),
    }
}

pub(super) fn linear_json(m: &LinearMargin) -> Value {
    json!({
        "delay_ms": m.delay_s.map(|v| json_number(v * 1e3)),
        "crossover_rad_s": m.crossover_rad_s.map(json_number),
        "phase_margin_deg": m.phase_margin_deg.map(json_number),
    })
}

pub(super) fn search_json(
    s: &SearchResult,
    search: &Search,
    config: &adaptmc::sim::SimConfig,
) -> Value {
    json!({
        "margin_ms": s.margin_s * 1e3,
        "grid_margin_ms": s.grid_margin_s * 1e3,
        "first_unstable_ms": s.first_unstable_s.map(|v| v * 1e3),
        "censored": s.censored,
        "runs": s.trials.len(),
        "max_ms": search.max_s * 1e3,
        "grid_ms": search.grid_s * 1e3,
        "resolution_ms": search.resolution_s * 1e3,
        "duration_s": config.duration_s,
        "dt_s": config.dt_s,
        "integrator": config.integrator.to_string(),
        "trials": s.trials.iter().map(|(d, m)| json!({
            "delay_ms": d * 1e3,
            "outcome": m.outcome.as_str(),
            "growth_rate_per_s": json_number(m.growth_rate_per_s),
        })).collect::<Vec<_>>(),
    })
}

//! `adaptmc reproduce table1`: the paper's Table 1 beside adaptmc's margins.

use anyhow::Result;
use serde_json::json;

use super::Exit;
use super::margin::{linear_json, search_json};
use crate::cli::{Reproduce, ReproduceArgs};
use adaptmc::reproduce::{Table1Settings, table1};

pub fn run(args: &ReproduceArgs) -> Result<Exit> {
    let Reproduce::Table1 { json } = args.what;
    let settings = Table1Settings::default();
    let started = std::time::Instant::now();
    let rows = table1(&settings);
    let (sim, search) = (&settings.sim, &settings.search);
    if json {
        let rows: Vec<_> = rows
            .iter()
            .map(|r| {
                json!({
                    "controller": r.controller,
                    "label": r.label,
                    "paper_ms": r.paper_ms,
                    "margin_ms": r.search.margin_s * 1e3,
                    "grid_margin_ms": r.search.grid_margin_s * 1e3,
                    "first_unstable_ms": r.search.first_unstable_s.map(|v| v * 1e3),
                    "censored": r.search.censored,
                    "difference_ms": r.search.margin_s * 1e3 - r.paper_ms,
                    "analytic": r.analytic.as_ref().map(linear_json),
                    "ocm_limit": r.ocm_limit.as_ref().map(linear_json),
                    "search": search_json(&r.search, search, sim),
                })
            })
            .collect();
        let out = json!({
            "settings": {
                "plant": "gtm-pitch",
                "theta_star_scale": 1.0,
                "command": format!("pitch-attitude step of {} rad at t = 0 from rest", settings.step_rad),
                "duration_s": sim.duration_s,
                "extend_until_decided_s": sim.extend_until_decided_s,
                "dt_s": sim.dt_s,
                "integrator": sim.integrator.to_string(),
                "grid_ms": search.grid_s * 1e3,
                "resolution_ms": search.resolution_s * 1e3,
                "max_ms": search.max_s * 1e3,
            },
            "rows": rows,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(Exit::Ok);
    }
    println!("Table 1 of the paper: time-delay margins (ms)\n");
    println!(
        "  {:<17} {:<35} {:>7} {:>9} {:>9} {:>8}  other",
        "controller", "paper's row", "paper", "adaptmc", "10ms grid", "diff"
    );
    for r in &rows {
        let mut other = String::new();
        if let Some(td) = r.analytic.and_then(|m| m.delay_s) {
            other = format!("analytic {:.1}", td * 1e3);
        }
        if let Some(td) = r.ocm_limit.and_then(|m| m.delay_s) {
            other = format!("gamma->inf limit {:.1}", td * 1e3);
        }
        let undecided = r.search.first_unstable_s.and_then(|at| {
            let (_, m) = r.search.trials.iter().find(|(d, _)| *d == at)?;
            Some(format!("{:.0} ms {}", at * 1e3, m.undecided_reason?))
        });
        if let Some(why) = undecided {
            other = format!("{other}; undecided at {why}");
        }
        let bound = if r.search.censored { ">=" } else { "" };
        println!(
            "  {:<17} {:<35} {:>7.0} {:>9} {:>9.0} {:>+8.1}  {other}",
            r.controller,
            r.label,
            r.paper_ms,
            format!("{bound}{:.1}", r.search.margin_s * 1e3),
            r.search.grid_margin_s * 1e3,
            r.search.margin_s * 1e3 - r.paper_ms,
        );
    }
    println!(
        "\nSettings: gtm-pitch with the paper's theta*, a {} rad pitch-attitude step at t = 0 from \
         rest,\n{} s runs at dt = {} s ({}; undecided runs flown on up to {} s), bisection on a {} \
         ms grid\nup to {} ms then to {} ms. A delay is stable when its run is bounded or holds a \
         limit cycle: it did\nnot diverge, a small perturbation of it did not grow and its \
         adaptive gain did not drift\n(docs/verdict.md). Computed \
         in {:.1} s.",
        settings.step_rad,
        sim.duration_s,
        sim.dt_s,
        sim.integrator,
        sim.extend_until_decided_s.unwrap_or(sim.duration_s),
        search.grid_s * 1e3,
        search.max_s * 1e3,
        search.resolution_s * 1e3,
        started.elapsed().as_secs_f64()
    );
    Ok(Exit::Ok)
}

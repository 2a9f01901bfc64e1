//! `adaptmc bench`: run-steps per second of the batched kernel (all threads, one thread) and
//! of the same loop on blocks of one lane, on the same flights, with every metric of the runs
//! table.
//!
//! A run-step is one step of dt that the simulator advances one closed loop by; each run also
//! flies its twin (the verdict's perturbed copy), whose steps count too. Sub-steps of a stiff
//! step are not counted.

use std::time::Instant;

use anyhow::{Context, Result};
use rayon::prelude::*;
use serde_json::json;

use super::Exit;
use crate::cli::BenchArgs;
use adaptmc::law::preset;
use adaptmc::metrics::{RunMetrics, measure_all_on, measure_scalar};
use adaptmc::model::Model;
use adaptmc::sim::kernel::Isa;
use adaptmc::sim::{Command, Flight, Integrator, SimConfig};
use adaptmc::text::count;

/// Copies of each loop the simulator steps: the loop and its twin.
const COPIES: f64 = 2.0;

/// One timing: the best wall time of several, and what was flown.
struct Timing {
    runs: usize,
    threads: usize,
    wall_s: f64,
    run_steps: f64,
}

impl Timing {
    fn run_steps_per_s(&self) -> f64 {
        self.run_steps / self.wall_s
    }
}

pub fn run(args: &BenchArgs) -> Result<Exit> {
    let config = SimConfig::new(40.0, 0.001, Integrator::Rk4)?;
    let controller = preset(&args.controller).expect("clap checked the preset name");
    let flight = Flight::new(
        Model::gtm_pitch(1.0),
        controller,
        args.delay_ms / 1e3,
        Command::step(0.1),
    );
    let runs = args.runs as usize;
    let flights = vec![flight; runs];
    let threads = args
        .threads
        .get()?
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let isa = match &args.isa {
        Some(name) => Isa::available(name).map_err(|e| anyhow::anyhow!("--isa: {e}"))?,
        None => Isa::preferred(),
    };
    let repeat = args.repeat as usize;
    let kernel = |flights: &[Flight]| {
        flights
            .par_chunks(isa.width())
            .flat_map_iter(|block| measure_all_on(isa, block, &config))
            .collect::<Vec<_>>()
    };
    let scalar = |flights: &[Flight]| {
        flights
            .par_iter()
            .map(|f| measure_scalar(f, &config, &mut ()))
            .collect::<Vec<_>>()
    };
    let (all, batched) = time(threads, repeat, &flights, &config, &kernel)?;
    let (one, _) = time(1, repeat, &flights, &config, &kernel)?;
    let few = (runs / 16).max(8).min(runs);
    let (reference, one_lane) = time(threads, 1, &flights[..few], &config, &scalar)?;
    let (difference, differing) = largest_difference(&batched[..few], &one_lane);
    let steps = (config.duration_s / config.dt_s).round();
    if args.json {
        let out = json!({
            "controller": args.controller,
            "delay_ms": args.delay_ms,
            "duration_s": config.duration_s,
            "dt_s": config.dt_s,
            "steps_per_run": steps,
            "copies_per_run": COPIES,
            "isa": isa.name(),
            "lanes": isa.width(),
            "threads": threads,
            "runs": all.runs,
            "wall_s": all.wall_s,
            "runs_per_s": all.runs as f64 / all.wall_s,
            "run_steps_per_s": all.run_steps_per_s(),
            "run_steps_per_s_one_thread": one.run_steps_per_s(),
            "runs_scalar": reference.runs,
            "run_steps_per_s_scalar": reference.run_steps_per_s(),
            "largest_relative_difference_kernel_scalar": difference,
            "largest_difference_in": differing,
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(Exit::Ok);
    }
    println!(
        "{} at {} ms delay, 0.1 rad step, {} s at dt {} s (RK4), every metric; a run-step is \
         one dt of one loop, its twin's counted\n",
        args.controller, args.delay_ms, config.duration_s, config.dt_s
    );
    println!(
        "{:<34} {:>6} {:>8} {:>9} {:>10} {:>14}",
        "", "runs", "threads", "wall s", "runs/s", "run-steps/s"
    );
    let lanes = format!("kernel ({}, {} lanes)", isa.name(), isa.width());
    for (name, t) in [
        (lanes.as_str(), &all),
        ("kernel, one thread", &one),
        ("blocks of one lane", &reference),
    ] {
        println!(
            "{:<34} {:>6} {:>8} {:>9.3} {:>10.0} {:>14.3e}",
            name,
            t.runs,
            t.threads,
            t.wall_s,
            t.runs as f64 / t.wall_s,
            t.run_steps_per_s()
        );
    }
    println!(
        "\nkernel {:.1}x blocks of one lane on {}; on the {} both flew they agree to {:.1e} \
         (largest relative difference of any metric, in {})",
        all.run_steps_per_s() / reference.run_steps_per_s(),
        count(threads, "thread"),
        count(reference.runs, "run"),
        difference,
        differing
    );
    Ok(Exit::Ok)
}

/// Flies `flights` with `fly` on `threads` threads, `repeat` times, and keeps the fastest.
fn time(
    threads: usize,
    repeat: usize,
    flights: &[Flight],
    config: &SimConfig,
    fly: &(dyn Fn(&[Flight]) -> Vec<RunMetrics> + Sync),
) -> Result<(Timing, Vec<RunMetrics>)> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .with_context(|| format!("cannot start {}", count(threads, "thread")))?;
    let mut best: Option<(Timing, Vec<RunMetrics>)> = None;
    for _ in 0..repeat {
        let started = Instant::now();
        let metrics = pool.install(|| fly(flights));
        let wall_s = started.elapsed().as_secs_f64();
        let run_steps: f64 = metrics
            .iter()
            .map(|m| (m.t_end_s / config.dt_s).round() * COPIES)
            .sum();
        if best.as_ref().is_none_or(|(b, _)| wall_s < b.wall_s) {
            let timing = Timing {
                runs: flights.len(),
                threads,
                wall_s,
                run_steps,
            };
            best = Some((timing, metrics));
        }
    }
    Ok(best.expect("at least one timing"))
}

/// The largest relative difference between two lists of runs' metrics over every scalar
/// metric (equal non-finite values agree), and the metric it is in.
fn largest_difference(a: &[RunMetrics], b: &[RunMetrics]) -> (f64, &'static str) {
    let mut largest = (0.0f64, "none");
    for (x, y) in a.iter().zip(b) {
        for name in RunMetrics::NAMES {
            let (u, v) = (x.get(name), y.get(name));
            let (Some(u), Some(v)) = (u, v) else { continue };
            if u == v || (u.is_nan() && v.is_nan()) {
                continue;
            }
            let scale = u.abs().max(v.abs());
            let d = if scale > 0.0 {
                (u - v).abs() / scale
            } else {
                f64::INFINITY
            };
            if d > largest.0 {
                largest = (d, name);
            }
        }
        if x.outcome != y.outcome {
            largest = (f64::INFINITY, "outcome");
        }
    }
    largest
}

//! The stability verdict against ground truth: the non-adaptive loop, whose delay margin is
//! known analytically (563.8 ms with the paper's Θ*, 4042 ms without), flown with every
//! command kind, with and without sensor noise, with the uncertainty appearing late; false
//! alarms counted over thousands of stable loops; and the outcomes the verdict names.

use adaptmc::law::{Controller, EMod, Gain, Law, preset};
use adaptmc::margin::{Search, nominal_margin, search};
use adaptmc::metrics::{Outcome, RunMetrics, measure};
use adaptmc::model::{Basis, Design, Model, Plant};
use adaptmc::sim::{Actuator, Command, Flight, Integrator, SensorNoise, SimConfig};
use nalgebra::DMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

/// The nightly campaign's sensor noise (rad, rad, rad/s).
const NOISE_STD: [f64; 3] = [0.0005, 0.0005, 0.001];

const KINDS: [&str; 6] = ["step", "doublet", "square", "sine", "chirp", "pilot"];

/// A command of `kind` with amplitude 0.1 rad over `duration_s`; pilot holds of 1 to 4 s
/// drawn from `seed`.
fn command(kind: &str, duration_s: f64, seed: u64) -> Command {
    let amplitude = 0.1;
    match kind {
        "step" => Command::step(amplitude),
        "doublet" => Command::Doublet {
            amplitude,
            start_s: 1.0,
            width_s: 1.0,
        },
        "square" => Command::Square {
            amplitude,
            start_s: 0.0,
            period_s: 4.0,
        },
        "sine" => Command::Sine {
            amplitude,
            start_s: 0.0,
            frequency_hz: 0.2,
        },
        "chirp" => Command::Chirp {
            amplitude,
            start_s: 0.0,
            f0_hz: 0.05,
            f1_hz: 1.0,
            sweep_s: duration_s,
        },
        "pilot" => {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut holds = Vec::new();
            let mut t = 0.0;
            while t < duration_s {
                holds.push((t, amplitude * (2.0 * rng.random::<f64>() - 1.0)));
                t += 1.0 + 3.0 * rng.random::<f64>();
            }
            Command::Holds(holds)
        }
        other => panic!("no command kind {other}"),
    }
}

/// A flight of `controller` on the paper's aircraft (Θ* times `scale`) at `delay_ms`.
fn flight(controller: Controller, scale: f64, delay_ms: f64, command: Command) -> Flight {
    Flight::new(Model::gtm_pitch(scale), controller, delay_ms / 1e3, command)
}

fn noisy(mut f: Flight, seed: u64) -> Flight {
    f.noise = Some(SensorNoise {
        std: NOISE_STD.to_vec(),
        seed,
    });
    f
}

fn fly(f: &Flight, seconds: f64) -> RunMetrics {
    measure(
        f,
        &SimConfig::new(seconds, 0.001, Integrator::Rk4).unwrap(),
        &mut (),
    )
}

/// [`fly`] as campaigns fly by default: an undecided run flies on, up to 4 times as long.
fn fly_extended(f: &Flight, seconds: f64) -> RunMetrics {
    let config = SimConfig::new(seconds, 0.001, Integrator::Rk4)
        .unwrap()
        .extended();
    measure(f, &config, &mut ())
}

fn unstable(o: Outcome) -> bool {
    matches!(o, Outcome::GrowingOscillation | Outcome::Diverged)
}

/// Flies every (description, flight, stable) of `runs` with `fly` and asserts that each stable
/// one is `bounded` and each other one unstable, listing those that are not.
fn assert_judged_right(
    runs: &[(String, Flight, bool)],
    fly: impl Fn(&Flight) -> RunMetrics + Sync,
) {
    let wrong: Vec<String> = runs
        .par_iter()
        .filter_map(|(what, f, stable)| {
            let m = fly(f);
            let right = if *stable {
                m.outcome == Outcome::Bounded
            } else {
                unstable(m.outcome)
            };
            (!right).then(|| {
                format!(
                    "{what}: {} {:?} (growth {:.4} ± {:.4} /s)",
                    m.outcome.as_str(),
                    m.undecided_reason,
                    m.growth_rate_per_s,
                    m.growth_rate_se_per_s
                )
            })
        })
        .collect();
    assert!(
        wrong.is_empty(),
        "{} of {} wrong:\n{}",
        wrong.len(),
        runs.len(),
        wrong.join("\n")
    );
}

#[test]
fn the_analytic_margins_are_the_known_ones() {
    let with = nominal_margin(&Model::gtm_pitch(1.0))
        .unwrap()
        .delay_s
        .unwrap();
    let without = nominal_margin(&Model::gtm_pitch(0.0))
        .unwrap()
        .delay_s
        .unwrap();
    assert!((with * 1e3 - 563.8).abs() < 0.05, "{with}");
    assert!((without * 1e3 - 4042.0).abs() < 0.5, "{without}");
}

#[test]
fn the_nominal_loop_is_judged_right_for_every_command_with_and_without_noise() {
    let none = preset("none").unwrap();
    // (Θ* scale, delays well inside the margin, delays past it).
    let cases = [
        (1.0, [0.0, 250.0, 500.0], [600.0, 700.0]),
        (0.0, [1000.0, 2500.0, 3500.0], [4500.0, 5000.0]),
    ];
    let mut runs = Vec::new();
    for (scale, inside, past) in cases {
        for kind in KINDS {
            for with_noise in [false, true] {
                for (delay, stable) in inside
                    .iter()
                    .map(|d| (*d, true))
                    .chain(past.map(|d| (d, false)))
                {
                    let mut f = flight(none, scale, delay, command(kind, 60.0, 7));
                    if with_noise {
                        f = noisy(f, 11);
                    }
                    runs.push((
                        format!("theta* x {scale}, {kind}, noise {with_noise}, {delay} ms"),
                        f,
                        stable,
                    ));
                }
            }
        }
    }
    assert_judged_right(&runs, |f| fly(f, 60.0));
}

#[test]
fn an_instability_that_appears_late_is_caught_with_nothing_to_excite_it() {
    // The step holds the loop at rest; Θ* appears 40 or 45 s into a 60 s run.
    let none = preset("none").unwrap();
    for onset in [40.0, 45.0] {
        for with_noise in [false, true] {
            let run = |delay| {
                let mut f = flight(none, 1.0, delay, Command::step(0.1));
                f.uncertainty_onset_s = onset;
                if with_noise {
                    f = noisy(f, 3);
                }
                fly(&f, 60.0)
            };
            let past = run(650.0);
            assert!(
                unstable(past.outcome),
                "onset {onset} s, noise {with_noise}: {past:?}"
            );
            let inside = run(400.0);
            assert_eq!(
                inside.outcome,
                Outcome::Bounded,
                "onset {onset} s: {inside:?}"
            );
        }
    }
}

#[test]
fn margin_searches_under_noise_and_pilot_commands_find_the_analytic_margin() {
    let analytic = nominal_margin(&Model::gtm_pitch(1.0))
        .unwrap()
        .delay_s
        .unwrap();
    let settings = Search {
        max_s: 0.7,
        grid_s: 0.01,
        resolution_s: 0.001,
    };
    let config = SimConfig::new(60.0, 0.001, Integrator::Rk4).unwrap();
    let none = preset("none").unwrap();
    let cases = [
        (
            "noise",
            noisy(flight(none, 1.0, 0.0, Command::step(0.1)), 5),
        ),
        ("pilot", flight(none, 1.0, 0.0, command("pilot", 60.0, 9))),
        (
            "pilot and noise",
            noisy(flight(none, 1.0, 0.0, command("pilot", 60.0, 13)), 17),
        ),
    ];
    cases.par_iter().for_each(|(what, f)| {
        let found = search(f, &config, &settings);
        println!("margin under {what}: {:.1} ms", found.margin_s * 1e3);
        assert!(
            (found.margin_s - analytic).abs() <= 0.005,
            "{what}: found {:.1} ms, analytic {:.1} ms",
            found.margin_s * 1e3,
            analytic * 1e3
        );
    });
}

/// Outcome counts of a batch of runs.
fn tally(outcomes: &[Outcome]) -> Vec<(&'static str, usize)> {
    Outcome::ALL
        .iter()
        .map(|o| (o.as_str(), outcomes.iter().filter(|x| *x == o).count()))
        .filter(|(_, n)| *n > 0)
        .collect()
}

#[test]
fn stable_loops_raise_no_false_alarms() {
    // 2,400 stable non-adaptive loops: delays uniform in 0-500 ms (margin 563.8 ms), every
    // command kind, sensor noise, 40 s runs as the shipped campaigns fly them (undecided runs
    // flown on up to 160 s).
    let none = preset("none").unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(20261214);
    let nominal: Vec<Flight> = (0..2400u64)
        .map(|i| {
            let kind = KINDS[i as usize % KINDS.len()];
            let delay = 500.0 * rng.random::<f64>();
            noisy(flight(none, 1.0, delay, command(kind, 40.0, i)), 1000 + i)
        })
        .collect();
    let outcomes: Vec<Outcome> = nominal
        .par_iter()
        .map(|f| fly_extended(f, 40.0).outcome)
        .collect();
    let counts = tally(&outcomes);
    println!("non-adaptive, {} runs: {counts:?}", outcomes.len());
    assert_eq!(counts, vec![("bounded", outcomes.len())]);

    // MRAC, OCM and normalization at half their Table 1 margins (58.8, 90.6, 198.8 ms),
    // with noise, under a step and under pilot commands.
    for (name, half_margin_ms) in [("mrac", 29.4), ("ocm", 45.3), ("ocm-norm", 99.4)] {
        let c = preset(name).unwrap();
        let flights: Vec<Flight> = (0..200u64)
            .map(|i| {
                let kind = if i % 2 == 0 { "step" } else { "pilot" };
                noisy(
                    flight(c, 1.0, half_margin_ms, command(kind, 40.0, i)),
                    5000 + i,
                )
            })
            .collect();
        let outcomes: Vec<Outcome> = flights
            .par_iter()
            .map(|f| fly_extended(f, 40.0).outcome)
            .collect();
        let counts = tally(&outcomes);
        println!(
            "{name} at {half_margin_ms} ms, {} runs: {counts:?}",
            outcomes.len()
        );
        assert!(outcomes.iter().all(|o| o.is_stable()), "{name}: {counts:?}");
    }
}

#[test]
fn e_modification_holds_a_limit_cycle_with_its_amplitude_and_frequency() {
    let emod = Controller {
        law: Law::new(&EMod, &[1.0]),
        gain: Gain::fixed(3000.0),
    };
    let f = flight(emod, 1.0, 80.0, Command::step(0.1));
    let config = SimConfig::new(60.0, 0.001, Integrator::Rk4).unwrap();
    let mut trace = Tracked::default();
    let m = measure(&f, &config, &mut trace);
    assert_eq!(m.outcome, Outcome::LimitCycle, "{m:?}");
    // Check the reported amplitude and frequency against the trace: the half range of the
    // tracked error over the last 20 s, and its zero crossings.
    let last: Vec<f64> = trace
        .0
        .iter()
        .filter(|(t, _)| *t >= 40.0)
        .map(|s| s.1)
        .collect();
    let mean = last.iter().sum::<f64>() / last.len() as f64;
    let (lo, hi) = last
        .iter()
        .fold((f64::MAX, f64::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
    let crossings = last
        .windows(2)
        .filter(|w| (w[0] - mean) * (w[1] - mean) < 0.0)
        .count();
    let frequency = crossings as f64 / 2.0 / 20.0;
    let amplitude = 0.5 * (hi - lo);
    assert!(
        (m.limit_cycle_amplitude_rad / amplitude - 1.0).abs() < 0.05,
        "{m:?} vs {amplitude}"
    );
    assert!(
        (m.limit_cycle_frequency_hz - frequency).abs() < 0.06,
        "{m:?} vs {frequency}"
    );
}

/// The tracked error θm - θ of every sample.
#[derive(Default)]
struct Tracked(Vec<(f64, f64)>);

impl adaptmc::sim::Observer for Tracked {
    fn observe(&mut self, s: &adaptmc::sim::Sample<'_>) {
        self.0.push((s.t, s.xm[1] - s.x[1]));
    }
}

#[test]
fn a_run_that_blows_up_only_numerically_is_reported_as_such() {
    // OCM's ν term has rate ν ΦᵀΓΦ |W|: a 2.5 rad step takes it past RK4's limit at 1 ms.
    // The loop itself is stable (a 0.1 ms reference run), and sub-stepping keeps it so; with
    // sub-steps forbidden the run stops as integrator_limit, never as the loop's divergence.
    let ocm = preset("ocm").unwrap();
    let f = flight(ocm, 1.0, 0.0, Command::step(2.5));
    let run = |dt: f64, max_substeps: u32| {
        let mut config = SimConfig::new(30.0, dt, Integrator::Rk4).unwrap();
        config.max_substeps = max_substeps;
        measure(&f, &config, &mut ())
    };
    let reference = run(0.0001, 1);
    assert_eq!(reference.outcome, Outcome::Bounded);
    assert_eq!(reference.substeps_max, 1);
    let stepped = run(0.001, SimConfig::MAX_SUBSTEPS);
    assert_eq!(stepped.outcome, Outcome::Bounded);
    assert!(stepped.substeps_max > 1, "{stepped:?}");
    assert!((stepped.ise_theta / reference.ise_theta - 1.0).abs() < 1e-2);
    let fixed = run(0.001, 1);
    assert_eq!(fixed.outcome, Outcome::IntegratorLimit, "{fixed:?}");
    assert!(
        fixed.dt_needed_s < 0.001 && fixed.t_end_s < 30.0,
        "{fixed:?}"
    );

    // The case: OCM at 145 ms with a 0.15 rad step went non-finite at 2.4 s at 1 ms;
    // it is the loop that diverges, at the time a 0.05 ms run diverges.
    let f = flight(ocm, 1.0, 145.0, Command::step(0.15));
    let at = |dt: f64| {
        measure(
            &f,
            &SimConfig::new(20.0, dt, Integrator::Rk4).unwrap(),
            &mut (),
        )
    };
    let (coarse, fine) = (at(0.001), at(0.00005));
    assert_eq!(coarse.outcome, Outcome::Diverged, "{coarse:?}");
    assert_eq!(fine.outcome, Outcome::Diverged);
    assert!(
        (coarse.t_end_s - fine.t_end_s).abs() < 0.01,
        "{} vs {}",
        coarse.t_end_s,
        fine.t_end_s
    );
}

// ---------------------------------------------------------------------------------------------
// The second round (issue 30): saturation, damped modes under stick inputs, slow loops and
// drifting gains, each against a truth the verdict does not see.

/// A single-input plant ẋ = A x + B (u + Θ*ᵀ x) with the design u = -Kx x + Kr r, Q = I.
fn plant(
    a: &[&[f64]],
    b: &[f64],
    theta_star: &[f64],
    kx: &[f64],
    kr: f64,
    (tracked, rate): (usize, usize),
) -> Model {
    let n = b.len();
    let a = DMatrix::from_fn(n, n, |i, j| a[i][j]);
    let b = DMatrix::from_column_slice(n, 1, b);
    let theta_star = DMatrix::from_column_slice(n, 1, theta_star);
    let mut plant = Plant::new(a, b, theta_star, Basis::State).unwrap();
    plant.state_names = (0..n).map(|i| format!("x{i}")).collect();
    plant.tracked = tracked;
    plant.rate = rate;
    let kx = DMatrix::from_row_slice(1, n, kx);
    let kr = DMatrix::from_element(1, 1, kr);
    let design = Design::new(&plant, kx, kr, DMatrix::identity(n, n)).unwrap();
    Model { plant, design }
}

/// campaigns/plants/roll2.toml's roll axis with its time constants `slower` times as long:
/// A and B divided by it, so that its crossover is `slower` times lower and its margin that
/// many times longer.
fn roll2(slower: f64) -> Model {
    let s = 1.0 / slower;
    plant(
        &[&[0.0, s], &[0.0, -1.2 * s]],
        &[0.0, 6.0 * s],
        &[-0.1, 0.15],
        &[0.6666666667, 0.2666666667],
        0.6666666667,
        (0, 1),
    )
}

/// A 4-state lateral-directional plant (sideslip, roll rate, yaw rate, bank), bank tracked.
fn lateral4() -> Model {
    plant(
        &[
            &[-0.09, 0.05, -1.0, 0.04],
            &[-4.0, -1.2, 0.4, 0.0],
            &[1.5, -0.05, -0.25, 0.0],
            &[0.0, 1.0, 0.0, 0.0],
        ],
        &[0.0, 8.0, -0.2, 0.0],
        &[-0.15, 0.12, 0.0, 0.0],
        &[1.7679528163, 0.28796054, 0.0184215987, 0.5803292371],
        0.5944006753,
        (3, 1),
    )
}

/// The analytic delay margin (s) and crossover (rad/s) of the non-adaptive loop on the
/// uncertain plant, from the reference's own frequency response.
fn analytic(model: &Model) -> (f64, f64) {
    crate::reference::delay_margin(&model.plant.uncertain_a(), &model.plant.b, &model.design.kx)
}

#[test]
fn a_saturated_oscillation_is_not_called_bounded() {
    // The case: ocm-cov at 80 ms, a 0.5 rad step, the elevator limited to 0.35 rad
    // and 1 rad/s. The truth: the independent reference, flown 300 s, still swings in its
    // last fifth.
    let mut f = flight(preset("ocm-cov").unwrap(), 1.0, 80.0, Command::step(0.5));
    f.actuator = Actuator {
        position_limit: Some(0.35),
        rate_limit: Some(1.0),
    };
    let long = SimConfig::new(300.0, 0.001, Integrator::Rk4).unwrap();
    let truth = crate::reference::reference_metrics(&f, &long);
    assert!(truth.ultimate_bound_e > 0.1, "{truth:?}");

    let m = fly(&f, 40.0);
    assert_eq!(m.outcome, Outcome::Undecided, "{m:?}");
    assert_eq!(m.undecided_reason, Some("saturated"));
    assert!(m.saturated_share > 0.1, "{m:?}");
    // Flown on until decided: a limit cycle, as the long flight holds.
    let m = fly_extended(&f, 40.0);
    assert_eq!(m.outcome, Outcome::LimitCycle, "{m:?}");
    assert_eq!(m.extended_because, Some("saturated"));
    assert!(
        m.t_end_s > 40.0 && m.limit_cycle_amplitude_rad > 0.05,
        "{m:?}"
    );
}

#[test]
fn damped_modes_under_stick_inputs_are_not_failed_near_the_margin() {
    // Non-adaptive loops on two plants other than the paper's, at 97 % and 99 % of their
    // analytic margins (stable, lightly damped) and 103 % (unstable), under pilot holds, with
    // and without sensor noise, 60 s runs as campaigns fly them.
    let none = preset("none").unwrap();
    let mut runs = Vec::new();
    for (name, model) in [("roll2", roll2(1.0)), ("lateral4", lateral4())] {
        let (margin, crossover) = analytic(&model);
        println!(
            "{name}: analytic margin {:.1} ms at {crossover:.3} rad/s",
            margin * 1e3
        );
        for fraction in [0.97, 0.99, 1.03] {
            for seed in 0..4u64 {
                for with_noise in [false, true] {
                    let command = command("pilot", 60.0, 100 + seed);
                    let mut f = Flight::new(model.clone(), none, fraction * margin, command);
                    if with_noise {
                        f.noise = Some(SensorNoise {
                            std: vec![0.0005; model.plant.n()],
                            seed: 200 + seed,
                        });
                    }
                    let what = format!(
                        "{name} at {fraction} x {:.1} ms, seed {seed}, noise {with_noise}",
                        margin * 1e3
                    );
                    runs.push((what, f, fraction < 1.0));
                }
            }
        }
    }
    assert_judged_right(&runs, |f| fly_extended(f, 60.0));
}

#[test]
fn a_slow_loops_margin_is_found_to_half_a_percent() {
    // The roll axis five times slower: crossover and bandwidth five times lower, the margin
    // five times longer. The search flies the defaults a campaign would (60 s runs flown on
    // up to 240 s when undecided), on a grid of a twentieth of the margin.
    let model = roll2(5.0);
    let (margin, crossover) = analytic(&model);
    assert!(
        crossover < 1.0 && margin > 1.0,
        "{margin} s at {crossover} rad/s"
    );
    let f = Flight::new(model, preset("none").unwrap(), 0.0, Command::step(0.1));
    let config = SimConfig::new(60.0, 0.001, Integrator::Rk4)
        .unwrap()
        .extended();
    let settings = Search {
        max_s: 2.0 * margin,
        grid_s: (margin / 20.0 * 1e3).round() / 1e3,
        resolution_s: 0.001,
    };
    let found = search(&f, &config, &settings);
    let error = found.margin_s / margin - 1.0;
    println!(
        "slow loop: found {:.1} ms, analytic {:.1} ms ({:+.3} %)",
        found.margin_s * 1e3,
        margin * 1e3,
        error * 100.0
    );
    assert!(error.abs() <= 0.005, "{error}");
}

#[test]
fn a_gain_growing_without_bound_is_flagged_as_drifting() {
    // Covariance with β = 0.5: Γ̇ = β Γ - η Γ Φ Φᵀ Γ grows as e^(β t) along the directions Φ
    // does not excite. A 60 s run is bounded in the state, and flagged.
    let beta = preset("ocm-cov-beta0.5").unwrap();
    let f = flight(beta, 1.0, 150.0, Command::step(0.1));
    let m = fly(&f, 60.0);
    assert_eq!(m.outcome, Outcome::Undecided, "{m:?}");
    assert_eq!(m.undecided_reason, Some("gain_drift"));
    assert!((m.gamma_growth_per_s - 0.5).abs() < 0.01, "{m:?}");
    // The truth: the independent reference flown 200 s blows up (Γ past 1e50 overflows its
    // update, or x diverges); adaptmc, flown on, diverges too.
    let long = SimConfig::new(200.0, 0.001, Integrator::Rk4).unwrap();
    let truth = crate::reference::reference_metrics(&f, &long);
    assert!(
        matches!(truth.outcome, Outcome::Diverged | Outcome::NonFinite),
        "{truth:?}"
    );
    let m = fly_extended(&f, 60.0);
    assert_eq!(m.outcome, Outcome::Diverged, "{m:?}");
    assert_eq!(m.extended_because, Some("gain_drift"));
    // β = 0 keeps ‖Γ‖ falling: no drift.
    let m = fly(
        &flight(preset("ocm-cov").unwrap(), 1.0, 150.0, Command::step(0.1)),
        60.0,
    );
    assert_eq!(m.outcome, Outcome::Bounded, "{m:?}");
    assert!(m.gamma_growth_per_s <= 0.0, "{m:?}");
}

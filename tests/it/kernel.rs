//! The batched kernel against the scalar simulator, its oracle: every metric and outcome of
//! random scenarios over every law, gain adjustment, command kind, actuator limit, noise,
//! reset and uncertainty change.

use adaptmc::law::{Controller, Gain, GainUpdate, Law, Reset};
use adaptmc::metrics::{Outcome, RunMetrics, measure, measure_all};
use adaptmc::model::Model;
use adaptmc::sim::{
    Actuator, Command, Flight, Integrator, SensorNoise, SimConfig, UncertaintyChange,
};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn law(rng: &mut impl Rng, kind: usize) -> Law {
    match kind {
        0 => Law::None,
        1 => Law::Mrac,
        2 => Law::SigmaMod {
            sigma: 0.5 * rng.random::<f64>(),
        },
        3 => Law::EMod {
            mu: 2.0 * rng.random::<f64>(),
        },
        _ => Law::Ocm {
            nu: 0.05 + 0.5 * rng.random::<f64>(),
        },
    }
}

fn gain(rng: &mut impl Rng, kind: usize) -> Gain {
    let gamma = 500.0 + 4000.0 * rng.random::<f64>();
    let covariance = |rng: &mut dyn rand::Rng| GainUpdate::Covariance {
        beta: if rng.random::<bool>() {
            0.0
        } else {
            rng.random::<f64>()
        },
        eta: 0.4 * rng.random::<f64>(),
        normalized_r: None,
    };
    let mut g = Gain::fixed(gamma);
    match kind {
        0 => {}
        1 => g.update = covariance(rng),
        2 => {
            g.update = covariance(rng);
            if let GainUpdate::Covariance { normalized_r, .. } = &mut g.update {
                *normalized_r = Some(100.0 + 1000.0 * rng.random::<f64>());
            }
        }
        3 => g.normalization_r = Some(100.0 + 1000.0 * rng.random::<f64>()),
        4 => {
            g.update = covariance(rng);
            g.projection_r0 = Some(gamma * 3f64.sqrt() * (1.0 + 0.5 * rng.random::<f64>()));
        }
        _ => {
            g.update = covariance(rng);
            g.reset = Some(Reset {
                threshold: 0.002 + 0.02 * rng.random::<f64>(),
                gamma_c: rng
                    .random::<bool>()
                    .then(|| 1000.0 + 3000.0 * rng.random::<f64>()),
            });
        }
    }
    g
}

fn command(rng: &mut impl Rng, kind: usize, duration: f64) -> Command {
    let amplitude = 0.02 + 0.15 * rng.random::<f64>();
    let start_s = 2.0 * rng.random::<f64>();
    match kind {
        0 => Command::Step { amplitude, start_s },
        1 => Command::Doublet {
            amplitude,
            start_s,
            width_s: 0.5 + rng.random::<f64>(),
        },
        2 => Command::Square {
            amplitude,
            start_s,
            period_s: 2.0 + 4.0 * rng.random::<f64>(),
        },
        3 => Command::Sine {
            amplitude,
            start_s,
            frequency_hz: 0.05 + 0.5 * rng.random::<f64>(),
        },
        4 => Command::Chirp {
            amplitude,
            start_s,
            f0_hz: 0.05,
            f1_hz: 1.0,
            sweep_s: duration,
        },
        _ => {
            let mut holds = Vec::new();
            let mut t = start_s;
            while t < duration {
                holds.push((t, amplitude * (2.0 * rng.random::<f64>() - 1.0)));
                t += 1.0 + 3.0 * rng.random::<f64>();
            }
            Command::Holds(holds)
        }
    }
}

/// A random flight; `i` cycles through the laws, gains and commands so every combination
/// appears.
fn scenario(rng: &mut impl Rng, i: usize, duration: f64) -> Flight {
    let model = Model::gtm_pitch(0.5 + rng.random::<f64>());
    let controller = Controller {
        law: law(rng, i % 5),
        gain: gain(rng, (i / 5) % 6),
    };
    let mut f = Flight::new(
        model,
        controller,
        0.12 * rng.random::<f64>(),
        command(rng, (i / 30) % 6, duration),
    );
    if rng.random::<f64>() < 0.4 {
        f.noise = Some(SensorNoise {
            std: vec![0.0005, 0.0005, 0.001],
            seed: rng.random(),
        });
    }
    if rng.random::<f64>() < 0.4 {
        f.actuator = Actuator {
            position_limit: Some(0.1 + 0.3 * rng.random::<f64>()),
            rate_limit: rng.random::<bool>().then(|| 0.3 + rng.random::<f64>()),
        };
    }
    if rng.random::<f64>() < 0.3 {
        f.uncertainty_onset_s = duration * 0.5 * rng.random::<f64>();
    }
    if rng.random::<f64>() < 0.3 {
        f.uncertainty_changes = vec![UncertaintyChange {
            at_s: duration * (0.5 + 0.3 * rng.random::<f64>()),
            theta_star: &f.model.plant.theta_star * (0.5 + rng.random::<f64>()),
        }];
    }
    if rng.random::<f64>() < 0.2 {
        f.x0 = vec![0.02 * rng.random::<f64>(), 0.0, 0.05 * rng.random::<f64>()];
    }
    f
}

/// Whether two runs agree to `rel` on every metric and their outcome.
fn differences(a: &RunMetrics, b: &RunMetrics, rel: f64) -> Vec<String> {
    let close = |x: f64, y: f64| {
        (x.is_nan() && y.is_nan()) || (x - y).abs() <= rel * x.abs().max(y.abs()) + 1e-12
    };
    let mut out = Vec::new();
    if a.outcome != b.outcome {
        out.push(format!("outcome {:?} vs {:?}", a.outcome, b.outcome));
    }
    for name in RunMetrics::NAMES {
        let (x, y) = (a.get(name).unwrap(), b.get(name).unwrap());
        if name.starts_with("growth_rate") {
            // The twin's distance is the difference of two states 1e-6 of their size apart, so
            // it carries ε / 1e-6 ≈ 1e-10 of relative rounding a step, which fused and unfused
            // multiply-adds round differently: its rates are compared to 1e-6 /s, 2,000 times
            // finer than the verdict's tolerance.
            if !((x.is_nan() && y.is_nan()) || (x - y).abs() <= 1e-6) {
                out.push(format!("{name} {x} vs {y}"));
            }
            continue;
        }
        if !close(x, y) {
            out.push(format!("{name} {x} vs {y}"));
        }
    }
    for (x, y) in a
        .theta_final
        .iter()
        .chain(&a.gamma_final)
        .zip(b.theta_final.iter().chain(&b.gamma_final))
    {
        if !close(*x, *y) {
            out.push(format!("theta/gamma {x} vs {y}"));
        }
    }
    out
}

#[test]
fn the_kernel_flies_what_the_scalar_simulator_flies() {
    let duration = 12.0;
    let config = SimConfig::new(duration, 0.001, Integrator::Rk4).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let flights: Vec<Flight> = (0..360).map(|i| scenario(&mut rng, i, duration)).collect();
    let batched = measure_all(&flights, &config);
    let mut wrong = Vec::new();
    for (i, (f, b)) in flights.iter().zip(&batched).enumerate() {
        let oracle = measure(f, &config, &mut ());
        // An unstable loop grows every difference, rounding included, at its own rate, so two
        // implementations that round differently (fused multiply-adds) part at that rate.
        let unstable = matches!(
            oracle.outcome,
            Outcome::GrowingOscillation | Outcome::Diverged | Outcome::Undecided
        );
        let d = differences(&oracle, b, if unstable { 1e-6 } else { 1e-9 });
        if !d.is_empty() {
            wrong.push(format!(
                "flight {i} ({} {}): {}",
                f.controller,
                oracle.outcome.as_str(),
                d.join("; ")
            ));
        }
    }
    assert!(
        wrong.is_empty(),
        "{} of {} differ:\n{}",
        wrong.len(),
        flights.len(),
        wrong.join("\n")
    );
}

#[test]
fn every_block_width_flies_the_same_runs_bit_for_bit() {
    use adaptmc::metrics::measure_all_on;
    use adaptmc::sim::kernel::Isa;
    let duration = 6.0;
    let config = SimConfig::new(duration, 0.001, Integrator::Rk4).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let flights: Vec<Flight> = (0..120).map(|i| scenario(&mut rng, i, duration)).collect();
    let widest = Isa::detect();
    let reference = measure_all_on(widest, &flights, &config);
    for isa in [Isa::Avx512, Isa::Avx2, Isa::Portable] {
        if isa.width() > widest.width() {
            continue;
        }
        let runs = measure_all_on(isa, &flights, &config);
        for (i, (a, b)) in reference.iter().zip(&runs).enumerate() {
            let bits = |m: &RunMetrics| -> Vec<u64> {
                RunMetrics::NAMES
                    .iter()
                    .map(|n| m.get(n).unwrap())
                    .chain(m.theta_final.iter().chain(&m.gamma_final).copied())
                    .map(f64::to_bits)
                    .collect()
            };
            assert_eq!(a.outcome, b.outcome, "flight {i} on {}", isa.name());
            assert_eq!(bits(a), bits(b), "flight {i} on {}", isa.name());
        }
    }
}

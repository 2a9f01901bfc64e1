//! The batched kernel against the scalar simulator, its oracle: every metric and outcome of
//! random scenarios over every law, gain adjustment, command kind, actuator limit, noise,
//! reset and uncertainty change.

use adaptmc::law::{
    Controller, Covariance, EMod, Gain, GainUpdate, Law, Mrac, NoAdaptation, Ocm, Reset, SigmaMod,
};
use adaptmc::metrics::{Outcome, RunMetrics, measure_all, measure_scalar};
use adaptmc::model::{Basis, Model, Plant};
use adaptmc::sim::{
    Actuator, Command, Flight, Integrator, SensorNoise, SimConfig, UncertaintyChange,
};
use nalgebra::DMatrix;
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn law(rng: &mut impl Rng, kind: usize) -> Law {
    match kind {
        0 => Law::new(&NoAdaptation, &[]),
        1 => Law::new(&Mrac, &[]),
        2 => Law::new(&SigmaMod, &[0.5 * rng.random::<f64>()]),
        3 => Law::new(&EMod, &[2.0 * rng.random::<f64>()]),
        _ => Law::new(&Ocm, &[0.05 + 0.5 * rng.random::<f64>()]),
    }
}

fn gain(rng: &mut impl Rng, kind: usize) -> Gain {
    let gamma = 500.0 + 4000.0 * rng.random::<f64>();
    let covariance = |rng: &mut dyn rand::Rng| {
        GainUpdate::Covariance(Covariance {
            beta: if rng.random::<bool>() {
                0.0
            } else {
                rng.random::<f64>()
            },
            eta: 0.4 * rng.random::<f64>(),
            normalized_r: None,
        })
    };
    let mut g = Gain::fixed(gamma);
    match kind {
        0 => {}
        1 => g.update = covariance(rng),
        2 => {
            g.update = covariance(rng);
            if let GainUpdate::Covariance(Covariance { normalized_r, .. }) = &mut g.update {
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

/// The paper's aircraft with the basis Φ = [x; 1] and a bias in Θ* (M = 4).
fn with_bias(model: Model, bias: f64) -> Model {
    let p = &model.plant;
    let ts = &p.theta_star;
    let theta_star = DMatrix::from_column_slice(4, 1, &[ts[0], ts[1], ts[2], bias]);
    let mut plant = Plant::new(p.a.clone(), p.b.clone(), theta_star, Basis::StateBias).unwrap();
    plant.state_names = p.state_names.clone();
    plant.tracked = p.tracked;
    plant.rate = p.rate;
    Model {
        plant,
        design: model.design,
    }
}

/// A random flight; `i` cycles through the laws, gains and commands so every combination
/// appears, with the state basis and, every other cycle, the state and a bias.
fn scenario(rng: &mut impl Rng, i: usize, duration: f64) -> Flight {
    let mut model = Model::gtm_pitch(0.5 + rng.random::<f64>());
    if (i / 180) % 2 == 1 {
        model = with_bias(model, 0.02 * (2.0 * rng.random::<f64>() - 1.0));
    }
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

/// Whether a run's outcome grows every difference, rounding included, at its own rate.
pub(super) fn unstable(outcome: Outcome) -> bool {
    matches!(
        outcome,
        Outcome::GrowingOscillation | Outcome::Diverged | Outcome::Undecided | Outcome::NonFinite
    )
}

/// Whether two runs agree to `rel` on every metric and their outcome.
pub(super) fn differences(a: &RunMetrics, b: &RunMetrics, rel: f64) -> Vec<String> {
    let close = |x: f64, y: f64| {
        x == y || (x.is_nan() && y.is_nan()) || (x - y).abs() <= rel * x.abs().max(y.abs()) + 1e-12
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
            // finer than the verdict's tolerance (or to `rel`, if that is coarser).
            let tolerance = 1e-6f64.max(rel * x.abs().max(y.abs()));
            if !((x.is_nan() && y.is_nan()) || (x - y).abs() <= tolerance) {
                out.push(format!("{name} {x} vs {y}"));
            }
            continue;
        }
        if !close(x, y) {
            out.push(format!("{name} {x} vs {y}"));
        }
    }
    for (x, y) in a.theta_final.iter().zip(&b.theta_final) {
        if !close(*x, *y) {
            out.push(format!("theta {x} vs {y}"));
        }
    }
    // Γ is compared as a matrix, each entry against its norm: an entry off the diagonal may be
    // a small part of Γ, and where projection holds Γ on its bound, a decision a step apart
    // moves a small entry by a large fraction of itself.
    let norm = |g: &[f64]| g.iter().map(|v| v * v).sum::<f64>().sqrt();
    let scale = norm(&a.gamma_final).max(norm(&b.gamma_final));
    for (x, y) in a.gamma_final.iter().zip(&b.gamma_final) {
        if !(x == y || (x - y).abs() <= rel * scale + 1e-12) {
            out.push(format!("gamma {x} vs {y} (norm {scale})"));
        }
    }
    out
}

#[test]
fn the_kernel_flies_what_the_scalar_simulator_flies() {
    let duration = 12.0;
    let config = SimConfig::new(duration, 0.001, Integrator::Rk4).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let flights: Vec<Flight> = (0..1080).map(|i| scenario(&mut rng, i, duration)).collect();
    assert!(flights.iter().any(|f| f.model.plant.m() == 4));
    let batched = measure_all(&flights, &config);
    let mut apart = Vec::new();
    let mut wrong = Vec::new();
    for (i, (f, b)) in flights.iter().zip(&batched).enumerate() {
        let oracle = measure_scalar(f, &config, &mut ());
        // An unstable loop grows every difference, rounding included, at its own rate, so two
        // implementations that round differently (fused multiply-adds) part at that rate.
        let unstable = unstable(oracle.outcome);
        let tight = differences(&oracle, b, if unstable { 1e-6 } else { 1e-9 });
        if tight.is_empty() {
            continue;
        }
        let run = format!("flight {i} ({} {})", f.controller, oracle.outcome.as_str());
        // The kernel does not yet round as the scalar simulator does, operation for operation:
        // where a run passes a non-smooth event (a projection onto R0, a reset, e-mod's |e'PB|)
        // at a step apart, its numbers part by more than rounding. Such runs are few, keep
        // their outcome and stay within 1 %.
        // A run that blows up has no numbers to agree on beyond its outcome and when it
        // stopped.
        let loose = if oracle.outcome == Outcome::NonFinite {
            let (x, y) = (oracle.t_end_s, b.t_end_s);
            let mut d = Vec::new();
            if oracle.outcome != b.outcome || (x - y).abs() > 1e-2 * x.max(y) {
                d.push(format!(
                    "{:?} at {x} s vs {:?} at {y} s",
                    oracle.outcome, b.outcome
                ));
            }
            d
        } else {
            differences(&oracle, b, 1e-2)
        };
        if oracle.outcome != b.outcome || !loose.is_empty() {
            wrong.push(format!("{run}: {}", loose.join("; ")));
        } else {
            apart.push(run);
        }
    }
    eprintln!(
        "{} of {} runs agree only to 1 %:\n{}",
        apart.len(),
        flights.len(),
        apart.join("\n")
    );
    assert!(
        wrong.is_empty(),
        "{} of {} differ:\n{}",
        wrong.len(),
        flights.len(),
        wrong.join("\n")
    );
    assert!(
        apart.len() * 50 <= flights.len(),
        "{} of {} agree only to 1 %:\n{}",
        apart.len(),
        flights.len(),
        apart.join("\n")
    );
}

#[test]
fn every_block_width_and_thread_count_flies_the_same_runs_bit_for_bit() {
    use adaptmc::metrics::measure_all_on;
    use adaptmc::sim::kernel::Isa;
    let duration = 6.0;
    let config = SimConfig::new(duration, 0.001, Integrator::Rk4).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let flights: Vec<Flight> = (0..360).map(|i| scenario(&mut rng, i, duration)).collect();
    let widest = Isa::widest();
    let reference = measure_all_on(widest, &flights, &config);
    let on_threads = |threads: usize, isa: Isa| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| measure_all_on(isa, &flights, &config))
    };
    let mut flown = Vec::new();
    for isa in [Isa::Avx512, Isa::Avx2, Isa::Portable] {
        if isa.width() <= widest.width() {
            flown.push((isa, 1, on_threads(1, isa)));
            flown.push((isa, 3, on_threads(3, isa)));
        }
    }
    for (isa, threads, runs) in flown {
        for (i, (a, b)) in reference.iter().zip(&runs).enumerate() {
            let bits = |m: &RunMetrics| -> Vec<u64> {
                RunMetrics::NAMES
                    .iter()
                    .map(|n| m.get(n).unwrap())
                    .chain(m.theta_final.iter().chain(&m.gamma_final).copied())
                    .map(f64::to_bits)
                    .collect()
            };
            let on = format!("flight {i} on {} with {threads} threads", isa.name());
            assert_eq!(a.outcome, b.outcome, "{on}");
            assert_eq!(bits(a), bits(b), "{on}");
        }
    }
}

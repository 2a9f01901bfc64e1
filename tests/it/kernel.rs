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
use rayon::prelude::*;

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

/// The test's 1,080 random flights.
fn scenarios(duration: f64) -> Vec<Flight> {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    (0..1080).map(|i| scenario(&mut rng, i, duration)).collect()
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
    let flights = scenarios(duration);
    assert!(flights.iter().any(|f| f.model.plant.m() == 4));
    let batched = measure_all(&flights, &config);
    // Runs that stop while the others of their block fly on: the block's recorder hands a
    // stopped lane's totals over at its stop, and takes its sums unmasked after.
    let stopped = |o: Outcome| batched.iter().filter(|m| m.outcome == o).count();
    let stops = [
        Outcome::Diverged,
        Outcome::NonFinite,
        Outcome::IntegratorLimit,
    ]
    .map(stopped);
    eprintln!("stops (diverged, non-finite, integrator limit): {stops:?}");
    assert!(stops.iter().all(|n| *n >= 3), "stops {stops:?}");
    // The oracle's runs on every core: they are most of this suite's time.
    let wrong: Vec<String> = flights
        .par_iter()
        .zip(&batched)
        .enumerate()
        .filter_map(|(i, (f, b))| {
            let oracle = measure_scalar(f, &config, &mut ());
            let d = differences(&oracle, b, 1e-9);
            (!d.is_empty()).then(|| {
                format!(
                    "flight {i} ({} {}): {}",
                    f.controller,
                    oracle.outcome.as_str(),
                    d.join("; ")
                )
            })
        })
        .collect();
    assert!(
        wrong.is_empty(),
        "{} of {} differ:\n{}",
        wrong.len(),
        flights.len(),
        wrong.join("\n")
    );
}

/// Every number of a sample, in order.
#[derive(Default)]
struct Trace(Vec<Vec<f64>>);

impl adaptmc::sim::Observer for Trace {
    fn observe(&mut self, s: &adaptmc::sim::Sample<'_>) {
        let mut v = vec![s.t, s.r, s.gamma_scale, s.twin_growth, s.stiffness];
        for part in [s.x, s.xm, s.u, s.u_plant, s.theta, s.gamma, s.theta_star] {
            v.extend_from_slice(part);
        }
        self.0.push(v);
    }
}

/// The kernel and the scalar simulator compute every number of the state with the same IEEE
/// operations in the same order (fused multiply-adds where the kernel has them), so they fly
/// the same samples to the bit: the state, the control, the twin's growth, the stiffness
/// estimate, and so every discrete decision (sub-steps, projection, resets, stops).
#[test]
fn the_kernel_flies_the_scalar_simulators_samples_bit_for_bit() {
    let duration = 12.0;
    let config = SimConfig::new(duration, 0.001, Integrator::Rk4).unwrap();
    let flights: Vec<(usize, Flight)> = scenarios(duration)
        .into_iter()
        .enumerate()
        .step_by(4)
        .collect();
    let apart: Vec<String> = flights
        .par_iter()
        .filter_map(|(i, f)| {
            let (mut a, mut b) = (Trace::default(), Trace::default());
            measure_scalar(f, &config, &mut a);
            adaptmc::metrics::measure(f, &config, &mut b);
            let same = |x: &f64, y: &f64| x.to_bits() == y.to_bits() || (x.is_nan() && y.is_nan());
            let first = a.0.iter().zip(&b.0).position(|(sa, sb)| {
                sa.len() != sb.len() || !sa.iter().zip(sb).all(|(x, y)| same(x, y))
            });
            (a.0.len() != b.0.len() || first.is_some()).then(|| {
                format!(
                    "flight {i} ({}): {} and {} samples, first apart at {first:?}",
                    f.controller,
                    a.0.len(),
                    b.0.len()
                )
            })
        })
        .collect();
    assert!(apart.is_empty(), "{}", apart.join("\n"));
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

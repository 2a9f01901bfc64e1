//! The closed loop on every block width: the fixed-size path of the paper's aircraft and the
//! general path of any plant, on 8, 4, 2 lanes and one, on one thread and several, fly the
//! same runs bit for bit over random scenarios of every law, gain adjustment, command kind,
//! actuator limit, noise, reset and uncertainty change, on plants of several sizes. (Whether
//! those runs are right is checked against the plain reference in `reference.rs`.)

use adaptmc::law::{
    Controller, Covariance, EMod, Gain, GainUpdate, Law, Mrac, NoAdaptation, Ocm, Reset, SigmaMod,
};
use adaptmc::metrics::{Outcome, RunMetrics, measure_all_on, measure_scalar};
use adaptmc::model::{Basis, Design, Model, Plant};
use adaptmc::sim::kernel::Isa;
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

/// A random plant of n states and p inputs with a stable reference model: Am = -(a I + S) with
/// S skew-symmetric (every eigenvalue's real part is -a), a random Kx, A = Am + B Kx, Kr for a
/// unit static gain of the first input to the tracked state, and a matched uncertainty Θ*
/// small beside Kx.
pub(super) fn random_model(rng: &mut impl Rng, n: usize, p: usize, bias: bool) -> Model {
    let mut normal = move || 2.0 * rng.random::<f64>() - 1.0;
    let skew = DMatrix::from_fn(n, n, |_, _| normal());
    let s = &skew - skew.transpose();
    let am = -(DMatrix::identity(n, n) * (2.0 + normal()) + s * 1.5);
    let b = DMatrix::from_fn(n, p, |i, k| {
        if i == n - 1 - k % n {
            2.0
        } else {
            0.3 * normal()
        }
    });
    let kx = DMatrix::from_fn(p, n, |_, _| normal());
    let a = &am + &b * &kx;
    let basis = if bias { Basis::StateBias } else { Basis::State };
    let m = basis.len(n);
    let scale = 0.3 * kx.norm() / (m as f64).sqrt();
    let theta_star = DMatrix::from_fn(m, p, |_, _| scale * normal());
    let mut plant = Plant::new(a, b, theta_star, basis).unwrap();
    plant.tracked = 0;
    plant.rate = n - 1;
    let static_gain = -(am.clone().try_inverse().unwrap() * &plant.b)[(plant.tracked, 0)];
    let mut kr = DMatrix::identity(p, p);
    kr[(0, 0)] = if static_gain.abs() > 1e-3 {
        1.0 / static_gain
    } else {
        1.0
    };
    let design = Design::new(&plant, kx, kr, DMatrix::identity(n, n)).unwrap();
    Model { plant, design }
}

/// A random flight of `model`; `i` cycles through the laws, gains and commands so every
/// combination appears.
fn scenario(rng: &mut impl Rng, i: usize, duration: f64, model: &Model) -> Flight {
    let n = model.plant.n();
    let mut model = model.clone();
    model.plant.theta_star *= 0.5 + rng.random::<f64>();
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
            std: (0..n).map(|j| 0.0005 * (1 + j % 2) as f64).collect(),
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
        f.x0 = (0..n)
            .map(|j| 0.02 * rng.random::<f64>() * (j % 2) as f64)
            .collect();
    }
    f
}

/// `count` random flights on each plant: the paper's aircraft (the fixed-size path) with and
/// without a bias, and plants of 2 to 13 states and 1 to 4 inputs (the general path).
fn scenarios(seed: u64, count: usize, duration: f64) -> Vec<Flight> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let gtm = Model::gtm_pitch(1.0);
    let mut models = vec![gtm.clone(), with_bias(gtm, 0.01)];
    for (n, p, bias) in [(2, 1, false), (4, 1, true), (3, 2, false), (6, 3, true)] {
        models.push(random_model(&mut rng, n, p, bias));
    }
    let mut flights: Vec<Flight> = models
        .iter()
        .flat_map(|model| (0..count).map(|i| (i, model.clone())).collect::<Vec<_>>())
        .map(|(i, model)| scenario(&mut rng, i, duration, &model))
        .collect();
    // The largest size asked for (the most the general path's arrays have room for), and one
    // past it (kept in vectors), on a few flights each.
    for (n, p) in [(12, 4), (13, 2)] {
        let big = random_model(&mut rng, n, p, true);
        flights.extend((0..4).map(|i| scenario(&mut rng, 7 * i, duration, &big)));
    }
    flights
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

/// Every width computes every number with the same IEEE operations in the same order
/// (fused multiply-adds where the code has them), so a run flies the same samples to the bit
/// on the widest block and on one lane, on the fixed-size path and the general one: the
/// state, the control, the twin's growth, the stiffness estimate, and so every discrete
/// decision (sub-steps, projection, resets, stops).
#[test]
fn a_block_and_one_lane_fly_the_same_samples_bit_for_bit() {
    let duration = 6.0;
    let config = SimConfig::new(duration, 0.001, Integrator::Rk4).unwrap();
    let flights: Vec<(usize, Flight)> = scenarios(8, 30, duration)
        .into_iter()
        .enumerate()
        .step_by(3)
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
    let duration = 6.0;
    let mut config = SimConfig::new(duration, 0.001, Integrator::Rk4).unwrap();
    // Few sub-steps allowed, so that stiff runs stop at the integrator's limit as others fly on.
    config.max_substeps = 3;
    let flights = scenarios(21, 60, duration);
    let reference = measure_all_on(Isa::widest(), &flights, &config);
    // Runs that stop while the others of their block fly on: the block's recorder hands a
    // stopped lane's totals over at its stop, and takes its sums unmasked after.
    let stopped = |o: Outcome| reference.iter().filter(|m| m.outcome == o).count();
    let stops = [
        Outcome::Diverged,
        Outcome::NonFinite,
        Outcome::IntegratorLimit,
    ]
    .map(stopped);
    eprintln!("stops (diverged, non-finite, integrator limit): {stops:?}");
    assert!(stops[0] >= 3 && stops[2] >= 3, "stops {stops:?}");
    eprintln!(
        "outcomes: {:?}",
        Outcome::ALL.map(|o| (o.as_str(), stopped(o)))
    );
    let on_threads = |threads: usize, isa: Isa| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| measure_all_on(isa, &flights, &config))
    };
    let mut flown = Vec::new();
    for isa in Isa::all() {
        flown.push((isa.name(), 1, on_threads(1, isa)));
        flown.push((isa.name(), 3, on_threads(3, isa)));
    }
    let one_lane: Vec<RunMetrics> = flights
        .par_iter()
        .step_by(5)
        .map(|f| measure_scalar(f, &config, &mut ()))
        .collect();
    let bits = |m: &RunMetrics| -> Vec<u64> {
        RunMetrics::NAMES
            .iter()
            .map(|n| m.get(n).unwrap())
            .chain(m.theta_final.iter().chain(&m.gamma_final).copied())
            .map(f64::to_bits)
            .collect()
    };
    for (isa, threads, runs) in flown {
        for (i, (a, b)) in reference.iter().zip(&runs).enumerate() {
            let on = format!("flight {i} on {isa} with {threads} threads");
            assert_eq!(a.outcome, b.outcome, "{on}");
            assert_eq!(bits(a), bits(b), "{on}");
        }
    }
    for (k, b) in one_lane.iter().enumerate() {
        let (i, a) = (5 * k, &reference[5 * k]);
        assert_eq!(a.outcome, b.outcome, "flight {i} on one lane");
        assert_eq!(bits(a), bits(b), "flight {i} on one lane");
    }
}

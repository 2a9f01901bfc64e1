//! The oracle checked, and the kernel with it: each metric recomputed from a run's samples,
//! each law's Θ̇ and Γ̇ against the paper's equations at a state, the actuator's rate limit,
//! and sensor noise shared by the controllers of a scenario but not across scenarios.

use adaptmc::campaign::Campaign;
use adaptmc::law::{
    Controller, Covariance, EMod, Gain, GainUpdate, Law, Mrac, Ocm, SigmaMod, preset,
};
use adaptmc::metrics::verdict::SETTLE_FRACTION;
use adaptmc::metrics::{RunMetrics, measure, measure_scalar};
use adaptmc::model::Model;
use adaptmc::sim::{
    Actuator, Command, Flight, Integrator, Observer, Sample, SensorNoise, SimConfig,
};
use nalgebra::{DMatrix, DVector};

/// One sample as the observer saw it.
#[derive(Clone, Debug)]
struct Kept {
    t: f64,
    x: Vec<f64>,
    xm: Vec<f64>,
    u: f64,
    theta: Vec<f64>,
    /// Γ before normalization (column-major) and the normalization factor.
    gamma: Vec<f64>,
    gamma_scale: f64,
}

#[derive(Default)]
struct Samples(Vec<Kept>);

impl Observer for Samples {
    fn observe(&mut self, s: &Sample<'_>) {
        self.0.push(Kept {
            t: s.t,
            x: s.x.to_vec(),
            xm: s.xm.to_vec(),
            u: s.u[0],
            theta: s.theta.to_vec(),
            gamma: s.gamma.to_vec(),
            gamma_scale: s.gamma_scale,
        });
    }
}

/// Flies `flight` on the widest block (`measure`) and on one lane, with their samples.
fn both(flight: &Flight, config: &SimConfig) -> [(RunMetrics, Vec<Kept>); 2] {
    let mut a = Samples::default();
    let kernel = measure(flight, config, &mut a);
    let mut b = Samples::default();
    let scalar = measure_scalar(flight, config, &mut b);
    [(kernel, a.0), (scalar, b.0)]
}

fn close(what: &str, got: f64, want: f64, rel: f64) {
    assert!(
        (got - want).abs() <= rel * want.abs().max(got.abs()) + 1e-300,
        "{what}: {got} but recomputed {want}"
    );
}

/// Output over input energy of the Butterworth high-pass H(s) = s² / (s² + √2 ωc s + ωc²),
/// discretized by the bilinear transform s = K (1 - z⁻¹) / (1 + z⁻¹), K = ωc / tan(ωc dt / 2).
fn high_pass_index(signal: &[f64], cutoff: f64, dt: f64) -> f64 {
    let k = cutoff / (cutoff * dt / 2.0).tan();
    let s2 = std::f64::consts::SQRT_2 * cutoff * k;
    let (k2, w2) = (k * k, cutoff * cutoff);
    let a0 = k2 + s2 + w2;
    let b = [k2 / a0, -2.0 * k2 / a0, k2 / a0];
    let a = [(2.0 * w2 - 2.0 * k2) / a0, (k2 - s2 + w2) / a0];
    let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
    let (mut e_in, mut e_out) = (0.0, 0.0);
    for &x in signal {
        let y = b[0] * x + b[1] * x1 + b[2] * x2 - a[0] * y1 - a[1] * y2;
        (x2, x1, y2, y1) = (x1, x, y1, y);
        e_in += x * x;
        e_out += y * y;
    }
    e_out / e_in
}

#[test]
fn every_metric_is_what_the_samples_say() {
    let config = SimConfig::new(20.0, 0.001, Integrator::Rk4).unwrap();
    let model = Model::gtm_pitch(1.2);
    let mut flights: Vec<Flight> = ["none", "mrac", "ocm", "ocm-cov", "ocm-norm"]
        .iter()
        .map(|p| Flight::new(model.clone(), preset(p).unwrap(), 0.04, Command::step(0.1)))
        .collect();
    let mut noisy = flights[3].clone();
    noisy.noise = Some(SensorNoise {
        std: vec![0.0005, 0.0005, 0.001],
        seed: 7,
    });
    noisy.actuator = Actuator {
        position_limit: Some(0.2),
        rate_limit: Some(2.0),
    };
    flights.push(noisy);
    let cutoff = model.design.reference_bandwidth_rad_s;
    // Runs whose peak |e| over the verdict's window is below that of the whole run.
    let mut narrower = 0;
    for flight in &flights {
        for (path, (m, s)) in ["block", "one lane"].iter().zip(both(flight, &config)) {
            let what = |name: &str| format!("{} {path} {name}", flight.controller);
            let e = |k: &Kept| -> Vec<f64> { k.xm.iter().zip(&k.x).map(|(a, b)| a - b).collect() };
            let (mut ise, mut e2) = (0.0, 0.0);
            let mut max_du = 0.0f64;
            for w in s.windows(2) {
                let h = w[1].t - w[0].t;
                let th = |k: &Kept| (k.xm[1] - k.x[1]).powi(2);
                let n2 = |k: &Kept| e(k).iter().map(|v| v * v).sum::<f64>();
                ise += h * (th(&w[0]) + th(&w[1])) / 2.0;
                e2 += h * (n2(&w[0]) + n2(&w[1])) / 2.0;
                max_du = max_du.max((w[1].u - w[0].u).abs() / h);
            }
            let max_of = |f: &dyn Fn(&Kept) -> f64| s.iter().map(f).fold(0.0, f64::max);
            close(&what("ise_theta"), m.ise_theta, ise, 1e-10);
            close(&what("l2_e"), m.l2_e, e2.sqrt(), 1e-10);
            let max_e = max_of(&|k| e(k).iter().fold(0.0, |a, v| a.max(v.abs())));
            close(&what("max_abs_e"), m.max_abs_e, max_e, 0.0);
            // The verdict's window: after the last plant change, less its first quarter.
            let change = flight.last_plant_change_s(20.0);
            let start = change + SETTLE_FRACTION * (20.0 - change);
            let max_e_window = s
                .iter()
                .filter(|k| k.t >= start)
                .map(|k| e(k).iter().fold(0.0f64, |a, v| a.max(v.abs())))
                .fold(0.0, f64::max);
            close(
                &what("max_abs_e_window"),
                m.max_abs_e_window,
                max_e_window,
                0.0,
            );
            narrower += usize::from(m.max_abs_e_window < m.max_abs_e);
            let max_th = max_of(&|k| (k.xm[1] - k.x[1]).abs());
            close(
                &what("max_abs_theta_error"),
                m.max_abs_theta_error_rad,
                max_th,
                0.0,
            );
            close(
                &what("max_abs_q"),
                m.max_abs_q,
                max_of(&|k| k.x[2].abs()),
                0.0,
            );
            close(&what("max_abs_u"), m.max_abs_u, max_of(&|k| k.u.abs()), 0.0);
            close(&what("max_abs_du_rad_s"), m.max_abs_du_rad_s, max_du, 1e-12);
            let q: Vec<f64> = s.iter().map(|k| k.x[2]).collect();
            let u: Vec<f64> = s.iter().map(|k| k.u).collect();
            close(
                &what("hf_index_q"),
                m.hf_index_q,
                high_pass_index(&q, cutoff, 0.001),
                1e-9,
            );
            close(
                &what("hf_index_u"),
                m.hf_index_u,
                high_pass_index(&u, cutoff, 0.001),
                1e-9,
            );
            let last = s.last().unwrap();
            for (got, want) in m.theta_final.iter().zip(&last.theta) {
                close(&what("theta_final"), *got, *want, 0.0);
            }
            for (got, want) in m.gamma_final.iter().zip(&last.gamma) {
                close(&what("gamma_final"), *got, want * last.gamma_scale, 1e-15);
            }
            assert_eq!(s.len(), 20_001, "{}", what("samples"));
        }
    }
    // A step's transient is over by the window: its peak is the run's, not the window's.
    assert!(narrower > 0, "the window's peak is the run's in every run");
}

/// Θ̇ and Γ̇ of the paper's laws at the state of a sample, from its equations.
fn hand_derived(model: &Model, c: &Controller, k: &Kept) -> (DVector<f64>, DMatrix<f64>) {
    let d = &model.design;
    let phi = DVector::from_column_slice(&k.x);
    let e = DVector::from_column_slice(&k.xm) - &phi;
    let theta = DVector::from_column_slice(&k.theta);
    let gamma = DMatrix::from_column_slice(3, 3, &k.gamma);
    let s = (e.transpose() * &d.pb)[(0, 0)]; // eᵀ P B
    let phi_r = |r: f64| 1.0 + r * phi.dot(&phi); // 1 + Φᵀ R Φ, R = r I
    // Eqs. 41, 42: the law uses Γ / (1 + Φᵀ R Φ).
    let g = match c.gain.normalization_r {
        Some(r) => &gamma / phi_r(r),
        None => gamma.clone(),
    };
    let theta_dot = match (c.law.name(), c.law.values()) {
        ("none", []) => DVector::zeros(3),
        ("mrac", []) => -(&g * &phi) * s,
        ("sigma-mod", [sigma]) => -(&g * (&phi * s + &theta * *sigma)),
        ("e-mod", [mu]) => -(&g * (&phi * s + &theta * (mu * s.abs()))),
        // Eq. 9: Θ̇ = -Γ Φ (eᵀ P B - ν Φᵀ Θ Bᵀ P Am⁻¹ B).
        ("ocm", [nu]) => -(&g * &phi) * (s - nu * phi.dot(&theta) * d.bt_p_aminv_b[(0, 0)]),
        other => panic!("no hand-derived Θ̇ for {other:?}"),
    };
    let gamma_dot = match c.gain.update {
        GainUpdate::Fixed => DMatrix::zeros(3, 3),
        // Eq. 12, and eq. 39 with the normalized update.
        GainUpdate::Covariance(Covariance {
            beta,
            eta,
            normalized_r,
        }) => {
            let gp = &gamma * &phi;
            &gamma * beta - (&gp * gp.transpose()) * (eta / normalized_r.map_or(1.0, phi_r))
        }
    };
    (theta_dot, gamma_dot)
}

#[test]
fn each_law_moves_theta_and_gamma_as_the_paper_writes_it() {
    // Euler steps: the state after a step is the state before plus dt times the right-hand
    // side there, so the difference of two samples is the derivative at the first.
    let dt = 1e-4;
    let config = SimConfig::new(3.0 * dt, dt, Integrator::Euler).unwrap();
    let model = Model::gtm_pitch(1.0);
    let covariance = |beta, normalized_r| {
        GainUpdate::Covariance(Covariance {
            beta,
            eta: 0.4,
            normalized_r,
        })
    };
    let gain = |update, normalization_r| Gain {
        update,
        normalization_r,
        ..Gain::fixed(3000.0)
    };
    let controllers = [
        (Law::new(&Mrac, &[]), gain(GainUpdate::Fixed, None)),
        (Law::new(&SigmaMod, &[0.3]), gain(GainUpdate::Fixed, None)),
        (Law::new(&EMod, &[1.5]), gain(GainUpdate::Fixed, None)),
        (Law::new(&Ocm, &[0.2]), gain(GainUpdate::Fixed, None)),
        (Law::new(&Ocm, &[0.2]), gain(covariance(0.0, None), None)),
        (Law::new(&Ocm, &[0.2]), gain(covariance(0.5, None), None)),
        (
            Law::new(&Ocm, &[0.2]),
            gain(covariance(0.5, Some(800.0)), None),
        ),
        (
            Law::new(&Ocm, &[0.2]),
            gain(GainUpdate::Fixed, Some(1000.0)),
        ),
        (
            Law::new(&Mrac, &[]),
            gain(covariance(0.2, None), Some(500.0)),
        ),
    ];
    for (law, gain) in controllers {
        let c = Controller { law, gain };
        let mut flight = Flight::new(model.clone(), c, 0.0, Command::step(0.1));
        flight.x0 = vec![0.03, -0.02, 0.05];
        for (path, (m, s)) in ["block", "one lane"].iter().zip(both(&flight, &config)) {
            assert_eq!(m.substeps_max, 1, "{c} {path}: one step a sample");
            let (before, after) = (&s[1], &s[2]);
            let (theta_dot, gamma_dot) = hand_derived(&model, &c, before);
            for i in 0..3 {
                let got = (after.theta[i] - before.theta[i]) / dt;
                close(
                    &format!("{c} {path} theta_dot[{i}]"),
                    got,
                    theta_dot[i],
                    1e-8,
                );
            }
            for (j, want) in gamma_dot.iter().enumerate() {
                let got = (after.gamma[j] - before.gamma[j]) / dt;
                // Γ̇ is compared at the scale of Γ: its entries are differences of numbers
                // near 3000.
                let tolerance = 1e-8 * want.abs().max(1.0);
                assert!(
                    (got - want).abs() <= tolerance,
                    "{c} {path} gamma_dot[{j}]: {got} but the paper's {want}"
                );
            }
        }
    }
}

#[test]
fn the_rate_limit_bounds_max_abs_du() {
    let config = SimConfig::new(10.0, 0.001, Integrator::Rk4).unwrap();
    for p in ["none", "ocm-cov"] {
        let mut flight = Flight::new(
            Model::gtm_pitch(1.0),
            preset(p).unwrap(),
            0.02,
            Command::step(0.2),
        );
        flight.actuator = Actuator {
            position_limit: None,
            rate_limit: Some(0.5),
        };
        for (path, (m, _)) in ["block", "one lane"].iter().zip(both(&flight, &config)) {
            assert!(
                m.max_abs_du_rad_s <= 0.5 * (1.0 + 1e-9),
                "{p} {path}: {} rad/s past the 0.5 rad/s limit",
                m.max_abs_du_rad_s
            );
            assert!(
                m.max_abs_du_rad_s >= 0.5 * (1.0 - 1e-9),
                "{p} {path}: the limit should bind on a 0.2 rad step, max {}",
                m.max_abs_du_rad_s
            );
        }
    }
}

#[test]
fn sensor_noise_is_shared_within_a_scenario_and_independent_across() {
    let text = r#"
[campaign]
name = "noise"
samples = 6
seed = 5
[sim]
duration_s = 5.0
[plant]
preset = "gtm-pitch"
[[controller]]
name = "a"
preset = "none"
[[controller]]
name = "b"
preset = "none"
[[controller]]
name = "c"
preset = "ocm-cov"
[noise]
std = [0.0005, 0.0005, 0.001]
[failure]
require_bounded = true
"#;
    let campaign = Campaign::from_toml("noise.toml", text).unwrap();
    let sampler = campaign.sampler().unwrap();
    let config = &campaign.sim;
    let mut seen = Vec::new();
    for i in 0..6 {
        let scenario = campaign.scenario(&sampler, i);
        let flights: Vec<Flight> = (0..3).map(|c| campaign.flight(&scenario, c)).collect();
        let noise = flights[0].noise.clone().expect("noise");
        for f in &flights {
            assert_eq!(f.noise.as_ref(), Some(&noise), "scenario {i}");
        }
        // Two controllers that are the same law see the same noise: the same run exactly.
        let bits = |f: &Flight| -> Vec<u64> {
            let m = measure(f, config, &mut ());
            RunMetrics::NAMES
                .iter()
                .map(|n| m.get(n).unwrap().to_bits())
                .collect()
        };
        assert_eq!(bits(&flights[0]), bits(&flights[1]), "scenario {i}");
        let a = measure(&flights[0], config, &mut ());
        seen.push((noise.seed, a.max_abs_q));
    }
    for (i, x) in seen.iter().enumerate() {
        for y in &seen[i + 1..] {
            assert_ne!(x.0, y.0, "noise seeds repeat across scenarios");
            assert_ne!(x.1, y.1, "two scenarios saw the same noise");
        }
    }
}

//! Reductions between the adaptive laws, checked on whole closed-loop runs of the paper's
//! aircraft with a 50 ms delay: each pair must fly the same trajectory, sample for sample.

use adaptmc::law::{Controller, Covariance, EMod, Gain, GainUpdate, Law, Ocm, SigmaMod, preset};
use adaptmc::metrics::measure;
use adaptmc::model::Model;
use adaptmc::sim::{
    Actuator, Command, Flight, Integrator, Observer, Sample, SensorNoise, SimConfig,
};
use proptest::prelude::*;

/// Every sample's state, Θ and Γ, flattened.
#[derive(Default)]
struct Record(Vec<f64>);

impl Observer for Record {
    fn observe(&mut self, s: &Sample<'_>) {
        self.0.extend([s.t, s.r]);
        self.0
            .extend(s.x.iter().chain(s.xm).chain(s.u).chain(s.theta));
        self.0.extend(s.gamma.iter().map(|g| g * s.gamma_scale));
    }
}

fn record(controller: Controller, seconds: f64) -> Vec<f64> {
    let flight = Flight::new(Model::gtm_pitch(1.0), controller, 0.05, Command::step(0.1));
    let config = SimConfig::new(seconds, 0.001, Integrator::Rk4).unwrap();
    let mut rec = Record::default();
    measure(&flight, &config, &mut rec);
    rec.0
}

#[test]
fn ocm_with_nu_zero_is_mrac() {
    let mrac = preset("mrac").unwrap();
    let ocm0 = Controller {
        law: Law::new(&Ocm, &[0.0]),
        ..mrac
    };
    let (a, b) = (record(mrac, 10.0), record(ocm0, 10.0));
    assert_eq!(a, b);
    // And ν > 0 really changes the run, so the comparison can fail.
    let ocm = Controller {
        law: Law::new(&Ocm, &[0.2]),
        ..mrac
    };
    assert_ne!(a, record(ocm, 10.0));
}

#[test]
fn covariance_with_beta_and_eta_zero_is_a_fixed_gain() {
    let fixed = preset("ocm").unwrap();
    let frozen = Controller {
        gain: Gain::covariance(3000.0, 0.0, 0.0),
        ..fixed
    };
    let (a, b) = (record(fixed, 10.0), record(frozen, 10.0));
    assert_eq!(a, b);
    let moving = Controller {
        gain: Gain::covariance(3000.0, 0.0, 0.4),
        ..fixed
    };
    assert_ne!(a, record(moving, 10.0));
}

#[test]
fn sigma_and_e_modification_with_zero_leakage_are_mrac() {
    let mrac = preset("mrac").unwrap();
    let a = record(mrac, 5.0);
    for law in [Law::new(&SigmaMod, &[0.0]), Law::new(&EMod, &[0.0])] {
        assert_eq!(a, record(Controller { law, ..mrac }, 5.0), "{law:?}");
    }
    assert_ne!(
        a,
        record(
            Controller {
                law: Law::new(&SigmaMod, &[0.1]),
                ..mrac
            },
            5.0
        )
    );
}

/// Checks at every sample that the gain the law uses is Γ / (1 + r ΦᵀΦ) (eq. 41).
struct NormalizationCheck {
    r: f64,
    worst: f64,
    smallest_scale: f64,
}

impl Observer for NormalizationCheck {
    fn observe(&mut self, s: &Sample<'_>) {
        let phi2: f64 = s.x.iter().map(|v| v * v).sum();
        let expected = 1.0 / (1.0 + self.r * phi2);
        self.worst = self.worst.max((s.gamma_scale - expected).abs());
        self.smallest_scale = self.smallest_scale.min(s.gamma_scale);
    }
}

#[test]
fn gain_normalization_divides_the_gain_by_one_plus_phi_r_phi() {
    let flight = Flight::new(
        Model::gtm_pitch(1.0),
        preset("ocm-norm").unwrap(),
        0.05,
        Command::step(0.1),
    );
    let config = SimConfig::new(10.0, 0.001, Integrator::Rk4).unwrap();
    let mut check = NormalizationCheck {
        r: 1000.0,
        worst: 0.0,
        smallest_scale: 1.0,
    };
    measure(&flight, &config, &mut check);
    assert!(check.worst < 1e-15, "{}", check.worst);
    assert!(
        check.smallest_scale < 0.2,
        "the normalization acted: {}",
        check.smallest_scale
    );
}

/// Largest Frobenius norm of Γ over a run.
struct MaxGammaNorm(f64);

impl Observer for MaxGammaNorm {
    fn observe(&mut self, s: &Sample<'_>) {
        let norm = s.gamma.iter().map(|g| g * g).sum::<f64>().sqrt();
        self.0 = self.0.max(norm);
    }
}

/// A covariance gain with forgetting factor β bounded by projection at R0.
fn projected(beta: f64, eta: f64, r0: f64) -> Controller {
    Controller {
        law: Law::new(&Ocm, &[0.2]),
        gain: Gain {
            update: GainUpdate::Covariance(Covariance {
                beta,
                eta,
                normalized_r: None,
            }),
            projection_r0: Some(r0),
            ..Gain::fixed(3000.0)
        },
    }
}

/// Whether two values of a metric agree to `rel` relative (NaN agrees with NaN).
fn agree(a: f64, b: f64, rel: f64) -> bool {
    (a.is_nan() && b.is_nan()) || (a - b).abs() <= rel * a.abs().max(b.abs()) + 1e-15
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]
    #[test]
    fn projection_keeps_gamma_within_r0(
        beta in 0.0f64..2.0,
        eta in 0.0f64..0.45,
        r0 in 5200.0f64..9000.0,
        delay_ms in 0.0f64..120.0,
        step in 0.02f64..0.3,
    ) {
        // Γ(0) = 3000 I has norm 5196; with β > 0 it grows toward R0 and must stop there.
        let flight = Flight::new(Model::gtm_pitch(1.0), projected(beta, eta, r0), delay_ms / 1e3, Command::step(step));
        let config = SimConfig::new(8.0, 0.002, Integrator::Rk4).unwrap();
        let mut max = MaxGammaNorm(0.0);
        measure(&flight, &config, &mut max);
        prop_assert!(max.0 <= r0 * (1.0 + 1e-12), "max |Gamma| {} > R0 {}", max.0, r0);
    }

    #[test]
    fn results_are_continuous_in_the_projection_bound(
        beta in 0.0f64..2.0,
        eta in 0.0f64..0.45,
        r0 in 5200.0f64..9000.0,
        delay_ms in 0.0f64..120.0,
        step in 0.02f64..0.3,
    ) {
        // R0 and R0 (1 + 1e-9) fly the same run to 1e-6 on every metric, and projection
        // never makes a number non-finite. A run that diverges ends at the step where ‖x‖
        // passes its bound, a discrete event, so only its outcome is compared.
        let config = SimConfig::new(20.0, 0.001, Integrator::Rk4).unwrap();
        let run = |r0: f64| {
            let flight = Flight::new(Model::gtm_pitch(1.0), projected(beta, eta, r0), delay_ms / 1e3, Command::step(step));
            measure(&flight, &config, &mut ())
        };
        let (a, b) = (run(r0), run(r0 * (1.0 + 1e-9)));
        prop_assert_ne!(a.outcome, adaptmc::metrics::Outcome::NonFinite);
        prop_assert_eq!(a.outcome, b.outcome);
        if a.t_end_s == config.duration_s {
            for name in adaptmc::metrics::RunMetrics::NAMES {
                let (x, y) = (a.get(name).unwrap(), b.get(name).unwrap());
                // A growth rate near 0 /s has no relative precision: it is compared to 1e-8 /s
                // as well, 200,000 times finer than the verdict's tolerance.
                let slack = if name.starts_with("growth_rate") { 1e-8 } else { 0.0 };
                prop_assert!(agree(x, y, 1e-6) || (x - y).abs() <= slack, "{}: {} vs {}", name, x, y);
            }
            // Matrices agree relative to their norm: an entry that is zero up to rounding
            // (an off-diagonal of Γ) has no relative precision of its own.
            for (u, v) in [(&a.theta_final, &b.theta_final), (&a.gamma_final, &b.gamma_final)] {
                let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt();
                for (x, y) in u.iter().zip(v.iter()) {
                    prop_assert!((x - y).abs() <= 1e-6 * norm + 1e-15, "theta or gamma: {} vs {}", x, y);
                }
            }
        }
    }
}

#[test]
fn projection_binds_when_the_gain_grows() {
    // Without projection β = 2 drives ‖Γ‖ far past 6000 in 8 s; with it Γ stops at R0.
    let grow = |projection_r0: Option<f64>| {
        let mut c = projected(2.0, 0.0, 1.0);
        c.gain.projection_r0 = projection_r0;
        c
    };
    let run = |c| {
        let flight = Flight::new(Model::gtm_pitch(1.0), c, 0.0, Command::step(0.1));
        let config = SimConfig::new(8.0, 0.002, Integrator::Rk4).unwrap();
        let mut max = MaxGammaNorm(0.0);
        measure(&flight, &config, &mut max);
        max.0
    };
    assert!(run(grow(None)) > 1e6);
    let bound = run(grow(Some(6000.0)));
    assert!(bound <= 6000.0 && bound > 5999.0, "{bound}");
}

#[test]
fn reset_restores_the_gain_when_the_error_grows() {
    let mut c = preset("ocm-cov").unwrap();
    c.gain.reset = Some(adaptmc::law::Reset {
        threshold: 0.005,
        gamma_c: Some(2000.0),
    });
    let flight = Flight::new(Model::gtm_pitch(1.0), c, 0.05, Command::step(0.1));
    let config = SimConfig::new(10.0, 0.001, Integrator::Rk4).unwrap();
    let flown = measure(&flight, &config, &mut ());
    assert!(flown.resets >= 1, "{flown:?}");
}

#[test]
fn theorem_bound_is_null_with_noise_or_actuator_limits() {
    let flight = || {
        Flight::new(
            Model::gtm_pitch(1.0),
            preset("ocm-cov").unwrap(),
            0.0,
            Command::step(0.1),
        )
    };
    let config = SimConfig::new(10.0, 0.001, Integrator::Rk4).unwrap();
    let clean = measure(&flight(), &config, &mut ());
    assert!(clean.rho_bound.is_finite() && clean.rho_bound_note.is_none());
    let mut noisy = flight();
    noisy.noise = Some(SensorNoise {
        std: vec![0.0005, 0.0005, 0.001],
        seed: 1,
    });
    let mut limited = flight();
    limited.actuator = Actuator {
        position_limit: Some(0.35),
        rate_limit: None,
    };
    for (f, why) in [(noisy, "sensor noise"), (limited, "actuator limits")] {
        let m = measure(&f, &config, &mut ());
        assert!(m.rho_bound.is_nan(), "{why}");
        assert_eq!(m.rho_bound_note, Some(why));
    }
}

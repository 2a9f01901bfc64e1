//! A law defined here and nowhere in the library flies in the batched kernel, through the
//! same entry points as the paper's laws, without a line of the kernel changed: σ- and
//! e-modification's leakages at once, c = σ + μ ‖eᵀ P B‖.

use adaptmc::law::{
    AdaptiveLaw, Controller, EMod, Gain, Law, Param, Real, Rule, SigmaMod, Tracking,
};
use adaptmc::margin::{Search, search};
use adaptmc::metrics::{RunMetrics, measure, measure_all, measure_scalar};
use adaptmc::model::Model;
use adaptmc::sim::{Command, Flight, Integrator, SimConfig};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::kernel::differences;

/// Θ̇ = -Γ (Φ eᵀ P B + (σ + μ ‖eᵀ P B‖) Θ).
struct SigmaEMod;

impl AdaptiveLaw for SigmaEMod {
    const NAME: &'static str = "sigma-e-mod";
    const ABOUT: &'static str = "σ- and e-modification together (a test's law)";
    const PARAMS: &'static [Param] = &[
        Param {
            name: "sigma",
            help: "Constant leakage σ",
            default: None,
            rule: Rule::NonNegative,
        },
        Param {
            name: "mu",
            help: "Error-scaled leakage μ",
            default: None,
            rule: Rule::NonNegative,
        },
    ];
    const LEAKS: bool = true;

    fn leakage<T: Real>(p: &[T], at: &impl Tracking<T>) -> T {
        p[0] + p[1] * at.s_norm()
    }
}

fn flight(law: Law, gain: Gain, delay_s: f64) -> Flight {
    let controller = Controller { law, gain };
    Flight::new(
        Model::gtm_pitch(1.0),
        controller,
        delay_s,
        Command::step(0.1),
    )
}

/// Every metric, bit for bit.
fn identical(a: &RunMetrics, b: &RunMetrics) -> bool {
    a.outcome == b.outcome
        && RunMetrics::NAMES
            .iter()
            .all(|n| a.get(n).unwrap().to_bits() == b.get(n).unwrap().to_bits())
        && a.theta_final == b.theta_final
        && a.gamma_final == b.gamma_final
}

#[test]
fn a_law_defined_in_a_test_flies_in_the_kernel_as_in_the_oracle() {
    let config = SimConfig::new(10.0, 0.001, Integrator::Rk4).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let flights: Vec<Flight> = (0..64)
        .map(|i| {
            let law = Law::new(
                &SigmaEMod,
                &[0.5 * rng.random::<f64>(), 2.0 * rng.random::<f64>()],
            );
            let gain = if i % 2 == 0 {
                Gain::fixed(500.0 + 4000.0 * rng.random::<f64>())
            } else {
                Gain::covariance(3000.0, 0.0, 0.4)
            };
            flight(law, gain, 0.1 * rng.random::<f64>())
        })
        .collect();
    let model = Model::gtm_pitch(1.0);
    for f in &flights {
        f.controller.validate(&model).unwrap();
    }
    let kernel = measure_all(&flights, &config);
    for (f, k) in flights.iter().zip(&kernel) {
        let oracle = measure_scalar(f, &config, &mut ());
        let d = differences(&oracle, k, 1e-9);
        assert!(d.is_empty(), "{}: {}", f.controller, d.join("; "));
    }
    // Θ moved under it in every run.
    assert!(
        kernel
            .iter()
            .all(|m| m.theta_final.iter().any(|t| *t != 0.0))
    );
}

#[test]
fn a_law_defined_in_a_test_is_the_library_laws_it_generalizes() {
    let config = SimConfig::new(10.0, 0.001, Integrator::Rk4).unwrap();
    let gain = Gain::covariance(3000.0, 0.0, 0.4);
    let pairs = [
        (
            Law::new(&SigmaEMod, &[0.2, 0.0]),
            Law::new(&SigmaMod, &[0.2]),
        ),
        (Law::new(&SigmaEMod, &[0.0, 1.5]), Law::new(&EMod, &[1.5])),
    ];
    for (ours, theirs) in pairs {
        let (a, b) = (flight(ours, gain, 0.02), flight(theirs, gain, 0.02));
        // The kernel (a campaign's blocks and one run) and the oracle, each bit for bit.
        let batched = measure_all(&[a.clone(), b.clone()], &config);
        assert!(identical(&batched[0], &batched[1]), "{ours} vs {theirs}");
        assert!(identical(&measure(&a, &config, &mut ()), &batched[1]));
        let (sa, sb) = (
            measure_scalar(&a, &config, &mut ()),
            measure_scalar(&b, &config, &mut ()),
        );
        assert!(identical(&sa, &sb), "{ours} vs {theirs} (scalar)");
        // And the kernel flies what the oracle flies (bit for bit in their samples, see
        // tests/it/kernel.rs).
        let d = differences(&sa, &batched[0], 1e-9);
        assert!(d.is_empty(), "{ours}: {}", d.join("; "));
    }
    // The margin search flies it too.
    let settings = Search {
        max_s: 0.7,
        grid_s: 0.02,
        resolution_s: 0.005,
    };
    let fixed = Gain::fixed(3000.0);
    let (ours, theirs) = (
        flight(Law::new(&SigmaEMod, &[0.2, 0.0]), fixed, 0.0),
        flight(Law::new(&SigmaMod, &[0.2]), fixed, 0.0),
    );
    let (a, b) = (
        search(&ours, &config, &settings),
        search(&theirs, &config, &settings),
    );
    assert_eq!(a.margin_s.to_bits(), b.margin_s.to_bits());
    assert!(a.margin_s > 0.0 && !a.censored, "{:?}", a.margin_s);
    // And μ > 0 is a different law, so the comparisons above could fail.
    let both = flight(Law::new(&SigmaEMod, &[0.2, 1.5]), gain, 0.02);
    let sigma = flight(Law::new(&SigmaMod, &[0.2]), gain, 0.02);
    let m = measure_all(&[both, sigma], &config);
    assert!(!identical(&m[0], &m[1]));
}

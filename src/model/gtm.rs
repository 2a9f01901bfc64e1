//! The paper's aircraft (Section 4): the generic transport model's pitch axis at Mach 0.8 and
//! 30,000 ft, with the nominal design placed from the handling qualities (ζ, ωn).

use nalgebra::DMatrix;

use super::{Basis, Design, Model, ModelError, Plant};

/// Name of the preset in the CLI and in campaign files.
pub const GTM_PITCH: &str = "gtm-pitch";

/// The paper's reference-model damping ratio and natural frequency (rad/s).
pub const ZETA: f64 = 0.85;
pub const OMEGA_N: f64 = 1.5;

/// The pitch-axis plant with the paper's uncertainty Θ* scaled by `theta_star_scale`.
///
/// State x = [α, θ, q] (rad, rad, rad/s), input u = δe (rad), Φ(x) = x.
pub fn gtm_pitch(theta_star_scale: f64) -> Plant {
    let a = DMatrix::from_row_slice(
        3,
        3,
        &[-0.7018, 0.0, 0.9761, 0.0, 0.0, 1.0, -2.6923, 0.0, -0.7322],
    );
    let b = DMatrix::from_column_slice(3, 1, &[-0.0573, 0.0, -3.5352]);
    let theta_star = DMatrix::from_column_slice(3, 1, &[0.4, 0.0, -0.3071]) * theta_star_scale;
    let mut plant = Plant::new(a, b, theta_star, Basis::State).expect("the preset is consistent");
    plant.state_names = ["alpha", "theta", "q"].map(String::from).to_vec();
    plant.tracked = 1;
    plant.rate = 2;
    plant
}

/// The nominal design of Section 4: Kx = [a31, ωn², 2ζωn + a33] / b3 and kr = ωn² / b3 make the
/// pitch attitude follow θ̈m + 2ζωn θ̇m + ωn² θm = ωn² r; Q = I.
pub fn gtm_pitch_design(plant: &Plant, zeta: f64, omega_n: f64) -> Result<Design, ModelError> {
    if !(zeta.is_finite() && zeta > 0.0 && omega_n.is_finite() && omega_n > 0.0) {
        return Err(ModelError::Invalid(format!(
            "the pitch design needs zeta > 0 and omega_n > 0, got zeta = {zeta}, omega_n = {omega_n}"
        )));
    }
    if plant.n() != 3 || plant.p() != 1 {
        return Err(ModelError::Shape(
            "the pitch design needs the 3-state, 1-input pitch plant [alpha, theta, q]".into(),
        ));
    }
    let (a31, a33, b3) = (plant.a[(2, 0)], plant.a[(2, 2)], plant.b[(2, 0)]);
    let w2 = omega_n * omega_n;
    let kx = DMatrix::from_row_slice(
        1,
        3,
        &[a31 / b3, w2 / b3, (2.0 * zeta * omega_n + a33) / b3],
    );
    let kr = DMatrix::from_element(1, 1, w2 / b3);
    Design::new(plant, kx, kr, DMatrix::identity(3, 3))
}

impl Model {
    /// The paper's aircraft and design, with Θ* scaled by `theta_star_scale`.
    pub fn gtm_pitch(theta_star_scale: f64) -> Model {
        let plant = gtm_pitch(theta_star_scale);
        let design = gtm_pitch_design(&plant, ZETA, OMEGA_N).expect("the paper's design is valid");
        Model { plant, design }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::lyapunov_residual;

    fn assert_close(actual: &DMatrix<f64>, expected: &[f64], tol: f64) {
        let actual: Vec<f64> = actual.transpose().iter().copied().collect(); // row-major
        assert_eq!(actual.len(), expected.len());
        for (a, e) in actual.iter().zip(expected) {
            assert!((a - e).abs() < tol, "{actual:?} != {expected:?}");
        }
    }

    #[test]
    fn design_constants_match_the_paper_to_four_decimals() {
        let d = Model::gtm_pitch(1.0).design;
        assert_close(&d.kx, &[0.7616, -0.6365, -0.5142], 5e-5);
        assert_close(&d.kr, &[-0.6365], 5e-5);
        assert_close(
            &d.am,
            &[-0.6582, -0.0365, 0.9466, 0.0, 0.0, 1.0, 0.0, -2.25, -2.55],
            5e-5,
        );
        assert_close(&d.bm, &[0.0365, 0.0, 2.25], 5e-5);
        assert!((d.bt_aminvt_q_aminv_b[(0, 0)] - 2.4687).abs() < 5e-5);
        assert!((d.lambda_min_c() - 2.4687).abs() < 5e-5);
    }

    #[test]
    fn lyapunov_solution_of_the_reference_model() {
        let d = Model::gtm_pitch(1.0).design;
        assert!(lyapunov_residual(&d.am, &d.q, &d.p) < 1e-10);
        assert_close(
            &d.p,
            &[
                0.75969, -0.39137, 0.10217, -0.39137, 1.68525, 0.22857, 0.10217, 0.22857, 0.32364,
            ],
            5e-5,
        );
        assert!((d.bt_p_aminv_b[(0, 0)] + 1.23433).abs() < 5e-5);
    }

    #[test]
    fn reference_model_eigenvalues_match_the_paper() {
        let d = Model::gtm_pitch(1.0).design;
        let mut eig: Vec<_> = d.am.complex_eigenvalues().iter().copied().collect();
        eig.sort_by(|a, b| a.im.partial_cmp(&b.im).unwrap());
        assert!((eig[0].re + 1.2750).abs() < 5e-5 && (eig[0].im + 0.7902).abs() < 5e-5);
        assert!((eig[1].re + 0.6582).abs() < 5e-5 && eig[1].im.abs() < 1e-9);
    }

    #[test]
    fn reference_bandwidth_is_the_second_order_formula() {
        // θm / r = ωn² / (s² + 2ζωn s + ωn²): -3 dB at ωn sqrt(1 - 2ζ² + sqrt(4ζ⁴ - 4ζ² + 2)).
        let (z, w) = (ZETA, OMEGA_N);
        let expected =
            w * (1.0 - 2.0 * z * z + (4.0 * z.powi(4) - 4.0 * z * z + 2.0).sqrt()).sqrt();
        let bw = Model::gtm_pitch(1.0).design.reference_bandwidth_rad_s;
        assert!((bw - expected).abs() < 1e-9, "{bw} vs {expected}");
    }

    #[test]
    fn uncertainty_gives_the_stated_short_period_damping() {
        // The paper: Θ* makes the short-period damping 0.095; nominal 0.405.
        let damping = |scale: f64| {
            let plant = gtm_pitch(scale);
            let a = plant.uncertain_a();
            let sp = DMatrix::from_row_slice(2, 2, &[a[(0, 0)], a[(0, 2)], a[(2, 0)], a[(2, 2)]]);
            let z = sp.complex_eigenvalues()[0];
            -z.re / z.norm()
        };
        assert!((damping(0.0) - 0.405).abs() < 5e-4, "{}", damping(0.0));
        assert!((damping(1.0) - 0.095).abs() < 5e-4, "{}", damping(1.0));
    }
}

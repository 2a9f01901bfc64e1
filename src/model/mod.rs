//! The plant with matched uncertainty, its reference model and nominal design (Section 2 of the
//! paper), and the paper's aircraft as a preset.
//!
//! Plant: ẋ = A x + B [u(t - td) + Θ*ᵀ Φ(x)], reference model ẋm = Am xm + Bm r, nominal
//! control u = -Kx x + Kr r - Θᵀ Φ(x) with Am = A - B Kx and Bm = B Kr (eqs. 1 to 7).

mod gtm;
mod lyapunov;

pub use gtm::{GTM_PITCH, OMEGA_N, ZETA, gtm_pitch, gtm_pitch_design};
pub use lyapunov::{lyapunov, max_real_eigenvalue, residual as lyapunov_residual};

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

/// Errors in building a model: shapes that do not fit, unstable designs, singular matrices.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    #[error("matrix shapes do not fit: {0}")]
    Shape(String),
    #[error(
        "the reference model Am = A - B Kx is not Hurwitz (an eigenvalue has real part {0:.4}); \
         choose Kx so that every closed-loop eigenvalue is in the left half-plane"
    )]
    NotHurwitz(f64),
    #[error("{0} is singular")]
    Singular(String),
    #[error("{0}")]
    Invalid(String),
}

/// The basis Φ(x) of the matched uncertainty Θ*ᵀ Φ(x) and of the adaptive law.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Basis {
    /// Φ(x) = x.
    #[default]
    State,
    /// Φ(x) = [x; 1]: the state and a bias input (the flight test's "onMRAC+").
    StateBias,
}

impl Basis {
    /// Length m of Φ(x) for n states.
    pub fn len(self, n: usize) -> usize {
        match self {
            Basis::State => n,
            Basis::StateBias => n + 1,
        }
    }

    /// Writes Φ(x) into `out` (of length `self.len(x.len())`).
    pub fn eval(self, x: &[f64], out: &mut [f64]) {
        out[..x.len()].copy_from_slice(x);
        if self == Basis::StateBias {
            out[x.len()] = 1.0;
        }
    }
}

/// The uncertain plant ẋ = A x + B [u + Θ*ᵀ Φ(x)].
#[derive(Clone, Debug, PartialEq)]
pub struct Plant {
    /// Known state matrix A (n × n).
    pub a: DMatrix<f64>,
    /// Known input matrix B (n × p).
    pub b: DMatrix<f64>,
    /// True uncertainty Θ* (m × p), unknown to the controller.
    pub theta_star: DMatrix<f64>,
    pub basis: Basis,
    /// One name a state, used in traces (`alpha`, `theta`, `q` for the aircraft).
    pub state_names: Vec<String>,
    /// Index of the state the command asks to track (pitch attitude θ for the aircraft).
    pub tracked: usize,
    /// Index of the rate state whose oscillation the paper is concerned with (pitch rate q).
    pub rate: usize,
}

impl Plant {
    /// Builds a plant, checking shapes and indices.
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        theta_star: DMatrix<f64>,
        basis: Basis,
    ) -> Result<Self, ModelError> {
        let n = a.nrows();
        if !a.is_square() || n == 0 {
            return Err(ModelError::Shape(format!(
                "A must be square and non-empty, got {}x{}",
                a.nrows(),
                a.ncols()
            )));
        }
        if b.nrows() != n || b.ncols() == 0 {
            return Err(ModelError::Shape(format!(
                "B must have one row a state (n = {n}) and at least one column, got {}x{}",
                b.nrows(),
                b.ncols()
            )));
        }
        let m = basis.len(n);
        if theta_star.shape() != (m, b.ncols()) {
            return Err(ModelError::Shape(format!(
                "theta_star must be m x p = {m}x{} for this basis, got {}x{}",
                b.ncols(),
                theta_star.nrows(),
                theta_star.ncols()
            )));
        }
        check_finite("A", &a)?;
        check_finite("B", &b)?;
        check_finite("theta_star", &theta_star)?;
        Ok(Plant {
            a,
            b,
            theta_star,
            basis,
            state_names: (0..n).map(|i| format!("x{i}")).collect(),
            tracked: 0,
            rate: n - 1,
        })
    }

    pub fn n(&self) -> usize {
        self.a.nrows()
    }

    pub fn p(&self) -> usize {
        self.b.ncols()
    }

    pub fn m(&self) -> usize {
        self.basis.len(self.n())
    }

    /// The state matrix seen by a controller that ignores the uncertainty: A + B Θ*ᵀ restricted
    /// to the state part of Φ (a bias term is an input disturbance and does not change A).
    pub fn uncertain_a(&self) -> DMatrix<f64> {
        let n = self.n();
        &self.a + &self.b * self.theta_star.rows(0, n).transpose()
    }
}

/// The nominal design: feedback gains, reference model, and the Lyapunov matrix with the
/// constants the adaptive laws use.
#[derive(Clone, Debug, PartialEq)]
pub struct Design {
    /// State feedback gain Kx (p × n).
    pub kx: DMatrix<f64>,
    /// Command gain Kr (p × p).
    pub kr: DMatrix<f64>,
    /// Am = A - B Kx.
    pub am: DMatrix<f64>,
    /// Bm = B Kr.
    pub bm: DMatrix<f64>,
    /// Q of the Lyapunov equation (10).
    pub q: DMatrix<f64>,
    /// P solving P Am + Amᵀ P = -Q.
    pub p: DMatrix<f64>,
    /// P B (n × p): the adaptive laws' error weighting eᵀ P B.
    pub pb: DMatrix<f64>,
    /// Bᵀ P Am⁻¹ B (p × p): the optimal control modification's weighting (eq. 9).
    pub bt_p_aminv_b: DMatrix<f64>,
    /// Bᵀ Am⁻ᵀ Q Am⁻¹ B (p × p): appears in Theorem 1's condition on η.
    pub bt_aminvt_q_aminv_b: DMatrix<f64>,
    /// The reference model's bandwidth from the first command to the tracked state (rad/s).
    pub reference_bandwidth_rad_s: f64,
}

impl Design {
    /// Completes a design from the plant and the gains Kx, Kr, solving the Lyapunov equation
    /// with the given Q.
    pub fn new(
        plant: &Plant,
        kx: DMatrix<f64>,
        kr: DMatrix<f64>,
        q: DMatrix<f64>,
    ) -> Result<Self, ModelError> {
        let (n, p) = (plant.n(), plant.p());
        if kx.shape() != (p, n) || kr.shape() != (p, p) || q.shape() != (n, n) {
            return Err(ModelError::Shape(format!(
                "Kx must be {p}x{n}, Kr {p}x{p} and Q {n}x{n}; got {}x{}, {}x{} and {}x{}",
                kx.nrows(),
                kx.ncols(),
                kr.nrows(),
                kr.ncols(),
                q.nrows(),
                q.ncols()
            )));
        }
        check_finite("Kx", &kx)?;
        check_finite("Kr", &kr)?;
        check_finite("Q", &q)?;
        if (&q - q.transpose()).norm() > 1e-12 * q.norm().max(1.0)
            || q.clone().symmetric_eigenvalues().min() <= 0.0
        {
            return Err(ModelError::Invalid(
                "Q must be symmetric positive definite (the identity is the usual choice)".into(),
            ));
        }
        let b = &plant.b;
        let am = &plant.a - b * &kx;
        let bm = b * &kr;
        let p_lyap = lyapunov(&am, &q)?;
        let am_inv = am
            .clone()
            .try_inverse()
            .ok_or_else(|| ModelError::Singular("Am".into()))?;
        let pb = &p_lyap * b;
        let bt_p_aminv_b = b.transpose() * &p_lyap * &am_inv * b;
        let aminv_b = &am_inv * b;
        let bt_aminvt_q_aminv_b = aminv_b.transpose() * &q * &aminv_b;
        let reference_bandwidth_rad_s = bandwidth(&am, &bm, plant.tracked);
        Ok(Design {
            kx,
            kr,
            am,
            bm,
            q,
            p: p_lyap,
            pb,
            bt_p_aminv_b,
            bt_aminvt_q_aminv_b,
            reference_bandwidth_rad_s,
        })
    }

    /// λmin(Bᵀ Am⁻ᵀ Q Am⁻¹ B): Theorem 1 needs η < ν times this.
    pub fn lambda_min_c(&self) -> f64 {
        self.bt_aminvt_q_aminv_b
            .clone()
            .symmetric_eigenvalues()
            .min()
    }
}

/// The -3 dB bandwidth of the reference model from its first input to state `tracked`: the
/// lowest frequency where |G(jω)| falls below |G(0)| / √2. Where that is not defined (no static
/// gain, or no roll-off in range) it is the largest eigenvalue magnitude of Am.
fn bandwidth(am: &DMatrix<f64>, bm: &DMatrix<f64>, tracked: usize) -> f64 {
    use nalgebra::Complex;
    let n = am.nrows();
    let gain = |w: f64| {
        let si_a = DMatrix::from_diagonal_element(n, n, Complex::new(0.0, w))
            - am.map(|v| Complex::new(v, 0.0));
        let b = bm.column(0).map(|v| Complex::new(v, 0.0));
        si_a.lu().solve(&b).map_or(f64::NAN, |x| x[tracked].norm())
    };
    let fallback = || {
        am.clone()
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max)
    };
    let g0 = gain(0.0);
    if !(g0.is_finite() && g0 > 0.0) {
        return fallback();
    }
    let target = g0 / std::f64::consts::SQRT_2;
    let (mut lo, mut w) = (0.0, 1e-4);
    while w < 1e5 {
        if gain(w) < target {
            let mut hi = w;
            for _ in 0..100 {
                let mid = 0.5 * (lo + hi);
                if gain(mid) < target {
                    hi = mid;
                } else {
                    lo = mid;
                }
            }
            return 0.5 * (lo + hi);
        }
        lo = w;
        w *= 1.05;
    }
    fallback()
}

/// A plant with its nominal design: everything a closed loop needs besides the law.
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    pub plant: Plant,
    pub design: Design,
}

fn check_finite(name: &str, m: &DMatrix<f64>) -> Result<(), ModelError> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(ModelError::Invalid(format!(
            "{name} has a NaN or infinite entry; every entry must be a finite number"
        )))
    }
}

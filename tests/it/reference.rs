//! A plain, independent reference for the closed loop, and adaptmc checked against it.
//!
//! `src/sim` flies the loop in one implementation (the SIMD kernel; the scalar path is the same
//! code at one lane), so agreement between its paths proves little about the equations. This
//! module flies the same flights again from the paper's equations, written out here in plain
//! `f64` with nalgebra's dense matrices, and compares every metric of [`RunMetrics`]:
//!
//! - plant (eqs. 1, 2): ẋ = A x + B [u(t - td) + Θ*ᵀ Φ(x)], Φ = x or [x; 1];
//! - reference model (5): ẋm = Am xm + Bm r, Am = A - B Kx, Bm = B Kr (6, 7), r on input 1;
//! - control (3, 4): u = -Kx x̂ + Kr r - Θᵀ Φ(x̂) of the measured state x̂ = x + v, through
//!   the actuator (rate limit, then position limit) into the input delay;
//! - laws, all Θ̇ = -Γn (Φ gᵀ + c Θ): MRAC g = Bᵀ P e; σ-modification c = σ;
//!   e-modification c = μ ‖Bᵀ P e‖; OCM (9) g = Bᵀ P e - ν Wᵀ Θᵀ Φ, W = Bᵀ P Am⁻¹ B;
//!   with P from the Lyapunov equation (10) solved here again;
//! - gains: Γn = Γ / (1 + Φᵀ R Φ) (41, 42) or Γ; covariance Γ̇ = β Γ - η Γ Φ Φᵀ Γ (12),
//!   normalized by 1 + Φᵀ R Φ (39); projection (38); reset (40);
//! - the twin (a second copy of the loop a tiny distance away, whose growth the verdict fits),
//!   the stiffness estimate that splits a step into sub-steps, the stops, and the metrics.
//!
//! **Why it is independent.** It uses adaptmc's public data types as inputs only (`Flight`,
//! `SimConfig`, `Model`, `Controller` and the law's parameter accessors) and, as the one
//! shared piece, the public [`Verdict`] to turn its own twin growth and errors into findings
//! (the verdict's own rules are tested in `verdict.rs`). Everything else is derived again
//! here: the command signals, the delay line, the Lyapunov solve (and `Design`'s constants
//! are checked against it), the right-hand side, RK4 and Euler, projection, reset, the twin,
//! the noise draws, the high-pass index and eq. 13. It is written as the paper writes it
//! (matrix products, `Γ Φ Φᵀ Γ`, no fused multiply-adds, a whole state per RK4 stage) and not
//! in the kernel's order of operations, so the two agree to rounding, not to the bit. Where
//! src's conventions are not in the paper (the twin's distance and band, the stiffness
//! estimate, projection's sub-step rule), they were read from its docs and restated below.
//!
//! **What "agree" means.** Every metric to 1e-9 relative, Θ and Γ entry by entry against
//! their matrix's size, and the outcome equal. Two things are decided by rounding in src
//! itself, and are compared for what they are:
//!
//! - the twin's growth: the twin is about 1e-7 from a state of size 0.1, so each copy's
//!   rounding (1e-17) is 1e-10 of the distance, and more as the distance decays by up to 1e6
//!   before it is rescaled; the fitted growth rate and its standard error carry that rounding
//!   (up to 1e-4 /s on strongly stable runs). They are compared to 1e-9 relative plus the
//!   twin's rounding floor, computed per flight from the distances the reference saw (see
//!   [`twin_floor`]); a wrong twin (metric, band, injection, following the loop's decisions)
//!   moves them by orders more;
//! - projection on its bound: Γ scaled back onto ‖Γ‖ = R0 starts its next sub-step a rounding
//!   error inside or outside, and the fraction of a sub-step src lets the covariance update
//!   run depends on which (see [`src_projection_on_its_bound_is_decided_by_rounding`]). The
//!   reference notes the first such sub-step of a run; that run is compared sample by sample
//!   (x, xm, u, Θ, Γ) up to it.
//!
//! **The tests.** [`adaptmc_flies_what_the_reference_flies`]: 386 flights on random plants
//! (2 to 6 states, 1 or 2 inputs, with and without a bias) and the paper's aircraft, every law,
//! gain adjustment and command, with delays, actuator limits, noise, resets, uncertainty onsets
//! and changes, four integrator settings, and every outcome. On the paper's aircraft: the
//! analytic delay margins (563.8 ms without adaptation, OCM's Γ → ∞ limit 81.1 ms beside Table
//! 1's OCM row) from the reference's frequency response, and the reference's own twin finding
//! both margins by simulation.

use adaptmc::law::{
    Controller, Covariance, EMod, Gain, GainUpdate, Law, Mrac, NoAdaptation, Ocm, Reset, SigmaMod,
};
use adaptmc::metrics::verdict::{
    Adaptation, BOUND_T, BOUNDED_GROWTH, DECISIVE_GROWTH, GROWTH_TOL_PER_BANDWIDTH, Point,
    SIGNIFICANCE_T, Stability, Verdict,
};
use adaptmc::metrics::{Outcome, RunMetrics, measure_all};
use adaptmc::model::{Basis, Design, Model, Plant};
use adaptmc::sim::{
    Actuator, Command, Flight, Integrator, SensorNoise, SimConfig, UncertaintyChange,
};
use nalgebra::{Complex, DMatrix, DVector};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;

type Vector = DVector<f64>;
type Matrix = DMatrix<f64>;

// The conventions of src/sim that the paper does not fix, restated (src/sim/kernel/ and
// metrics/mod.rs).

/// The twin starts this far from the loop, relative to the flight's size.
const TWIN_DISTANCE: f64 = 1e-6;
/// The twin is rescaled to its starting distance when its distance leaves this band.
const TWIN_BAND: (f64, f64) = (1e-6, 1e3);
/// A step is split when dt |λ| passes this fraction of the integrator's stability limit.
const STIFFNESS_SAFETY: f64 = 0.9;
/// Largest h |λ| on the negative real axis for which RK4 and Euler are stable.
const RK4_LIMIT: f64 = 2.785;
const EULER_LIMIT: f64 = 2.0;
/// Delays within this fraction of a step of a whole number of steps are that number.
const DELAY_SNAP: f64 = 1e-9;
/// Oscillations of e below this fraction of max ‖xm‖ are not measured.
const GROWTH_FLOOR: f64 = 1e-6;
/// ‖Γ‖² within this fraction of R0² is on projection's bound to rounding: Γ scaled back onto
/// the bound lands a few units of the last place inside or outside it.
const ON_BOUND: f64 = 64.0 * f64::EPSILON;
/// How many roundings of a state the twin's distance carries, at most (see [`twin_floor`]).
const ACCUMULATION: f64 = 1e3;

// ---------------------------------------------------------------------------------------------
// Linear algebra, plainly.

/// P with P Am + Amᵀ P = -Q (eq. 10), from its Kronecker form
/// (I ⊗ Amᵀ + Amᵀ ⊗ I) vec P = -vec Q.
fn lyapunov(am: &Matrix, q: &Matrix) -> Matrix {
    let n = am.nrows();
    let eye = Matrix::identity(n, n);
    let kron = eye.kronecker(&am.transpose()) + am.transpose().kronecker(&eye);
    let rhs = -Vector::from_column_slice(q.as_slice());
    let vec_p = kron.lu().solve(&rhs).expect("Am is Hurwitz");
    let p = Matrix::from_column_slice(n, n, vec_p.as_slice());
    (&p + p.transpose()) * 0.5
}

fn spectral_radius(m: &Matrix) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

fn max_real_part(m: &Matrix) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

fn lambda_min(m: &Matrix) -> f64 {
    m.symmetric_eigenvalues().min()
}

/// (jω I - A)⁻¹ B.
fn frequency_response(a: &Matrix, b: &Matrix, w: f64) -> DMatrix<Complex<f64>> {
    let n = a.nrows();
    let jw_a = DMatrix::from_fn(n, n, |i, j| {
        let jw = if i == j { w } else { 0.0 };
        Complex::new(-a[(i, j)], jw)
    });
    let b = b.map(|v| Complex::new(v, 0.0));
    jw_a.lu().solve(&b).expect("jω is not an eigenvalue of A")
}

/// Where a model's `Design` differs from the reference's own: Am = A - B Kx, Bm = B Kr, P of
/// eq. 10, P B, W = Bᵀ P Am⁻¹ B and Bᵀ Am⁻ᵀ Q Am⁻¹ B (each to 1e-9 of its size), and the
/// reference bandwidth, where |G(jω)| from r to the tracked state is |G(0)| / √2.
fn design_differences(model: &Model) -> Vec<String> {
    let (plant, d) = (&model.plant, &model.design);
    let b = &plant.b;
    let am = &plant.a - b * &d.kx;
    let p = lyapunov(&am, &d.q);
    let am_inv_b = am.clone().try_inverse().expect("Am is Hurwitz") * b;
    let want = [
        ("Am", &d.am, am.clone()),
        ("Bm", &d.bm, b * &d.kr),
        ("P", &d.p, p.clone()),
        ("PB", &d.pb, &p * b),
        ("W", &d.bt_p_aminv_b, b.transpose() * &p * &am_inv_b),
        (
            "C",
            &d.bt_aminvt_q_aminv_b,
            am_inv_b.transpose() * &d.q * &am_inv_b,
        ),
    ];
    let mut out: Vec<String> = want
        .iter()
        .filter(|(_, got, want)| (*got - want).amax() > 1e-9 * want.amax())
        .map(|(name, got, want)| format!("{name} {got} vs {want}"))
        .collect();
    let bm0 = (b * &d.kr).columns(0, 1).into_owned();
    let gain = |w: f64| frequency_response(&am, &bm0, w)[(plant.tracked, 0)].norm();
    let (g0, bandwidth) = (gain(0.0), d.reference_bandwidth_rad_s);
    if (gain(bandwidth) - g0 / std::f64::consts::SQRT_2).abs() > 1e-6 * g0 {
        out.push(format!(
            "|G| at the bandwidth {bandwidth} is {} of |G(0)|",
            gain(bandwidth) / g0
        ));
    }
    out
}

// ---------------------------------------------------------------------------------------------
// The command r(t), the law and the gain, read from the flight's public fields.

fn command_at(c: &Command, t: f64) -> f64 {
    use std::f64::consts::TAU;
    match c {
        Command::Step { amplitude, start_s } => {
            if t >= *start_s {
                *amplitude
            } else {
                0.0
            }
        }
        Command::Doublet {
            amplitude,
            start_s,
            width_s,
        } => {
            let tau = t - start_s;
            if tau < 0.0 || tau >= 2.0 * width_s {
                0.0
            } else if tau < *width_s {
                *amplitude
            } else {
                -amplitude
            }
        }
        Command::Square {
            amplitude,
            start_s,
            period_s,
        } => {
            let tau = t - start_s;
            if tau < 0.0 {
                0.0
            } else if (tau / period_s).fract() < 0.5 {
                *amplitude
            } else {
                -amplitude
            }
        }
        Command::Sine {
            amplitude,
            start_s,
            frequency_hz,
        } => {
            let tau = t - start_s;
            if tau < 0.0 {
                0.0
            } else {
                amplitude * (TAU * frequency_hz * tau).sin()
            }
        }
        Command::Chirp {
            amplitude,
            start_s,
            f0_hz,
            f1_hz,
            sweep_s,
        } => {
            // The phase of a linear sweep: ∫ f(τ) dτ with f from f0 to f1 over the sweep.
            let tau = t - start_s;
            if tau < 0.0 || tau > *sweep_s {
                0.0
            } else {
                let phase = f0_hz * tau + 0.5 * (f1_hz - f0_hz) * tau * tau / sweep_s;
                amplitude * (TAU * phase).sin()
            }
        }
        Command::Holds(holds) => holds
            .iter()
            .rev()
            .find(|(from, _)| *from <= t)
            .map_or(0.0, |(_, v)| *v),
    }
}

fn command_peak(c: &Command) -> f64 {
    match c {
        Command::Step { amplitude, .. }
        | Command::Doublet { amplitude, .. }
        | Command::Square { amplitude, .. }
        | Command::Sine { amplitude, .. }
        | Command::Chirp { amplitude, .. } => amplitude.abs(),
        Command::Holds(holds) => holds.iter().map(|(_, v)| v.abs()).fold(0.0, f64::max),
    }
}

/// The adaptive law: its error signal g and leakage c in Θ̇ = -Γn (Φ gᵀ + c Θ).
#[derive(Clone, Copy, Debug)]
enum LawKind {
    None,
    Mrac,
    Sigma(f64),
    E(f64),
    Ocm(f64),
}

impl LawKind {
    fn of(law: &Law) -> LawKind {
        let param = |name| law.param(name).expect("the law's parameter");
        match law.name() {
            "none" => LawKind::None,
            "mrac" => LawKind::Mrac,
            "sigma-mod" => LawKind::Sigma(param("sigma")),
            "e-mod" => LawKind::E(param("mu")),
            "ocm" => LawKind::Ocm(param("nu")),
            other => panic!("the reference has no law {other}"),
        }
    }
}

/// 1 / (1 + Φᵀ R Φ) for R = r I, or 1.
fn normalization(r: Option<f64>, phi: &Vector) -> f64 {
    r.map_or(1.0, |r| 1.0 / (1.0 + r * phi.norm_squared()))
}

// ---------------------------------------------------------------------------------------------
// The loop's equations.

/// The state the integrator advances: x, xm, Θ (m × p) and Γ (m × m).
#[derive(Clone, Debug)]
struct State {
    x: Vector,
    xm: Vector,
    theta: Matrix,
    gamma: Matrix,
}

impl State {
    /// self + h d.
    fn plus(&self, h: f64, d: &State) -> State {
        State {
            x: &self.x + &d.x * h,
            xm: &self.xm + &d.xm * h,
            theta: &self.theta + &d.theta * h,
            gamma: &self.gamma + &d.gamma * h,
        }
    }
}

/// What is held over a step: the delayed control, Θ* in effect, the measurement noise, and
/// the rate projection lets the covariance update run at.
struct Held<'a> {
    u_plant: &'a Vector,
    theta_star: &'a Matrix,
    noise: &'a Vector,
    gamma_rate: f64,
}

/// A flight's equations with their constants.
struct Equations {
    a: Matrix,
    b: Matrix,
    am: Matrix,
    bm0: Vector,
    kx: Matrix,
    kr0: Vector,
    q: Matrix,
    p: Matrix,
    pb: Matrix,
    /// W = Bᵀ P Am⁻¹ B, OCM's weighting (eq. 9).
    w: Matrix,
    basis: Basis,
    law: LawKind,
    gamma0: f64,
    covariance: Option<Covariance<f64>>,
    /// Gain normalization's r (eqs. 41, 42).
    norm_r: Option<f64>,
    command: Command,
    integrator: Integrator,
    /// The stiffness estimate's constants: the plant's and reference model's bound, ρ(W) and
    /// λmax(Bᵀ P B).
    plant_rho: f64,
    w_rho: f64,
    btpb_rho: f64,
}

impl Equations {
    fn new(flight: &Flight, config: &SimConfig) -> Equations {
        let plant = &flight.model.plant;
        let design = &flight.model.design;
        let (a, b) = (plant.a.clone(), plant.b.clone());
        let am = &a - &b * &design.kx;
        let bm0 = &b * design.kr.column(0);
        let p = lyapunov(&am, &design.q);
        let pb = &p * &b;
        let am_inv = am.clone().try_inverse().expect("Am is invertible");
        let w = b.transpose() * &p * &am_inv * &b;
        let theta_star_max = std::iter::once(&plant.theta_star)
            .chain(flight.uncertainty_changes.iter().map(|c| &c.theta_star))
            .map(Matrix::norm)
            .fold(0.0, f64::max);
        let gain = &flight.controller.gain;
        Equations {
            // ρ(A + B Θ*ᵀ) ≤ ‖A‖_F + ‖B‖_F ‖Θ*‖_F.
            plant_rho: spectral_radius(&am).max(a.norm() + b.norm() * theta_star_max),
            w_rho: spectral_radius(&w),
            btpb_rho: spectral_radius(&(b.transpose() * &pb)),
            kx: design.kx.clone(),
            kr0: design.kr.column(0).into_owned(),
            q: design.q.clone(),
            a,
            b,
            am,
            bm0,
            p,
            pb,
            w,
            basis: plant.basis,
            law: LawKind::of(&flight.controller.law),
            gamma0: gain.gamma0,
            covariance: gain.covariance_update(),
            norm_r: gain.normalization_r,
            command: flight.command.clone(),
            integrator: config.integrator,
        }
    }

    fn adapts(&self) -> bool {
        !matches!(self.law, LawKind::None)
    }

    /// Φ(x): x, or [x; 1].
    fn phi(&self, x: &Vector) -> Vector {
        match self.basis {
            Basis::State => x.clone(),
            Basis::StateBias => x.push(1.0),
        }
    }

    /// Γ̇ of the covariance update at rate `rate` (eqs. 12, 39), or 0.
    fn gamma_dot(&self, gamma: &Matrix, phi: &Vector, rate: f64) -> Matrix {
        let Some(cov) = self.covariance else {
            return Matrix::zeros(gamma.nrows(), gamma.ncols());
        };
        let g_phi = gamma * phi;
        let eta = cov.eta * normalization(cov.normalized_r, phi);
        (gamma * cov.beta - &g_phi * g_phi.transpose() * eta) * rate
    }

    /// The right-hand side of the closed loop over a step.
    fn derivative(&self, t: f64, s: &State, held: &Held) -> State {
        // Plant (eqs. 1, 2) and reference model (5).
        let phi_true = self.phi(&s.x);
        let dx = &self.a * &s.x + &self.b * (held.u_plant + held.theta_star.tr_mul(&phi_true));
        let dxm = &self.am * &s.xm + &self.bm0 * command_at(&self.command, t);
        let (m, p) = s.theta.shape();
        if !self.adapts() {
            return State {
                x: dx,
                xm: dxm,
                theta: Matrix::zeros(m, p),
                gamma: Matrix::zeros(m, m),
            };
        }
        // The law sees the measured state: e = xm - x̂, Φ(x̂).
        let x_meas = &s.x + held.noise;
        let phi = self.phi(&x_meas);
        let e = &s.xm - &x_meas;
        let bt_p_e = self.pb.tr_mul(&e);
        let (g, c) = match self.law {
            LawKind::None | LawKind::Mrac => (bt_p_e, 0.0),
            LawKind::Sigma(sigma) => (bt_p_e, sigma),
            LawKind::E(mu) => {
                let c = mu * bt_p_e.norm();
                (bt_p_e, c)
            }
            // eq. 9: Φ [eᵀ P B - ν Φᵀ Θ W], as a column g = Bᵀ P e - ν Wᵀ Θᵀ Φ.
            LawKind::Ocm(nu) => (&bt_p_e - self.w.tr_mul(&s.theta.tr_mul(&phi)) * nu, 0.0),
        };
        let gamma_n = &s.gamma * normalization(self.norm_r, &phi);
        let dtheta = -(gamma_n * (&phi * g.transpose() + &s.theta * c));
        State {
            x: dx,
            xm: dxm,
            theta: dtheta,
            gamma: self.gamma_dot(&s.gamma, &phi, held.gamma_rate),
        }
    }

    /// One step of length h from t: classical RK4, or forward Euler.
    fn advance(&self, t: f64, s: &State, h: f64, held: &Held) -> State {
        let k1 = self.derivative(t, s, held);
        if self.integrator == Integrator::Euler {
            return s.plus(h, &k1);
        }
        let k2 = self.derivative(t + h / 2.0, &s.plus(h / 2.0, &k1), held);
        let k3 = self.derivative(t + h / 2.0, &s.plus(h / 2.0, &k2), held);
        let k4 = self.derivative(t + h, &s.plus(h, &k3), held);
        let sum = State {
            x: k1.x + (k2.x + k3.x) * 2.0 + k4.x,
            xm: k1.xm + (k2.xm + k3.xm) * 2.0 + k4.xm,
            theta: k1.theta + (k2.theta + k3.theta) * 2.0 + k4.theta,
            gamma: k1.gamma + (k2.gamma + k3.gamma) * 2.0 + k4.gamma,
        };
        s.plus(h / 6.0, &sum)
    }

    /// ⟨Γ, Γ̇⟩_F of the free covariance update at s: positive where it raises ‖Γ‖_F.
    fn gamma_direction(&self, s: &State, noise: &Vector) -> f64 {
        let phi = self.phi(&(&s.x + noise));
        s.gamma.dot(&self.gamma_dot(&s.gamma, &phi, 1.0))
    }

    /// The largest |λ| the adaptive law adds to the loop at state s with measured Φ, ΓΦ:
    /// the adaptive loop's sqrt(Φᵀ Γn Φ λmax(Bᵀ P B)), the law's own terms (OCM's
    /// ν Φᵀ Γn Φ ρ(W), σ- and e-modification's c ‖Γn‖), the covariance update's 2 η Φᵀ Γ Φ
    /// (normalized with eq. 39), and the plant's own.
    fn stiffness(&self, s: &State, x_meas: &Vector) -> f64 {
        if !self.adapts() {
            return self.plant_rho;
        }
        let phi = self.phi(x_meas);
        let phi_gamma_phi = phi.dot(&(&s.gamma * &phi)).max(0.0);
        let scale = normalization(self.norm_r, &phi);
        let c = scale * phi_gamma_phi;
        let gamma_n_norm = scale * s.gamma.norm();
        let bt_p_e_norm = self.pb.tr_mul(&(&s.xm - x_meas)).norm();
        let law = match self.law {
            LawKind::None | LawKind::Mrac => 0.0,
            LawKind::Sigma(sigma) => sigma * gamma_n_norm,
            LawKind::E(mu) => mu * bt_p_e_norm * gamma_n_norm,
            LawKind::Ocm(nu) => nu * c * self.w_rho,
        };
        let covariance = self.covariance.map_or(0.0, |cov| {
            2.0 * cov.eta * normalization(cov.normalized_r, &phi) * phi_gamma_phi
        });
        self.plant_rho
            .max((c * self.btpb_rho).sqrt())
            .max(law)
            .max(covariance)
    }
}

// ---------------------------------------------------------------------------------------------
// One copy of the loop (the loop itself, or its twin) and the run of both.

/// The input delay td as whole steps and the fraction of a step beyond them.
fn delay_steps(td: f64, dt: f64) -> (usize, f64) {
    let steps = td / dt;
    let steps = if (steps - steps.round()).abs() < DELAY_SNAP {
        steps.round()
    } else {
        steps
    };
    (steps.floor() as usize, steps - steps.floor())
}

#[derive(Clone)]
struct LoopCopy {
    s: State,
    /// Every control pushed into the delay line, one a step.
    pushed: Vec<Vector>,
    /// The actuator's output of the last step (for its rate limit, and the sample's u), and
    /// the plant's input over the step.
    u_last: Vector,
    u_plant: Vector,
}

/// What projection did over one sub-step (its rate and the scale back onto the bound), for
/// the twin to do the same.
#[derive(Clone, Copy)]
struct Projected {
    rate: f64,
    scale: f64,
    /// The rate was decided by the rounding of ‖Γ‖² against R0² (see [`project`]).
    by_rounding: bool,
}

/// A loop and its twin, flown with their shared settings.
struct Run<'a> {
    flight: &'a Flight,
    config: &'a SimConfig,
    eq: Equations,
    primary: LoopCopy,
    twin: LoopCopy,
    theta_star: Matrix,
    noise: Vector,
    rng: Option<ChaCha8Rng>,
    twin_size: f64,
    twin_start: f64,
    twin_now: f64,
    twin_log_scale: f64,
    reset_armed: bool,
    samples: Vec<Kept>,
    /// When projection first made a decision by rounding (see [`project`]).
    decided_by_rounding: Option<f64>,
}

/// One sample of the run, as the metrics need it.
#[derive(Clone, Debug)]
struct Kept {
    t: f64,
    x: Vector,
    xm: Vector,
    u: Vector,
    theta: Matrix,
    gamma: Matrix,
    gamma_scale: f64,
    theta_star: Matrix,
    twin_growth: f64,
    /// The twin's distance from the loop relative to the size of their states: the rounding
    /// of the states is ε / this of the distance.
    twin_resolution: f64,
}

/// How a run ended.
#[derive(Clone, Copy, Debug, PartialEq)]
enum End {
    Completed,
    Diverged,
    NonFinite,
    IntegratorLimit,
}

struct Flown {
    end: End,
    t_end: f64,
    resets: u32,
    stiffness_max: f64,
    substeps_max: u32,
    dt_needed: f64,
}

impl<'a> Run<'a> {
    fn new(flight: &'a Flight, config: &'a SimConfig) -> Run<'a> {
        let eq = Equations::new(flight, config);
        let plant = &flight.model.plant;
        let (n, m, p) = (plant.n(), plant.m(), plant.p());
        let primary = LoopCopy {
            s: State {
                x: Vector::from_column_slice(&flight.x0),
                xm: Vector::from_column_slice(&flight.xm0),
                theta: Matrix::zeros(m, p),
                gamma: Matrix::identity(m, m) * eq.gamma0,
            },
            pushed: Vec::new(),
            u_last: Vector::zeros(p),
            u_plant: Vector::zeros(p),
        };
        let size = Vector::from_column_slice(&flight.x0)
            .norm()
            .max(Vector::from_column_slice(&flight.xm0).norm())
            .max(command_peak(&flight.command))
            .max(1e-2);
        Run {
            twin: primary.clone(),
            primary,
            theta_star: Matrix::zeros(m, p),
            noise: Vector::zeros(n),
            rng: flight
                .noise
                .as_ref()
                .map(|noise| ChaCha8Rng::seed_from_u64(noise.seed)),
            twin_size: TWIN_DISTANCE * size,
            twin_start: 1.0,
            twin_now: 1.0,
            twin_log_scale: 0.0,
            reset_armed: true,
            samples: Vec::new(),
            decided_by_rounding: None,
            eq,
            flight,
            config,
        }
    }

    /// Θ* in effect at t: none before the onset, then the plant's, then the latest change.
    fn theta_star_at(&self, t: f64) -> Matrix {
        let plant = &self.flight.model.plant;
        if t < self.flight.uncertainty_onset_s {
            return Matrix::zeros(plant.m(), plant.p());
        }
        self.flight
            .uncertainty_changes
            .iter()
            .rev()
            .find(|c| t >= c.at_s)
            .map_or(&plant.theta_star, |c| &c.theta_star)
            .clone()
    }

    /// Which plant is flown at t: a new one at the onset and at every change.
    fn plant_epoch(&self, t: f64) -> usize {
        if t < self.flight.uncertainty_onset_s {
            return 0;
        }
        1 + self
            .flight
            .uncertainty_changes
            .iter()
            .filter(|c| t >= c.at_s)
            .count()
    }

    /// The twin's distance from the loop: sqrt(δxᵀ P δx + ‖δΘ‖² / γ0), the Lyapunov function
    /// (16) at Γ = Γ(0); δx alone when Θ does not move.
    fn twin_distance(&self) -> f64 {
        let dx = &self.twin.s.x - &self.primary.s.x;
        let mut d2 = dx.dot(&(&self.eq.p * &dx));
        if self.eq.adapts() {
            d2 += (&self.twin.s.theta - &self.primary.s.theta).norm_squared() / self.eq.gamma0;
        }
        d2.max(0.0).sqrt()
    }

    /// A fresh twin: the loop with x moved by the twin's size along (1, ..., 1) / √n.
    fn inject_twin(&mut self) {
        self.twin = self.primary.clone();
        let n = self.twin.s.x.len();
        self.twin
            .s
            .x
            .add_scalar_mut(self.twin_size / (n as f64).sqrt());
        self.twin_log_scale = 0.0;
        self.twin_start = self.twin_distance();
        self.twin_now = self.twin_start;
    }

    /// Brings the twin back to its starting distance (keeping the log of the rescaling) when
    /// its distance left the band; starts it afresh when it went non-finite.
    fn keep_twin_near(&mut self) {
        if !Self::finite(&self.twin.s) {
            self.inject_twin();
            return;
        }
        self.twin_now = self.twin_distance();
        let ratio = self.twin_now / self.twin_start;
        if ratio > TWIN_BAND.1 || (ratio <= TWIN_BAND.0 && self.twin_now > 0.0) {
            let scale = 1.0 / ratio;
            let (twin, base) = (&mut self.twin, &self.primary);
            let blend = |own: &Vector, base: &Vector| base + (own - base) * scale;
            twin.s = State {
                x: blend(&twin.s.x, &base.s.x),
                xm: blend(&twin.s.xm, &base.s.xm),
                theta: &base.s.theta + (&twin.s.theta - &base.s.theta) * scale,
                gamma: &base.s.gamma + (&twin.s.gamma - &base.s.gamma) * scale,
            };
            twin.u_last = blend(&twin.u_last, &base.u_last);
            for (own, base) in twin.pushed.iter_mut().zip(&base.pushed) {
                *own = blend(own, base);
            }
            self.twin_log_scale += ratio.ln();
            self.twin_now = self.twin_start;
        }
    }

    fn twin_growth(&self) -> f64 {
        (self.twin_now.max(f64::MIN_POSITIVE) / self.twin_start).ln() + self.twin_log_scale
    }

    /// u = -Kx x̂ + Kr r - Θᵀ Φ(x̂) of the measured state, through the actuator (rate limit,
    /// then position limit) and the delay line.
    fn control(eq: &Equations, flight: &Flight, c: &mut LoopCopy, r: f64, noise: &Vector, dt: f64) {
        let (whole, frac) = delay_steps(flight.delay_s, dt);
        let x_meas = &c.s.x + noise;
        let phi = eq.phi(&x_meas);
        let mut u = -(&eq.kx * &x_meas) + &eq.kr0 * r - c.s.theta.tr_mul(&phi);
        let Actuator {
            position_limit,
            rate_limit,
        } = flight.actuator;
        for (k, u) in u.iter_mut().enumerate() {
            if let Some(rate) = rate_limit {
                *u = u.clamp(c.u_last[k] - rate * dt, c.u_last[k] + rate * dt);
            }
            if let Some(limit) = position_limit {
                *u = u.clamp(-limit, limit);
            }
        }
        c.u_last = u.clone();
        c.pushed.push(u);
        // u(t_k - td): `whole` pushes back, and the one before for the fraction; zero until
        // enough were pushed.
        let newest = c.pushed.len() - 1;
        let p = c.u_last.len();
        c.u_plant = if frac == 0.0 {
            newest
                .checked_sub(whole)
                .map_or(Vector::zeros(p), |i| c.pushed[i].clone())
        } else if newest > whole {
            &c.pushed[newest - whole] * (1.0 - frac) + &c.pushed[newest - whole - 1] * frac
        } else {
            Vector::zeros(p)
        };
    }

    /// Advances both copies over a step in `substeps` equal sub-steps; the twin does what
    /// projection did to the loop.
    fn step(&mut self, t: f64, dt: f64, substeps: u32) {
        let h = dt / f64::from(substeps);
        let r0 = self.flight.controller.gain.projection_r0;
        let Run {
            eq,
            primary,
            twin,
            theta_star,
            noise,
            decided_by_rounding,
            ..
        } = self;
        for i in 0..substeps {
            let ti = t + f64::from(i) * h;
            let held = |u_plant, rate| Held {
                u_plant,
                theta_star,
                noise,
                gamma_rate: rate,
            };
            match r0 {
                None => {
                    primary.s = eq.advance(ti, &primary.s, h, &held(&primary.u_plant, 1.0));
                    twin.s = eq.advance(ti, &twin.s, h, &held(&twin.u_plant, 1.0));
                }
                Some(r0) => {
                    let at = held(&primary.u_plant, 1.0);
                    let done = project(eq, &at, &mut primary.s, ti, h, r0);
                    if done.by_rounding && decided_by_rounding.is_none() {
                        *decided_by_rounding = Some(ti);
                    }
                    twin.s = eq.advance(ti, &twin.s, h, &held(&twin.u_plant, done.rate));
                    twin.s.gamma *= done.scale;
                }
            }
        }
    }

    /// Eq. 40: Γ ← Γc when ‖e‖ rises above the threshold, once an excursion (re-armed once
    /// ‖e‖ is back at or below it). The loop decides, the twin follows.
    fn reset(&mut self) -> bool {
        let Some(Reset { threshold, gamma_c }) = self.flight.controller.gain.reset else {
            return false;
        };
        let over = (&self.primary.s.xm - &self.primary.s.x).norm() > threshold;
        if !over {
            self.reset_armed = true;
            return false;
        }
        if !self.reset_armed {
            return false;
        }
        self.reset_armed = false;
        let m = self.primary.s.gamma.nrows();
        let gamma = Matrix::identity(m, m) * gamma_c.unwrap_or(self.eq.gamma0);
        self.primary.s.gamma = gamma.clone();
        self.twin.s.gamma = gamma;
        true
    }

    fn finite(s: &State) -> bool {
        s.x.iter()
            .chain(s.xm.iter())
            .chain(s.theta.iter())
            .chain(s.gamma.iter())
            .all(|v| v.is_finite())
    }

    fn fly(&mut self) -> Flown {
        let (flight, config) = (self.flight, self.config);
        let dt = config.dt_s;
        let steps = (config.duration_s / dt).round().max(1.0) as usize;
        let limit = STIFFNESS_SAFETY
            * match config.integrator {
                Integrator::Rk4 => RK4_LIMIT,
                Integrator::Euler => EULER_LIMIT,
            };
        let mut flown = Flown {
            end: End::Completed,
            t_end: 0.0,
            resets: 0,
            stiffness_max: 0.0,
            substeps_max: 1,
            dt_needed: f64::NAN,
        };
        let mut epoch = None;
        for k in 0..=steps {
            let t = k as f64 * dt;
            flown.t_end = t;
            let now = self.plant_epoch(t);
            if epoch != Some(now) {
                epoch = Some(now);
                self.theta_star = self.theta_star_at(t);
                self.inject_twin();
            }
            let r = command_at(&flight.command, t);
            if let (Some(rng), Some(noise)) = (self.rng.as_mut(), &flight.noise) {
                for (v, std) in self.noise.iter_mut().zip(&noise.std) {
                    let z: f64 = rng.sample(StandardNormal);
                    *v = std * z;
                }
            }
            Self::control(&self.eq, flight, &mut self.primary, r, &self.noise, dt);
            Self::control(&self.eq, flight, &mut self.twin, r, &self.noise, dt);
            let x_meas = &self.primary.s.x + &self.noise;
            let stiffness = self.eq.stiffness(&self.primary.s, &x_meas);
            let substeps = (dt * stiffness / limit).ceil().max(1.0);
            self.observe(t, &x_meas);
            if k == steps || flown.end == End::Diverged {
                return flown;
            }
            flown.stiffness_max = flown.stiffness_max.max(stiffness);
            if substeps > f64::from(config.max_substeps) || !substeps.is_finite() {
                flown.end = End::IntegratorLimit;
                flown.dt_needed = limit / stiffness;
                return flown;
            }
            flown.substeps_max = flown.substeps_max.max(substeps as u32);
            self.step(t, dt, substeps as u32);
            flown.resets += u32::from(self.reset());
            if !Self::finite(&self.primary.s) {
                flown.end = End::NonFinite;
                flown.t_end = t + dt;
                return flown;
            }
            self.keep_twin_near();
            if self.primary.s.x.norm() > config.divergence_norm {
                flown.end = End::Diverged;
            }
        }
        unreachable!("returns at the last step")
    }

    fn observe(&mut self, t: f64, x_meas: &Vector) {
        let p = &self.primary;
        let size = p.s.x.amax().max(p.s.theta.amax() / self.eq.gamma0.sqrt());
        let scale = normalization(self.eq.norm_r, &self.eq.phi(x_meas));
        self.samples.push(Kept {
            t,
            x: p.s.x.clone(),
            xm: p.s.xm.clone(),
            u: p.u_last.clone(),
            theta: p.s.theta.clone(),
            gamma: p.s.gamma.clone(),
            gamma_scale: scale,
            theta_star: self.theta_star.clone(),
            twin_growth: self.twin_growth(),
            twin_resolution: self.twin_now / size.max(f64::MIN_POSITIVE),
        });
    }
}

/// One sub-step under projection (eq. 38) with bound R0: the free step when it ends inside
/// the bound or lowers ‖Γ‖; else the covariance update at the larger of the fraction of the
/// step that reaches the bound and the rate that turns ⟨Γ, Γ̇⟩ to 0 (linear between the held
/// and the free sub-step), then Γ scaled back onto the bound.
fn project(eq: &Equations, held: &Held, s: &mut State, t: f64, h: f64, r0: f64) -> Projected {
    let at = |rate| Held {
        gamma_rate: rate,
        ..*held
    };
    let before = s.clone();
    let free = eq.advance(t, &before, h, &at(1.0));
    let (old2, new2) = (before.gamma.norm_squared(), free.gamma.norm_squared());
    if !(new2 > r0 * r0 && new2 > old2) {
        *s = free;
        return Projected {
            rate: 1.0,
            scale: 1.0,
            by_rounding: false,
        };
    }
    // ‖Γ + α ΔΓ‖² = R0²: a α² + 2 b α + c = 0.
    let delta = &free.gamma - &before.gamma;
    let (a, b, c) = (
        delta.norm_squared(),
        before.gamma.dot(&delta),
        old2 - r0 * r0,
    );
    // The root in (0, 1) of the chord's crossing from inside; 0 from on or outside.
    let along = |c: f64| {
        if c < 0.0 {
            (((b * b - a * c).sqrt() - b) / a).clamp(0.0, 1.0)
        } else {
            0.0
        }
    };
    let d_free = eq.gamma_direction(&free, held.noise);
    let held_step = eq.advance(t, &before, h, &at(0.0));
    let d_held = eq.gamma_direction(&held_step, held.noise);
    let to_tangent = if d_held >= 0.0 {
        0.0
    } else if d_free <= 0.0 {
        1.0
    } else {
        d_held / (d_held - d_free)
    };
    let rate = along(c).max(to_tangent);
    // Γ that was scaled back onto the bound starts each sub-step with c a rounding error
    // either side of 0, and the root is ill-posed there: it jumps from 2 |b| / a to 0 as c
    // crosses 0 when b < 0, and it is sqrt(-c / a) when b ≈ 0. Such a sub-step's rate is
    // decided by rounding, not by the state.
    let wobble = ON_BOUND * r0 * r0;
    let by_rounding = [c - wobble, c + wobble]
        .iter()
        .any(|c| (along(*c).max(to_tangent) - rate).abs() > 1e-10);
    *s = if rate > 0.0 {
        eq.advance(t, &before, h, &at(rate))
    } else {
        held_step
    };
    let norm2 = s.gamma.norm_squared();
    let scale = if norm2 > r0 * r0 {
        r0 / norm2.sqrt()
    } else {
        1.0
    };
    s.gamma *= scale;
    Projected {
        rate,
        scale,
        by_rounding,
    }
}

// ---------------------------------------------------------------------------------------------
// The metrics, from the samples.

/// Output over input energy of the Butterworth high-pass s² / (s² + √2 ωc s + ωc²), by the
/// bilinear transform s = K (1 - z⁻¹) / (1 + z⁻¹), K = ωc / tan(ωc dt / 2); NaN for a zero
/// signal or a cutoff past Nyquist.
fn high_pass_index(signal: impl Iterator<Item = f64>, cutoff: f64, dt: f64) -> f64 {
    if cutoff * dt >= std::f64::consts::PI {
        return f64::NAN;
    }
    let k = cutoff / (cutoff * dt / 2.0).tan();
    let (k2, w2, s2) = (
        k * k,
        cutoff * cutoff,
        std::f64::consts::SQRT_2 * cutoff * k,
    );
    let a0 = k2 + s2 + w2;
    let b = [k2 / a0, -2.0 * k2 / a0, k2 / a0];
    let a = [(2.0 * w2 - 2.0 * k2) / a0, (k2 - s2 + w2) / a0];
    let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
    let (mut e_in, mut e_out) = (0.0, 0.0);
    for x in signal {
        let y = b[0] * x + b[1] * x1 + b[2] * x2 - a[0] * y1 - a[1] * y2;
        (x2, x1, y2, y1) = (x1, x, y1, y);
        e_in += x * x;
        e_out += y * y;
    }
    if e_in > 0.0 { e_out / e_in } else { f64::NAN }
}

/// Theorem 1's ultimate bound ρ (eq. 13) with the run's final Γ, where the theorem covers the
/// flight. The theorem is OCM with the covariance update (12) or (39) and β = 0, on
/// the undelayed plant with the uncertainty exactly Θ*ᵀ Φ: no delay, noise, actuator limits,
/// reset or gain normalization, and η < ν λmin(Bᵀ Am⁻ᵀ Q Am⁻¹ B). Then ε0 = 0, so δ = 0 (14),
/// κ is eq. 15 with Θ*0 the largest ‖Θ*‖ flown, and λmax(Γ⁻¹) = 1 / λmin(Γ): with β = 0,
/// Γ̇ ≼ 0 and the final Γ is the smallest. The norms are Frobenius norms (src's choice; any
/// norm that bounds the spectral one keeps the proof's step from (25) to (26)).
fn rho_bound(flight: &Flight, eq: &Equations, gamma_final: &Matrix) -> Option<f64> {
    let LawKind::Ocm(nu) = eq.law else {
        return None;
    };
    let cov = eq.covariance?;
    let am_inv = eq.am.clone().try_inverse()?;
    let am_inv_b = &am_inv * &eq.b;
    let lambda_c = lambda_min(&(am_inv_b.transpose() * &eq.q * &am_inv_b));
    let gain = &flight.controller.gain;
    let covered = eq.norm_r.is_none()
        && cov.beta == 0.0
        && cov.eta < nu * lambda_c
        && flight.delay_s == 0.0
        && flight.noise.is_none()
        && flight.actuator == Actuator::default()
        && gain.reset.is_none();
    if !covered {
        return None;
    }
    let theta_star_0 = std::iter::once(&flight.model.plant.theta_star)
        .chain(flight.uncertainty_changes.iter().map(|c| &c.theta_star))
        .map(Matrix::norm)
        .fold(0.0, f64::max);
    let epsilon_0 = 0.0;
    let delta = 2.0 * eq.pb.norm() * epsilon_0 / lambda_min(&eq.q);
    let kappa = 2.0 * nu * eq.w.norm() * theta_star_0 / (nu * lambda_c - cov.eta);
    let lambda_min_gamma = lambda_min(gamma_final);
    let lambda_max_gamma_inv = if lambda_min_gamma > 0.0 {
        1.0 / lambda_min_gamma
    } else {
        f64::INFINITY
    };
    let lambda_max_p = eq.p.symmetric_eigenvalues().max();
    Some(
        ((lambda_max_p * delta * delta + lambda_max_gamma_inv * kappa * kappa) / lambda_min(&eq.p))
            .sqrt(),
    )
}

/// What the reference computes for a flight: its metrics and the twin's rounding floor on the
/// growth rate.
struct Reference {
    metrics: RunMetrics,
    twin_floor: f64,
    /// When projection first made a decision by rounding: from then on the run may part
    /// from adaptmc's by more than rounding.
    decided_by_rounding: Option<f64>,
    /// The run's samples, kept for such a run.
    samples: Vec<Kept>,
}

/// Flies `flight` in the reference and computes its metrics.
/// The reference's metrics of `flight`: an independent flight for other tests' ground truth.
pub(super) fn reference_metrics(flight: &Flight, config: &SimConfig) -> RunMetrics {
    reference(flight, config).metrics
}

fn reference(flight: &Flight, config: &SimConfig) -> Reference {
    let mut run = Run::new(flight, config);
    let flown = run.fly();
    let plant = &flight.model.plant;
    let (tracked, rate) = (plant.tracked, plant.rate);
    let s = &run.samples;
    let e = |k: &Kept| &k.xm - &k.x;
    let completed = flown.end == End::Completed;

    // Integrals by the trapezoidal rule, maxima over the samples.
    let (mut ise, mut e2, mut max_du) = (0.0, 0.0, 0.0f64);
    for w in s.windows(2) {
        let h = w[1].t - w[0].t;
        let th2 = |k: &Kept| (k.xm[tracked] - k.x[tracked]).powi(2);
        ise += h * (th2(&w[0]) + th2(&w[1])) / 2.0;
        e2 += h * (e(&w[0]).norm_squared() + e(&w[1]).norm_squared()) / 2.0;
        max_du = max_du.max((&w[1].u - &w[0].u).amax() / h);
    }
    let max_of = |f: &dyn Fn(&Kept) -> f64| s.iter().map(f).fold(0.0, f64::max);

    // The last fifth of the run and the fifth before.
    let fifth = config.duration_s / 5.0;
    let in_last = |k: &&Kept| k.t >= 4.0 * fifth;
    let in_before = |k: &&Kept| k.t >= 3.0 * fifth && k.t < 4.0 * fifth;
    let amplitude = |window: Vec<&Kept>| -> f64 {
        if window.is_empty() {
            return 0.0;
        }
        let n = window[0].x.len();
        (0..n)
            .map(|i| {
                let values = window.iter().map(|k| k.xm[i] - k.x[i]);
                let lo = values.clone().fold(f64::INFINITY, f64::min);
                let hi = values.fold(f64::NEG_INFINITY, f64::max);
                ((hi - lo) / 2.0).powi(2)
            })
            .sum::<f64>()
            .sqrt()
    };
    let last = amplitude(s.iter().filter(in_last).collect());
    let previous = amplitude(s.iter().filter(in_before).collect());
    let floor = GROWTH_FLOOR * max_of(&|k| k.xm.norm());
    let oscillation_growth = if completed && previous > floor && last > floor {
        last / previous
    } else {
        f64::NAN
    };
    let ultimate_bound = if completed {
        s.iter()
            .filter(in_last)
            .map(|k| e(k).norm())
            .fold(0.0, f64::max)
    } else {
        f64::NAN
    };

    // The verdict, on the reference's own twin growth and errors.
    let last_change = std::iter::once(flight.uncertainty_onset_s)
        .chain(flight.uncertainty_changes.iter().map(|c| c.at_s))
        .filter(|t| *t <= config.duration_s)
        .fold(0.0, f64::max);
    let bandwidth = flight.model.design.reference_bandwidth_rad_s;
    let mut verdict = Verdict::new(
        config.duration_s,
        config.dt_s,
        last_change,
        &flight.command,
        bandwidth,
    );
    let adaptation = |k: &Kept| Adaptation {
        theta_norm: k.theta.norm(),
        gamma_norm: k.gamma.norm(),
    };
    let at_limit = |k: &Kept| {
        flight
            .actuator
            .position_limit
            .is_some_and(|l| k.u.amax() >= l * (1.0 - 1e-6))
    };
    for k in s {
        verdict.push(Point {
            t: k.t,
            twin_growth: k.twin_growth,
            tracked_error: k.xm[tracked] - k.x[tracked],
            rate_error: k.xm[rate] - k.x[rate],
            saturated: at_limit(k),
            adaptation: adaptation(k),
        });
    }
    let max_abs_e_window = if completed {
        s.iter()
            .filter(|k| k.t >= verdict.window_start())
            .map(|k| e(k).amax())
            .fold(0.0, f64::max)
    } else {
        f64::NAN
    };
    let end = s.last().expect("a run has samples");
    let findings = completed.then(|| verdict.finish(adaptation(end)));
    let outcome = match (flown.end, findings.map(|f| f.stability)) {
        (End::Diverged, _) => Outcome::Diverged,
        (End::NonFinite, _) => Outcome::NonFinite,
        (End::IntegratorLimit, _) => Outcome::IntegratorLimit,
        (End::Completed, Some(Stability::Unstable)) => Outcome::GrowingOscillation,
        (End::Completed, Some(Stability::Undecided(_))) => Outcome::Undecided,
        (End::Completed, Some(Stability::LimitCycle { .. })) => Outcome::LimitCycle,
        (End::Completed, _) => Outcome::Bounded,
    };
    let (lc_amplitude, lc_frequency) = match findings.map(|f| f.stability) {
        Some(Stability::LimitCycle {
            amplitude,
            frequency_hz,
        }) => (amplitude, frequency_hz),
        _ => (f64::NAN, f64::NAN),
    };

    let gamma_final = &end.gamma * end.gamma_scale;
    let rho = if completed {
        rho_bound(flight, &run.eq, &end.gamma)
    } else {
        None
    };
    let cutoff = flight.model.design.reference_bandwidth_rad_s;
    // The error integrals and peaks of a run whose state went non-finite are +inf; of one
    // whose law was too stiff to integrate, NaN (unknown past the stop).
    let stopped = |v: f64| match flown.end {
        End::NonFinite => f64::INFINITY,
        End::IntegratorLimit => f64::NAN,
        _ => v,
    };
    let metrics = RunMetrics {
        ise_theta: stopped(ise),
        l2_e: stopped(e2.sqrt()),
        max_abs_e: stopped(max_of(&|k| e(k).amax())),
        max_abs_e_window,
        max_abs_theta_error_rad: stopped(max_of(&|k| (k.xm[tracked] - k.x[tracked]).abs())),
        max_abs_q: stopped(max_of(&|k| k.x[rate].abs())),
        max_abs_u: stopped(max_of(&|k| k.u.amax())),
        max_abs_du_rad_s: stopped(max_du),
        ultimate_bound_e: ultimate_bound,
        rho_bound: rho.unwrap_or(f64::NAN),
        rho_bound_note: rho.is_none().then_some("(the reference does not say why)"),
        hf_index_q: high_pass_index(s.iter().map(|k| k.x[rate]), cutoff, config.dt_s),
        hf_index_u: high_pass_index(s.iter().map(|k| k.u[0]), cutoff, config.dt_s),
        theta_final: end.theta.as_slice().to_vec(),
        theta_error_norm_final: (&end.theta - &end.theta_star).norm(),
        gamma_norm_final: gamma_final.norm(),
        gamma_final: gamma_final.as_slice().to_vec(),
        oscillation_growth,
        growth_rate_per_s: findings.map_or(f64::NAN, |f| f.growth_rate),
        growth_rate_se_per_s: findings.map_or(f64::NAN, |f| f.growth_rate_se),
        verdict_window_s: findings.map_or(f64::NAN, |f| f.window_s),
        undecided_reason: match findings.map(|f| f.stability) {
            Some(Stability::Undecided(why)) => Some(why.as_str()),
            _ => None,
        },
        gamma_growth_per_s: findings.map_or(f64::NAN, |f| f.gamma_growth_per_s),
        theta_growth_per_s: findings.map_or(f64::NAN, |f| f.theta_growth_per_s),
        saturated_share: findings.map_or(f64::NAN, |f| f.saturated_share),
        extended_because: None,
        limit_cycle_amplitude_rad: lc_amplitude,
        limit_cycle_frequency_hz: lc_frequency,
        stiffness_max_per_s: flown.stiffness_max,
        substeps_max: flown.substeps_max,
        dt_needed_s: flown.dt_needed,
        outcome,
        t_end_s: flown.t_end,
        resets: flown.resets,
    };
    let twin_floor = twin_floor(s, config.duration_s, last_change);
    Reference {
        metrics,
        twin_floor,
        decided_by_rounding: run.decided_by_rounding,
        samples: if run.decided_by_rounding.is_some() {
            run.samples
        } else {
            Vec::new()
        },
    }
}

/// The rounding floor of the verdict's fitted growth rate (1/s). The fit is the slope of the
/// peak log-distance in each of 8 segments of the window, Σ cᵢ peakᵢ with
/// cᵢ = (tᵢ - t̄) / Σ (tⱼ - t̄)²; a peak is uncertain by about ε / r, r the twin's distance
/// relative to the states at the peak (each copy's rounding, ε = 2⁻⁵², over the many steps
/// it accumulates over: [`ACCUMULATION`] of it).
fn twin_floor(samples: &[Kept], duration: f64, last_change: f64) -> f64 {
    const SEGMENTS: usize = 8;
    let start = last_change + 0.25 * (duration - last_change).max(0.0);
    let window = duration - start;
    let mut peaks = [(f64::NEG_INFINITY, f64::INFINITY); SEGMENTS];
    for k in samples.iter().filter(|k| k.t >= start) {
        let i = (((k.t - start) / window * SEGMENTS as f64) as usize).min(SEGMENTS - 1);
        if k.twin_growth > peaks[i].0 {
            peaks[i] = (k.twin_growth, k.twin_resolution);
        }
    }
    let mid = |i: usize| (i as f64 + 0.5) * window / SEGMENTS as f64;
    let mean = window / 2.0;
    let sxx: f64 = (0..SEGMENTS).map(|i| (mid(i) - mean).powi(2)).sum();
    (0..SEGMENTS)
        .map(|i| (mid(i) - mean).abs() / sxx * ACCUMULATION * f64::EPSILON / peaks[i].1)
        .sum()
}

// ---------------------------------------------------------------------------------------------
// Comparison.

/// Whether `got` agrees with the reference's `want` to `rel` relative, plus `abs`.
fn agrees(got: f64, want: f64, rel: f64, abs: f64) -> bool {
    got == want
        || (got.is_nan() && want.is_nan())
        || (got - want).abs() <= rel * got.abs().max(want.abs()) + abs
}

/// Every disagreement between adaptmc's metrics and the reference's.
fn differences(got: &RunMetrics, want: &Reference, rel: f64) -> Vec<String> {
    let r = &want.metrics;
    let mut out = Vec::new();
    if got.outcome != r.outcome {
        out.push(format!(
            "outcome {} vs {}",
            got.outcome.as_str(),
            r.outcome.as_str()
        ));
    }
    if got.undecided_reason != r.undecided_reason {
        out.push(format!(
            "undecided_reason {:?} vs {:?}",
            got.undecided_reason, r.undecided_reason
        ));
    }
    if got.rho_bound_note.is_some() != r.rho_bound_note.is_some() {
        out.push(format!(
            "rho_bound_note {:?} vs {:?}",
            got.rho_bound_note, r.rho_bound_note
        ));
    }
    for name in RunMetrics::NAMES {
        let abs = match name {
            "growth_rate_per_s" | "growth_rate_se_per_s" => want.twin_floor,
            // Differences of logs of norms: each norm's relative rounding over the window.
            "gamma_growth_per_s" | "theta_growth_per_s" => rel / r.verdict_window_s,
            _ => 0.0,
        };
        let (a, b) = (got.get(name).unwrap(), r.get(name).unwrap());
        if !agrees(a, b, rel, abs) {
            out.push(format!("{name} {a:e} vs {b:e}"));
        }
    }
    // Θ and Γ entry by entry, against the size of the matrix.
    for (name, a, b) in [
        ("theta_final", &got.theta_final, &r.theta_final),
        ("gamma_final", &got.gamma_final, &r.gamma_final),
    ] {
        let size = a.iter().chain(b).fold(0.0f64, |m, v| m.max(v.abs()));
        if a.len() != b.len() {
            out.push(format!("{name} has {} entries vs {}", a.len(), b.len()));
        }
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            if !agrees(*x, *y, 0.0, rel * size) {
                out.push(format!("{name}[{i}] {x:e} vs {y:e}"));
            }
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Random flights.

fn normal(rng: &mut impl Rng) -> f64 {
    rng.sample(StandardNormal)
}

fn uniform(rng: &mut impl Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// A random plant of n states and p inputs on `basis`, with a stabilizing design: Kx by Bass's
/// method (with (A + βI) X + X (A + βI)ᵀ = 2 B Bᵀ, Kx = Bᵀ X⁻¹ puts every eigenvalue of
/// A - B Kx at Re = -β), Kr so that the tracked state follows r in steady state, Q = I or a
/// random positive definite one, and a random Θ*.
fn random_model(rng: &mut impl Rng, n: usize, p: usize, basis: Basis) -> Model {
    loop {
        let a = Matrix::from_fn(n, n, |_, _| 1.2 * normal(rng) / (n as f64).sqrt());
        let b = Matrix::from_fn(n, p, |_, _| normal(rng));
        let beta = max_real_part(&a).max(0.0) + uniform(rng, 0.5, 1.5);
        let shifted = -(&a + Matrix::identity(n, n) * beta);
        let x = lyapunov(&shifted.transpose(), &(&b * b.transpose() * 2.0));
        let Some(x_inv) = x.try_inverse() else {
            continue;
        };
        let kx = b.transpose() * x_inv;
        let am = &a - &b * &kx;
        if kx.norm() > 20.0 || max_real_part(&am) > -0.3 {
            continue;
        }
        let tracked = rng.random_range(0..n);
        let dc = -(am.try_inverse().expect("Hurwitz") * &b)[(tracked, 0)];
        if dc.abs() < 0.05 {
            continue;
        }
        let mut kr = Matrix::identity(p, p);
        kr[(0, 0)] = 1.0 / dc;
        let q = if rng.random::<bool>() {
            Matrix::identity(n, n)
        } else {
            let l = Matrix::from_fn(n, n, |_, _| 0.5 * normal(rng));
            let q = Matrix::identity(n, n) + &l * l.transpose();
            (&q + q.transpose()) * 0.5
        };
        let m = basis.len(n);
        let theta_star = Matrix::from_fn(m, p, |i, _| {
            let size = if i < n { 0.3 } else { 0.03 };
            size * normal(rng)
        });
        let mut plant = Plant::new(a, b, theta_star, basis).expect("consistent shapes");
        plant.tracked = tracked;
        plant.rate = rng.random_range(0..n);
        let design = Design::new(&plant, kx, kr, q).expect("a stable design");
        return Model { plant, design };
    }
}

fn random_law(rng: &mut impl Rng, kind: usize) -> Law {
    match kind {
        0 => Law::new(&NoAdaptation, &[]),
        1 => Law::new(&Mrac, &[]),
        2 => Law::new(&SigmaMod, &[uniform(rng, 0.0, 0.5)]),
        3 => Law::new(&EMod, &[uniform(rng, 0.0, 2.0)]),
        _ => Law::new(&Ocm, &[uniform(rng, 0.05, 0.5)]),
    }
}

/// Fixed, covariance, normalized covariance, normalization, projection and reset.
fn random_gain(rng: &mut impl Rng, kind: usize, gamma0: f64, m: usize, amplitude: f64) -> Gain {
    let beta = if rng.random::<bool>() {
        0.0
    } else {
        uniform(rng, 0.0, 0.6)
    };
    let eta = uniform(rng, 0.0, 0.5);
    let covariance = |beta, normalized_r| {
        GainUpdate::Covariance(Covariance {
            beta,
            eta,
            normalized_r,
        })
    };
    let mut g = Gain::fixed(gamma0);
    match kind {
        0 => {}
        1 => g.update = covariance(beta, None),
        2 => g.update = covariance(beta, Some(uniform(rng, 10.0, 1000.0))),
        3 => g.normalization_r = Some(uniform(rng, 10.0, 1000.0)),
        4 => {
            g.update = covariance(uniform(rng, 0.2, 0.8), None);
            g.projection_r0 = Some(gamma0 * (m as f64).sqrt() * uniform(rng, 1.05, 2.5));
        }
        _ => {
            g.update = covariance(beta, None);
            g.reset = Some(Reset {
                threshold: amplitude * uniform(rng, 0.05, 0.5),
                gamma_c: rng
                    .random::<bool>()
                    .then(|| gamma0 * uniform(rng, 0.3, 1.5)),
            });
        }
    }
    g
}

fn random_command(rng: &mut impl Rng, kind: usize, amplitude: f64, duration: f64) -> Command {
    let start_s = uniform(rng, 0.0, 1.5);
    match kind {
        0 => Command::Step { amplitude, start_s },
        1 => Command::Doublet {
            amplitude,
            start_s,
            width_s: uniform(rng, 0.3, 1.5),
        },
        2 => Command::Square {
            amplitude,
            start_s,
            period_s: uniform(rng, 1.0, 3.0),
        },
        3 => Command::Sine {
            amplitude,
            start_s,
            frequency_hz: uniform(rng, 0.1, 1.0),
        },
        4 => Command::Chirp {
            amplitude,
            start_s,
            f0_hz: uniform(rng, 0.05, 0.3),
            f1_hz: uniform(rng, 0.5, 2.0),
            sweep_s: uniform(rng, 2.0, duration),
        },
        _ => {
            let mut holds = Vec::new();
            let mut t = start_s;
            while t < duration {
                holds.push((t, amplitude * uniform(rng, -1.0, 1.0)));
                t += uniform(rng, 0.5, 2.0);
            }
            Command::Holds(holds)
        }
    }
}

/// Flight `i` and which of [`configs`] flies it: the law, gain and command cycle through
/// every combination (i mod 5, i / 5 mod 6, i / 30 mod 6); the plant is random (2 to 6
/// states, 1 or 2 inputs, with or without a bias), or every fourth flight the paper's
/// aircraft.
fn random_flight(i: usize, duration: f64) -> (Flight, usize) {
    let mut rng = ChaCha8Rng::seed_from_u64(1000 + i as u64);
    let rng = &mut rng;
    let basis = if rng.random::<bool>() {
        Basis::State
    } else {
        Basis::StateBias
    };
    let (model, gamma0) = if i % 4 == 3 {
        let mut model = Model::gtm_pitch(uniform(rng, 0.5, 1.5));
        if basis == Basis::StateBias {
            let ts = &model.plant.theta_star;
            let theta_star = ts.clone().insert_row(3, 0.02 * normal(rng));
            let mut plant = Plant::new(
                model.plant.a.clone(),
                model.plant.b.clone(),
                theta_star,
                basis,
            )
            .expect("the aircraft with a bias");
            (plant.tracked, plant.rate) = (1, 2);
            model.plant = plant;
        }
        (model, uniform(rng, 500.0, 4000.0))
    } else {
        const SHAPES: [(usize, usize); 8] = [
            (2, 1),
            (2, 2),
            (3, 1),
            (3, 1),
            (3, 2),
            (4, 1),
            (5, 2),
            (6, 1),
        ];
        let (n, p) = SHAPES[rng.random_range(0..SHAPES.len())];
        (
            random_model(rng, n, p, basis),
            10f64.powf(uniform(rng, 1.3, 3.5)),
        )
    };
    let (n, m) = (model.plant.n(), model.plant.m());
    let amplitude = uniform(rng, 0.03, 0.2);
    let controller = Controller {
        law: random_law(rng, i % 5),
        gain: random_gain(rng, (i / 5) % 6, gamma0, m, amplitude),
    };
    let delay = match rng.random_range(0..10) {
        0 | 1 => 0.0,
        2 => 0.01 * rng.random_range(1..6) as f64,
        3 => uniform(rng, 0.1, 0.4),
        _ => uniform(rng, 0.0, 0.06),
    };
    let command = random_command(rng, (i / 30) % 6, amplitude, duration);
    let mut f = Flight::new(model, controller, delay, command);
    if rng.random::<f64>() < 0.3 {
        f.noise = Some(SensorNoise {
            std: (0..n).map(|_| uniform(rng, 0.0, 1e-3)).collect(),
            seed: rng.random(),
        });
    }
    if rng.random::<f64>() < 0.4 {
        f.actuator = Actuator {
            position_limit: rng.random::<bool>().then(|| uniform(rng, 0.1, 0.5)),
            rate_limit: rng.random::<bool>().then(|| uniform(rng, 0.3, 2.0)),
        };
    }
    if rng.random::<f64>() < 0.3 {
        f.uncertainty_onset_s = uniform(rng, 0.3, 1.5);
    }
    if rng.random::<f64>() < 0.3 {
        let theta_star = f.model.plant.theta_star.clone();
        let later = |rng: &mut ChaCha8Rng, at_s| UncertaintyChange {
            at_s,
            theta_star: &theta_star * uniform(rng, -1.0, 2.0),
        };
        let at = uniform(rng, 1.6, 2.4);
        f.uncertainty_changes = vec![later(rng, at)];
        if rng.random::<bool>() {
            let at = uniform(rng, 2.5, 3.0);
            f.uncertainty_changes.push(later(rng, at));
        }
    }
    if rng.random::<f64>() < 0.2 {
        f.x0 = (0..n).map(|_| 0.05 * normal(rng)).collect();
    }
    if rng.random::<f64>() < 0.1 {
        f.xm0 = (0..n).map(|_| 0.05 * normal(rng)).collect();
    }
    (f, rng.random_range(0..4))
}

/// The settings the random flights fly with: RK4 at 1 and 2.5 ms, Euler at 1 ms, and RK4 with
/// a small sub-step cap and divergence bound, which stop runs early.
fn configs(duration: f64) -> [SimConfig; 4] {
    let config = |dt, integrator| SimConfig::new(duration, dt, integrator).expect("valid");
    let mut tight = config(0.002, Integrator::Rk4);
    tight.max_substeps = 8;
    tight.divergence_norm = 3.0;
    [
        config(0.001, Integrator::Rk4),
        config(0.0025, Integrator::Rk4),
        config(0.001, Integrator::Euler),
        tight,
    ]
}

/// Flights made for what random ones seldom reach: Theorem 1's setting (OCM, covariance
/// update with β = 0 and η < ν λmin, nothing the theorem leaves out), so that ρ (eq. 13) is
/// reported; a high gain on the bias basis, stiff enough for sub-steps and, with the small cap,
/// the integrator limit; and a command so large that the reference model overflows.
fn special_flights(duration: f64) -> Vec<(Flight, usize)> {
    let mut rng = ChaCha8Rng::seed_from_u64(77);
    let rng = &mut rng;
    let mut out = Vec::new();
    for i in 0..12 {
        let model = if i % 3 == 0 {
            Model::gtm_pitch(uniform(rng, 0.5, 1.5))
        } else {
            random_model(rng, 2 + i % 4, 1 + i % 2, Basis::State)
        };
        let nu = uniform(rng, 0.1, 0.5);
        let eta = nu * model.design.lambda_min_c() * uniform(rng, 0.1, 0.9);
        let gain = Gain {
            update: GainUpdate::Covariance(Covariance {
                beta: 0.0,
                eta,
                normalized_r: (i % 4 == 1).then(|| uniform(rng, 10.0, 1000.0)),
            }),
            ..Gain::fixed(10f64.powf(uniform(rng, 1.5, 3.5)))
        };
        let controller = Controller {
            law: Law::new(&Ocm, &[nu]),
            gain,
        };
        let amplitude = uniform(rng, 0.05, 0.2);
        let command = random_command(rng, i % 6, amplitude, duration);
        let mut f = Flight::new(model, controller, 0.0, command);
        if i % 2 == 1 {
            let theta_star = &f.model.plant.theta_star * 1.5;
            f.uncertainty_changes = vec![UncertaintyChange {
                at_s: 2.0,
                theta_star,
            }];
        }
        out.push((f, i % 3));
    }
    for i in 0..12 {
        let model = random_model(rng, 2 + i % 3, 1, Basis::StateBias);
        let law = if i % 2 == 0 {
            Law::new(&Ocm, &[uniform(rng, 0.1, 0.5)])
        } else {
            Law::new(&Mrac, &[])
        };
        let gamma0 = 10f64.powf(uniform(rng, 4.0, 5.3));
        let gain = if i % 3 == 0 {
            Gain::covariance(gamma0, 0.0, uniform(rng, 0.1, 0.5))
        } else {
            Gain::fixed(gamma0)
        };
        let amplitude = uniform(rng, 0.03, 0.1);
        let command = random_command(rng, i % 6, amplitude, duration);
        let flight = Flight::new(model, Controller { law, gain }, 0.0, command);
        out.push((flight, if i % 2 == 0 { 3 } else { i % 3 }));
    }
    for law in ["none", "mrac"] {
        let controller = adaptmc::law::preset(law).expect("a preset");
        let command = Command::Step {
            amplitude: 1e308,
            start_s: 1.0,
        };
        out.push((
            Flight::new(Model::gtm_pitch(1.0), controller, 0.02, command),
            0,
        ));
    }
    out
}

/// Every sample's states, as adaptmc flies them.
#[derive(Default)]
struct Trace(Vec<Vec<f64>>);

impl adaptmc::sim::Observer for Trace {
    fn observe(&mut self, s: &adaptmc::sim::Sample<'_>) {
        let mut v = vec![s.t];
        for part in [s.x, s.xm, s.u, s.theta, s.gamma] {
            v.extend_from_slice(part);
        }
        self.0.push(v);
    }
}

/// Where adaptmc's samples part from the reference's (each part against its size, to `rel`)
/// up to and including time `until`.
fn trace_differences(got: &Trace, want: &[Kept], until: f64, rel: f64) -> Option<String> {
    for (g, w) in got.0.iter().zip(want).filter(|(_, w)| w.t <= until) {
        let parts = [
            w.x.as_slice(),
            w.xm.as_slice(),
            w.u.as_slice(),
            w.theta.as_slice(),
            w.gamma.as_slice(),
        ];
        let mut at = 1;
        for part in parts {
            let mine = &g[at..at + part.len()];
            at += part.len();
            let size = part.iter().chain(mine).fold(0.0f64, |m, v| m.max(v.abs()));
            if mine
                .iter()
                .zip(part)
                .any(|(a, b)| !agrees(*a, *b, 0.0, rel * size))
            {
                return Some(format!("t {}: {mine:?} vs {part:?}", w.t));
            }
        }
    }
    None
}

#[test]
fn adaptmc_flies_what_the_reference_flies() {
    let duration = 6.0;
    let configs = configs(duration);
    let mut flights: Vec<(Flight, usize)> = (0..360).map(|i| random_flight(i, duration)).collect();
    flights.extend(special_flights(duration));
    for (i, (f, _)) in flights.iter().enumerate() {
        f.validate().expect("a valid flight");
        f.controller.validate(&f.model).expect("a valid controller");
        let d = design_differences(&f.model);
        assert!(d.is_empty(), "flight {i}'s design: {}", d.join("; "));
    }
    // Each setting's flights together: in the kernel's blocks where it flies them.
    let mut flown: Vec<Option<RunMetrics>> = vec![None; flights.len()];
    for (c, config) in configs.iter().enumerate() {
        let which: Vec<usize> = (0..flights.len()).filter(|&i| flights[i].1 == c).collect();
        let group: Vec<Flight> = which.iter().map(|&i| flights[i].0.clone()).collect();
        for (i, m) in which.into_iter().zip(measure_all(&group, config)) {
            flown[i] = Some(m);
        }
    }
    let references: Vec<Reference> = flights
        .par_iter()
        .map(|(f, c)| reference(f, &configs[*c]))
        .collect();
    let describe = |i: usize| {
        let (f, c) = &flights[i];
        format!(
            "flight {i} (n {}, m {}, p {}, {}, delay {:.4}, config {c})",
            f.model.plant.n(),
            f.model.plant.m(),
            f.model.plant.p(),
            f.controller,
            f.delay_s,
        )
    };
    // A run in which projection decided by rounding parts from adaptmc's after that sub-step
    // (see `project`): its samples are compared up to it.
    let wrong: Vec<String> = (0..flights.len())
        .into_par_iter()
        .filter_map(|i| {
            let (got, want) = (flown[i].as_ref().expect("flown"), &references[i]);
            if let Some(until) = want.decided_by_rounding {
                let (f, c) = &flights[i];
                let mut trace = Trace::default();
                adaptmc::metrics::measure(f, &configs[*c], &mut trace);
                let d = trace_differences(&trace, &want.samples, until, 1e-9)?;
                return Some(format!("{} before {until} s: {d}", describe(i)));
            }
            let d = differences(got, want, 1e-9);
            (!d.is_empty()).then(|| format!("{}: {}", describe(i), d.join("; ")))
        })
        .collect();
    let parted: Vec<usize> = (0..flights.len())
        .filter(|&i| references[i].decided_by_rounding.is_some())
        .collect();
    eprintln!(
        "{} of {} flights had a projection sub-step decided by rounding, compared up to it: \
         {parted:?}",
        parted.len(),
        flights.len()
    );
    assert!(
        wrong.is_empty(),
        "{} of {} flights differ from the reference:\n{}",
        wrong.len(),
        flights.len(),
        wrong.join("\n")
    );

    // No flight's verdict is near one of its thresholds, where the rounding of the twin's
    // growth could decide it: the scenarios pass or fail on the loop, not by chance.
    for (i, r) in references.iter().enumerate() {
        let m = &r.metrics;
        let tol = GROWTH_TOL_PER_BANDWIDTH * flights[i].0.model.design.reference_bandwidth_rad_s;
        let significant = m.growth_rate_per_s - SIGNIFICANCE_T * m.growth_rate_se_per_s;
        let upper = m.growth_rate_per_s + BOUND_T * m.growth_rate_se_per_s;
        let margins = [
            significant - tol,
            m.growth_rate_per_s * m.verdict_window_s - DECISIVE_GROWTH,
            upper + tol,
            upper - tol.max(BOUNDED_GROWTH / m.verdict_window_s),
        ];
        assert!(
            !margins.iter().any(|d| d.abs() < 1e-3),
            "{} is too close to the verdict's thresholds ({margins:?}): change its seed",
            describe(i)
        );
    }

    // The flights reach every outcome and adjustment.
    let count =
        |f: &dyn Fn(&RunMetrics) -> bool| references.iter().filter(|r| f(&r.metrics)).count();
    for o in Outcome::ALL {
        assert!(
            count(&|m| m.outcome == o) >= 1,
            "no flight ends {}",
            o.as_str()
        );
    }
    assert!(
        count(&|m| m.substeps_max > 1) >= 5,
        "too few flights need sub-steps"
    );
    assert!(
        count(&|m| m.resets > 0) >= 5,
        "too few flights reset their gain"
    );
    assert!(
        count(&|m| m.rho_bound.is_finite()) >= 5,
        "too few flights have a bound ρ"
    );
}

// ---------------------------------------------------------------------------------------------
// The paper's aircraft: the delay margins known analytically.

/// The delay margin (s) and crossover (rad/s) of a single-input loop u = -K x on
/// ẋ = Ã x + B u(t - td), broken at the plant input: L(s) = K (sI - Ã)⁻¹ B. At a crossover
/// |L(jω)| = 1 the loop closes on 1 + L(jω) e^(-jω td) = 0 for ω td = arg L(jω) - π (mod 2π);
/// the margin is the smallest such td over the crossovers.
pub(super) fn delay_margin(a: &Matrix, b: &Matrix, k: &Matrix) -> (f64, f64) {
    let loop_gain =
        |w: f64| (k.map(|v| Complex::new(v, 0.0)) * frequency_response(a, b, w))[(0, 0)];
    let above = |w: f64| loop_gain(w).norm() - 1.0;
    let mut best = (f64::INFINITY, f64::NAN);
    let grid: Vec<f64> = (0..=4000)
        .map(|i| 10f64.powf(-2.0 + 4.0 * i as f64 / 4000.0))
        .collect();
    for w in grid.windows(2) {
        let (mut lo, mut hi) = (w[0], w[1]);
        if above(lo).signum() == above(hi).signum() {
            continue;
        }
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if above(mid).signum() == above(lo).signum() {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        let wc = 0.5 * (lo + hi);
        let td =
            (loop_gain(wc).arg() - std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) / wc;
        if td < best.0 {
            best = (td, wc);
        }
    }
    best
}

/// The non-adaptive loop on the uncertain aircraft has the analytic margin 563.8 ms at a
/// 2.90 rad/s crossover (gtm-example.md), and OCM's Γ → ∞ limit, the linear feedback
/// u_ad = Bᵀ P e / (ν Bᵀ P Am⁻¹ B), 81.1 ms at ν = 0.2 (44, 113, 164 and 247 ms at ν = 0.1,
/// 0.3, 0.5 and 1.0): the lower bound beside Table 1's OCM row (90 ms).
#[test]
fn the_reference_gives_the_aircrafts_analytic_margins() {
    let model = Model::gtm_pitch(1.0);
    let plant = &model.plant;
    let eq_a = plant.uncertain_a();
    let (a, b) = (&plant.a + &plant.b * plant.theta_star.transpose(), &plant.b);
    assert!((&a - &eq_a).amax() < 1e-15);
    let kx = &model.design.kx;
    let (td, wc) = delay_margin(&a, b, kx);
    assert!((td * 1e3 - 563.8).abs() < 0.05, "{} ms", td * 1e3);
    assert!((wc - 2.90).abs() < 0.005, "{wc} rad/s");

    // OCM's limit: Θᵀ Φ → Bᵀ P e / (ν W), so u = -(Kx - (P B)ᵀ / (ν W)) x + terms in xm and r.
    let am = &plant.a - b * kx;
    let p = lyapunov(&am, &Matrix::identity(3, 3));
    let w = (b.transpose() * &p * am.try_inverse().unwrap() * b)[(0, 0)];
    for (nu, want_ms, within) in [
        (0.2, 81.1, 0.05),
        (0.1, 44.0, 0.5),
        (0.3, 113.0, 0.5),
        (0.5, 164.0, 0.5),
        (1.0, 247.0, 0.5),
    ] {
        let k = kx - (&p * b).transpose() / (nu * w);
        let (td, _) = delay_margin(&a, b, &k);
        assert!(
            (td * 1e3 - want_ms).abs() < within,
            "ν {nu}: {} ms, the reference {want_ms}",
            td * 1e3
        );
    }
}

/// The reference's own twin finds the aircraft's margins: its growth rate changes sign
/// between 0.98 and 1.02 of 563.8 ms for the non-adaptive loop, and of 81.1 ms for OCM's
/// Γ → ∞ limit (flown as the nominal controller with Kx - (P B)ᵀ / (ν W)), and the line through
/// the two rates crosses 0 within 0.5 ms of the analytic margin less dt / 2 (the step's hold of
/// the control adds about half a step of delay). adaptmc flies each run as the reference does.
#[test]
fn the_reference_twin_finds_the_aircrafts_delay_margins() {
    let none = adaptmc::law::preset("none").unwrap();
    let nominal = Model::gtm_pitch(1.0);
    let ocm_limit = {
        let (plant, design) = (&nominal.plant, &nominal.design);
        let w = design.bt_p_aminv_b[(0, 0)];
        let kx = &design.kx - design.pb.transpose() / (0.2 * w);
        let design = Design::new(plant, kx, design.kr.clone(), design.q.clone())
            .expect("the limit's feedback is stabilizing");
        Model {
            plant: plant.clone(),
            design,
        }
    };
    // The limit loop's growth near its margin is six times the nominal loop's: a shorter run
    // resolves it, and a longer one would diverge.
    for (model, margin, duration) in [(nominal, 0.5638, 60.0), (ocm_limit, 0.0811, 20.0)] {
        let config = SimConfig::new(duration, 0.001, Integrator::Rk4).unwrap();
        let flights: Vec<Flight> = [0.98, 1.02]
            .iter()
            .map(|f| Flight::new(model.clone(), none, f * margin, Command::step(0.1)))
            .collect();
        let references: Vec<Reference> =
            flights.par_iter().map(|f| reference(f, &config)).collect();
        let rates = [0, 1].map(|i| references[i].metrics.growth_rate_per_s);
        assert!(
            rates[0] < -0.005 && rates[1] > 0.005,
            "{margin} s: growth rates {rates:?}"
        );
        let zero = 0.98 * margin + 0.04 * margin * rates[0] / (rates[0] - rates[1]);
        let analytic = delay_margin(&model.plant.uncertain_a(), &model.plant.b, &model.design.kx).0;
        assert!(
            (zero - analytic).abs() < 1e-3,
            "the growth rate crosses 0 at {zero} s, the analytic margin is {analytic} s"
        );
        for (f, (got, want)) in flights
            .iter()
            .zip(measure_all(&flights, &config).iter().zip(&references))
        {
            let d = differences(got, want, 1e-9);
            assert!(d.is_empty(), "delay {}: {}", f.delay_s, d.join("; "));
        }
    }
}

/// Why a run whose Γ slides on projection's bound is compared only up to its first sub-step
/// decided by rounding. src's fraction of a sub-step within the bound
/// (`projection::along_chord`, the root of a α² + 2 b α + c with c = ‖Γ‖² - R0²) is ill-posed
/// at c = 0, which is where Γ starts a sub-step after it was scaled back onto the bound, a
/// rounding error inside or outside: moving inward first (b < 0) it is 2 |b| / a from just
/// inside and 0 from on or just outside, and with b = 0 it is sqrt(-c / a). The numbers are
/// those of a sub-step of random flight 232. (When this fails, the rule was made well-posed:
/// follow it in [`project`] and compare such runs whole.)
#[test]
fn src_projection_on_its_bound_is_decided_by_rounding() {
    use adaptmc::law::projection::along_chord;
    let (a, b, r0) = (0.124, -0.0237, 303.5);
    let ulp = r0 * r0 * f64::EPSILON;
    assert!((along_chord(a, b, -ulp) - 2.0 * 0.0237 / 0.124).abs() < 1e-6);
    assert_eq!(along_chord(a, b, 0.0), 0.0);
    assert_eq!(along_chord(a, b, ulp), 0.0);
    assert!(along_chord(a, 0.0, -ulp) > 1e-6);
}

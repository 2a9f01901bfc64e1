//! Per-run metrics from the samples of a closed loop, and the run's outcome.
//!
//! The outcome tells apart a run that stayed bounded, one whose oscillation still grows at the
//! end (slow instability, as near a delay margin), one that diverged and one that went
//! non-finite. Growth compares the oscillation amplitude of e over the last fifth of the run with
//! the fifth before it: the amplitude of a window is the norm of the half ranges (max - min) / 2
//! of each component of e, so a steady offset does not count, only oscillation. It is judged only
//! when the command is steady over both fifths: a command still moving there excites e anew, and
//! then only divergence tells instability.
//!
//! Every metric is accumulated sample by sample in constant memory.

use nalgebra::DMatrix;

use crate::law::{GainUpdate, Law};
use crate::sim::{Flight, Flown, Observer, Sample, SimConfig, Stop, fly};

/// How a run ended, as stored in the result tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Bounded,
    GrowingOscillation,
    Diverged,
    NonFinite,
}

impl Outcome {
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Bounded => "bounded",
            Outcome::GrowingOscillation => "growing_oscillation",
            Outcome::Diverged => "diverged",
            Outcome::NonFinite => "non_finite",
        }
    }

    pub fn is_bounded(self) -> bool {
        self == Outcome::Bounded
    }
}

/// When the last fifth's oscillation amplitude exceeds the previous fifth's by more than this
/// fraction, the oscillation is growing.
pub const GROWTH_TOLERANCE: f64 = 0.02;

/// Oscillations smaller than this fraction of the reference model's peak ‖xm‖ are numerical
/// rest, never growth.
const GROWTH_FLOOR: f64 = 1e-6;

/// The metrics of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunMetrics {
    /// ∫ (θm - θ)² dt over the tracked state (rad² s).
    pub ise_theta: f64,
    /// sqrt(∫ eᵀ e dt).
    pub l2_e: f64,
    /// max over time and components of |e_i|.
    pub max_abs_e: f64,
    /// max |θm - θ| of the tracked state (rad).
    pub max_abs_theta_error_rad: f64,
    /// max |q| of the rate state (rad/s).
    pub max_abs_q: f64,
    /// max |u| over time and inputs, after the actuator (rad).
    pub max_abs_u: f64,
    /// max |u_k - u_(k-1)| / dt (rad/s).
    pub max_abs_du_rad_s: f64,
    /// Ultimate-bound estimate: max ‖e‖ over the last fifth of the run.
    pub ultimate_bound_e: f64,
    /// Theorem 1's ultimate bound ρ (eq. 13) with Γ at the end; NaN where the theorem does not
    /// apply (not OCM with a covariance gain meeting η < ν λmin).
    pub rho_bound: f64,
    /// Fraction of the energy of q above the reference model's bandwidth.
    pub hf_index_q: f64,
    /// Fraction of the energy of u above the reference model's bandwidth.
    pub hf_index_u: f64,
    /// Θ at the end (m × p, column-major).
    pub theta_final: Vec<f64>,
    /// Frobenius norm of Θ - Θ* at the end (Θ* in effect then).
    pub theta_error_norm_final: f64,
    /// The gain the law used at the end (Γ, or Γ / (1 + Φᵀ R Φ) with normalization), m × m.
    pub gamma_final: Vec<f64>,
    /// Frobenius norm of `gamma_final`.
    pub gamma_norm_final: f64,
    /// Oscillation amplitude of e in the last fifth over that of the fifth before (NaN when the
    /// run stopped early or did not oscillate measurably).
    pub oscillation_growth: f64,
    pub outcome: Outcome,
    pub t_end_s: f64,
    /// Gain resets (eq. 40) that fired.
    pub resets: u32,
}

impl RunMetrics {
    /// Names of the scalar metrics, as the result tables and campaign files spell them.
    pub const NAMES: [&'static str; 16] = [
        "ise_theta",
        "l2_e",
        "max_abs_e",
        "max_abs_theta_error_rad",
        "max_abs_q",
        "max_abs_u",
        "max_abs_du_rad_s",
        "ultimate_bound_e",
        "rho_bound",
        "hf_index_q",
        "hf_index_u",
        "theta_error_norm_final",
        "gamma_norm_final",
        "oscillation_growth",
        "resets",
        "t_end_s",
    ];

    /// A scalar metric by name.
    pub fn get(&self, name: &str) -> Option<f64> {
        Some(match name {
            "ise_theta" => self.ise_theta,
            "l2_e" => self.l2_e,
            "max_abs_e" => self.max_abs_e,
            "max_abs_theta_error_rad" => self.max_abs_theta_error_rad,
            "max_abs_q" => self.max_abs_q,
            "max_abs_u" => self.max_abs_u,
            "max_abs_du_rad_s" => self.max_abs_du_rad_s,
            "ultimate_bound_e" => self.ultimate_bound_e,
            "rho_bound" => self.rho_bound,
            "hf_index_q" => self.hf_index_q,
            "hf_index_u" => self.hf_index_u,
            "theta_error_norm_final" => self.theta_error_norm_final,
            "gamma_norm_final" => self.gamma_norm_final,
            "oscillation_growth" => self.oscillation_growth,
            "resets" => f64::from(self.resets),
            "t_end_s" => self.t_end_s,
            _ => return None,
        })
    }
}

/// Flies `flight` and returns its metrics; `also` sees every sample too (a trace, or `()`).
pub fn measure(flight: &Flight, config: &SimConfig, also: &mut impl Observer) -> RunMetrics {
    let mut observers = (Recorder::new(flight, config), also);
    let flown = fly(flight, config, &mut observers);
    observers.0.finish(&flown)
}

/// A second-order Butterworth high-pass filter (bilinear transform, prewarped), and the energy
/// of its input and output.
#[derive(Clone, Copy, Debug)]
struct HighPass {
    b: [f64; 3],
    a: [f64; 2],
    x: [f64; 2],
    y: [f64; 2],
    energy_in: f64,
    energy_out: f64,
    valid: bool,
}

impl HighPass {
    fn new(cutoff_rad_s: f64, dt: f64) -> Self {
        let valid = cutoff_rad_s * dt < std::f64::consts::PI;
        let k = (0.5 * cutoff_rad_s * dt).tan();
        let sqrt2 = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + sqrt2 * k + k * k);
        HighPass {
            b: [norm, -2.0 * norm, norm],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - sqrt2 * k + k * k) * norm],
            x: [0.0; 2],
            y: [0.0; 2],
            energy_in: 0.0,
            energy_out: 0.0,
            valid,
        }
    }

    fn push(&mut self, x: f64) {
        let y = self.b[0] * x + self.b[1] * self.x[0] + self.b[2] * self.x[1]
            - self.a[0] * self.y[0]
            - self.a[1] * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        self.energy_in += x * x;
        self.energy_out += y * y;
    }

    /// Output energy over input energy; NaN for a signal that is zero throughout, or when the
    /// cutoff is past the Nyquist frequency of the step (nothing to measure above it).
    fn index(&self) -> f64 {
        if self.energy_in > 0.0 && self.valid {
            self.energy_out / self.energy_in
        } else {
            f64::NAN
        }
    }
}

/// What Theorem 1's bound needs: P, the law's constants and Θ*0 = ‖Θ*‖.
#[derive(Clone, Debug)]
struct TheoremInputs {
    lambda_min_p: f64,
    /// κ of eq. 15 (with Θ*0 the largest ‖Θ*‖ the run flies).
    kappa: f64,
}

impl TheoremInputs {
    /// The inputs, when the theorem covers this flight: OCM, ν > 0, a covariance gain (eq. 12)
    /// with η < ν λmin(Bᵀ Am⁻ᵀ Q Am⁻¹ B). The plant's uncertainty is exactly Θ*ᵀ Φ, so ε0 = 0,
    /// δ = 0 and ρ = κ sqrt(λmax(Γ⁻¹) / λmin(P)).
    fn new(flight: &Flight) -> Option<Self> {
        let Law::Ocm { nu } = flight.controller.law else {
            return None;
        };
        let GainUpdate::Covariance { eta, .. } = flight.controller.gain.update else {
            return None;
        };
        let d = &flight.model.design;
        let margin = nu * d.lambda_min_c() - eta;
        if nu <= 0.0 || margin <= 0.0 || flight.controller.gain.normalization_r.is_some() {
            return None;
        }
        let theta_star_0 = std::iter::once(&flight.model.plant.theta_star)
            .chain(flight.uncertainty_changes.iter().map(|c| &c.theta_star))
            .map(|t| t.norm())
            .fold(0.0, f64::max);
        let kappa = 2.0 * nu * d.bt_p_aminv_b.norm() * theta_star_0 / margin;
        Some(TheoremInputs {
            lambda_min_p: d.p.clone().symmetric_eigenvalues().min(),
            kappa,
        })
    }

    fn rho(&self, gamma: &[f64]) -> f64 {
        let m = (gamma.len() as f64).sqrt() as usize;
        let lambda_min_gamma = DMatrix::from_column_slice(m, m, gamma)
            .symmetric_eigenvalues()
            .min();
        if lambda_min_gamma > 0.0 {
            self.kappa / (self.lambda_min_p * lambda_min_gamma).sqrt()
        } else {
            f64::INFINITY
        }
    }
}

/// Accumulates [`RunMetrics`] sample by sample, in constant memory.
pub struct Recorder {
    tracked: usize,
    rate: usize,
    duration_s: f64,
    last: Option<(f64, f64, f64)>,
    ise: f64,
    e2: f64,
    max_abs_e: f64,
    max_abs_theta_error: f64,
    max_abs_q: f64,
    max_abs_u: f64,
    max_abs_du: f64,
    ultimate_bound: f64,
    max_xm_norm: f64,
    /// Per-component (min, max) of e in the fifth before last and the last fifth.
    windows: [Vec<(f64, f64)>; 2],
    /// (min, max) of the command over both windows.
    r_range: (f64, f64),
    hf_q: HighPass,
    hf_u: HighPass,
    last_u: Vec<f64>,
    theorem: Option<TheoremInputs>,
    theta: Vec<f64>,
    theta_star: Vec<f64>,
    gamma: Vec<f64>,
    gamma_raw: Vec<f64>,
}

impl Recorder {
    /// A recorder for `flight` flown with `config`.
    pub fn new(flight: &Flight, config: &SimConfig) -> Self {
        let plant = &flight.model.plant;
        let cutoff = flight.model.design.reference_bandwidth_rad_s;
        Recorder {
            tracked: plant.tracked,
            rate: plant.rate,
            duration_s: config.duration_s,
            last: None,
            ise: 0.0,
            e2: 0.0,
            max_abs_e: 0.0,
            max_abs_theta_error: 0.0,
            max_abs_q: 0.0,
            max_abs_u: 0.0,
            max_abs_du: 0.0,
            ultimate_bound: 0.0,
            max_xm_norm: 0.0,
            windows: [Vec::new(), Vec::new()],
            r_range: (f64::INFINITY, f64::NEG_INFINITY),
            hf_q: HighPass::new(cutoff, config.dt_s),
            hf_u: HighPass::new(cutoff, config.dt_s),
            last_u: Vec::new(),
            theorem: TheoremInputs::new(flight),
            theta: Vec::new(),
            theta_star: Vec::new(),
            gamma: Vec::new(),
            gamma_raw: Vec::new(),
        }
    }

    /// The metrics once the run is over.
    pub fn finish(self, flown: &Flown) -> RunMetrics {
        let amplitude = |w: &Vec<(f64, f64)>| {
            w.iter()
                .map(|(lo, hi)| (0.5 * (hi - lo)).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let floor = GROWTH_FLOOR * self.max_xm_norm;
        let (previous, last) = (amplitude(&self.windows[0]), amplitude(&self.windows[1]));
        let measurable = flown.stop == Stop::Completed && previous > floor && last > floor;
        let oscillation_growth = if measurable {
            last / previous
        } else {
            f64::NAN
        };
        let steady_command = self.r_range.1 <= self.r_range.0;
        let outcome = match flown.stop {
            Stop::Diverged => Outcome::Diverged,
            Stop::NonFinite => Outcome::NonFinite,
            Stop::Completed if steady_command && oscillation_growth > 1.0 + GROWTH_TOLERANCE => {
                Outcome::GrowingOscillation
            }
            Stop::Completed => Outcome::Bounded,
        };
        let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
        let completed = flown.stop == Stop::Completed;
        RunMetrics {
            ise_theta: self.ise,
            l2_e: self.e2.sqrt(),
            max_abs_e: self.max_abs_e,
            max_abs_theta_error_rad: self.max_abs_theta_error,
            max_abs_q: self.max_abs_q,
            max_abs_u: self.max_abs_u,
            max_abs_du_rad_s: self.max_abs_du,
            ultimate_bound_e: if completed {
                self.ultimate_bound
            } else {
                f64::NAN
            },
            rho_bound: match &self.theorem {
                Some(t) if completed => t.rho(&self.gamma_raw),
                _ => f64::NAN,
            },
            hf_index_q: self.hf_q.index(),
            hf_index_u: self.hf_u.index(),
            theta_error_norm_final: norm(
                &mut self.theta.iter().zip(&self.theta_star).map(|(a, b)| a - b),
            ),
            gamma_norm_final: norm(&mut self.gamma.iter().copied()),
            theta_final: self.theta,
            gamma_final: self.gamma,
            oscillation_growth,
            outcome,
            t_end_s: flown.t_end_s,
            resets: flown.resets,
        }
    }
}

impl Observer for Recorder {
    fn observe(&mut self, s: &Sample<'_>) {
        let e = s.xm.iter().zip(s.x).map(|(xm, x)| xm - x);
        let e2: f64 = e.clone().map(|v| v * v).sum();
        let theta_error = s.xm[self.tracked] - s.x[self.tracked];
        let theta_error2 = theta_error * theta_error;
        if let Some((t, last_theta_error2, last_e2)) = self.last {
            let h = s.t - t;
            self.ise += 0.5 * h * (last_theta_error2 + theta_error2);
            self.e2 += 0.5 * h * (last_e2 + e2);
            let du = s.u.iter().zip(&self.last_u).map(|(u, l)| (u - l).abs());
            self.max_abs_du = du.fold(self.max_abs_du, |m, d| m.max(d / h));
        }
        self.last = Some((s.t, theta_error2, e2));
        self.last_u.clear();
        self.last_u.extend_from_slice(s.u);
        let max_abs = |values: &[f64]| values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        self.max_abs_e = e.clone().fold(self.max_abs_e, |m, v| m.max(v.abs()));
        self.max_abs_theta_error = self.max_abs_theta_error.max(theta_error.abs());
        self.max_abs_q = self.max_abs_q.max(s.x[self.rate].abs());
        self.max_abs_u = self.max_abs_u.max(max_abs(s.u));
        let xm_norm = s.xm.iter().map(|v| v * v).sum::<f64>().sqrt();
        self.max_xm_norm = self.max_xm_norm.max(xm_norm);
        self.hf_q.push(s.x[self.rate]);
        self.hf_u.push(s.u[0]);

        let fifth = self.duration_s / 5.0;
        let window = if s.t >= 4.0 * fifth {
            Some(1)
        } else if s.t >= 3.0 * fifth {
            Some(0)
        } else {
            None
        };
        if let Some(w) = window {
            self.r_range = (self.r_range.0.min(s.r), self.r_range.1.max(s.r));
            let range = &mut self.windows[w];
            if range.is_empty() {
                range.resize(s.x.len(), (f64::INFINITY, f64::NEG_INFINITY));
            }
            for ((lo, hi), v) in range.iter_mut().zip(e) {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
            if w == 1 {
                self.ultimate_bound = self.ultimate_bound.max(e2.sqrt());
            }
        }
        self.theta.clear();
        self.theta.extend_from_slice(s.theta);
        self.theta_star.clear();
        self.theta_star.extend_from_slice(s.theta_star);
        self.gamma_raw.clear();
        self.gamma_raw.extend_from_slice(s.gamma);
        self.gamma.clear();
        self.gamma.extend(s.gamma.iter().map(|g| g * s.gamma_scale));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn high_pass_separates_slow_from_fast_signals() {
        let dt = 0.001;
        let energy = |omega: f64| {
            let mut f = HighPass::new(1.5, dt);
            for k in 0..200_000 {
                f.push((omega * k as f64 * dt).sin());
            }
            f.index()
        };
        // A Butterworth high-pass has |H|² = w⁴ / (w⁴ + wc⁴): 1/2 at the cutoff.
        assert!((energy(1.5) - 0.5).abs() < 0.01, "{}", energy(1.5));
        assert!(energy(0.15) < 1e-3);
        assert!(energy(30.0) > 0.99);
    }
}

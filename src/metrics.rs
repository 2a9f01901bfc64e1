//! Per-run metrics from the samples of a closed loop, and the run's outcome.
//!
//! The outcome tells apart a run that stayed bounded, one whose oscillation still grows at the
//! end (slow instability, as near a delay margin), one that diverged and one that went
//! non-finite. Growth compares the oscillation amplitude of e over the last fifth of the run with
//! the fifth before it: the amplitude of a window is the norm of the half ranges (max - min) / 2
//! of each component of e, so a steady offset does not count, only oscillation.

use crate::sim::{Flown, Observer, Sample, Stop};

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
    /// max |u| over time and inputs, before the delay (rad).
    pub max_abs_u: f64,
    /// Θ at the end (m × p, column-major).
    pub theta_final: Vec<f64>,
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
    max_xm_norm: f64,
    /// Per-component (min, max) of e in the fifth before last and the last fifth.
    windows: [Vec<(f64, f64)>; 2],
    theta: Vec<f64>,
    gamma: Vec<f64>,
}

impl Recorder {
    /// A recorder for a run planned to last `duration_s`, tracking state `tracked` with rate
    /// state `rate`.
    pub fn new(duration_s: f64, tracked: usize, rate: usize) -> Self {
        Recorder {
            tracked,
            rate,
            duration_s,
            last: None,
            ise: 0.0,
            e2: 0.0,
            max_abs_e: 0.0,
            max_abs_theta_error: 0.0,
            max_abs_q: 0.0,
            max_abs_u: 0.0,
            max_xm_norm: 0.0,
            windows: [Vec::new(), Vec::new()],
            theta: Vec::new(),
            gamma: Vec::new(),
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
        let outcome = match flown.stop {
            Stop::Diverged => Outcome::Diverged,
            Stop::NonFinite => Outcome::NonFinite,
            Stop::Completed if oscillation_growth > 1.0 + GROWTH_TOLERANCE => {
                Outcome::GrowingOscillation
            }
            Stop::Completed => Outcome::Bounded,
        };
        let gamma_norm_final = self.gamma.iter().map(|v| v * v).sum::<f64>().sqrt();
        RunMetrics {
            ise_theta: self.ise,
            l2_e: self.e2.sqrt(),
            max_abs_e: self.max_abs_e,
            max_abs_theta_error_rad: self.max_abs_theta_error,
            max_abs_q: self.max_abs_q,
            max_abs_u: self.max_abs_u,
            theta_final: self.theta,
            gamma_final: self.gamma,
            gamma_norm_final,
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
        }
        self.last = Some((s.t, theta_error2, e2));
        let max_abs = |values: &[f64]| values.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        self.max_abs_e = e.clone().fold(self.max_abs_e, |m, v| m.max(v.abs()));
        self.max_abs_theta_error = self.max_abs_theta_error.max(theta_error.abs());
        self.max_abs_q = self.max_abs_q.max(s.x[self.rate].abs());
        self.max_abs_u = self.max_abs_u.max(max_abs(s.u));
        let xm_norm = s.xm.iter().map(|v| v * v).sum::<f64>().sqrt();
        self.max_xm_norm = self.max_xm_norm.max(xm_norm);

        let fifth = self.duration_s / 5.0;
        let window = if s.t >= 4.0 * fifth {
            Some(1)
        } else if s.t >= 3.0 * fifth {
            Some(0)
        } else {
            None
        };
        if let Some(w) = window {
            let range = &mut self.windows[w];
            if range.is_empty() {
                range.resize(s.x.len(), (f64::INFINITY, f64::NEG_INFINITY));
            }
            for ((lo, hi), v) in range.iter_mut().zip(e) {
                *lo = lo.min(v);
                *hi = hi.max(v);
            }
        }
        self.theta.clear();
        self.theta.extend_from_slice(s.theta);
        self.gamma.clear();
        self.gamma.extend(s.gamma.iter().map(|g| g * s.gamma_scale));
    }
}

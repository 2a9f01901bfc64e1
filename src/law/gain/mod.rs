//! The adaptive gain Γ and how it changes: fixed, or covariance-adjusted (eq. 12, or eq. 39
//! normalized), with projection (eq. 38) and reset (eq. 40); and the gain normalization the law
//! sees (eqs. 41, 42).
//!
//! Each adjustment is a unit in its own file: its parameters' checks and its maths, written
//! once against [`crate::law::Real`], which both simulators fly (the scalar one on `f64`, the
//! kernel on lanes):
//!
//! | adjustment      | file               | paper       |
//! |-----------------|--------------------|-------------|
//! | covariance      | `covariance.rs`    | eqs. 12, 39 |
//! | normalization   | `normalization.rs` | eqs. 41, 42 |
//! | projection      | `projection.rs`    | eq. 38      |
//! | reset           | `reset.rs`         | eq. 40      |

pub mod covariance;
pub mod normalization;
pub mod projection;
pub mod reset;

pub use covariance::Covariance;
pub use reset::Reset;

use super::{LawError, Real, Rule};

/// How Γ evolves between resets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GainUpdate {
    /// Γ̇ = 0.
    Fixed,
    /// The covariance update (eq. 12, or eq. 39 normalized).
    Covariance(Covariance<f64>),
}

/// The adaptive gain of a law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gain {
    /// Γ(0) = `gamma0` I.
    pub gamma0: f64,
    pub update: GainUpdate,
    /// Projection (eq. 38): Γ stops changing while its Frobenius norm is at or above R0 and the
    /// covariance update would raise it.
    pub projection_r0: Option<f64>,
    pub reset: Option<Reset>,
    /// Gain normalization (eqs. 41, 42): the law uses Γ / (1 + Φᵀ R Φ) with R = r I.
    pub normalization_r: Option<f64>,
}

/// Products of the gain Γ (m × m, symmetric, read through `gamma(i, j)`) that the laws and
/// adjustments work from, computed in one order by both simulators, so that both get the same
/// bits from them.
///
/// ΓΦ into `out` (m numbers).
#[inline(always)]
pub fn gamma_times<T: Real>(gamma: impl Fn(usize, usize) -> T, phi: &[T], out: &mut [T]) {
    for (i, o) in out.iter_mut().enumerate() {
        let mut s = T::splat(0.0);
        for (j, p) in phi.iter().enumerate() {
            s = s + gamma(i, j) * *p;
        }
        *o = s;
    }
}

/// vᵀ Γ v.
#[inline(always)]
pub fn quadratic<T: Real>(gamma: impl Fn(usize, usize) -> T, v: &[T]) -> T {
    let mut s = T::splat(0.0);
    for (i, vi) in v.iter().enumerate() {
        for (j, vj) in v.iter().enumerate() {
            s = s + *vi * gamma(i, j) * *vj;
        }
    }
    s
}

/// ⟨A, B⟩_F = Σ A_ij B_ij over m × m entries.
#[inline(always)]
pub fn inner<T: Real>(a: impl Fn(usize, usize) -> T, b: impl Fn(usize, usize) -> T, m: usize) -> T {
    let mut s = T::splat(0.0);
    for i in 0..m {
        for j in 0..m {
            s = s + a(i, j) * b(i, j);
        }
    }
    s
}

/// ‖Γ‖²_F over m × m entries.
#[inline(always)]
pub fn norm2<T: Real>(gamma: impl Fn(usize, usize) -> T + Copy, m: usize) -> T {
    inner(gamma, gamma, m)
}

impl Gain {
    /// A fixed gain Γ = `gamma` I.
    pub fn fixed(gamma: f64) -> Gain {
        Gain {
            gamma0: gamma,
            update: GainUpdate::Fixed,
            projection_r0: None,
            reset: None,
            normalization_r: None,
        }
    }

    /// The covariance update (eq. 12) from Γ(0) = `gamma0` I.
    pub fn covariance(gamma0: f64, beta: f64, eta: f64) -> Gain {
        Gain {
            update: GainUpdate::Covariance(Covariance {
                beta,
                eta,
                normalized_r: None,
            }),
            ..Gain::fixed(gamma0)
        }
    }

    /// The gain normalization (eq. 41) of a fixed Γ = `gamma` I with R = `r` I.
    pub fn normalized(gamma: f64, r: f64) -> Gain {
        Gain {
            normalization_r: Some(r),
            ..Gain::fixed(gamma)
        }
    }

    /// Short name of the adjustment, as the CLI's `--gain` spells it.
    pub fn kind(&self) -> &'static str {
        match (self.update, self.normalization_r) {
            (GainUpdate::Covariance(_), _) => "covariance",
            (GainUpdate::Fixed, Some(_)) => "normalization",
            (GainUpdate::Fixed, None) => "fixed",
        }
    }

    /// The covariance update's parameters, if Γ has one.
    pub fn covariance_update(&self) -> Option<Covariance<f64>> {
        match self.update {
            GainUpdate::Covariance(c) => Some(c),
            GainUpdate::Fixed => None,
        }
    }

    /// Checks every adjustment's parameters; with `m` basis functions, also that projection's
    /// bound holds Γ(0) and the reset's Γc.
    pub(super) fn validate(&self, m: Option<usize>) -> Result<(), LawError> {
        Rule::Positive.check("gamma", self.gamma0)?;
        let covariance = self.covariance_update();
        if let Some(c) = covariance {
            c.validate()?;
        }
        normalization::validate(self.normalization_r)?;
        if let Some(r0) = self.projection_r0 {
            let gamma_c = self.reset.and_then(|r| r.gamma_c);
            let starts: Vec<(&str, f64)> = std::iter::once(("Γ(0)", self.gamma0))
                .chain(gamma_c.map(|gc| ("the reset's Γc", gc)))
                .collect();
            projection::validate(r0, covariance.is_some(), &starts, m)?;
        }
        if let Some(reset) = self.reset {
            reset.validate(covariance.is_some())?;
        }
        Ok(())
    }
}

//! The adaptive gain Γ and how it changes: fixed, or covariance-adjusted (eq. 12, or eq. 39
//! normalized), with projection (eq. 38) and reset (eq. 40); and the gain normalization the law
//! sees (eqs. 41, 42).
//!
//! Each adjustment is a unit in its own file: its parameters' checks and its maths, written
//! once against [`crate::law::Real`], which the closed loop flies on lanes:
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
/// adjustments work from, computed in one order, so that every block width gets the same bits
/// from them. Each sum starts from its first product and adds the others with fused
/// multiply-adds ([`dot`]): half the operations of products and sums, and one rounding a term.
///
/// ΓΦ into `out` (m numbers).
#[inline(always)]
pub fn gamma_times<T: Real>(gamma: impl Fn(usize, usize) -> T, phi: &[T], out: &mut [T]) {
    for (i, o) in out.iter_mut().enumerate() {
        *o = dot(phi.len(), |j| (gamma(i, j), phi[j]));
    }
}

/// Σ a_k b_k over k < n (n ≥ 1) of the pairs `term(k)`: a_0 b_0, then fused multiply-adds.
#[inline(always)]
pub fn dot<T: Real>(n: usize, term: impl Fn(usize) -> (T, T)) -> T {
    let (a, b) = term(0);
    let mut s = a * b;
    for k in 1..n {
        let (a, b) = term(k);
        s = a.mul_add(b, s);
    }
    s
}

/// vᵀ Γ v, as vᵀ (Γ v), each sum as [`dot`] forms it. (Loops, not [`dot`] in [`dot`]: the
/// compiler left the inner closure a call of its own.)
#[allow(clippy::needless_range_loop)]
#[inline(always)]
pub fn quadratic<T: Real>(gamma: impl Fn(usize, usize) -> T, v: &[T]) -> T {
    let mut q = T::splat(0.0);
    for i in 0..v.len() {
        let mut gv = gamma(i, 0) * v[0];
        for j in 1..v.len() {
            gv = gamma(i, j).mul_add(v[j], gv);
        }
        q = if i == 0 {
            v[0] * gv
        } else {
            v[i].mul_add(gv, q)
        };
    }
    q
}

/// ⟨A, B⟩_F = Σ A_ij B_ij over m × m entries, row by row, as [`dot`] forms a sum.
#[inline(always)]
pub fn inner<T: Real>(a: impl Fn(usize, usize) -> T, b: impl Fn(usize, usize) -> T, m: usize) -> T {
    let mut s = a(0, 0) * b(0, 0);
    for j in 1..m {
        s = a(0, j).mul_add(b(0, j), s);
    }
    // Row by row (no division of a flat index: m may be known only at run time).
    for i in 1..m {
        for j in 0..m {
            s = a(i, j).mul_add(b(i, j), s);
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The products by hand on Γ = [[2, 1, 0], [1, 3, -1], [0, -1, 4]] and v = (1, 2, -1),
    /// integers, so that every rounding is exact: Γv = (4, 8, -6), vᵀΓv = 4 + 16 + 6 = 26,
    /// ‖Γ‖² = 4 + 9 + 16 + 2 (1 + 1) = 33, and ⟨Γ, I⟩ = tr Γ = 9.
    #[test]
    fn the_products_of_the_gain_by_hand() {
        let g = [[2.0, 1.0, 0.0], [1.0, 3.0, -1.0], [0.0, -1.0, 4.0]];
        let gamma = |i: usize, j: usize| g[i][j];
        let v = [1.0, 2.0, -1.0];
        let mut gv = [0.0; 3];
        gamma_times(gamma, &v, &mut gv);
        assert_eq!(gv, [4.0, 8.0, -6.0]);
        assert_eq!(quadratic(gamma, &v), 26.0);
        assert_eq!(norm2(gamma, 3), 33.0);
        let identity = |i: usize, j: usize| if i == j { 1.0 } else { 0.0 };
        assert_eq!(inner(gamma, identity, 3), 9.0);
        assert_eq!(dot(1, |_| (3.0, -2.0)), -6.0);
    }

    /// Each sum is fused as the kernel's: a_0 b_0 rounded, then each further term added in
    /// one rounding. With e = 2⁻³⁰, 1 · 1 - (1 - e)(1 + e) is exactly e² = 2⁻⁶⁰ fused; with
    /// the product rounded first (1 - 2⁻⁶⁰ rounds to 1) it would be 0.
    #[test]
    fn sums_are_fused_after_their_first_product() {
        let e = 2f64.powi(-30);
        let (a, b) = ([1.0, -(1.0 - e)], [1.0, 1.0 + e]);
        assert_eq!(dot(2, |k| (a[k], b[k])), 2f64.powi(-60));
    }
}

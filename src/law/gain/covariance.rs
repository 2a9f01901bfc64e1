//! The covariance adjustment of the gain (eq. 12): Γ̇ = β Γ - η Γ Φ Φᵀ Γ, and its normalized
//! form (eq. 39), Γ̇ = β Γ - η Γ Φ Φᵀ Γ / (1 + Φᵀ R Φ) with R = r I.

use super::normalization;
use crate::law::{LawError, Real, Rule};

/// The covariance update's parameters, as `f64` (a controller's) or as lanes (a block's).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Covariance<T> {
    /// The forgetting factor β.
    pub beta: T,
    /// The update's weight η.
    pub eta: T,
    /// R = `normalized_r` I for eq. 39; none for eq. 12.
    pub normalized_r: Option<T>,
}

impl<T: Real> Covariance<T> {
    /// η / (1 + Φᵀ R Φ) at the basis Φ: the weight of the update's Γ Φ Φᵀ Γ term.
    #[inline(always)]
    pub fn weight(&self, phi: &[T]) -> T {
        self.eta * normalization::factor(self.normalized_r, phi)
    }

    /// Row i's factor of the update's Γ Φ Φᵀ Γ term, -weight (ΓΦ)_i, given the
    /// [`Covariance::weight`]: computed once a row for [`Covariance::gamma_dot`].
    #[inline(always)]
    pub fn row(&self, weight: T, gphi_i: T) -> T {
        -(weight * gphi_i)
    }

    /// Entry (i, j) of Γ̇ run at `rate` (projection's fraction of it, 1 when free), given row
    /// i's [`Covariance::row`] factor and ΓΦ: rate (β Γ_ij - weight (ΓΦ)_i (ΓΦ)_j), the
    /// second term fused. Γ is symmetric, so Γ Φ Φᵀ Γ = (ΓΦ)(ΓΦ)ᵀ.
    #[inline(always)]
    pub fn gamma_dot(&self, rate: T, row_i: T, gamma_ij: T, gphi_j: T) -> T {
        rate * row_i.mul_add(gphi_j, self.beta * gamma_ij)
    }

    /// ⟨Γ, Γ̇⟩_F = β ‖Γ‖² - weight (ΓΦ)ᵀ Γ (ΓΦ): positive where the update raises ‖Γ‖_F
    /// (projection's test, eq. 38).
    #[inline(always)]
    pub fn direction(&self, weight: T, gamma_norm2: T, gphi_gamma_gphi: T) -> T {
        self.beta * gamma_norm2 - weight * gphi_gamma_gphi
    }

    /// The rate at which the update's own term pulls Γ along Φ, 2 weight ΦᵀΓΦ: a bound for the
    /// integrator's stiffness estimate.
    #[inline(always)]
    pub fn stiffness(&self, weight: T, phi_gamma_phi: T) -> T {
        T::splat(2.0) * weight * phi_gamma_phi
    }
}

impl Covariance<f64> {
    pub(super) fn validate(&self) -> Result<(), LawError> {
        Rule::NonNegative.check("beta", self.beta)?;
        Rule::NonNegative.check("eta", self.eta)?;
        normalization::validate(self.normalized_r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eq. 12 by hand on Γ = diag(2, 3), Φ = (1, 1): Γ Φ = (2, 3), so with β = 0.5 and
    /// η = 0.1, Γ̇ = 0.5 Γ - 0.1 (2, 3)(2, 3)ᵀ.
    #[test]
    fn eq_12_at_a_given_gain() {
        let c = Covariance {
            beta: 0.5,
            eta: 0.1,
            normalized_r: None,
        };
        let w = c.weight(&[1.0, 1.0]);
        assert_eq!(w, 0.1);
        let close = |a: f64, b: f64| (a - b).abs() < 1e-15;
        let (row_0, row_1) = (c.row(w, 2.0), c.row(w, 3.0));
        assert!(close(c.gamma_dot(1.0, row_0, 2.0, 2.0), 1.0 - 0.4));
        assert!(close(c.gamma_dot(1.0, row_0, 0.0, 3.0), -0.6));
        assert!(close(c.gamma_dot(1.0, row_1, 3.0, 3.0), 1.5 - 0.9));
        assert!(close(c.gamma_dot(0.5, row_1, 3.0, 3.0), 0.5 * (1.5 - 0.9)));
        // ⟨Γ, Γ̇⟩ = 0.5 · 13 - 0.1 · (2, 3) Γ (2, 3)ᵀ = 6.5 - 0.1 · 35.
        assert!(close(c.direction(w, 13.0, 35.0), 3.0));
        // Eq. 39 with R = I: the weight is η / (1 + ΦᵀΦ) = 0.1 / 3.
        let n = Covariance {
            normalized_r: Some(1.0),
            ..c
        };
        assert!(close(n.weight(&[1.0, 1.0]), 0.1 / 3.0));
    }
}

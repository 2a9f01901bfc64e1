//! Gain normalization (eqs. 41, 42): the law uses Γn = Γ / (1 + Φᵀ R Φ) with R = r I; the same
//! factor normalizes the covariance update of eq. 39.

use crate::law::{LawError, Real, Rule};

/// 1 / (1 + r ΦᵀΦ), the factor of R = r I; 1 without normalization.
#[inline(always)]
pub fn factor<T: Real>(r: Option<T>, phi: &[T]) -> T {
    let one = T::splat(1.0);
    let Some(r) = r else {
        return one;
    };
    let mut s = T::splat(0.0);
    for p in phi {
        s = s + *p * *p;
    }
    one / (one + r * s)
}

pub(super) fn validate(r: Option<f64>) -> Result<(), LawError> {
    r.map_or(Ok(()), |r| Rule::Positive.check("norm_r", r))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_factor_is_one_over_one_plus_phi_r_phi() {
        // Φ = (1, 2, 2): ΦᵀΦ = 9, so with r = 1/3 the factor is 1 / (1 + 3).
        assert_eq!(factor(Some(1.0 / 3.0), &[1.0, 2.0, 2.0]), 0.25);
        assert_eq!(factor(None, &[1.0, 2.0, 2.0]), 1.0);
    }
}

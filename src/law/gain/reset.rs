//! Reset of the covariance gain (eq. 40): Γ ← Γc when the tracking error's norm ‖e‖ rises
//! above a threshold. It re-arms once ‖e‖ is back at or below it, so one excursion resets
//! once. The loop decides; its twin follows.

use crate::law::{Cond, LawError, Real, Rule};

/// The reset's settings.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reset {
    /// Threshold on the Euclidean norm of the tracking error e.
    pub threshold: f64,
    /// Γc = `gamma_c` I; `None` resets to Γ(0).
    pub gamma_c: Option<f64>,
}

impl Reset {
    pub(super) fn validate(&self, covariance: bool) -> Result<(), LawError> {
        Rule::Positive.check("reset_threshold", self.threshold)?;
        if let Some(gc) = self.gamma_c {
            Rule::Positive.check("gamma_c", gc)?;
        }
        if !covariance {
            return Err(LawError::Invalid(
                "a gain reset (eq. 40) restarts the covariance update; use the covariance gain \
                 or drop the reset"
                    .into(),
            ));
        }
        Ok(())
    }
}

/// ‖e‖ = ‖xm - x‖, the norm the reset watches.
#[inline(always)]
pub fn error_norm<T: Real>(xm: &[T], x: &[T]) -> T {
    let mut e2 = T::splat(0.0);
    for (xm, x) in xm.iter().zip(x) {
        let e = *xm - *x;
        e2 = e2 + e * e;
    }
    e2.sqrt()
}

/// Whether the reset fires at ‖e‖ = `e_norm`, and how `armed` changes: it fires where ‖e‖ is
/// above `threshold` while armed, disarming, and re-arms where ‖e‖ is at or below it.
#[inline(always)]
pub fn fires<T: Real>(armed: &mut T::Cond, e_norm: T, threshold: T) -> T::Cond {
    let over = e_norm.gt(threshold);
    *armed = armed.or(over.not());
    let fire = over.and(*armed);
    *armed = armed.and(fire.not());
    fire
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_excursion_resets_once() {
        let mut armed = true;
        let fired: Vec<bool> = [0.1, 0.3, 0.4, 0.3, 0.2, 0.25, 0.5]
            .into_iter()
            .map(|e| fires(&mut armed, e, 0.2))
            .collect();
        assert_eq!(fired, [false, true, false, false, false, true, false]);
        assert_eq!(error_norm(&[3.0, 0.0], &[0.0, 4.0]), 5.0);
    }
}

//! Projection of the covariance-updated gain (eq. 38): ‖Γ‖_F stays within R0. Over a step
//! that would carry Γ out of the bound, the update runs at a fraction of its rate: the larger
//! of the fraction of the step along which ‖Γ‖ reaches R0 ([`along_chord`]) and the rate at
//! which the update turns tangent to the bound ([`to_tangent`]); what rounding leaves outside
//! is scaled back onto it ([`back_on_bound`]).
//!
//! Both simulators fly these functions: the scalar one on `f64` with branches, the kernel on
//! lanes with masks.

use crate::law::{Cond, LawError, Real, Rule};

/// Whether a free step needs projecting: it ended outside the bound (‖Γ‖² > R0²) and raised
/// ‖Γ‖ (from `old2` to `new2`).
#[inline(always)]
pub fn needed<T: Real>(old2: T, new2: T, bound2: T) -> T::Cond {
    new2.gt(bound2).and(new2.gt(old2))
}

/// The fraction α ∈ [0, 1] of the step ΔΓ along which ‖Γ + α ΔΓ‖² reaches R0² from inside
/// (the root in (0, 1) of a α² + 2 b α + c, a = ‖ΔΓ‖², b = ⟨Γ, ΔΓ⟩, c = ‖Γ‖² - R0² < 0); 0
/// where the step starts on or outside the bound.
#[inline(always)]
pub fn along_chord<T: Real>(a: T, b: T, c: T) -> T {
    let (zero, one) = (T::splat(0.0), T::splat(1.0));
    let inside = zero.gt(c);
    // Outside, a is not used (and may be 0).
    let a = T::select(inside, a, one);
    let root = ((b * b - a * c).sqrt() - b) / a;
    T::select(inside, root.max(zero).min(one), zero)
}

/// The rate r ∈ [0, 1] at which the update turns tangent to the bound, from ⟨Γ, Γ̇⟩ with the
/// gain held (`d_held`) and free (`d_free`) over the step: 0 where the held step already
/// points outward, 1 where the free one does not, and in between where the linear
/// interpolation of the two crosses 0.
#[inline(always)]
pub fn to_tangent<T: Real>(d_held: T, d_free: T) -> T {
    let (zero, one) = (T::splat(0.0), T::splat(1.0));
    let outward = zero.le(d_held);
    let turned = d_free.le(zero);
    let denominator = T::select(outward.or(turned), one, d_held - d_free);
    T::select(outward, zero, T::select(turned, one, d_held / denominator))
}

/// The scale R0 / ‖Γ‖ that puts Γ back on the bound where it ended outside it, else 1.
#[inline(always)]
pub fn back_on_bound<T: Real>(norm2: T, r0: T) -> T {
    T::select(norm2.gt(r0 * r0), r0 / norm2.sqrt(), T::splat(1.0))
}

/// Projection bounds a covariance-updated gain, and Γ(0) = γ0 I and the reset's Γc = γc I
/// must start inside it: on `m` basis functions ‖γ I‖_F = γ √m.
pub(super) fn validate(
    r0: f64,
    covariance: bool,
    starts: &[(&str, f64)],
    m: Option<usize>,
) -> Result<(), LawError> {
    Rule::Positive.check("projection_r0", r0)?;
    if !covariance {
        return Err(LawError::Invalid(
            "projection (eq. 38) bounds a covariance-updated gain; use the covariance gain or \
             drop projection_r0"
                .into(),
        ));
    }
    let Some(m) = m else {
        return Ok(());
    };
    let root_m = (m as f64).sqrt();
    for &(what, gamma) in starts {
        let norm = gamma * root_m;
        if norm > r0 {
            return Err(LawError::Param {
                name: "projection_r0",
                message: format!(
                    "= {r0} is below the Frobenius norm of {what} = {gamma} I, which is {gamma} \
                     * sqrt({m}) = {norm:.6} on {m} basis functions; projection (eq. 38) bounds \
                     ||Γ||_F by R0: raise it to at least {norm:.6} or lower {what}"
                ),
            });
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chord_reaches_the_bound() {
        // Γ = (3, 0) moving by ΔΓ = (2, 0) against R0 = 4: ‖Γ + α ΔΓ‖ = 4 at α = 1/2.
        let (gamma, delta, r0) = ([3.0, 0.0], [2.0, 0.0], 4.0);
        let dot = |a: [f64; 2], b: [f64; 2]| a[0] * b[0] + a[1] * b[1];
        let c = dot(gamma, gamma) - r0 * r0;
        assert_eq!(along_chord(dot(delta, delta), dot(gamma, delta), c), 0.5);
        // From on the bound, nothing of the step is free.
        assert_eq!(along_chord(4.0, 8.0, 0.0), 0.0);
        assert!(needed(9.0, 25.0, 16.0) && !needed(25.0, 25.0, 16.0) && !needed(9.0, 16.0, 16.0));
    }

    #[test]
    fn the_rate_turns_the_update_tangent() {
        assert_eq!(to_tangent(1.0, 2.0), 0.0);
        assert_eq!(to_tangent(-1.0, -2.0), 1.0);
        // ⟨Γ, Γ̇⟩ linear in the rate: -1 held, 3 free, 0 at a quarter.
        assert_eq!(to_tangent(-1.0, 3.0), 0.25);
        assert_eq!(back_on_bound(25.0, 4.0), 0.8);
        assert_eq!(back_on_bound(9.0, 4.0), 1.0);
    }
}

//! The optimal control modification (eqs. 9, 11, 63): Θ̇ = -Γ Φ [eᵀ P - ν Φᵀ Θ Bᵀ P Am⁻¹] B.

use super::{AdaptiveLaw, GainSize, Param, Real, Rule, Tracking};

/// The optimal control modification with weighting ν ≥ 0 (ν = 0 is MRAC).
#[derive(Clone, Copy, Debug)]
pub struct Ocm;

impl AdaptiveLaw for Ocm {
    const NAME: &'static str = "ocm";
    const ABOUT: &'static str = "optimal control modification (eq. 9)";
    const PARAMS: &'static [Param] = &[Param {
        name: "nu",
        help: "Weighting ν of the optimal control modification",
        default: Some(0.2),
        rule: Rule::NonNegative,
    }];

    /// g = Bᵀ P e - ν Wᵀ Θᵀ Φ.
    #[inline(always)]
    fn signal<T: Real>(p: &[T], at: &impl Tracking<T>, k: usize) -> T {
        at.s(k) - p[0] * at.w_theta_phi(k)
    }

    /// The damping of Θ by ν Γn Φ Φᵀ Θ W: ν Φᵀ Γn Φ ρ(W).
    #[inline(always)]
    fn stiffness<T: Real>(p: &[T], _at: &impl Tracking<T>, gain: &GainSize<T>) -> T {
        p[0] * gain.phi_gamma_phi * T::splat(gain.w)
    }
}

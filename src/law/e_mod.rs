//! e-modification: Θ̇ = -Γ (Φ eᵀ P B + μ ‖eᵀ P B‖ Θ), leakage that grows with the error.

use super::{AdaptiveLaw, Param, Real, Rule, Tracking};

/// e-modification with leakage μ ≥ 0.
#[derive(Clone, Copy, Debug)]
pub struct EMod;

impl AdaptiveLaw for EMod {
    const NAME: &'static str = "e-mod";
    const ABOUT: &'static str = "e-modification: leakage μ ‖eᵀ P B‖ Θ";
    const PARAMS: &'static [Param] = &[Param {
        name: "mu",
        help: "Leakage μ of e-modification",
        default: None,
        rule: Rule::NonNegative,
    }];
    const LEAKS: bool = true;

    #[inline(always)]
    fn leakage<T: Real>(p: &[T], at: &impl Tracking<T>) -> T {
        p[0] * at.s_norm()
    }
}

//! σ-modification: Θ̇ = -Γ (Φ eᵀ P B + σ Θ), a constant leakage.

use super::{AdaptiveLaw, Param, Real, Rule, Tracking};

/// σ-modification with leakage σ ≥ 0.
#[derive(Clone, Copy, Debug)]
pub struct SigmaMod;

impl AdaptiveLaw for SigmaMod {
    const NAME: &'static str = "sigma-mod";
    const ABOUT: &'static str = "σ-modification: constant leakage σ Θ";
    const PARAMS: &'static [Param] = &[Param {
        name: "sigma",
        help: "Leakage σ of σ-modification",
        default: None,
        rule: Rule::NonNegative,
    }];
    const LEAKS: bool = true;

    #[inline(always)]
    fn leakage<T: Real>(p: &[T], _at: &impl Tracking<T>) -> T {
        p[0]
    }
}

//! Standard model-reference adaptive control: Θ̇ = -Γ Φ eᵀ P B.

use super::AdaptiveLaw;

/// Standard MRAC, the trait's defaults: error signal Bᵀ P e, no leakage.
#[derive(Clone, Copy, Debug)]
pub struct Mrac;

impl AdaptiveLaw for Mrac {
    const NAME: &'static str = "mrac";
    const ABOUT: &'static str = "standard model-reference adaptive control";
}

//! No adaptation: Θ stays at Θ(0) = 0, and the loop is the nominal linear controller.

use super::AdaptiveLaw;

/// The nominal controller alone.
#[derive(Clone, Copy, Debug)]
pub struct NoAdaptation;

impl AdaptiveLaw for NoAdaptation {
    const NAME: &'static str = "none";
    const ABOUT: &'static str = "no adaptation: the nominal controller alone";
    const ADAPTS: bool = false;
}

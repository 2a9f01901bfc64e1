//! The adaptive gain Γ and how it changes: fixed, covariance-adjusted (eq. 12), with projection
//! (eq. 38), normalized covariance (eq. 39), reset (eq. 40), and gain normalization (eqs. 41, 42).

use super::{LawError, non_negative, positive};

/// How Γ evolves between resets.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GainUpdate {
    /// Γ̇ = 0.
    Fixed,
    /// Γ̇ = β Γ - η Γ Φ Φᵀ Γ / (1 + Φᵀ R Φ), with R = `normalized_r` I for eq. 39 and the
    /// denominator 1 without it (eq. 12).
    Covariance {
        beta: f64,
        eta: f64,
        normalized_r: Option<f64>,
    },
}

/// Reset of the covariance gain (eq. 40): Γ ← Γc when ‖e‖ rises above `threshold`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Reset {
    /// Threshold on the Euclidean norm of the tracking error e.
    pub threshold: f64,
    /// Γc = `gamma_c` I; `None` resets to Γ(0).
    pub gamma_c: Option<f64>,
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
            update: GainUpdate::Covariance {
                beta,
                eta,
                normalized_r: None,
            },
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
            (GainUpdate::Covariance { .. }, _) => "covariance",
            (GainUpdate::Fixed, Some(_)) => "normalization",
            (GainUpdate::Fixed, None) => "fixed",
        }
    }

    /// Projection keeps ‖Γ‖_F ≤ R0, so Γ(0) and the reset's Γc must start inside the bound; on
    /// `m` basis functions ‖γ I‖_F = γ √m.
    pub(super) fn validate_projection(&self, m: usize) -> Result<(), LawError> {
        let Some(r0) = self.projection_r0 else {
            return Ok(());
        };
        let root_m = (m as f64).sqrt();
        let starts = std::iter::once(("Γ(0)", self.gamma0)).chain(
            self.reset
                .and_then(|r| r.gamma_c)
                .map(|gc| ("the reset's Γc", gc)),
        );
        for (what, gamma) in starts {
            let norm = gamma * root_m;
            if norm > r0 {
                return Err(LawError::Invalid(format!(
                    "projection_r0 = {r0} is below the Frobenius norm of {what} = {gamma} I, \
                     which is {gamma} * sqrt({m}) = {norm:.6} on {m} basis functions; projection \
                     (eq. 38) bounds ||Γ||_F by R0: raise it to at least {norm:.6} or lower {what}"
                )));
            }
        }
        Ok(())
    }

    pub(super) fn validate(&self) -> Result<(), LawError> {
        positive("gamma", self.gamma0)?;
        if let GainUpdate::Covariance {
            beta,
            eta,
            normalized_r,
        } = self.update
        {
            non_negative("beta", beta)?;
            non_negative("eta", eta)?;
            if let Some(r) = normalized_r {
                positive("norm_r", r)?;
            }
        }
        if let Some(r) = self.normalization_r {
            positive("norm_r", r)?;
        }
        let covariance = matches!(self.update, GainUpdate::Covariance { .. });
        if let Some(r0) = self.projection_r0 {
            positive("projection_r0", r0)?;
            if !covariance {
                return Err(LawError::Invalid(
                    "projection (eq. 38) bounds a covariance-updated gain; use the covariance \
                     gain or drop projection_r0"
                        .into(),
                ));
            }
        }
        if let Some(reset) = self.reset {
            positive("reset_threshold", reset.threshold)?;
            if let Some(gc) = reset.gamma_c {
                positive("gamma_c", gc)?;
            }
            if !covariance {
                return Err(LawError::Invalid(
                    "a gain reset (eq. 40) restarts the covariance update; use the covariance \
                     gain or drop the reset"
                        .into(),
                ));
            }
        }
        Ok(())
    }
}

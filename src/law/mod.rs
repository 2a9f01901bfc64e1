//! Adaptive laws of the paper and their adaptive-gain adjustments, and the paper's six
//! configurations as named presets.
//!
//! Every law updates Θ (m × p) from the tracking error e = xm - x and the basis Φ(x):
//!
//! | law         | Θ̇                                              | paper          |
//! |-------------|------------------------------------------------|----------------|
//! | `none`      | 0                                              | no adaptation  |
//! | `mrac`      | -Γ Φ eᵀ P B                                    | standard MRAC  |
//! | `sigma-mod` | -Γ (Φ eᵀ P B + σ Θ)                            | σ-modification |
//! | `e-mod`     | -Γ (Φ eᵀ P B + μ ‖eᵀ P B‖ Θ)                   | e-modification |
//! | `ocm`       | -Γ Φ [eᵀ P - ν Φᵀ Θ Bᵀ P Am⁻¹] B               | eq. 9, 11, 63  |
//!
//! The gain Γ is set apart in [`Gain`]: fixed, covariance-adjusted (eq. 12) with optional
//! projection (38), normalization of the update (39) and reset (40), or normalized (41, 42).

mod gain;
mod preset;
mod spec;

pub use gain::{Gain, GainUpdate, Reset};
pub use preset::{PRESETS, preset};
pub use spec::{ControllerSpec, GAIN_KINDS, GainSpec};

use crate::model::Model;

/// Errors in a law's parameters.
#[derive(Debug, thiserror::Error)]
pub enum LawError {
    #[error("{name} must be {rule}, got {value}")]
    Parameter {
        name: &'static str,
        rule: &'static str,
        value: f64,
    },
    #[error("{0}")]
    Invalid(String),
}

/// The adaptive law: how Θ moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Law {
    /// No adaptation: Θ stays at Θ(0) = 0, the nominal controller alone.
    None,
    /// Standard model-reference adaptive control.
    Mrac,
    /// σ-modification with leakage σ ≥ 0.
    SigmaMod { sigma: f64 },
    /// e-modification with leakage μ ≥ 0.
    EMod { mu: f64 },
    /// Optimal control modification with weighting ν ≥ 0 (ν = 0 is MRAC).
    Ocm { nu: f64 },
}

impl Law {
    /// The names the CLI and campaign files use.
    pub const NAMES: [&'static str; 5] = ["none", "mrac", "sigma-mod", "e-mod", "ocm"];

    pub fn name(&self) -> &'static str {
        match self {
            Law::None => "none",
            Law::Mrac => "mrac",
            Law::SigmaMod { .. } => "sigma-mod",
            Law::EMod { .. } => "e-mod",
            Law::Ocm { .. } => "ocm",
        }
    }

    /// The weighting ν of the optimal control modification, 0 for the other laws.
    pub fn nu(&self) -> f64 {
        match self {
            Law::Ocm { nu } => *nu,
            _ => 0.0,
        }
    }

    fn validate(&self) -> Result<(), LawError> {
        match *self {
            Law::SigmaMod { sigma } => non_negative("sigma", sigma),
            Law::EMod { mu } => non_negative("mu", mu),
            Law::Ocm { nu } => non_negative("nu", nu),
            Law::None | Law::Mrac => Ok(()),
        }
    }
}

/// A complete adaptive controller: the law and its gain.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Controller {
    pub law: Law,
    pub gain: Gain,
}

impl Controller {
    /// Checks every parameter on `model`; returns warnings for settings that are allowed but
    /// outside the paper's theory.
    pub fn validate(&self, model: &Model) -> Result<Vec<String>, LawError> {
        self.law.validate()?;
        self.gain.validate()?;
        self.gain.validate_projection(model.plant.m())?;
        let design = &model.design;
        let mut warnings = Vec::new();
        if let (GainUpdate::Covariance { eta, .. }, true) =
            (self.gain.update, self.law != Law::None)
        {
            let nu = self.law.nu();
            let bound = nu * design.lambda_min_c();
            if eta >= bound {
                warnings.push(format!(
                    "eta = {eta} breaks Theorem 1's condition eta < nu * lambda_min(B' Am^-T Q \
                     Am^-1 B) = {nu} * {:.4} = {bound:.4}; the ultimate bound (eq. 13) does not \
                     hold for this configuration",
                    design.lambda_min_c()
                ));
            }
        }
        Ok(warnings)
    }

    /// True when Θ never moves, so the loop is the nominal linear controller.
    pub fn is_adaptive(&self) -> bool {
        self.law != Law::None
    }
}

fn non_negative(name: &'static str, value: f64) -> Result<(), LawError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(LawError::Parameter {
            name,
            rule: "a finite number >= 0",
            value,
        })
    }
}

fn positive(name: &'static str, value: f64) -> Result<(), LawError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(LawError::Parameter {
            name,
            rule: "a finite number > 0",
            value,
        })
    }
}

impl std::fmt::Display for Controller {
    /// A one-line description: `ocm (nu 0.2), covariance gain (gamma 3000, eta 0.4, beta 0)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.law {
            Law::None => return f.write_str("none (no adaptation)"),
            Law::Mrac => f.write_str("mrac")?,
            Law::SigmaMod { sigma } => write!(f, "sigma-mod (sigma {sigma})")?,
            Law::EMod { mu } => write!(f, "e-mod (mu {mu})")?,
            Law::Ocm { nu } => write!(f, "ocm (nu {nu})")?,
        }
        let g = &self.gain;
        write!(f, ", {} gain (gamma {}", g.kind(), g.gamma0)?;
        if let GainUpdate::Covariance {
            beta,
            eta,
            normalized_r,
        } = g.update
        {
            write!(f, ", eta {eta}, beta {beta}")?;
            if let Some(r) = normalized_r {
                write!(f, ", normalized with R {r}")?;
            }
        }
        if let Some(r) = g.normalization_r {
            write!(f, ", R {r}")?;
        }
        if let Some(r0) = g.projection_r0 {
            write!(f, ", projection R0 {r0}")?;
        }
        if let Some(reset) = g.reset {
            write!(f, ", reset above |e| {}", reset.threshold)?;
            if let Some(gc) = reset.gamma_c {
                write!(f, " to gamma {gc}")?;
            }
        }
        f.write_str(")")
    }
}

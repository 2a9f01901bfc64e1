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
//! Each law is a unit, written once in its own file against [`AdaptiveLaw`], and listed in
//! [`LAWS`]; its parameters make the CLI's flags and the campaign files' keys.
//!
//! The gain Γ is set apart in [`Gain`]: fixed, covariance-adjusted (eq. 12) with optional
//! projection (38), normalization of the update (39) and reset (40), or normalized (41, 42);
//! each adjustment is a unit of its own in `gain/`, as each law is.

mod adaptive;
mod e_mod;
pub mod gain;
mod mrac;
mod none;
mod ocm;
mod preset;
mod sigma_mod;
mod spec;

pub use adaptive::Cond;
pub use adaptive::{AdaptiveLaw, GainSize, Law, LawDef, MAX_PARAMS, Param, Real, Rule, Tracking};
pub use e_mod::EMod;
pub use gain::{Covariance, Gain, GainUpdate, Reset, covariance, normalization, projection, reset};
pub use mrac::Mrac;
pub use none::NoAdaptation;
pub use ocm::Ocm;
pub use preset::{PRESETS, preset};
pub use sigma_mod::SigmaMod;
pub use spec::{ControllerSpec, GAIN_KINDS, GainSpec};

use crate::model::Model;

/// Errors in a law's parameters.
pub type LawError = crate::setting::SettingError;

/// Every law adaptmc knows, in the order `--help` lists them: the one list a new law joins.
pub const LAWS: [&dyn LawDef; 5] = [&NoAdaptation, &Mrac, &SigmaMod, &EMod, &Ocm];

/// The law of that name.
pub fn law_named(name: &str) -> Option<&'static dyn LawDef> {
    LAWS.into_iter().find(|l| l.name() == name)
}

/// The laws' names.
pub fn law_names() -> Vec<&'static str> {
    LAWS.iter().map(|l| l.name()).collect()
}

/// Every parameter name of every law, once, with the laws that have it.
pub fn law_params() -> Vec<(&'static Param, Vec<&'static str>)> {
    let mut out: Vec<(&'static Param, Vec<&'static str>)> = Vec::new();
    for law in LAWS {
        for p in law.params() {
            match out.iter_mut().find(|(q, _)| q.name == p.name) {
                Some((_, laws)) => laws.push(law.name()),
                None => out.push((p, vec![law.name()])),
            }
        }
    }
    out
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
        self.gain.validate(Some(model.plant.m()))?;
        let design = &model.design;
        let mut warnings = Vec::new();
        if let (Some(Covariance { eta, .. }), true) =
            (self.gain.covariance_update(), self.law.adapts())
        {
            let nu = self.law.ocm_nu().unwrap_or(0.0);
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
        self.law.adapts()
    }

    /// The one-line description with `threshold` written for the reset threshold: a
    /// campaign's `dispersion.reset_threshold` replaces the controller's own in every run.
    pub fn describe_reset_threshold(&self, threshold: &str) -> String {
        Described {
            controller: self,
            reset_threshold: Some(threshold),
        }
        .to_string()
    }
}

impl std::fmt::Display for Controller {
    /// A one-line description: `ocm (nu 0.2), covariance gain (gamma 3000, eta 0.4, beta 0)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let described = Described {
            controller: self,
            reset_threshold: None,
        };
        std::fmt::Display::fmt(&described, f)
    }
}

/// A controller's description, its reset threshold written as given or as its own value.
struct Described<'a> {
    controller: &'a Controller,
    reset_threshold: Option<&'a str>,
}

impl std::fmt::Display for Described<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let controller = self.controller;
        write!(f, "{}", controller.law)?;
        if !controller.law.adapts() {
            return Ok(());
        }
        let g = &controller.gain;
        write!(f, ", {} gain (gamma {}", g.kind(), g.gamma0)?;
        if let Some(Covariance {
            beta,
            eta,
            normalized_r,
        }) = g.covariance_update()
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
            match self.reset_threshold {
                Some(threshold) => write!(f, ", reset above |e| {threshold}")?,
                None => write!(f, ", reset above |e| {}", reset.threshold)?,
            }
            if let Some(gc) = reset.gamma_c {
                write!(f, " to gamma {gc}")?;
            }
        }
        f.write_str(")")
    }
}

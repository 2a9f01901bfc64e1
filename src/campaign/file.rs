//! The campaign file as written: serde structs that mirror the TOML, unknown keys rejected.
//! Values that can be dispersed are [`Param`]s: a number or a distribution table, kept with
//! their position in the file so that errors found later can name the line.

use serde::Deserialize;
use toml::Spanned;

use super::dist::Dist;
use super::sampler::SamplerKind;
use crate::law::ControllerSpec;
use crate::model::Basis;

/// A number or a distribution, with where it stands in the file.
pub type Param = Spanned<Dist>;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignFile {
    pub campaign: CampaignSection,
    #[serde(default)]
    pub sim: SimSection,
    #[serde(default)]
    pub plant: Option<Spanned<PlantSection>>,
    #[serde(default)]
    pub controller: Vec<Spanned<ControllerSpec>>,
    #[serde(default)]
    pub dispersion: DispersionSection,
    #[serde(default)]
    pub command: Option<Spanned<CommandSection>>,
    #[serde(default)]
    pub failure: Option<Spanned<FailureSection>>,
    #[serde(default)]
    pub actuator: ActuatorSection,
    #[serde(default)]
    pub noise: Option<Spanned<NoiseSection>>,
    #[serde(default)]
    pub metrics: MetricsSection,
    /// Acceptance rules, checked by `adaptmc gate` and `adaptmc nightly`.
    #[serde(default)]
    pub gate: Vec<Spanned<GateSpec>>,
}

/// An acceptance rule as written (`[[gate]]`), in a campaign file or a rules file.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GateSpec {
    /// A label for reports; a description is made when absent.
    pub name: Option<String>,
    /// A controller name, or "*" for every controller (the default).
    pub controller: Option<String>,
    /// `failure_rate`, or a metric column of the runs table.
    pub metric: String,
    pub max: Option<f64>,
    pub min: Option<f64>,
    /// For a metric: the quantile compared (0.5 the median, 1.0 the largest).
    pub quantile: Option<f64>,
    /// PASS only when the confidence bound is on the right side of the limit.
    pub confidence: Option<f64>,
    /// "baseline" (or "previous"): no statistically significant rise against a baseline run.
    pub no_regression_vs: Option<String>,
}
/// Optional metrics that cost more than a run.
#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MetricsSection {
    /// Search each (scenario, controller)'s delay margin by simulation.
    pub delay_margin: Option<Spanned<DelayMarginSection>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DelayMarginSection {
    pub max_ms: f64,
    pub resolution_ms: f64,
    /// Spacing of the first scan (default 10 ms, or max_ms when smaller).
    pub grid_ms: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CampaignSection {
    pub name: Spanned<String>,
    pub samples: Spanned<i64>,
    pub seed: Spanned<i64>,
    #[serde(default)]
    pub sampler: Option<SamplerKind>,
    #[serde(default)]
    pub confidence: Option<Spanned<f64>>,
    #[serde(default)]
    pub description: Option<String>,
    /// Run by `adaptmc nightly`.
    #[serde(default)]
    pub nightly: bool,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimSection {
    pub duration_s: Option<Spanned<f64>>,
    pub dt_s: Option<Spanned<f64>>,
    pub integrator: Option<Spanned<String>>,
    pub divergence_norm: Option<Spanned<f64>>,
    /// Most sub-steps a stiff step may be split into (1: never).
    pub max_substeps: Option<Spanned<i64>>,
    /// Longest an undecided run may fly on (s).
    pub extend_until_decided_s: Option<Spanned<f64>>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// `gtm-pitch`, or absent with explicit matrices.
    pub preset: Option<String>,
    pub a: Option<Vec<Vec<f64>>>,
    pub b: Option<Vec<Vec<f64>>>,
    /// m × p, rows by basis function.
    pub theta_star: Option<Vec<Vec<f64>>>,
    pub basis: Option<Basis>,
    pub kx: Option<Vec<Vec<f64>>>,
    pub kr: Option<Vec<Vec<f64>>>,
    pub q: Option<Vec<Vec<f64>>>,
    /// Reference-model damping and frequency of the gtm-pitch design.
    pub zeta: Option<f64>,
    pub omega_n: Option<f64>,
    pub state_names: Option<Vec<String>>,
    pub tracked: Option<usize>,
    pub rate: Option<usize>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DispersionSection {
    pub theta_star_scale: Option<Param>,
    /// Per component of Θ* (m × p flattened by column), replacing the plant's.
    pub theta_star: Option<Vec<Param>>,
    pub delay_ms: Option<Param>,
    /// Command amplitude (rad).
    pub step_rad: Option<Param>,
    pub reset_threshold: Option<Param>,
    pub x0: Option<Vec<Param>>,
    pub xm0: Option<Vec<Param>>,
    /// Time the uncertainty appears (before it, Θ* = 0).
    pub uncertainty_onset_s: Option<Param>,
    /// Time of a second change of the uncertainty, to Θ* · change_scale.
    pub change_at_s: Option<Param>,
    pub change_scale: Option<Param>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandSection {
    pub kind: Option<String>,
    pub start_s: Option<Param>,
    pub width_s: Option<Param>,
    pub period_s: Option<Param>,
    pub frequency_hz: Option<Param>,
    pub f0_hz: Option<Param>,
    pub f1_hz: Option<Param>,
    pub sweep_s: Option<Param>,
    pub hold_min_s: Option<Param>,
    pub hold_max_s: Option<Param>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FailureSection {
    pub require_bounded: Option<bool>,
    /// A limit cycle above this amplitude (rad) fails.
    pub limit_cycle_max_amplitude_rad: Option<f64>,
    pub max_abs_e: Option<f64>,
    pub max_abs_theta_error_rad: Option<f64>,
    pub max_abs_q: Option<f64>,
    pub max_abs_u: Option<f64>,
    pub l2_e: Option<f64>,
    pub ise_theta: Option<f64>,
}

#[derive(Debug, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorSection {
    pub position_limit_rad: Option<Param>,
    pub rate_limit_rad_s: Option<Param>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseSection {
    /// Standard deviation of the measurement noise of each state.
    pub std: Vec<Param>,
}

//! Command-line definitions (clap) and nothing else: values are checked here only for their
//! form (a finite number, a known name); `app` resolves them into settings.

use std::path::PathBuf;

use clap::builder::TypedValueParser;
use clap::{Args, Parser, Subcommand};

use crate::law::{GAIN_KINDS, Law, PRESETS};
use crate::sim::Integrator;

/// Batch Monte Carlo robustness analysis of adaptive flight-control laws (MRAC and the optimal
/// control modification with covariance-adjusted or normalized adaptive gains).
#[derive(Debug, Parser)]
#[command(name = "adaptmc", version, about, long_about = None)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// Fly one closed loop and print its metrics.
    Simulate(SimulateArgs),
    /// Time-delay margins of one controller: analytic, Γ → ∞ limit, and by simulation.
    Margin(MarginArgs),
    /// Reproduce a result of the paper.
    Reproduce(ReproduceArgs),
}

/// The controller: a preset, optionally with parameters changed.
#[derive(Debug, Clone, Args)]
pub struct ControllerArgs {
    /// Controller preset (the paper's six configurations).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(PRESETS.map(|(n, _)| n)))]
    pub controller: String,
    /// Replace the preset's adaptive law.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(Law::NAMES))]
    pub law: Option<String>,
    /// Replace the preset's gain adjustment (covariance: eq. 12; normalization: eqs. 41-42).
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(GAIN_KINDS))]
    pub gain: Option<String>,
    /// Initial adaptive gain: Γ(0) = GAMMA·I.
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub gamma: Option<f64>,
    /// Optimal control modification weighting ν (ocm law).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub nu: Option<f64>,
    /// σ-modification leakage (sigma-mod law).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub sigma: Option<f64>,
    /// e-modification leakage (e-mod law).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub mu: Option<f64>,
    /// Covariance update weight η (eq. 12).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub eta: Option<f64>,
    /// Covariance forgetting factor β (eq. 12).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub beta: Option<f64>,
    /// Normalization weight R = NORM_R·I (eqs. 41-42; with the covariance gain, eq. 39).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub norm_r: Option<f64>,
    /// Projection bound R0 on the Frobenius norm of Γ (eq. 38, covariance gain).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub projection_r0: Option<f64>,
    /// Reset Γ to Γc when ‖e‖ rises above this (eq. 40, covariance gain).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub reset_threshold: Option<f64>,
    /// Reset gain Γc = GAMMA_C·I (default Γ(0)).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub gamma_c: Option<f64>,
}

/// The plant: the paper's aircraft with its uncertainty scaled.
#[derive(Debug, Clone, Args)]
pub struct PlantArgs {
    /// Multiplies the paper's uncertainty Θ* = [0.4, 0, -0.3071].
    #[arg(long, default_value_t = 1.0, value_parser = finite, allow_negative_numbers = true)]
    pub theta_star_scale: f64,
    /// Pitch-attitude step command amplitude (rad), applied at t = 0.
    #[arg(long, default_value_t = 0.1, value_parser = finite, allow_negative_numbers = true)]
    pub step_rad: f64,
}

/// How runs are integrated.
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// Run length (s).
    #[arg(long, value_parser = finite, allow_negative_numbers = true)]
    pub duration_s: Option<f64>,
    /// Fixed integration step (s).
    #[arg(long, default_value_t = 0.001, value_parser = finite, allow_negative_numbers = true)]
    pub dt_s: f64,
    /// Fixed-step integrator.
    #[arg(long, default_value = "rk4", value_parser = clap::builder::PossibleValuesParser::new(Integrator::NAMES).map(|s| s.parse::<Integrator>().expect("listed")))]
    pub integrator: Integrator,
}

#[derive(Debug, Args)]
pub struct SimulateArgs {
    #[command(flatten)]
    pub controller: ControllerArgs,
    #[command(flatten)]
    pub plant: PlantArgs,
    #[command(flatten)]
    pub sim: SimArgs,
    /// Input time delay td (ms).
    #[arg(long, default_value_t = 0.0, value_parser = non_negative, allow_negative_numbers = true)]
    pub delay_ms: f64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Write the time history (t, x, xm, r, u, Θ, Γ) to FILE: .csv or .parquet.
    #[arg(long, value_name = "FILE")]
    pub trace: Option<PathBuf>,
}

#[derive(Debug, Args)]
pub struct MarginArgs {
    #[command(flatten)]
    pub controller: ControllerArgs,
    #[command(flatten)]
    pub plant: PlantArgs,
    #[command(flatten)]
    pub sim: SimArgs,
    #[command(flatten)]
    pub search: SearchArgs,
    /// Skip the search by simulation (analytic margins only).
    #[arg(long)]
    pub no_search: bool,
    /// Print one JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

/// Settings of the margin search by simulation.
#[derive(Debug, Clone, Args)]
pub struct SearchArgs {
    /// Largest delay tried (ms).
    #[arg(long, default_value_t = 700.0, value_parser = positive, allow_negative_numbers = true)]
    pub max_ms: f64,
    /// Spacing of the first scan over delays (ms).
    #[arg(long, default_value_t = 10.0, value_parser = positive, allow_negative_numbers = true)]
    pub grid_ms: f64,
    /// Bisection stops when the bracket is narrower than this (ms).
    #[arg(long, default_value_t = 1.0, value_parser = positive, allow_negative_numbers = true)]
    pub resolution_ms: f64,
}

#[derive(Debug, Args)]
pub struct ReproduceArgs {
    #[command(subcommand)]
    pub what: Reproduce,
}

#[derive(Debug, Subcommand)]
pub enum Reproduce {
    /// Table 1: time-delay margins of the six controllers, beside the paper's.
    Table1 {
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

fn finite(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("'{s}' is not a number"))?;
    if v.is_finite() {
        Ok(v)
    } else {
        Err(format!("'{s}' is not finite; give a finite number"))
    }
}

fn non_negative(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} is negative; give a number >= 0"))
    }
}

fn positive(s: &str) -> Result<f64, String> {
    let v = finite(s)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{v} is not positive; give a number > 0"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    #[test]
    fn cli_definition_is_consistent() {
        Cli::command().debug_assert();
    }

    #[test]
    fn numbers_must_be_finite() {
        assert!(finite("NaN").is_err());
        assert!(finite("inf").is_err());
        assert!(non_negative("-1").is_err());
        assert!(positive("0").is_err());
        assert_eq!(positive("0.5"), Ok(0.5));
    }
}

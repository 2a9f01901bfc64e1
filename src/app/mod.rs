//! The commands behind the CLI: each resolves its arguments into settings once, calls the
//! library and prints. Only this module prints and chooses exit codes ([`Exit`]); errors carry
//! their context up to [`main`], which prints them and exits with 2.

mod bench;
mod columns;
mod exit;
mod figures;
mod gate;
mod margin;
mod nightly;
mod progress;
mod replay;
mod report;
mod reproduce;
mod run;
mod show;
mod signals;
mod simulate;
mod status;

use std::process::ExitCode;

use anyhow::Result;

use crate::cli::{Cli, Command, ControllerArgs, PlantArgs, SimArgs};
use adaptmc::law::{Controller, ControllerSpec, GainSpec};
use adaptmc::model::Model;
use adaptmc::sim::{Command as Signal, Flight, SensorNoise, SimConfig};

pub use exit::{Exit, MEANINGS as EXIT_CODES};

/// Runs one parsed command line: its output, its errors on stderr, and its exit code.
pub fn main(cli: Cli) -> ExitCode {
    if let Err(e) = adaptmc::sim::kernel::Isa::from_env() {
        eprintln!("error: {}: {e}", adaptmc::sim::kernel::ISA_VARIABLE);
        return Exit::Error.into();
    }
    match run(cli) {
        Ok(exit) => exit.into(),
        Err(e) => {
            eprintln!("error: {e:#}");
            Exit::Error.into()
        }
    }
}

/// Runs one parsed command line and says how it ended.
fn run(cli: Cli) -> Result<Exit> {
    match cli.command {
        Command::Run(args) => run::run(&args),
        Command::Status { dir } => status::status(&dir),
        Command::Merge { dir } => status::merge(&dir),
        Command::Validate { file } => run::validate(&file),
        Command::Replay(args) => replay::run(&args),
        Command::Columns => columns::run(),
        Command::Gate(args) => gate::run(&args),
        Command::Plan(args) => gate::plan(&args),
        Command::Nightly(args) => nightly::run(&args),
        Command::Show(args) => show::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Margin(args) => margin::run(&args),
        Command::Reproduce(args) => reproduce::run(&args),
        Command::Figures(args) => figures::run(&args),
        Command::Report(args) => report::run(&args),
        Command::Bench(args) => bench::run(&args),
    }
}

impl ControllerArgs {
    /// The controller the flags describe, with warnings printed to stderr.
    fn resolve(&self, model: &Model) -> Result<Controller> {
        let gain_flags = [
            self.eta,
            self.beta,
            self.norm_r,
            self.projection_r0,
            self.reset_threshold,
            self.gamma_c,
        ];
        let gain =
            (self.gain.is_some() || gain_flags.iter().any(Option::is_some)).then(|| GainSpec {
                kind: self.gain.clone(),
                eta: self.eta,
                beta: self.beta,
                norm_r: self.norm_r,
                projection_r0: self.projection_r0,
                reset_threshold: self.reset_threshold,
                gamma_c: self.gamma_c,
            });
        let spec = ControllerSpec {
            name: None,
            preset: Some(self.controller.clone()),
            law: self.law.clone(),
            gamma: self.gamma,
            gain,
            params: self
                .law_params
                .0
                .iter()
                .map(|(name, v)| (name.to_string(), (*v).into()))
                .collect(),
        };
        let named = |e: adaptmc::law::LawError| anyhow::anyhow!(e.naming(flag));
        let controller = spec.resolve().map_err(named)?;
        for warning in controller.validate(model).map_err(named)? {
            eprintln!("warning: {warning}");
        }
        Ok(controller)
    }
}

/// The flag of a parameter the library names as campaign files spell it.
fn flag(name: &str) -> String {
    match name {
        "sensor noise" => "--noise-std".into(),
        name => format!("--{}", name.replace('_', "-")),
    }
}

impl PlantArgs {
    /// ", sensor noise std [a, b, c] (seed s)" when there is noise, else nothing.
    fn noise_text(&self) -> String {
        self.noise_std.as_ref().map_or(String::new(), |std| {
            format!(", sensor noise std {std:?} (seed {})", self.noise_seed)
        })
    }

    fn model(&self) -> Model {
        Model::gtm_pitch(self.theta_star_scale)
    }

    fn command(&self) -> Signal {
        Signal::step(self.step_rad)
    }
}

impl SimArgs {
    fn config(&self, default_duration_s: f64) -> Result<SimConfig> {
        let duration = self.duration_s.unwrap_or(default_duration_s);
        let flag = |e: adaptmc::sim::SimError| anyhow::anyhow!(e.naming(flag));
        let mut config = SimConfig::new(duration, self.dt_s, self.integrator).map_err(flag)?;
        config.max_substeps = self.max_substeps;
        config.extend_until_decided_s = Some(
            self.extend_until_decided_s
                .unwrap_or(SimConfig::EXTENSION_FACTOR * duration),
        );
        config.validate().map_err(flag)?;
        Ok(config)
    }
}

/// A flight of the paper's aircraft from the common flags.
fn flight(
    controller: &ControllerArgs,
    plant: &PlantArgs,
    delay_ms: f64,
) -> Result<(Flight, Controller)> {
    let model = plant.model();
    let c = controller.resolve(&model)?;
    let mut flight = Flight::new(model, c, delay_ms / 1e3, plant.command());
    flight.noise = plant.noise_std.clone().map(|std| SensorNoise {
        std,
        seed: plant.noise_seed,
    });
    flight
        .validate()
        .map_err(|e| anyhow::anyhow!(e.naming(flag)))?;
    Ok((flight, c))
}

/// A number for JSON: NaN and infinities become null.
fn json_number(v: f64) -> serde_json::Value {
    serde_json::Number::from_f64(v).map_or(serde_json::Value::Null, serde_json::Value::Number)
}

/// Every metric of a run as JSON fields: the scalar metrics by name (NaN as null), the outcome,
/// and Θ and the gain at the end (Γ as rows).
fn metrics_json(m: &adaptmc::metrics::RunMetrics) -> serde_json::Map<String, serde_json::Value> {
    let mut out = serde_json::Map::new();
    out.insert("outcome".into(), m.outcome.as_str().into());
    for name in adaptmc::metrics::RunMetrics::NAMES {
        out.insert(
            name.into(),
            json_number(m.get(name).expect("a listed metric")),
        );
    }
    out.insert("rho_bound_note".into(), m.rho_bound_note.into());
    out.insert("undecided_reason".into(), m.undecided_reason.into());
    out.insert("extended_because".into(), m.extended_because.into());
    out.insert("theta_final".into(), m.theta_final.clone().into());
    let side = (m.gamma_final.len() as f64).sqrt().round() as usize;
    let rows: Vec<Vec<f64>> = m
        .gamma_final
        .chunks(side.max(1))
        .map(<[f64]>::to_vec)
        .collect();
    out.insert("gamma_final".into(), serde_json::json!(rows));
    out
}

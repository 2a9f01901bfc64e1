//! The closed loop of the paper flown in time: plant with matched uncertainty and input delay,
//! reference model, nominal controller and adaptive law, advanced by a fixed-step integrator
//! (see [`kernel`] for a step, and for the twin flown beside the loop to judge its
//! stability).
//!
//! A run that diverges, produces a non-finite number or needs more sub-steps than allowed
//! stops early; that is an outcome ([`Stop`]), never a panic.

mod command;
mod integrator;
pub mod kernel;

pub use command::Command;
pub use integrator::Integrator;

use nalgebra::DMatrix;

use crate::law::Controller;
use crate::model::Model;

/// Errors in the simulator's settings.
pub type SimError = crate::setting::SettingError;

/// How a run is integrated and when it counts as diverged.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    pub duration_s: f64,
    pub dt_s: f64,
    pub integrator: Integrator,
    /// A run stops as diverged once ‖x‖ exceeds this.
    pub divergence_norm: f64,
    /// Most sub-steps a step may be split into when the adaptive law is too stiff for the
    /// integrator at dt; beyond it the run stops as `integrator_limit`.
    pub max_substeps: u32,
    /// A run whose verdict is `undecided` flies again for twice as long, and so on up to this
    /// duration (s), until it is decided; `None` never extends a run.
    pub extend_until_decided_s: Option<f64>,
}

impl SimConfig {
    /// Default divergence bound on ‖x‖: 10 rad (573°) is far beyond any state a flight-control
    /// loop that still works reaches, and near enough that a blow-up ends quickly: OCM's
    /// stiffness grows with ‖x‖², so the last decade up to 100 would take thousands of
    /// sub-steps a step and decide nothing the twin has not.
    pub const DIVERGENCE_NORM: f64 = 10.0;

    /// Most steps a run may take: beyond it a typo in dt_s, not a plan, is the likely cause.
    pub const MAX_STEPS: f64 = 1e9;

    /// Default cap on sub-steps: dt / 4096 is 0.24 µs at dt = 1 ms, enough for OCM's ν term
    /// with Γ = 3000 I up to ‖x‖ ≈ 100, ten times the default divergence bound.
    pub const MAX_SUBSTEPS: u32 = 4096;

    /// How much longer than its duration an undecided run flies by default, in campaigns and
    /// on the command line: [`SimConfig::extended`].
    pub const EXTENSION_FACTOR: f64 = 4.0;

    /// These settings with undecided runs flown on up to [`SimConfig::EXTENSION_FACTOR`]
    /// times the duration.
    pub fn extended(self) -> Self {
        SimConfig {
            extend_until_decided_s: Some(Self::EXTENSION_FACTOR * self.duration_s),
            ..self
        }
    }

    /// Checks the settings: dt > 0, dt ≤ duration, all finite.
    pub fn new(duration_s: f64, dt_s: f64, integrator: Integrator) -> Result<Self, SimError> {
        let cfg = SimConfig {
            duration_s,
            dt_s,
            integrator,
            divergence_norm: Self::DIVERGENCE_NORM,
            max_substeps: Self::MAX_SUBSTEPS,
            extend_until_decided_s: None,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<(), SimError> {
        positive("duration_s", self.duration_s)?;
        positive("dt_s", self.dt_s)?;
        positive("divergence_norm", self.divergence_norm)?;
        if self.max_substeps == 0 {
            return Err(SimError::Param {
                name: "max_substeps",
                message: "must be at least 1 (1 never splits a step)".into(),
            });
        }
        if self.dt_s > self.duration_s {
            return Err(SimError::Param {
                name: "dt_s",
                message: format!(
                    "= {} s is longer than the run ({} s); the step must fit in the run",
                    self.dt_s, self.duration_s
                ),
            });
        }
        if let Some(longest) = self.extend_until_decided_s
            && !(longest.is_finite() && longest >= self.duration_s)
        {
            return Err(SimError::Param {
                name: "extend_until_decided_s",
                message: format!(
                    "= {longest} must be a duration at least the run's ({} s): the longest an \
                     undecided run may fly",
                    self.duration_s
                ),
            });
        }
        let longest = self.extend_until_decided_s.unwrap_or(self.duration_s);
        if longest / self.dt_s > Self::MAX_STEPS {
            return Err(SimError::Param {
                name: if self.extend_until_decided_s.is_some() {
                    "extend_until_decided_s"
                } else {
                    "duration_s"
                },
                message: format!(
                    "= {longest} s is {:.3e} steps of {} s, more than {:.0e}; lengthen the step \
                     or shorten the run",
                    longest / self.dt_s,
                    self.dt_s,
                    Self::MAX_STEPS
                ),
            });
        }
        Ok(())
    }

    /// Number of steps: the duration rounded to whole steps.
    pub fn steps(&self) -> usize {
        (self.duration_s / self.dt_s).round().max(1.0) as usize
    }
}

fn positive(name: &'static str, value: f64) -> Result<(), SimError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(SimError::Rule {
            name,
            rule: "a finite number > 0",
            value,
        })
    }
}

/// A change of the uncertainty during the run: Θ* becomes `theta_star` from `at_s` on.
#[derive(Clone, Debug, PartialEq)]
pub struct UncertaintyChange {
    pub at_s: f64,
    pub theta_star: DMatrix<f64>,
}

/// One closed loop to fly: model, controller, delay, command and initial state.
#[derive(Clone, Debug, PartialEq)]
pub struct Flight {
    pub model: Model,
    pub controller: Controller,
    /// Input time delay td (s).
    pub delay_s: f64,
    pub command: Command,
    /// Plant and reference-model initial states (zero by default).
    pub x0: Vec<f64>,
    pub xm0: Vec<f64>,
    /// The plant's Θ* acts from this time on (a failure at t_f); before it Θ* = 0.
    pub uncertainty_onset_s: f64,
    /// Later changes of Θ*, sorted by time (multiple sources of uncertainty).
    pub uncertainty_changes: Vec<UncertaintyChange>,
    /// Position and rate limits between the controller and the delay.
    pub actuator: Actuator,
    /// Measurement noise on the state the controller and the law see.
    pub noise: Option<SensorNoise>,
}

/// Actuator limits: |u| ≤ position limit, |u̇| ≤ rate limit (per step, |Δu| ≤ rate · dt).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Actuator {
    pub position_limit: Option<f64>,
    pub rate_limit: Option<f64>,
}

/// White Gaussian measurement noise, drawn once a step and held over it.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorNoise {
    /// Standard deviation for each state.
    pub std: Vec<f64>,
    /// Seed of the noise sequence; the same seed flies the same noise.
    pub seed: u64,
}

impl Flight {
    /// The paper's set-up: zero initial state, uncertainty present from t = 0.
    pub fn new(model: Model, controller: Controller, delay_s: f64, command: Command) -> Flight {
        let n = model.plant.n();
        Flight {
            model,
            controller,
            delay_s,
            command,
            x0: vec![0.0; n],
            xm0: vec![0.0; n],
            uncertainty_onset_s: 0.0,
            uncertainty_changes: Vec::new(),
            actuator: Actuator::default(),
            noise: None,
        }
    }

    pub fn validate(&self) -> Result<(), SimError> {
        if !(self.delay_s.is_finite() && self.delay_s >= 0.0) {
            return Err(SimError::Rule {
                name: "delay",
                rule: "a finite number >= 0",
                value: self.delay_s,
            });
        }
        let n = self.model.plant.n();
        if self.x0.len() != n || self.xm0.len() != n {
            return Err(SimError::Invalid(format!(
                "initial states need {n} entries, got {} and {}",
                self.x0.len(),
                self.xm0.len()
            )));
        }
        if self.x0.iter().chain(&self.xm0).any(|v| !v.is_finite()) {
            return Err(SimError::Invalid("initial states must be finite".into()));
        }
        for (name, limit) in [
            ("actuator position limit", self.actuator.position_limit),
            ("actuator rate limit", self.actuator.rate_limit),
        ] {
            if let Some(v) = limit.filter(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(SimError::Invalid(format!("{name} must be > 0, got {v}")));
            }
        }
        if let Some(noise) = &self.noise
            && (noise.std.len() != n || noise.std.iter().any(|v| !(v.is_finite() && *v >= 0.0)))
        {
            return Err(SimError::Param {
                name: "sensor noise",
                message: format!("needs {n} standard deviations >= 0, got {:?}", noise.std),
            });
        }
        Ok(())
    }

    /// Which uncertainty is in effect at time t: 0 before the onset, 1 the plant's Θ*, 2 and
    /// on the changes. A new epoch is a new plant.
    pub fn uncertainty_epoch(&self, t: f64) -> usize {
        if t < self.uncertainty_onset_s {
            return 0;
        }
        1 + self
            .uncertainty_changes
            .iter()
            .filter(|c| t >= c.at_s)
            .count()
    }

    /// Time of the last change of the plant at or before `t_end`: the uncertainty's onset or a
    /// later change (0 when Θ* is there from the start).
    pub fn last_plant_change_s(&self, t_end: f64) -> f64 {
        std::iter::once(self.uncertainty_onset_s)
            .chain(self.uncertainty_changes.iter().map(|c| c.at_s))
            .filter(|t| *t <= t_end)
            .fold(0.0, f64::max)
    }

    /// Θ* in effect at time t.
    pub(crate) fn theta_star_at(&self, t: f64) -> Option<&DMatrix<f64>> {
        if t < self.uncertainty_onset_s {
            return None;
        }
        let later = self.uncertainty_changes.iter().rev().find(|c| t >= c.at_s);
        Some(later.map_or(&self.model.plant.theta_star, |c| &c.theta_star))
    }
}

/// What the loop looks like at one sample time t_k, handed to an [`Observer`].
pub struct Sample<'a> {
    pub t: f64,
    pub x: &'a [f64],
    pub xm: &'a [f64],
    /// Command r(t_k) on the first input.
    pub r: f64,
    /// Control computed at t_k, after the actuator limits and before the delay.
    pub u: &'a [f64],
    /// Control the plant receives over the step, u(t_k - td).
    pub u_plant: &'a [f64],
    /// Θ (m × p, column-major).
    pub theta: &'a [f64],
    /// Γ (m × m, column-major) before normalization.
    pub gamma: &'a [f64],
    /// Factor the law applies to Γ: 1 / (1 + Φᵀ R Φ) with gain normalization, else 1.
    pub gamma_scale: f64,
    /// Θ* in effect (m × p, column-major; zero before the uncertainty's onset).
    pub theta_star: &'a [f64],
    /// Growth of the twin's distance from the loop since it was last injected (natural log; 0
    /// at injection): a small perturbation's growth.
    pub twin_growth: f64,
    /// The twin was injected at this sample (t = 0, or a change of the plant).
    pub twin_injected: bool,
    /// The gain was reset (eq. 40) at the end of the step before this sample.
    pub reset: bool,
    /// Estimated largest |λ| of the loop's fast modes at this sample (1/s).
    pub stiffness: f64,
}

/// Receives every sample of a run: metrics, traces.
pub trait Observer {
    fn observe(&mut self, sample: &Sample<'_>);
}

impl Observer for () {
    fn observe(&mut self, _: &Sample<'_>) {}
}

impl<O: Observer + ?Sized> Observer for &mut O {
    fn observe(&mut self, sample: &Sample<'_>) {
        (**self).observe(sample);
    }
}

impl<O: Observer> Observer for Option<O> {
    fn observe(&mut self, sample: &Sample<'_>) {
        if let Some(o) = self {
            o.observe(sample);
        }
    }
}

impl<A: Observer, B: Observer> Observer for (A, B) {
    fn observe(&mut self, sample: &Sample<'_>) {
        self.0.observe(sample);
        self.1.observe(sample);
    }
}

/// Why a run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stop {
    /// Ran its whole duration.
    Completed,
    /// ‖x‖ exceeded the divergence bound.
    Diverged,
    /// A state became NaN or infinite.
    NonFinite,
    /// The adaptive law became too stiff to integrate, even in `max_substeps` sub-steps.
    IntegratorLimit,
}

/// The end of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Flown {
    pub stop: Stop,
    /// Time of the last state (the full duration, or when the run stopped).
    pub t_end_s: f64,
    /// Number of gain resets (eq. 40) that fired.
    pub resets: u32,
    /// Largest stiffness estimate met (1/s).
    pub stiffness_max: f64,
    /// Most sub-steps one step needed (1 when the law never was too stiff for dt).
    pub substeps_max: u32,
    /// With [`Stop::IntegratorLimit`]: the step that would have been stable (s).
    pub dt_needed_s: Option<f64>,
}

impl Default for Flown {
    /// A run that has not started: completed at t = 0, nothing met.
    fn default() -> Self {
        Flown {
            stop: Stop::Completed,
            t_end_s: 0.0,
            resets: 0,
            stiffness_max: 0.0,
            substeps_max: 1,
            dt_needed_s: None,
        }
    }
}

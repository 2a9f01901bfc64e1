//! The closed loop of the paper flown in time: plant with matched uncertainty and input delay,
//! reference model, nominal controller and adaptive law, advanced by a fixed-step integrator.
//!
//! Each step of length dt:
//! 1. the control u_k = -Kx x + Kr r - Θᵀ Φ(x) is computed from the state at t_k;
//! 2. the delay line turns it into the plant input u(t_k - td), held over the step;
//! 3. the integrator advances x, xm, Θ and Γ together to t_k + dt;
//! 4. projection, gain reset and divergence checks act on the new state.
//!
//! A run that diverges or produces a non-finite number stops early; that is an outcome
//! ([`Stop`]), never a panic.

mod command;
mod delay;
mod integrator;

pub use command::Command;
pub use delay::DelayLine;
pub use integrator::{Integrator, Stepper, System};

use nalgebra::{DMatrix, DMatrixView, DVectorView, DVectorViewMut};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::law::{Controller, GainUpdate, Law};
use crate::model::{Basis, Model};

/// Errors in simulation settings.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{name} must be {rule}, got {value}")]
    Setting {
        name: &'static str,
        rule: &'static str,
        value: f64,
    },
    #[error("{0}")]
    Invalid(String),
}

/// How a run is integrated and when it counts as diverged.
#[derive(Clone, Debug, PartialEq)]
pub struct SimConfig {
    pub duration_s: f64,
    pub dt_s: f64,
    pub integrator: Integrator,
    /// A run stops as diverged once ‖x‖ exceeds this.
    pub divergence_norm: f64,
}

impl SimConfig {
    /// Default divergence bound on ‖x‖: far beyond any state a flight-control loop that still
    /// works reaches, near enough that a blow-up is caught quickly.
    pub const DIVERGENCE_NORM: f64 = 100.0;

    /// Most steps a run may take: beyond it a typo in dt_s, not a plan, is the likely cause.
    pub const MAX_STEPS: f64 = 1e9;

    /// Checks the settings: dt > 0, dt ≤ duration, all finite.
    pub fn new(duration_s: f64, dt_s: f64, integrator: Integrator) -> Result<Self, SimError> {
        let cfg = SimConfig {
            duration_s,
            dt_s,
            integrator,
            divergence_norm: Self::DIVERGENCE_NORM,
        };
        cfg.validate()?;
        Ok(cfg)
    }

    pub fn validate(&self) -> Result<(), SimError> {
        positive("duration_s", self.duration_s)?;
        positive("dt_s", self.dt_s)?;
        positive("divergence_norm", self.divergence_norm)?;
        if self.dt_s > self.duration_s {
            return Err(SimError::Invalid(format!(
                "dt_s = {} is longer than duration_s = {}; the step must fit in the run",
                self.dt_s, self.duration_s
            )));
        }
        if self.duration_s / self.dt_s > Self::MAX_STEPS {
            return Err(SimError::Invalid(format!(
                "duration_s / dt_s = {:.3e} steps is more than {:.0e}; raise dt_s or shorten the run",
                self.duration_s / self.dt_s,
                Self::MAX_STEPS
            )));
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
        Err(SimError::Setting {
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

impl Actuator {
    /// Limits `u` in place given the previous output `last`.
    fn apply(&self, u: &mut [f64], last: &[f64], dt: f64) {
        for (u, last) in u.iter_mut().zip(last) {
            if let Some(rate) = self.rate_limit {
                *u = u.clamp(last - rate * dt, last + rate * dt);
            }
            if let Some(limit) = self.position_limit {
                *u = u.clamp(-limit, limit);
            }
        }
    }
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
            return Err(SimError::Setting {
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
            return Err(SimError::Invalid(format!(
                "sensor noise needs {n} standard deviations >= 0, got {:?}",
                noise.std
            )));
        }
        Ok(())
    }

    /// Θ* in effect at time t.
    fn theta_star_at(&self, t: f64) -> Option<&DMatrix<f64>> {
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
}

/// Receives every sample of a run: metrics, traces.
pub trait Observer {
    fn observe(&mut self, sample: &Sample<'_>);
}

impl Observer for () {
    fn observe(&mut self, _: &Sample<'_>) {}
}

impl<O: Observer> Observer for &mut O {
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
}

/// The end of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Flown {
    pub stop: Stop,
    /// Time of the last state (the full duration, or when the run stopped).
    pub t_end_s: f64,
    /// Number of gain resets (eq. 40) that fired.
    pub resets: u32,
}

/// Flies `flight` with `config`, handing every sample to `observer`.
pub fn fly(flight: &Flight, config: &SimConfig, observer: &mut impl Observer) -> Flown {
    ClosedLoop::new(flight, config).run(flight, config, observer)
}

/// Offsets of x, xm, Θ and Γ in the flat state vector.
#[derive(Clone, Copy)]
struct Layout {
    n: usize,
    m: usize,
    p: usize,
}

impl Layout {
    fn theta(&self) -> usize {
        2 * self.n
    }
    fn gamma(&self) -> usize {
        2 * self.n + self.m * self.p
    }
    fn len(&self) -> usize {
        self.gamma() + self.m * self.m
    }
}

/// The right-hand side of the closed loop over one step, with scratch space.
struct Dynamics {
    dims: Layout,
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    am: DMatrix<f64>,
    bm0: Vec<f64>,
    pb: DMatrix<f64>,
    w: DMatrix<f64>,
    basis: Basis,
    law: Law,
    update: GainUpdate,
    projection_r0: Option<f64>,
    normalization_r: Option<f64>,
    command: Command,
    /// Held over the step: the delayed control, Θ* (zero before the onset) and the noise.
    u_plant: Vec<f64>,
    theta_star: DMatrix<f64>,
    noise: Option<Vec<f64>>,
    /// Φ of the true state (the plant's uncertainty) and of the measured one (the law's).
    phi_true: Vec<f64>,
    x_meas: Vec<f64>,
    phi: Vec<f64>,
    up: Vec<f64>,
    e: Vec<f64>,
    theta_phi: Vec<f64>,
    s: Vec<f64>,
    g: Vec<f64>,
    gphi: Vec<f64>,
}

impl Dynamics {
    /// 1 / (1 + r ΦᵀΦ) for R = r I, with Φ already in `self.phi`.
    fn normalizer(r: Option<f64>, phi: &[f64]) -> f64 {
        r.map_or(1.0, |r| {
            1.0 / (1.0 + r * phi.iter().map(|v| v * v).sum::<f64>())
        })
    }
}

impl System for Dynamics {
    fn derivative(&mut self, t: f64, y: &[f64], dy: &mut [f64]) {
        let Layout { n, m, p } = self.dims;
        let x = DVectorView::from_slice(&y[..n], n);
        let xm = DVectorView::from_slice(&y[n..2 * n], n);
        let theta = DMatrixView::from_slice(&y[2 * n..2 * n + m * p], m, p);
        let gamma = DMatrixView::from_slice(&y[2 * n + m * p..], m, m);
        let (dx, rest) = dy.split_at_mut(n);
        let (dxm, rest) = rest.split_at_mut(n);
        let (dtheta, dgamma) = rest.split_at_mut(m * p);
        self.basis.eval(&y[..n], &mut self.phi_true);

        // Plant: ẋ = A x + B [u(t - td) + Θ*ᵀ Φ(x)].
        let mut up = DVectorViewMut::from_slice(&mut self.up, p);
        up.copy_from_slice(&self.u_plant);
        up.gemv_tr(
            1.0,
            &self.theta_star,
            &DVectorView::from_slice(&self.phi_true, m),
            1.0,
        );
        let mut dx = DVectorViewMut::from_slice(dx, n);
        dx.gemv(1.0, &self.a, &x, 0.0);
        dx.gemv(1.0, &self.b, &up, 1.0);

        // Reference model: ẋm = Am xm + Bm r, the command on the first input.
        let mut dxm = DVectorViewMut::from_slice(dxm, n);
        dxm.gemv(1.0, &self.am, &xm, 0.0);
        let r = self.command.value(t);
        for (d, b) in dxm.iter_mut().zip(&self.bm0) {
            *d += b * r;
        }

        if self.law == Law::None {
            dtheta.fill(0.0);
            dgamma.fill(0.0);
            return;
        }

        // The law sees the measured state.
        let x = match &self.noise {
            Some(noise) => {
                for ((xm, x), v) in self.x_meas.iter_mut().zip(&y[..n]).zip(noise) {
                    *xm = x + v;
                }
                self.basis.eval(&self.x_meas, &mut self.phi);
                DVectorView::from_slice(&self.x_meas, n)
            }
            None => {
                self.phi.copy_from_slice(&self.phi_true);
                x
            }
        };
        let phi = DVectorView::from_slice(&self.phi, m);

        // s = Bᵀ P e, and the law's error signal g (the bracket of eq. 9 times B).
        for (e, (xm, x)) in self.e.iter_mut().zip(xm.iter().zip(x.iter())) {
            *e = xm - x;
        }
        let e = DVectorView::from_slice(&self.e, n);
        let mut s = DVectorViewMut::from_slice(&mut self.s, p);
        s.gemv_tr(1.0, &self.pb, &e, 0.0);
        let mut g = DVectorViewMut::from_slice(&mut self.g, p);
        g.copy_from(&s);
        if let Law::Ocm { nu } = self.law {
            // g = Bᵀ P e - ν (Φᵀ Θ Bᵀ P Am⁻¹ B)ᵀ = s - ν Wᵀ Θᵀ Φ
            let mut theta_phi = DVectorViewMut::from_slice(&mut self.theta_phi, p);
            theta_phi.gemv_tr(1.0, &theta, &phi, 0.0);
            g.gemv_tr(-nu, &self.w, &theta_phi, 1.0);
        }

        // Θ̇ = -Γn (Φ gᵀ + c Θ), Γn the (possibly normalized) gain, c the leakage.
        let mut gphi = DVectorViewMut::from_slice(&mut self.gphi, m);
        gphi.gemv(1.0, &gamma, &phi, 0.0);
        let scale = Self::normalizer(self.normalization_r, &self.phi);
        let gphi = DVectorView::from_slice(&self.gphi, m);
        let g = DVectorView::from_slice(&self.g, p);
        let mut dtheta = nalgebra::DMatrixViewMut::from_slice(dtheta, m, p);
        dtheta.ger(-scale, &gphi, &g, 0.0);
        let leakage = match self.law {
            Law::SigmaMod { sigma } => sigma,
            Law::EMod { mu } => mu * DVectorView::from_slice(&self.s, p).norm(),
            _ => 0.0,
        };
        if leakage != 0.0 {
            dtheta.gemm(-scale * leakage, &gamma, &theta, 1.0);
        }

        // Γ̇ = β Γ - η Γ Φ Φᵀ Γ / (1 + Φᵀ R Φ), frozen beyond the projection bound.
        let mut dgamma = nalgebra::DMatrixViewMut::from_slice(dgamma, m, m);
        match self.update {
            GainUpdate::Fixed => dgamma.fill(0.0),
            GainUpdate::Covariance {
                beta,
                eta,
                normalized_r,
            } => {
                let frozen = self.projection_r0.is_some_and(|r0| gamma.norm() > r0);
                if frozen {
                    dgamma.fill(0.0);
                } else {
                    let norm = Self::normalizer(normalized_r, &self.phi);
                    dgamma.copy_from(&gamma);
                    dgamma *= beta;
                    // Γ Φ Φᵀ Γ = (Γ Φ)(Γ Φ)ᵀ since Γ is symmetric.
                    dgamma.ger(-eta * norm, &gphi, &gphi, 1.0);
                }
            }
        }
    }
}

/// A closed loop being flown: its dynamics, integrator, delay line and state.
struct ClosedLoop {
    dyn_: Dynamics,
    stepper: Stepper,
    delay: DelayLine,
    y: Vec<f64>,
    gamma_before: Vec<f64>,
    u: Vec<f64>,
    /// The actuator's output of the step before, for the rate limit.
    u_last: Vec<f64>,
    kx: DMatrix<f64>,
    kr0: Vec<f64>,
    reset_armed: bool,
    noise: Option<(Vec<f64>, ChaCha8Rng)>,
}

impl ClosedLoop {
    fn new(flight: &Flight, config: &SimConfig) -> Self {
        let Model { plant, design } = &flight.model;
        let (n, m, p) = (plant.n(), plant.m(), plant.p());
        let dims = Layout { n, m, p };
        let mut y = vec![0.0; dims.len()];
        y[..n].copy_from_slice(&flight.x0);
        y[n..2 * n].copy_from_slice(&flight.xm0);
        let gain = &flight.controller.gain;
        for i in 0..m {
            y[dims.gamma() + i * m + i] = gain.gamma0;
        }
        let dyn_ = Dynamics {
            dims,
            a: plant.a.clone(),
            b: plant.b.clone(),
            am: design.am.clone(),
            bm0: design.bm.column(0).iter().copied().collect(),
            pb: design.pb.clone(),
            w: design.bt_p_aminv_b.clone(),
            basis: plant.basis,
            law: flight.controller.law,
            update: gain.update,
            projection_r0: gain.projection_r0,
            normalization_r: gain.normalization_r,
            command: flight.command.clone(),
            u_plant: vec![0.0; p],
            theta_star: DMatrix::zeros(m, p),
            noise: flight.noise.as_ref().map(|_| vec![0.0; n]),
            phi_true: vec![0.0; m],
            x_meas: vec![0.0; n],
            phi: vec![0.0; m],
            up: vec![0.0; p],
            e: vec![0.0; n],
            theta_phi: vec![0.0; p],
            s: vec![0.0; p],
            g: vec![0.0; p],
            gphi: vec![0.0; m],
        };
        ClosedLoop {
            dyn_,
            stepper: Stepper::new(config.integrator, dims.len()),
            delay: DelayLine::new(flight.delay_s, config.dt_s, p),
            y,
            gamma_before: vec![0.0; m * m],
            u: vec![0.0; p],
            u_last: vec![0.0; p],
            kx: design.kx.clone(),
            kr0: design.kr.column(0).iter().copied().collect(),
            reset_armed: true,
            noise: flight
                .noise
                .as_ref()
                .map(|n| (n.std.clone(), ChaCha8Rng::seed_from_u64(n.seed))),
        }
    }

    /// Draws this step's measurement noise into the dynamics and the measured state.
    fn measure(&mut self) {
        let n = self.dyn_.dims.n;
        self.dyn_.x_meas.copy_from_slice(&self.y[..n]);
        if let (Some((std, rng)), Some(noise)) = (&mut self.noise, &mut self.dyn_.noise) {
            for ((v, s), x) in noise.iter_mut().zip(std.iter()).zip(&mut self.dyn_.x_meas) {
                let z: f64 = rng.sample(StandardNormal);
                *v = s * z;
                *x += *v;
            }
        }
    }

    /// u = -Kx x + Kr r - Θᵀ Φ(x) of the measured state, written into `self.u`.
    fn control(&mut self, r: f64) {
        let Layout { n, m, p } = self.dyn_.dims;
        self.measure();
        let x = DVectorView::from_slice(&self.dyn_.x_meas, n);
        self.dyn_.basis.eval(&self.dyn_.x_meas, &mut self.dyn_.phi);
        let phi = DVectorView::from_slice(&self.dyn_.phi, m);
        let theta = DMatrixView::from_slice(&self.y[2 * n..2 * n + m * p], m, p);
        let mut u = DVectorViewMut::from_slice(&mut self.u, p);
        u.gemv(-1.0, &self.kx, &x, 0.0);
        u.gemv_tr(-1.0, &theta, &phi, 1.0);
        for (u, k) in u.iter_mut().zip(&self.kr0) {
            *u += k * r;
        }
    }

    fn run(mut self, flight: &Flight, config: &SimConfig, observer: &mut impl Observer) -> Flown {
        let dims = self.dyn_.dims;
        let (n, g0) = (dims.n, dims.gamma());
        let steps = config.steps();
        let dt = config.dt_s;
        let mut resets = 0;
        let mut stop = Stop::Completed;
        for k in 0..=steps {
            let t = k as f64 * dt;
            match flight.theta_star_at(t) {
                Some(ts) => self.dyn_.theta_star.copy_from(ts),
                None => self.dyn_.theta_star.fill(0.0),
            }
            let r = flight.command.value(t);
            self.control(r);
            flight.actuator.apply(&mut self.u, &self.u_last, dt);
            self.u_last.copy_from_slice(&self.u);
            self.delay.push(&self.u, &mut self.dyn_.u_plant);
            observer.observe(&Sample {
                t,
                x: &self.y[..n],
                xm: &self.y[n..2 * n],
                r,
                u: &self.u,
                u_plant: &self.dyn_.u_plant,
                theta: &self.y[dims.theta()..g0],
                gamma: &self.y[g0..],
                gamma_scale: Dynamics::normalizer(self.dyn_.normalization_r, &self.dyn_.phi),
                theta_star: self.dyn_.theta_star.as_slice(),
            });
            if k == steps || stop == Stop::Diverged {
                return Flown {
                    stop,
                    t_end_s: t,
                    resets,
                };
            }
            self.gamma_before.copy_from_slice(&self.y[g0..]);
            self.stepper.step(&mut self.dyn_, t, &mut self.y, dt);
            self.project(&flight.controller);
            resets += u32::from(self.reset(&flight.controller));
            if self.y.iter().any(|v| !v.is_finite()) {
                return Flown {
                    stop: Stop::NonFinite,
                    t_end_s: t + dt,
                    resets,
                };
            }
            // A diverged state is observed once more (its size is a metric), then the run ends.
            let x_norm = self.y[..n].iter().map(|v| v * v).sum::<f64>().sqrt();
            if x_norm > config.divergence_norm {
                stop = Stop::Diverged;
            }
        }
        unreachable!("the loop returns at k == steps")
    }

    /// Projection (eq. 38) over a step: when the step takes ‖Γ‖ past R0, Γ stops where it
    /// crosses R0 (the step is cut at the root s of ‖Γ_k + s ΔΓ‖ = R0).
    fn project(&mut self, controller: &Controller) {
        let Some(r0) = controller.gain.projection_r0 else {
            return;
        };
        let g0 = self.dyn_.dims.gamma();
        let new = &mut self.y[g0..];
        let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(a, b)| a * b).sum::<f64>();
        if dot(new, new).sqrt() <= r0 {
            return;
        }
        let old = &self.gamma_before;
        let delta: Vec<f64> = new.iter().zip(old).map(|(n, o)| n - o).collect();
        let (a, b, c) = (
            dot(&delta, &delta),
            dot(old, &delta),
            dot(old, old) - r0 * r0,
        );
        // c ≤ 0 because ‖Γ_k‖ ≤ R0, so the root in [0, 1] exists; clamp for rounding.
        let s = ((-b + (b * b - a * c).max(0.0).sqrt()) / a).clamp(0.0, 1.0);
        for ((n, o), d) in new.iter_mut().zip(old).zip(&delta) {
            *n = o + s * d;
        }
        let norm = dot(new, new).sqrt();
        if norm > r0 {
            new.iter_mut().for_each(|v| *v *= r0 / norm);
        }
    }

    /// Gain reset (eq. 40): Γ ← Γc when ‖e‖ rises above the threshold. It re-arms once ‖e‖ is
    /// back below, so one excursion resets once. Returns whether it fired.
    fn reset(&mut self, controller: &Controller) -> bool {
        let Some(reset) = controller.gain.reset else {
            return false;
        };
        let Layout { n, m, .. } = self.dyn_.dims;
        let e_norm = (0..n)
            .map(|i| (self.y[n + i] - self.y[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        if e_norm <= reset.threshold {
            self.reset_armed = true;
            return false;
        }
        if !self.reset_armed {
            return false;
        }
        self.reset_armed = false;
        let gc = reset.gamma_c.unwrap_or(controller.gain.gamma0);
        let g0 = self.dyn_.dims.gamma();
        let gamma = &mut self.y[g0..];
        gamma.fill(0.0);
        for i in 0..m {
            gamma[i * m + i] = gc;
        }
        true
    }
}

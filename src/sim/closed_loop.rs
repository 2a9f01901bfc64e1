//! A closed loop flown step by step, with its twin.
//!
//! Each step of length dt:
//! 1. the control u_k = -Kx x + Kr r - Θᵀ Φ(x) is computed from the measured state at t_k and
//!    passes the actuator limits;
//! 2. the delay line turns it into the plant input u(t_k - td), held over the step;
//! 3. the integrator advances x, xm, Θ and Γ together to t_k + dt, in sub-steps when the
//!    adaptive law is too stiff for one (see [`Dynamics::stiffness`]);
//! 4. projection, gain reset and divergence checks act on the new state.
//!
//! The twin is a second copy of the loop, started a tiny distance δ from the first at t = 0
//! and again at every change of the plant (the uncertainty's onset, a change of Θ*). It sees
//! the same command, the same noise and the same discrete decisions (resets, projection,
//! sub-steps), so the distance between the two grows or decays as a small perturbation of
//! the loop does: at the rate of the loop's rightmost pole when it is linear (a finite-time
//! Lyapunov exponent), whatever the command and the noise. The distance is rescaled whenever
//! it leaves [δ 1e-6, δ 1e3], which keeps the twin in the linear regime and above rounding;
//! the log of the rescalings is kept, so [`Sample::twin_growth`] is the perturbation's whole
//! growth since it was injected.
//!
//! It computes every number in the batched kernel's order, with fused multiply-adds
//! (`f64::mul_add`) where the kernel has them, so that both fly the same runs to the bit
//! (`tests/it/kernel.rs`).

use nalgebra::DMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::dynamics::{Dynamics, Layout};
use super::{DelayLine, Flight, Flown, Observer, Sample, SimConfig, Stepper, Stop};
use crate::law::gain::{dot, inner, norm2};
use crate::law::{Controller, normalization, projection, reset};

/// The twin's distance when injected, relative to the flight's size (see [`flight_scale`]).
pub(crate) const TWIN_DISTANCE: f64 = 1e-6;
/// The twin is rescaled to its injection distance when its distance leaves this band (as
/// multiples of it).
pub(crate) const TWIN_BAND: (f64, f64) = (1e-6, 1e3);

/// Sub-steps are taken when dt |λ| of the stiffest mode exceeds this fraction of the
/// integrator's stability limit on the negative real axis.
pub(crate) const STIFFNESS_SAFETY: f64 = 0.9;

/// How far the twin's x is moved at injection.
pub(crate) fn twin_size(flight: &Flight) -> f64 {
    TWIN_DISTANCE * flight_scale(flight)
}

/// The size of a flight's states: the largest of ‖x0‖, ‖xm0‖ and the command's peak, at least
/// 0.01. The twin's distance is a millionth of it.
fn flight_scale(flight: &Flight) -> f64 {
    let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
    norm(&flight.x0)
        .max(norm(&flight.xm0))
        .max(flight.command.peak())
        .max(1e-2)
}

/// What projection did over a sub-step: the covariance update ran at `rate` of its own, then
/// Γ was scaled by `scale` (back onto the bound).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Projection {
    rate: f64,
    scale: f64,
}

impl Projection {
    const FREE: Projection = Projection {
        rate: 1.0,
        scale: 1.0,
    };
}

/// One copy of the loop's state and the machinery that steps it.
#[derive(Clone)]
struct Loop {
    dyn_: Dynamics,
    stepper: Stepper,
    delay: DelayLine,
    y: Vec<f64>,
    u: Vec<f64>,
    /// The actuator's output of the step before, for the rate limit.
    u_last: Vec<f64>,
    /// The state at the start of a sub-step, for projection.
    before: Vec<f64>,
}

impl Loop {
    fn new(flight: &Flight, config: &SimConfig) -> Self {
        let dyn_ = Dynamics::new(flight);
        let dims = dyn_.dims;
        let Layout { n, m, p } = dims;
        let mut y = vec![0.0; dims.len()];
        y[..n].copy_from_slice(&flight.x0);
        y[n..2 * n].copy_from_slice(&flight.xm0);
        for i in 0..m {
            y[dims.gamma() + i * m + i] = flight.controller.gain.gamma0;
        }
        Loop {
            dyn_,
            stepper: Stepper::new(config.integrator, dims.len()),
            delay: DelayLine::new(flight.delay_s, config.dt_s, p),
            y,
            u: vec![0.0; p],
            u_last: vec![0.0; p],
            before: Vec::new(),
        }
    }

    fn x(&self) -> &[f64] {
        &self.y[..self.dyn_.dims.n]
    }

    fn gamma(&self) -> &[f64] {
        &self.y[self.dyn_.dims.gamma()..]
    }

    /// u = -Kx x + Kr r - Θᵀ Φ(x) of the measured state x + `noise`, through the actuator and
    /// into the delay line, which sets the plant input held over the coming step.
    fn control(&mut self, flight: &Flight, r: f64, noise: Option<&[f64]>, dt: f64) {
        let Layout { n, m, p } = self.dyn_.dims;
        let d = &mut self.dyn_;
        d.x_meas.copy_from_slice(&self.y[..n]);
        if let (Some(v), Some(held)) = (noise, d.noise.as_mut()) {
            held.copy_from_slice(v);
            d.x_meas.iter_mut().zip(v).for_each(|(x, v)| *x += v);
        }
        d.basis.eval(&d.x_meas, &mut d.phi);
        let design = &flight.model.design;
        let theta = &self.y[2 * n..2 * n + m * p];
        for (k, u) in self.u.iter_mut().enumerate() {
            *u = dot(n, |j| (d.x_meas[j], -design.kx[(k, j)]));
            for (j, phi) in d.phi.iter().enumerate() {
                *u -= theta[j + k * m] * phi;
            }
            *u = r.mul_add(design.kr[(k, 0)], *u);
        }
        flight.actuator.apply(&mut self.u, &self.u_last, dt);
        self.u_last.copy_from_slice(&self.u);
        self.delay.push(&self.u, &mut d.u_plant);
    }

    /// Advances the state over one step of `dt` in `substeps` equal parts, under projection
    /// (eq. 38) when the gain has a bound R0. The loop (`follow` false) records in `plan` what
    /// projection did in each sub-step; its twin (`follow` true) does the same, so that the
    /// twin measures the loop's dynamics and not how the bound's switches move differences.
    fn step(
        &mut self,
        t: f64,
        dt: f64,
        substeps: u32,
        r0: Option<f64>,
        plan: &mut Vec<Projection>,
        follow: bool,
    ) {
        let h = dt / f64::from(substeps);
        if !follow {
            plan.clear();
        }
        for i in 0..substeps {
            let ti = t + f64::from(i) * h;
            match r0 {
                None => self.integrate(ti, h, 1.0),
                Some(_) if follow => self.follow(ti, h, plan[i as usize]),
                Some(r0) => {
                    let done = self.project(ti, h, r0);
                    plan.push(done);
                }
            }
        }
    }

    fn integrate(&mut self, t: f64, h: f64, gamma_rate: f64) {
        self.dyn_.gamma_rate = gamma_rate;
        self.stepper.step(&mut self.dyn_, t, &mut self.y, h);
    }

    fn gamma_norm2(&self) -> f64 {
        let (g, m) = (self.gamma(), self.dyn_.dims.m);
        norm2(|i, j| g[i + j * m], m)
    }

    /// One sub-step under projection (eq. 38): Γ̇ is the covariance update while ‖Γ‖ < R0 or
    /// the update does not raise ‖Γ‖, else 0. A sub-step whose free update would end past R0
    /// runs the update at a fraction α of its rate instead, the larger of:
    /// - α_n, the part of the free ΔΓ that stays within R0 (the root of ‖Γ_k + α ΔΓ‖ = R0,
    ///   0 on the bound): Γ moves freely up to the bound and is held there;
    /// - α_d, the rate at which ⟨Γ, Γ̇⟩ ends the sub-step at 0, interpolated between the held
    ///   and the free sub-step (0 when the update still points outward after a held sub-step):
    ///   Γ slides along the bound as the state turns the update from outward to tangent.
    ///
    /// Γ is then put back on the bound (a second-order move). Both fractions are continuous
    /// in the state and in R0, so results are too; α_d alone keeps a sliding Γ from
    /// overshooting back and forth across ⟨Γ, Γ̇⟩ = 0 from step to step.
    fn project(&mut self, t: f64, h: f64, r0: f64) -> Projection {
        let g0 = self.dyn_.dims.gamma();
        self.before.clone_from(&self.y);
        self.integrate(t, h, 1.0);
        let m = self.dyn_.dims.m;
        let (old, new) = (&self.before[g0..], &self.y[g0..]);
        fn entries(g: &[f64], m: usize) -> impl Fn(usize, usize) -> f64 + Copy + '_ {
            move |i, j| g[i + j * m]
        }
        let (old2, new2, bound2) = (
            norm2(entries(old, m), m),
            norm2(entries(new, m), m),
            r0 * r0,
        );
        if !projection::needed(old2, new2, bound2) {
            return Projection::FREE;
        }
        let delta: Vec<f64> = new.iter().zip(old).map(|(n, o)| n - o).collect();
        let (a, c) = (norm2(entries(&delta, m), m), old2 - bound2);
        let b = inner(entries(old, m), entries(&delta, m), m);
        let along_chord = projection::along_chord(a, b, c);
        let d_free = self.dyn_.gamma_update_direction(&self.y);
        self.y.copy_from_slice(&self.before);
        self.integrate(t, h, 0.0);
        let d_held = self.dyn_.gamma_update_direction(&self.y);
        let rate = along_chord.max(projection::to_tangent(d_held, d_free));
        if rate > 0.0 {
            self.y.copy_from_slice(&self.before);
            self.integrate(t, h, rate);
        }
        let scale = projection::back_on_bound(self.gamma_norm2(), r0);
        let done = Projection { rate, scale };
        self.scale_gamma(scale);
        done
    }

    /// One sub-step doing what the loop's projection did.
    fn follow(&mut self, t: f64, h: f64, plan: Projection) {
        self.integrate(t, h, plan.rate);
        self.scale_gamma(plan.scale);
    }

    fn scale_gamma(&mut self, scale: f64) {
        if scale != 1.0 {
            let g0 = self.dyn_.dims.gamma();
            self.y[g0..].iter_mut().for_each(|g| *g *= scale);
        }
    }

    /// Γ ← γc I (a reset, eq. 40).
    fn reset_gamma(&mut self, gamma_c: f64) {
        let m = self.dyn_.dims.m;
        let g0 = self.dyn_.dims.gamma();
        let gamma = &mut self.y[g0..];
        gamma.fill(0.0);
        for i in 0..m {
            gamma[i * m + i] = gamma_c;
        }
    }

    /// Moves this loop's state to `base + scale (self - base)`: every state the future
    /// depends on, the delay line's stored controls included.
    fn rescale_from(&mut self, base: &Loop, scale: f64) {
        let blend = |own: &mut [f64], base: &[f64]| {
            own.iter_mut()
                .zip(base)
                .for_each(|(o, b)| *o = scale.mul_add(*o - b, *b));
        };
        blend(&mut self.y, &base.y);
        blend(&mut self.u_last, &base.u_last);
        self.delay.blend_from(&base.delay, scale);
    }
}

/// The loop and its twin, flown together.
struct Run<'a> {
    flight: &'a Flight,
    config: &'a SimConfig,
    primary: Loop,
    twin: Loop,
    /// How far the twin's x is moved at injection; its distance then (in the metric of
    /// [`Run::twin_distance`]) and now; the log of the rescalings since.
    twin_size: f64,
    twin_injected_at: f64,
    twin_now: f64,
    twin_log_scale: f64,
    /// P of the Lyapunov equation, for the twin's metric.
    lyapunov_p: DMatrix<f64>,
    reset_armed: bool,
    /// The noise's standard deviations and generator, and this step's draw.
    noise: Option<(Vec<f64>, ChaCha8Rng)>,
    noise_now: Vec<f64>,
    /// What projection did in each sub-step of the loop, for its twin to do the same.
    plan: Vec<Projection>,
}

impl<'a> Run<'a> {
    fn new(flight: &'a Flight, config: &'a SimConfig) -> Self {
        let primary = Loop::new(flight, config);
        Run {
            flight,
            config,
            twin: primary.clone(),
            primary,
            twin_size: twin_size(flight),
            twin_injected_at: 1.0,
            twin_now: 1.0,
            twin_log_scale: 0.0,
            lyapunov_p: flight.model.design.p.clone(),
            reset_armed: true,
            noise: flight
                .noise
                .as_ref()
                .map(|noise| (noise.std.clone(), ChaCha8Rng::seed_from_u64(noise.seed))),
            noise_now: Vec::new(),
            plan: Vec::new(),
        }
    }

    /// Starts the twin afresh: a copy of the loop with x moved by the twin distance along
    /// (1, ..., 1) / √n.
    fn inject_twin(&mut self) {
        self.twin.clone_from(&self.primary);
        let n = self.primary.dyn_.dims.n;
        let along = self.twin_size * (1.0 / (n as f64).sqrt());
        self.twin.y[..n].iter_mut().for_each(|x| *x += along);
        self.twin_log_scale = 0.0;
        self.twin_injected_at = self.twin_distance();
        self.twin_now = self.twin_injected_at;
    }

    /// The twin's distance from the loop in the metric of the paper's Lyapunov function at
    /// t = 0, V = eᵀ P e + tr(Θ̃ᵀ Γ(0)⁻¹ Θ̃) (eq. 16): sqrt(δxᵀ P δx + ‖δΘ‖² / γ0) for
    /// Γ(0) = γ0 I. In this metric an undelayed MRAC loop does not stretch perturbations
    /// (V̇ ≤ 0), and the neutral directions of Θ weigh as little as the gain is large. The
    /// metric is fixed: one that followed a changing Γ would read a constant δΘ as growth.
    fn twin_distance(&self) -> f64 {
        let Layout { n, m, p } = self.primary.dyn_.dims;
        let (twin, loop_) = (&self.twin.y, &self.primary.y);
        let mut d2 = 0.0f64;
        for i in 0..n {
            for j in 0..n {
                d2 = ((twin[i] - loop_[i]) * self.lyapunov_p[(i, j)])
                    .mul_add(twin[j] - loop_[j], d2);
            }
        }
        if self.flight.controller.is_adaptive() {
            let t0 = 2 * n;
            let mut theta2 = 0.0f64;
            for i in t0..t0 + m * p {
                let d = twin[i] - loop_[i];
                theta2 = d.mul_add(d, theta2);
            }
            d2 += theta2 * (1.0 / self.flight.controller.gain.gamma0);
        }
        d2.max(0.0).sqrt()
    }

    /// Rescales the twin when its distance has left the band; restarts it if it went
    /// non-finite. Keeps `twin_now` current.
    fn keep_twin_near(&mut self) {
        if self.twin.y.iter().any(|v| !v.is_finite()) {
            self.inject_twin();
            return;
        }
        self.twin_now = self.twin_distance();
        let (lo, hi) = TWIN_BAND;
        let ratio = self.twin_now * (1.0 / self.twin_injected_at);
        if ratio > hi || (ratio <= lo && self.twin_now > 0.0) {
            let scale = 1.0 / ratio;
            self.twin.rescale_from(&self.primary, scale);
            self.twin_log_scale -= scale.ln();
            self.twin_now = self.twin_injected_at;
        }
    }

    /// Growth of the twin's distance since injection, as a natural log.
    fn twin_growth(&self) -> f64 {
        (self.twin_now.max(f64::MIN_POSITIVE) * (1.0 / self.twin_injected_at)).ln()
            + self.twin_log_scale
    }

    /// Draws this step's measurement noise, once for both copies; false without noise.
    fn draw_noise(&mut self) -> bool {
        let Some((std, rng)) = self.noise.as_mut() else {
            return false;
        };
        self.noise_now.clear();
        self.noise_now.extend(std.iter().map(|s| {
            let z: f64 = rng.sample(StandardNormal);
            s * z
        }));
        true
    }

    fn fly(mut self, observer: &mut impl Observer) -> Flown {
        let (flight, config) = (self.flight, self.config);
        let dims = self.primary.dyn_.dims;
        let (n, g0) = (dims.n, dims.gamma());
        let steps = config.steps();
        let dt = config.dt_s;
        let r0 = flight.controller.gain.projection_r0;
        let limit = config.integrator.stability_limit() * STIFFNESS_SAFETY;
        let mut flown = Flown {
            stop: Stop::Completed,
            t_end_s: 0.0,
            resets: 0,
            stiffness_max: 0.0,
            substeps_max: 1,
            dt_needed_s: None,
        };
        let mut epoch = None;
        let mut reset = false;
        for k in 0..=steps {
            let t = k as f64 * dt;
            flown.t_end_s = t;
            let now = flight.uncertainty_epoch(t);
            let injected = epoch != Some(now);
            if injected {
                epoch = Some(now);
                let theta_star = flight.theta_star_at(t);
                for l in [&mut self.primary, &mut self.twin] {
                    match theta_star {
                        Some(ts) => l.dyn_.theta_star.copy_from(ts),
                        None => l.dyn_.theta_star.fill(0.0),
                    }
                }
                self.inject_twin();
            }
            let r = flight.command.value(t);
            let noise = self.draw_noise().then_some(&self.noise_now[..]);
            self.primary.control(flight, r, noise, dt);
            self.twin.control(flight, r, noise, dt);
            let stiffness = self.primary.dyn_.stiffness(&self.primary.y);
            let substeps = (dt * stiffness / limit).ceil().max(1.0);
            let p = &self.primary;
            observer.observe(&Sample {
                t,
                x: p.x(),
                xm: &p.y[n..2 * n],
                r,
                u: &p.u,
                u_plant: &p.dyn_.u_plant,
                theta: &p.y[dims.theta()..g0],
                gamma: p.gamma(),
                gamma_scale: normalization::factor(p.dyn_.normalization_r, &p.dyn_.phi),
                theta_star: p.dyn_.theta_star.as_slice(),
                twin_growth: self.twin_growth(),
                twin_injected: injected,
                reset,
                stiffness,
            });
            if k == steps || flown.stop == Stop::Diverged {
                return flown;
            }
            flown.stiffness_max = flown.stiffness_max.max(stiffness);
            if substeps > f64::from(config.max_substeps) || !substeps.is_finite() {
                flown.stop = Stop::IntegratorLimit;
                flown.dt_needed_s = Some(limit / stiffness);
                return flown;
            }
            let substeps = substeps as u32;
            flown.substeps_max = flown.substeps_max.max(substeps);
            self.primary
                .step(t, dt, substeps, r0, &mut self.plan, false);
            self.twin.step(t, dt, substeps, r0, &mut self.plan, true);
            reset = self.reset(&flight.controller);
            flown.resets += u32::from(reset);
            if self.primary.y.iter().any(|v| !v.is_finite()) {
                flown.stop = Stop::NonFinite;
                flown.t_end_s = t + dt;
                return flown;
            }
            self.keep_twin_near();
            // A diverged state is observed once more (its size is a metric), then the run ends.
            let x_norm = self.primary.x().iter().map(|v| v * v).sum::<f64>().sqrt();
            if x_norm > config.divergence_norm {
                flown.stop = Stop::Diverged;
            }
        }
        unreachable!("the loop returns at k == steps")
    }

    /// Gain reset (eq. 40): Γ ← Γc when ‖e‖ rises above the threshold. It re-arms once ‖e‖ is
    /// back below, so one excursion resets once. The loop decides; its twin follows. Returns
    /// whether it fired.
    fn reset(&mut self, controller: &Controller) -> bool {
        let Some(reset) = controller.gain.reset else {
            return false;
        };
        let n = self.primary.dyn_.dims.n;
        let y = &self.primary.y;
        let e_norm = reset::error_norm(&y[n..2 * n], &y[..n]);
        if !reset::fires(&mut self.reset_armed, e_norm, reset.threshold) {
            return false;
        }
        let gc = reset.gamma_c.unwrap_or(controller.gain.gamma0);
        self.primary.reset_gamma(gc);
        self.twin.reset_gamma(gc);
        true
    }
}

/// Flies `flight` with `config`, handing every sample to `observer`.
pub fn fly(flight: &Flight, config: &SimConfig, observer: &mut impl Observer) -> Flown {
    Run::new(flight, config).fly(observer)
}

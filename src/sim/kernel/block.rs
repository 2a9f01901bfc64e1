//! A block of W closed loops stepped in lockstep, one lane a run. Each step of length dt:
//! 1. the control u_k = -Kx x + Kr r - Θᵀ Φ(x) is computed from the measured state at t_k and
//!    passes the actuator limits (rate, then position);
//! 2. the delay line turns it into the plant input u(t_k - td), held over the step;
//! 3. the integrator advances x, xm, Θ and Γ together to t_k + dt, in sub-steps when the
//!    adaptive law is too stiff for one (see [`Loop::stiffness`]), with projection (eq. 38);
//! 4. gain reset (eq. 40), finiteness and divergence checks act on the new state;
//!
//! and the twin ([`super::twin`]) flies beside the loop to judge its stability.
//!
//! Everything a lane owns is a lane of a vector: its delay, Θ*, command, noise, actuator
//! limits, law and gain parameters, its sub-step count and projection. A lane that stops has
//! its outcome kept; its state flies on with the block, unread (masked out of every decision
//! and sum). A run that diverges, produces a non-finite number or needs more sub-steps than
//! allowed stops early; that is an outcome ([`Stop`]), never a panic.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::STIFFNESS_SAFETY;
use super::delays::Delays;
use super::rhs::{Held, Loop, per_lane};
use super::shape::small;
use super::step::{Stages, sub_step, take_where};
use super::twin::{Track, twin_size};
use super::watch::{Block, Watch};
use super::{Buffer, Lanes, Mask, Shape};
use crate::law::{AdaptiveLaw, normalization, reset};
use crate::sim::{Command, Flight, Flown, Integrator, SimConfig, Stop};

/// One copy of the block's loops: state, delays, the control and the actuators' last output,
/// and the measured state with its basis at the step's start.
#[derive(Clone)]
pub(super) struct Replica<const W: usize, S: Shape<W>> {
    pub y: S::State,
    pub delays: Delays<W>,
    pub u: S::Small,
    pub u_last: S::Small,
    pub u_plant: S::Small,
    pub phi: S::Small,
    pub x_meas: S::Small,
}

impl<const W: usize, S: Shape<W>> Replica<W, S> {
    /// The loops of `flights` at their initial states, Γ(0) = γ0 I.
    fn new(flights: &[&Flight], shape: S, dt: f64) -> Self {
        let mut y = S::State::filled(shape.len(), Lanes::splat(0.0));
        let n = shape.n();
        for (i, f) in flights.iter().enumerate() {
            for j in 0..n {
                y[j].0[i] = f.x0[j];
                y[n + j].0[i] = f.xm0[j];
            }
        }
        let gamma0 = per_lane(flights, 0.0, |f| f.controller.gain.gamma0);
        for i in 0..shape.m() {
            y[shape.gamma() + shape.entry(i, i)] = gamma0;
        }
        let td = per_lane::<W>(flights, 0.0, |f| f.delay_s);
        Replica {
            y,
            delays: Delays::new(td.0, dt, shape.p()),
            u: small(shape),
            u_last: small(shape),
            u_plant: small(shape),
            phi: small(shape),
            x_meas: small(shape),
        }
    }

    /// u = -Kx x + Kr r - Θᵀ Φ(x) of the measured state, through the actuator and the delay.
    #[inline(always)]
    fn control<L: AdaptiveLaw>(
        &mut self,
        lp: &Loop<W, S, L>,
        r: Lanes<W>,
        noise: &[Lanes<W>],
        act: &Actuators<W>,
        dt: f64,
    ) {
        let p = lp.shape.p();
        lp.measured(self.y.as_ref(), noise, self.x_meas.as_mut());
        lp.basis(self.x_meas.as_ref(), self.phi.as_mut());
        lp.control(
            self.y.as_ref(),
            self.x_meas.as_ref(),
            self.phi.as_ref(),
            r,
            self.u.as_mut(),
        );
        for k in 0..p {
            let mut u = self.u[k];
            if act.rate_limited {
                let step = act.rate * dt;
                u = u.max(self.u_last[k] - step).min(self.u_last[k] + step);
            }
            if act.position_limited {
                u = u.max(-act.position).min(act.position);
            }
            self.u[k] = u;
            self.u_last[k] = u;
        }
        self.delays
            .push(&self.u[..p], &mut self.u_plant.as_mut()[..p]);
    }
}

/// Each lane's command, evaluated at the lane's times: in lanes when every lane flies a step,
/// lane by lane otherwise.
enum Commands<'a, const W: usize> {
    Steps {
        amplitude: Lanes<W>,
        start: Lanes<W>,
    },
    Any([Option<&'a Command>; W]),
}

impl<'a, const W: usize> Commands<'a, W> {
    fn new(flights: &[&'a Flight]) -> Self {
        let mut amplitude = [0.0; W];
        let mut start = [f64::INFINITY; W];
        for (i, f) in flights.iter().enumerate() {
            match f.command {
                Command::Step {
                    amplitude: a,
                    start_s,
                } => (amplitude[i], start[i]) = (a, start_s),
                _ => {
                    let mut any = [None; W];
                    for (c, f) in any.iter_mut().zip(flights) {
                        *c = Some(&f.command);
                    }
                    return Commands::Any(any);
                }
            }
        }
        Commands::Steps {
            amplitude: Lanes(amplitude),
            start: Lanes(start),
        }
    }

    #[inline(always)]
    fn at(&self, t: Lanes<W>) -> Lanes<W> {
        match self {
            Commands::Steps { amplitude, start } => {
                Lanes::select(start.le(t), *amplitude, Lanes::splat(0.0))
            }
            Commands::Any(commands) => {
                let mut r = [0.0; W];
                for (i, c) in commands.iter().enumerate() {
                    if let Some(c) = c {
                        r[i] = c.value(t.0[i]);
                    }
                }
                Lanes(r)
            }
        }
    }

    /// The command at a step's stages: its start, middle and end.
    #[inline(always)]
    fn stages(&self, t: Lanes<W>, h: Lanes<W>) -> [Lanes<W>; 3] {
        [self.at(t), self.at(t + h * 0.5), self.at(t + h)]
    }
}

/// Per-lane limits of the actuator (infinite where a lane has none), and whether any lane
/// of the block has each.
struct Actuators<const W: usize> {
    position: Lanes<W>,
    rate: Lanes<W>,
    position_limited: bool,
    rate_limited: bool,
}

impl<const W: usize> Actuators<W> {
    fn new(flights: &[&Flight]) -> Self {
        let inf = f64::INFINITY;
        Actuators {
            position: per_lane(flights, inf, |f| f.actuator.position_limit.unwrap_or(inf)),
            rate: per_lane(flights, inf, |f| f.actuator.rate_limit.unwrap_or(inf)),
            position_limited: flights.iter().any(|f| f.actuator.position_limit.is_some()),
            rate_limited: flights.iter().any(|f| f.actuator.rate_limit.is_some()),
        }
    }
}

/// Each lane's uncertainty in time: Θ* of its current epoch (0 before the onset, then the
/// plant's Θ*, then each change), and when to look again.
struct Plants<'a, const W: usize, S: Shape<W>> {
    flights: &'a [&'a Flight],
    /// Each lane's times of change (the onset, later changes), sorted.
    changes: Vec<Vec<f64>>,
    next: Lanes<W>,
    epochs: [Option<usize>; W],
    theta_star: S::Small,
}

impl<'a, const W: usize, S: Shape<W>> Plants<'a, W, S> {
    fn new(flights: &'a [&'a Flight], shape: S) -> Self {
        let changes = flights
            .iter()
            .map(|f| {
                let mut at: Vec<f64> = std::iter::once(f.uncertainty_onset_s)
                    .chain(f.uncertainty_changes.iter().map(|c| c.at_s))
                    .collect();
                at.sort_by(f64::total_cmp);
                at
            })
            .collect();
        Plants {
            flights,
            changes,
            next: Lanes::splat(f64::NEG_INFINITY),
            epochs: [None; W],
            theta_star: small(shape),
        }
    }

    /// The lanes (of `active`) whose plant changed at t: their Θ* is the new one.
    #[inline(always)]
    fn update(&mut self, t: f64, active: Mask<W>) -> Mask<W> {
        let mut changed = Mask::splat(false);
        if !self.next.le(Lanes::splat(t)).and(active).any() {
            return changed;
        }
        for (i, f) in self.flights.iter().enumerate() {
            if !active.get(i) || self.next.0[i] > t {
                continue;
            }
            let now = f.uncertainty_epoch(t);
            if self.epochs[i] != Some(now) {
                self.epochs[i] = Some(now);
                changed.set(i, true);
                let ts = f.theta_star_at(t);
                let (m, p) = (f.model.plant.m(), f.model.plant.p());
                for k in 0..p {
                    for j in 0..m {
                        self.theta_star[j + k * m].0[i] = ts.map_or(0.0, |ts| ts[(j, k)]);
                    }
                }
            }
            self.next.0[i] = self.changes[i]
                .iter()
                .copied()
                .find(|c| *c > t)
                .unwrap_or(f64::INFINITY);
        }
        changed
    }
}

/// Each lane's measurement noise: its generator and this step's draw, one a state.
struct Noise<const W: usize, S: Shape<W>> {
    rngs: Vec<Option<(Vec<f64>, ChaCha8Rng)>>,
    now: S::Small,
}

impl<const W: usize, S: Shape<W>> Noise<W, S> {
    fn new(flights: &[&Flight], shape: S) -> Self {
        Noise {
            rngs: flights
                .iter()
                .map(|f| {
                    f.noise
                        .as_ref()
                        .map(|n| (n.std.clone(), ChaCha8Rng::seed_from_u64(n.seed)))
                })
                .collect(),
            now: small(shape),
        }
    }

    /// Draws this step's noise in the lanes of `active` that have noise.
    fn draw(&mut self, active: Mask<W>) {
        for (i, rng) in self.rngs.iter_mut().enumerate() {
            if let (Some((std, rng)), true) = (rng, active.get(i)) {
                for (j, s) in std.iter().enumerate() {
                    let z: f64 = rng.sample(StandardNormal);
                    self.now[j].0[i] = s * z;
                }
            }
        }
    }
}

/// How each lane's run ends, what it met so far, and which lanes still fly.
struct Outcomes<const W: usize> {
    flown: [Flown; W],
    active: Mask<W>,
    stiffness_max: Lanes<W>,
    substeps_max: Lanes<W>,
}

impl<const W: usize> Outcomes<W> {
    /// Stops the lanes of `m`: their run ended at `t_end` as `stop`. (Lane by lane: this cold
    /// path is compiled outside the kernel's instruction set, where a mask operation would be
    /// an intrinsic left as a call.)
    #[cold]
    fn stop(&mut self, m: Mask<W>, stop: Stop, t_end: f64) {
        for (i, f) in self.flown.iter_mut().enumerate() {
            if m.get(i) && self.active.get(i) {
                self.active.set(i, false);
                f.stop = stop;
                f.t_end_s = t_end;
            }
        }
    }
}

/// Flies up to W flights of `shape` in lockstep, showing `watch` the block at every sample,
/// and returns how each lane's flight ended. Every flight must share the model and the
/// controller's law and gain kinds with the first ([`super::compatible`]).
#[inline(always)]
pub fn fly<const W: usize, S: Shape<W>, L: AdaptiveLaw, Wt: Watch<W>>(
    flights: &[&Flight],
    config: &SimConfig,
    shape: S,
    watch: &mut Wt,
) -> [Flown; W] {
    assert!(
        !flights.is_empty() && flights.len() <= W,
        "a block of 1 to W lanes"
    );
    let (n, m, p) = (shape.n(), shape.m(), shape.p());
    let gain = flights[0].controller.gain;
    let dt = config.dt_s;
    let steps = config.steps();
    let rk4 = config.integrator == Integrator::Rk4;
    let limit = config.integrator.stability_limit() * STIFFNESS_SAFETY;
    let lp = Loop::<W, S, L>::new(flights, shape);
    let cmd = Commands::<W>::new(flights);
    let act = Actuators::new(flights);
    let inf = f64::INFINITY;
    let r0 = gain.projection_r0.map(|_| {
        per_lane(flights, inf, |f| {
            f.controller.gain.projection_r0.unwrap_or(inf)
        })
    });
    let reset = gain.reset.map(|_| {
        let gain = |f: &Flight| f.controller.gain;
        (
            per_lane(flights, inf, |f| gain(f).reset.map_or(inf, |r| r.threshold)),
            per_lane(flights, 1.0, |f| {
                gain(f)
                    .reset
                    .and_then(|r| r.gamma_c)
                    .unwrap_or(gain(f).gamma0)
            }),
        )
    });
    let mut primary = Replica::<W, S>::new(flights, shape, dt);
    let mut twin = primary.clone();
    let mut stages = Stages::<W, S>::new(shape);
    // Lanes done with their sub-steps keep their state, from these copies.
    let (mut before_p, mut before_t) = (primary.y.clone(), primary.y.clone());
    let mut track = Track {
        size: per_lane(flights, 1.0, twin_size),
        injected_at: Lanes::splat(1.0),
        now: Lanes::splat(1.0),
        log_scale: Lanes::splat(0.0),
    };
    let mut reset_armed = Mask::splat(true);
    // Lanes whose gain was reset at the end of the last step.
    let mut reset_fired = Mask::splat(false);
    let mut plants = Plants::<W, S>::new(flights, shape);
    let mut noise = Noise::<W, S>::new(flights, shape);
    let mut sheet = Outcomes {
        flown: std::array::from_fn(|_| Flown::default()),
        active: Mask::first(flights.len()),
        stiffness_max: Lanes::splat(0.0),
        substeps_max: Lanes::splat(1.0),
    };
    let mut diverged = Mask::splat(false);
    let cap = f64::from(config.max_substeps);
    for k in 0..=steps {
        let t = k as f64 * dt;
        let tl = Lanes::splat(t);
        // A new plant: Θ* of the lane's epoch, and the twin injected afresh.
        let injected = plants.update(t, sheet.active);
        if injected.any() {
            track.inject(&lp, injected, &mut twin, &primary);
        }
        let r = cmd.at(tl);
        if lp.noisy {
            noise.draw(sheet.active);
        }
        primary.control(&lp, r, noise.now.as_ref(), &act, dt);
        twin.control(&lp, r, noise.now.as_ref(), &act, dt);
        let stiffness = lp.stiffness(
            primary.y.as_ref(),
            primary.x_meas.as_ref(),
            primary.phi.as_ref(),
            &mut stages.scratch,
        );
        watch.observe(&Block {
            t,
            m,
            active: sheet.active,
            x: &primary.y[..n],
            xm: &primary.y[n..2 * n],
            r,
            u: &primary.u[..p],
            u_plant: &primary.u_plant[..p],
            theta: &primary.y[shape.theta()..shape.gamma()],
            gamma: &primary.y[shape.gamma()..shape.len()],
            gamma_scale: normalization::factor(lp.normalization_r, &primary.phi[..m]),
            theta_star: &plants.theta_star[..m * p],
            twin_ratio: track.ratio(),
            twin_log_scale: track.log_scale,
            twin_injected: injected,
            reset: reset_fired,
            stiffness,
        });
        if k == steps {
            for (i, f) in sheet.flown.iter_mut().enumerate() {
                if sheet.active.get(i) {
                    f.t_end_s = t;
                }
            }
            break;
        }
        // Diverged lanes were observed once more; they stop now.
        if diverged.any() {
            sheet.stop(diverged, Stop::Diverged, t);
            if !sheet.active.any() {
                break;
            }
        }
        // Sub-steps: each lane its own count; lanes past the cap stop.
        let active = sheet.active;
        sheet.stiffness_max = Lanes::select(
            active,
            sheet.stiffness_max.max(stiffness),
            sheet.stiffness_max,
        );
        let count = (Lanes::splat(dt) * stiffness / Lanes::splat(limit))
            .ceil()
            .max(Lanes::splat(1.0));
        let too_stiff = active.and(count.le(Lanes::splat(cap)).negate());
        if too_stiff.any() {
            for (i, f) in sheet.flown.iter_mut().enumerate() {
                if too_stiff.get(i) {
                    f.dt_needed_s = Some(limit / stiffness.0[i]);
                }
            }
            sheet.stop(too_stiff, Stop::IntegratorLimit, t);
            if !sheet.active.any() {
                break;
            }
        }
        let active = sheet.active;
        let substeps = Lanes::select(active, count, Lanes::splat(1.0));
        sheet.substeps_max =
            Lanes::select(active, sheet.substeps_max.max(substeps), sheet.substeps_max);
        let most = substeps.0.iter().copied().fold(1.0, f64::max) as u32;
        let h = Lanes::splat(dt) / substeps;
        let held_p = Held {
            u_plant: &primary.u_plant[..p],
            theta_star: &plants.theta_star[..m * p],
            noise: noise.now.as_ref(),
            gamma_rate: Lanes::splat(1.0),
        };
        let held_t = Held {
            u_plant: &twin.u_plant[..p],
            ..held_p
        };
        // Lanes done with their sub-steps keep their state: copied only where some lane flies
        // more than one, so that a block flying whole keeps fewer states in memory. (Kept by
        // a blend stored back, which the compiler makes a masked store, slow on AMD's cores.)
        let masked = most > 1;
        for s in 0..most {
            let on = Lanes::splat(f64::from(s)).lt(substeps);
            let ts = tl + h * f64::from(s);
            let rs = cmd.stages(ts, h);
            if masked {
                shape.copy(&mut before_p, &primary.y);
                shape.copy(&mut before_t, &twin.y);
            }
            sub_step(
                &lp,
                &rs,
                rk4,
                (&mut primary.y, &mut twin.y),
                h,
                (&held_p, &held_t),
                r0,
                &mut stages,
            );
            if masked {
                let off = on.negate();
                take_where(shape.live_mut(&mut primary.y), off, shape.live(&before_p));
                take_where(shape.live_mut(&mut twin.y), off, shape.live(&before_t));
            }
        }
        // Gain reset (eq. 40): the loop decides, its twin follows.
        if let Some((threshold, gamma_c)) = reset {
            let e_norm = reset::error_norm(&primary.y[n..2 * n], &primary.y[..n]);
            let fire = reset::fires(&mut reset_armed, e_norm, threshold).and(active);
            reset_fired = fire;
            if fire.any() {
                for copy in [&mut primary, &mut twin] {
                    for i in 0..m {
                        for j in i..m {
                            let g = &mut copy.y[shape.gamma() + shape.entry(i, j)];
                            let c = if i == j { gamma_c } else { Lanes::splat(0.0) };
                            *g = Lanes::select(fire, c, *g);
                        }
                    }
                }
                for (i, f) in sheet.flown.iter_mut().enumerate() {
                    f.resets += u32::from(fire.get(i));
                }
            }
        }
        // Non-finite lanes stop.
        let broken = all_finite(shape.live(&primary.y)).negate().and(active);
        if broken.any() {
            sheet.stop(broken, Stop::NonFinite, t + dt);
        }
        // Keep the twin near: restart it where it went non-finite, rescale where it drifted.
        let active = sheet.active;
        let twin_bad = all_finite(shape.live(&twin.y)).negate().and(active);
        if twin_bad.any() {
            track.inject(&lp, twin_bad, &mut twin, &primary);
        }
        track.follow(&lp, twin_bad, active, &mut twin, &primary);
        // Divergence: observed once more at the next sample, then stopped.
        let mut x2 = Lanes::splat(0.0);
        for x in &primary.y[..n] {
            x2 = x.mul_add(*x, x2);
        }
        diverged = x2
            .sqrt()
            .gt(Lanes::splat(config.divergence_norm))
            .and(active);
    }
    for (i, f) in sheet.flown.iter_mut().enumerate() {
        f.stiffness_max = sheet.stiffness_max.0[i];
        f.substeps_max = sheet.substeps_max.0[i] as u32;
    }
    sheet.flown
}

/// Where every entry is finite: a finite v times 0 is ±0 and adds nothing to a sum, an
/// infinity or a NaN times 0 is NaN, which the sum keeps. One fused multiply-add an entry
/// and one compare, where a test of each entry took three operations.
#[inline(always)]
fn all_finite<const W: usize>(y: &[Lanes<W>]) -> Mask<W> {
    let zero = Lanes::splat(0.0);
    let mut sum = zero;
    for v in y {
        sum = v.mul_add(zero, sum);
    }
    sum.equals(zero)
}

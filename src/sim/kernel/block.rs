//! A block of W closed loops stepped in lockstep, one lane a run: the loops of
//! [`crate::sim::closed_loop`] with the same steps, the same twin and the same decisions, on
//! fixed-size state (N states, M basis functions, one input) held as structure of arrays.
//!
//! Everything a lane owns is a lane of a vector: its delay, Θ*, command, noise, actuator
//! limits, law and gain parameters, its sub-step count and projection. A lane that stops is
//! masked: its state is frozen and its outcome kept.

// Matrix-vector products over fixed sizes read best with their indices.
#![allow(clippy::needless_range_loop)]

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::lanes::{Lanes, Mask};
use crate::law::{GainUpdate, Law};
use crate::sim::{Flight, Flown, Observer, Sample, SimConfig, Stop};

/// The state a loop integrates: x, xm, Θ (M, one input) and Γ (M × M, row-major).
#[derive(Clone, Copy)]
struct State<const W: usize, const N: usize, const M: usize> {
    x: [Lanes<W>; N],
    xm: [Lanes<W>; N],
    theta: [Lanes<W>; M],
    gamma: [[Lanes<W>; M]; M],
}

impl<const W: usize, const N: usize, const M: usize> State<W, N, M> {
    #[inline(always)]
    fn zero() -> Self {
        let z = Lanes::splat(0.0);
        State {
            x: [z; N],
            xm: [z; N],
            theta: [z; M],
            gamma: [[z; M]; M],
        }
    }

    /// self + h · k, lane by lane.
    #[inline(always)]
    fn plus(&self, h: Lanes<W>, k: &Self) -> Self {
        let mut out = *self;
        out.for_each_with(k, |o, k| *o = h.mul_add(*k, *o));
        out
    }

    #[inline(always)]
    fn for_each_with(&mut self, other: &Self, mut f: impl FnMut(&mut Lanes<W>, &Lanes<W>)) {
        for (a, b) in self.x.iter_mut().zip(&other.x) {
            f(a, b);
        }
        for (a, b) in self.xm.iter_mut().zip(&other.xm) {
            f(a, b);
        }
        for (a, b) in self.theta.iter_mut().zip(&other.theta) {
            f(a, b);
        }
        for (ra, rb) in self.gamma.iter_mut().zip(&other.gamma) {
            for (a, b) in ra.iter_mut().zip(rb) {
                f(a, b);
            }
        }
    }

    /// `other` in the lanes of `m`, self elsewhere.
    #[inline(always)]
    fn take_where(&mut self, m: Mask<W>, other: &Self) {
        self.for_each_with(other, |a, b| *a = Lanes::select(m, *b, *a));
    }

    #[inline(always)]
    fn all_finite(&self) -> Mask<W> {
        let mut ok = Mask::splat(true);
        let mut s = *self;
        s.for_each_with(self, |a, _| ok = ok.and(a.is_finite()));
        ok
    }

    #[inline(always)]
    fn gamma_norm2(&self) -> Lanes<W> {
        let mut sum = Lanes::splat(0.0);
        for row in &self.gamma {
            for g in row {
                sum = g.mul_add(*g, sum);
            }
        }
        sum
    }
}

/// What a law does to Θ̇ = -Γn (Φ g + c Θ): its error signal g and leakage c.
#[derive(Clone, Copy, Debug)]
enum LawLanes<const W: usize> {
    None,
    Mrac,
    SigmaMod(Lanes<W>),
    EMod(Lanes<W>),
    Ocm(Lanes<W>),
}

/// The covariance update's parameters, per lane.
#[derive(Clone, Copy, Debug)]
struct Covariance<const W: usize> {
    beta: Lanes<W>,
    eta: Lanes<W>,
    /// R of eq. 39, when the update is normalized.
    normalized_r: Option<Lanes<W>>,
}

/// Inputs held over a step.
#[derive(Clone, Copy)]
struct Held<const W: usize, const N: usize, const M: usize> {
    u_plant: Lanes<W>,
    theta_star: [Lanes<W>; M],
    noise: [Lanes<W>; N],
    gamma_rate: Lanes<W>,
}

/// The plant, design and controller shared by every lane, with each lane's own parameters.
struct Loop<const W: usize, const N: usize, const M: usize> {
    a: [[f64; N]; N],
    b: [f64; N],
    am: [[f64; N]; N],
    bm0: [f64; N],
    pb: [f64; N],
    w: f64,
    kx: [f64; N],
    kr0: f64,
    p: [[f64; N]; N],
    law: LawLanes<W>,
    covariance: Option<Covariance<W>>,
    normalization_r: Option<Lanes<W>>,
    gamma0: Lanes<W>,
    noisy: bool,
    stiff_w: f64,
    stiff_bpb: f64,
    stiff_plant: Lanes<W>,
}

/// Each lane's command, evaluated at the lane's times.
struct Commands<'a, const W: usize> {
    flights: [Option<&'a Flight>; W],
}

impl<const W: usize> Commands<'_, W> {
    #[inline(always)]
    fn at(&self, t: Lanes<W>) -> Lanes<W> {
        let mut r = [0.0; W];
        for (i, f) in self.flights.iter().enumerate() {
            if let Some(f) = f {
                r[i] = f.command.value(t.0[i]);
            }
        }
        Lanes(r)
    }
}

impl<const W: usize, const N: usize, const M: usize> Loop<W, N, M> {
    #[inline(always)]
    fn basis(&self, x: &[Lanes<W>; N]) -> [Lanes<W>; M] {
        let mut phi = [Lanes::splat(1.0); M];
        phi[..N].copy_from_slice(x);
        phi
    }

    #[inline(always)]
    fn normalizer(r: Option<Lanes<W>>, phi: &[Lanes<W>; M]) -> Lanes<W> {
        match r {
            None => Lanes::splat(1.0),
            Some(r) => {
                let mut s = Lanes::splat(0.0);
                for p in phi {
                    s = p.mul_add(*p, s);
                }
                r.mul_add(s, Lanes::splat(1.0)).recip()
            }
        }
    }

    /// The closed loop's right-hand side, as [`crate::sim::dynamics`] has it.
    #[inline(always)]
    fn derivative(&self, y: &State<W, N, M>, r: Lanes<W>, held: &Held<W, N, M>) -> State<W, N, M> {
        let mut d = State::zero();
        let phi_true = self.basis(&y.x);
        let mut up = held.u_plant;
        for j in 0..M {
            up = held.theta_star[j].mul_add(phi_true[j], up);
        }
        for i in 0..N {
            let mut dx = Lanes::splat(0.0);
            let mut dxm = Lanes::splat(0.0);
            for j in 0..N {
                dx = y.x[j].mul_add(Lanes::splat(self.a[i][j]), dx);
                dxm = y.xm[j].mul_add(Lanes::splat(self.am[i][j]), dxm);
            }
            d.x[i] = up.mul_add(Lanes::splat(self.b[i]), dx);
            d.xm[i] = r.mul_add(Lanes::splat(self.bm0[i]), dxm);
        }
        if matches!(self.law, LawLanes::None) {
            return d;
        }
        let mut x_meas = y.x;
        if self.noisy {
            for (x, v) in x_meas.iter_mut().zip(&held.noise) {
                *x += *v;
            }
        }
        let phi = if self.noisy {
            self.basis(&x_meas)
        } else {
            phi_true
        };
        let mut s = Lanes::splat(0.0);
        for i in 0..N {
            s = (y.xm[i] - x_meas[i]).mul_add(Lanes::splat(self.pb[i]), s);
        }
        let (g, leakage) = match self.law {
            LawLanes::None | LawLanes::Mrac => (s, None),
            LawLanes::SigmaMod(sigma) => (s, Some(sigma)),
            LawLanes::EMod(mu) => (s, Some(mu * s.abs())),
            LawLanes::Ocm(nu) => {
                let mut theta_phi = Lanes::splat(0.0);
                for j in 0..M {
                    theta_phi = y.theta[j].mul_add(phi[j], theta_phi);
                }
                (s - nu * theta_phi * self.w, None)
            }
        };
        let mut gphi = [Lanes::splat(0.0); M];
        for (i, gp) in gphi.iter_mut().enumerate() {
            for j in 0..M {
                *gp = y.gamma[i][j].mul_add(phi[j], *gp);
            }
        }
        let scale = Self::normalizer(self.normalization_r, &phi);
        for i in 0..M {
            d.theta[i] = -(scale * gphi[i] * g);
        }
        if let Some(c) = leakage {
            let k = -(scale * c);
            for i in 0..M {
                let mut gt = Lanes::splat(0.0);
                for j in 0..M {
                    gt = y.gamma[i][j].mul_add(y.theta[j], gt);
                }
                d.theta[i] = k.mul_add(gt, d.theta[i]);
            }
        }
        if let Some(cov) = self.covariance {
            let norm = Self::normalizer(cov.normalized_r, &phi);
            let rate_beta = held.gamma_rate * cov.beta;
            let k = -(held.gamma_rate * cov.eta * norm);
            for i in 0..M {
                for j in 0..M {
                    d.gamma[i][j] = (k * gphi[i]).mul_add(gphi[j], rate_beta * y.gamma[i][j]);
                }
            }
        }
        d
    }

    /// ⟨Γ, Γ̇⟩ of the covariance update at `y`, per lane.
    #[inline(always)]
    fn gamma_update_direction(&self, y: &State<W, N, M>, held: &Held<W, N, M>) -> Lanes<W> {
        let Some(cov) = self.covariance else {
            return Lanes::splat(0.0);
        };
        let mut x_meas = y.x;
        if self.noisy {
            for (x, v) in x_meas.iter_mut().zip(&held.noise) {
                *x += *v;
            }
        }
        let phi = self.basis(&x_meas);
        let mut g = [Lanes::splat(0.0); M];
        for (i, gi) in g.iter_mut().enumerate() {
            for j in 0..M {
                *gi = y.gamma[i][j].mul_add(phi[j], *gi);
            }
        }
        let mut gtg = Lanes::splat(0.0);
        for i in 0..M {
            for j in 0..M {
                gtg = (g[i] * y.gamma[i][j]).mul_add(g[j], gtg);
            }
        }
        let c = cov.eta * Self::normalizer(cov.normalized_r, &phi);
        cov.beta * y.gamma_norm2() - c * gtg
    }

    /// The stiffness estimate of [`crate::sim::dynamics`], from the step's measured Φ.
    #[inline(always)]
    fn stiffness(&self, y: &State<W, N, M>, x_meas: &[Lanes<W>; N]) -> Lanes<W> {
        if matches!(self.law, LawLanes::None) {
            return self.stiff_plant;
        }
        let phi = self.basis(x_meas);
        let mut pgp = Lanes::splat(0.0);
        let mut gnorm2 = Lanes::splat(0.0);
        for i in 0..M {
            for j in 0..M {
                pgp = (phi[i] * y.gamma[i][j]).mul_add(phi[j], pgp);
                gnorm2 = y.gamma[i][j].mul_add(y.gamma[i][j], gnorm2);
            }
        }
        let pgp = pgp.max(Lanes::splat(0.0));
        let scale = Self::normalizer(self.normalization_r, &phi);
        let c = scale * pgp;
        let mut rho = self.stiff_plant.max((c * self.stiff_bpb).sqrt());
        let gamma_norm = scale * gnorm2.sqrt();
        let law = match self.law {
            LawLanes::Ocm(nu) => nu * c * self.stiff_w,
            LawLanes::SigmaMod(sigma) => sigma * gamma_norm,
            LawLanes::EMod(mu) => {
                let mut s = Lanes::splat(0.0);
                for i in 0..N {
                    s = (y.xm[i] - x_meas[i]).mul_add(Lanes::splat(self.pb[i]), s);
                }
                mu * s.abs() * gamma_norm
            }
            LawLanes::None | LawLanes::Mrac => Lanes::splat(0.0),
        };
        rho = rho.max(law);
        if let Some(cov) = self.covariance {
            let k = Lanes::splat(2.0) * cov.eta * Self::normalizer(cov.normalized_r, &phi);
            rho = rho.max(k * pgp);
        }
        rho
    }
}

/// One RK4 (or Euler) step of `h` per lane from time `t` per lane.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn integrate<const W: usize, const N: usize, const M: usize>(
    lp: &Loop<W, N, M>,
    cmd: &Commands<W>,
    rk4: bool,
    y: &mut State<W, N, M>,
    t: Lanes<W>,
    h: Lanes<W>,
    held: &Held<W, N, M>,
) {
    let k1 = lp.derivative(y, cmd.at(t), held);
    if !rk4 {
        *y = y.plus(h, &k1);
        return;
    }
    let half = h * 0.5;
    let t_half = t + half;
    let r_half = cmd.at(t_half);
    let k2 = lp.derivative(&y.plus(half, &k1), r_half, held);
    let k3 = lp.derivative(&y.plus(half, &k2), r_half, held);
    let k4 = lp.derivative(&y.plus(h, &k3), cmd.at(t + h), held);
    let sixth = h * (1.0 / 6.0);
    let two = Lanes::splat(2.0);
    let mut sum = k2;
    sum.for_each_with(&k3, |a, b| *a += *b);
    let mut out = *y;
    let mut total = k1;
    total.for_each_with(&sum, |a, b| *a = two.mul_add(*b, *a));
    total.for_each_with(&k4, |a, b| *a += *b);
    out.for_each_with(&total, |o, k| *o = sixth.mul_add(*k, *o));
    *y = out;
}

/// The input delay lines of a block: a ring of past controls, each lane read `whole` samples
/// back and interpolated by `frac` towards the sample before, as [`crate::sim::DelayLine`].
#[derive(Clone)]
struct Delays<const W: usize> {
    ring: Vec<Lanes<W>>,
    whole: [usize; W],
    frac: [f64; W],
    pushes: usize,
}

impl<const W: usize> Delays<W> {
    #[inline(always)]
    fn new(whole: [usize; W], frac: [f64; W]) -> Self {
        let len = whole.iter().max().copied().unwrap_or(0) + 2;
        Delays {
            ring: vec![Lanes::splat(0.0); len],
            whole,
            frac,
            pushes: 0,
        }
    }

    /// Stores this step's controls and returns the controls of `td` ago.
    #[inline(always)]
    fn push(&mut self, u: Lanes<W>) -> Lanes<W> {
        let len = self.ring.len();
        let newest = self.pushes % len;
        self.ring[newest] = u;
        self.pushes += 1;
        let mut out = [0.0; W];
        for (i, o) in out.iter_mut().enumerate() {
            let (whole, frac) = (self.whole[i], self.frac[i]);
            let back = |k: usize| self.ring[(newest + len - k) % len].0[i];
            if frac > 0.0 && self.pushes >= whole + 2 {
                *o = (1.0 - frac) * back(whole) + frac * back(whole + 1);
            } else if frac == 0.0 && self.pushes > whole {
                *o = back(whole);
            }
        }
        Lanes(out)
    }

    /// Moves the stored controls to `base + scale (self - base)` in every lane.
    #[inline(always)]
    fn blend_from(&mut self, base: &Delays<W>, scale: Lanes<W>) {
        for (own, base) in self.ring.iter_mut().zip(&base.ring) {
            *own = scale.mul_add(*own - *base, *base);
        }
    }

    /// `base`'s controls in the lanes of `m`.
    #[inline(always)]
    fn take_where(&mut self, m: Mask<W>, base: &Delays<W>) {
        for (own, base) in self.ring.iter_mut().zip(&base.ring) {
            *own = Lanes::select(m, *base, *own);
        }
    }
}

/// One copy of the block's loops: state, delays and the actuators' last output.
#[derive(Clone)]
struct Copy_<const W: usize, const N: usize, const M: usize> {
    y: State<W, N, M>,
    delays: Delays<W>,
    u: Lanes<W>,
    u_last: Lanes<W>,
    u_plant: Lanes<W>,
    phi: [Lanes<W>; M],
    x_meas: [Lanes<W>; N],
}

/// Per-lane limits of the actuator (infinite where a lane has none).
struct Actuators<const W: usize> {
    position: Lanes<W>,
    rate: Lanes<W>,
}

impl<const W: usize, const N: usize, const M: usize> Copy_<W, N, M> {
    /// u = -Kx x + Kr r - Θᵀ Φ(x) of the measured state, through the actuator and the delay.
    #[inline(always)]
    fn control(
        &mut self,
        lp: &Loop<W, N, M>,
        r: Lanes<W>,
        noise: &[Lanes<W>; N],
        act: &Actuators<W>,
        dt: f64,
    ) {
        for i in 0..N {
            self.x_meas[i] = if lp.noisy {
                self.y.x[i] + noise[i]
            } else {
                self.y.x[i]
            };
        }
        self.phi = lp.basis(&self.x_meas);
        let mut u = Lanes::splat(0.0);
        for j in 0..N {
            u = self.x_meas[j].mul_add(Lanes::splat(-lp.kx[j]), u);
        }
        for j in 0..M {
            u = u - self.y.theta[j] * self.phi[j];
        }
        u = r.mul_add(Lanes::splat(lp.kr0), u);
        let step = act.rate * dt;
        u = u.max(self.u_last - step).min(self.u_last + step);
        u = u.max(-act.position).min(act.position);
        self.u = u;
        self.u_last = u;
        self.u_plant = self.delays.push(u);
    }
}

/// The block's lanes: their flights, recorders and how they ended.
pub struct Lane<'a, O> {
    pub flight: &'a Flight,
    pub observer: O,
    pub flown: Flown,
}

/// Flies up to W flights of N states and M basis functions in lockstep; `lanes` hold each
/// flight with the observer its samples go to. Every flight must share the model and the
/// controller's law and gain kinds with the first ([`super::compatible`]).
#[inline(always)]
pub fn fly<const W: usize, const N: usize, const M: usize, O: Observer>(
    lanes: &mut [Lane<'_, O>],
    config: &SimConfig,
) {
    assert!(
        !lanes.is_empty() && lanes.len() <= W,
        "a block of 1 to W lanes"
    );
    let first = lanes[0].flight;
    let plant = &first.model.plant;
    let design = &first.model.design;
    let dt = config.dt_s;
    let steps = config.steps();
    let rk4 = config.integrator == crate::sim::Integrator::Rk4;
    let limit = config.integrator.stability_limit() * super::super::closed_loop::STIFFNESS_SAFETY;
    let per_lane = |f: &dyn Fn(&Flight) -> f64, pad: f64| {
        let mut out = [pad; W];
        for (o, l) in out.iter_mut().zip(lanes.iter()) {
            *o = f(l.flight);
        }
        Lanes(out)
    };
    let matrix = |m: &nalgebra::DMatrix<f64>| {
        let mut a = [[0.0; N]; N];
        for (i, row) in a.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = m[(i, j)];
            }
        }
        a
    };
    let column = |m: &nalgebra::DMatrix<f64>| {
        let mut c = [0.0; N];
        for (i, v) in c.iter_mut().enumerate() {
            *v = m[(i, 0)];
        }
        c
    };
    let controller = first.controller;
    let law = match controller.law {
        Law::None => LawLanes::None,
        Law::Mrac => LawLanes::Mrac,
        Law::SigmaMod { .. } => LawLanes::SigmaMod(per_lane(
            &|f| match f.controller.law {
                Law::SigmaMod { sigma } => sigma,
                _ => unreachable!("compatible lanes"),
            },
            0.0,
        )),
        Law::EMod { .. } => LawLanes::EMod(per_lane(
            &|f| match f.controller.law {
                Law::EMod { mu } => mu,
                _ => unreachable!("compatible lanes"),
            },
            0.0,
        )),
        Law::Ocm { .. } => LawLanes::Ocm(per_lane(&|f| f.controller.law.nu(), 0.0)),
    };
    let covariance_of = |f: &Flight| match f.controller.gain.update {
        GainUpdate::Covariance {
            beta,
            eta,
            normalized_r,
        } => (beta, eta, normalized_r.unwrap_or(0.0)),
        GainUpdate::Fixed => (0.0, 0.0, 0.0),
    };
    let covariance = match controller.gain.update {
        GainUpdate::Fixed => None,
        GainUpdate::Covariance { normalized_r, .. } => Some(Covariance {
            beta: per_lane(&|f| covariance_of(f).0, 0.0),
            eta: per_lane(&|f| covariance_of(f).1, 0.0),
            normalized_r: normalized_r.map(|_| per_lane(&|f| covariance_of(f).2, 0.0)),
        }),
    };
    let stiffness_plant = per_lane(
        &|f| {
            let d = crate::sim::dynamics::Dynamics::new(f);
            d.plant_stiffness()
        },
        0.0,
    );
    let lp = Loop::<W, N, M> {
        a: matrix(&plant.a),
        b: column(&plant.b),
        am: matrix(&design.am),
        bm0: column(&design.bm),
        pb: column(&design.pb),
        w: design.bt_p_aminv_b[(0, 0)],
        kx: {
            let mut k = [0.0; N];
            for (j, v) in k.iter_mut().enumerate() {
                *v = design.kx[(0, j)];
            }
            k
        },
        kr0: design.kr[(0, 0)],
        p: matrix(&design.p),
        law,
        covariance,
        normalization_r: controller
            .gain
            .normalization_r
            .map(|_| per_lane(&|f| f.controller.gain.normalization_r.unwrap_or(0.0), 0.0)),
        gamma0: per_lane(&|f| f.controller.gain.gamma0, 1.0),
        noisy: lanes.iter().any(|l| l.flight.noise.is_some()),
        stiff_w: design.bt_p_aminv_b[(0, 0)].abs(),
        stiff_bpb: (plant.b.transpose() * &design.pb)[(0, 0)].abs(),
        stiff_plant: stiffness_plant,
    };
    let mut cmd_flights = [None; W];
    for (c, l) in cmd_flights.iter_mut().zip(lanes.iter()) {
        *c = Some(l.flight);
    }
    let cmd = Commands {
        flights: cmd_flights,
    };
    let act = Actuators {
        position: per_lane(
            &|f| f.actuator.position_limit.unwrap_or(f64::INFINITY),
            f64::INFINITY,
        ),
        rate: per_lane(
            &|f| f.actuator.rate_limit.unwrap_or(f64::INFINITY),
            f64::INFINITY,
        ),
    };
    let r0 = controller.gain.projection_r0.map(|_| {
        per_lane(
            &|f| f.controller.gain.projection_r0.unwrap_or(f64::INFINITY),
            f64::INFINITY,
        )
    });
    let reset = controller.gain.reset.map(|_| {
        (
            per_lane(
                &|f| {
                    f.controller
                        .gain
                        .reset
                        .map_or(f64::INFINITY, |r| r.threshold)
                },
                f64::INFINITY,
            ),
            per_lane(
                &|f| {
                    let g = f.controller.gain;
                    g.reset.and_then(|r| r.gamma_c).unwrap_or(g.gamma0)
                },
                1.0,
            ),
        )
    });
    let (mut whole, mut frac) = ([0usize; W], [0.0; W]);
    for (i, l) in lanes.iter().enumerate() {
        (whole[i], frac[i]) = crate::sim::DelayLine::split(l.flight.delay_s, dt);
    }
    let mut primary = Copy_::<W, N, M> {
        y: State::zero(),
        delays: Delays::new(whole, frac),
        u: Lanes::splat(0.0),
        u_last: Lanes::splat(0.0),
        u_plant: Lanes::splat(0.0),
        phi: [Lanes::splat(0.0); M],
        x_meas: [Lanes::splat(0.0); N],
    };
    for (i, l) in lanes.iter().enumerate() {
        let f = l.flight;
        for j in 0..N {
            primary.y.x[j].0[i] = f.x0[j];
            primary.y.xm[j].0[i] = f.xm0[j];
        }
        for j in 0..M {
            primary.y.gamma[j][j].0[i] = f.controller.gain.gamma0;
        }
    }
    let mut twin = primary.clone();
    let twin_size = per_lane(&|f| super::super::closed_loop::twin_size(f), 1.0);
    let mut twin_injected_at = Lanes::splat(1.0);
    let mut twin_now = Lanes::splat(1.0);
    let mut twin_log_scale = Lanes::splat(0.0);
    let mut reset_armed = Mask::splat(true);
    let mut rngs: Vec<Option<(Vec<f64>, ChaCha8Rng)>> = lanes
        .iter()
        .map(|l| {
            l.flight
                .noise
                .as_ref()
                .map(|n| (n.std.clone(), ChaCha8Rng::seed_from_u64(n.seed)))
        })
        .collect();
    let mut epochs: [Option<usize>; W] = [None; W];
    let mut theta_star = [Lanes::splat(0.0); M];
    let mut active = Mask([false; W]);
    for a in active.0.iter_mut().take(lanes.len()) {
        *a = true;
    }
    for l in lanes.iter_mut() {
        l.flown = Flown::default();
    }
    let mut diverged = Mask::splat(false);
    let twin_distance = |twin: &State<W, N, M>, primary: &State<W, N, M>| {
        let mut d2 = Lanes::splat(0.0);
        for i in 0..N {
            for j in 0..N {
                d2 = ((twin.x[i] - primary.x[i]) * Lanes::splat(lp.p[i][j]))
                    .mul_add(twin.x[j] - primary.x[j], d2);
            }
        }
        if !matches!(lp.law, LawLanes::None) {
            let mut t2 = Lanes::splat(0.0);
            for j in 0..M {
                let d = twin.theta[j] - primary.theta[j];
                t2 = d.mul_add(d, t2);
            }
            d2 += t2 * lp.gamma0.recip();
        }
        d2.max(Lanes::splat(0.0)).sqrt()
    };
    let inject = |m: Mask<W>,
                  twin: &mut Copy_<W, N, M>,
                  primary: &Copy_<W, N, M>,
                  injected_at: &mut Lanes<W>,
                  now: &mut Lanes<W>,
                  log_scale: &mut Lanes<W>| {
        twin.y.take_where(m, &primary.y);
        twin.delays.take_where(m, &primary.delays);
        twin.u_last = Lanes::select(m, primary.u_last, twin.u_last);
        let along = twin_size * Lanes::splat((N as f64).sqrt()).recip();
        for x in twin.y.x.iter_mut() {
            *x = Lanes::select(m, *x + along, *x);
        }
        *log_scale = Lanes::select(m, Lanes::splat(0.0), *log_scale);
        let d = twin_distance(&twin.y, &primary.y);
        *injected_at = Lanes::select(m, d, *injected_at);
        *now = Lanes::select(m, d, *now);
    };
    let mut noise = [Lanes::splat(0.0); N];
    for k in 0..=steps {
        let t = k as f64 * dt;
        let tl = Lanes::splat(t);
        // A new plant: Θ* of the lane's epoch, and the twin injected afresh.
        let mut injected = Mask::splat(false);
        for (i, l) in lanes.iter().enumerate() {
            if !active.0[i] {
                continue;
            }
            let now = l.flight.uncertainty_epoch(t);
            if epochs[i] != Some(now) {
                epochs[i] = Some(now);
                injected.0[i] = true;
                let ts = l.flight.theta_star_at(t);
                for (j, v) in theta_star.iter_mut().enumerate() {
                    v.0[i] = ts.map_or(0.0, |m| m[(j, 0)]);
                }
            }
        }
        if injected.any() {
            inject(
                injected,
                &mut twin,
                &primary,
                &mut twin_injected_at,
                &mut twin_now,
                &mut twin_log_scale,
            );
        }
        let r = cmd.at(tl);
        if lp.noisy {
            for (i, rng) in rngs.iter_mut().enumerate() {
                if let (Some((std, rng)), true) = (rng, active.0[i]) {
                    for (v, s) in noise.iter_mut().zip(std.iter()) {
                        let z: f64 = rng.sample(StandardNormal);
                        v.0[i] = s * z;
                    }
                }
            }
        }
        primary.control(&lp, r, &noise, &act, dt);
        twin.control(&lp, r, &noise, &act, dt);
        let stiffness = lp.stiffness(&primary.y, &primary.x_meas);
        let growth = (twin_now.max(Lanes::splat(f64::MIN_POSITIVE)) * twin_injected_at.recip())
            .0
            .map(f64::ln);
        let gamma_scale = Loop::<W, N, M>::normalizer(lp.normalization_r, &primary.phi);
        for (i, l) in lanes.iter_mut().enumerate() {
            if !active.0[i] {
                continue;
            }
            let x: [f64; N] = std::array::from_fn(|j| primary.y.x[j].0[i]);
            let xm: [f64; N] = std::array::from_fn(|j| primary.y.xm[j].0[i]);
            let theta: [f64; M] = std::array::from_fn(|j| primary.y.theta[j].0[i]);
            let ts: [f64; M] = std::array::from_fn(|j| theta_star[j].0[i]);
            let mut gamma = [0.0; 64];
            for a in 0..M {
                for b in 0..M {
                    gamma[b * M + a] = primary.y.gamma[a][b].0[i];
                }
            }
            l.observer.observe(&Sample {
                t,
                x: &x,
                xm: &xm,
                r: r.0[i],
                u: &[primary.u.0[i]],
                u_plant: &[primary.u_plant.0[i]],
                theta: &theta,
                gamma: &gamma[..M * M],
                gamma_scale: gamma_scale.0[i],
                theta_star: &ts,
                twin_growth: growth[i] + twin_log_scale.0[i],
                twin_injected: injected.0[i],
                stiffness: stiffness.0[i],
            });
        }
        if k == steps {
            for (i, l) in lanes.iter_mut().enumerate() {
                if active.0[i] {
                    l.flown.t_end_s = t;
                }
            }
            return;
        }
        // Diverged lanes were observed once more; they stop now.
        for (i, l) in lanes.iter_mut().enumerate() {
            if diverged.0[i] && active.0[i] {
                active.0[i] = false;
                l.flown.t_end_s = t;
                l.flown.stop = Stop::Diverged;
            }
        }
        if !active.any() {
            return;
        }
        // Sub-steps: each lane its own count; lanes past the cap stop.
        let mut substeps = [1u32; W];
        for (i, l) in lanes.iter_mut().enumerate() {
            if !active.0[i] {
                continue;
            }
            let rho = stiffness.0[i];
            l.flown.stiffness_max = l.flown.stiffness_max.max(rho);
            let n = (dt * rho / limit).ceil().max(1.0);
            if n > f64::from(config.max_substeps) || !n.is_finite() {
                active.0[i] = false;
                l.flown.stop = Stop::IntegratorLimit;
                l.flown.t_end_s = t;
                l.flown.dt_needed_s = Some(limit / rho);
                continue;
            }
            substeps[i] = n as u32;
            l.flown.substeps_max = l.flown.substeps_max.max(substeps[i]);
        }
        if !active.any() {
            return;
        }
        let most = substeps.iter().copied().max().unwrap_or(1);
        let h = Lanes(std::array::from_fn(|i| dt / f64::from(substeps[i])));
        let held_of = |c: &Copy_<W, N, M>| Held {
            u_plant: c.u_plant,
            theta_star,
            noise,
            gamma_rate: Lanes::splat(1.0),
        };
        let (held_p, held_t) = (held_of(&primary), held_of(&twin));
        for s in 0..most {
            let on = Mask(std::array::from_fn(|i| active.0[i] && s < substeps[i]));
            let ts = tl + h * f64::from(s);
            let before_p = primary.y;
            let before_t = twin.y;
            match r0 {
                None => {
                    integrate(&lp, &cmd, rk4, &mut primary.y, ts, h, &held_p);
                    integrate(&lp, &cmd, rk4, &mut twin.y, ts, h, &held_t);
                }
                Some(r0) => {
                    let (rate, scale) = project(&lp, &cmd, rk4, &mut primary.y, ts, h, &held_p, r0);
                    let held = Held {
                        gamma_rate: rate,
                        ..held_t
                    };
                    integrate(&lp, &cmd, rk4, &mut twin.y, ts, h, &held);
                    for row in twin.y.gamma.iter_mut() {
                        for g in row.iter_mut() {
                            *g = *g * scale;
                        }
                    }
                }
            }
            // Lanes done with their sub-steps, or stopped, keep their state.
            let off = on.negate();
            primary.y.take_where(off, &before_p);
            twin.y.take_where(off, &before_t);
        }
        // Gain reset (eq. 40): the loop decides, its twin follows.
        if let Some((threshold, gamma_c)) = reset {
            let mut e2 = Lanes::splat(0.0);
            for i in 0..N {
                let e = primary.y.xm[i] - primary.y.x[i];
                e2 = e.mul_add(e, e2);
            }
            let over = e2.sqrt().gt(threshold);
            reset_armed = reset_armed.or(over.negate());
            let fire = over.and(reset_armed).and(active);
            reset_armed = reset_armed.and(fire.negate());
            if fire.any() {
                for copy in [&mut primary, &mut twin] {
                    for a in 0..M {
                        for b in 0..M {
                            let v = if a == b { gamma_c } else { Lanes::splat(0.0) };
                            copy.y.gamma[a][b] = Lanes::select(fire, v, copy.y.gamma[a][b]);
                        }
                    }
                }
                for (i, l) in lanes.iter_mut().enumerate() {
                    l.flown.resets += u32::from(fire.0[i]);
                }
            }
        }
        // Non-finite lanes stop.
        let finite = primary.y.all_finite();
        for (i, l) in lanes.iter_mut().enumerate() {
            if active.0[i] && !finite.0[i] {
                active.0[i] = false;
                l.flown.stop = Stop::NonFinite;
                l.flown.t_end_s = t + dt;
            }
        }
        // Keep the twin near: restart it where it went non-finite, rescale where it drifted.
        let twin_bad = twin.y.all_finite().negate().and(active);
        if twin_bad.any() {
            inject(
                twin_bad,
                &mut twin,
                &primary,
                &mut twin_injected_at,
                &mut twin_now,
                &mut twin_log_scale,
            );
        }
        let d = twin_distance(&twin.y, &primary.y);
        twin_now = Lanes::select(twin_bad, twin_now, d);
        let ratio = twin_now * twin_injected_at.recip();
        let (lo, hi) = super::super::closed_loop::TWIN_BAND;
        let far = ratio
            .gt(Lanes::splat(hi))
            .or(ratio
                .le(Lanes::splat(lo))
                .and(twin_now.gt(Lanes::splat(0.0))))
            .and(twin_bad.negate())
            .and(active);
        if far.any() {
            let scale = Lanes::select(far, ratio.recip(), Lanes::splat(1.0));
            let mut y = twin.y;
            y.for_each_with(&primary.y, |o, b| *o = scale.mul_add(*o - *b, *b));
            twin.y = y;
            twin.u_last = scale.mul_add(twin.u_last - primary.u_last, primary.u_last);
            twin.delays.blend_from(&primary.delays, scale);
            twin_log_scale = twin_log_scale - Lanes(scale.0.map(f64::ln));
            twin_now = Lanes::select(far, twin_injected_at, twin_now);
        }
        // Divergence: observed once more at the next sample, then stopped.
        let mut x2 = Lanes::splat(0.0);
        for x in &primary.y.x {
            x2 = x.mul_add(*x, x2);
        }
        diverged = x2
            .sqrt()
            .gt(Lanes::splat(config.divergence_norm))
            .and(active);
    }
}

/// One sub-step under projection (eq. 38), lane by lane as
/// [`crate::sim::closed_loop`]'s `Loop::project`; returns the rate the update ran at and the
/// scale that put Γ back on the bound, for the twin to follow.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn project<const W: usize, const N: usize, const M: usize>(
    lp: &Loop<W, N, M>,
    cmd: &Commands<W>,
    rk4: bool,
    y: &mut State<W, N, M>,
    t: Lanes<W>,
    h: Lanes<W>,
    held: &Held<W, N, M>,
    r0: Lanes<W>,
) -> (Lanes<W>, Lanes<W>) {
    let before = *y;
    integrate(lp, cmd, rk4, y, t, h, held);
    let (old2, new2, bound2) = (before.gamma_norm2(), y.gamma_norm2(), r0 * r0);
    let needs = new2.gt(bound2).and(new2.gt(old2));
    let one = Lanes::splat(1.0);
    if !needs.any() {
        return (one, one);
    }
    let free = *y;
    // Along the chord: the root of ‖Γ_k + α ΔΓ‖ = R0 (0 on the bound).
    let mut a = Lanes::splat(0.0);
    let mut b = Lanes::splat(0.0);
    for i in 0..M {
        for j in 0..M {
            let delta = free.gamma[i][j] - before.gamma[i][j];
            a = delta.mul_add(delta, a);
            b = before.gamma[i][j].mul_add(delta, b);
        }
    }
    let c = old2 - bound2;
    let zero = Lanes::splat(0.0);
    let inside = bound2.gt(old2);
    // a = ‖ΔΓ‖² > 0 where the step raised ‖Γ‖ from inside; elsewhere the root is not used.
    let a = Lanes::select(needs.and(inside), a, one);
    let root = ((b * b - a * c).sqrt() - b) * a.recip();
    let along_chord = Lanes::select(inside, root.max(zero).min(one), zero);
    let d_free = lp.gamma_update_direction(&free, held);
    *y = before;
    let held_still = Held {
        gamma_rate: zero,
        ..*held
    };
    integrate(lp, cmd, rk4, y, t, h, &held_still);
    let d_held = lp.gamma_update_direction(y, held);
    let still_outward = zero.le(d_held);
    let turned = d_free.le(zero);
    let denominator = Lanes::select(still_outward.or(turned), one, d_held - d_free);
    let to_tangent = Lanes::select(
        still_outward,
        zero,
        Lanes::select(turned, one, d_held * denominator.recip()),
    );
    let rate = Lanes::select(needs, along_chord.max(to_tangent), one);
    // Lanes that need it fly again at their rate; the others keep the free sub-step.
    *y = before;
    let held_at_rate = Held {
        gamma_rate: rate,
        ..*held
    };
    integrate(lp, cmd, rk4, y, t, h, &held_at_rate);
    y.take_where(needs.negate(), &free);
    let norm2 = y.gamma_norm2();
    let scale = Lanes::select(needs.and(norm2.gt(bound2)), r0 * norm2.sqrt().recip(), one);
    for row in y.gamma.iter_mut() {
        for g in row.iter_mut() {
            *g = *g * scale;
        }
    }
    (rate, scale)
}

//! A block of W closed loops stepped in lockstep, one lane a run: the loops of
//! [`crate::sim::closed_loop`] with the same steps, the same twin and the same decisions, on
//! fixed-size state (N states, M basis functions, one input) held as structure of arrays.
//!
//! Everything a lane owns is a lane of a vector: its delay, Θ*, command, noise, actuator
//! limits, law and gain parameters, its sub-step count and projection. A lane that stops has
//! its outcome kept; its state flies on with the block, unread (masked out of every decision
//! and sum).

// Matrix-vector products over fixed sizes read best with their indices.
#![allow(clippy::needless_range_loop)]

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use super::lanes::{Lanes, Mask, Sym};
use super::watch::{Block, Watch};
use crate::law::gain::{dot, gamma_times, inner, norm2, quadratic};
use crate::law::{
    AdaptiveLaw, Covariance, GainSize, MAX_PARAMS, Tracking, normalization, projection, reset,
};
use crate::sim::{Command, Flight, Flown, SimConfig, Stop};

/// The state a loop integrates: x, xm, Θ (M, one input) and Γ (M × M, symmetric).
#[derive(Clone, Copy)]
struct State<const W: usize, const N: usize, const M: usize, const G: usize> {
    x: [Lanes<W>; N],
    xm: [Lanes<W>; N],
    theta: [Lanes<W>; M],
    gamma: Sym<W, M, G>,
}

impl<const W: usize, const N: usize, const M: usize, const G: usize> State<W, N, M, G> {
    #[inline(always)]
    fn zero() -> Self {
        let z = Lanes::splat(0.0);
        State {
            x: [z; N],
            xm: [z; N],
            theta: [z; M],
            gamma: Sym::diagonal(z),
        }
    }

    /// Entries in all: x, xm, Θ and Γ's triangle, the order of [`State::slot`].
    const SLOTS: usize = 2 * N + M + G;

    /// Entry `c` of x, xm, Θ and Γ's triangle counted in that order.
    #[inline(always)]
    fn slot(&mut self, c: usize) -> &mut Lanes<W> {
        if c < N {
            &mut self.x[c]
        } else if c < 2 * N {
            &mut self.xm[c - N]
        } else if c < 2 * N + M {
            &mut self.theta[c - 2 * N]
        } else {
            self.gamma.entry(c - 2 * N - M)
        }
    }

    /// The value of [`State::slot`] `c`.
    #[inline(always)]
    fn get(&self, c: usize) -> Lanes<W> {
        if c < N {
            self.x[c]
        } else if c < 2 * N {
            self.xm[c - N]
        } else if c < 2 * N + M {
            self.theta[c - 2 * N]
        } else {
            self.gamma.entries()[c - 2 * N - M]
        }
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
        self.gamma.for_each_with(&other.gamma, f);
    }

    /// `other` in the lanes of `m`, self elsewhere.
    #[inline(always)]
    fn take_where(&mut self, m: Mask<W>, other: &Self) {
        self.for_each_with(other, |a, b| *a = Lanes::select(m, *b, *a));
    }

    /// Where every entry is finite: a finite v times 0 is ±0 and adds nothing to a sum, an
    /// infinity or a NaN times 0 is NaN, which the sum keeps. One fused multiply-add an entry
    /// and one compare, where a test of each entry took three operations. (Loops over arrays,
    /// which the compiler unrolls: over chained iterators it kept a loop with a branch an
    /// entry.)
    #[inline(always)]
    fn all_finite(&self) -> Mask<W> {
        let zero = Lanes::splat(0.0);
        let mut sum = zero;
        for v in &self.x {
            sum = v.mul_add(zero, sum);
        }
        for v in &self.xm {
            sum = v.mul_add(zero, sum);
        }
        for v in &self.theta {
            sum = v.mul_add(zero, sum);
        }
        for v in self.gamma.entries() {
            sum = v.mul_add(zero, sum);
        }
        sum.equals(zero)
    }

    #[inline(always)]
    fn scale_gamma(&mut self, scale: Lanes<W>) {
        self.gamma.for_each(|g| *g = *g * scale);
    }

    #[inline(always)]
    fn gamma_norm2(&self) -> Lanes<W> {
        norm2(self.gamma_at(), M)
    }

    /// Γ entry by entry.
    #[inline(always)]
    fn gamma_at(&self) -> impl Fn(usize, usize) -> Lanes<W> + Copy + '_ {
        |i, j| self.gamma.at(i, j)
    }
}

/// What the law sees at a state (one input): s = Bᵀ P e, and Wᵀ Θᵀ Φ when it asks.
struct LaneTracking<'a, const W: usize, const M: usize> {
    s: Lanes<W>,
    theta: &'a [Lanes<W>; M],
    phi: &'a [Lanes<W>; M],
    w: f64,
}

impl<const W: usize, const M: usize> Tracking<Lanes<W>> for LaneTracking<'_, W, M> {
    #[inline(always)]
    fn s(&self, _k: usize) -> Lanes<W> {
        self.s
    }
    #[inline(always)]
    fn s_norm(&self) -> Lanes<W> {
        self.s.abs()
    }
    #[inline(always)]
    fn w_theta_phi(&self, _k: usize) -> Lanes<W> {
        Lanes::splat(self.w) * dot(M, |j| (self.theta[j], self.phi[j]))
    }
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
struct Loop<const W: usize, const N: usize, const M: usize, L> {
    a: [[f64; N]; N],
    b: [f64; N],
    am: [[f64; N]; N],
    bm0: [f64; N],
    pb: [f64; N],
    w: f64,
    kx: [f64; N],
    kr0: f64,
    p: [[f64; N]; N],
    /// The law's parameters, in the order of its list.
    params: [Lanes<W>; MAX_PARAMS],
    law: std::marker::PhantomData<L>,
    /// The covariance update's parameters, per lane.
    covariance: Option<Covariance<Lanes<W>>>,
    normalization_r: Option<Lanes<W>>,
    gamma0: Lanes<W>,
    noisy: bool,
    stiff_w: f64,
    stiff_bpb: f64,
    stiff_plant: Lanes<W>,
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

impl<const W: usize, const N: usize, const M: usize, L: AdaptiveLaw> Loop<W, N, M, L> {
    #[inline(always)]
    fn basis(&self, x: &[Lanes<W>; N]) -> [Lanes<W>; M] {
        let mut phi = [Lanes::splat(1.0); M];
        for (p, v) in phi.iter_mut().zip(x) {
            *p = *v;
        }
        phi
    }

    /// What the law sees at `y` from the measured state and its basis.
    #[inline(always)]
    fn tracking<'a, const G: usize>(
        &self,
        y: &'a State<W, N, M, G>,
        x_meas: &[Lanes<W>; N],
        phi: &'a [Lanes<W>; M],
    ) -> LaneTracking<'a, W, M> {
        LaneTracking {
            s: dot(N, |i| (y.xm[i] - x_meas[i], Lanes::splat(self.pb[i]))),
            theta: &y.theta,
            phi,
            w: self.w,
        }
    }

    /// The closed loop's right-hand side at `y`, as [`crate::sim::dynamics`] has it, handed
    /// to `out` entry by entry ([`State::slot`]'s order) as soon as each is known, so that a
    /// stage of RK4 can sum it into its points without a state of derivatives in between.
    #[inline(always)]
    fn derivative<const G: usize>(
        &self,
        y: &State<W, N, M, G>,
        r: Lanes<W>,
        held: &Held<W, N, M>,
        out: &mut impl Sink<W>,
    ) {
        let zero = Lanes::splat(0.0);
        let phi_true = self.basis(&y.x);
        let mut up = held.u_plant;
        for j in 0..M {
            up = held.theta_star[j].mul_add(phi_true[j], up);
        }
        for i in 0..N {
            let dx = dot(N, |j| (y.x[j], Lanes::splat(self.a[i][j])));
            let dxm = dot(N, |j| (y.xm[j], Lanes::splat(self.am[i][j])));
            out.put(i, up.mul_add(Lanes::splat(self.b[i]), dx));
            out.put(N + i, r.mul_add(Lanes::splat(self.bm0[i]), dxm));
        }
        let (theta_at, gamma_at) = (2 * N, 2 * N + M);
        if !L::ADAPTS {
            for c in theta_at..State::<W, N, M, G>::SLOTS {
                out.put(c, zero);
            }
            return;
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
        let at = self.tracking(y, &x_meas, &phi);
        let g = L::signal(&self.params, &at, 0);
        let leakage = L::LEAKS.then(|| L::leakage(&self.params, &at));
        let mut gphi = [zero; M];
        gamma_times(y.gamma_at(), &phi, &mut gphi);
        let scale = normalization::factor(self.normalization_r, &phi);
        let scaled = -(scale * g);
        for i in 0..M {
            let mut d = gphi[i] * scaled;
            if let Some(c) = leakage {
                let k = -(scale * c);
                let gt = dot(M, |j| (y.gamma.at(i, j), y.theta[j]));
                d = k.mul_add(gt, d);
            }
            out.put(theta_at + i, d);
        }
        match self.covariance {
            Some(cov) => {
                let weight = cov.weight(&phi);
                for i in 0..M {
                    let row = cov.row(weight, gphi[i]);
                    for j in i..M {
                        let v = cov.gamma_dot(held.gamma_rate, row, y.gamma.at(i, j), gphi[j]);
                        out.put(gamma_at + Sym::<W, M, G>::entry_of(i, j), v);
                    }
                }
            }
            None => {
                for k in 0..G {
                    out.put(gamma_at + k, zero);
                }
            }
        }
    }

    /// The twin's distance from the loop: sqrt(δxᵀ P δx + ‖δΘ‖² / γ0) (x alone without a law).
    #[inline(always)]
    fn twin_distance<const G: usize>(
        &self,
        twin: &State<W, N, M, G>,
        primary: &State<W, N, M, G>,
    ) -> Lanes<W> {
        let mut d2 = Lanes::splat(0.0);
        for i in 0..N {
            for j in 0..N {
                d2 = ((twin.x[i] - primary.x[i]) * Lanes::splat(self.p[i][j]))
                    .mul_add(twin.x[j] - primary.x[j], d2);
            }
        }
        if L::ADAPTS {
            let mut t2 = Lanes::splat(0.0);
            for j in 0..M {
                let d = twin.theta[j] - primary.theta[j];
                t2 = d.mul_add(d, t2);
            }
            d2 += t2 * self.gamma0.recip();
        }
        d2.max(Lanes::splat(0.0)).sqrt()
    }

    /// ⟨Γ, Γ̇⟩ of the covariance update at `y`, per lane.
    #[inline(always)]
    fn gamma_update_direction<const G: usize>(
        &self,
        y: &State<W, N, M, G>,
        held: &Held<W, N, M>,
    ) -> Lanes<W> {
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
        gamma_times(y.gamma_at(), &phi, &mut g);
        cov.direction(
            cov.weight(&phi),
            y.gamma_norm2(),
            quadratic(y.gamma_at(), &g),
        )
    }

    /// The stiffness estimate of [`crate::sim::dynamics`], from the step's measured Φ.
    #[inline(always)]
    fn stiffness<const G: usize>(&self, y: &State<W, N, M, G>, x_meas: &[Lanes<W>; N]) -> Lanes<W> {
        if !L::ADAPTS {
            return self.stiff_plant;
        }
        let phi = self.basis(x_meas);
        let gnorm2 = y.gamma_norm2();
        let pgp = quadratic(y.gamma_at(), &phi).max(Lanes::splat(0.0));
        let scale = normalization::factor(self.normalization_r, &phi);
        let c = scale * pgp;
        let mut rho = self.stiff_plant.max((c * self.stiff_bpb).sqrt());
        let gain = GainSize {
            norm: scale * gnorm2.sqrt(),
            phi_gamma_phi: c,
            w: self.stiff_w,
        };
        let at = self.tracking(y, x_meas, &phi);
        rho = rho.max(L::stiffness(&self.params, &at, &gain));
        if let Some(cov) = self.covariance {
            rho = rho.max(cov.stiffness(cov.weight(&phi), pgp));
        }
        rho
    }
}

/// Where a stage of the integrator puts the derivative, entry by entry ([`State::slot`]'s
/// order). Each is a type with an always-inlined method, not a closure: a closure called once
/// an entry was left a call of its own, its intrinsics calls too.
trait Sink<const W: usize> {
    fn put(&mut self, c: usize, k: Lanes<W>);
}

/// y + h k, into y (Euler, from a copy of y's start).
struct Advance<'a, const W: usize, const N: usize, const M: usize, const G: usize> {
    y: &'a mut State<W, N, M, G>,
    h: Lanes<W>,
}

impl<const W: usize, const N: usize, const M: usize, const G: usize> Sink<W>
    for Advance<'_, W, N, M, G>
{
    #[inline(always)]
    fn put(&mut self, c: usize, k: Lanes<W>) {
        let v = self.y.slot(c);
        *v = self.h.mul_add(k, *v);
    }
}

/// k kept, and the next stage's point y + h k.
struct Keep<'a, const W: usize, const N: usize, const M: usize, const G: usize> {
    y: &'a State<W, N, M, G>,
    h: Lanes<W>,
    k: &'a mut State<W, N, M, G>,
    point: &'a mut State<W, N, M, G>,
}

impl<const W: usize, const N: usize, const M: usize, const G: usize> Sink<W>
    for Keep<'_, W, N, M, G>
{
    #[inline(always)]
    fn put(&mut self, c: usize, k: Lanes<W>) {
        *self.k.slot(c) = k;
        *self.point.slot(c) = self.h.mul_add(k, self.y.get(c));
    }
}

/// k3: k1 becomes k1 + 2 (k2 + k3), and the last stage's point is y + h k3.
struct Third<'a, const W: usize, const N: usize, const M: usize, const G: usize> {
    y: &'a State<W, N, M, G>,
    h: Lanes<W>,
    k1: &'a mut State<W, N, M, G>,
    k2: &'a State<W, N, M, G>,
    point: &'a mut State<W, N, M, G>,
}

impl<const W: usize, const N: usize, const M: usize, const G: usize> Sink<W>
    for Third<'_, W, N, M, G>
{
    #[inline(always)]
    fn put(&mut self, c: usize, k: Lanes<W>) {
        let k1 = self.k1.slot(c);
        *k1 = Lanes::splat(2.0).mul_add(self.k2.get(c) + k, *k1);
        *self.point.slot(c) = self.h.mul_add(k, self.y.get(c));
    }
}

/// k4: y + h/6 (k1 + 2 (k2 + k3) + k4), into y.
struct Last<'a, const W: usize, const N: usize, const M: usize, const G: usize> {
    y: &'a mut State<W, N, M, G>,
    sixth: Lanes<W>,
    sum: &'a State<W, N, M, G>,
}

impl<const W: usize, const N: usize, const M: usize, const G: usize> Sink<W>
    for Last<'_, W, N, M, G>
{
    #[inline(always)]
    fn put(&mut self, c: usize, k: Lanes<W>) {
        let total = self.sum.get(c) + k;
        let v = self.y.slot(c);
        *v = self.sixth.mul_add(total, *v);
    }
}

/// One RK4 (or Euler) step of `h` per lane, the command at its stages given. Each stage's
/// derivative goes straight into the sums it is needed in (the next stage's point, and
/// k1 + 2 (k2 + k3) before k4 is flown): the same operations as the scalar integrator's,
/// without a state of derivatives stored and loaded again in between.
#[inline(always)]
fn integrate<const W: usize, const N: usize, const M: usize, const G: usize, L: AdaptiveLaw>(
    lp: &Loop<W, N, M, L>,
    r: &[Lanes<W>; 3],
    rk4: bool,
    y: &mut State<W, N, M, G>,
    h: Lanes<W>,
    held: &Held<W, N, M>,
) {
    if !rk4 {
        let start = *y;
        lp.derivative(&start, r[0], held, &mut Advance { y, h });
        return;
    }
    let half = h * 0.5;
    let zero = State::<W, N, M, G>::zero();
    let (mut k1, mut k2, mut p, mut q) = (zero, zero, zero, zero);
    let (k1, k2, p, q) = (&mut k1, &mut k2, &mut p, &mut q);
    lp.derivative(
        y,
        r[0],
        held,
        &mut Keep {
            y,
            h: half,
            k: k1,
            point: p,
        },
    );
    lp.derivative(
        p,
        r[1],
        held,
        &mut Keep {
            y,
            h: half,
            k: k2,
            point: q,
        },
    );
    lp.derivative(
        q,
        r[1],
        held,
        &mut Third {
            y,
            h,
            k1,
            k2,
            point: p,
        },
    );
    let sixth = h * (1.0 / 6.0);
    lp.derivative(p, r[2], held, &mut Last { y, sixth, sum: k1 });
}

/// The input delay lines of a block: a ring of past controls (its length a power of two)
/// in which each lane stores a control `whole` slots ahead of the step it was commanded at,
/// so that every lane's control of `td` ago is in the same slot: one load for the block,
/// interpolated by `frac` towards the slot before, as [`crate::sim::DelayLine`].
#[derive(Clone)]
struct Delays<const W: usize> {
    ring: Vec<Lanes<W>>,
    whole: [usize; W],
    frac: Lanes<W>,
    /// Pushes after which a lane reads stored controls (before, it reads 0).
    ready: Lanes<W>,
    pushes: usize,
}

impl<const W: usize> Delays<W> {
    #[inline(always)]
    fn new(whole: [usize; W], frac: [f64; W]) -> Self {
        let len = (whole.iter().max().copied().unwrap_or(0) + 2).next_power_of_two();
        Delays {
            ring: vec![Lanes::splat(0.0); len],
            whole,
            frac: Lanes(frac),
            ready: Lanes(std::array::from_fn(|i| {
                (whole[i] + usize::from(frac[i] > 0.0) + 1) as f64
            })),
            pushes: 0,
        }
    }

    /// Stores this step's controls and returns the controls of `td` ago.
    #[inline(always)]
    fn push(&mut self, u: Lanes<W>) -> Lanes<W> {
        let wrap = self.ring.len() - 1;
        let newest = self.pushes;
        for i in 0..W {
            self.ring[(newest + self.whole[i]) & wrap].0[i] = u.0[i];
        }
        self.pushes += 1;
        // Slot `newest` holds each lane's control of `whole` steps ago, the slot before it
        // the control of one step earlier (the ring holds at least whole + 2 slots).
        let later = self.ring[newest & wrap];
        let earlier = self.ring[newest.wrapping_sub(1) & wrap];
        let zero = Lanes::splat(0.0);
        let between = (Lanes::splat(1.0) - self.frac) * later + self.frac * earlier;
        let out = Lanes::select(self.frac.gt(zero), between, later);
        Lanes::select(self.ready.le(Lanes::splat(self.pushes as f64)), out, zero)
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
struct Copy_<const W: usize, const N: usize, const M: usize, const G: usize> {
    y: State<W, N, M, G>,
    delays: Delays<W>,
    u: Lanes<W>,
    u_last: Lanes<W>,
    u_plant: Lanes<W>,
    phi: [Lanes<W>; M],
    x_meas: [Lanes<W>; N],
}

/// The twin's distance from the loop, per lane: at its injection, now, and the log of its
/// rescalings since, with the size it is injected at.
struct Track<const W: usize> {
    size: Lanes<W>,
    injected_at: Lanes<W>,
    now: Lanes<W>,
    log_scale: Lanes<W>,
}

impl<const W: usize> Track<W> {
    /// Puts the twin of the lanes of `m` back at its injection distance from the loop.
    #[inline(always)]
    fn inject<const N: usize, const M: usize, const G: usize, L: AdaptiveLaw>(
        &mut self,
        lp: &Loop<W, N, M, L>,
        m: Mask<W>,
        twin: &mut Copy_<W, N, M, G>,
        primary: &Copy_<W, N, M, G>,
    ) {
        twin.y.take_where(m, &primary.y);
        twin.delays.take_where(m, &primary.delays);
        twin.u_last = Lanes::select(m, primary.u_last, twin.u_last);
        let along = self.size * Lanes::splat((N as f64).sqrt()).recip();
        for x in twin.y.x.iter_mut() {
            *x = Lanes::select(m, *x + along, *x);
        }
        self.log_scale = Lanes::select(m, Lanes::splat(0.0), self.log_scale);
        let d = lp.twin_distance(&twin.y, &primary.y);
        self.injected_at = Lanes::select(m, d, self.injected_at);
        self.now = Lanes::select(m, d, self.now);
    }

    /// Measures the twin after a step (but where it was just restarted, `bad`), and rescales
    /// it towards the loop where it drifted out of the band.
    #[inline(always)]
    fn follow<const N: usize, const M: usize, const G: usize, L: AdaptiveLaw>(
        &mut self,
        lp: &Loop<W, N, M, L>,
        bad: Mask<W>,
        active: Mask<W>,
        twin: &mut Copy_<W, N, M, G>,
        primary: &Copy_<W, N, M, G>,
    ) {
        let d = lp.twin_distance(&twin.y, &primary.y);
        self.now = Lanes::select(bad, self.now, d);
        let ratio = self.now * self.injected_at.recip();
        let (lo, hi) = super::super::closed_loop::TWIN_BAND;
        let far = ratio
            .gt(Lanes::splat(hi))
            .or(ratio
                .le(Lanes::splat(lo))
                .and(self.now.gt(Lanes::splat(0.0))))
            .and(bad.negate())
            .and(active);
        if far.any() {
            let scale = Lanes::select(far, ratio.recip(), Lanes::splat(1.0));
            let mut y = twin.y;
            y.for_each_with(&primary.y, |o, b| *o = scale.mul_add(*o - *b, *b));
            twin.y = y;
            twin.u_last = scale.mul_add(twin.u_last - primary.u_last, primary.u_last);
            twin.delays.blend_from(&primary.delays, scale);
            self.log_scale = self.log_scale - Lanes(scale.0.map(f64::ln));
            self.now = Lanes::select(far, self.injected_at, self.now);
        }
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

impl<const W: usize, const N: usize, const M: usize, const G: usize> Copy_<W, N, M, G> {
    /// u = -Kx x + Kr r - Θᵀ Φ(x) of the measured state, through the actuator and the delay.
    #[inline(always)]
    fn control<L: AdaptiveLaw>(
        &mut self,
        lp: &Loop<W, N, M, L>,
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
        let mut u = dot(N, |j| (self.x_meas[j], Lanes::splat(-lp.kx[j])));
        for j in 0..M {
            u = u - self.y.theta[j] * self.phi[j];
        }
        u = r.mul_add(Lanes::splat(lp.kr0), u);
        if act.rate_limited {
            let step = act.rate * dt;
            u = u.max(self.u_last - step).min(self.u_last + step);
        }
        if act.position_limited {
            u = u.max(-act.position).min(act.position);
        }
        self.u = u;
        self.u_last = u;
        self.u_plant = self.delays.push(u);
    }
}

/// Flies up to W flights of N states and M basis functions in lockstep, showing `watch` the
/// block at every sample, and returns how each lane's flight ended. Every flight must share
/// the model and the controller's law and gain kinds with the first ([`super::compatible`]).
#[inline(always)]
pub fn fly<
    const W: usize,
    const N: usize,
    const M: usize,
    const G: usize,
    L: AdaptiveLaw,
    Wt: Watch<W, N, M, G>,
>(
    flights: &[&Flight],
    config: &SimConfig,
    watch: &mut Wt,
) -> [Flown; W] {
    assert!(
        !flights.is_empty() && flights.len() <= W,
        "a block of 1 to W lanes"
    );
    let first = flights[0];
    let plant = &first.model.plant;
    let design = &first.model.design;
    let dt = config.dt_s;
    let steps = config.steps();
    let rk4 = config.integrator == crate::sim::Integrator::Rk4;
    let limit = config.integrator.stability_limit() * super::super::closed_loop::STIFFNESS_SAFETY;
    let per_lane = |f: &dyn Fn(&Flight) -> f64, pad: f64| {
        let mut out = [pad; W];
        for (o, flight) in out.iter_mut().zip(flights) {
            *o = f(flight);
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
    debug_assert!(flights.iter().all(|f| f.controller.law.name() == L::NAME));
    let mut params = [Lanes::splat(0.0); MAX_PARAMS];
    for (i, f) in flights.iter().enumerate() {
        for (p, v) in params.iter_mut().zip(f.controller.law.values()) {
            p.0[i] = *v;
        }
    }
    let covariance_of = |f: &Flight| f.controller.gain.covariance_update();
    let covariance = covariance_of(first).map(|c| Covariance {
        beta: per_lane(&|f| covariance_of(f).map_or(0.0, |c| c.beta), 0.0),
        eta: per_lane(&|f| covariance_of(f).map_or(0.0, |c| c.eta), 0.0),
        normalized_r: c.normalized_r.map(|_| {
            per_lane(
                &|f| covariance_of(f).and_then(|c| c.normalized_r).unwrap_or(0.0),
                0.0,
            )
        }),
    });
    let stiffness_plant = per_lane(
        &|f| {
            let d = crate::sim::dynamics::Dynamics::new(f);
            d.plant_stiffness()
        },
        0.0,
    );
    let lp = Loop::<W, N, M, L> {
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
        params,
        law: std::marker::PhantomData,
        covariance,
        normalization_r: controller
            .gain
            .normalization_r
            .map(|_| per_lane(&|f| f.controller.gain.normalization_r.unwrap_or(0.0), 0.0)),
        gamma0: per_lane(&|f| f.controller.gain.gamma0, 1.0),
        noisy: flights.iter().any(|f| f.noise.is_some()),
        stiff_w: design.bt_p_aminv_b[(0, 0)].abs(),
        stiff_bpb: (plant.b.transpose() * &design.pb)[(0, 0)].abs(),
        stiff_plant: stiffness_plant,
    };
    let cmd = Commands::<W>::new(flights);
    let act = Actuators {
        position: per_lane(
            &|f| f.actuator.position_limit.unwrap_or(f64::INFINITY),
            f64::INFINITY,
        ),
        rate: per_lane(
            &|f| f.actuator.rate_limit.unwrap_or(f64::INFINITY),
            f64::INFINITY,
        ),
        position_limited: flights.iter().any(|f| f.actuator.position_limit.is_some()),
        rate_limited: flights.iter().any(|f| f.actuator.rate_limit.is_some()),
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
    for (i, f) in flights.iter().enumerate() {
        (whole[i], frac[i]) = crate::sim::DelayLine::split(f.delay_s, dt);
    }
    let mut primary = Copy_::<W, N, M, G> {
        y: State::zero(),
        delays: Delays::new(whole, frac),
        u: Lanes::splat(0.0),
        u_last: Lanes::splat(0.0),
        u_plant: Lanes::splat(0.0),
        phi: [Lanes::splat(0.0); M],
        x_meas: [Lanes::splat(0.0); N],
    };
    for (i, f) in flights.iter().enumerate() {
        for j in 0..N {
            primary.y.x[j].0[i] = f.x0[j];
            primary.y.xm[j].0[i] = f.xm0[j];
        }
    }
    primary.y.gamma = Sym::diagonal(per_lane(&|f| f.controller.gain.gamma0, 0.0));
    let mut twin = primary.clone();
    let mut track = Track {
        size: per_lane(&|f| super::super::closed_loop::twin_size(f), 1.0),
        injected_at: Lanes::splat(1.0),
        now: Lanes::splat(1.0),
        log_scale: Lanes::splat(0.0),
    };
    let mut reset_armed = Mask::splat(true);
    // Lanes whose gain was reset at the end of the last step.
    let mut reset_fired = Mask::splat(false);
    let mut rngs: Vec<Option<(Vec<f64>, ChaCha8Rng)>> = flights
        .iter()
        .map(|f| {
            f.noise
                .as_ref()
                .map(|n| (n.std.clone(), ChaCha8Rng::seed_from_u64(n.seed)))
        })
        .collect();
    // Each lane's plant changes (the uncertainty's onset, later changes): its epoch is
    // looked at again when t reaches the next.
    let plant_changes: Vec<Vec<f64>> = flights
        .iter()
        .map(|f| {
            let mut at: Vec<f64> = std::iter::once(f.uncertainty_onset_s)
                .chain(f.uncertainty_changes.iter().map(|c| c.at_s))
                .collect();
            at.sort_by(f64::total_cmp);
            at
        })
        .collect();
    let mut next_change = Lanes::splat(f64::NEG_INFINITY);
    let mut epochs: [Option<usize>; W] = [None; W];
    let mut theta_star = [Lanes::splat(0.0); M];
    let mut active = Mask::first(flights.len());
    let mut flown: [Flown; W] = std::array::from_fn(|_| Flown::default());
    let mut stiffness_max = Lanes::splat(0.0);
    let mut substeps_max = Lanes::splat(1.0);
    let mut diverged = Mask::splat(false);
    let mut noise = [Lanes::splat(0.0); N];
    let cap = f64::from(config.max_substeps);
    for k in 0..=steps {
        let t = k as f64 * dt;
        let tl = Lanes::splat(t);
        // A new plant: Θ* of the lane's epoch, and the twin injected afresh.
        let mut injected = Mask::splat(false);
        if next_change.le(tl).and(active).any() {
            for (i, f) in flights.iter().enumerate() {
                if !active.get(i) || next_change.0[i] > t {
                    continue;
                }
                let now = f.uncertainty_epoch(t);
                if epochs[i] != Some(now) {
                    epochs[i] = Some(now);
                    injected.set(i, true);
                    let ts = f.theta_star_at(t);
                    for (j, v) in theta_star.iter_mut().enumerate() {
                        v.0[i] = ts.map_or(0.0, |m| m[(j, 0)]);
                    }
                }
                next_change.0[i] = plant_changes[i]
                    .iter()
                    .copied()
                    .find(|c| *c > t)
                    .unwrap_or(f64::INFINITY);
            }
        }
        if injected.any() {
            track.inject(&lp, injected, &mut twin, &primary);
        }
        let r = cmd.at(tl);
        if lp.noisy {
            for (i, rng) in rngs.iter_mut().enumerate() {
                if let (Some((std, rng)), true) = (rng, active.get(i)) {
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
        watch.observe(&Block {
            t,
            active,
            x: &primary.y.x,
            xm: &primary.y.xm,
            r,
            u: primary.u,
            u_plant: primary.u_plant,
            theta: &primary.y.theta,
            gamma: &primary.y.gamma,
            gamma_scale: normalization::factor(lp.normalization_r, &primary.phi),
            theta_star: &theta_star,
            twin_ratio: track.now.max(Lanes::splat(f64::MIN_POSITIVE)) * track.injected_at.recip(),
            twin_log_scale: track.log_scale,
            twin_injected: injected,
            reset: reset_fired,
            stiffness,
        });
        if k == steps {
            for (i, f) in flown.iter_mut().enumerate() {
                if active.get(i) {
                    f.t_end_s = t;
                }
            }
            break;
        }
        // Diverged lanes were observed once more; they stop now.
        if diverged.any() {
            for (i, f) in flown.iter_mut().enumerate() {
                if diverged.get(i) && active.get(i) {
                    active.set(i, false);
                    f.t_end_s = t;
                    f.stop = Stop::Diverged;
                }
            }
            if !active.any() {
                break;
            }
        }
        // Sub-steps: each lane its own count; lanes past the cap stop.
        stiffness_max = Lanes::select(active, stiffness_max.max(stiffness), stiffness_max);
        let n = (Lanes::splat(dt) * stiffness / Lanes::splat(limit))
            .ceil()
            .max(Lanes::splat(1.0));
        let too_stiff = active.and(n.le(Lanes::splat(cap)).negate());
        if too_stiff.any() {
            for (i, f) in flown.iter_mut().enumerate() {
                if too_stiff.get(i) {
                    active.set(i, false);
                    f.stop = Stop::IntegratorLimit;
                    f.t_end_s = t;
                    f.dt_needed_s = Some(limit / stiffness.0[i]);
                }
            }
            if !active.any() {
                break;
            }
        }
        let substeps = Lanes::select(active, n, Lanes::splat(1.0));
        substeps_max = Lanes::select(active, substeps_max.max(substeps), substeps_max);
        let most = substeps.0.iter().copied().fold(1.0, f64::max) as u32;
        let h = Lanes::splat(dt) / substeps;
        let held_p = Held {
            u_plant: primary.u_plant,
            theta_star,
            noise,
            gamma_rate: Lanes::splat(1.0),
        };
        let held_t = Held {
            u_plant: twin.u_plant,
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
            let before = masked.then_some((primary.y, twin.y));
            sub_step(
                &lp,
                &rs,
                rk4,
                (&mut primary.y, &mut twin.y),
                h,
                (&held_p, &held_t),
                r0,
            );
            if let Some((before_p, before_t)) = before {
                let off = on.negate();
                primary.y.take_where(off, &before_p);
                twin.y.take_where(off, &before_t);
            }
        }
        // Gain reset (eq. 40): the loop decides, its twin follows.
        if let Some((threshold, gamma_c)) = reset {
            let e_norm = reset::error_norm(&primary.y.xm, &primary.y.x);
            let fire = reset::fires(&mut reset_armed, e_norm, threshold).and(active);
            reset_fired = fire;
            if fire.any() {
                let gc = Sym::diagonal(gamma_c);
                for copy in [&mut primary, &mut twin] {
                    copy.y
                        .gamma
                        .for_each_with(&gc, |g, c| *g = Lanes::select(fire, *c, *g));
                }
                for (i, f) in flown.iter_mut().enumerate() {
                    f.resets += u32::from(fire.get(i));
                }
            }
        }
        // Non-finite lanes stop.
        let broken = primary.y.all_finite().negate().and(active);
        if broken.any() {
            for (i, f) in flown.iter_mut().enumerate() {
                if broken.get(i) {
                    active.set(i, false);
                    f.stop = Stop::NonFinite;
                    f.t_end_s = t + dt;
                }
            }
        }
        // Keep the twin near: restart it where it went non-finite, rescale where it drifted.
        let twin_bad = twin.y.all_finite().negate().and(active);
        if twin_bad.any() {
            track.inject(&lp, twin_bad, &mut twin, &primary);
        }
        track.follow(&lp, twin_bad, active, &mut twin, &primary);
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
    for (i, f) in flown.iter_mut().enumerate() {
        f.stiffness_max = stiffness_max.0[i];
        f.substeps_max = substeps_max.0[i] as u32;
    }
    flown
}

/// The passes of a sub-step.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Pass {
    /// The loop, its gain updated freely.
    Free,
    /// The loop again from the start, its gain held (projection).
    Held,
    /// The loop again, its gain updated at the rate projection found.
    AtRate,
    /// The twin, at the loop's rate.
    Twin,
}

/// One sub-step of the loop and its twin, with projection (eq. 38) lane by lane as
/// [`crate::sim::closed_loop`]'s `Loop::project` when `r0` bounds ‖Γ‖: the twin follows the
/// rate the loop's update ran at and the scale that put Γ back on the bound. Every pass goes
/// through one call of [`integrate`], so that the right-hand side is compiled once a kernel.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn sub_step<const W: usize, const N: usize, const M: usize, const G: usize, L: AdaptiveLaw>(
    lp: &Loop<W, N, M, L>,
    r: &[Lanes<W>; 3],
    rk4: bool,
    (primary, twin): (&mut State<W, N, M, G>, &mut State<W, N, M, G>),
    h: Lanes<W>,
    (held_p, held_t): (&Held<W, N, M>, &Held<W, N, M>),
    r0: Option<Lanes<W>>,
) {
    let (zero, one) = (Lanes::splat(0.0), Lanes::splat(1.0));
    // Under projection, its bound and the sub-step's start (it flies the loop again from
    // there), and the free end once it has one.
    let projecting = r0.map(|r0| (r0, *primary));
    let mut free = None;
    let mut needs = Mask::splat(false);
    let (mut along_chord, mut d_free) = (zero, zero);
    let (mut rate, mut scale) = (one, one);
    let mut pass = Pass::Free;
    loop {
        // Each pass flies its copy in place: the loop (from the sub-step's start again
        // under projection) or the twin.
        if let (Pass::Held | Pass::AtRate, Some((_, start))) = (pass, &projecting) {
            *primary = *start;
        }
        let (y, held) = match pass {
            Pass::Twin => (&mut *twin, held_t),
            _ => (&mut *primary, held_p),
        };
        let gamma_rate = match pass {
            Pass::Free => one,
            Pass::Held => zero,
            Pass::AtRate | Pass::Twin => rate,
        };
        let held = Held {
            gamma_rate,
            ..*held
        };
        integrate(lp, r, rk4, y, h, &held);
        pass = match (pass, &projecting) {
            (Pass::Free, None) => Pass::Twin,
            (Pass::Free, Some((r0, before))) => {
                let (y, r0) = (&*y, *r0);
                let (old2, new2, bound2) = (before.gamma_norm2(), y.gamma_norm2(), r0 * r0);
                needs = projection::needed(old2, new2, bound2);
                if !needs.any() {
                    Pass::Twin
                } else {
                    free = Some(*y);
                    let mut delta = y.gamma;
                    delta.for_each_with(&before.gamma, |d, b| *d = *d - *b);
                    let delta_at = |i, j| delta.at(i, j);
                    let a = norm2(delta_at, M);
                    let b = inner(before.gamma_at(), delta_at, M);
                    along_chord = projection::along_chord(a, b, old2 - bound2);
                    d_free = lp.gamma_update_direction(y, held_p);
                    Pass::Held
                }
            }
            (Pass::Held, _) => {
                let d_held = lp.gamma_update_direction(y, held_p);
                let to_tangent = projection::to_tangent(d_held, d_free);
                rate = Lanes::select(needs, along_chord.max(to_tangent), one);
                Pass::AtRate
            }
            (Pass::AtRate, Some((r0, _))) => {
                // Lanes that needed it flew again at their rate; the others keep the free
                // sub-step.
                if let Some(free) = &free {
                    y.take_where(needs.negate(), free);
                }
                let back = projection::back_on_bound(y.gamma_norm2(), *r0);
                scale = Lanes::select(needs, back, one);
                y.scale_gamma(scale);
                Pass::Twin
            }
            // Only projection flies the loop at a rate.
            (Pass::AtRate, None) => Pass::Twin,
            (Pass::Twin, Some(_)) => {
                y.scale_gamma(scale);
                return;
            }
            (Pass::Twin, None) => return,
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::DelayLine;

    /// Each lane of a block's delay lines returns what a scalar [`DelayLine`] of its own delay
    /// returns, bit for bit: whole and fractional delays, zero, the longest of the block and
    /// one shorter than a step, from the first push (zeros before anything was commanded)
    /// through many wraps of the ring. (Blocks of 4 and 8 lanes compute with AVX2 and AVX-512
    /// and fly only where the machine has them; the lane loop of other widths is the same
    /// code, and 16 lanes hold the delays below twice.)
    #[test]
    fn each_lane_of_the_delay_lines_delays_as_a_scalar_line() {
        const W: usize = 16;
        let dt = 0.001;
        let delays: [f64; W] = std::array::from_fn(|i| {
            [0.0, 0.0004, 0.001, 0.0025, 0.05, 0.0317, 0.1, 0.0999][i % 8] * (1 + i / 8) as f64
        });
        let (mut whole, mut frac) = ([0usize; W], [0.0; W]);
        for (i, td) in delays.iter().enumerate() {
            (whole[i], frac[i]) = DelayLine::split(*td, dt);
        }
        let mut block = Delays::<W>::new(whole, frac);
        let mut lines: Vec<DelayLine> =
            delays.iter().map(|td| DelayLine::new(*td, dt, 1)).collect();
        for k in 0..1000 {
            let u = Lanes(std::array::from_fn(|i| {
                ((k * 7 + i * 13) as f64 * 0.37).sin()
            }));
            let out = block.push(u);
            for (i, line) in lines.iter_mut().enumerate() {
                let mut want = [0.0];
                line.push(&[u.0[i]], &mut want);
                assert_eq!(
                    out.0[i].to_bits(),
                    want[0].to_bits(),
                    "push {k}, lane {i} (td = {} s): {} against {}",
                    delays[i],
                    out.0[i],
                    want[0]
                );
            }
        }
    }
}

//! The closed loop's right-hand side over one step, what the law sees at a state, and how
//! stiff the adaptive law makes the loop: every lane at once, for any [`Shape`].
//!
//! Over a step the plant input u(t - td), Θ* and the measurement noise are held; the
//! integrator advances x, xm, Θ and Γ together:
//! - plant: ẋ = A x + B [u(t - td) + Θ*ᵀ Φ(x)];
//! - reference model: ẋm = Am xm + Bm r, the command on the first input;
//! - law: Θ̇ = -Γn (Φ gᵀ + c Θ), with the law's error signal g and leakage c
//!   ([`AdaptiveLaw`]) and Γn the (possibly normalized) gain;
//! - gain: Γ̇ of the covariance update (eq. 12 or 39) at the rate projection (eq. 38) set.
//!
//! The law sees the measured state (the true one plus the held noise). Sums are formed as
//! [`dot`] forms them, so that every width rounds alike.

// Matrix-vector products over the shape's sizes read best with their indices.
#![allow(clippy::needless_range_loop)]

use nalgebra::DMatrix;

use super::shape::small;
use super::{Buffer, Lanes, Shape};
use crate::law::gain::{dot, gamma_times, norm2, quadratic};
use crate::law::{AdaptiveLaw, Covariance, GainSize, MAX_PARAMS, Tracking, normalization};
use crate::sim::Flight;

/// Inputs held over a step.
#[derive(Clone, Copy)]
pub(super) struct Held<'a, const W: usize> {
    /// The control the plant receives, u(t - td), one an input.
    pub u_plant: &'a [Lanes<W>],
    /// Θ* in effect (m × p, column-major; zero before the uncertainty's onset).
    pub theta_star: &'a [Lanes<W>],
    /// The measurement noise, one a state.
    pub noise: &'a [Lanes<W>],
    /// The covariance update runs at this fraction of its rate (projection, eq. 38).
    pub gamma_rate: Lanes<W>,
}

/// Where the right-hand side puts the derivative, entry by entry (the state's order), as soon
/// as each is known, so that a stage of RK4 sums it into its points without a state of
/// derivatives in between. Each is a type with an always-inlined method, not a closure: a
/// closure called once an entry was left a call of its own, its intrinsics calls too.
pub(super) trait Sink<const W: usize> {
    fn put(&mut self, c: usize, k: Lanes<W>);
}

/// Scratch space of the right-hand side, so that no step allocates.
pub(super) struct Scratch<const W: usize, S: Shape<W>> {
    phi_true: S::Small,
    x_meas: S::Small,
    phi: S::Small,
    gphi: S::Small,
    up: S::Small,
    s: S::Small,
}

impl<const W: usize, S: Shape<W>> Scratch<W, S> {
    pub fn new(shape: S) -> Self {
        Scratch {
            phi_true: small(shape),
            x_meas: small(shape),
            phi: small(shape),
            gphi: small(shape),
            up: small(shape),
            s: small(shape),
        }
    }
}

/// What the law sees at a state: s = Bᵀ P e (one an input), and Wᵀ Θᵀ Φ when it asks.
struct LaneTracking<'a, const W: usize> {
    s: &'a [Lanes<W>],
    theta: &'a [Lanes<W>],
    phi: &'a [Lanes<W>],
    /// W = Bᵀ P Am⁻¹ B, p × p row-major.
    w: &'a [f64],
}

impl<const W: usize> LaneTracking<'_, W> {
    /// (Θᵀ Φ)_l, as [`dot`] forms it. (A method, not a closure: a closure doing lane
    /// arithmetic may be left a call of its own, outside the kernel's instruction set.)
    #[inline(always)]
    fn theta_phi(&self, l: usize, m: usize) -> Lanes<W> {
        dot(m, |j| (self.theta[j + l * m], self.phi[j]))
    }
}

impl<const W: usize> Tracking<Lanes<W>> for LaneTracking<'_, W> {
    #[inline(always)]
    fn s(&self, k: usize) -> Lanes<W> {
        self.s[k]
    }

    #[inline(always)]
    fn s_norm(&self) -> Lanes<W> {
        if self.s.len() == 1 {
            return self.s[0].abs();
        }
        let mut s2 = self.s[0] * self.s[0];
        for s in &self.s[1..] {
            s2 = s.mul_add(*s, s2);
        }
        s2.sqrt()
    }

    #[inline(always)]
    fn w_theta_phi(&self, k: usize) -> Lanes<W> {
        let (m, p) = (self.phi.len(), self.s.len());
        if p == 1 {
            return Lanes::splat(self.w[0]) * self.theta_phi(0, m);
        }
        let mut sum = Lanes::splat(0.0);
        for l in 0..p {
            sum = Lanes::splat(self.w[l * p + k]).mul_add(self.theta_phi(l, m), sum);
        }
        sum
    }
}

/// The plant, design and controller shared by every lane of a block, with each lane's own
/// parameters (law, gain, the plant's stiffness bound).
pub(super) struct Loop<const W: usize, S: Shape<W>, L> {
    pub shape: S,
    /// A, Am and P (n × n), B and P B (n × p), Kx (p × n), W (p × p): row-major.
    a: S::Numbers,
    am: S::Numbers,
    p: S::Numbers,
    b: S::Numbers,
    pb: S::Numbers,
    kx: S::Numbers,
    w: S::Numbers,
    /// Bm's first column (n) and Kr's (p).
    bm0: S::Numbers,
    kr0: S::Numbers,
    /// The law's parameters, in the order of its list.
    params: [Lanes<W>; MAX_PARAMS],
    law: std::marker::PhantomData<L>,
    /// The covariance update's parameters.
    pub covariance: Option<Covariance<Lanes<W>>>,
    pub normalization_r: Option<Lanes<W>>,
    pub gamma0: Lanes<W>,
    /// Whether any lane has measurement noise.
    pub noisy: bool,
    stiffness: Stiffness<W>,
    /// Where Γ's entry (i, j) is in its triangle, at i m + j: a lookup where the sizes are read
    /// at run time (with fixed sizes the compiler folds [`Shape::entry`] instead).
    entries: Vec<usize>,
}

/// Constants of the stiffness estimate.
struct Stiffness<const W: usize> {
    /// Spectral radius of W = Bᵀ P Am⁻¹ B (the OCM term's weighting).
    w: f64,
    /// Largest |λ| of Bᵀ P B (the adaptive loop's stiffness).
    bt_p_b: f64,
    /// A bound on the spectral radius of the plant and the reference model, per lane.
    plant: Lanes<W>,
}

/// Largest |λ| of a square matrix.
fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    m.clone()
        .complex_eigenvalues()
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
}

/// The bound on the plant's and the reference model's own |λ|: ρ(A + B Θ*ᵀ) ≤ ‖A‖ + ‖B‖ ‖Θ*‖
/// in any norm (the Frobenius one here), over every Θ* the flight meets.
fn plant_stiffness(flight: &Flight) -> f64 {
    let plant = &flight.model.plant;
    let theta_star_norm = std::iter::once(&plant.theta_star)
        .chain(flight.uncertainty_changes.iter().map(|c| &c.theta_star))
        .map(DMatrix::norm)
        .fold(0.0, f64::max);
    spectral_radius(&flight.model.design.am).max(plant.a.norm() + plant.b.norm() * theta_star_norm)
}

/// Σ x_j a_j over a row: x_0 a_0, then fused multiply-adds, as [`dot`] forms it.
#[inline(always)]
fn dot_row<const W: usize>(x: &[Lanes<W>], row: &[f64]) -> Lanes<W> {
    let mut s = x[0] * Lanes::splat(row[0]);
    for (x, a) in x[1..].iter().zip(&row[1..]) {
        s = x.mul_add(Lanes::splat(*a), s);
    }
    s
}

/// Each lane's `f` of its flight, `pad` in lanes without one.
pub(super) fn per_lane<const W: usize>(
    flights: &[&Flight],
    pad: f64,
    f: impl Fn(&Flight) -> f64,
) -> Lanes<W> {
    let mut out = [pad; W];
    for (o, flight) in out.iter_mut().zip(flights) {
        *o = f(flight);
    }
    Lanes(out)
}

/// A matrix's entries row by row, into a buffer of the shape.
fn numbers<const W: usize, S: Shape<W>>(m: &DMatrix<f64>) -> S::Numbers {
    let mut out = S::Numbers::filled(m.len(), 0.0);
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            out[i * m.ncols() + j] = m[(i, j)];
        }
    }
    out
}

impl<const W: usize, S: Shape<W>, L: AdaptiveLaw> Loop<W, S, L> {
    /// The loop of `flights` (1 to W, compatible: [`super::compatible`]), each lane with its
    /// own parameters.
    pub fn new(flights: &[&Flight], shape: S) -> Self {
        let first = flights[0];
        let (plant, design) = (&first.model.plant, &first.model.design);
        debug_assert!(flights.iter().all(|f| f.controller.law.name() == L::NAME));
        let mut params = [Lanes::splat(0.0); MAX_PARAMS];
        for (i, f) in flights.iter().enumerate() {
            for (p, v) in params.iter_mut().zip(f.controller.law.values()) {
                p.0[i] = *v;
            }
        }
        let covariance_of = |f: &Flight| f.controller.gain.covariance_update();
        let covariance = covariance_of(first).map(|c| Covariance {
            beta: per_lane(flights, 0.0, |f| covariance_of(f).map_or(0.0, |c| c.beta)),
            eta: per_lane(flights, 0.0, |f| covariance_of(f).map_or(0.0, |c| c.eta)),
            normalized_r: c.normalized_r.map(|_| {
                per_lane(flights, 0.0, |f| {
                    covariance_of(f).and_then(|c| c.normalized_r).unwrap_or(0.0)
                })
            }),
        });
        let gain = &first.controller.gain;
        Loop {
            shape,
            a: numbers::<W, S>(&plant.a),
            am: numbers::<W, S>(&design.am),
            p: numbers::<W, S>(&design.p),
            b: numbers::<W, S>(&plant.b),
            pb: numbers::<W, S>(&design.pb),
            kx: numbers::<W, S>(&design.kx),
            w: numbers::<W, S>(&design.bt_p_aminv_b),
            bm0: numbers::<W, S>(&design.bm.columns(0, 1).into_owned()),
            kr0: numbers::<W, S>(&design.kr.columns(0, 1).into_owned()),
            params,
            law: std::marker::PhantomData,
            covariance,
            normalization_r: gain.normalization_r.map(|_| {
                per_lane(flights, 0.0, |f| {
                    f.controller.gain.normalization_r.unwrap_or(0.0)
                })
            }),
            gamma0: per_lane(flights, 1.0, |f| f.controller.gain.gamma0),
            noisy: flights.iter().any(|f| f.noise.is_some()),
            stiffness: Stiffness {
                w: spectral_radius(&design.bt_p_aminv_b),
                bt_p_b: spectral_radius(&(plant.b.transpose() * &design.pb)),
                plant: per_lane(flights, 0.0, plant_stiffness),
            },
            entries: (0..shape.m() * shape.m())
                .map(|k| shape.entry(k / shape.m(), k % shape.m()))
                .collect(),
        }
    }

    /// Where Γ's entry (i, j) is kept in its triangle.
    #[inline(always)]
    pub fn entry(&self, i: usize, j: usize) -> usize {
        if S::FIXED {
            self.shape.entry(i, j)
        } else {
            self.entries[i * self.shape.m() + j]
        }
    }

    /// Φ(x): x, and 1 after it with the bias.
    #[inline(always)]
    pub fn basis(&self, x: &[Lanes<W>], phi: &mut [Lanes<W>]) {
        let n = self.shape.n();
        phi[..n].copy_from_slice(&x[..n]);
        if self.shape.bias() {
            phi[n] = Lanes::splat(1.0);
        }
    }

    /// x + noise where a lane has noise: the state the controller and the law see.
    #[inline(always)]
    pub fn measured(&self, x: &[Lanes<W>], noise: &[Lanes<W>], out: &mut [Lanes<W>]) {
        for i in 0..self.shape.n() {
            out[i] = if self.noisy { x[i] + noise[i] } else { x[i] };
        }
    }

    /// s = Bᵀ P e of the measured state, one an input, into `s`.
    #[inline(always)]
    fn track(&self, y: &[Lanes<W>], x_meas: &[Lanes<W>], s: &mut [Lanes<W>]) {
        let (n, p) = (self.shape.n(), self.shape.p());
        // Loops, not a closure handed to `dot`: the compiler left that closure a call of its
        // own, outside the kernel's instruction set.
        let (xm, x_meas, pb) = (&y[n..2 * n], &x_meas[..n], &self.pb[..n * p]);
        for k in 0..p {
            let mut sum = (xm[0] - x_meas[0]) * Lanes::splat(pb[k]);
            for i in 1..n {
                sum = (xm[i] - x_meas[i]).mul_add(Lanes::splat(pb[i * p + k]), sum);
            }
            s[k] = sum;
        }
    }

    /// Γ's entry (i, j) at state `y`.
    #[inline(always)]
    fn gamma_of<'a>(&'a self, y: &'a [Lanes<W>]) -> impl Fn(usize, usize) -> Lanes<W> + Copy + 'a {
        let gamma = &y[self.shape.gamma()..self.shape.len()];
        move |i, j| gamma[self.entry(i, j)]
    }

    /// The closed loop's right-hand side at `y`, handed to `out` entry by entry.
    #[inline(always)]
    pub fn derivative(
        &self,
        y: &[Lanes<W>],
        r: Lanes<W>,
        held: &Held<'_, W>,
        t: &mut Scratch<W, S>,
        out: &mut impl Sink<W>,
    ) {
        let (n, m, p) = (self.shape.n(), self.shape.m(), self.shape.p());
        let zero = Lanes::splat(0.0);
        // Sliced to their sizes here, so that no index below needs a check of its own where
        // the sizes are constants.
        let (u_plant, theta_star) = (&held.u_plant[..p], &held.theta_star[..m * p]);
        self.basis(&y[..n], t.phi_true.as_mut());
        // Plant and reference model, fused multiply-adds in one order.
        for k in 0..p {
            let mut up = u_plant[k];
            for (ts, phi) in theta_star[k * m..(k + 1) * m].iter().zip(&t.phi_true[..m]) {
                up = ts.mul_add(*phi, up);
            }
            t.up[k] = up;
        }
        let (x, xm) = (&y[..n], &y[n..2 * n]);
        let (a, am, b) = (&self.a[..n * n], &self.am[..n * n], &self.b[..n * p]);
        for i in 0..n {
            let mut dx = dot_row(x, &a[i * n..(i + 1) * n]);
            for (up, b) in t.up[..p].iter().zip(&b[i * p..(i + 1) * p]) {
                dx = up.mul_add(Lanes::splat(*b), dx);
            }
            let dxm = dot_row(xm, &am[i * n..(i + 1) * n]);
            out.put(i, dx);
            out.put(n + i, r.mul_add(Lanes::splat(self.bm0[i]), dxm));
        }
        let (theta_at, gamma_at) = (self.shape.theta(), self.shape.gamma());
        if !L::ADAPTS {
            for c in theta_at..self.shape.len() {
                out.put(c, zero);
            }
            return;
        }
        // The law sees the measured state: the true one where no lane has noise.
        let (x_meas, phi): (&[Lanes<W>], &[Lanes<W>]) = if self.noisy {
            self.measured(y, held.noise, t.x_meas.as_mut());
            self.basis(&t.x_meas[..n], t.phi.as_mut());
            (&t.x_meas[..n], &t.phi[..m])
        } else {
            (&y[..n], &t.phi_true[..m])
        };
        self.track(y, x_meas, t.s.as_mut());
        let theta = &y[theta_at..gamma_at];
        let at = LaneTracking {
            s: &t.s[..p],
            theta,
            phi,
            w: &self.w[..p * p],
        };
        let leakage = L::LEAKS.then(|| L::leakage(&self.params, &at));
        let gamma = self.gamma_of(y);
        gamma_times(gamma, phi, &mut t.gphi.as_mut()[..m]);
        let scale = normalization::factor(self.normalization_r, phi);
        for k in 0..p {
            let scaled = -(scale * L::signal(&self.params, &at, k));
            for i in 0..m {
                let mut d = t.gphi[i] * scaled;
                if let Some(c) = leakage {
                    let gt = dot(m, |j| (gamma(i, j), theta[j + k * m]));
                    d = (-(scale * c)).mul_add(gt, d);
                }
                out.put(theta_at + i + k * m, d);
            }
        }
        match self.covariance {
            Some(cov) => {
                let weight = cov.weight(phi);
                // The triangle row by row: entry (i, j) for j ≥ i is the next slot.
                let mut at = gamma_at;
                for i in 0..m {
                    let row = cov.row(weight, t.gphi[i]);
                    for j in i..m {
                        let v = cov.gamma_dot(held.gamma_rate, row, y[at], t.gphi[j]);
                        out.put(at, v);
                        at += 1;
                    }
                }
            }
            None => {
                for c in gamma_at..self.shape.len() {
                    out.put(c, zero);
                }
            }
        }
    }

    /// The twin's distance from the loop in the metric of the paper's Lyapunov function at
    /// t = 0 (see [`super::twin`]): sqrt(δxᵀ P δx + ‖δΘ‖² / γ0), x alone without a law.
    #[inline(always)]
    pub fn twin_distance(&self, twin: &[Lanes<W>], primary: &[Lanes<W>]) -> Lanes<W> {
        let n = self.shape.n();
        let mut d2 = Lanes::splat(0.0);
        let (tx, px, p) = (&twin[..n], &primary[..n], &self.p[..n * n]);
        for i in 0..n {
            let row = &p[i * n..(i + 1) * n];
            for j in 0..n {
                d2 = ((tx[i] - px[i]) * Lanes::splat(row[j])).mul_add(tx[j] - px[j], d2);
            }
        }
        if L::ADAPTS {
            let mut t2 = Lanes::splat(0.0);
            for j in self.shape.theta()..self.shape.gamma() {
                let d = twin[j] - primary[j];
                t2 = d.mul_add(d, t2);
            }
            d2 += t2 * self.gamma0.recip();
        }
        d2.max(Lanes::splat(0.0)).sqrt()
    }

    /// ‖Γ‖²_F at `y`.
    #[inline(always)]
    pub fn gamma_norm2(&self, y: &[Lanes<W>]) -> Lanes<W> {
        norm2(self.gamma_of(y), self.shape.m())
    }

    /// ⟨Γ, Γ̇⟩_F of the covariance update at `y`: positive where the update raises ‖Γ‖_F.
    #[inline(always)]
    pub fn gamma_update_direction(
        &self,
        y: &[Lanes<W>],
        held: &Held<'_, W>,
        t: &mut Scratch<W, S>,
    ) -> Lanes<W> {
        let Some(cov) = self.covariance else {
            return Lanes::splat(0.0);
        };
        let (n, m) = (self.shape.n(), self.shape.m());
        self.measured(y, held.noise, t.x_meas.as_mut());
        self.basis(&t.x_meas[..n], t.phi.as_mut());
        let gamma = self.gamma_of(y);
        gamma_times(gamma, &t.phi[..m], &mut t.gphi.as_mut()[..m]);
        cov.direction(
            cov.weight(&t.phi[..m]),
            norm2(gamma, m),
            quadratic(gamma, &t.gphi[..m]),
        )
    }

    /// An estimate of the largest |λ| of the closed loop's Jacobian at state `y` with the
    /// step's measured state `x_meas` and its basis `phi`, from the fast modes the adaptive law
    /// adds (with c = Φᵀ Γn Φ, Γn the gain the law uses):
    /// - the adaptive loop, z̈ ≈ -c Bᵀ P B z for z = Θ̃ᵀ Φ: |λ| ≈ sqrt(c λmax(Bᵀ P B));
    /// - the law's own terms ([`AdaptiveLaw::stiffness`]): OCM's damping of Θ by
    ///   ν Γn Φ Φᵀ Θ W, ν c ρ(W); σ- and e-modification's leakage, σ ‖Γn‖ and μ ‖Bᵀ P e‖ ‖Γn‖;
    /// - the covariance update's own decay, 2 η Φᵀ Γ Φ / (1 + Φᵀ R Φ);
    /// - and the plant's and reference model's own.
    #[inline(always)]
    pub fn stiffness(
        &self,
        y: &[Lanes<W>],
        x_meas: &[Lanes<W>],
        phi: &[Lanes<W>],
        t: &mut Scratch<W, S>,
    ) -> Lanes<W> {
        let k = &self.stiffness;
        if !L::ADAPTS {
            return k.plant;
        }
        let (m, p) = (self.shape.m(), self.shape.p());
        let phi = &phi[..m];
        let gamma = self.gamma_of(y);
        let pgp = quadratic(gamma, phi).max(Lanes::splat(0.0));
        let scale = normalization::factor(self.normalization_r, phi);
        let c = scale * pgp;
        let mut rho = k.plant.max((c * Lanes::splat(k.bt_p_b)).sqrt());
        let gain = GainSize {
            norm: scale * norm2(gamma, m).sqrt(),
            phi_gamma_phi: c,
            w: k.w,
        };
        self.track(y, x_meas, t.s.as_mut());
        let at = LaneTracking {
            s: &t.s[..p],
            theta: &y[self.shape.theta()..self.shape.gamma()],
            phi,
            w: &self.w[..p * p],
        };
        rho = rho.max(L::stiffness(&self.params, &at, &gain));
        if let Some(cov) = self.covariance {
            rho = rho.max(cov.stiffness(cov.weight(phi), pgp));
        }
        rho
    }

    /// u = -Kx x + Kr r - Θᵀ Φ(x) of the measured state `x_meas` with its basis `phi`, one an
    /// input, into `u`.
    #[inline(always)]
    pub fn control(
        &self,
        y: &[Lanes<W>],
        x_meas: &[Lanes<W>],
        phi: &[Lanes<W>],
        r: Lanes<W>,
        u: &mut [Lanes<W>],
    ) {
        let (n, m, p) = (self.shape.n(), self.shape.m(), self.shape.p());
        let theta = &y[self.shape.theta()..self.shape.gamma()];
        let (x_meas, phi, kx) = (&x_meas[..n], &phi[..m], &self.kx[..p * n]);
        for k in 0..p {
            let row = &kx[k * n..(k + 1) * n];
            let mut v = x_meas[0] * Lanes::splat(-row[0]);
            for (x, kx) in x_meas[1..].iter().zip(&row[1..]) {
                v = x.mul_add(Lanes::splat(-kx), v);
            }
            for (theta, phi) in theta[k * m..(k + 1) * m].iter().zip(phi) {
                v = v - *theta * *phi;
            }
            u[k] = r.mul_add(Lanes::splat(self.kr0[k]), v);
        }
    }
}

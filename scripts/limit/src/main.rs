//! The numba peer's loop (scripts/numba-bench.py) written as a lean lane kernel: the same
//! closed loop, law and work (ocm-cov, 40 s at dt = 1 ms, RK4, a delay uniform in 0-100 ms,
//! ISE and max |e| only, no twin, no verdict, no other metric), but 4 runs a block in AVX2
//! lanes with fused multiply-adds, the state as structure of arrays, and the symmetric Γ kept
//! as its 6-entry triangle. It is what a kernel of exactly the numba loop's work runs at on
//! this machine: a ceiling beside which adaptmc's kernel (which flies a twin and every metric
//! besides) can be judged, in the same sitting.
//!
//!     scripts/kernel-limit.sh [--runs N] [--threads T] [--repeat R] [--json]
//!         [--twin] [--metrics] [--bookkeeping] [--general] [--check]
//!
//! Built with -C target-cpu=native (x86-64 with AVX2 and FMA).

use std::arch::x86_64::*;
use std::time::Instant;

#[derive(Clone, Copy)]
struct V(__m256d);

impl V {
    #[inline(always)]
    fn s(x: f64) -> V {
        unsafe { V(_mm256_set1_pd(x)) }
    }
    #[inline(always)]
    fn fma(self, b: V, c: V) -> V {
        unsafe { V(_mm256_fmadd_pd(self.0, b.0, c.0)) }
    }
    #[inline(always)]
    fn max(self, b: V) -> V {
        unsafe { V(_mm256_max_pd(self.0, b.0)) }
    }
    #[inline(always)]
    fn abs(self) -> V {
        unsafe { V(_mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0)) }
    }
    #[inline(always)]
    fn lane(self, i: usize) -> f64 {
        let mut a = [0.0; 4];
        unsafe { _mm256_storeu_pd(a.as_mut_ptr(), self.0) };
        a[i]
    }
}
impl std::ops::Add for V {
    type Output = V;
    #[inline(always)]
    fn add(self, b: V) -> V {
        unsafe { V(_mm256_add_pd(self.0, b.0)) }
    }
}
impl std::ops::Sub for V {
    type Output = V;
    #[inline(always)]
    fn sub(self, b: V) -> V {
        unsafe { V(_mm256_sub_pd(self.0, b.0)) }
    }
}
impl std::ops::Mul for V {
    type Output = V;
    #[inline(always)]
    fn mul(self, b: V) -> V {
        unsafe { V(_mm256_mul_pd(self.0, b.0)) }
    }
}

/// The model and design of scripts/numba-bench.py (the paper's GTM pitch axis, ocm-cov).
struct Consts {
    a: [[f64; 3]; 3],
    b: [f64; 3],
    ts: [f64; 3],
    kx: [f64; 3],
    kr: f64,
    am: [[f64; 3]; 3],
    bm: [f64; 3],
    pb: [f64; 3],
    nuw: f64,
    p: [[f64; 3]; 3],
}

const GAMMA0: f64 = 3000.0;
const ETA: f64 = 0.4;
const STEP_RAD: f64 = 0.1;

fn consts() -> Consts {
    let a = [
        [-0.7018, 0.0, 0.9761],
        [0.0, 0.0, 1.0],
        [-2.6923, 0.0, -0.7322],
    ];
    let b = [-0.0573, 0.0, -3.5352];
    let (zeta, wn): (f64, f64) = (0.85, 1.5);
    let kx = [
        a[2][0] / b[2],
        wn * wn / b[2],
        (2.0 * zeta * wn + a[2][2]) / b[2],
    ];
    let kr = wn * wn / b[2];
    let mut am = a;
    for i in 0..3 {
        for j in 0..3 {
            am[i][j] -= b[i] * kx[j];
        }
    }
    let bm = b.map(|v| v * kr);
    // P Am + Am^T P = -I and W = B^T P Am^-1 B, as the numba script derives them.
    let p = lyapunov(&am);
    let pb = [0, 1, 2].map(|i| (0..3).map(|j| p[i][j] * b[j]).sum());
    let aminv_b = solve3(&am, &b);
    let w: f64 = (0..3).map(|i| pb[i] * aminv_b[i]).sum();
    Consts {
        a,
        b,
        ts: [0.4, 0.0, -0.3071],
        kx,
        kr,
        am,
        bm,
        pb,
        nuw: 0.2 * w,
        p,
    }
}

/// Solves P A + Aᵀ P = -I for symmetric P by its 9 × 9 Kronecker form (Gaussian elimination).
fn lyapunov(am: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 10]; 9];
    for i in 0..3 {
        for j in 0..3 {
            let row = 3 * i + j;
            // (P A)_ij = Σ_k P_ik A_kj; (Aᵀ P)_ij = Σ_k A_ki P_kj.
            for k in 0..3 {
                m[row][3 * i + k] += am[k][j];
                m[row][3 * k + j] += am[k][i];
            }
            m[row][9] = if i == j { -1.0 } else { 0.0 };
        }
    }
    let x = gauss(m);
    let mut p = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            p[i][j] = 0.5 * (x[3 * i + j] + x[3 * j + i]);
        }
    }
    p
}

fn gauss<const N: usize, const C: usize>(mut m: [[f64; C]; N]) -> [f64; N] {
    for c in 0..N {
        let p = (c..N)
            .max_by(|a, b| m[*a][c].abs().total_cmp(&m[*b][c].abs()))
            .unwrap();
        m.swap(c, p);
        for r in 0..N {
            if r != c {
                let (f, pivot) = (m[r][c] / m[c][c], m[c]);
                for (v, p) in m[r].iter_mut().zip(pivot).skip(c) {
                    *v -= f * p;
                }
            }
        }
    }
    std::array::from_fn(|i| m[i][N] / m[i][i])
}

fn solve3(a: &[[f64; 3]; 3], b: &[f64; 3]) -> [f64; 3] {
    let mut m = [[0.0; 4]; 3];
    for i in 0..3 {
        m[i][..3].copy_from_slice(&a[i]);
        m[i][3] = b[i];
    }
    gauss(m)
}

/// x, xm, Θ and Γ's upper triangle (00, 01, 02, 11, 12, 22): 15 lane vectors.
type State = [V; 15];

/// The plant's and the reference model's derivatives into `out`, and what the law needs:
/// s = Bᵀ P e, Θᵀ Φ and Γ Φ (Φ = x).
#[inline(always)]
fn plant(c: &Consts, y: &State, up: V, r: V, out: &mut State) -> (V, V, [V; 3]) {
    let s = V::s;
    let (x, m, t) = ([y[0], y[1], y[2]], [y[3], y[4], y[5]], [y[6], y[7], y[8]]);
    let g = [y[9], y[10], y[11], y[12], y[13], y[14]];
    let u = s(c.ts[2]).fma(x[2], s(c.ts[1]).fma(x[1], s(c.ts[0]).fma(x[0], up)));
    for i in 0..3 {
        let dx = s(c.a[i][2]).fma(x[2], s(c.a[i][1]).fma(x[1], s(c.a[i][0]) * x[0]));
        out[i] = s(c.b[i]).fma(u, dx);
        let dm = s(c.am[i][2]).fma(m[2], s(c.am[i][1]).fma(m[1], s(c.am[i][0]) * m[0]));
        out[3 + i] = s(c.bm[i]).fma(r, dm);
    }
    let e = [m[0] - x[0], m[1] - x[1], m[2] - x[2]];
    let pbe = s(c.pb[2]).fma(e[2], s(c.pb[1]).fma(e[1], s(c.pb[0]) * e[0]));
    let tx = t[2].fma(x[2], t[1].fma(x[1], t[0] * x[0]));
    let p0 = g[2].fma(x[2], g[1].fma(x[1], g[0] * x[0]));
    let p1 = g[4].fma(x[2], g[3].fma(x[1], g[1] * x[0]));
    let p2 = g[5].fma(x[2], g[4].fma(x[1], g[2] * x[0]));
    (pbe, tx, [p0, p1, p2])
}

#[inline(always)]
fn rhs(c: &Consts, y: &State, up: V, r: V, out: &mut State) {
    let s = V::s;
    let (pbe, tx, [p0, p1, p2]) = plant(c, y, up, r, out);
    let gg = s(-c.nuw).fma(tx, pbe);
    let ng = s(0.0) - gg;
    out[6] = p0 * ng;
    out[7] = p1 * ng;
    out[8] = p2 * ng;
    let (q0, q1, q2) = (s(-ETA) * p0, s(-ETA) * p1, s(-ETA) * p2);
    out[9] = q0 * p0;
    out[10] = q0 * p1;
    out[11] = q0 * p2;
    out[12] = q1 * p1;
    out[13] = q1 * p2;
    out[14] = q2 * p2;
}

/// adaptmc's per-lane law and gain parameters (`--general`): ν, η, β, the update's rate and
/// the normalization's factor as lanes in memory, not constants folded into one another.
#[derive(Clone, Copy)]
struct LaneParams {
    nu: V,
    w: f64,
    eta: V,
    beta: V,
    rate: V,
    /// The normalization's factor 1 / (1 + Φᵀ R Φ), 1 here.
    factor: V,
}

/// The right-hand side with the law and gain in the general form adaptmc's derivative has
/// (`--general`): the law's signal g = s - ν (w Θᵀ Φ), Θ̇ = ΓΦ (-(f g)) with the
/// normalization's factor f (1 here), and Γ̇ = rate (-(η f (ΓΦ)_i) (ΓΦ)_j + β Γ_ij), every
/// factor a lane of its own. A cost model of that generality: it rounds differently from
/// [`rhs`], and `--check` flies [`rhs`].
#[inline(always)]
fn rhs_general(c: &Consts, lp: &LaneParams, y: &State, up: V, r: V, out: &mut State) {
    let s = V::s;
    let g = [y[9], y[10], y[11], y[12], y[13], y[14]];
    let (pbe, tx, [p0, p1, p2]) = plant(c, y, up, r, out);
    let sig = pbe - lp.nu * (s(lp.w) * tx);
    let ng = s(0.0) - lp.factor * sig;
    out[6] = p0 * ng;
    out[7] = p1 * ng;
    out[8] = p2 * ng;
    let weight = lp.eta * lp.factor;
    let (q0, q1, q2) = (
        s(0.0) - weight * p0,
        s(0.0) - weight * p1,
        s(0.0) - weight * p2,
    );
    let rt = lp.rate;
    out[9] = rt * q0.fma(p0, lp.beta * g[0]);
    out[10] = rt * q0.fma(p1, lp.beta * g[1]);
    out[11] = rt * q0.fma(p2, lp.beta * g[2]);
    out[12] = rt * q1.fma(p1, lp.beta * g[3]);
    out[13] = rt * q1.fma(p2, lp.beta * g[4]);
    out[14] = rt * q2.fma(p2, lp.beta * g[5]);
}

#[inline(always)]
fn eval<const GEN: bool>(c: &Consts, lp: &LaneParams, y: &State, up: V, r: V, out: &mut State) {
    if GEN {
        rhs_general(c, lp, y, up, r, out)
    } else {
        rhs(c, y, up, r, out)
    }
}

/// One copy of a loop in lanes (the loop, or its twin): its state and its delay ring.
struct Loop {
    y: State,
    ring: Vec<[f64; 4]>,
}

impl Loop {
    /// The control at step `k` (stored whole_i slots ahead in lane i's ring) and the delayed
    /// control the plant receives over the step.
    #[inline(always)]
    fn control(&mut self, c: &Consts, r: V, k: usize, whole: &[usize; 4], fr: V) -> (V, V) {
        let s = V::s;
        let y = &self.y;
        let (x, t) = ([y[0], y[1], y[2]], [y[6], y[7], y[8]]);
        let kx = s(c.kx[2]).fma(x[2], s(c.kx[1]).fma(x[1], s(c.kx[0]) * x[0]));
        let tx = t[2].fma(x[2], t[1].fma(x[1], t[0] * x[0]));
        let u = s(c.kr).fma(r, s(0.0) - kx - tx);
        let len = self.ring.len();
        for (i, w) in whole.iter().enumerate() {
            self.ring[(k + w) & (len - 1)][i] = u.lane(i);
        }
        // SAFETY: 4 f64 a slot; AVX is there (the caller's target features).
        let (later, earlier) = unsafe {
            (
                V(_mm256_loadu_pd(self.ring[k & (len - 1)].as_ptr())),
                V(_mm256_loadu_pd(
                    self.ring[k.wrapping_sub(1) & (len - 1)].as_ptr(),
                )),
            )
        };
        (u, (s(1.0) - fr).fma(later, fr * earlier))
    }

    /// One classical RK4 step of dt with the delayed control `up` and the command `r` held.
    #[inline(always)]
    fn rk4<const GEN: bool>(&mut self, c: &Consts, lp: &LaneParams, up: V, r: V, dt: f64) {
        let s = V::s;
        let z = s(0.0);
        let y = &mut self.y;
        let h = s(0.5 * dt);
        let (mut k1, mut k2, mut k3, mut k4) = ([z; 15], [z; 15], [z; 15], [z; 15]);
        let mut p = [z; 15];
        eval::<GEN>(c, lp, y, up, r, &mut k1);
        for i in 0..15 {
            p[i] = h.fma(k1[i], y[i]);
        }
        eval::<GEN>(c, lp, &p, up, r, &mut k2);
        for i in 0..15 {
            p[i] = h.fma(k2[i], y[i]);
        }
        eval::<GEN>(c, lp, &p, up, r, &mut k3);
        for i in 0..15 {
            p[i] = s(dt).fma(k3[i], y[i]);
        }
        eval::<GEN>(c, lp, &p, up, r, &mut k4);
        for i in 0..15 {
            let sum = s(2.0).fma(k2[i] + k3[i], k1[i]) + k4[i];
            y[i] = s(dt / 6.0).fma(sum, y[i]);
        }
    }
}

/// The twin's distance from the loop, sqrt(δxᵀ P δx + ‖δΘ‖² / γ0), as adaptmc measures it.
#[inline(always)]
fn distance(c: &Consts, twin: &State, y: &State) -> V {
    let s = V::s;
    let d = [twin[0] - y[0], twin[1] - y[1], twin[2] - y[2]];
    let mut d2 = s(0.0);
    for i in 0..3 {
        let pd = s(c.p[i][2]).fma(d[2], s(c.p[i][1]).fma(d[1], s(c.p[i][0]) * d[0]));
        d2 = d[i].fma(pd, d2);
    }
    let mut t2 = s(0.0);
    for j in 6..9 {
        let dt = twin[j] - y[j];
        t2 = dt.fma(dt, t2);
    }
    // SAFETY: AVX is there.
    unsafe { V(_mm256_sqrt_pd(s(1.0 / GAMMA0).fma(t2, d2).0)) }
}

/// A second-order high-pass filter and the energies in and out of it, in lanes.
struct HighPass {
    b: [f64; 3],
    a: [f64; 2],
    x: [V; 2],
    y: [V; 2],
    energy_in: V,
    energy_out: V,
}

impl HighPass {
    #[inline(always)]
    fn push(&mut self, x: V) {
        let s = V::s;
        let y = s(self.b[0]) * x + s(self.b[1]) * self.x[0] + s(self.b[2]) * self.x[1]
            - s(self.a[0]) * self.y[0]
            - s(self.a[1]) * self.y[1];
        self.x = [x, self.x[0]];
        self.y = [y, self.y[0]];
        self.energy_in = x.fma(x, self.energy_in);
        self.energy_out = y.fma(y, self.energy_out);
    }
}

/// A block of 4 runs, each with its delay of `whole` + `frac` samples: ISE_θ and max |e|, and
/// a number that depends on everything else computed (so that none of it is left out).
///
/// With `TWIN`, each run also flies a twin a millionth of the command away, and the peak of
/// its distance from the loop is kept in each of 8 segments of the run's last three quarters
/// (rescaled back when it drifts by 1e3). With `METRICS`, each sample also takes the rest of
/// adaptmc's runs table's sums and peaks: ∫|e|², max |e_θ|, |q|, |u|, |du/dt|, ‖xm‖, two
/// high-pass filters' energies, the last two fifths' per-state ranges and the last fifth's
/// bound, and every fourth sample of e_θ and e_q in the window (the verdict's limit-cycle
/// test's). With `BOOK`, each step also does adaptmc's bookkeeping: the check for a plant
/// change, the stiffness estimate and the sub-step count it gives (the step divided by it),
/// the finiteness of both copies' states and the divergence test. All are the lean forms of
/// what adaptmc's kernel does at every step. With `GEN`, both copies' right-hand sides take
/// the law's and the gain's parameters in adaptmc's general form ([`rhs_general`]).
#[target_feature(enable = "avx2,fma")]
unsafe fn fly<const TWIN: bool, const METRICS: bool, const BOOK: bool, const GEN: bool>(
    c: &Consts,
    whole: [usize; 4],
    frac: [f64; 4],
    steps: usize,
    dt: f64,
) -> [(f64, f64, f64); 4] {
    let s = V::s;
    let z = s(0.0);
    let lp = std::hint::black_box(LaneParams {
        nu: s(0.2),
        w: c.nuw / 0.2,
        eta: s(ETA),
        beta: s(0.0),
        rate: s(1.0),
        factor: s(1.0),
    });
    let mut y: State = [z; 15];
    for k in [9, 12, 14] {
        y[k] = s(GAMMA0);
    }
    // The delay ring: lane i's control is stored whole_i slots ahead, so the delayed controls
    // of the block are one vector load (as adaptmc's kernel does).
    let len = (whole.iter().max().unwrap() + 2).next_power_of_two();
    let mut primary = Loop {
        y,
        ring: vec![[0.0f64; 4]; len],
    };
    let mut twin = Loop {
        y,
        ring: vec![[0.0f64; 4]; len],
    };
    let size = 1e-6 * STEP_RAD;
    twin.y[0] = twin.y[0] + s(size);
    let d0 = distance(c, &twin.y, &primary.y);
    let mut log_scale = [0.0f64; 4];
    let mut peaks = [z; 8];
    let fr = V(_mm256_loadu_pd(frac.as_ptr()));
    let (mut ise, mut max_e, mut last_e2) = (z, z, z);
    let (mut e2_sum, mut last_sq, mut last_u) = (z, z, z);
    let (mut max_te, mut max_q, mut max_u, mut max_du, mut max_xm, mut bound) = (z, z, z, z, z, z);
    let mut ranges = [[(s(f64::INFINITY), s(f64::NEG_INFINITY)); 3]; 2];
    let filter = || HighPass {
        b: [0.8, -1.6, 0.8],
        a: [-1.56, 0.64],
        x: [z; 2],
        y: [z; 2],
        energy_in: z,
        energy_out: z,
    };
    let (mut hf_q, mut hf_u) = (filter(), filter());
    // Every fourth sample of 4 lanes: at most steps + 4 pairs.
    let mut kept: Vec<[f64; 2]> = Vec::with_capacity(steps + 4);
    let duration = steps as f64 * dt;
    let window_start = 0.25 * duration;
    let half_dt = s(0.5 * dt);
    let r = s(STEP_RAD);
    let mut book = z;
    let mut stiff_max = z;
    // No plant changes here, but the test is made every step as adaptmc makes it: past the
    // run's end, from its inputs, so that the compiler cannot fold it away.
    let next_change = s(2.0 * duration);
    for k in 0..=steps {
        let t = k as f64 * dt;
        if BOOK {
            // A plant change due in any lane?
            let due = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LE_OQ>(next_change.0, s(t).0));
            if due != 0 {
                book = book + s(1.0);
            }
        }
        let (u, up) = primary.control(c, r, k, &whole, fr);
        let y = &primary.y;
        let (x, m) = ([y[0], y[1], y[2]], [y[3], y[4], y[5]]);
        let e = [m[0] - x[0], m[1] - x[1], m[2] - x[2]];
        let te2 = e[1] * e[1];
        if k > 0 {
            ise = half_dt.fma(last_e2 + te2, ise);
        }
        last_e2 = te2;
        max_e = max_e.max(e[0].abs()).max(e[1].abs()).max(e[2].abs());
        if METRICS {
            let sq = e[2].fma(e[2], e[1].fma(e[1], e[0] * e[0]));
            if k > 0 {
                e2_sum = half_dt.fma(last_sq + sq, e2_sum);
                max_du = max_du.max((u - last_u).abs() * s(1.0 / dt));
            }
            last_sq = sq;
            last_u = u;
            max_te = max_te.max(e[1].abs());
            max_q = max_q.max(x[2].abs());
            max_u = max_u.max(u.abs());
            let xm2 = m[2].fma(m[2], m[1].fma(m[1], m[0] * m[0]));
            max_xm = max_xm.max(V(_mm256_sqrt_pd(xm2.0)));
            hf_q.push(x[2]);
            hf_u.push(u);
            let fifth = t * 5.0 / duration;
            if fifth >= 3.0 {
                let w = usize::from(fifth >= 4.0);
                for (range, v) in ranges[w].iter_mut().zip(e) {
                    range.0 = V(_mm256_min_pd(range.0 .0, v.0));
                    range.1 = range.1.max(v);
                }
                if w == 1 {
                    bound = bound.max(V(_mm256_sqrt_pd(sq.0)));
                }
            }
            if t >= window_start && k % 4 == 0 {
                for i in 0..4 {
                    kept.push([e[1].lane(i), e[2].lane(i)]);
                }
            }
        }
        if TWIN {
            let d = distance(c, &twin.y, &primary.y);
            let ratio = d * s(1.0 / d0.lane(0));
            if t >= window_start {
                let seg = (((t - window_start) / (duration - window_start)) * 8.0) as usize;
                let p = &mut peaks[seg.min(7)];
                *p = p.max(ratio);
            }
            // Rescale the twin back where it drifted by 1e3 either way (rare).
            let far = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(ratio.0, s(1e3).0));
            let near = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_LT_OQ>(ratio.0, s(1e-3).0));
            if far | near != 0 {
                let back = V(_mm256_div_pd(s(1.0).0, ratio.0));
                for i in 0..15 {
                    twin.y[i] = back.fma(twin.y[i] - primary.y[i], primary.y[i]);
                }
                for (i, l) in log_scale.iter_mut().enumerate() {
                    *l += ratio.lane(i).ln();
                }
            }
        }
        if k == steps {
            break;
        }
        let mut h = dt;
        if BOOK {
            // adaptmc's stiffness estimate and sub-step count: sqrt(c |BᵀPB|) from ΦᵀΓΦ,
            // the law's ν ΦᵀΓΦ |W| and the covariance's 2 η ΦᵀΓΦ, then n = ceil(dt ρ / limit).
            let y = &primary.y;
            let (x, g) = (
                [y[0], y[1], y[2]],
                [y[9], y[10], y[11], y[12], y[13], y[14]],
            );
            let p0 = g[2].fma(x[2], g[1].fma(x[1], g[0] * x[0]));
            let p1 = g[4].fma(x[2], g[3].fma(x[1], g[1] * x[0]));
            let p2 = g[5].fma(x[2], g[4].fma(x[1], g[2] * x[0]));
            let pgp = x[2].fma(p2, x[1].fma(p1, x[0] * p0)).max(z);
            let rho = s(0.5)
                .max(V(_mm256_sqrt_pd((pgp * s(0.2)).0)))
                .max(pgp * s(0.2 * 1.23))
                .max(s(2.0 * ETA) * pgp);
            stiff_max = stiff_max.max(rho);
            let n = V(_mm256_ceil_pd(
                V(_mm256_div_pd((s(dt) * rho).0, s(2.5).0)).0,
            ))
            .max(s(1.0));
            let too = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(n.0, s(1e6).0));
            if too != 0 {
                book = book + s(1.0);
            }
            let most = (0..4).map(|i| n.lane(i)).fold(1.0, f64::max);
            h = dt / most;
        }
        primary.rk4::<GEN>(c, &lp, up, r, h);
        if BOOK {
            // Finite states (a sum of FMAs by 0) and divergence (|x| > 10).
            let mut sum = z;
            for v in primary.y.iter().chain(twin.y.iter()) {
                sum = v.fma(z, sum);
            }
            let bad = _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_NEQ_UQ>(sum.0, z.0));
            let y = &primary.y;
            let x2 = y[2].fma(y[2], y[1].fma(y[1], y[0] * y[0]));
            let far =
                _mm256_movemask_pd(_mm256_cmp_pd::<_CMP_GT_OQ>(_mm256_sqrt_pd(x2.0), s(10.0).0));
            if bad | far != 0 {
                book = book + s(1.0);
            }
        }
        if TWIN {
            let (_, up_t) = twin.control(c, r, k, &whole, fr);
            twin.rk4::<GEN>(c, &lp, up_t, r, dt);
        }
    }
    let mut rest = V(_mm256_loadu_pd(log_scale.as_ptr())) + book + stiff_max;
    for p in peaks {
        rest = rest + p;
    }
    for v in [e2_sum, max_te, max_q, max_u, max_du, max_xm, bound] {
        rest = rest + v;
    }
    for f in [&hf_q, &hf_u] {
        rest = rest + f.energy_in + f.energy_out;
    }
    if METRICS {
        for w in &ranges {
            for (lo, hi) in w {
                rest = rest + (*hi - *lo);
            }
        }
    }
    let kept_sum: f64 = kept.iter().map(|v| v[0] + v[1]).sum();
    std::array::from_fn(|i| (ise.lane(i), max_e.lane(i), rest.lane(i) + kept_sum))
}

/// What a run flies beside the numba loop's work (the flags of the same names).
#[derive(Clone, Copy)]
struct Parts {
    twin: bool,
    metrics: bool,
    bookkeeping: bool,
    general: bool,
}

/// Flies one block of up to 4 runs (delays as whole samples and a fraction) and sums its results.
fn fly_block(c: &Consts, block: &[(usize, f64)], parts: Parts, steps: usize, dt: f64) -> f64 {
    let (mut whole, mut frac) = ([0; 4], [0.0; 4]);
    for (i, (w, f)) in block.iter().enumerate() {
        (whole[i], frac[i]) = (*w, *f);
    }
    // SAFETY: main found AVX2 and FMA before any block flies.
    let out = unsafe {
        match (parts.twin, parts.metrics, parts.bookkeeping) {
            (false, false, false) => fly::<false, false, false, false>(c, whole, frac, steps, dt),
            (true, false, false) => fly::<true, false, false, false>(c, whole, frac, steps, dt),
            (false, true, false) => fly::<false, true, false, false>(c, whole, frac, steps, dt),
            (true, true, false) => fly::<true, true, false, false>(c, whole, frac, steps, dt),
            (false, false, true) => fly::<false, false, true, false>(c, whole, frac, steps, dt),
            (true, false, true) => fly::<true, false, true, false>(c, whole, frac, steps, dt),
            (false, true, true) => fly::<false, true, true, false>(c, whole, frac, steps, dt),
            (true, true, true) if parts.general => {
                fly::<true, true, true, true>(c, whole, frac, steps, dt)
            }
            (true, true, true) => fly::<true, true, true, false>(c, whole, frac, steps, dt),
        }
    };
    out[..block.len()].iter().map(|(i, m, r)| i + m + r).sum()
}

fn main() {
    let mut runs = 512usize;
    let mut threads = 2usize;
    let mut repeat = 3usize;
    let mut json = false;
    let (mut twin, mut metrics, mut bookkeeping) = (false, false, false);
    let mut general = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = |name: &str| -> usize {
            let v = args.next().and_then(|v| v.parse().ok()).filter(|v| *v >= 1);
            v.unwrap_or_else(|| {
                eprintln!("kernel-limit: {name} needs a whole number of at least 1");
                std::process::exit(2)
            })
        };
        match a.as_str() {
            "--runs" => runs = value("--runs"),
            "--threads" => threads = value("--threads"),
            "--repeat" => repeat = value("--repeat"),
            "--json" => json = true,
            "--twin" => twin = true,
            "--metrics" => metrics = true,
            "--bookkeeping" => bookkeeping = true,
            "--general" => general = true,
            "--check" => {
                let c = consts();
                for ms in [0.0, 50.0] {
                    let samples: f64 = ms / 1e3 / 0.001;
                    let (w, f) = (samples.round() as usize, 0.0);
                    // SAFETY: checked by the caller's machine (AVX2 and FMA).
                    let out = unsafe {
                        fly::<false, false, false, false>(&c, [w; 4], [f; 4], 40_000, 0.001)
                    };
                    println!(
                        "check ocm-cov delay {ms} ms: ise_theta {:.12e}  max_abs_e {:.12e}",
                        out[0].0, out[0].1
                    );
                }
                return;
            }
            _ => {
                eprintln!("usage: kernel-limit [--runs N] [--threads T] [--repeat R] [--twin] [--metrics] [--bookkeeping] [--general] [--json] [--check]");
                std::process::exit(2)
            }
        }
    }
    if general && !(twin && metrics && bookkeeping) {
        eprintln!("kernel-limit: --general is a form of the whole work: give it with --twin --metrics --bookkeeping");
        std::process::exit(2)
    }
    if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
        eprintln!("kernel-limit: needs an x86-64 with AVX2 and FMA");
        std::process::exit(2)
    }
    let c = consts();
    let (dt, steps) = (0.001, 40_000usize);
    // Delays uniform in [0, 100) ms from a fixed sequence (the numba script's draws differ;
    // the delay changes no work a step).
    let mut state = 1u64;
    let delays: Vec<(usize, f64)> = (0..runs)
        .map(|_| {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let ms = (state >> 11) as f64 / (1u64 << 53) as f64 * 100.0;
            let samples = ms / 1e3 / dt;
            (samples.floor() as usize, samples - samples.floor())
        })
        .collect();
    let blocks: Vec<&[(usize, f64)]> = delays.chunks(4).collect();
    let parts = Parts {
        twin,
        metrics,
        bookkeeping,
        general,
    };
    let mut best = f64::INFINITY;
    let mut check = 0.0;
    for _ in 0..repeat {
        let start = Instant::now();
        let next = std::sync::atomic::AtomicUsize::new(0);
        let total: f64 = std::thread::scope(|sc| {
            let handles: Vec<_> = (0..threads)
                .map(|_| {
                    sc.spawn(|| {
                        let mut sum = 0.0;
                        loop {
                            let b = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                            let Some(block) = blocks.get(b) else { break };
                            sum += fly_block(&c, block, parts, steps, dt);
                        }
                        sum
                    })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap()).sum()
        });
        best = best.min(start.elapsed().as_secs_f64());
        check = total;
    }
    // A run-step is one dt of one loop; a twin's count too, as adaptmc's bench counts them.
    let copies = 1 + usize::from(twin);
    let rate = (runs * steps * copies) as f64 / best;
    if json {
        println!(
            "{{\"impl\": \"kernel-limit\", \"runs\": {runs}, \"steps\": {steps}, \"threads\": {threads}, \"twin\": {twin}, \"metrics\": {metrics}, \"bookkeeping\": {bookkeeping}, \"wall_s\": {best}, \"run_steps_per_s\": {rate}, \"runs_per_s\": {}, \"check\": {}}}",
            runs as f64 / best,
            // A sum of every result, so that none is left uncomputed; null if not finite.
            if check.is_finite() { check.to_string() } else { "null".into() }
        );
    } else {
        println!(
            "kernel-limit ocm-cov: {runs} runs x {steps} steps in {best:.3} s on {threads} threads: {rate:.3e} run-steps/s, {:.0} runs/s",
            runs as f64 / best
        );
    }
}

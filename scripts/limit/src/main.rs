//! The numba peer's loop (scripts/numba-bench.py) written as a lean lane kernel: the same
//! closed loop, law and work (ocm-cov, 40 s at dt = 1 ms, RK4, a delay uniform in 0-100 ms,
//! ISE and max |e| only, no twin, no verdict, no other metric), but 4 runs a block in AVX2
//! lanes with fused multiply-adds, the state as structure of arrays, and the symmetric Γ kept
//! as its 6-entry triangle. It is what a kernel of exactly the numba loop's work runs at on
//! this machine: a ceiling beside which adaptmc's kernel (which flies a twin and every metric
//! besides) can be judged, in the same sitting.
//!
//!     scripts/kernel-limit.sh [--runs N] [--threads T] [--repeat R] [--json]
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

#[inline(always)]
fn rhs(c: &Consts, y: &State, up: V, r: V, out: &mut State) {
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
    let gg = s(-c.nuw).fma(tx, pbe);
    let p0 = g[2].fma(x[2], g[1].fma(x[1], g[0] * x[0]));
    let p1 = g[4].fma(x[2], g[3].fma(x[1], g[1] * x[0]));
    let p2 = g[5].fma(x[2], g[4].fma(x[1], g[2] * x[0]));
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

/// A block of 4 runs, each with its delay of `whole` + `frac` samples: ISE_θ and max |e|.
#[target_feature(enable = "avx2,fma")]
unsafe fn fly(
    c: &Consts,
    whole: [usize; 4],
    frac: [f64; 4],
    steps: usize,
    dt: f64,
) -> [(f64, f64); 4] {
    let s = V::s;
    let z = s(0.0);
    let mut y: State = [z; 15];
    for k in [9, 12, 14] {
        y[k] = s(GAMMA0);
    }
    // The delay ring: lane i's control is stored whole_i slots ahead, so the delayed controls
    // of the block are one vector load (as adaptmc's kernel does).
    let len = (whole.iter().max().unwrap() + 2).next_power_of_two();
    let mut ring = vec![[0.0f64; 4]; len];
    let fr = V(_mm256_loadu_pd(frac.as_ptr()));
    let (mut ise, mut max_e, mut last_e2) = (z, z, z);
    let half_dt = s(0.5 * dt);
    let r = s(STEP_RAD);
    for k in 0..=steps {
        let (x, m, t) = ([y[0], y[1], y[2]], [y[3], y[4], y[5]], [y[6], y[7], y[8]]);
        let kx = s(c.kx[2]).fma(x[2], s(c.kx[1]).fma(x[1], s(c.kx[0]) * x[0]));
        let tx = t[2].fma(x[2], t[1].fma(x[1], t[0] * x[0]));
        let u = s(c.kr).fma(r, z - kx - tx);
        for i in 0..4 {
            ring[(k + whole[i]) & (len - 1)][i] = u.lane(i);
        }
        let later = V(_mm256_loadu_pd(ring[k & (len - 1)].as_ptr()));
        let earlier = V(_mm256_loadu_pd(
            ring[k.wrapping_sub(1) & (len - 1)].as_ptr(),
        ));
        let up = (s(1.0) - fr).fma(later, fr * earlier);
        let e = [m[0] - x[0], m[1] - x[1], m[2] - x[2]];
        let te2 = e[1] * e[1];
        if k > 0 {
            ise = half_dt.fma(last_e2 + te2, ise);
        }
        last_e2 = te2;
        max_e = max_e.max(e[0].abs()).max(e[1].abs()).max(e[2].abs());
        if k == steps {
            break;
        }
        let h = s(0.5 * dt);
        let (mut k1, mut k2, mut k3, mut k4) = ([z; 15], [z; 15], [z; 15], [z; 15]);
        let mut p = [z; 15];
        rhs(c, &y, up, r, &mut k1);
        for i in 0..15 {
            p[i] = h.fma(k1[i], y[i]);
        }
        rhs(c, &p, up, r, &mut k2);
        for i in 0..15 {
            p[i] = h.fma(k2[i], y[i]);
        }
        rhs(c, &p, up, r, &mut k3);
        for i in 0..15 {
            p[i] = s(dt).fma(k3[i], y[i]);
        }
        rhs(c, &p, up, r, &mut k4);
        for i in 0..15 {
            let sum = s(2.0).fma(k2[i] + k3[i], k1[i]) + k4[i];
            y[i] = s(dt / 6.0).fma(sum, y[i]);
        }
    }
    std::array::from_fn(|i| (ise.lane(i), max_e.lane(i)))
}

fn main() {
    let mut runs = 512usize;
    let mut threads = 2usize;
    let mut repeat = 3usize;
    let mut json = false;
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
            "--check" => {
                let c = consts();
                for ms in [0.0, 50.0] {
                    let samples: f64 = ms / 1e3 / 0.001;
                    let (w, f) = (samples.round() as usize, 0.0);
                    // SAFETY: checked by the caller's machine (AVX2 and FMA).
                    let out = unsafe { fly(&c, [w; 4], [f; 4], 40_000, 0.001) };
                    println!(
                        "check ocm-cov delay {ms} ms: ise_theta {:.12e}  max_abs_e {:.12e}",
                        out[0].0, out[0].1
                    );
                }
                return;
            }
            _ => {
                eprintln!("usage: kernel-limit [--runs N] [--threads T] [--repeat R] [--json]");
                std::process::exit(2)
            }
        }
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
                            let mut whole = [0; 4];
                            let mut frac = [0.0; 4];
                            for (i, (w, f)) in block.iter().enumerate() {
                                (whole[i], frac[i]) = (*w, *f);
                            }
                            // SAFETY: AVX2 and FMA were found above.
                            let out = unsafe { fly(&c, whole, frac, steps, dt) };
                            sum += out[..block.len()].iter().map(|(i, m)| i + m).sum::<f64>();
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
    let rate = (runs * steps) as f64 / best;
    if json {
        println!(
            "{{\"impl\": \"kernel-limit\", \"runs\": {runs}, \"steps\": {steps}, \"threads\": {threads}, \"wall_s\": {best}, \"run_steps_per_s\": {rate}, \"runs_per_s\": {}, \"check\": {check}}}",
            runs as f64 / best
        );
    } else {
        println!(
            "kernel-limit ocm-cov: {runs} runs x {steps} steps in {best:.3} s on {threads} threads: {rate:.3e} run-steps/s, {:.0} runs/s",
            runs as f64 / best
        );
    }
}

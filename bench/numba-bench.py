"""numba peer of adaptmc's benchmark: the ocm-cov closed loop, written by hand for numba.

What it measures: the wall time of flying N closed loops of the paper's GTM pitch axis under the
`ocm-cov` controller (optimal control modification, nu = 0.2, covariance-adjusted gain from
Gamma(0) = 3000 I, eta = 0.4, beta = 0, no projection, no normalization) in parallel, each
40 s at dt = 1 ms with classical RK4 (40,000 steps), a 0.1 rad pitch-attitude step at t = 0, the
paper's Theta* (scale 1) and an input delay drawn uniform in [0, 100] ms (numpy default_rng,
seed 1). The throughput counts runs x steps: one step is one RK4 step (four right-hand sides)
of one loop, with its control, delay line and metrics. There is no twin flight (adaptmc's
perturbed copy for the stability verdict), no stiffness estimate or sub-steps (never needed
here), no verdict and no other metric: per run only ISE_theta = int (theta_m - theta)^2 dt
(trapezoid) and max |e_i| over time and states, e = xm - x. Compilation is excluded (a warm-up
run compiles first); the time is the best of --repeat runs, by time.perf_counter.

The loop is the one src/sim/kernel/ integrates (rhs.rs, step.rs, block.rs), with the state
(x, xm, Theta, and Gamma as its full 3 x 3 matrix, 18 numbers) held as scalars:
  plant      xdot  = A x + B (u(t - td) + Theta*^T x)        Phi(x) = x
  reference  xmdot = Am xm + Bm r,   Am = A - B Kx, Bm = B kr
  control    u     = -Kx x + kr r - Theta^T x, computed at t_k, then delayed and held over the step
  law        Thetadot = -Gamma x g,  g = B^T P e - nu W Theta^T x,  W = B^T P Am^-1 B
  gain       Gammadot = beta Gamma - eta (Gamma x)(Gamma x)^T
and the delay line of src/sim/kernel/delays.rs: the control pushed each step, read td/dt samples back
with linear interpolation for the fraction, 0 before anything was commanded. A run stops once
|x| > 10, as adaptmc's do (none does at these delays).
"""
# Check against adaptmc (one scenario, same settings; simulate defaults to step 0.1 rad,
# theta* x 1, 40 s at dt 0.001 s, rk4), comparing ise_theta and max_abs_e with --check's lines:
#   cargo run --release -- simulate --controller ocm-cov --delay-ms 0 --json
#   cargo run --release -- simulate --controller ocm-cov --delay-ms 50 --json

import argparse
import json
import math
import sys
import time

import numba
import numpy as np
from numba import njit, prange

# --- The paper's GTM pitch model and its nominal design (src/model/gtm.rs, src/model/mod.rs) ---
A = np.array([[-0.7018, 0.0, 0.9761], [0.0, 0.0, 1.0], [-2.6923, 0.0, -0.7322]])
B = np.array([-0.0573, 0.0, -3.5352])
THETA_STAR = np.array([0.4, 0.0, -0.3071])
ZETA, OMEGA_N = 0.85, 1.5
KX = np.array([A[2, 0], OMEGA_N**2, 2.0 * ZETA * OMEGA_N + A[2, 2]]) / B[2]
KR = OMEGA_N**2 / B[2]
AM = A - np.outer(B, KX)
BM = B * KR
# P Am + Am^T P = -Q with Q = I, by its Kronecker form, as src/model/lyapunov.rs solves it.
_kron = np.kron(np.eye(3), AM.T) + np.kron(AM.T, np.eye(3))
_p = np.linalg.solve(_kron, -np.eye(3).reshape(-1, order="F")).reshape(3, 3, order="F")
P = 0.5 * (_p + _p.T)
PB = P @ B
W = float(B @ P @ np.linalg.inv(AM) @ B)  # -1.23433

# --- The ocm-cov preset (src/law/preset.rs) and the scenario ---
NU, GAMMA0, ETA, BETA = 0.2, 3000.0, 0.4, 0.0
STEP_RAD, DURATION_S, DT_S, DIVERGENCE = 0.1, 40.0, 0.001, 10.0

# Plain floats: numba freezes them into the compiled code.
A00, A01, A02, A10, A11, A12, A20, A21, A22 = (float(v) for v in A.ravel())
B0, B1, B2 = (float(v) for v in B)
TS0, TS1, TS2 = (float(v) for v in THETA_STAR)
K0, K1, K2 = (float(v) for v in KX)
KRF = float(KR)
M00, M01, M02, M10, M11, M12, M20, M21, M22 = (float(v) for v in AM.ravel())
BM0, BM1, BM2 = (float(v) for v in BM)
PB0, PB1, PB2 = (float(v) for v in PB)
NUW = NU * W


@njit(fastmath=False, inline="always")
def rhs(y, up, r):
    """The closed loop's derivative with the delayed input `up` and the command `r` held."""
    x0, x1, x2, m0, m1, m2, t0, t1, t2, g00, g01, g02, g10, g11, g12, g20, g21, g22 = y
    u = up + (TS0 * x0 + TS1 * x1 + TS2 * x2)
    e0, e1, e2 = m0 - x0, m1 - x1, m2 - x2
    g = (PB0 * e0 + PB1 * e1 + PB2 * e2) - NUW * (t0 * x0 + t1 * x1 + t2 * x2)
    p0 = g00 * x0 + g01 * x1 + g02 * x2  # Gamma Phi
    p1 = g10 * x0 + g11 * x1 + g12 * x2
    p2 = g20 * x0 + g21 * x1 + g22 * x2
    return (
        A00 * x0 + A01 * x1 + A02 * x2 + B0 * u,
        A10 * x0 + A11 * x1 + A12 * x2 + B1 * u,
        A20 * x0 + A21 * x1 + A22 * x2 + B2 * u,
        M00 * m0 + M01 * m1 + M02 * m2 + BM0 * r,
        M10 * m0 + M11 * m1 + M12 * m2 + BM1 * r,
        M20 * m0 + M21 * m1 + M22 * m2 + BM2 * r,
        -p0 * g, -p1 * g, -p2 * g,
        BETA * g00 - ETA * p0 * p0, BETA * g01 - ETA * p0 * p1, BETA * g02 - ETA * p0 * p2,
        BETA * g10 - ETA * p1 * p0, BETA * g11 - ETA * p1 * p1, BETA * g12 - ETA * p1 * p2,
        BETA * g20 - ETA * p2 * p0, BETA * g21 - ETA * p2 * p1, BETA * g22 - ETA * p2 * p2,
    )


@njit(fastmath=False, inline="always")
def axpy(y, h, k):
    """y + h k over the 18 states."""
    return (
        y[0] + h * k[0], y[1] + h * k[1], y[2] + h * k[2], y[3] + h * k[3], y[4] + h * k[4],
        y[5] + h * k[5], y[6] + h * k[6], y[7] + h * k[7], y[8] + h * k[8], y[9] + h * k[9],
        y[10] + h * k[10], y[11] + h * k[11], y[12] + h * k[12], y[13] + h * k[13],
        y[14] + h * k[14], y[15] + h * k[15], y[16] + h * k[16], y[17] + h * k[17],
    )


@njit(fastmath=False, inline="always")
def rk4_sum(y, s, a, b, c, d):
    """y + s (a + 2 (b + c) + d) over the 18 states."""
    return (
        y[0] + s * (a[0] + 2.0 * (b[0] + c[0]) + d[0]),
        y[1] + s * (a[1] + 2.0 * (b[1] + c[1]) + d[1]),
        y[2] + s * (a[2] + 2.0 * (b[2] + c[2]) + d[2]),
        y[3] + s * (a[3] + 2.0 * (b[3] + c[3]) + d[3]),
        y[4] + s * (a[4] + 2.0 * (b[4] + c[4]) + d[4]),
        y[5] + s * (a[5] + 2.0 * (b[5] + c[5]) + d[5]),
        y[6] + s * (a[6] + 2.0 * (b[6] + c[6]) + d[6]),
        y[7] + s * (a[7] + 2.0 * (b[7] + c[7]) + d[7]),
        y[8] + s * (a[8] + 2.0 * (b[8] + c[8]) + d[8]),
        y[9] + s * (a[9] + 2.0 * (b[9] + c[9]) + d[9]),
        y[10] + s * (a[10] + 2.0 * (b[10] + c[10]) + d[10]),
        y[11] + s * (a[11] + 2.0 * (b[11] + c[11]) + d[11]),
        y[12] + s * (a[12] + 2.0 * (b[12] + c[12]) + d[12]),
        y[13] + s * (a[13] + 2.0 * (b[13] + c[13]) + d[13]),
        y[14] + s * (a[14] + 2.0 * (b[14] + c[14]) + d[14]),
        y[15] + s * (a[15] + 2.0 * (b[15] + c[15]) + d[15]),
        y[16] + s * (a[16] + 2.0 * (b[16] + c[16]) + d[16]),
        y[17] + s * (a[17] + 2.0 * (b[17] + c[17]) + d[17]),
    )


@njit(fastmath=False)
def fly(whole, frac, steps, dt):
    """One run with a delay of whole + frac samples: (ISE_theta, max |e|, steps flown)."""
    ring_len = whole + 2  # the delay line: the newest whole + 2 controls
    ring = np.zeros(ring_len)
    head = -1
    z = 0.0
    y = (z, z, z, z, z, z, z, z, z, GAMMA0, z, z, z, GAMMA0, z, z, z, GAMMA0)
    ise, max_e, last_e2, last_t = 0.0, 0.0, 0.0, 0.0
    diverged = False
    for k in range(steps + 1):
        t = k * dt
        r = STEP_RAD if t >= 0.0 else 0.0
        x0, x1, x2, m0, m1, m2, t0, t1, t2 = y[0], y[1], y[2], y[3], y[4], y[5], y[6], y[7], y[8]
        u = -(K0 * x0 + K1 * x1 + K2 * x2) - (t0 * x0 + t1 * x1 + t2 * x2) + KRF * r
        head += 1
        if head == ring_len:
            head = 0
        ring[head] = u
        later = head - whole
        if later < 0:
            later += ring_len
        if frac == 0.0:
            up = ring[later] if k >= whole else 0.0
        elif k > whole:
            earlier = later - 1 if later > 0 else ring_len - 1
            up = (1.0 - frac) * ring[later] + frac * ring[earlier]
        else:
            up = 0.0
        # Metrics of the sample at t_k (src/metrics/mod.rs: trapezoid between samples).
        e0, e1, e2 = m0 - x0, m1 - x1, m2 - x2
        te2 = e1 * e1
        if k > 0:
            ise += 0.5 * (t - last_t) * (last_e2 + te2)
        last_e2, last_t = te2, t
        max_e = max(max_e, abs(e0), abs(e1), abs(e2))
        if k == steps or diverged:
            return ise, max_e, k
        # RK4 over [t, t + dt] with u(t - td) held; the step command is r at every stage.
        h = 0.5 * dt
        k1 = rhs(y, up, r)
        k2 = rhs(axpy(y, h, k1), up, r)
        k3 = rhs(axpy(y, h, k2), up, r)
        k4 = rhs(axpy(y, dt, k3), up, r)
        y = rk4_sum(y, dt / 6.0, k1, k2, k3, k4)
        diverged = y[0] * y[0] + y[1] * y[1] + y[2] * y[2] > DIVERGENCE * DIVERGENCE
    return ise, max_e, steps


@njit(parallel=True, fastmath=False)
def fly_all(whole, frac, steps, dt, ise, max_e, flown):
    for i in prange(whole.shape[0]):
        ise[i], max_e[i], flown[i] = fly(whole[i], frac[i], steps, dt)


def split(delay_ms, dt):
    """Whole samples and fraction of td / dt, snapped within 1e-9 of a multiple (sim/kernel/delays.rs)."""
    samples = np.asarray(delay_ms, dtype=np.float64) / 1e3 / dt
    nearest = np.round(samples)
    samples = np.where(np.abs(samples - nearest) < 1e-9, nearest, samples)
    whole = np.floor(samples)
    return whole.astype(np.int64), samples - whole


def run(delay_ms, steps):
    whole, frac = split(delay_ms, DT_S)
    n = len(whole)
    ise, max_e, flown = np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64)
    fly_all(whole, frac, steps, DT_S, ise, max_e, flown)
    return ise, max_e, flown


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs", type=int, default=512, help="scenarios (default 512)")
    ap.add_argument("--threads", type=int, default=2, help="numba threads (default 2)")
    ap.add_argument("--repeat", type=int, default=3, help="timed runs, best kept (default 3)")
    ap.add_argument("--json", action="store_true",
                    help="print one JSON object (--check's lines then go to stderr)")
    ap.add_argument("--check", action="store_true", help="print ISE and max|e| at 0 and 50 ms")
    args = ap.parse_args()
    if args.runs < 1 or args.repeat < 1 or args.threads < 1:
        ap.error("--runs, --threads and --repeat must be at least 1")
    if args.threads > numba.config.NUMBA_NUM_THREADS:
        ap.error(f"at most {numba.config.NUMBA_NUM_THREADS} threads (raise NUMBA_NUM_THREADS)")
    numba.set_num_threads(args.threads)
    steps = round(DURATION_S / DT_S)
    delays = np.random.default_rng(1).uniform(0.0, 100.0, args.runs)

    run(delays[:4], 100)  # warm-up: compiles
    best = math.inf
    for _ in range(args.repeat):
        start = time.perf_counter()
        ise, max_e, flown = run(delays, steps)
        best = min(best, time.perf_counter() - start)
    if (flown < steps).any():
        print(f"note: {(flown < steps).sum()} runs diverged early", file=sys.stderr)
    run_steps = args.runs * steps
    if args.json:
        print(json.dumps({
            "impl": "numba", "runs": args.runs, "steps": steps, "threads": args.threads,
            "wall_s": best, "run_steps_per_s": run_steps / best, "runs_per_s": args.runs / best,
            "numba": numba.__version__,
        }))
    else:
        rate = f"{run_steps / best:.2g}".replace("e+0", "e").replace("e+", "e")
        print(f"numba ocm-cov: {args.runs} runs x {steps} steps in {best:.3g} s on {args.threads} "
              f"threads: {rate} run-steps/s, {args.runs / best:.0f} runs/s")
    if args.check:
        out = sys.stderr if args.json else sys.stdout
        ise, max_e, flown = run([0.0, 50.0], steps)
        for d, i, m, k in zip([0, 50], ise, max_e, flown):
            print(f"check ocm-cov delay {d} ms: ise_theta {i:.12e}  max_abs_e {m:.12e}  ({k} steps;"
                  f" adaptmc simulate --controller ocm-cov --delay-ms {d} --json)", file=out)


if __name__ == "__main__":
    main()

#!/usr/bin/env python3
"""Reference values for the unit tests of src/campaign/dist.rs, src/stats.rs,
src/sequential.rs and src/campaign/sampler.rs.

The tests hold these numbers as constants; this script prints them again, every float as its
repr (which reads back to the same f64), so anyone can regenerate and compare them (it takes
about a minute, most of it in the 50-digit sums at n = 10^7):

    python3 -m venv /tmp/scipy-venv
    /tmp/scipy-venv/bin/pip install -r scripts/reference-requirements.txt
    /tmp/scipy-venv/bin/python scripts/reference-values.py

Each section is named after the test that uses it. The outside values are scipy's and numpy's
(the functions are named in each section). Next to them, "exact" is the same quantity from
mpmath at 50 digits (bisection on binomial sums, or on erfc) or from exact rational sums, and
"scipy-exact" their relative difference. A "reference" line is what the tests hold: scipy's
value, or the exact one, marked *, where scipy is more than 1e-13 off. Sections on search
results (runs needed, order statistics) also check that the deciding probability is far from
its threshold, so that a rounding difference could not flip the answer.
"""

from fractions import Fraction
from math import comb

import mpmath
import numpy as np
from mpmath import mpf
from scipy import stats

mpmath.mp.dps = 50

# The u at which every distribution's inverse CDF is checked (dist.rs).
U = [1e-6, 0.025, 0.3, 0.5, 0.9, 0.999999]


def show(label, values):
    """Prints `label: v` or `label: [v, ...]` with reprs of floats."""
    if isinstance(values, (list, tuple)):
        values = "[" + ", ".join(repr(float(v)) for v in values) + "]"
    print(f"{label}: {values}")


def reference(scipy_values, exact_values):
    """scipy's values, each replaced by the exact one (and marked *) where scipy is more than
    1e-13 off: what the tests hold."""
    return "[" + ", ".join(
        repr(float(s)) if rel(s, e) <= 1e-13 else repr(float(e)) + "*"
        for s, e in zip(scipy_values, exact_values)
    ) + "]"


def rel(a, b):
    """Relative difference of a from b (absolute when b is 0)."""
    a, b = mpf(a), mpf(b)
    return float(abs(a - b) / abs(b)) if b != 0 else float(abs(a))


def section(title):
    print()
    print(f"== {title}")


# ---------------------------------------------------------------------------------------------
# Distributions (dist.rs): scipy's ppf at U
# ---------------------------------------------------------------------------------------------


def mp_phi(x):
    return mpmath.erfc(-x / mpmath.sqrt(2)) / 2


def mp_q(x):
    return mpmath.erfc(x / mpmath.sqrt(2)) / 2


def mp_bisect(f, lo, hi, iterations=200):
    """The root of an increasing f on [lo, hi]."""
    lo, hi = mpf(lo), mpf(hi)
    for _ in range(iterations):
        mid = (lo + hi) / 2
        if f(mid) < 0:
            lo = mid
        else:
            hi = mid
    return (lo + hi) / 2


def mp_truncnorm_ppf(mean, std, low, high, u):
    """Quantile of normal(mean, std) truncated to [low, high], at 50 digits."""
    mean, std, u = mpf(mean), mpf(std), mpf(u)
    a, b = (mpf(low) - mean) / std, (mpf(high) - mean) / std
    if a >= 0:
        # Upper tail: Q keeps its digits where Phi would round to 1.
        qa, qb = mp_q(a), mp_q(b)
        z = mp_bisect(lambda x: (qa - mp_q(x)) - u * (qa - qb), a, b)
    else:
        pa, pb = mp_phi(a), mp_phi(b)
        z = mp_bisect(lambda x: (mp_phi(x) - pa) - u * (pb - pa), a, b)
    return mean + std * z


def mp_normal_ppf(mean, std, u):
    """Quantile of normal(mean, std), at 50 digits (from the nearer tail)."""
    u = mpf(u)
    if u == 0.5:
        return mpf(mean)
    if u < 0.5:
        z = mp_bisect(lambda x: mp_phi(x) - u, -40, 0)
    else:
        z = mp_bisect(lambda x: (1 - u) - mp_q(x), 0, 40)
    return mpf(mean) + mpf(std) * z


def mp_uniform_ppf(low, high, u):
    return mpf(low) + mpf(u) * (mpf(high) - mpf(low))


def mp_log_uniform_ppf(low, high, u):
    ln_low, ln_high = mpmath.log(mpf(low)), mpmath.log(mpf(high))
    return mpmath.exp(ln_low + mpf(u) * (ln_high - ln_low))


def dists():
    section("dist.rs inverse_cdfs_match_scipy_ppf: Dist::sample(u) against scipy ppf(u), u = " + repr(U))
    # (label, scipy's distribution, the exact quantile or None where scipy's is exact).
    plain = [
        ("fixed 0.02: rv_discrete(values=([0.02], [1]))", stats.rv_discrete(values=([0.02], [1.0])), None),
        (
            "uniform 0.5 1.5: uniform(loc=0.5, scale=1)",
            stats.uniform(loc=0.5, scale=1.0),
            lambda u: mp_uniform_ppf(0.5, 1.5, u),
        ),
        (
            "uniform 0 120: uniform(loc=0, scale=120)",
            stats.uniform(loc=0.0, scale=120.0),
            lambda u: mp_uniform_ppf(0.0, 120.0, u),
        ),
        ("normal 50 10: norm(50, 10)", stats.norm(50.0, 10.0), lambda u: mp_normal_ppf(50.0, 10.0, u)),
        ("normal 0 1: norm(0, 1)", stats.norm(0.0, 1.0), lambda u: mp_normal_ppf(0.0, 1.0, u)),
        (
            "normal -0.002 0.0005: norm(-0.002, 0.0005)",
            stats.norm(-0.002, 0.0005),
            lambda u: mp_normal_ppf(-0.002, 0.0005, u),
        ),
        (
            "log-uniform 100 10000: loguniform(100, 10000)",
            stats.loguniform(100.0, 10000.0),
            lambda u: mp_log_uniform_ppf(100.0, 10000.0, u),
        ),
        (
            "log-uniform 0.005 0.05: loguniform(0.005, 0.05)",
            stats.loguniform(0.005, 0.05),
            lambda u: mp_log_uniform_ppf(0.005, 0.05, u),
        ),
        (
            "choice [0, 50, 100] weights [1, 2, 4]: rv_discrete(values=([0, 50, 100], [1/7, 2/7, 4/7]))",
            stats.rv_discrete(values=([0.0, 50.0, 100.0], [1 / 7, 2 / 7, 4 / 7])),
            None,
        ),
        (
            "choice [1, 2, 3]: rv_discrete(values=([1, 2, 3], [1/3, 1/3, 1/3]))",
            stats.rv_discrete(values=([1.0, 2.0, 3.0], [1 / 3, 1 / 3, 1 / 3])),
            None,
        ),
    ]
    for label, d, exact_ppf in plain:
        scipy_values = [d.ppf(u) for u in U]
        show(label, scipy_values)
        if exact_ppf is not None:
            exact = [exact_ppf(u) for u in U]
            show(f"{label}: scipy-exact", [rel(s, e) for s, e in zip(scipy_values, exact)])
            show(f"{label}: reference", reference(scipy_values, exact))
    # (mean, std, low, high); scipy's truncnorm takes the standardized bounds.
    truncated = [
        (0.1, 0.05, 0.02, 0.2),
        (40.0, 30.0, 0.0, 150.0),
        (0.0, 1.0, -5.0, 1.0),
        (0.0, 1.0, -1.0, 5.0),
        (0.0, 1.0, 0.0, 50.0),
        (0.0, 1.0, 6.0, 7.0),
        (0.0, 1.0, -7.0, -6.0),
        (1.0, 1.0, 31.0, 33.0),
        (0.0, 1.0, 40.0, 41.0),
    ]
    for mean, std, low, high in truncated:
        d = stats.truncnorm((low - mean) / std, (high - mean) / std, loc=mean, scale=std)
        scipy_values = [d.ppf(u) for u in U]
        exact = [mp_truncnorm_ppf(mean, std, low, high, u) for u in U]
        name = f"truncated-normal {mean!r} {std!r} [{low!r}, {high!r}]"
        show(f"{name}: truncnorm((low-mean)/std, (high-mean)/std, loc=mean, scale=std)", scipy_values)
        show(f"{name}: exact", exact)
        show(f"{name}: scipy-exact", [rel(s, e) for s, e in zip(scipy_values, exact)])
        show(f"{name}: reference", reference(scipy_values, exact))


# ---------------------------------------------------------------------------------------------
# Binomial and hypergeometric (stats.rs)
# ---------------------------------------------------------------------------------------------


def mp_binom_pmf(j, n, p):
    p = mpf(p)
    return mpmath.exp(
        mpmath.loggamma(n + 1)
        - mpmath.loggamma(j + 1)
        - mpmath.loggamma(n - j + 1)
        + j * mpmath.log(p)
        + (n - j) * mpmath.log1p(-p)
    )


def mp_tail_sum(start, step, stop, n, p):
    """Sum of the binomial pmf from `start` towards `stop` (step -1 or +1), until negligible."""
    p = mpf(p)
    q = 1 - p
    term = mp_binom_pmf(start, n, p)
    total = term
    j = start
    while j != stop:
        if step < 0:
            term *= j * q / ((n - j + 1) * p)
        else:
            term *= (n - j) * p / ((j + 1) * q)
        j += step
        total += term
        if term < total * mpf(10) ** -55 and (
            (step < 0 and j < n * p) or (step > 0 and j > n * p)
        ):
            break
    return total


def mp_binom_le(k, n, p):
    """P(X <= k) for X ~ Binomial(n, p) to about 50 digits (the small side summed directly)."""
    if k >= n:
        return mpf(1)
    if k < 0:
        return mpf(0)
    if k < n * p:
        return mp_tail_sum(k, -1, 0, n, p)
    return 1 - mp_tail_sum(k + 1, +1, n, n, p)


def mp_binom_ge(k, n, p):
    """P(X >= k), likewise."""
    if k <= 0:
        return mpf(1)
    if k > n:
        return mpf(0)
    if k > n * p:
        return mp_tail_sum(k, +1, n, n, p)
    return 1 - mp_tail_sum(k - 1, -1, 0, n, p)


def mp_root(f, guess):
    """Root of an increasing f on (0, 1), bracketed near `guess` when that works."""
    guess = mpf(guess)
    if 0 < guess < 1:
        lo, hi = guess * (1 - mpf(10) ** -7), min(guess * (1 + mpf(10) ** -7), mpf(1))
        if f(lo) < 0 < f(hi):
            return mp_bisect(f, lo, hi, iterations=64)
    return mp_bisect(f, 0, 1, iterations=240)


def cp_upper(k, n, alpha, guess):
    """The p with P(X <= k | p) = alpha (exact)."""
    return mp_root(lambda p: alpha - mp_binom_le(k, n, p), guess)


def cp_lower(k, n, alpha, guess):
    """The p with P(X >= k | p) = alpha (exact)."""
    return mp_root(lambda p: mp_binom_ge(k, n, p) - alpha, guess)


def one_sided_bounds():
    section(
        "stats.rs one_sided_bounds_match_scipy: (k, n, c), upper = beta.ppf(c, k+1, n-k) "
        "(1 at k = n), lower = beta.isf(c, k, n-k+1) (0 at k = 0)"
    )
    cases = [
        (0, 1, 0.9),
        (1, 1, 0.9),
        (0, 20, 0.95),
        (20, 20, 0.95),
        (2, 5, 0.99),
        (7, 20, 0.8),
        (0, 230, 0.9),
        (1, 388, 0.9),
        (3, 1000, 0.95),
        (50, 100, 0.999999),
        (5, 10, 1e-6),
        (3, 1000, 0.1),
        (1000, 100_000, 0.95),
        (12, 1_000_000, 0.9),
    ]
    for k, n, c in cases:
        alpha = 1 - mpf(c)
        up = stats.beta.ppf(c, k + 1, n - k) if k < n else 1.0
        lo = stats.beta.isf(c, k, n - k + 1) if k > 0 else 0.0
        up_exact = cp_upper(k, n, alpha, up) if k < n else mpf(1)
        lo_exact = cp_lower(k, n, alpha, lo) if k > 0 else mpf(0)
        show(f"({k}, {n}, {c!r}) scipy upper, lower", [up, lo])
        show(f"({k}, {n}, {c!r}) exact upper, lower", [up_exact, lo_exact])
        show(f"({k}, {n}, {c!r}) scipy-exact", [rel(up, up_exact), rel(lo, lo_exact)])
        show(f"({k}, {n}, {c!r}) reference upper, lower", reference([up, lo], [up_exact, lo_exact]))


def two_sided_bounds():
    section(
        "stats.rs two_sided_bounds_match_scipy: (k, n, c), lower = beta.ppf((1-c)/2, k, n-k+1), "
        "upper = beta.isf((1-c)/2, k+1, n-k)"
    )
    cases = [
        (0, 230, 0.95),
        (50, 50, 0.95),
        (3, 1000, 0.95),
        (17, 40, 0.99),
        (3, 10_000_000, 0.95),
        (5_000_000, 10_000_000, 0.95),
    ]
    for k, n, c in cases:
        half = (1 - c) / 2
        alpha = (1 - mpf(c)) / 2
        lo = stats.beta.ppf(half, k, n - k + 1) if k > 0 else 0.0
        up = stats.beta.isf(half, k + 1, n - k) if k < n else 1.0
        lo_exact = cp_lower(k, n, alpha, lo) if k > 0 else mpf(0)
        up_exact = cp_upper(k, n, alpha, up) if k < n else mpf(1)
        show(f"({k}, {n}, {c!r}) scipy lower, upper", [lo, up])
        show(f"({k}, {n}, {c!r}) exact lower, upper", [lo_exact, up_exact])
        show(f"({k}, {n}, {c!r}) scipy-exact", [rel(lo, lo_exact), rel(up, up_exact)])
        show(f"({k}, {n}, {c!r}) reference lower, upper", reference([lo, up], [lo_exact, up_exact]))


def mcnemar():
    section(
        "stats.rs mcnemar_matches_scipy_binomtest: (b, c), two-sided = binomtest(c, b+c, 0.5)"
        ".pvalue, greater = binomtest(c, b+c, 0.5, alternative='greater').pvalue"
    )
    cases = [
        (0, 1),
        (1, 0),
        (1, 1),
        (3, 0),
        (0, 7),
        (10, 2),
        (2, 10),
        (5, 5),
        (40, 80),
        (0, 1000),
        (1000, 1100),
        (5_000_000, 5_005_000),
    ]
    for b, c in cases:
        n = b + c
        two = stats.binomtest(c, n, 0.5).pvalue
        greater = stats.binomtest(c, n, 0.5, alternative="greater").pvalue
        sf = stats.binom.sf(c - 1, n, 0.5)
        two_exact = min(mpf(1), 2 * mp_binom_le(min(b, c), n, 0.5))
        greater_exact = mp_binom_ge(c, n, 0.5)
        show(f"({b}, {c}) scipy two-sided, greater", [two, greater])
        show(f"({b}, {c}) exact two-sided, greater", [two_exact, greater_exact])
        show(f"({b}, {c}) scipy-exact", [rel(two, two_exact), rel(greater, greater_exact)])
        show(f"({b}, {c}) reference two-sided, greater", reference([two, greater], [two_exact, greater_exact]))
        assert rel(sf, greater) < 1e-14, "binom.sf and binomtest disagree"


def fisher_exact_tail(k1, n1, k2, n2):
    """P(X >= k2), X the failures of group 2 given the margins, as an exact fraction."""
    marked, total = k1 + k2, n1 + n2
    if total == 0 or marked == 0:
        return Fraction(1)
    # Which of the `marked` failures fall in group 2: C(n2, j) C(n1, marked - j) / C(total, marked).
    num = sum(comb(n2, j) * comb(n1, marked - j) for j in range(k2, min(marked, n2) + 1))
    return Fraction(num, comb(total, marked))


def fisher():
    section(
        "stats.rs fisher_matches_scipy: (k1, n1, k2, n2), fisher_exact([[k2, n2-k2], [k1, n1-k1]], "
        "alternative='greater').pvalue; exact = the rational hypergeometric tail"
    )
    cases = [
        (0, 10, 0, 10),
        (0, 1, 1, 1),
        (0, 10, 10, 10),
        (10, 10, 0, 10),
        (5, 5, 5, 5),
        (0, 10, 3, 10),
        (3, 10, 0, 10),
        (1, 20, 6, 20),
        (5, 50, 5, 50),
        (2, 7, 9, 12),
        (0, 3, 2, 5),
        (100, 100_000, 150, 100_000),
        (40, 5_000_000, 80, 5_000_000),
    ]
    for k1, n1, k2, n2 in cases:
        p = stats.fisher_exact([[k2, n2 - k2], [k1, n1 - k1]], alternative="greater").pvalue
        # The same test with the groups swapped, as 'less': a check on the orientation.
        swapped = stats.fisher_exact([[k1, n1 - k1], [k2, n2 - k2]], alternative="less").pvalue
        exact = fisher_exact_tail(k1, n1, k2, n2)
        show(f"({k1}, {n1}, {k2}, {n2}) scipy, exact, scipy-exact", [p, float(exact), rel(p, exact)])
        show(f"({k1}, {n1}, {k2}, {n2}) reference", reference([p], [exact]))
        assert rel(swapped, p) < 1e-12, "orientation"


def binomial_tails():
    section(
        "stats.rs binomial_tails_match_mpmath: (k, n, p), exact P(X <= k), P(X > k), "
        "ln P(X = k); scipy binom.cdf, binom.sf, binom.logpmf beside them"
    )
    cases = [
        (3, 1000, 0.005),
        (4_999_000, 10_000_000, 0.5),
        (5_002_000, 10_000_000, 0.5),
        (10, 10_000_000, 1e-7),
        (0, 10_000_000, 3e-7),
        (900, 1000, 0.99),
        (30, 1000, 0.001),
    ]
    for k, n, p in cases:
        # The small side summed directly keeps its digits; the other is its complement.
        if k < n * p:
            le = mp_tail_sum(k, -1, 0, n, p)
            gt = 1 - le
        else:
            gt = mp_tail_sum(k + 1, +1, n, n, p)
            le = 1 - gt
        lp = mpmath.log(mp_binom_pmf(k, n, p))
        show(f"({k}, {n}, {p!r}) exact", [le, gt, lp])
        show(
            f"({k}, {n}, {p!r}) scipy",
            [stats.binom.cdf(k, n, p), stats.binom.sf(k, n, p), stats.binom.logpmf(k, n, p)],
        )


def runs_needed():
    section(
        "stats.rs runs_needed_matches_scipy_search: (max_rate, c, f), the smallest n with "
        "binom.cdf(f, n, max_rate) < 1 - c; the margins are exact P(X <= f) at n - 1 and n, "
        "relative to 1 - c"
    )
    cases = [
        (0.01, 0.9, 0),
        (0.01, 0.9, 1),
        (0.05, 0.95, 0),
        (0.1, 0.5, 0),
        (0.5, 0.999999, 0),
        (0.3, 0.9, 5),
        (0.001, 0.99, 10),
        (1e-6, 0.9, 0),
        (1e-6, 0.95, 3),
    ]
    for rate, c, f in cases:
        alpha = 1 - c
        lo, hi = f, f + 1
        while not stats.binom.cdf(f, hi, rate) < alpha:
            lo, hi = hi, hi * 2
        while hi - lo > 1:
            mid = (lo + hi) // 2
            if stats.binom.cdf(f, mid, rate) < alpha:
                hi = mid
            else:
                lo = mid
        a = 1 - mpf(c)
        before, at = mp_binom_le(f, hi - 1, rate), mp_binom_le(f, hi, rate)
        assert before >= a > at, "scipy's search disagrees with the exact CDF"
        print(f"({rate!r}, {c!r}, {f}) n, margins: {hi}, {rel(before, a)!r}, {rel(at, a)!r}")


def order_statistics():
    section(
        "stats.rs quantile_bounds_pick_the_binomial_order_statistic: (n, q, c), lower = the "
        "largest k with binom.sf(k-1, n, q) >= c, upper = the smallest j with "
        "binom.cdf(j-1, n, q) >= c (1-based order statistics; None when there is none); the "
        "margin is the smallest |P - c| / c over the decisions at k, k+1 and j-1, j"
    )
    cases = [
        (1, 0.5, 0.4),
        (10, 0.5, 0.9),
        (44, 0.05, 0.9),
        (45, 0.05, 0.9),
        (44, 0.99, 0.9),
        (200, 0.1, 0.9),
        (1000, 0.5, 0.95),
        (1000, 0.99, 0.95),
        (1000, 0.0, 0.95),
        (1000, 1.0, 0.95),
        (100_000, 0.999, 0.95),
    ]
    for n, q, c in cases:
        ks = np.arange(1, n + 1)
        ge = stats.binom.sf(ks - 1, n, q)  # P(B >= k)
        le = stats.binom.cdf(ks - 1, n, q)  # P(B <= j - 1)
        lower = int(ks[ge >= c].max()) if (ge >= c).any() else None
        upper = int(ks[le >= c].min()) if (le >= c).any() else None
        near = []
        if lower is not None:
            near.append(ge[lower - 1])
            if lower < n:
                near.append(ge[lower])
        else:
            near.append(ge[0])
        if upper is not None:
            near.append(le[upper - 1])
            if upper > 1:
                near.append(le[upper - 2])
        else:
            near.append(le[-1])
        margin = float(min(abs(p - c) / c for p in near))
        assert margin > 1e-9, "too close to call in floating point"
        print(f"({n}, {q!r}, {c!r}) lower, upper, margin: {lower}, {upper}, {margin!r}")


def quantiles():
    section("stats.rs quantile_matches_numpy_type_7 and quantile_ignores_nan_like_numpy_nanquantile: numpy.quantile(x, q) (method='linear', type 7)")
    x = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0]
    qs = [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 0.99, 1.0]
    show(f"x = {x!r}, q = {qs!r}", [np.quantile(x, q, method="linear") for q in qs])
    # 1000 exact dyadic values in a scrambled order, the same in the Rust test.
    big = [((i * 7919) % 1009) / 8 - 50 for i in range(1000)]
    qs_big = [0.0, 0.001, 0.025, 0.3, 0.5, 0.9, 0.975, 0.999, 1.0]
    show(f"((i * 7919) % 1009) / 8 - 50 for i in 0..1000, q = {qs_big!r}", [np.quantile(big, q) for q in qs_big])
    show("[4.0], q = 0.3", np.quantile([4.0], 0.3).item())
    show("[1.0, 2.0], q = [0.25, 0.5, 0.999]", [np.quantile([1.0, 2.0], q) for q in [0.25, 0.5, 0.999]])
    y = [2.5, float("nan"), -1.0, 7.25, float("nan"), 0.5]
    qs_y = [0.0, 0.3, 0.5, 0.95, 1.0]
    show(f"numpy.nanquantile({y!r}, q), q = {qs_y!r}", [np.nanquantile(y, q) for q in qs_y])


def sobol_t_values():
    section(
        "sampler.rs sobol_pairs_keep_the_t_of_unscrambled_sobol: (d1, d2), the t-value of "
        "the first 2^m points of scipy's unscrambled Sobol sequence (qmc.Sobol(scramble=False), "
        "Joe and Kuo's direction numbers) in dimensions d1 and d2, for m = 0..16; the largest "
        "over m last"
    )
    points = stats.qmc.Sobol(d=32, scramble=False).random_base2(16)
    # Coordinates as 16-bit integers: the first 16 binary digits, exact.
    digits = (points * 2**16).astype(np.int64)

    def is_net(x, y, m, t):
        """Every 2^a x 2^b box, a + b = m - t, holds 2^t of the points."""
        for a in range(m - t + 1):
            b = m - t - a
            boxes = (x >> (16 - a)) * 2**b + (y >> (16 - b))
            if not (np.bincount(boxes, minlength=2 ** (m - t)) == 2**t).all():
                return False
        return True

    for d1, d2 in [(0, 1), (0, 2), (1, 2), (0, 3), (1, 3), (2, 3), (3, 7), (6, 7)]:
        ts = []
        for m in range(17):
            x, y = digits[: 2**m, d1], digits[: 2**m, d2]
            ts.append(next(t for t in range(m + 1) if is_net(x, y, m, t)))
        print(f"({d1}, {d2}) t for m = 0..16, largest: {ts}, {max(ts)}")

    def zero_t(d1, d2):
        return all(is_net(digits[: 2**m, d1], digits[: 2**m, d2], m, 0) for m in range(17))

    pairs = [(d1, d2) for d2 in range(32) for d1 in range(d2) if zero_t(d1, d2)]
    print(f"pairs of the first 32 dimensions with t = 0 for every m <= 16: {pairs}")


def sequential_bounds():
    section(
        "sequential.rs bounds_match_mpmath: (s, n, confidence, a, b, lower, upper, two-sided "
        "lower, two-sided upper), Robbins' beta-binomial mixture at 50 digits, one-sided with the "
        "prior Beta(a, b) restricted to one side of p"
    )

    def ln_lik(s, n, p):
        return (s * mpmath.log(p) if s else 0) + ((n - s) * mpmath.log(1 - p) if n - s else 0)

    def ln_below(s, n, p, a, b):
        num = mpmath.betainc(a + s, b + n - s, 0, p)
        return mpmath.log(num) - mpmath.log(mpmath.betainc(a, b, 0, p)) - ln_lik(s, n, p)

    def ln_above(s, n, p, a, b):
        num = mpmath.betainc(a + s, b + n - s, p, 1)
        return mpmath.log(num) - mpmath.log(mpmath.betainc(a, b, p, 1)) - ln_lik(s, n, p)

    def ln_two(s, n, p, a, b):
        return mpmath.log(mpmath.beta(a + s, b + n - s) / mpmath.beta(a, b)) - ln_lik(s, n, p)

    def crossing(f, lo, hi):
        """Bisects [lo, hi] for where f turns from negative to non-negative."""
        for _ in range(250):
            mid = (lo + hi) / 2
            if f(mid) < 0:
                lo = mid
            else:
                hi = mid
        return hi

    tiny = mpf("1e-40")
    cases = [
        (0, 82, 0.95, 1, 19),
        (0, 100, 0.9, 1, 1),
        (3, 50, 0.95, 1, 19),
        (17, 40, 0.99, 1, 9),
        (5, 1000, 0.9, 1, 99),
        (250, 1000, 0.95, 2, 3),
        (40, 60, 0.9, 1, 1),
    ]
    for s, n, c, a, b in cases:
        t = -mpmath.log(1 - mpf(c))
        rate = mpf(s) / n
        a, b = mpf(a), mpf(b)
        upper = crossing(lambda p: ln_below(s, n, p, a, b) - t, max(rate, tiny), 1 - tiny)
        lower = crossing(lambda p: t - ln_above(s, n, p, a, b), tiny, rate) if s else mpf(0)
        two_lower = crossing(lambda p: t - ln_two(s, n, p, a, b), tiny, rate) if s else mpf(0)
        two_upper = crossing(lambda p: ln_two(s, n, p, a, b) - t, rate, 1 - tiny) if s < n else mpf(1)
        values = ", ".join(repr(float(v)) for v in (lower, upper, two_lower, two_upper))
        print(f"({s}, {n}, {c}, {float(a)}, {float(b)}, {values}),")


if __name__ == "__main__":
    print(f"scipy {__import__('scipy').__version__}, numpy {np.__version__}, mpmath {mpmath.__version__}")
    dists()
    one_sided_bounds()
    two_sided_bounds()
    mcnemar()
    fisher()
    binomial_tails()
    runs_needed()
    order_statistics()
    quantiles()
    sobol_t_values()
    sequential_bounds()

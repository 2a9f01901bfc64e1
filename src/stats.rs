//! Exact statistics for Monte Carlo failure rates and paired comparisons.
//!
//! A release of a control law passes or fails on these numbers, so every result here is
//! exact up to floating-point rounding: no normal approximations anywhere.
//!
//! - Clopper–Pearson bounds on a failure rate ([`clopper_pearson`],
//!   [`clopper_pearson_upper`], [`clopper_pearson_lower`]) and the campaign size that can
//!   demonstrate a rate ([`runs_needed`]).
//! - Exact tests comparing two controllers: McNemar on paired runs
//!   ([`mcnemar_exact`], [`mcnemar_exact_greater`]) and Fisher on independent samples
//!   ([`fisher_exact_greater`]).
//! - Order statistics of metrics ([`quantile`], [`quantiles`], [`median_paired_difference`])
//!   and distribution-free confidence bounds on quantiles ([`quantile_lower_bound`],
//!   [`quantile_upper_bound`]).
//!
//! Binomial and hypergeometric tails are summed term by term from the end away from the bulk,
//! starting from a probability computed with Loader's saddle-point formula (the one R's
//! `dbinom` uses), which keeps full relative precision for n up to [`MAX_N`]. statrs'
//! `beta_reg` was not used: its ln-gamma prefactor loses about 1e-9 relative at n = 10^7.

use thiserror::Error;

/// Largest number of runs (n, n1 + n2, or b + c) accepted.
///
/// Tail sums near the centre of the distribution take about 5·√n terms, so this bound keeps
/// the worst call (n near `MAX_N`, k near n/2) under a second; counts up to it are also exact
/// in `f64`.
pub const MAX_N: u64 = 1 << 40;

/// Relative size below which the rest of a tail sum is dropped (under half an ulp).
const SUM_EPS: f64 = 1e-17;

/// ln(2π).
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Invalid input to one of the statistics functions.
#[derive(Debug, Clone, Copy, PartialEq, Error)]
pub enum StatsError {
    /// The confidence level is not strictly between 0 and 1 (or is NaN).
    #[error("confidence must be in (0, 1), got {0}")]
    InvalidConfidence(f64),
    /// The target failure rate is not strictly between 0 and 1 (or is NaN).
    #[error("max_rate must be in (0, 1), got {0}")]
    InvalidMaxRate(f64),
    /// A sample of zero runs carries no information about a rate.
    #[error("n must be at least 1, got 0")]
    NoRuns,
    /// A failure count is larger than its number of runs.
    #[error("{count} must be in [0, {total}] = [0, {total_value}], got {count_value}")]
    CountExceedsTotal {
        /// Name of the count parameter (e.g. `k`).
        count: &'static str,
        /// The value given for it.
        count_value: u64,
        /// Name of the total parameter (e.g. `n`).
        total: &'static str,
        /// The value given for the total.
        total_value: u64,
    },
    /// A run count is larger than [`MAX_N`].
    #[error("{name} must be at most 2^40 = {max}, got {value}", max = MAX_N)]
    TooManyRuns {
        /// Name of the parameter (e.g. `n`, or `n1 + n2`).
        name: &'static str,
        /// The value given.
        value: u64,
    },
    /// [`runs_needed`] would need more than [`MAX_N`] runs.
    #[error(
        "max_rate must be large enough to be shown with at most 2^40 = {max} runs, got \
         {max_rate} (confidence {confidence}, allowed_failures {allowed_failures})",
        max = MAX_N
    )]
    RunsNeededTooLarge {
        /// The requested rate bound.
        max_rate: f64,
        /// The requested confidence.
        confidence: f64,
        /// The allowed number of failures.
        allowed_failures: u64,
    },
}

// ---------------------------------------------------------------------------------------------
// Clopper–Pearson bounds
// ---------------------------------------------------------------------------------------------

/// Two-sided exact Clopper–Pearson interval for `k` failures in `n` runs at `confidence`.
///
/// Each tail gets `(1 - confidence) / 2`. `k = 0` gives lower 0; `k = n` gives upper 1.
/// Errors when `confidence` is not in (0, 1), `n = 0`, `n > MAX_N` or `k > n`.
///
/// ```
/// use adaptmc::stats::clopper_pearson;
/// let (lo, hi) = clopper_pearson(0, 230, 0.95).unwrap();
/// assert_eq!(lo, 0.0);
/// assert!((hi - (1.0 - 0.025_f64.powf(1.0 / 230.0))).abs() < 1e-12);
/// ```
pub fn clopper_pearson(k: u64, n: u64, confidence: f64) -> Result<(f64, f64), StatsError> {
    let tail = Tail::two_sided(check_confidence(confidence)?);
    check_counts(k, n)?;
    Ok((lower_bound(k, n, tail), upper_bound(k, n, tail)))
}

/// One-sided exact upper bound: the `p` with `P(X <= k | n, p) = 1 - confidence`.
///
/// Returns 1.0 when `k = n`. Errors as [`clopper_pearson`].
///
/// ```
/// use adaptmc::stats::clopper_pearson_upper;
/// let u = clopper_pearson_upper(0, 230, 0.9).unwrap();
/// assert!(u < 0.01);
/// ```
pub fn clopper_pearson_upper(k: u64, n: u64, confidence: f64) -> Result<f64, StatsError> {
    let tail = Tail::one_sided(check_confidence(confidence)?);
    check_counts(k, n)?;
    Ok(upper_bound(k, n, tail))
}

/// One-sided exact lower bound: the `p` with `P(X >= k | n, p) = 1 - confidence`.
///
/// Returns 0.0 when `k = 0`. Errors as [`clopper_pearson`].
pub fn clopper_pearson_lower(k: u64, n: u64, confidence: f64) -> Result<f64, StatsError> {
    let tail = Tail::one_sided(check_confidence(confidence)?);
    check_counts(k, n)?;
    Ok(lower_bound(k, n, tail))
}

/// Smallest `n` such that at most `allowed_failures` failures in `n` runs give a one-sided
/// upper Clopper–Pearson bound below `max_rate` at `confidence`.
///
/// Exact: it searches n on the binomial CDF itself, `P(X <= allowed_failures | n, max_rate)
/// < 1 - confidence`, which is equivalent to the bound being below `max_rate`. Errors when
/// `max_rate` or `confidence` is not in (0, 1), or the answer would exceed [`MAX_N`].
///
/// ```
/// use adaptmc::stats::runs_needed;
/// assert_eq!(runs_needed(0.01, 0.9, 0).unwrap(), 230);
/// assert_eq!(runs_needed(0.01, 0.9, 1).unwrap(), 388);
/// ```
pub fn runs_needed(
    max_rate: f64,
    confidence: f64,
    allowed_failures: u64,
) -> Result<u64, StatsError> {
    if !(max_rate > 0.0 && max_rate < 1.0) {
        return Err(StatsError::InvalidMaxRate(max_rate));
    }
    let tail = Tail::one_sided(check_confidence(confidence)?);
    let too_large = StatsError::RunsNeededTooLarge {
        max_rate,
        confidence,
        allowed_failures,
    };
    let k = allowed_failures;
    if k >= MAX_N {
        return Err(too_large);
    }
    // The CDF falls as n grows, so "enough" is monotone in n.
    let enough = |n: u64| {
        let (le, gt) = binomial_tails(k, n, max_rate);
        tail.below(le, gt)
    };
    // n = k is never enough (the bound is 1), so start just above it and double.
    let mut lo = k;
    let mut hi = k + 1;
    while !enough(hi) {
        if hi >= MAX_N {
            return Err(too_large);
        }
        lo = hi;
        hi = hi.saturating_mul(2).min(MAX_N);
    }
    // Invariant: lo is not enough, hi is.
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if enough(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Ok(hi)
}

/// A tail probability `alpha` to solve for, together with `1 - alpha`.
///
/// Both are kept so that a comparison can use whichever is smaller: that is the tail
/// [`binomial_tails`] sums directly, and for one-sided bounds `1 - alpha` is the confidence
/// itself, with no rounding (`1 - c` loses digits when c is small).
#[derive(Debug, Clone, Copy)]
struct Tail {
    alpha: f64,
    rest: f64,
}

impl Tail {
    fn one_sided(confidence: f64) -> Self {
        Tail {
            alpha: 1.0 - confidence,
            rest: confidence,
        }
    }

    fn two_sided(confidence: f64) -> Self {
        // (1 - c) / 2 directly, rather than 1 - (1 + c) / 2, so no extra rounding enters.
        Tail {
            alpha: (1.0 - confidence) / 2.0,
            rest: (1.0 + confidence) / 2.0,
        }
    }

    /// `tail > alpha`, given the tail probability and its complement.
    fn above(self, tail: f64, complement: f64) -> bool {
        if self.alpha <= 0.5 {
            tail > self.alpha
        } else {
            complement < self.rest
        }
    }

    /// `tail < alpha`, given the tail probability and its complement.
    fn below(self, tail: f64, complement: f64) -> bool {
        if self.alpha <= 0.5 {
            tail < self.alpha
        } else {
            complement > self.rest
        }
    }
}

/// Upper bound: the p with `P(X <= k | p) = alpha` (inputs already validated).
fn upper_bound(k: u64, n: u64, tail: Tail) -> f64 {
    if k == n {
        return 1.0;
    }
    // P(X <= k | p) falls from 1 to 0 on [0, 1]; the upper end of the final bracket is
    // the conservative (never too small) choice.
    bisect_unit(|p| {
        let (le, gt) = binomial_tails(k, n, p);
        tail.above(le, gt)
    })
    .1
}

/// Lower bound: the p with `P(X >= k | p) = alpha` (inputs already validated).
fn lower_bound(k: u64, n: u64, tail: Tail) -> f64 {
    if k == 0 {
        return 0.0;
    }
    // P(X >= k | p) = P(X > k - 1 | p) rises from 0 to 1; keep the lower, conservative end.
    bisect_unit(|p| {
        let (le, ge) = binomial_tails(k - 1, n, p);
        tail.below(ge, le)
    })
    .0
}

/// Bisects [0, 1] for the point where `below_root` turns from true to false, down to two
/// adjacent doubles `(lo, hi)`. Bisection needs only monotonicity, so it cannot diverge.
fn bisect_unit(below_root: impl Fn(f64) -> bool) -> (f64, f64) {
    let (mut lo, mut hi) = (0.0_f64, 1.0_f64);
    // Each step halves the bracket; ~1100 steps reach adjacent doubles from any start.
    for _ in 0..2000 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if below_root(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (lo, hi)
}

/// Returns `confidence` after checking that it is in (0, 1).
fn check_confidence(confidence: f64) -> Result<f64, StatsError> {
    // Written so that NaN fails too.
    if confidence > 0.0 && confidence < 1.0 {
        Ok(confidence)
    } else {
        Err(StatsError::InvalidConfidence(confidence))
    }
}

/// Checks `1 <= n <= MAX_N` and `k <= n`.
fn check_counts(k: u64, n: u64) -> Result<(), StatsError> {
    if n == 0 {
        return Err(StatsError::NoRuns);
    }
    check_at_most_max("n", n)?;
    check_count_le("k", k, "n", n)
}

fn check_at_most_max(name: &'static str, value: u64) -> Result<(), StatsError> {
    if value > MAX_N {
        return Err(StatsError::TooManyRuns { name, value });
    }
    Ok(())
}

fn check_count_le(
    count: &'static str,
    count_value: u64,
    total: &'static str,
    total_value: u64,
) -> Result<(), StatsError> {
    if count_value > total_value {
        return Err(StatsError::CountExceedsTotal {
            count,
            count_value,
            total,
            total_value,
        });
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Paired and two-sample tests
// ---------------------------------------------------------------------------------------------

/// Exact McNemar test on paired binary outcomes.
///
/// `b` = pairs where only A failed, `c` = pairs where only B failed. Two-sided p-value
/// `min(1, 2 P(X <= min(b, c)))` with `X ~ Binomial(b + c, 1/2)`; 1.0 when `b + c = 0`.
/// Returns NaN when `b + c` exceeds [`MAX_N`] (the signature has no error channel).
///
/// ```
/// use adaptmc::stats::mcnemar_exact;
/// // 0 vs 7 discordant pairs: 2 * 0.5^7.
/// assert!((mcnemar_exact(0, 7) - 0.015625).abs() < 1e-15);
/// assert_eq!(mcnemar_exact(0, 0), 1.0);
/// ```
pub fn mcnemar_exact(b: u64, c: u64) -> f64 {
    let Some(n) = discordant_total(b, c) else {
        return f64::NAN;
    };
    if n == 0 {
        return 1.0;
    }
    (2.0 * binomial_tails(b.min(c), n, 0.5).0).min(1.0)
}

/// One-sided exact McNemar p-value that B fails more often than A.
///
/// `P(X >= c)` with `X ~ Binomial(b + c, 1/2)`; 1.0 when `b + c = 0`.
/// Returns NaN when `b + c` exceeds [`MAX_N`].
pub fn mcnemar_exact_greater(b: u64, c: u64) -> f64 {
    let Some(n) = discordant_total(b, c) else {
        return f64::NAN;
    };
    if c == 0 {
        return 1.0;
    }
    // P(X >= c) = P(X > c - 1).
    binomial_tails(c - 1, n, 0.5).1
}

/// `b + c` when it is at most [`MAX_N`].
fn discordant_total(b: u64, c: u64) -> Option<u64> {
    b.checked_add(c).filter(|&n| n <= MAX_N)
}

/// One-sided Fisher exact test that group 2's failure rate exceeds group 1's.
///
/// `k1` failures of `n1` runs vs `k2` of `n2`, independent samples: `P(X >= k2)` with `X`
/// hypergeometric given the margins (equal to scipy's `fisher_exact([[k2, n2 - k2], [k1,
/// n1 - k1]], alternative="greater")`). Errors when `k1 > n1`, `k2 > n2` or
/// `n1 + n2 > MAX_N`; an empty group gives 1.0.
///
/// ```
/// use adaptmc::stats::fisher_exact_greater;
/// let p = fisher_exact_greater(0, 10, 3, 10).unwrap();
/// assert!((p - 0.10526315789473684).abs() < 1e-14);
/// ```
pub fn fisher_exact_greater(k1: u64, n1: u64, k2: u64, n2: u64) -> Result<f64, StatsError> {
    check_at_most_max("n1", n1)?;
    check_at_most_max("n2", n2)?;
    check_at_most_max("n1 + n2", n1 + n2)?;
    check_count_le("k1", k1, "n1", n1)?;
    check_count_le("k2", k2, "n2", n2)?;
    Ok(hypergeometric_upper_tail(k2, n1 + n2, k1 + k2, n2))
}

// ---------------------------------------------------------------------------------------------
// Quantiles
// ---------------------------------------------------------------------------------------------

/// Quantile of the finite values, interpolating linearly between order statistics
/// ("type 7": numpy's and R's default).
///
/// NaN and ±∞ are ignored. `None` when no finite value is left or `q` is not in [0, 1].
/// The slice need not be sorted.
///
/// ```
/// use adaptmc::stats::quantile;
/// assert_eq!(quantile(&[3.0, f64::NAN, 1.0, 2.0], 0.5), Some(2.0));
/// assert_eq!(quantile(&[1.0, 2.0], 0.25), Some(1.25));
/// assert_eq!(quantile(&[f64::NAN], 0.5), None);
/// ```
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    quantile_ranked(&sorted_finite(values), q)
}

/// Several [`quantile`]s of the same values, sorting once; one entry per `q`, in order.
pub fn quantiles(values: &[f64], qs: &[f64]) -> Vec<Option<f64>> {
    let sorted = sorted_finite(values);
    qs.iter().map(|&q| quantile_ranked(&sorted, q)).collect()
}

/// The end of a metric's range where its bad values lie: the high end for errors, the low
/// end for margins.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Worst {
    High,
    Low,
}

/// Every value sorted ascending, ±∞ in place and NaN (a value that could not be computed)
/// at the `worst` end: for the `*_ranked` quantile and bounds, which count every value.
///
/// ```
/// use adaptmc::stats::{Worst, quantile_ranked, ranked};
/// let v = ranked(&[2.0, f64::NAN, f64::INFINITY, 1.0], Worst::Low);
/// assert!(v[0].is_nan());
/// assert_eq!(&v[1..], &[1.0, 2.0, f64::INFINITY]);
/// assert_eq!(quantile_ranked(&v, 1.0), Some(f64::INFINITY));
/// ```
pub fn ranked(values: &[f64], worst: Worst) -> Vec<f64> {
    use std::cmp::Ordering;
    let nan_first = worst == Worst::Low;
    let mut sorted = values.to_vec();
    sorted.sort_unstable_by(|a, b| match (a.is_nan(), b.is_nan()) {
        (true, true) => Ordering::Equal,
        (true, false) if nan_first => Ordering::Less,
        (true, false) => Ordering::Greater,
        (false, true) if nan_first => Ordering::Greater,
        (false, true) => Ordering::Less,
        (false, false) => a.total_cmp(b),
    });
    sorted
}

/// Type-7 quantile of values sorted by [`ranked`] (or finite and sorted): NaN where it
/// falls on or next to a NaN, ±∞ where it falls next to one. `None` when there are no values
/// or `q` is not in [0, 1].
pub fn quantile_ranked(sorted: &[f64], q: f64) -> Option<f64> {
    if sorted.is_empty() || !(0.0..=1.0).contains(&q) {
        return None;
    }
    let last = sorted.len() - 1;
    let h = last as f64 * q;
    let i = (h.floor() as usize).min(last);
    let t = h - i as f64;
    let (a, b) = (sorted[i], sorted[(i + 1).min(last)]);
    if a.is_nan() || (t > 0.0 && b.is_nan()) {
        return Some(f64::NAN);
    }
    // -∞ and +∞ as neighbours give NaN: no meaningful answer then.
    let value = lerp(a, b, t);
    (!value.is_nan()).then_some(value)
}

/// Median of the paired differences `a[i] - b[i]` over the pairs where both are finite.
///
/// `None` when no such pair exists, or when the slices differ in length (they are not
/// paired then, and silently truncating would hide the mistake).
pub fn median_paired_difference(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() {
        return None;
    }
    let mut diffs: Vec<f64> = a
        .iter()
        .zip(b)
        .filter(|(x, y)| x.is_finite() && y.is_finite())
        .map(|(x, y)| x - y)
        .collect();
    // A difference of huge finite values can overflow to ±∞; it still sorts correctly.
    diffs.sort_unstable_by(f64::total_cmp);
    quantile_ranked(&diffs, 0.5)
}

/// Distribution-free lower confidence bound for the q-quantile of the distribution the values
/// were drawn from: the largest order statistic X_(k) with P(X_(k) <= ξ_q) =
/// P(Binomial(n, q) >= k) >= confidence. `None` when even the smallest value is not a bound at
/// that confidence (too few values), or the arguments are out of range.
///
/// ```
/// // The smallest of 45 values bounds the 5 % quantile from below at 90 %: 1 - 0.95^45 > 0.9.
/// let values: Vec<f64> = (1..=45).map(f64::from).collect();
/// assert_eq!(adaptmc::stats::quantile_lower_bound(&values, 0.05, 0.9), Some(1.0));
/// assert_eq!(adaptmc::stats::quantile_lower_bound(&values[..40], 0.05, 0.9), None);
/// ```
pub fn quantile_lower_bound(values: &[f64], q: f64, confidence: f64) -> Option<f64> {
    quantile_lower_bound_ranked(&sorted_finite(values), q, confidence)
}

/// [`quantile_lower_bound`] of values sorted by [`ranked`], every one counted.
pub fn quantile_lower_bound_ranked(v: &[f64], q: f64, confidence: f64) -> Option<f64> {
    let n = v.len() as u64;
    if n == 0 || n > MAX_N || !(0.0..=1.0).contains(&q) || !(confidence > 0.0 && confidence < 1.0) {
        return None;
    }
    // P(B >= k) = 1 - P(B <= k - 1) falls as k grows: take the last k that still holds.
    let mut best = None;
    for k in 1..=n {
        if binomial_tails(k - 1, n, q).1 >= confidence {
            best = Some(k);
        } else {
            break;
        }
    }
    best.map(|k| v[(k - 1) as usize])
}

/// Distribution-free upper confidence bound for the q-quantile: the smallest order statistic
/// X_(j) with P(ξ_q <= X_(j)) = P(Binomial(n, q) <= j - 1) >= confidence; `None` when even the
/// largest value is not a bound at that confidence.
pub fn quantile_upper_bound(values: &[f64], q: f64, confidence: f64) -> Option<f64> {
    quantile_upper_bound_ranked(&sorted_finite(values), q, confidence)
}

/// [`quantile_upper_bound`] of values sorted by [`ranked`], every one counted.
pub fn quantile_upper_bound_ranked(v: &[f64], q: f64, confidence: f64) -> Option<f64> {
    let n = v.len() as u64;
    if n == 0 || n > MAX_N || !(0.0..=1.0).contains(&q) || !(confidence > 0.0 && confidence < 1.0) {
        return None;
    }
    (1..=n)
        .find(|&j| binomial_tails(j - 1, n, q).0 >= confidence)
        .map(|j| v[(j - 1) as usize])
}

/// Runs that would decide a quantile rule at `confidence` if the share of values on the
/// passing side of its limit stayed what it is now (`passing` of `n`): the least N >= n at
/// which the order-statistic bounds put the q-quantile on one side of the limit. For a `max`
/// limit `passing` counts the values at or below it, for a `min` limit those below it (then
/// "passing" is the failing side, and the answer is the same). `None` when the share is so
/// close to q that no N up to 10^8 decides.
///
/// With m = ⌊N · passing / n⌋ values on that side, the upper bound is at or below the limit
/// when P(Binomial(N, q) <= m - 1) >= confidence, and the lower bound beyond it when
/// P(Binomial(N, q) > m) >= confidence.
///
/// ```
/// // 95 of 100 values under the limit: the 0.9-quantile is under it, but 100 runs do not show
/// // it at 99 %; a few hundred more would.
/// let n = adaptmc::stats::quantile_runs_needed(100, 95, 0.9, 0.99).unwrap();
/// assert!(n > 100 && n < 1000, "{n}");
/// ```
pub fn quantile_runs_needed(n: u64, passing: u64, q: f64, confidence: f64) -> Option<u64> {
    const MOST: u64 = 100_000_000;
    if n == 0 || passing > n || !(q > 0.0 && q < 1.0) || !(confidence > 0.0 && confidence < 1.0) {
        return None;
    }
    let decides = |big: u64| {
        let m = (u128::from(big) * u128::from(passing) / u128::from(n)) as u64;
        let below = m >= 1 && binomial_tails(m - 1, big, q).0 >= confidence;
        below || binomial_tails(m, big, q).1 >= confidence
    };
    if decides(n) {
        return Some(n);
    }
    let (mut lo, mut hi) = (n, n);
    while !decides(hi) {
        if hi >= MOST {
            return None;
        }
        lo = hi;
        hi = hi.saturating_mul(2).min(MOST);
    }
    // lo does not decide, hi does (the share rounds, so this is the least up to a few runs).
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if decides(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}

/// The finite values, sorted ascending.
fn sorted_finite(values: &[f64]) -> Vec<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    sorted.sort_unstable_by(f64::total_cmp);
    sorted
}

/// Linear interpolation from `a` to `b` (`a <= b`) at `t` in [0, 1).
///
/// `a + (b - a) t` is monotone in `t` under rounding, and the clamp keeps it inside
/// `[a, b]`, so quantiles never decrease as `q` grows.
fn lerp(a: f64, b: f64, t: f64) -> f64 {
    if t == 0.0 || a == b {
        return a;
    }
    let d = b - a;
    let v = if d.is_finite() {
        a + d * t
    } else {
        // The difference overflowed (or an end is infinite): this form cannot overflow
        // for finite ends.
        a * (1.0 - t) + b * t
    };
    // NaN (only from -inf and +inf ends) passes through; the caller rejects it.
    if v < a {
        a
    } else if v > b {
        b
    } else {
        v
    }
}

// ---------------------------------------------------------------------------------------------
// Exact distribution tails
// ---------------------------------------------------------------------------------------------

/// `P(X <= k)` for `X ~ Binomial(n, p)`, `n <= MAX_N`: the chance that a fixed plan of `n`
/// runs at a true failure rate `p` sees at most `k` failures.
pub fn binomial_cdf(k: u64, n: u64, p: f64) -> f64 {
    binomial_tails(k, n, p).0
}

/// `(P(X <= k), P(X > k))` for `X ~ Binomial(n, p)`, `n <= MAX_N`, each to full relative
/// precision (the smaller of the two is summed, not taken as 1 minus the other).
pub fn binomial_tails(k: u64, n: u64, p: f64) -> (f64, f64) {
    if k >= n || p <= 0.0 {
        return (1.0, 0.0);
    }
    if p >= 1.0 {
        return (0.0, 1.0);
    }
    let q = 1.0 - p;
    let (k, n) = (k as f64, n as f64);
    complementary_tails(
        k < n * p,
        || binomial_sum_down(k, n, p, q),
        || binomial_sum_up(k + 1.0, n, p, q),
    )
}

/// `P(X <= k)`, summed from k down (short when k is below the mean).
fn binomial_sum_down(k: f64, n: f64, p: f64, q: f64) -> f64 {
    // pmf(j - 1) / pmf(j) = j q / ((n - j + 1) p)
    let ratio = |i: u64| {
        let j = k - i as f64;
        (j * q) / ((n - j + 1.0) * p)
    };
    let sum = relative_tail_sum(k as u64, ratio);
    (ln_binomial_pmf(k, n, p, q) + sum.ln()).exp().min(1.0)
}

/// `P(X >= m)`, summed from m up (short when m is above the mean).
fn binomial_sum_up(m: f64, n: f64, p: f64, q: f64) -> f64 {
    // pmf(j + 1) / pmf(j) = (n - j) p / ((j + 1) q)
    let ratio = |i: u64| {
        let j = m + i as f64;
        ((n - j) * p) / ((j + 1.0) * q)
    };
    let sum = relative_tail_sum((n - m) as u64, ratio);
    (ln_binomial_pmf(m, n, p, q) + sum.ln()).exp().min(1.0)
}

/// `P(X >= x)` for `X` hypergeometric: `draws` taken from `total` items of which `marked`
/// are marked. Requires `x <= draws <= total` and `x <= marked <= total`.
fn hypergeometric_upper_tail(x: u64, total: u64, marked: u64, draws: u64) -> f64 {
    // Smallest possible X: the draws that cannot all be unmarked.
    let x_min = (marked + draws).saturating_sub(total);
    if x <= x_min {
        return 1.0;
    }
    let (nf, kf, mf, xf) = (total as f64, marked as f64, draws as f64, x as f64);
    // N - K - m + j: unmarked items left after drawing j marked ones; > 0 above x_min.
    let unmarked_left = |j: f64| nf - kf - mf + j;
    // P(X <= x - 1), summed from x - 1 down, with
    // pmf(j - 1) / pmf(j) = j (N - K - m + j) / ((K - j + 1)(m - j + 1)).
    let le = || {
        let top = xf - 1.0;
        let ratio = |i: u64| {
            let j = top - i as f64;
            (j * unmarked_left(j)) / ((kf - j + 1.0) * (mf - j + 1.0))
        };
        let sum = relative_tail_sum(x - 1 - x_min, ratio);
        (ln_hypergeometric_pmf(top, nf, kf, mf) + sum.ln())
            .exp()
            .min(1.0)
    };
    // P(X >= x), summed from x up, with
    // pmf(j + 1) / pmf(j) = (K - j)(m - j) / ((j + 1)(N - K - m + j + 1)).
    let ge = || {
        let ratio = |i: u64| {
            let j = xf + i as f64;
            ((kf - j) * (mf - j)) / ((j + 1.0) * unmarked_left(j + 1.0))
        };
        let sum = relative_tail_sum(marked.min(draws) - x, ratio);
        (ln_hypergeometric_pmf(xf, nf, kf, mf) + sum.ln())
            .exp()
            .min(1.0)
    };
    // Exact mode floor((m + 1)(K + 1) / (N + 2)); u128 cannot overflow for u64 inputs.
    let mode = (u128::from(draws) + 1) * (u128::from(marked) + 1) / (u128::from(total) + 2);
    complementary_tails(u128::from(x) < mode, le, ge).1
}

/// `(P(X <= k), P(X > k))` from the two partial sums `le` and `gt`.
///
/// Only the smaller tail is summed directly, so it keeps full relative precision (a tiny
/// p-value is never `1 - (1 - p)`); the larger is its complement. `lower_first` guesses
/// which is smaller (k below the centre); a wrong guess shows as a sum above 1/2, and the
/// other side is summed instead. The guess is only wrong when k is within about one of the
/// median, where both sums are short.
fn complementary_tails(
    lower_first: bool,
    le: impl Fn() -> f64,
    gt: impl Fn() -> f64,
) -> (f64, f64) {
    let from_le = |l: f64| (l, 1.0 - l);
    let from_gt = |g: f64| (1.0 - g, g);
    if lower_first {
        let l = le();
        if l <= 0.5 { from_le(l) } else { from_gt(gt()) }
    } else {
        let g = gt();
        if g <= 0.5 { from_gt(g) } else { from_le(le()) }
    }
}

/// `Σ t_i / t_0` over at most `steps` further terms, where `t_{i+1} = t_i * ratio(i)`.
///
/// The binomial and hypergeometric pmfs are log-concave, so along either walk the ratios never
/// increase; once `r < 1`, the rest is at most `t r / (1 - r)` and the loop stops when that
/// is below [`SUM_EPS`] of the sum. Working relative to `t_0` avoids underflow.
fn relative_tail_sum(steps: u64, ratio: impl Fn(u64) -> f64) -> f64 {
    let (mut term, mut sum) = (1.0_f64, 1.0_f64);
    for i in 0..steps {
        let r = ratio(i);
        term *= r;
        sum += term;
        if r < 1.0 && term * r <= SUM_EPS * sum * (1.0 - r) {
            break;
        }
    }
    sum
}

/// ln P(X = x) for `X ~ Binomial(n, p)`, `q = 1 - p`, integer-valued `0 <= x <= n`.
///
/// Loader's saddle-point form (as in R's `dbinom_raw`): no large ln-gamma values cancel,
/// so the result keeps full relative precision for any n.
fn ln_binomial_pmf(x: f64, n: f64, p: f64, q: f64) -> f64 {
    if p == 0.0 {
        return if x == 0.0 { 0.0 } else { f64::NEG_INFINITY };
    }
    if q == 0.0 {
        return if x == n { 0.0 } else { f64::NEG_INFINITY };
    }
    if x == 0.0 {
        return if p < 0.1 {
            -bd0(n, n * q) - n * p
        } else {
            n * q.ln()
        };
    }
    if x == n {
        return if q < 0.1 {
            -bd0(n, n * p) - n * q
        } else {
            n * p.ln()
        };
    }
    let lc = stirlerr(n) - stirlerr(x) - stirlerr(n - x) - bd0(x, n * p) - bd0(n - x, n * q);
    let lf = LN_2PI + x.ln() + (-x / n).ln_1p();
    lc - 0.5 * lf
}

/// ln P(X = x) for the hypergeometric of [`hypergeometric_upper_tail`], as a ratio of three
/// binomial probabilities at `p = draws / total` (R's `dhyper`), each precise.
fn ln_hypergeometric_pmf(x: f64, total: f64, marked: f64, draws: f64) -> f64 {
    let p = draws / total;
    let q = (total - draws) / total;
    ln_binomial_pmf(x, marked, p, q) + ln_binomial_pmf(draws - x, total - marked, p, q)
        - ln_binomial_pmf(draws, total, p, q)
}

/// `ln(n!) - ln(√(2πn) (n/e)^n)` for integer-valued `n >= 0` (Loader 2000).
fn stirlerr(n: f64) -> f64 {
    // Exact values for n = 0..=15 (computed with mpmath at 40 digits); stirlerr(0) = 0 by
    // convention, it only appears where x = 0 or x = n, which callers handle separately.
    const TABLE: [f64; 16] = [
        0.0,
        0.081_061_466_795_327_26,
        0.041_340_695_955_409_3,
        0.027_677_925_684_998_34,
        0.020_790_672_103_765_093,
        0.016_644_691_189_821_193,
        0.013_876_128_823_070_748,
        0.011_896_709_945_891_77,
        0.010_411_265_261_972_096,
        0.009_255_462_182_712_733,
        0.008_330_563_433_362_87,
        0.007_573_675_487_951_841,
        0.006_942_840_107_209_53,
        0.006_408_994_188_004_207,
        0.005_951_370_112_758_847_5,
        0.005_554_733_551_962_801,
    ];
    // Stirling series coefficients 1/12, 1/360, 1/1260, 1/1680, 1/1188.
    const S0: f64 = 1.0 / 12.0;
    const S1: f64 = 1.0 / 360.0;
    const S2: f64 = 1.0 / 1260.0;
    const S3: f64 = 1.0 / 1680.0;
    const S4: f64 = 1.0 / 1188.0;
    if n <= 15.0 {
        return TABLE[n as usize];
    }
    let nn = n * n;
    // Fewer terms suffice as n grows; the cut-offs are Loader's.
    if n > 500.0 {
        (S0 - S1 / nn) / n
    } else if n > 80.0 {
        (S0 - (S1 - S2 / nn) / nn) / n
    } else if n > 35.0 {
        (S0 - (S1 - (S2 - S3 / nn) / nn) / nn) / n
    } else {
        (S0 - (S1 - (S2 - (S3 - S4 / nn) / nn) / nn) / nn) / n
    }
}

/// Deviance term `x ln(x / np) + np - x`, computed without cancellation when x ≈ np
/// (Loader 2000).
fn bd0(x: f64, np: f64) -> f64 {
    if x == 0.0 {
        return np;
    }
    if (x - np).abs() < 0.1 * (x + np) {
        // Series in v = (x - np) / (x + np); |v| < 0.1, so each term shrinks 100-fold.
        let v = (x - np) / (x + np);
        let v2 = v * v;
        let mut s = (x - np) * v;
        let mut ej = 2.0 * x * v;
        for j in 1..100 {
            ej *= v2;
            let s1 = s + ej / f64::from(2 * j + 1);
            if s1 == s {
                break;
            }
            s = s1;
        }
        return s;
    }
    x * (x / np).ln() + np - x
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use statrs::function::gamma::ln_gamma;

    /// Asserts `|actual - expected| <= rel * |expected|` (plus a 1e-300 floor for zero).
    fn assert_rel(actual: f64, expected: f64, rel: f64) {
        let err = (actual - expected).abs();
        assert!(
            err <= rel * expected.abs() + 1e-300,
            "actual {actual:e}, expected {expected:e}, relative error {:e}",
            err / expected.abs()
        );
    }

    /// P(X <= k) for X ~ Binomial(n, p) by plain summation of ln-gamma terms: a code path
    /// independent of the module's (fine for the small n used here).
    fn direct_binomial_cdf(k: u64, n: u64, p: f64) -> f64 {
        let ln_choose = |j: u64| {
            ln_gamma(n as f64 + 1.0) - ln_gamma(j as f64 + 1.0) - ln_gamma((n - j) as f64 + 1.0)
        };
        (0..=k)
            .map(|j| (ln_choose(j) + j as f64 * p.ln() + (n - j) as f64 * (-p).ln_1p()).exp())
            .sum()
    }

    // --- Clopper–Pearson: closed forms -----------------------------------------------------

    #[test]
    fn two_sided_zero_of_230_matches_closed_form_and_scipy() {
        let (lo, hi) = clopper_pearson(0, 230, 0.95).unwrap();
        assert_eq!(lo, 0.0);
        assert_rel(hi, 1.0 - 0.025_f64.powf(1.0 / 230.0), 1e-13);
        // scipy.stats.beta.isf(0.025, 1, 230) (scripts/reference-values.py)
        assert_rel(hi, 0.015910672747766797, 1e-13);
    }

    #[test]
    fn two_sided_50_of_50_matches_closed_form_and_scipy() {
        let (lo, hi) = clopper_pearson(50, 50, 0.95).unwrap();
        assert_eq!(hi, 1.0);
        assert_rel(lo, 0.025_f64.powf(1.0 / 50.0), 1e-14);
        // scipy.stats.beta.ppf(0.025, 50, 1) (scripts/reference-values.py)
        assert_rel(lo, 0.9288782635358024, 1e-14);
    }

    #[test]
    fn one_sided_closed_forms_for_k_zero_and_k_n() {
        for n in [1_u64, 2, 10, 230, 1000, 123_457, 10_000_000] {
            for c in [0.5, 0.9, 0.95, 0.999_999] {
                let alpha: f64 = 1.0 - c;
                // 1 - alpha^(1/n), written with expm1 to stay precise for large n.
                let upper = -(alpha.ln() / n as f64).exp_m1();
                assert_rel(clopper_pearson_upper(0, n, c).unwrap(), upper, 1e-13);
                let lower = alpha.powf(1.0 / n as f64);
                assert_rel(clopper_pearson_lower(n, n, c).unwrap(), lower, 1e-14);
                assert_eq!(clopper_pearson_upper(n, n, c).unwrap(), 1.0);
                assert_eq!(clopper_pearson_lower(0, n, c).unwrap(), 0.0);
            }
        }
    }

    #[test]
    fn two_sided_closed_forms_for_large_n() {
        let n = 10_000_000_u64;
        let (lo0, hi0) = clopper_pearson(0, n, 0.95).unwrap();
        assert_eq!(lo0, 0.0);
        assert_rel(hi0, -(0.025_f64.ln() / n as f64).exp_m1(), 1e-13);
        let (lon, hin) = clopper_pearson(n, n, 0.95).unwrap();
        assert_eq!(hin, 1.0);
        assert_rel(lon, 0.025_f64.powf(1.0 / n as f64), 1e-15);
    }

    // --- Clopper–Pearson: scipy references (scripts/reference-values.py) --------------------

    #[test]
    fn one_sided_bounds_match_scipy() {
        // (k, n, c, upper, lower): scipy beta.ppf(c, k+1, n-k) (1 at k = n) and
        // beta.isf(c, k, n-k+1) (0 at k = 0), section "one_sided_bounds_match_scipy"; mpmath's
        // exact bounds agree with all of them to 3e-15. From one run to k = n, at confidences
        // from 1e-6 (which must not lose digits to 1 - c) to 0.999999, up to n = 10^6.
        let cases = [
            (0, 1, 0.9, 0.9, 0.0),
            (1, 1, 0.9, 1.0, 0.09999999999999998),
            (0, 20, 0.95, 0.13910834066826516, 0.0),
            (20, 20, 0.95, 1.0, 0.8608916593317348),
            (2, 5, 0.99, 0.8943601564492256, 0.032682112200602895),
            (7, 20, 0.8, 0.46921520414499973, 0.24541119892706992),
            (0, 230, 0.9, 0.009961293887814408, 0.0),
            (1, 388, 0.9, 0.009987794088529059, 0.0002715108550222784),
            (3, 1000, 0.95, 0.007735244718479458, 0.0008181753982218005),
            (50, 100, 0.999999, 0.7286203462145889, 0.27137965378541107),
            (5, 10, 1e-6, 0.042031429192319045, 0.9579685708076809),
            (3, 1000, 0.1, 0.0017458663256801701, 0.005313485364031083),
            (
                1000,
                100_000,
                0.95,
                0.010533200900636332,
                0.009487997257358383,
            ),
            (
                12,
                1_000_000,
                0.9,
                1.778153423304432e-5,
                7.829354438393705e-6,
            ),
        ];
        for (k, n, c, upper, lower) in cases {
            let (u, l) = (
                clopper_pearson_upper(k, n, c).unwrap(),
                clopper_pearson_lower(k, n, c).unwrap(),
            );
            assert_rel(u, upper, 1e-12);
            assert_rel(l, lower, 1e-12);
            // The ends are exact, not merely close.
            assert_eq!(k == n, u == 1.0, "({k}, {n}, {c})");
            assert_eq!(k == 0, l == 0.0, "({k}, {n}, {c})");
        }
    }

    #[test]
    fn two_sided_bounds_match_scipy() {
        // (k, n, c, lower, upper): scipy beta.ppf((1-c)/2, k, n-k+1) and
        // beta.isf((1-c)/2, k+1, n-k), section "two_sided_bounds_match_scipy". For the upper end of
        // 3 of 10^7 scipy gives 8.767270541303173e-07, 3e-11 off mpmath's exact bound, which is
        // what this holds; the rest agree with mpmath to 8e-16.
        let cases = [
            (0, 230, 0.95, 0.0, 0.015910672747766797),
            (50, 50, 0.95, 0.9288782635358024, 1.0),
            (3, 1000, 0.95, 0.0006190999316495715, 0.008742023238478303),
            (17, 40, 0.99, 0.2307905498287123, 0.6373783434032138),
            (
                3,
                10_000_000,
                0.95,
                6.186721656250596e-8,
                8.767270541579749e-7,
            ),
            (
                5_000_000,
                10_000_000,
                0.95,
                0.4996900525213711,
                0.5003099474786289,
            ),
        ];
        for (k, n, c, lower, upper) in cases {
            let (lo, hi) = clopper_pearson(k, n, c).unwrap();
            assert_rel(lo, lower, 1e-12);
            assert_rel(hi, upper, 1e-12);
        }
    }

    #[test]
    fn two_sided_3_of_1000_solves_the_defining_equations() {
        let (lo, hi) = clopper_pearson(3, 1000, 0.95).unwrap();
        // Upper: P(X <= 3 | hi) = 0.025. Lower: P(X >= 3 | lo) = 0.025.
        assert!((direct_binomial_cdf(3, 1000, hi) - 0.025).abs() < 1e-12);
        assert!((1.0 - direct_binomial_cdf(2, 1000, lo) - 0.025).abs() < 1e-12);
    }

    #[test]
    fn low_confidence_zero_failures_matches_closed_form() {
        // k = 0: 1 - (1 - c)^(1/n) = -expm1(ln1p(-c) / n).
        let closed = -((-0.01_f64).ln_1p() / 50.0).exp_m1();
        assert_rel(clopper_pearson_upper(0, 50, 0.01).unwrap(), closed, 1e-13);
    }

    #[test]
    fn one_of_388_solves_the_defining_equation() {
        let u = clopper_pearson_upper(1, 388, 0.9).unwrap();
        assert!((direct_binomial_cdf(1, 388, u) - 0.1).abs() < 1e-13);
    }

    // --- runs_needed ------------------------------------------------------------------------

    #[test]
    fn runs_needed_cited_cases() {
        for (rate, c, f, expected) in [(0.01, 0.9, 0, 230_u64), (0.01, 0.9, 1, 388)] {
            let n = runs_needed(rate, c, f).unwrap();
            assert_eq!(n, expected);
            // n runs suffice and n - 1 do not, checked on the bound itself.
            assert!(clopper_pearson_upper(f, n, c).unwrap() < rate);
            assert!(clopper_pearson_upper(f, n - 1, c).unwrap() >= rate);
        }
    }

    #[test]
    fn runs_needed_zero_failures_matches_closed_form() {
        // Smallest n with (1 - r)^n < 1 - c.
        for (rate, c) in [(0.01_f64, 0.9), (1e-3, 0.95), (1e-6, 0.9), (1e-6, 0.999)] {
            let alpha: f64 = 1.0 - c;
            let expected = (alpha.ln() / (-rate).ln_1p()).floor() as u64 + 1;
            assert_eq!(
                runs_needed(rate, c, 0).unwrap(),
                expected,
                "rate {rate}, c {c}"
            );
        }
    }

    #[test]
    fn runs_needed_matches_scipy_search() {
        // (max_rate, c, allowed failures, n): the smallest n with binom.cdf(f, n, max_rate)
        // < 1 - c, by scipy, section "runs_needed_matches_scipy_search". The script checks the answer
        // on mpmath's exact CDF at n - 1 and n, which is at least 5e-8 relative from 1 - c
        // on either side, far beyond rounding.
        let cases = [
            (0.01, 0.9, 0, 230),
            (0.01, 0.9, 1, 388),
            (0.05, 0.95, 0, 59),
            (0.1, 0.5, 0, 7),
            (0.5, 0.999999, 0, 20),
            (0.3, 0.9, 5, 29),
            (0.001, 0.99, 10, 20_140),
            (1e-6, 0.9, 0, 2_302_584),
            (1e-6, 0.95, 3, 7_753_655),
        ];
        for (rate, c, f, n) in cases {
            assert_eq!(runs_needed(rate, c, f).unwrap(), n, "({rate}, {c}, {f})");
        }
    }
    #[test]
    fn runs_needed_rejects_bad_input() {
        assert_eq!(
            runs_needed(0.0, 0.9, 0),
            Err(StatsError::InvalidMaxRate(0.0))
        );
        assert!(runs_needed(f64::NAN, 0.9, 0).is_err());
        assert!(runs_needed(1.0, 0.9, 0).is_err());
        assert!(runs_needed(0.01, 1.0, 0).is_err());
        assert!(matches!(
            runs_needed(1e-15, 0.9, 0),
            Err(StatsError::RunsNeededTooLarge { .. })
        ));
        assert!(runs_needed(0.01, 0.9, u64::MAX).is_err());
    }

    // --- errors -------------------------------------------------------------------------------

    #[test]
    fn invalid_input_is_an_error_with_a_clear_message() {
        let msg = |r: Result<(f64, f64), StatsError>| r.unwrap_err().to_string();
        assert_eq!(
            msg(clopper_pearson(1, 10, 1.5)),
            "confidence must be in (0, 1), got 1.5"
        );
        assert_eq!(
            msg(clopper_pearson(1, 10, f64::NAN)),
            "confidence must be in (0, 1), got NaN"
        );
        assert!(clopper_pearson(1, 10, 0.0).is_err());
        assert!(clopper_pearson(1, 10, 1.0).is_err());
        assert_eq!(
            msg(clopper_pearson(11, 10, 0.95)),
            "k must be in [0, n] = [0, 10], got 11"
        );
        assert_eq!(
            msg(clopper_pearson(0, 0, 0.95)),
            "n must be at least 1, got 0"
        );
        assert_eq!(
            msg(clopper_pearson(0, MAX_N + 1, 0.95)),
            "n must be at most 2^40 = 1099511627776, got 1099511627777"
        );
        assert!(clopper_pearson_upper(5, 4, 0.9).is_err());
        assert!(clopper_pearson_lower(0, 0, 0.9).is_err());
        assert_eq!(
            fisher_exact_greater(3, 2, 0, 5).unwrap_err().to_string(),
            "k1 must be in [0, n1] = [0, 2], got 3"
        );
        assert!(fisher_exact_greater(0, 2, 6, 5).is_err());
        assert!(fisher_exact_greater(0, MAX_N, 0, 1).is_err());
        assert!(fisher_exact_greater(0, u64::MAX, 0, u64::MAX).is_err());
    }

    // --- McNemar and Fisher -----------------------------------------------------------------

    #[test]
    fn mcnemar_matches_scipy_binomtest() {
        // (b, c, binomtest(c, b+c, 0.5).pvalue, binomtest(c, b+c, 0.5,
        // alternative='greater').pvalue), section "mcnemar_matches_scipy_binomtest": no
        // discordant pair on one side, ties, a p-value near the smallest normal f64, and
        // 10^7 pairs. At 10^7 scipy is 4.3e-13 off mpmath's exact sum, which this holds; the
        // rest agree with it to 8e-15.
        let cases = [
            (0, 1, 1.0, 0.5),
            (1, 0, 1.0, 1.0),
            (1, 1, 1.0, 0.75),
            (3, 0, 0.25, 1.0),
            (0, 7, 0.015625, 0.0078125),
            (10, 2, 0.03857421875, 0.996826171875),
            (2, 10, 0.03857421875, 0.019287109375),
            (5, 5, 1.0, 0.623046875),
            (40, 80, 0.00033040001839131815, 0.00016520000919565908),
            (0, 1000, 1.8665272370064378e-301, 9.332636185032189e-302),
            (1000, 1100, 0.03072070786424249, 0.015360353932121245),
            (
                5_000_000,
                5_005_000,
                0.11400898316404008,
                0.05700449158202004,
            ),
        ];
        for (b, c, two_sided, greater) in cases {
            assert_rel(mcnemar_exact(b, c), two_sided, 1e-12);
            assert_rel(mcnemar_exact_greater(b, c), greater, 1e-12);
        }
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        assert_eq!(mcnemar_exact_greater(0, 0), 1.0);
        assert!(mcnemar_exact(u64::MAX, 1).is_nan());
        assert!(mcnemar_exact_greater(MAX_N, 1).is_nan());
    }

    #[test]
    fn fisher_matches_scipy() {
        // (k1, n1, k2, n2, p): scipy fisher_exact([[k2, n2-k2], [k1, n1-k1]],
        // alternative='greater').pvalue, the alternative that group 2 (the first row) fails
        // more often, section "fisher_matches_scipy". The script checks that scipy gives the
        // same p for the rows swapped and alternative='less', and compares each with the
        // exact rational tail sum: they agree to 2e-16, except the last two, where scipy is
        // off by 1.7e-11 (9.355054894495349e-4) and 7.7e-10 (1.651865651658771e-4) and this
        // holds the exact sums.
        let cases = [
            (0, 10, 0, 10, 1.0),
            (0, 1, 1, 1, 0.5),
            (0, 10, 10, 10, 5.412544112234515e-6),
            (10, 10, 0, 10, 1.0),
            (5, 5, 5, 5, 1.0),
            (0, 10, 3, 10, 0.10526315789473684),
            (3, 10, 0, 10, 1.0),
            (1, 20, 6, 20, 0.04573804573804574),
            (5, 50, 5, 50, 0.6296667731127676),
            (2, 7, 9, 12, 0.06739699928554417),
            (0, 3, 2, 5, 0.35714285714285715),
            (100, 100_000, 150, 100_000, 0.0009355054894340344),
            (40, 5_000_000, 80, 5_000_000, 0.00016518656503917292),
        ];
        for (k1, n1, k2, n2, expected) in cases {
            assert_rel(
                fisher_exact_greater(k1, n1, k2, n2).unwrap(),
                expected,
                1e-12,
            );
        }
        // An empty group: scipy's table has a zero row, and p = 1.
        assert_eq!(fisher_exact_greater(0, 0, 2, 5).unwrap(), 1.0);
        assert_eq!(fisher_exact_greater(0, 0, 0, 0).unwrap(), 1.0);
        assert_eq!(fisher_exact_greater(0, 5, 0, 0).unwrap(), 1.0);
    }

    // --- internal tails -----------------------------------------------------------------------

    #[test]
    fn binomial_tails_match_mpmath() {
        // (k, n, p, P(X <= k), P(X > k), ln P(X = k)), all from mpmath at 50 digits, section
        // "binomial_tails_match_mpmath". scipy's binom.logpmf is off by up to 2e-8 at n = 10^7
        // (ln-gamma cancellation); its binom.cdf and binom.sf agree to 5e-13.
        let cases = [
            (
                3,
                1000,
                0.005,
                0.2643224034591363,
                0.7356775965408636,
                -1.9639524330036597,
            ),
            (
                4_999_000,
                10_000_000,
                0.5,
                0.2636479281033219,
                0.7363520718966781,
                -8.484839184457222,
            ),
            (
                5_002_000,
                10_000_000,
                0.5,
                0.8971050702585479,
                0.1028949297414521,
                -9.08483914445722,
            ),
            (
                10,
                10_000_000,
                1e-7,
                0.9999999899522792,
                1.0047720755805242e-8,
                -16.104416123076895,
            ),
            (
                0,
                10_000_000,
                3e-7,
                0.049787045963683746,
                0.9502129540363162,
                -3.00000045000009,
            ),
            (
                900,
                1000,
                0.99,
                8.274776878914571e-65,
                1.0,
                -147.6490334336958,
            ),
            (
                30,
                1000,
                0.001,
                1.0,
                2.9734382463888916e-35,
                -76.06806338581588,
            ),
        ];
        for (k, n, p, cdf, sf, logpmf) in cases {
            let (le, gt) = binomial_tails(k, n, p);
            assert_rel(le, cdf, 1e-12);
            assert_rel(gt, sf, 1e-12);
            let lp = ln_binomial_pmf(k as f64, n as f64, p, 1.0 - p);
            assert!(
                (lp - logpmf).abs() < 1e-13 * logpmf.abs().max(1.0),
                "{lp} vs {logpmf}"
            );
        }
    }

    // --- quantiles ----------------------------------------------------------------------------

    #[test]
    fn quantile_matches_numpy_type_7() {
        let x = [3.0, 1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0];
        // numpy.quantile(x, q) (method='linear', the default), section
        // "quantile_matches_numpy_type_7" of scripts/reference-values.py, as are the values
        // below.
        let expected = [
            (0.0, 1.0),
            (0.1, 1.0),
            (0.25, 1.75),
            (0.5, 3.5),
            (0.75, 5.25),
            (0.9, 6.8999999999999995),
            (0.99, 8.79),
            (1.0, 9.0),
        ];
        for (q, v) in expected {
            assert_rel(quantile(&x, q).unwrap(), v, 1e-14);
        }
        let qs: Vec<f64> = expected.iter().map(|e| e.0).collect();
        let all = quantiles(&x, &qs);
        for ((_, v), got) in expected.iter().zip(all) {
            assert_rel(got.unwrap(), *v, 1e-14);
        }
        // 1000 values (exact in binary) in a scrambled order, with the extreme quantiles.
        let big: Vec<f64> = (0..1000)
            .map(|i| f64::from((i * 7919) % 1009) / 8.0 - 50.0)
            .collect();
        for (q, v) in [
            (0.0, -50.0),
            (0.001, -49.875125),
            (0.025, -46.878125),
            (0.3, -12.162500000000001),
            (0.5, 13.1875),
            (0.9, 63.3875),
            (0.975, 72.878125),
            (0.999, 75.875125),
            (1.0, 76.0),
        ] {
            assert_rel(quantile(&big, q).unwrap(), v, 1e-14);
        }
        // One and two values.
        assert_eq!(quantile(&[4.0], 0.3), Some(4.0));
        for (q, v) in [(0.25, 1.25), (0.5, 1.5), (0.999, 1.999)] {
            assert_rel(quantile(&[2.0, 1.0], q).unwrap(), v, 1e-14);
        }
    }

    #[test]
    fn quantile_ignores_nan_like_numpy_nanquantile() {
        let y = [2.5, f64::NAN, -1.0, 7.25, f64::NAN, 0.5];
        // numpy.nanquantile(y, q) (scripts/reference-values.py)
        for (q, v) in [
            (0.0, -1.0),
            (0.3, 0.34999999999999987),
            (0.5, 1.5),
            (0.95, 6.537499999999998),
            (1.0, 7.25),
        ] {
            assert_rel(quantile(&y, q).unwrap(), v, 1e-14);
        }
        // Infinities are not finite values either.
        let z = [f64::INFINITY, 1.0, f64::NEG_INFINITY, 3.0];
        assert_eq!(quantile(&z, 0.5), Some(2.0));
    }

    #[test]
    fn quantile_edge_cases() {
        assert_eq!(quantile(&[], 0.5), None);
        assert_eq!(quantile(&[f64::NAN, f64::INFINITY], 0.5), None);
        assert_eq!(quantile(&[1.0], 1.5), None);
        assert_eq!(quantile(&[1.0], -0.1), None);
        assert_eq!(quantile(&[1.0], f64::NAN), None);
        assert_eq!(quantile(&[4.0], 0.3), Some(4.0));
        assert_eq!(quantile(&[-f64::MAX, f64::MAX], 0.5), Some(0.0));
        assert_eq!(quantiles(&[1.0, 2.0], &[0.5, 2.0]), vec![Some(1.5), None]);
        assert!(quantiles(&[], &[0.5]).iter().all(Option::is_none));
    }

    #[test]
    fn median_paired_difference_matches_numpy() {
        let a = [1.0, 2.0, f64::NAN, 4.0, 10.0, 3.0];
        let b = [0.5, 2.5, 1.0, f64::NAN, 4.0, 1.0];
        // numpy.median([0.5, -0.5, 6.0, 2.0]) over the pairs where both are finite
        assert_eq!(median_paired_difference(&a, &b), Some(1.25));
        assert_eq!(median_paired_difference(&[1.0], &[f64::NAN]), None);
        assert_eq!(median_paired_difference(&[], &[]), None);
        assert_eq!(median_paired_difference(&[1.0, 2.0], &[1.0]), None);
        assert_eq!(
            median_paired_difference(&[f64::MAX, 0.0], &[-f64::MAX, 0.0]),
            Some(f64::INFINITY)
        );
    }

    // --- properties ---------------------------------------------------------------------------

    proptest! {
        #[test]
        fn bounds_bracket_the_estimate(
            (k, n) in (1_u64..100_000).prop_flat_map(|n| (0..=n, Just(n))),
            c in 0.5_f64..0.9999,
        ) {
            let est = k as f64 / n as f64;
            let (lo, hi) = clopper_pearson(k, n, c).unwrap();
            prop_assert!(0.0 <= lo && lo <= est && est <= hi && hi <= 1.0);
            let lo1 = clopper_pearson_lower(k, n, c).unwrap();
            let hi1 = clopper_pearson_upper(k, n, c).unwrap();
            prop_assert!(0.0 <= lo1 && lo1 <= est && est <= hi1 && hi1 <= 1.0);
            // The two-sided interval is wider than the one-sided bounds at the same c.
            prop_assert!(lo <= lo1 && hi1 <= hi);
        }

        #[test]
        fn two_sided_ends_are_one_sided_bounds_at_half_alpha(
            (k, n) in (1_u64..100_000).prop_flat_map(|n| (0..=n, Just(n))),
            c in 0.01_f64..0.9999,
        ) {
            let (lo, hi) = clopper_pearson(k, n, c).unwrap();
            let c1 = (1.0 + c) / 2.0;
            let lo1 = clopper_pearson_lower(k, n, c1).unwrap();
            let hi1 = clopper_pearson_upper(k, n, c1).unwrap();
            prop_assert!((lo - lo1).abs() <= 1e-12 * lo.max(1e-300), "{lo} vs {lo1}");
            prop_assert!((hi - hi1).abs() <= 1e-12 * hi, "{hi} vs {hi1}");
        }

        #[test]
        fn bounds_are_symmetric_in_failures_and_successes(
            (k, n) in (1_u64..100_000).prop_flat_map(|n| (0..=n, Just(n))),
            c in 0.01_f64..0.9999,
        ) {
            // k failures bound the rate from below exactly as n - k successes bound 1 - rate.
            let (lo, _) = clopper_pearson(k, n, c).unwrap();
            let (_, hi_mirror) = clopper_pearson(n - k, n, c).unwrap();
            prop_assert!((lo - (1.0 - hi_mirror)).abs() <= 1e-14, "{lo} vs {}", 1.0 - hi_mirror);
        }

        #[test]
        fn upper_bound_falls_as_n_grows(
            k in 0_u64..500,
            extra in 0_u64..100_000,
            c in 0.01_f64..0.9999,
        ) {
            let n = k + 1 + extra;
            let now = clopper_pearson_upper(k, n, c).unwrap();
            let next = clopper_pearson_upper(k, n + 1, c).unwrap();
            prop_assert!(next <= now, "n {n}: {next} > {now}");
            prop_assert!(next < 1.0);
        }

        #[test]
        fn runs_needed_is_minimal(
            rate in 1e-4_f64..0.3,
            c in 0.5_f64..0.999,
            f in 0_u64..6,
        ) {
            let n = runs_needed(rate, c, f).unwrap();
            prop_assert!(clopper_pearson_upper(f, n, c).unwrap() < rate);
            prop_assert!(clopper_pearson_upper(f, n - 1, c).unwrap() >= rate);
        }

        #[test]
        fn mcnemar_p_values_are_probabilities(b in 0_u64..5000, c in 0_u64..5000) {
            let two = mcnemar_exact(b, c);
            prop_assert!((0.0..=1.0).contains(&two));
            prop_assert_eq!(two, mcnemar_exact(c, b));
            let greater = mcnemar_exact_greater(b, c);
            prop_assert!((0.0..=1.0).contains(&greater));
            // The one-sided p-value in the observed direction is half the two-sided one.
            if c > b {
                prop_assert!((two - (2.0 * greater).min(1.0)).abs() <= 1e-12);
            }
        }

        #[test]
        fn binomial_tails_match_direct_sum_on_small_n(
            (k, n) in (1_u64..300).prop_flat_map(|n| (0..n, Just(n))),
            p in 0.0001_f64..0.9999,
        ) {
            let (le, gt) = binomial_tails(k, n, p);
            let direct = direct_binomial_cdf(k, n, p);
            prop_assert!((le - direct).abs() <= 1e-12, "{le} vs {direct}");
            prop_assert!((gt - (1.0 - direct)).abs() <= 1e-12);
        }

        #[test]
        fn fisher_matches_direct_sum_on_small_tables(
            (k1, n1) in (0_u64..60).prop_flat_map(|n| (0..=n, Just(n))),
            (k2, n2) in (0_u64..60).prop_flat_map(|n| (0..=n, Just(n))),
        ) {
            // Hypergeometric tail summed from ln-gamma terms (a separate code path).
            let (total, marked) = (n1 + n2, k1 + k2);
            let ln_choose = |a: u64, b: u64| {
                ln_gamma(a as f64 + 1.0) - ln_gamma(b as f64 + 1.0) - ln_gamma((a - b) as f64 + 1.0)
            };
            let direct: f64 = (k2..=marked.min(n2))
                .filter(|&j| n2 - j <= total - marked)
                .map(|j| {
                    (ln_choose(marked, j) + ln_choose(total - marked, n2 - j)
                        - ln_choose(total, n2))
                    .exp()
                })
                .sum();
            let p = fisher_exact_greater(k1, n1, k2, n2).unwrap();
            prop_assert!((p - direct.min(1.0)).abs() <= 1e-12, "{p} vs {direct}");
            // More failures in group 2 can only make the evidence stronger.
            if k2 < n2 {
                prop_assert!(fisher_exact_greater(k1, n1, k2 + 1, n2).unwrap() <= p);
            }
        }

        #[test]
        fn quantiles_are_monotone_and_within_range(
            values in prop::collection::vec(-1e6_f64..1e6, 1..50),
            q1 in 0.0_f64..=1.0,
            q2 in 0.0_f64..=1.0,
        ) {
            let (qa, qb) = if q1 <= q2 { (q1, q2) } else { (q2, q1) };
            let a = quantile(&values, qa).unwrap();
            let b = quantile(&values, qb).unwrap();
            let min = values.iter().copied().fold(f64::INFINITY, f64::min);
            let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            prop_assert!(min <= a && a <= b && b <= max);
        }
    }
}

#[cfg(test)]
mod quantile_bound_tests {
    use super::*;

    /// P(B >= k) by direct summation of the binomial terms.
    fn tail(k: u64, n: u64, p: f64) -> f64 {
        (k..=n)
            .map(|i| {
                let ln_choose = statrs::function::gamma::ln_gamma(n as f64 + 1.0)
                    - statrs::function::gamma::ln_gamma(i as f64 + 1.0)
                    - statrs::function::gamma::ln_gamma((n - i) as f64 + 1.0);
                (ln_choose + i as f64 * p.ln() + (n - i) as f64 * (1.0 - p).ln()).exp()
            })
            .sum()
    }

    #[test]
    fn bounds_are_the_order_statistics_the_binomial_picks() {
        let values: Vec<f64> = (0..200).map(|i| f64::from(i) * 0.5).collect();
        let (q, c) = (0.1, 0.9);
        let lower = quantile_lower_bound(&values, q, c).unwrap();
        let k = (lower / 0.5) as u64 + 1;
        assert!(tail(k, 200, q) >= c && tail(k + 1, 200, q) < c, "k = {k}");
        let upper = quantile_upper_bound(&values, q, c).unwrap();
        let j = (upper / 0.5) as u64 + 1;
        assert!(
            1.0 - tail(j, 200, q) >= c && 1.0 - tail(j - 1, 200, q) < c,
            "j = {j}"
        );
        let point = quantile(&values, q).unwrap();
        assert!(lower <= point && point <= upper);
    }

    #[test]
    fn quantile_bounds_pick_the_binomial_order_statistic() {
        // (n, q, c, k, j): the 1-based order statistics X_(k) and X_(j) that bound the
        // q-quantile from below and above at confidence c, from scipy: k the largest with
        // binom.sf(k-1, n, q) >= c, j the smallest with binom.cdf(j-1, n, q) >= c (None when
        // none is), section "quantile_bounds_pick_the_binomial_order_statistic" of
        // scripts/reference-values.py. Every deciding probability is at least 5e-4 relative
        // from c, so rounding cannot flip a choice.
        let cases = [
            (1, 0.5, 0.4, Some(1), Some(1)),
            (10, 0.5, 0.9, Some(3), Some(8)),
            (44, 0.05, 0.9, None, Some(5)),
            (45, 0.05, 0.9, Some(1), Some(5)),
            (44, 0.99, 0.9, Some(43), None),
            (200, 0.1, 0.9, Some(15), Some(27)),
            (1000, 0.5, 0.95, Some(474), Some(527)),
            (1000, 0.99, 0.95, Some(985), Some(996)),
            (1000, 0.0, 0.95, None, Some(1)),
            (1000, 1.0, 0.95, Some(1000), None),
            (100_000, 0.999, 0.95, Some(99_883), Some(99_917)),
        ];
        for (n, q, c, k, j) in cases {
            // The values n, n - 1, ..., 1: X_(i) = i, and the input is not sorted.
            let values: Vec<f64> = (1..=n).rev().map(f64::from).collect();
            let order = |bound: Option<f64>| bound.map(|x| x as u32);
            assert_eq!(
                order(quantile_lower_bound(&values, q, c)),
                k,
                "lower ({n}, {q}, {c})"
            );
            assert_eq!(
                order(quantile_upper_bound(&values, q, c)),
                j,
                "upper ({n}, {q}, {c})"
            );
        }
    }

    #[test]
    fn too_few_values_give_no_bound() {
        // 1 - 0.95^n >= 0.9 needs n >= 45.
        let values: Vec<f64> = (0..44).map(f64::from).collect();
        assert_eq!(quantile_lower_bound(&values, 0.05, 0.9), None);
        assert_eq!(quantile_upper_bound(&values, 0.99, 0.9), None);
        assert_eq!(quantile_lower_bound(&[1.0, f64::NAN], 2.0, 0.9), None);
    }
}

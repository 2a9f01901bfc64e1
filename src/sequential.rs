//! Anytime-valid bounds on a failure rate: confidence sequences that hold at every number of
//! runs at once, so a campaign may look at its bound after every batch and stop as soon as a
//! gate is decided, with the stated confidence (fixed-n Clopper–Pearson bounds, looked at
//! after every batch, are wrong more often than they say).
//!
//! The construction is Robbins' beta-binomial mixture (Robbins 1970; Howard, Ramdas,
//! McAuliffe and Sekhon 2021). After `n` runs with `s` failures, a rate `p` is excluded when
//! the mixture martingale
//!
//! ```text
//! M_n(p) = ∫ (q/p)^s ((1-q)/(1-p))^(n-s) π(dq)  ≥  1/α,
//! ```
//!
//! which under rate `p` is a nonnegative martingale starting at 1, so by Ville's inequality
//! `P(M_n(p) ≥ 1/α for some n) ≤ α`. With the prior π = Beta(a, b) over (0, 1) this is
//! `B(a + s, b + n - s) / (B(a, b) p^s (1 - p)^(n - s))` ([`ln_mixture`], two-sided). A
//! one-sided bound takes the prior on one side of `p` only, Beta(a, b) restricted to (0, p) for
//! the upper bound ([`upper_bound`]: no rate above it, at confidence 1 - α) and to (p, 1) for
//! the lower ([`lower_bound`]); each side errs with chance at most α over all `n`.
//!
//! The prior sets where the bound is sharpest. [`Prior::matched`] puts its mean at the rule's
//! limit, Beta(1, (1 - limit)/limit): a rule "rate ≤ 5 % at 95 %" with no failure passes after
//! 82 runs (the uniform prior needs 88, the fixed plan 59).

use statrs::function::beta::{beta_reg, ln_beta};

/// The mixing distribution Beta(a, b) of a confidence sequence.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Prior {
    pub a: f64,
    pub b: f64,
}

impl Prior {
    /// The uniform prior, Beta(1, 1).
    pub const UNIFORM: Prior = Prior { a: 1.0, b: 1.0 };

    /// Beta(1, (1 - limit) / limit): mean at `limit`, the rate a rule compares with, where a
    /// decision is hardest. `limit` in (0, 1).
    pub fn matched(limit: f64) -> Prior {
        Prior {
            a: 1.0,
            b: (1.0 - limit) / limit,
        }
    }

    /// The prior of a failure-rate rule with limit `limit`: [`Prior::matched`], or uniform
    /// when the limit is 0 or 1 (or not a rate).
    pub fn for_limit(limit: f64) -> Prior {
        if limit > 0.0 && limit < 1.0 {
            Prior::matched(limit)
        } else {
            Prior::UNIFORM
        }
    }
}

impl std::fmt::Display for Prior {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // Six decimals at most: (1 - 0.05) / 0.05 prints as 19, not 18.999999999999996.
        let short = |v: f64| {
            let text = format!("{v:.6}");
            text.trim_end_matches('0').trim_end_matches('.').to_string()
        };
        write!(f, "Beta({}, {})", short(self.a), short(self.b))
    }
}

/// ln p^s (1 - p)^(n - s), with 0 ln 0 = 0.
fn ln_likelihood(s: u64, n: u64, p: f64) -> f64 {
    let term = |k: u64, x: f64| if k == 0 { 0.0 } else { k as f64 * x.ln() };
    term(s, p) + term(n - s, 1.0 - p)
}

/// ln M_n(p) of the two-sided mixture: `ln B(a + s, b + n - s) - ln B(a, b) - ln p^s (1-p)^(n-s)`.
pub fn ln_mixture(s: u64, n: u64, p: f64, prior: Prior) -> f64 {
    let (a, b) = (prior.a, prior.b);
    ln_beta(a + s as f64, b + (n - s) as f64) - ln_beta(a, b) - ln_likelihood(s, n, p)
}

/// ln M_n(p) of the mixture with the prior restricted to (0, p): large when the runs show a
/// rate below `p`.
pub fn ln_mixture_below(s: u64, n: u64, p: f64, prior: Prior) -> f64 {
    let (a, b) = (prior.a, prior.b);
    let (a1, b1) = (a + s as f64, b + (n - s) as f64);
    ln_beta(a1, b1) + beta_reg(a1, b1, p).ln()
        - ln_beta(a, b)
        - beta_reg(a, b, p).ln()
        - ln_likelihood(s, n, p)
}

/// ln M_n(p) of the mixture with the prior restricted to (p, 1): large when the runs show a
/// rate above `p`.
pub fn ln_mixture_above(s: u64, n: u64, p: f64, prior: Prior) -> f64 {
    let (a, b) = (prior.a, prior.b);
    let (a1, b1) = (a + s as f64, b + (n - s) as f64);
    // 1 - I_p(x, y) = I_(1-p)(y, x), without the cancellation.
    ln_beta(a1, b1) + beta_reg(b1, a1, 1.0 - p).ln()
        - ln_beta(a, b)
        - beta_reg(b, a, 1.0 - p).ln()
        - ln_likelihood(s, n, p)
}

/// The anytime-valid upper bound on the rate after `s` failures in `n` runs at `confidence`:
/// the largest `p` with `M_n(p) < 1/α` for the prior below `p`. 1 when nothing is excluded.
pub fn upper_bound(s: u64, n: u64, confidence: f64, prior: Prior) -> f64 {
    assert!(s <= n, "{s} failures in {n} runs");
    let threshold = -(1.0 - confidence).ln();
    let rate = if n == 0 { 0.0 } else { s as f64 / n as f64 };
    // M rises from the observed rate towards 1: the first p where it reaches 1/α.
    bisect(rate, 1.0, |p| ln_mixture_below(s, n, p, prior) < threshold).1
}

/// The anytime-valid lower bound: the smallest `p` with `M_n(p) < 1/α` for the prior above
/// `p`. 0 when nothing is excluded.
pub fn lower_bound(s: u64, n: u64, confidence: f64, prior: Prior) -> f64 {
    assert!(s <= n, "{s} failures in {n} runs");
    let threshold = -(1.0 - confidence).ln();
    let rate = if n == 0 { 1.0 } else { s as f64 / n as f64 };
    bisect(0.0, rate, |p| ln_mixture_above(s, n, p, prior) >= threshold).1
}

/// The two-sided anytime-valid interval of Robbins' mixture: every `p` with `M_n(p) < 1/α`.
pub fn interval(s: u64, n: u64, confidence: f64, prior: Prior) -> (f64, f64) {
    assert!(s <= n, "{s} failures in {n} runs");
    let threshold = -(1.0 - confidence).ln();
    let rate = if n == 0 { 0.5 } else { s as f64 / n as f64 };
    let excluded = |p: f64| ln_mixture(s, n, p, prior) >= threshold;
    let lower = bisect(0.0, rate, excluded).1;
    let upper = bisect(rate, 1.0, |p| !excluded(p)).1;
    (lower, upper)
}

/// The anytime-valid one-sided p-value of "no regression" from paired runs: `now` scenarios
/// that fail now and passed in the baseline, `then` the other way. Under no regression a
/// discordant pair fails now with chance at most 1/2; the mixture over rates above 1/2
/// (uniform) is a test martingale, and `min(1, 1/M)` is valid however often it is looked at.
pub fn discordant_p_value(now: u64, then: u64) -> f64 {
    let ln_m = ln_mixture_above(now, now + then, 0.5, Prior::UNIFORM);
    (-ln_m).exp().min(1.0)
}

/// Whether the rule "rate ≤ `limit`" is decided after `s` failures in `n` runs at
/// `confidence` with anytime-valid bounds: `Some(true)` PASS (the upper bound at or below the
/// limit), `Some(false)` FAIL (the lower bound above it), `None` undecided.
pub fn decision(s: u64, n: u64, limit: f64, confidence: f64) -> Option<bool> {
    let prior = Prior::for_limit(limit);
    let threshold = -(1.0 - confidence).ln();
    if limit < 1.0 && ln_mixture_below(s, n, limit, prior) >= threshold {
        Some(true)
    } else if limit > 0.0 && ln_mixture_above(s, n, limit, prior) >= threshold {
        Some(false)
    } else {
        None
    }
}

/// The runs without a failure after which "rate ≤ `limit`" passes at `confidence` with
/// anytime-valid bounds (the sequential counterpart of [`crate::stats::runs_needed`] with no
/// failure allowed). `limit` in (0, 1).
pub fn runs_to_pass(limit: f64, confidence: f64) -> u64 {
    let passes = |n: u64| decision(0, n, limit, confidence) == Some(true);
    let mut hi = 1u64;
    while !passes(hi) {
        hi *= 2;
    }
    let mut lo = hi / 2;
    // passes(lo) is false (or lo = 0), passes(hi) true.
    while hi - lo > 1 {
        let mid = lo + (hi - lo) / 2;
        if passes(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    hi
}

/// How a rule "rate ≤ limit" decided sequentially fares at a true failure rate.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plan {
    /// Expected runs to a decision (runs up to the cap counted for the undecided).
    pub expected_runs: f64,
    /// Chances of PASS, of FAIL and of no decision by the cap.
    pub pass: f64,
    pub fail: f64,
    pub undecided: f64,
}

/// The exact distribution of the sequential decision of "rate ≤ `limit`" at `confidence` when
/// the true rate is `rate`, looking after every run up to `max_runs`: the failure count's
/// distribution is carried run by run, and its mass leaves where [`decision`] decides.
pub fn plan(rate: f64, limit: f64, confidence: f64, max_runs: u64) -> Plan {
    // Probability of each failure count among the undecided, from `first` on.
    let (mut mass, mut first) = (vec![1.0f64], 0u64);
    let (mut expected, mut pass, mut fail) = (0.0, 0.0, 0.0);
    // The largest count that passes and the smallest that fails, at the current n: neither
    // falls as n grows.
    let (mut passes_to, mut fails_from): (Option<u64>, u64) = (None, 0);
    for n in 1..=max_runs {
        let mut next = vec![0.0; mass.len() + 1];
        for (k, m) in mass.iter().enumerate() {
            next[k] += m * (1.0 - rate);
            next[k + 1] += m * rate;
        }
        let next_s = |p: Option<u64>| p.map_or(0, |p| p + 1);
        while next_s(passes_to) <= n
            && decision(next_s(passes_to), n, limit, confidence) == Some(true)
        {
            passes_to = Some(next_s(passes_to));
        }
        fails_from = fails_from.max(next_s(passes_to));
        while fails_from <= n && decision(fails_from, n, limit, confidence) != Some(false) {
            fails_from += 1;
        }
        let mut left = 0.0;
        for (k, m) in next.iter_mut().enumerate() {
            let s = first + k as u64;
            if passes_to.is_some_and(|p| s <= p) {
                pass += *m;
                expected += n as f64 * *m;
                *m = 0.0;
            } else if s >= fails_from {
                fail += *m;
                expected += n as f64 * *m;
                *m = 0.0;
            }
            left += *m;
        }
        // Drop the counts with no mass left at either end.
        let start = next.iter().position(|m| *m > 1e-300).unwrap_or(next.len());
        let end = next
            .iter()
            .rposition(|m| *m > 1e-300)
            .map_or(start, |e| e + 1);
        first += start as u64;
        mass = next[start..end.max(start)].to_vec();
        if left < 1e-12 || mass.is_empty() {
            return Plan {
                expected_runs: expected,
                pass,
                fail,
                undecided: left.max(0.0),
            };
        }
        if n == max_runs {
            return Plan {
                expected_runs: expected + max_runs as f64 * left,
                pass,
                fail,
                undecided: left,
            };
        }
    }
    Plan {
        expected_runs: 0.0,
        pass: 0.0,
        fail: 0.0,
        undecided: 1.0,
    }
}

/// Bisects `[lo, hi]` for where `before` turns from true to false, to adjacent doubles (or
/// 1e-15). An end where it never turns is kept: `lo` if false everywhere, `hi` if true.
fn bisect(mut lo: f64, mut hi: f64, before: impl Fn(f64) -> bool) -> (f64, f64) {
    if !before(lo.max(f64::MIN_POSITIVE).min(hi)) {
        return (lo, lo);
    }
    if before(hi.min(1.0 - f64::EPSILON / 2.0).max(lo)) {
        return (hi, hi);
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi || hi - lo < 1e-15 {
            break;
        }
        if before(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    (lo, hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn with_no_failure_a_five_percent_rule_passes_after_the_documented_runs() {
        let runs = |prior: Prior| {
            (1..1000)
                .find(|&n| upper_bound(0, n, 0.95, prior) < 0.05)
                .unwrap()
        };
        assert_eq!(runs(Prior::matched(0.05)), 82);
        assert_eq!(runs(Prior::UNIFORM), 88);
        assert_eq!(runs_to_pass(0.05, 0.95), 82);
        // The fixed plan: 59 runs.
        assert_eq!(crate::stats::runs_needed(0.05, 0.95, 0).unwrap(), 59);
    }

    #[test]
    fn bounds_match_mpmath() {
        // (s, n, confidence, a, b, lower, upper, two-sided lower, two-sided upper) from
        // scripts/reference-values.py, section "sequential.rs bounds_match_mpmath" (mpmath at
        // 50 digits, bisection on the mixtures).
        #[rustfmt::skip]
        let cases = [
            (0, 82, 0.95, 1.0, 19.0, 0.0, 0.04989605575062763, 0.0, 0.05531853794559904),
            (0, 100, 0.9, 1.0, 1.0, 0.0, 0.035388269487434225, 0.0, 0.06683855647376023),
            (3, 50, 0.95, 1.0, 19.0, 0.007700720009743876, 0.1948180525785654, 0.007290397598211835, 0.1951933544053082),
            (17, 40, 0.99, 1.0, 9.0, 0.18226186076716688, 0.7285666596698179, 0.15733879467529127, 0.7285667894718436),
            (5, 1000, 0.9, 1.0, 99.0, 0.001206234619592378, 0.012777662207118918, 0.0011698021724842495, 0.013295241126546356),
            (250, 1000, 0.95, 2.0, 3.0, 0.20601103283045724, 0.2937474641774335, 0.2052361494611609, 0.29864690043218917),
            (40, 60, 0.9, 1.0, 1.0, 0.4971899846943198, 0.8192544726168864, 0.48116079217835367, 0.8223970591804824),
        ];
        for (s, n, c, a, b, lower, upper, two_lower, two_upper) in cases {
            let prior = Prior { a, b };
            let got = [
                lower_bound(s, n, c, prior),
                upper_bound(s, n, c, prior),
                interval(s, n, c, prior).0,
                interval(s, n, c, prior).1,
            ];
            for (g, want) in got.into_iter().zip([lower, upper, two_lower, two_upper]) {
                assert!(
                    (g - want).abs() <= 1e-9 * want.abs().max(1e-300) || g == want,
                    "{s}/{n} at {c}, Beta({a}, {b}): {got:?}, want {want}"
                );
            }
        }
    }

    #[test]
    fn the_bounds_hold_the_observed_rate() {
        for (s, n) in [(0, 10), (3, 10), (10, 10), (5, 1000), (999, 1000)] {
            let rate = s as f64 / n as f64;
            for prior in [Prior::UNIFORM, Prior::matched(0.05)] {
                let (lo, hi) = (lower_bound(s, n, 0.9, prior), upper_bound(s, n, 0.9, prior));
                assert!(lo <= rate && rate <= hi, "{s}/{n}: [{lo}, {hi}]");
                let (lo2, hi2) = interval(s, n, 0.9, prior);
                assert!(lo2 <= rate && rate <= hi2, "{s}/{n}: [{lo2}, {hi2}]");
            }
        }
    }
}

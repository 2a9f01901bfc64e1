//! The per-controller summary of a campaign run: failure rate with exact Clopper–Pearson
//! bounds, outcome counts and quantiles of every metric; and the paired comparison of every two
//! controllers on the same scenarios.

use crate::metrics::{Outcome, RunMetrics};
use crate::stats::{
    Worst, clopper_pearson, mcnemar_exact, median_paired_difference, quantile_ranked, ranked,
};

/// Metrics whose quantiles the summary reports: every scalar metric of a run, and the delay
/// margin (null when not searched).
pub const METRICS: [&str; RunMetrics::NAMES.len() + 1] = {
    let mut names = [""; RunMetrics::NAMES.len() + 1];
    let mut i = 0;
    while i < RunMetrics::NAMES.len() {
        names[i] = RunMetrics::NAMES[i];
        i += 1;
    }
    names[i] = "delay_margin_ms";
    names
};

/// Quantiles the summary reports, with their column suffixes: the low ones matter for margins,
/// the high ones for errors.
pub const QUANTILES: [(&str, f64); 8] = [
    ("min", 0.0),
    ("p05", 0.05),
    ("p10", 0.1),
    ("p50", 0.5),
    ("p90", 0.9),
    ("p95", 0.95),
    ("p99", 0.99),
    ("max", 1.0),
];

/// Outcomes counted, in column order.
pub const OUTCOMES: [Outcome; Outcome::ALL.len()] = Outcome::ALL;

/// One controller's summary.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerSummary {
    pub controller: String,
    pub runs: u64,
    pub failures: u64,
    pub failure_rate: f64,
    pub failure_rate_lower: f64,
    pub failure_rate_upper: f64,
    pub confidence: f64,
    /// Runs of each outcome, in the order of [`OUTCOMES`].
    pub outcomes: [u64; OUTCOMES.len()],
    /// Runs whose delay-margin search found no instability up to its maximum (their margin is
    /// a lower bound, so the margin quantiles are too).
    pub delay_margin_censored: u64,
    /// For each of [`METRICS`], its quantiles in the order of [`QUANTILES`].
    pub quantiles: Vec<Vec<Option<f64>>>,
}

/// The runs of one controller, counted as the runs table is read back in scenario order.
#[derive(Clone, Debug, Default)]
pub struct Counts {
    runs: u64,
    failures: u64,
    outcomes: [u64; OUTCOMES.len()],
    delay_margin_censored: u64,
    /// Whether each run failed, in scenario order.
    failed: Vec<bool>,
}

impl Counts {
    pub fn add(&mut self, failed: bool, outcome: Outcome, censored: bool) {
        self.runs += 1;
        self.failures += u64::from(failed);
        self.failed.push(failed);
        self.delay_margin_censored += u64::from(censored);
        let i = OUTCOMES
            .iter()
            .position(|o| *o == outcome)
            .expect("every outcome is listed");
        self.outcomes[i] += 1;
    }

    pub fn runs(&self) -> u64 {
        self.runs
    }

    /// The summary at `confidence` (two-sided Clopper–Pearson), with the quantiles of each
    /// of [`METRICS`] (from [`metric_quantiles`]).
    pub fn finish(
        &self,
        controller: &str,
        confidence: f64,
        quantiles: Vec<Vec<Option<f64>>>,
    ) -> ControllerSummary {
        let (lower, upper) =
            clopper_pearson(self.failures, self.runs, confidence).unwrap_or((f64::NAN, f64::NAN));
        ControllerSummary {
            controller: controller.to_string(),
            runs: self.runs,
            failures: self.failures,
            failure_rate: if self.runs == 0 {
                f64::NAN
            } else {
                self.failures as f64 / self.runs as f64
            },
            failure_rate_lower: lower,
            failure_rate_upper: upper,
            confidence,
            outcomes: self.outcomes,
            delay_margin_censored: self.delay_margin_censored,
            quantiles,
        }
    }
}

/// The quantiles of [`QUANTILES`] of one metric's values (those of the runs it applies to):
/// every value counts, ±∞ in place and NaN at the metric's [`worst_end`], so a run whose
/// metric blew up shows in the high (or low) quantiles rather than vanishing.
pub fn metric_quantiles(metric: &str, values: &[f64]) -> Vec<Option<f64>> {
    let sorted = ranked(values, worst_end(metric));
    QUANTILES
        .iter()
        .map(|(_, q)| quantile_ranked(&sorted, *q))
        .collect()
}

/// Where a metric's bad values lie: low for the delay margin and the time a run lasted
/// (and the step it would have needed), high for every error and size.
pub fn worst_end(metric: &str) -> Worst {
    match metric {
        "delay_margin_ms" | "t_end_s" | "dt_needed_s" => Worst::Low,
        _ => Worst::High,
    }
}

/// Metrics whose paired differences the comparisons report.
pub const PAIRED_METRICS: [&str; 2] = ["delay_margin_ms", "ise_theta"];

/// Two controllers compared on the same scenarios (common random numbers).
#[derive(Clone, Debug, PartialEq)]
pub struct PairComparison {
    pub a: String,
    pub b: String,
    pub scenarios: u64,
    pub both_failed: u64,
    pub only_a_failed: u64,
    pub only_b_failed: u64,
    /// Two-sided exact McNemar p-value of the discordant failures.
    pub mcnemar_p: f64,
    /// Median over scenarios of (a - b), where both have a value.
    pub median_diff_delay_margin_ms: Option<f64>,
    pub median_diff_ise_theta: Option<f64>,
}

impl ControllerSummary {
    /// Quantile `suffix` (of [`QUANTILES`]) of `metric`.
    pub fn quantile(&self, metric: &str, suffix: &str) -> Option<f64> {
        let m = METRICS.iter().position(|n| *n == metric)?;
        let q = QUANTILES.iter().position(|(s, _)| *s == suffix)?;
        self.quantiles[m][q]
    }
}

/// Compares every two controllers: `counts` and `paired` (each controller's values of
/// [`PAIRED_METRICS`], in scenario order) go with `names`.
pub fn compare_pairs(
    names: &[String],
    counts: &[Counts],
    paired: &[[Vec<f64>; PAIRED_METRICS.len()]],
) -> Vec<PairComparison> {
    let mut pairs = Vec::new();
    for i in 0..counts.len() {
        for j in i + 1..counts.len() {
            let (a, b) = (&counts[i], &counts[j]);
            let pair = a.failed.iter().zip(&b.failed);
            let count = |f: fn(bool, bool) -> bool| {
                pair.clone().filter(|(x, y)| f(**x, **y)).count() as u64
            };
            let (only_a, only_b) = (count(|x, y| x && !y), count(|x, y| !x && y));
            let median = |k: usize| median_paired_difference(&paired[i][k], &paired[j][k]);
            pairs.push(PairComparison {
                a: names[i].clone(),
                b: names[j].clone(),
                scenarios: a.failed.len() as u64,
                both_failed: count(|x, y| x && y),
                only_a_failed: only_a,
                only_b_failed: only_b,
                mcnemar_p: mcnemar_exact(only_a, only_b),
                median_diff_delay_margin_ms: median(0),
                median_diff_ise_theta: median(1),
            });
        }
    }
    pairs
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(q: &[Option<f64>], suffix: &str) -> Option<f64> {
        q[QUANTILES.iter().position(|(s, _)| *s == suffix).unwrap()]
    }

    #[test]
    fn infinite_and_nan_values_show_in_the_quantiles() {
        // 59 of 60 at +inf: the median and the largest are +inf, the smallest is not.
        let mut values = vec![f64::INFINITY; 59];
        values.push(0.398);
        let q = metric_quantiles("theta_error_norm_final", &values);
        assert_eq!(at(&q, "max"), Some(f64::INFINITY));
        assert_eq!(at(&q, "p50"), Some(f64::INFINITY));
        assert_eq!(at(&q, "min"), Some(0.398));
        // NaN ranks at the bad end: the top of an error, the bottom of a margin.
        let values = [1.0, f64::NAN, 2.0];
        let q = metric_quantiles("ise_theta", &values);
        assert!(at(&q, "max").unwrap().is_nan());
        assert_eq!(at(&q, "min"), Some(1.0));
        let q = metric_quantiles("delay_margin_ms", &values);
        assert!(at(&q, "min").unwrap().is_nan());
        assert_eq!(at(&q, "max"), Some(2.0));
        assert_eq!(
            metric_quantiles("ise_theta", &[]),
            vec![None; QUANTILES.len()]
        );
    }
}

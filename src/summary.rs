//! The per-controller summary of a campaign run: failure rate with exact Clopper–Pearson
//! bounds, outcome counts, and quantiles of the main metrics.

use crate::metrics::{Outcome, RunMetrics};
use crate::run::RunResult;
use crate::stats::{clopper_pearson, quantiles};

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

/// Quantiles the summary reports, with their column suffixes.
pub const QUANTILES: [(&str, f64); 4] = [("p50", 0.5), ("p90", 0.9), ("p99", 0.99), ("max", 1.0)];

/// Outcomes counted, in column order.
pub const OUTCOMES: [Outcome; 4] = [
    Outcome::Bounded,
    Outcome::GrowingOscillation,
    Outcome::Diverged,
    Outcome::NonFinite,
];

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
    pub outcomes: [u64; 4],
    /// For each of [`METRICS`], its quantiles in the order of [`QUANTILES`].
    pub quantiles: Vec<[Option<f64>; 4]>,
}

/// Collects the runs of one controller.
#[derive(Clone, Debug, Default)]
pub struct Accumulator {
    runs: u64,
    failures: u64,
    outcomes: [u64; 4],
    values: Vec<Vec<f64>>,
}

impl Accumulator {
    pub fn add(&mut self, run: &RunResult) {
        if self.values.is_empty() {
            self.values = vec![Vec::new(); METRICS.len()];
        }
        self.runs += 1;
        self.failures += u64::from(run.failure.is_some());
        let i = OUTCOMES
            .iter()
            .position(|o| *o == run.metrics.outcome)
            .expect("every outcome is listed");
        self.outcomes[i] += 1;
        for (values, name) in self.values.iter_mut().zip(METRICS) {
            // Quantiles skip NaN: metrics that do not apply to a run leave it out.
            values.push(run.value(name).unwrap_or(f64::NAN));
        }
    }

    /// The summary at `confidence` (two-sided Clopper–Pearson).
    pub fn finish(&self, controller: &str, confidence: f64) -> ControllerSummary {
        let (lower, upper) =
            clopper_pearson(self.failures, self.runs, confidence).unwrap_or((f64::NAN, f64::NAN));
        let qs: Vec<f64> = QUANTILES.iter().map(|(_, q)| *q).collect();
        let quantiles = (0..METRICS.len())
            .map(|i| {
                let values = self.values.get(i).map_or(&[][..], Vec::as_slice);
                let q = quantiles(values, &qs);
                [q[0], q[1], q[2], q[3]]
            })
            .collect();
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
            quantiles,
        }
    }
}

//! Acceptance gates: rules on a campaign run's failure rates and metric quantiles, checked
//! with exact statistics, and regressions against a baseline run.
//!
//! A rule with a `confidence` decides only what the data can support at that confidence:
//! PASS when the confidence bound is on the right side of the limit, FAIL when the bound on the
//! other side is on the wrong side, INCONCLUSIVE in between (too few runs to decide). Failure
//! rates use exact one-sided Clopper–Pearson bounds; quantiles use distribution-free
//! order-statistic bounds; regressions use the exact McNemar test when both runs flew the same
//! scenarios, and Fisher's exact test otherwise.

mod junit;

pub use junit::{Suite, junit_xml};

use std::fmt;

use toml::Spanned;

use crate::campaign::CampaignError;
use crate::campaign::file::GateSpec;
use crate::stats::{
    clopper_pearson_lower, clopper_pearson_upper, fisher_exact_greater, mcnemar_exact_greater,
    quantile, quantile_lower_bound, quantile_upper_bound,
};
use crate::summary::METRICS;
use crate::table::read::RunsTable;

/// Default confidence of a regression test: a rise significant at the 5 % level fails.
const REGRESSION_CONFIDENCE: f64 = 0.95;

/// Scenario parameters that must agree, scenario by scenario, for two runs to be paired.
const PAIRING_COLUMNS: [&str; 4] = [
    "delay_ms",
    "theta_star_scale",
    "step_rad",
    "command_start_s",
];

/// Errors in rules or in the data they need.
#[derive(Debug, thiserror::Error)]
pub enum GateError {
    #[error(transparent)]
    Rule(#[from] CampaignError),
    #[error("{0}")]
    Data(String),
}

/// What a rule checks.
#[derive(Clone, Debug, PartialEq)]
pub enum Check {
    /// The failure rate against a limit.
    FailureRate {
        limit: Limit,
        confidence: Option<f64>,
    },
    /// A quantile of a metric against a limit.
    Quantile {
        metric: String,
        q: f64,
        limit: Limit,
        confidence: Option<f64>,
    },
    /// No significant rise of the failure rate against the baseline run.
    Regression { confidence: f64 },
}

/// A bound a value must respect.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Limit {
    Max(f64),
    Min(f64),
}

impl fmt::Display for Limit {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Limit::Max(v) => write!(f, "<= {v}"),
            Limit::Min(v) => write!(f, ">= {v}"),
        }
    }
}

/// A checked rule.
#[derive(Clone, Debug, PartialEq)]
pub struct Rule {
    /// 1-based position among the rules.
    pub index: usize,
    pub name: Option<String>,
    /// `None` for every controller.
    pub controller: Option<String>,
    pub check: Check,
}

impl Rule {
    /// A description like `failure_rate <= 0.01 at 90%`.
    pub fn describe(&self) -> String {
        let at = |c: &Option<f64>| c.map_or(String::new(), |c| format!(" at {}%", c * 100.0));
        match &self.check {
            Check::FailureRate { limit, confidence } => {
                format!("failure_rate {limit}{}", at(confidence))
            }
            Check::Quantile {
                metric,
                q,
                limit,
                confidence,
            } => format!("{metric} q{q} {limit}{}", at(confidence)),
            Check::Regression { confidence } => format!(
                "failure_rate no regression vs baseline at {}%",
                confidence * 100.0
            ),
        }
    }
}

/// Verdict of a rule on one controller.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Status {
    Pass,
    Fail,
    /// Too few runs to decide at the rule's confidence.
    Inconclusive,
    /// Nothing to check: no baseline, or the controller is new.
    Skip,
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Status::Pass => "PASS",
            Status::Fail => "FAIL",
            Status::Inconclusive => "INCONCLUSIVE",
            Status::Skip => "SKIP",
        })
    }
}

/// A rule's verdict on one controller, with the numbers behind it.
#[derive(Clone, Debug, PartialEq)]
pub struct Verdict {
    pub rule: usize,
    /// The rule's name, or its description.
    pub label: String,
    pub controller: String,
    pub status: Status,
    /// The observed value (rate, quantile, or p-value of a regression test).
    pub value: Option<f64>,
    /// The confidence bound compared with the limit, when there is one.
    pub bound: Option<f64>,
    pub limit: Option<f64>,
    /// The numbers in words.
    pub detail: String,
}

/// Resolves the rules as written; `file` and `text` locate errors.
pub fn resolve(
    specs: &[Spanned<GateSpec>],
    file: &str,
    text: &str,
) -> Result<Vec<Rule>, CampaignError> {
    specs
        .iter()
        .enumerate()
        .map(|(i, spanned)| {
            let err = |m: String| {
                CampaignError::new(
                    file,
                    text,
                    Some(spanned.span()),
                    format!("[[gate]] {}: {m}", i + 1),
                )
            };
            resolve_one(i + 1, spanned.get_ref()).map_err(err)
        })
        .collect()
}

fn probability(name: &str, v: Option<f64>, open: bool) -> Result<Option<f64>, String> {
    match v {
        Some(v) if open && !(v > 0.0 && v < 1.0) => {
            Err(format!("{name} must be in (0, 1), like 0.9; got {v}"))
        }
        Some(v) if !open && !(0.0..=1.0).contains(&v) => {
            Err(format!("{name} must be in [0, 1]; got {v}"))
        }
        other => Ok(other),
    }
}

fn resolve_one(index: usize, g: &GateSpec) -> Result<Rule, String> {
    let controller = match g.controller.as_deref() {
        None | Some("*") => None,
        Some(name) => Some(name.to_string()),
    };
    let confidence = probability("confidence", g.confidence, true)?;
    let limit = match (g.max, g.min) {
        (Some(v), None) if v.is_finite() => Some(Limit::Max(v)),
        (None, Some(v)) if v.is_finite() => Some(Limit::Min(v)),
        (None, None) => None,
        (Some(_), Some(_)) => return Err("give max or min, not both (write two rules)".into()),
        _ => return Err("max and min must be finite numbers".into()),
    };
    let check = if let Some(vs) = &g.no_regression_vs {
        if !["baseline", "previous"].contains(&vs.as_str()) {
            return Err(format!(
                "no_regression_vs = \"{vs}\": use \"baseline\" (the run given with --baseline; \
                 `adaptmc nightly` uses the previous night's)"
            ));
        }
        if g.metric != "failure_rate" {
            return Err(format!(
                "no_regression_vs compares failure rates; metric must be \"failure_rate\", not \"{}\"",
                g.metric
            ));
        }
        if limit.is_some() || g.quantile.is_some() {
            return Err("a regression rule takes no max, min or quantile".into());
        }
        Check::Regression {
            confidence: confidence.unwrap_or(REGRESSION_CONFIDENCE),
        }
    } else {
        let limit = limit.ok_or("give max or min (or no_regression_vs)")?;
        if g.metric == "failure_rate" {
            if g.quantile.is_some() {
                return Err("failure_rate takes no quantile".into());
            }
            Check::FailureRate { limit, confidence }
        } else {
            if !METRICS.contains(&g.metric.as_str()) {
                return Err(format!(
                    "unknown metric \"{}\": use failure_rate or one of {}",
                    g.metric,
                    METRICS.join(", ")
                ));
            }
            let q = probability("quantile", g.quantile, false)?.ok_or_else(|| {
                format!(
                    "a rule on {} needs the quantile compared, like quantile = 0.05 (1.0 for the largest)",
                    g.metric
                )
            })?;
            Check::Quantile {
                metric: g.metric.clone(),
                q,
                limit,
                confidence,
            }
        }
    };
    Ok(Rule {
        index,
        name: g.name.clone(),
        controller,
        check,
    })
}

/// Whether the regression rules may be skipped for want of a baseline (the first night).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MissingBaseline {
    Error,
    Skip,
}

/// Evaluates every rule on `current`, against `baseline` for regression rules.
pub fn evaluate(
    rules: &[Rule],
    current: &RunsTable,
    baseline: Option<&RunsTable>,
    missing: MissingBaseline,
) -> Result<Vec<Verdict>, GateError> {
    let controllers = current.controllers();
    let mut verdicts = Vec::new();
    for rule in rules {
        let targets = match &rule.controller {
            None => controllers.clone(),
            Some(name) if controllers.contains(name) => vec![name.clone()],
            Some(name) => {
                return Err(GateError::Data(format!(
                    "gate rule {} names controller '{name}', which this run does not have; it has {}",
                    rule.index,
                    controllers.join(", ")
                )));
            }
        };
        for controller in targets {
            let label = rule.name.clone().unwrap_or_else(|| rule.describe());
            let (status, value, bound, limit, detail) = match &rule.check {
                Check::FailureRate { limit, confidence } => {
                    failure_rate(current, &controller, *limit, *confidence)
                }
                Check::Quantile {
                    metric,
                    q,
                    limit,
                    confidence,
                } => quantile_check(current, &controller, metric, *q, *limit, *confidence)?,
                Check::Regression { confidence } => match (baseline, missing) {
                    (Some(base), _) => regression(current, base, &controller, *confidence),
                    (None, MissingBaseline::Skip) => (
                        Status::Skip,
                        None,
                        None,
                        None,
                        "no baseline run yet".to_string(),
                    ),
                    (None, MissingBaseline::Error) => {
                        return Err(GateError::Data(format!(
                            "gate rule {} checks regressions and needs a baseline: give --baseline DIR",
                            rule.index
                        )));
                    }
                },
            };
            verdicts.push(Verdict {
                rule: rule.index,
                label,
                controller,
                status,
                value,
                bound,
                limit,
                detail,
            });
        }
    }
    Ok(verdicts)
}

type Outcome = (Status, Option<f64>, Option<f64>, Option<f64>, String);

fn failure_rate(t: &RunsTable, controller: &str, limit: Limit, confidence: Option<f64>) -> Outcome {
    let rows = t.rows_of(controller);
    let n = rows.len() as u64;
    let k = rows.iter().filter(|&&i| t.failed[i]).count() as u64;
    let rate = k as f64 / n.max(1) as f64;
    let threshold = match limit {
        Limit::Max(v) | Limit::Min(v) => v,
    };
    let Some(c) = confidence else {
        let ok = match limit {
            Limit::Max(v) => rate <= v,
            Limit::Min(v) => rate >= v,
        };
        let status = if ok { Status::Pass } else { Status::Fail };
        return (
            status,
            Some(rate),
            None,
            Some(threshold),
            format!("{k} failures in {n} runs"),
        );
    };
    let upper = clopper_pearson_upper(k, n, c).unwrap_or(1.0);
    let lower = clopper_pearson_lower(k, n, c).unwrap_or(0.0);
    let (status, bound) = match limit {
        Limit::Max(v) if upper < v => (Status::Pass, upper),
        Limit::Max(v) if lower > v => (Status::Fail, lower),
        Limit::Max(_) => (Status::Inconclusive, upper),
        Limit::Min(v) if lower > v => (Status::Pass, lower),
        Limit::Min(v) if upper < v => (Status::Fail, upper),
        Limit::Min(_) => (Status::Inconclusive, lower),
    };
    let needed = match (status, limit) {
        (Status::Inconclusive, Limit::Max(v)) => crate::stats::runs_needed(v, c, k)
            .map(|runs| format!("; {runs} runs with at most {k} failures would decide"))
            .unwrap_or_default(),
        _ => String::new(),
    };
    let detail = format!(
        "{k} failures in {n} runs; {:.0}% one-sided bounds [{lower:.4}, {upper:.4}]{needed}",
        c * 100.0
    );
    (status, Some(rate), Some(bound), Some(threshold), detail)
}

fn quantile_check(
    t: &RunsTable,
    controller: &str,
    metric: &str,
    q: f64,
    limit: Limit,
    confidence: Option<f64>,
) -> Result<Outcome, GateError> {
    let column = t
        .floats
        .get(metric)
        .ok_or_else(|| GateError::Data(format!("the runs table has no column {metric}")))?;
    let values: Vec<f64> = t
        .rows_of(controller)
        .into_iter()
        .filter_map(|i| column[i])
        .filter(|v| v.is_finite())
        .collect();
    if values.is_empty() {
        let hint = if metric == "delay_margin_ms" {
            " (set [metrics] delay_margin in the campaign to search margins)"
        } else {
            ""
        };
        return Err(GateError::Data(format!(
            "{metric} has no values for controller {controller}{hint}"
        )));
    }
    let observed = quantile(&values, q).expect("values are finite");
    let threshold = match limit {
        Limit::Max(v) | Limit::Min(v) => v,
    };
    let n = values.len();
    let Some(c) = confidence else {
        let ok = match limit {
            Limit::Max(v) => observed <= v,
            Limit::Min(v) => observed >= v,
        };
        let status = if ok { Status::Pass } else { Status::Fail };
        return Ok((
            status,
            Some(observed),
            None,
            Some(threshold),
            format!("q{q} of {n} values"),
        ));
    };
    let lower = quantile_lower_bound(&values, q, c);
    let upper = quantile_upper_bound(&values, q, c);
    let (status, bound) = match limit {
        Limit::Min(v) if lower.is_some_and(|b| b >= v) => (Status::Pass, lower),
        Limit::Min(v) if upper.is_some_and(|b| b < v) => (Status::Fail, upper),
        Limit::Min(_) => (Status::Inconclusive, lower),
        Limit::Max(v) if upper.is_some_and(|b| b <= v) => (Status::Pass, upper),
        Limit::Max(v) if lower.is_some_and(|b| b > v) => (Status::Fail, lower),
        Limit::Max(_) => (Status::Inconclusive, upper),
    };
    let show = |b: Option<f64>| b.map_or("none".to_string(), |v| format!("{v:.4}"));
    let detail = format!(
        "q{q} of {n} values {observed:.4}; {:.0}% order-statistic bounds [{}, {}]",
        c * 100.0,
        show(lower),
        show(upper)
    );
    Ok((status, Some(observed), bound, Some(threshold), detail))
}

fn regression(current: &RunsTable, base: &RunsTable, controller: &str, confidence: f64) -> Outcome {
    let (now, then) = (current.rows_of(controller), base.rows_of(controller));
    if then.is_empty() {
        return (
            Status::Skip,
            None,
            None,
            None,
            "controller not in the baseline run".to_string(),
        );
    }
    let count =
        |t: &RunsTable, rows: &[usize]| rows.iter().filter(|&&i| t.failed[i]).count() as u64;
    let (k_now, k_then) = (count(current, &now), count(base, &then));
    let (n_now, n_then) = (now.len() as u64, then.len() as u64);
    let alpha = 1.0 - confidence;
    let paired = paired(current, &now, base, &then);
    let (p, test) = if paired {
        let only_then = now
            .iter()
            .zip(&then)
            .filter(|(i, j)| base.failed[**j] && !current.failed[**i])
            .count() as u64;
        let only_now = now
            .iter()
            .zip(&then)
            .filter(|(i, j)| current.failed[**i] && !base.failed[**j])
            .count() as u64;
        (
            mcnemar_exact_greater(only_then, only_now),
            format!(
                "exact McNemar on the same scenarios: {only_now} newly failing, {only_then} newly passing"
            ),
        )
    } else {
        (
            fisher_exact_greater(k_then, n_then, k_now, n_now).unwrap_or(1.0),
            "Fisher exact (different scenarios)".to_string(),
        )
    };
    let status = if p < alpha {
        Status::Fail
    } else {
        Status::Pass
    };
    let detail = format!(
        "now {k_now}/{n_now}, baseline {k_then}/{n_then}; {test}; one-sided p = {p:.3e} (fails below {alpha:.3})"
    );
    (status, Some(p), None, Some(alpha), detail)
}

/// Two runs are paired when the controller flew the same scenarios, in the same order.
fn paired(current: &RunsTable, now: &[usize], base: &RunsTable, then: &[usize]) -> bool {
    if now.len() != then.len() {
        return false;
    }
    let same_scenarios = now
        .iter()
        .zip(then)
        .all(|(i, j)| current.scenario[*i] == base.scenario[*j]);
    same_scenarios
        && PAIRING_COLUMNS.iter().all(|name| {
            match (current.floats.get(*name), base.floats.get(*name)) {
                (Some(a), Some(b)) => now.iter().zip(then).all(|(i, j)| a[*i] == b[*j]),
                _ => false,
            }
        })
}

/// Checks that every controller a rule names is among `controllers`.
pub fn check_controllers(rules: &[Rule], controllers: &[String]) -> Result<(), GateError> {
    for rule in rules {
        if let Some(name) = &rule.controller
            && !controllers.contains(name)
        {
            return Err(GateError::Data(format!(
                "gate rule {} names controller '{name}', which the campaign does not have; it has {}",
                rule.index,
                controllers.join(", ")
            )));
        }
    }
    Ok(())
}

/// Exit code of a set of verdicts: 0 when every one passes (or is skipped), 1 otherwise.
pub fn exit_code(verdicts: &[Verdict]) -> u8 {
    let bad = verdicts
        .iter()
        .any(|v| matches!(v.status, Status::Fail | Status::Inconclusive));
    u8::from(bad)
}

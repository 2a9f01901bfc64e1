//! Acceptance gates: rules on a campaign run's failure rates and metric quantiles, checked
//! with exact statistics, and regressions against a baseline run.
//!
//! A rule with a `confidence` decides only what the data can support at that confidence:
//! PASS when the confidence bound is on the right side of the limit, FAIL when the bound on the
//! other side is on the wrong side, INCONCLUSIVE in between (too few runs to decide). Failure
//! rates use exact one-sided Clopper–Pearson bounds; quantiles use distribution-free
//! order-statistic bounds, every value counted (±∞ in place, NaN at the limit's bad end);
//! regressions use the exact McNemar test when both runs flew the same scenarios (the same
//! scenario fingerprints), and Fisher's exact test otherwise.

mod junit;

pub use junit::{Suite, junit_xml};

use std::fmt;

use toml::Spanned;

use crate::campaign::CampaignError;
use crate::campaign::file::GateSpec;
use crate::stats::{
    Worst, clopper_pearson_lower, clopper_pearson_upper, fisher_exact_greater,
    mcnemar_exact_greater, quantile_lower_bound_ranked, quantile_ranked, quantile_runs_needed,
    quantile_upper_bound_ranked, ranked,
};
use crate::summary::METRICS;
use crate::table::read::RunsTable;
use crate::text::count;

/// Default confidence of a regression test: a rise significant at the 5 % level fails.
const REGRESSION_CONFIDENCE: f64 = 0.95;

/// Scenarios of a regression verdict named inline; `--json` lists them all.
pub const SCENARIOS_SHOWN: usize = 5;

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
    /// The rule could not be checked: a campaign that did not load or run.
    Error,
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Status::Pass => "PASS",
            Status::Fail => "FAIL",
            Status::Inconclusive => "INCONCLUSIVE",
            Status::Skip => "SKIP",
            Status::Error => "ERROR",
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
    /// The observed value: the failure rate (of this run, for a regression rule) or the
    /// quantile.
    pub value: Option<f64>,
    /// The confidence bound compared with the limit, when there is one.
    pub bound: Option<f64>,
    /// The lower and upper confidence bounds, when the rule has both (fixed-n or, with
    /// [`Bounds::Sequential`], anytime-valid).
    pub interval: Option<[f64; 2]>,
    /// The limit on the value; for a regression rule, the significance level the p-value
    /// is compared with.
    pub limit: Option<f64>,
    /// A regression test's one-sided p-value.
    pub p_value: Option<f64>,
    /// The numbers in words.
    pub detail: String,
    /// A regression rule's scenarios that fail now and passed in the baseline, and the
    /// reverse (paired runs only), in scenario order.
    pub newly_failing: Vec<i64>,
    pub newly_passing: Vec<i64>,
    /// The scenario to replay first: the newly failing one with the largest ise_theta.
    pub worst: Option<i64>,
    /// Something the reader should know about how the rule was checked.
    pub warning: Option<String>,
}

impl Verdict {
    /// A verdict with only its numbers and words.
    fn new(rule: &Rule, controller: &str, outcome: Outcome) -> Self {
        Verdict {
            rule: rule.index,
            label: rule.name.clone().unwrap_or_else(|| rule.describe()),
            controller: controller.to_string(),
            status: outcome.status,
            value: outcome.value,
            bound: outcome.bound,
            interval: outcome.interval,
            limit: outcome.limit,
            p_value: None,
            detail: outcome.detail,
            newly_failing: Vec::new(),
            newly_passing: Vec::new(),
            worst: None,
            warning: None,
        }
    }

    /// An ERROR verdict for a campaign that could not be checked, with the error.
    pub fn error(campaign: &str, message: String) -> Self {
        Verdict {
            rule: 0,
            label: format!("campaign {campaign} loads and runs"),
            controller: "*".into(),
            status: Status::Error,
            value: None,
            bound: None,
            interval: None,
            limit: None,
            p_value: None,
            detail: message,
            newly_failing: Vec::new(),
            newly_passing: Vec::new(),
            worst: None,
            warning: None,
        }
    }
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
            let (Limit::Max(v) | Limit::Min(v)) = limit;
            if !(0.0..=1.0).contains(&v) {
                return Err(format!(
                    "a failure rate is in [0, 1]; got {v} (write 0.05 for 5 %)"
                ));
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

/// Whether a rule compares against a baseline run.
pub fn uses_baseline(rules: &[Rule]) -> bool {
    rules
        .iter()
        .any(|r| matches!(r.check, Check::Regression { .. }))
}

/// Evaluates every rule on `current`; regression rules against `baseline`, or SKIP with
/// `no_baseline` (the reason there is none) without one.
/// Which bounds decide the rules with a confidence.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Bounds {
    /// Exact bounds for the number of runs in the table (Clopper–Pearson, McNemar), valid when
    /// the table's size was fixed before it was looked at.
    #[default]
    Fixed,
    /// Anytime-valid bounds ([`crate::sequential`]), valid however often the runs were looked
    /// at while they were flown: failure rates by a beta-binomial mixture with its prior's
    /// mean at the rule's limit, regressions by a mixture on the discordant pairs. Quantile
    /// rules keep their fixed-n bounds.
    Sequential,
}

pub fn evaluate(
    rules: &[Rule],
    current: &RunsTable,
    baseline: Option<&RunsTable>,
    no_baseline: &str,
    bounds: Bounds,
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
            let verdict = match &rule.check {
                Check::FailureRate { limit, confidence } => Verdict::new(
                    rule,
                    &controller,
                    failure_rate(current, &controller, *limit, *confidence, bounds),
                ),
                Check::Quantile {
                    metric,
                    q,
                    limit,
                    confidence,
                } => {
                    let mut outcome =
                        quantile_check(current, &controller, metric, *q, *limit, *confidence)?;
                    if bounds == Bounds::Sequential && confidence.is_some() {
                        outcome.detail += " (fixed-n: quantile rules have no sequential bounds)";
                    }
                    Verdict::new(rule, &controller, outcome)
                }
                Check::Regression { confidence } => match baseline {
                    Some(base) => regression(rule, current, base, &controller, *confidence, bounds),
                    None => Verdict::new(
                        rule,
                        &controller,
                        Outcome::skip(format!("no baseline: {no_baseline}")),
                    ),
                },
            };
            verdicts.push(verdict);
        }
    }
    Ok(verdicts)
}

/// What a check found: its status, value, bound and limit, in numbers and words.
struct Outcome {
    status: Status,
    value: Option<f64>,
    bound: Option<f64>,
    interval: Option<[f64; 2]>,
    limit: Option<f64>,
    detail: String,
}

impl Outcome {
    fn skip(detail: String) -> Self {
        Outcome {
            status: Status::Skip,
            value: None,
            bound: None,
            interval: None,
            limit: None,
            detail,
        }
    }
}

/// Whether `value` is on the wrong side of `limit`: beyond it, or NaN (which ranks with the
/// worst values).
fn beyond(limit: Limit, value: f64) -> bool {
    match limit {
        Limit::Max(v) => value.is_nan() || value > v,
        Limit::Min(v) => value.is_nan() || value < v,
    }
}

fn failure_rate(
    t: &RunsTable,
    controller: &str,
    limit: Limit,
    confidence: Option<f64>,
    bounds: Bounds,
) -> Outcome {
    let rows = t.rows_of(controller);
    let n = rows.len() as u64;
    let k = rows.iter().filter(|&&i| t.failed[i]).count() as u64;
    let rate = k as f64 / n.max(1) as f64;
    let (Limit::Max(threshold) | Limit::Min(threshold)) = limit;
    let failures = format!(
        "{} in {}",
        count(k as usize, "failure"),
        count(n as usize, "run")
    );
    let Some(c) = confidence else {
        return Outcome {
            status: if beyond(limit, rate) {
                Status::Fail
            } else {
                Status::Pass
            },
            value: Some(rate),
            bound: None,
            interval: None,
            limit: Some(threshold),
            detail: failures,
        };
    };
    let (upper, lower, kind) = match bounds {
        Bounds::Fixed => (
            clopper_pearson_upper(k, n, c).unwrap_or(1.0),
            clopper_pearson_lower(k, n, c).unwrap_or(0.0),
            "one-sided".to_string(),
        ),
        Bounds::Sequential => {
            let prior = crate::sequential::Prior::for_limit(threshold);
            (
                crate::sequential::upper_bound(k, n, c, prior),
                crate::sequential::lower_bound(k, n, c, prior),
                format!("anytime-valid one-sided ({prior} mixture)"),
            )
        }
    };
    // The limit itself passes, as with quantile rules: max = 0.01 allows a rate of 0.01.
    let (status, bound) = match limit {
        Limit::Max(v) if upper <= v => (Status::Pass, upper),
        Limit::Max(v) if lower > v => (Status::Fail, lower),
        Limit::Max(_) => (Status::Inconclusive, upper),
        Limit::Min(v) if lower >= v => (Status::Pass, lower),
        Limit::Min(v) if upper < v => (Status::Fail, upper),
        Limit::Min(_) => (Status::Inconclusive, lower),
    };
    let needed = match (status, limit) {
        (Status::Inconclusive, Limit::Max(v)) if v > 0.0 && v < 1.0 && bounds == Bounds::Fixed => {
            crate::stats::runs_needed(v, c, k)
                .map(|runs| {
                    format!(
                        "; {runs} runs with at most {} would decide",
                        count(k as usize, "failure")
                    )
                })
                .unwrap_or_default()
        }
        _ => String::new(),
    };
    let detail = format!(
        "{failures}; {:.0}% {kind} bounds [{lower:.4}, {upper:.4}]{needed}",
        c * 100.0
    );
    Outcome {
        status,
        value: Some(rate),
        bound: Some(bound),
        interval: Some([lower, upper]),
        limit: Some(threshold),
        detail,
    }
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
    // Null is "does not apply"; every other value counts, NaN with the worst.
    let present: Vec<f64> = t
        .rows_of(controller)
        .into_iter()
        .filter_map(|i| column[i])
        .collect();
    if present.is_empty() {
        let hint = if metric == "delay_margin_ms" {
            " (set [metrics] delay_margin in the campaign to search margins)"
        } else {
            ""
        };
        return Err(GateError::Data(format!(
            "{metric} has no values for controller {controller}{hint}"
        )));
    }
    let worst = match limit {
        Limit::Max(_) => Worst::High,
        Limit::Min(_) => Worst::Low,
    };
    let values = ranked(&present, worst);
    let observed = quantile_ranked(&values, q).unwrap_or(f64::NAN);
    let (Limit::Max(threshold) | Limit::Min(threshold)) = limit;
    let n = values.len();
    let how_many = |f: &dyn Fn(&f64) -> bool| values.iter().filter(|v| f(v)).count();
    let mut of = format!("q{q} of {}", count(n, "value"));
    let odd: Vec<String> = [
        (how_many(&|v| v.is_nan()), "NaN, ranked worst"),
        (how_many(&|v| *v == f64::INFINITY), "+inf"),
        (how_many(&|v| *v == f64::NEG_INFINITY), "-inf"),
    ]
    .into_iter()
    .filter(|(k, _)| *k > 0)
    .map(|(k, what)| format!("{k} {what}"))
    .collect();
    if !odd.is_empty() {
        of += &format!(" ({})", odd.join(", "));
    }
    let Some(c) = confidence else {
        let status = if beyond(limit, observed) {
            Status::Fail
        } else {
            Status::Pass
        };
        return Ok(Outcome {
            status,
            value: Some(observed),
            bound: None,
            interval: None,
            limit: Some(threshold),
            detail: of,
        });
    };
    let lower = quantile_lower_bound_ranked(&values, q, c);
    let upper = quantile_upper_bound_ranked(&values, q, c);
    let (status, bound) = match limit {
        Limit::Min(_) if lower.is_some_and(|b| !beyond(limit, b)) => (Status::Pass, lower),
        Limit::Min(_) if upper.is_some_and(|b| beyond(limit, b)) => (Status::Fail, upper),
        Limit::Min(_) => (Status::Inconclusive, lower),
        Limit::Max(_) if upper.is_some_and(|b| !beyond(limit, b)) => (Status::Pass, upper),
        Limit::Max(_) if lower.is_some_and(|b| beyond(limit, b)) => (Status::Fail, lower),
        Limit::Max(_) => (Status::Inconclusive, upper),
    };
    let show = |b: Option<f64>| b.map_or("none".to_string(), |v| format!("{v:.4}"));
    let mut detail = format!(
        "{of} {observed:.4}; {:.0}% order-statistic bounds [{}, {}]",
        c * 100.0,
        show(lower),
        show(upper)
    );
    if status == Status::Inconclusive {
        let passing = match limit {
            Limit::Max(v) => how_many(&|x| !x.is_nan() && *x <= v),
            Limit::Min(v) => how_many(&|x| !x.is_nan() && *x < v),
        };
        detail += &match quantile_runs_needed(n as u64, passing as u64, q, c) {
            Some(runs) => format!("; about {runs} runs with the same share would decide"),
            None => {
                "; the quantile sits at the limit: more runs of the same share would not decide"
                    .to_string()
            }
        };
    }
    Ok(Outcome {
        status,
        value: Some(observed),
        bound,
        interval: lower.zip(upper).map(|(l, u)| [l, u]),
        limit: Some(threshold),
        detail,
    })
}

fn regression(
    rule: &Rule,
    current: &RunsTable,
    base: &RunsTable,
    controller: &str,
    confidence: f64,
    bounds: Bounds,
) -> Verdict {
    let (now, then) = (current.rows_of(controller), base.rows_of(controller));
    if then.is_empty() {
        let outcome = Outcome::skip("controller not in the baseline run".to_string());
        return Verdict::new(rule, controller, outcome);
    }
    let count =
        |t: &RunsTable, rows: &[usize]| rows.iter().filter(|&&i| t.failed[i]).count() as u64;
    let (k_now, k_then) = (count(current, &now), count(base, &then));
    let (n_now, n_then) = (now.len() as u64, then.len() as u64);
    let alpha = 1.0 - confidence;
    let pairing = pairing(current, &now, base, &then);
    let (mut newly_failing, mut newly_passing) = (Vec::new(), Vec::new());
    let (p, test) = match &pairing {
        Ok(()) => {
            for (&i, &j) in now.iter().zip(&then) {
                match (current.failed[i], base.failed[j]) {
                    (true, false) => newly_failing.push(i),
                    (false, true) => newly_passing.push(i),
                    _ => {}
                }
            }
            let (only_now, only_then) = (newly_failing.len() as u64, newly_passing.len() as u64);
            let (p, test) = match bounds {
                Bounds::Fixed => (mcnemar_exact_greater(only_then, only_now), "exact McNemar"),
                Bounds::Sequential => (
                    crate::sequential::discordant_p_value(only_now, only_then),
                    "anytime-valid mixture test",
                ),
            };
            (
                p,
                format!(
                    "{test} on the same scenarios: {only_now} newly failing{}, \
                     {only_then} newly passing{}",
                    listed(current, &newly_failing),
                    listed(current, &newly_passing)
                ),
            )
        }
        Err(why) => (
            fisher_exact_greater(k_then, n_then, k_now, n_now).unwrap_or(1.0),
            format!(
                "Fisher exact, unpaired{}: {why}",
                if bounds == Bounds::Sequential {
                    " (fixed-n: unpaired runs have no sequential test)"
                } else {
                    ""
                }
            ),
        ),
    };
    let status = if p < alpha {
        Status::Fail
    } else {
        Status::Pass
    };
    let ise = current.floats.get("ise_theta");
    let ise_of = |i: usize| ise.and_then(|c| c[i]).unwrap_or(f64::NAN);
    let worst = newly_failing
        .iter()
        .copied()
        .max_by(|&a, &b| {
            let (x, y) = (ise_of(a), ise_of(b));
            // NaN ranks worst.
            x.is_nan().cmp(&y.is_nan()).then(x.total_cmp(&y))
        })
        .map(|i| current.scenario[i]);
    let outcome = Outcome {
        status,
        value: Some(k_now as f64 / n_now.max(1) as f64),
        bound: None,
        interval: None,
        limit: Some(alpha),
        detail: format!(
            "now {k_now}/{n_now}, baseline {k_then}/{n_then}; {test}; one-sided p = {p:.3e} \
             (fails below {alpha:.3})"
        ),
    };
    let scenarios = |rows: &[usize]| rows.iter().map(|&i| current.scenario[i]).collect();
    Verdict {
        p_value: Some(p),
        newly_failing: scenarios(&newly_failing),
        newly_passing: scenarios(&newly_passing),
        worst,
        warning: pairing
            .err()
            .filter(|_| n_now == n_then)
            .map(|why| format!("rule {}, {controller}: runs not paired: {why}", rule.index)),
        ..Verdict::new(rule, controller, outcome)
    }
}

/// The first few scenarios of `rows`, like " (scenarios 3, 17, 40 and 2 more)".
fn listed(t: &RunsTable, rows: &[usize]) -> String {
    if rows.is_empty() {
        return String::new();
    }
    let shown: Vec<String> = rows
        .iter()
        .take(SCENARIOS_SHOWN)
        .map(|&i| t.scenario[i].to_string())
        .collect();
    let more = rows.len().saturating_sub(SCENARIOS_SHOWN);
    let tail = if more > 0 {
        format!(" and {more} more")
    } else {
        String::new()
    };
    format!(
        " ({} {}{tail})",
        if rows.len() == 1 {
            "scenario"
        } else {
            "scenarios"
        },
        shown.join(", ")
    )
}

/// Whether two runs of a controller can be paired: the same scenarios in the same order,
/// each with the same fingerprint (every parameter it was flown with: Θ*, delay, command,
/// initial state, noise, limits). Otherwise, why not.
fn pairing(
    current: &RunsTable,
    now: &[usize],
    base: &RunsTable,
    then: &[usize],
) -> Result<(), String> {
    if now.len() != then.len() {
        return Err(format!(
            "{} scenarios now, {} in the baseline",
            now.len(),
            then.len()
        ));
    }
    let fingerprints = |t: &RunsTable, rows: &[usize]| -> Option<Vec<String>> {
        rows.iter().map(|&i| t.fingerprint[i].clone()).collect()
    };
    let (Some(a), Some(b)) = (fingerprints(current, now), fingerprints(base, then)) else {
        return Err(
            "a run has no scenario fingerprints (written by an older adaptmc), so its scenarios \
             cannot be matched"
                .into(),
        );
    };
    let differ = now
        .iter()
        .zip(then)
        .zip(a.iter().zip(&b))
        .filter(|((i, j), (x, y))| current.scenario[**i] != base.scenario[**j] || x != y)
        .count();
    if differ > 0 {
        return Err(format!(
            "{differ} of {} scenarios were flown with other parameters (Θ*, delay, command, \
             initial state or noise) than in the baseline",
            now.len()
        ));
    }
    Ok(())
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

/// What a set of verdicts says as a whole.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Overall {
    /// Every verdict passes or is skipped.
    Passed,
    /// One fails or is inconclusive, and none is an error.
    Failed,
    /// One is an error.
    Error,
}

/// The overall verdict of a set of verdicts: an error above a failure above a pass.
pub fn overall(verdicts: &[Verdict]) -> Overall {
    if verdicts.iter().any(|v| v.status == Status::Error) {
        Overall::Error
    } else if verdicts
        .iter()
        .any(|v| matches!(v.status, Status::Fail | Status::Inconclusive))
    {
        Overall::Failed
    } else {
        Overall::Passed
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A runs table of one controller "c": scenario k failed when `failed[k]`, with the metric
    /// "m" at `values[k]` (null where `None`) and fingerprint "f{k}{tag}".
    fn table(failed: &[bool], values: &[Option<f64>], tag: &str) -> RunsTable {
        let n = failed.len();
        let mut floats = std::collections::BTreeMap::new();
        floats.insert("m".to_string(), values.to_vec());
        let ise = (0..n).map(|k| Some(k as f64)).collect();
        floats.insert("ise_theta".to_string(), ise);
        RunsTable {
            controller: vec!["c".into(); n],
            scenario: (0..n as i64).collect(),
            failed: failed.to_vec(),
            fingerprint: (0..n).map(|k| Some(format!("f{k}{tag}"))).collect(),
            floats,
        }
    }

    fn rule(check: Check) -> Rule {
        Rule {
            index: 1,
            name: None,
            controller: None,
            check,
        }
    }

    fn verdict(check: Check, t: &RunsTable, base: Option<&RunsTable>) -> Verdict {
        let mut v = evaluate(&[rule(check)], t, base, "none given", Bounds::Fixed).unwrap();
        assert_eq!(v.len(), 1);
        v.remove(0)
    }

    fn rate(limit: Limit, confidence: Option<f64>) -> Check {
        Check::FailureRate { limit, confidence }
    }

    fn failing(k: usize, n: usize) -> Vec<bool> {
        (0..n).map(|i| i < k).collect()
    }

    #[test]
    fn failure_rate_rules_pass_fail_or_cannot_decide_on_either_side() {
        let t = |k, n| table(&failing(k, n), &vec![None; n], "");
        let status = |limit, k, n| verdict(rate(limit, Some(0.9)), &t(k, n), None).status;
        // 0 of 50: the 90 % upper bound is 1 - 0.1^(1/50) = 0.045 < 0.05.
        assert_eq!(status(Limit::Max(0.05), 0, 50), Status::Pass);
        assert_eq!(status(Limit::Max(0.04), 0, 50), Status::Inconclusive);
        // 10 of 50: the 90 % lower bound is well above 0.05.
        assert_eq!(status(Limit::Max(0.05), 10, 50), Status::Fail);
        assert_eq!(status(Limit::Min(0.05), 10, 50), Status::Pass);
        assert_eq!(status(Limit::Min(0.5), 10, 50), Status::Fail);
        assert_eq!(status(Limit::Min(0.15), 10, 50), Status::Inconclusive);
        let v = verdict(rate(Limit::Max(0.04), Some(0.9)), &t(0, 50), None);
        assert!(
            v.detail
                .contains("57 runs with at most 0 failures would decide"),
            "{}",
            v.detail
        );
        // Without a confidence the rate itself is compared, the limit included.
        let exact = |limit, k, n| verdict(rate(limit, None), &t(k, n), None).status;
        assert_eq!(exact(Limit::Max(0.2), 10, 50), Status::Pass);
        assert_eq!(exact(Limit::Max(0.19), 10, 50), Status::Fail);
        assert_eq!(exact(Limit::Min(0.2), 10, 50), Status::Pass);
        assert_eq!(exact(Limit::Min(0.21), 10, 50), Status::Fail);
        let v = verdict(rate(Limit::Max(0.2), None), &t(1, 1), None);
        assert!(v.detail.starts_with("1 failure in 1 run"), "{}", v.detail);
    }

    fn quantile_rule(q: f64, limit: Limit, confidence: Option<f64>) -> Check {
        Check::Quantile {
            metric: "m".into(),
            q,
            limit,
            confidence,
        }
    }

    /// Values 1, 2, ..., n.
    fn ramp(n: usize) -> RunsTable {
        let values: Vec<Option<f64>> = (1..=n).map(|v| Some(v as f64)).collect();
        table(&vec![false; n], &values, "")
    }

    #[test]
    fn quantile_rules_pass_fail_or_cannot_decide_on_either_side() {
        let status =
            |q, limit, t: &RunsTable| verdict(quantile_rule(q, limit, Some(0.9)), t, None).status;
        let t = ramp(100);
        // The 0.5-quantile of 1..100 is near 50; its 90 % bounds are a few values either side.
        assert_eq!(status(0.5, Limit::Max(60.0), &t), Status::Pass);
        assert_eq!(status(0.5, Limit::Max(40.0), &t), Status::Fail);
        assert_eq!(status(0.5, Limit::Max(51.0), &t), Status::Inconclusive);
        assert_eq!(status(0.5, Limit::Min(40.0), &t), Status::Pass);
        assert_eq!(status(0.5, Limit::Min(60.0), &t), Status::Fail);
        assert_eq!(status(0.5, Limit::Min(50.0), &t), Status::Inconclusive);
        let v = verdict(quantile_rule(0.5, Limit::Max(53.0), Some(0.9)), &t, None);
        assert_eq!(v.status, Status::Inconclusive);
        assert!(
            v.detail.contains("runs with the same share would decide"),
            "{}",
            v.detail
        );
        // Without a confidence: the observed quantile, the limit included.
        let exact = |q, limit| verdict(quantile_rule(q, limit, None), &t, None).status;
        assert_eq!(exact(1.0, Limit::Max(100.0)), Status::Pass);
        assert_eq!(exact(1.0, Limit::Max(99.0)), Status::Fail);
        assert_eq!(exact(0.0, Limit::Min(1.0)), Status::Pass);
        assert_eq!(exact(0.0, Limit::Min(1.5)), Status::Fail);
    }

    #[test]
    fn infinite_and_nan_values_count_as_the_worst() {
        // 59 of 60 values are +inf: the largest is +inf, and a rule on it fails.
        let mut values = vec![Some(f64::INFINITY); 59];
        values.push(Some(0.398));
        let t = table(&[false; 60], &values, "");
        let v = verdict(quantile_rule(1.0, Limit::Max(1.0), None), &t, None);
        assert_eq!(v.status, Status::Fail, "{}", v.detail);
        assert_eq!(v.value, Some(f64::INFINITY));
        assert!(
            v.detail.contains("q1 of 60 values (59 +inf)"),
            "{}",
            v.detail
        );
        let v = verdict(quantile_rule(0.9, Limit::Max(1.0), Some(0.9)), &t, None);
        assert_eq!(v.status, Status::Fail, "{}", v.detail);
        // NaN ranks at the bad end of the limit: high for max, low for min.
        let values = [Some(1.0), Some(f64::NAN), Some(2.0), None];
        let t = table(&[false; 4], &values, "");
        let v = verdict(quantile_rule(1.0, Limit::Max(10.0), None), &t, None);
        assert_eq!(v.status, Status::Fail);
        assert!(
            v.detail.contains("q1 of 3 values (1 NaN, ranked worst)"),
            "{}",
            v.detail
        );
        let v = verdict(quantile_rule(0.0, Limit::Min(0.5), None), &t, None);
        assert_eq!(v.status, Status::Fail);
        let v = verdict(quantile_rule(0.5, Limit::Min(0.5), None), &t, None);
        assert_eq!(
            v.status,
            Status::Pass,
            "the middle value is 1: {}",
            v.detail
        );
    }

    fn regression_rule() -> Check {
        Check::Regression { confidence: 0.95 }
    }

    #[test]
    fn regressions_are_paired_on_the_same_scenarios_and_name_them() {
        let n = 40;
        let none = vec![None; n];
        let base = table(&failing(1, n), &none, "");
        // Scenarios 0 and 5..=14 fail now: ten newly failing.
        let now_failed: Vec<bool> = (0..n).map(|k| k == 0 || (5..15).contains(&k)).collect();
        let now = table(&now_failed, &none, "");
        let v = verdict(regression_rule(), &now, Some(&base));
        assert_eq!(v.status, Status::Fail, "{}", v.detail);
        assert_eq!(v.newly_failing, (5..15).collect::<Vec<i64>>());
        assert!(v.newly_passing.is_empty());
        // McNemar: 10 discordant pairs, all one way: p = 2^-10.
        assert!((v.p_value.unwrap() - 0.5f64.powi(10)).abs() < 1e-15);
        assert_eq!(v.value, Some(11.0 / 40.0), "the value is the rate now");
        assert_eq!(
            v.worst,
            Some(14),
            "the newly failing one with the largest ise_theta"
        );
        assert!(
            v.detail
                .contains("10 newly failing (scenarios 5, 6, 7, 8, 9 and 5 more)"),
            "{}",
            v.detail
        );
        assert!(v.warning.is_none());
        // The same counts with other flights (other fingerprints): Fisher, with a warning.
        let other = table(&failing(1, n), &none, "x");
        let v = verdict(regression_rule(), &now, Some(&other));
        assert!(v.detail.contains("Fisher exact, unpaired"), "{}", v.detail);
        assert!(v.newly_failing.is_empty());
        let warning = v.warning.expect("a warning");
        assert!(
            warning.contains("40 of 40 scenarios were flown with other parameters"),
            "{warning}"
        );
        // Fisher's one-sided p for 1/40 against 11/40.
        assert!(v.p_value.unwrap() < 0.01 && v.status == Status::Fail);
        // Old tables without fingerprints are not paired either.
        let mut old = base.clone();
        old.fingerprint = vec![None; n];
        let v = verdict(regression_rule(), &now, Some(&old));
        assert!(
            v.detail.contains("no scenario fingerprints"),
            "{}",
            v.detail
        );
        // No change: PASS.
        let v = verdict(regression_rule(), &base, Some(&base));
        assert_eq!((v.status, v.p_value), (Status::Pass, Some(1.0)));
    }

    #[test]
    fn a_regression_rule_without_a_baseline_or_controller_is_skipped() {
        let t = table(&[false; 3], &[None; 3], "");
        let v = verdict(regression_rule(), &t, None);
        assert_eq!(v.status, Status::Skip);
        assert_eq!(v.detail, "no baseline: none given");
        let mut other = t.clone();
        other.controller = vec!["d".into(); 3];
        let v = verdict(regression_rule(), &t, Some(&other));
        assert_eq!(v.status, Status::Skip);
        assert_eq!(overall(&[v]), Overall::Passed);
    }

    #[test]
    fn overall_puts_errors_above_failures() {
        let t = table(&[true; 3], &[None; 3], "");
        let fail = verdict(rate(Limit::Max(0.1), None), &t, None);
        let pass = verdict(rate(Limit::Max(1.0), None), &t, None);
        assert_eq!(overall(std::slice::from_ref(&pass)), Overall::Passed);
        assert_eq!(overall(&[pass.clone(), fail.clone()]), Overall::Failed);
        let error = Verdict::error("x", "broken".into());
        assert_eq!(overall(&[fail, error]), Overall::Error);
    }

    #[test]
    fn failure_rate_limits_are_rates() {
        let spec = |max: f64| GateSpec {
            metric: "failure_rate".into(),
            max: Some(max),
            ..GateSpec::default()
        };
        let e = resolve_one(1, &spec(1.5)).unwrap_err();
        assert!(e.contains("a failure rate is in [0, 1]; got 1.5"), "{e}");
        assert!(resolve_one(1, &spec(-0.1)).is_err());
        assert!(resolve_one(1, &spec(1.0)).is_ok());
    }
}

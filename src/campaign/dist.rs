//! Parameter distributions as written in a campaign file, and their inverse-CDF transforms.
//!
//! A campaign parameter is either a bare number (fixed) or an inline table with a `dist` key:
//!
//! ```toml
//! theta_star_scale = { dist = "uniform", low = 0.5, high = 1.5 }
//! delay_ms = { dist = "normal", mean = 50.0, std = 10.0 }
//! step_rad = { dist = "truncated-normal", mean = 0.1, std = 0.05, low = 0.02, high = 0.2 }
//! gamma = { dist = "log-uniform", low = 100.0, high = 10000.0 }
//! kind_weight = { dist = "choice", values = [0.0, 50.0, 100.0], weights = [1.0, 1.0, 2.0] }
//! reset_threshold = { dist = "fixed", value = 0.02 }
//! duration = 40.0
//! ```
//!
//! Parsing only checks the shape; [`Dist::validate`] checks the numbers. A validated [`Dist`]
//! turns any uniform variate into a finite value inside [`Dist::support`], so the samplers
//! (`super::sampler`) only ever have to produce points in `[0, 1)`.

use serde::Deserialize;
use serde::de::value::MapAccessDeserializer;
use serde::de::{self, Deserializer, MapAccess, Visitor};
use statrs::distribution::{Continuous, ContinuousCDF, Normal};
use std::fmt;

/// Half an ulp of 1: normal-family variates are kept in `[EPS, 1 - EPS]`, which is as close
/// to 1 as an `f64` below 1 gets, so both tails stop at the same ±8.2 std.
const EPS: f64 = f64::EPSILON / 2.0;

/// Standardized bound beyond which the normal tail mass underflows (Q(38) ≈ 1e-316), so
/// truncated normals there measure tail mass in units of φ(low) instead of with the CDF.
const FAR_TAIL: f64 = 35.0;

/// How many standard deviations from the mean a normal sample can reach (8.2 at `EPS`),
/// rounded up; `validate` makes sure this range is representable.
const NORMAL_REACH: f64 = 9.0;

/// A distribution of one campaign parameter.
///
/// Its table form is derived (`remote = "Self"` makes the derive an inherent
/// `Dist::deserialize`, so serde reports unknown keys and unknown `dist` names with the valid
/// ones); the `Deserialize` impl below also takes a bare number, which an internally tagged
/// derive cannot. `deny_unknown_fields` on an internally tagged enum applies to every variant,
/// and serde strips the `dist` tag before the variant sees the remaining keys, so only
/// genuinely unknown keys are rejected (tested below).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(
    remote = "Self",
    tag = "dist",
    rename_all = "kebab-case",
    deny_unknown_fields
)]
pub enum Dist {
    /// Always `value` (`{ dist = "fixed", value = .. }` or a bare number).
    Fixed {
        /// The value.
        value: f64,
    },
    /// Uniform on `[low, high]`.
    Uniform {
        /// Lower bound.
        low: f64,
        /// Upper bound, `> low`.
        high: f64,
    },
    /// Normal (Gaussian) with the given mean and standard deviation.
    Normal {
        /// Mean.
        mean: f64,
        /// Standard deviation, `> 0`.
        std: f64,
    },
    /// A normal(`mean`, `std`) restricted to `[low, high]`.
    TruncatedNormal {
        /// Mean of the untruncated normal.
        mean: f64,
        /// Standard deviation of the untruncated normal, `> 0`.
        std: f64,
        /// Lower bound.
        low: f64,
        /// Upper bound, `> low`.
        high: f64,
    },
    /// Uniform in `ln x` on `[low, high]`, for parameters that span decades.
    LogUniform {
        /// Lower bound, `> 0`.
        low: f64,
        /// Upper bound, `> low`.
        high: f64,
    },
    /// One of `values`, with probabilities proportional to `weights` (equal when omitted).
    Choice {
        /// The possible values, in the order written.
        values: Vec<f64>,
        /// Non-negative weights, one per value; `None` means equal weights.
        #[serde(default)]
        weights: Option<Vec<f64>>,
    },
}

/// Why a [`Dist`] is unusable; the message names the field and what to write instead.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DistError {
    /// A number is NaN or infinite.
    #[error("{dist} needs finite numbers, got {field} = {value}; write a finite number")]
    NotFinite {
        /// TOML name of the distribution.
        dist: &'static str,
        /// The offending field, e.g. `low` or `values[2]`.
        field: String,
        /// The value given.
        value: f64,
    },
    /// `low >= high`.
    #[error("{dist} needs low < high, got low = {low}, high = {high}")]
    BoundsOrder {
        /// TOML name of the distribution.
        dist: &'static str,
        /// The lower bound given.
        low: f64,
        /// The upper bound given.
        high: f64,
    },
    /// `std <= 0`.
    #[error("{dist} needs std > 0, got std = {std}; use a fixed value for no spread")]
    NonPositiveStd {
        /// TOML name of the distribution.
        dist: &'static str,
        /// The standard deviation given.
        std: f64,
    },
    /// A normal whose samples would overflow `f64`.
    #[error(
        "normal needs mean ± 9 std to be finite, got mean = {mean}, std = {std}; rescale the parameter"
    )]
    NormalTooWide {
        /// The mean given.
        mean: f64,
        /// The standard deviation given.
        std: f64,
    },
    /// `low <= 0` for a log-uniform.
    #[error(
        "log-uniform needs low > 0, got low = {low}; use uniform for a range that reaches 0 or below"
    )]
    LogUniformLow {
        /// The lower bound given.
        low: f64,
    },
    /// A choice without values.
    #[error("choice needs at least one value, got values = []")]
    EmptyChoice,
    /// `weights` and `values` differ in length.
    #[error(
        "choice needs one weight per value, got {} and {}; fix weights or drop it for equal weights",
        crate::text::count(*values, "value"),
        crate::text::count(*weights, "weight")
    )]
    WeightCount {
        /// Number of values.
        values: usize,
        /// Number of weights.
        weights: usize,
    },
    /// A negative weight.
    #[error("choice needs weights >= 0, got weights[{index}] = {weight}")]
    NegativeWeight {
        /// Position of the weight.
        index: usize,
        /// The weight given.
        weight: f64,
    },
    /// Weights that sum to 0 (or overflow).
    #[error(
        "choice needs weights with a finite sum > 0, got sum = {sum}; give some value a positive weight"
    )]
    WeightSum {
        /// The sum of the weights.
        sum: f64,
    },
}

impl Dist {
    /// The distribution's name as written after `dist =` in TOML.
    pub fn name(&self) -> &'static str {
        match self {
            Dist::Fixed { .. } => "fixed",
            Dist::Uniform { .. } => "uniform",
            Dist::Normal { .. } => "normal",
            Dist::TruncatedNormal { .. } => "truncated-normal",
            Dist::LogUniform { .. } => "log-uniform",
            Dist::Choice { .. } => "choice",
        }
    }

    /// Checks the numbers: all finite; `low < high`; `std > 0`; log-uniform `low > 0`;
    /// a choice is non-empty, with one weight `>= 0` per value and a positive sum.
    pub fn validate(&self) -> Result<(), DistError> {
        let dist = self.name();
        match *self {
            Dist::Fixed { value } => finite(dist, "value", value),
            Dist::Uniform { low, high } => bounds(dist, low, high),
            Dist::Normal { mean, std } => {
                finite(dist, "mean", mean)?;
                positive_std(dist, std)?;
                if (mean.abs() + NORMAL_REACH * std).is_finite() {
                    Ok(())
                } else {
                    Err(DistError::NormalTooWide { mean, std })
                }
            }
            Dist::TruncatedNormal {
                mean,
                std,
                low,
                high,
            } => {
                finite(dist, "mean", mean)?;
                positive_std(dist, std)?;
                bounds(dist, low, high)
            }
            Dist::LogUniform { low, high } => {
                finite(dist, "low", low)?;
                if low <= 0.0 {
                    return Err(DistError::LogUniformLow { low });
                }
                bounds(dist, low, high)
            }
            Dist::Choice {
                ref values,
                ref weights,
            } => validate_choice(values, weights.as_deref()),
        }
    }

    /// Whether the distribution can produce only one value: `Fixed`, or a choice whose values
    /// of positive weight are all equal (in particular a choice with one value). Such a
    /// parameter needs no sampled dimension.
    pub fn is_fixed(&self) -> bool {
        match self {
            Dist::Fixed { .. } => true,
            Dist::Choice { values, weights } => {
                let mut producible = producible(values, weights.as_deref());
                match producible.next() {
                    Some(first) => producible.all(|v| v == first),
                    None => false,
                }
            }
            _ => false,
        }
    }

    /// Inverse-CDF transform of a uniform variate `u` in `[0, 1)`.
    ///
    /// `u` outside `[0, 1]` is clamped and NaN counts as 0.5, so that this never panics.
    /// Normal and truncated normal move `u` into `[2^-53, 1 - 2^-53]` first, so `u = 0`
    /// gives a finite value (8.2 std below the mean at most) rather than an infinite tail.
    /// A choice takes value `k` for `u` in the `k`-th slice of `[0, 1)`, in the order written.
    /// For a validated distribution the result is finite and inside [`Dist::support`]; for
    /// one that failed [`Dist::validate`] it is unspecified.
    pub fn sample(&self, u: f64) -> f64 {
        let u = if u.is_nan() { 0.5 } else { u.clamp(0.0, 1.0) };
        match *self {
            Dist::Fixed { value } => value,
            Dist::Uniform { low, high } => clamp(lerp(low, high, u), low, high),
            Dist::Normal { mean, std } => mean + std * phi_inv(u.clamp(EPS, 1.0 - EPS)),
            Dist::TruncatedNormal {
                mean,
                std,
                low,
                high,
            } => {
                let (a, b) = ((low - mean) / std, (high - mean) / std);
                let z = truncated_quantile(a, b, u.clamp(EPS, 1.0 - EPS));
                clamp(mean + std * z, low, high)
            }
            Dist::LogUniform { low, high } => clamp(lerp(low.ln(), high.ln(), u).exp(), low, high),
            Dist::Choice {
                ref values,
                ref weights,
            } => {
                let index = choice_index(values.len(), weights.as_deref(), u);
                values.get(index).copied().unwrap_or(f64::NAN)
            }
        }
    }

    /// The smallest and largest values [`Dist::sample`] can produce (`±inf` for a normal,
    /// whose samples in practice stay within 8.2 std of the mean).
    pub fn support(&self) -> (f64, f64) {
        match *self {
            Dist::Fixed { value } => (value, value),
            Dist::Uniform { low, high }
            | Dist::TruncatedNormal { low, high, .. }
            | Dist::LogUniform { low, high } => (low, high),
            Dist::Normal { .. } => (f64::NEG_INFINITY, f64::INFINITY),
            Dist::Choice {
                ref values,
                ref weights,
            } => producible(values, weights.as_deref())
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(v), hi.max(v))
                }),
        }
    }

    /// The distribution's mean.
    pub fn mean(&self) -> f64 {
        // Rounding (w v / w, or a very narrow log-uniform) can land a hair outside the support.
        let (low, high) = self.support();
        clamp(self.unclamped_mean(), low, high)
    }

    fn unclamped_mean(&self) -> f64 {
        match *self {
            Dist::Fixed { value } => value,
            Dist::Uniform { low, high } => low / 2.0 + high / 2.0,
            Dist::Normal { mean, .. } => mean,
            Dist::TruncatedNormal {
                mean,
                std,
                low,
                high,
            } => mean + std * truncated_mean((low - mean) / std, (high - mean) / std),
            // Subtracting logs rather than taking ln(high / low), which can overflow.
            Dist::LogUniform { low, high } => (high - low) / (high.ln() - low.ln()),
            Dist::Choice {
                ref values,
                ref weights,
            } => {
                let weight = |i: usize| {
                    weights
                        .as_ref()
                        .map_or(1.0, |w| w.get(i).copied().unwrap_or(0.0))
                };
                let total: f64 = (0..values.len()).map(weight).sum();
                let sum: f64 = values.iter().enumerate().map(|(i, v)| weight(i) * v).sum();
                sum / total
            }
        }
    }
}

impl fmt::Display for Dist {
    /// `0.02`, `uniform in [0.5, 1.5]`, `normal, mean 50, std 10`, `truncated-normal, mean 0.1,
    /// std 0.05, in [0.02, 0.2]`, `log-uniform in [100, 10000]`, `one of [0, 50, 100], weights
    /// [1, 1, 2]`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let list = |v: &[f64]| {
            let items: Vec<String> = v.iter().map(f64::to_string).collect();
            format!("[{}]", items.join(", "))
        };
        match self {
            Dist::Fixed { value } => write!(f, "{value}"),
            Dist::Uniform { low, high } | Dist::LogUniform { low, high } => {
                write!(f, "{} in [{low}, {high}]", self.name())
            }
            Dist::Normal { mean, std } => write!(f, "normal, mean {mean}, std {std}"),
            Dist::TruncatedNormal {
                mean,
                std,
                low,
                high,
            } => write!(
                f,
                "truncated-normal, mean {mean}, std {std}, in [{low}, {high}]"
            ),
            Dist::Choice { values, weights } => {
                write!(f, "one of {}", list(values))?;
                match weights {
                    Some(w) => write!(f, ", weights {}", list(w)),
                    None => Ok(()),
                }
            }
        }
    }
}

impl<'de> Deserialize<'de> for Dist {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        deserializer.deserialize_any(DistVisitor)
    }
}

/// Accepts a bare number (fixed) or a table, which goes to the derived table form.
struct DistVisitor;

impl<'de> Visitor<'de> for DistVisitor {
    type Value = Dist;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        f.write_str("a number or a table such as { dist = \"uniform\", low = 0.5, high = 1.5 }")
    }

    fn visit_f64<E: de::Error>(self, value: f64) -> Result<Dist, E> {
        Ok(Dist::Fixed { value })
    }

    fn visit_i64<E: de::Error>(self, value: i64) -> Result<Dist, E> {
        Ok(Dist::Fixed {
            value: value as f64,
        })
    }

    fn visit_u64<E: de::Error>(self, value: u64) -> Result<Dist, E> {
        Ok(Dist::Fixed {
            value: value as f64,
        })
    }

    fn visit_map<A: MapAccess<'de>>(self, map: A) -> Result<Dist, A::Error> {
        Dist::deserialize(MapAccessDeserializer::new(map))
    }
}

fn finite(dist: &'static str, field: &str, value: f64) -> Result<(), DistError> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(DistError::NotFinite {
            dist,
            field: field.to_owned(),
            value,
        })
    }
}

fn bounds(dist: &'static str, low: f64, high: f64) -> Result<(), DistError> {
    finite(dist, "low", low)?;
    finite(dist, "high", high)?;
    if low < high {
        Ok(())
    } else {
        Err(DistError::BoundsOrder { dist, low, high })
    }
}

fn positive_std(dist: &'static str, std: f64) -> Result<(), DistError> {
    finite(dist, "std", std)?;
    if std > 0.0 {
        Ok(())
    } else {
        Err(DistError::NonPositiveStd { dist, std })
    }
}

fn validate_choice(values: &[f64], weights: Option<&[f64]>) -> Result<(), DistError> {
    if values.is_empty() {
        return Err(DistError::EmptyChoice);
    }
    for (i, &v) in values.iter().enumerate() {
        finite("choice", &format!("values[{i}]"), v)?;
    }
    let Some(weights) = weights else {
        return Ok(());
    };
    if weights.len() != values.len() {
        return Err(DistError::WeightCount {
            values: values.len(),
            weights: weights.len(),
        });
    }
    for (index, &weight) in weights.iter().enumerate() {
        finite("choice", &format!("weights[{index}]"), weight)?;
        if weight < 0.0 {
            return Err(DistError::NegativeWeight { index, weight });
        }
    }
    let sum: f64 = weights.iter().sum();
    if sum > 0.0 && sum.is_finite() {
        Ok(())
    } else {
        Err(DistError::WeightSum { sum })
    }
}

/// Values a choice can actually produce: those of positive weight.
fn producible<'a>(values: &'a [f64], weights: Option<&'a [f64]>) -> impl Iterator<Item = f64> + 'a {
    values
        .iter()
        .enumerate()
        .filter(move |&(i, _)| weights.is_none_or(|w| w.get(i).is_some_and(|&w| w > 0.0)))
        .map(|(_, &v)| v)
}

/// The `k` whose slice of `[0, 1)` holds `u`; slices are proportional to the weights.
fn choice_index(len: usize, weights: Option<&[f64]>, u: f64) -> usize {
    let Some(weights) = weights else {
        // Equal weights: no cumulative sums needed, and no rounding at the slice edges.
        return ((u * len as f64) as usize).min(len.saturating_sub(1));
    };
    let total: f64 = weights.iter().sum();
    let target = u * total;
    let mut cumulative = 0.0;
    let mut last_positive = 0;
    for (k, &w) in weights.iter().enumerate() {
        if w > 0.0 {
            cumulative += w;
            last_positive = k;
            // Strict `<` so that a zero-weight value is never chosen, even at u = 0.
            if target < cumulative {
                return k;
            }
        }
    }
    // u so close to 1 that u * total rounded up to the total.
    last_positive
}

/// `low + u (high - low)` in a form that cannot overflow for finite bounds.
fn lerp(low: f64, high: f64, u: f64) -> f64 {
    low * (1.0 - u) + high * u
}

/// Like `f64::clamp`, but never panics (NaN bounds are ignored instead).
fn clamp(x: f64, low: f64, high: f64) -> f64 {
    x.max(low).min(high)
}

fn std_normal() -> Normal {
    Normal::standard()
}

/// Φ⁻¹(p); statrs panics outside [0, 1], so out-of-range (unvalidated) input gives NaN.
fn phi_inv(p: f64) -> f64 {
    if (0.0..=1.0).contains(&p) {
        std_normal().inverse_cdf(p)
    } else {
        f64::NAN
    }
}

/// Standard normal upper tail Q(x) = 1 − Φ(x), accurate where Φ(x) rounds to 1.
///
/// statrs 0.19.1's erfc, behind its `sf`, is off by up to 1e-10 relative for arguments above
/// 0.5 (its per-interval constants are cut to ten digits), while its inverse is good to 2e-16.
/// So erfc's p₀ is refined by one Newton step through the inverse: x₀ = Q⁻¹(p₀) is exact for
/// p₀, and Q(x) = p₀ − φ(x₀)(x − x₀), up to a term x₀ φ(x₀)(x − x₀)²/2 below 1e-20 of Q.
fn q(x: f64) -> f64 {
    let n = std_normal();
    let p0 = n.sf(x);
    if !(p0 > 0.0 && p0 < 1.0) {
        return p0;
    }
    let x0 = -phi_inv(p0);
    p0 - n.pdf(x0) * (x - x0)
}

/// Quantile at `u` of the standard normal truncated to `[a, b]`.
///
/// Each bound's tail is computed where it is small: the upper tail when the window is above
/// the mean, by mirroring when it is below, and [`straddling_quantile`] when it straddles
/// the mean.
fn truncated_quantile(a: f64, b: f64, u: f64) -> f64 {
    let z = if a >= 0.0 {
        upper_quantile(a, b, u)
    } else if b <= 0.0 {
        -upper_quantile(-b, -a, 1.0 - u)
    } else {
        straddling_quantile(a, b, u)
    };
    clamp(z, a, b)
}

/// Quantile for `a < 0 < b`, from the nearer end: Φ⁻¹(Φ(a) + u m) in the lower half and
/// −Φ⁻¹(Q(b) + (1 − u) m) in the upper, with m = Φ(b) − Φ(a).
///
/// Φ(a) = Q(−a) and Q(b) are both below 1/2 and keep their digits; writing Φ(a) as 1 − Q(a)
/// instead loses them (1.7e-12 relative error in the quantile for a = −5 at u = 1e-6), and a
/// target near 1 would lose them in Φ⁻¹.
fn straddling_quantile(a: f64, b: f64, u: f64) -> f64 {
    let (pa, qb) = (q(-a), q(b));
    let mass = (1.0 - pa) - qb;
    let lower = pa + u * mass;
    if lower <= 0.5 {
        phi_inv(lower)
    } else {
        -phi_inv(qb + (1.0 - u) * mass)
    }
}

/// Quantile for `0 <= a < b`, via Q: x = Q⁻¹(Q(a) − u (Q(a) − Q(b))), with Q⁻¹(p) = −Φ⁻¹(p).
fn upper_quantile(a: f64, b: f64, u: f64) -> f64 {
    if a >= FAR_TAIL {
        return far_tail_quantile(a, b, u);
    }
    let (qa, qb) = (q(a), q(b));
    -phi_inv(qa - u * (qa - qb))
}

/// Quantile for `FAR_TAIL <= a < b`, where Q underflows, in units of φ(a).
///
/// With d = x − a, the mass from a to x is φ(a) D(d), and the quantile solves
/// D(d) = u D(b − a). Newton's steps start from the exponential tail exp(−a d), which
/// overshoots; D is concave, so the first step lands below the root and the rest climb to it.
fn far_tail_quantile(a: f64, b: f64, u: f64) -> f64 {
    let width = b - a;
    let target = u * tail_mass(a, width);
    let mut d = -(-u * -(-a * width).exp_m1()).ln_1p() / a;
    for _ in 0..50 {
        let slope = (-d * (a + 0.5 * d)).exp();
        let next = clamp(d - (tail_mass(a, d) - target) / slope, 0.0, width);
        let done = (next - d).abs() <= 4.0 * f64::EPSILON * next;
        d = next;
        if done {
            break;
        }
    }
    a + d
}

/// (Q(a) − Q(a + d)) / φ(a) for `a >= FAR_TAIL`, from Q(x) = φ(x) h(x), where h is the
/// asymptotic series of Mills' ratio (see [`mills_difference`]):
/// h(a) (1 − e^(−d(a + d/2))) + e^(−d(a + d/2)) (h(a) − h(a + d)), both parts free of
/// cancellation.
fn tail_mass(a: f64, d: f64) -> f64 {
    let decay = -d * (a + 0.5 * d);
    let h_a = mills_difference(a, f64::INFINITY);
    -decay.exp_m1() * h_a + decay.exp() * mills_difference(a, d)
}

/// h(a) − h(a + d), with h(x) = 1/x − 1/x³ + 3/x⁵ − 15/x⁷ + … (terms k = 0..=8, the
/// omitted rest below 1e-20 relative for x >= 35); `d = ∞` gives h(a). Each term's
/// difference is a^−n (1 − (a/x)^n) = −a^−n expm1(−n ln(1 + d/a)), precise for small d.
fn mills_difference(a: f64, d: f64) -> f64 {
    let ln_ratio = (d / a).ln_1p();
    let (mut coefficient, mut sum) = (1.0, 0.0);
    for k in 0..=8 {
        let n = f64::from(2 * k + 1);
        sum += coefficient * a.powf(-n) * -(-n * ln_ratio).exp_m1();
        coefficient *= -n;
    }
    sum
}

/// Mean of the standard normal truncated to `[a, b]`, (φ(a) − φ(b)) / (Φ(b) − Φ(a)).
fn truncated_mean(a: f64, b: f64) -> f64 {
    let m = if a >= 0.0 {
        upper_mean(a, b)
    } else if b <= 0.0 {
        -upper_mean(-b, -a)
    } else {
        ratio(a, b, (1.0 - q(b)) - (1.0 - q(a)))
    };
    // Bounds so close that they round together after standardizing: the midpoint is exact enough.
    if m.is_finite() {
        clamp(m, a, b)
    } else {
        a / 2.0 + b / 2.0
    }
}

fn upper_mean(a: f64, b: f64) -> f64 {
    if a >= FAR_TAIL {
        let w = b - a;
        return a + 1.0 / a - w / (a * w).exp_m1();
    }
    ratio(a, b, q(a) - q(b))
}

fn ratio(a: f64, b: f64, mass: f64) -> f64 {
    let n = std_normal();
    (n.pdf(a) - n.pdf(b)) / mass
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::BTreeMap;

    fn examples() -> Vec<Dist> {
        vec![
            Dist::Fixed { value: 0.02 },
            Dist::Uniform {
                low: 0.5,
                high: 1.5,
            },
            Dist::Normal {
                mean: 50.0,
                std: 10.0,
            },
            Dist::TruncatedNormal {
                mean: 0.1,
                std: 0.05,
                low: 0.02,
                high: 0.2,
            },
            // Far in the upper and lower tails, where Φ itself rounds to 1 or 0.
            Dist::TruncatedNormal {
                mean: 0.0,
                std: 1.0,
                low: 6.0,
                high: 7.0,
            },
            Dist::TruncatedNormal {
                mean: 0.0,
                std: 1.0,
                low: -7.0,
                high: -6.0,
            },
            Dist::TruncatedNormal {
                mean: 1.0,
                std: 1.0,
                low: 31.0,
                high: 33.0,
            },
            // Beyond where the tail mass underflows.
            Dist::TruncatedNormal {
                mean: 0.0,
                std: 1.0,
                low: 40.0,
                high: 41.0,
            },
            Dist::LogUniform {
                low: 100.0,
                high: 10000.0,
            },
            Dist::Choice {
                values: vec![0.0, 50.0, 100.0],
                weights: Some(vec![1.0, 1.0, 2.0]),
            },
            Dist::Choice {
                values: vec![3.0, 1.0, 2.0],
                weights: None,
            },
        ]
    }

    fn in_support(d: &Dist, x: f64) -> bool {
        let (lo, hi) = d.support();
        x.is_finite() && lo <= x && x <= hi
    }

    #[test]
    fn distributions_read_as_written() {
        let shown: Vec<String> = examples().iter().map(Dist::to_string).collect();
        assert_eq!(shown[0], "0.02");
        assert_eq!(shown[1], "uniform in [0.5, 1.5]");
        assert_eq!(shown[2], "normal, mean 50, std 10");
        assert_eq!(
            shown[3],
            "truncated-normal, mean 0.1, std 0.05, in [0.02, 0.2]"
        );
        assert_eq!(shown[8], "log-uniform in [100, 10000]");
        assert_eq!(shown[9], "one of [0, 50, 100], weights [1, 1, 2]");
        assert_eq!(shown[10], "one of [3, 1, 2]");
    }

    #[test]
    fn examples_are_valid() {
        for d in examples() {
            assert_eq!(d.validate(), Ok(()), "{d:?}");
        }
    }

    #[test]
    fn samples_at_the_edges_stay_in_support() {
        for d in examples() {
            for u in [
                0.0,
                1e-300,
                f64::MIN_POSITIVE,
                1e-17,
                0.5,
                1.0 - 1e-12,
                1.0 - EPS,
            ] {
                let x = d.sample(u);
                assert!(in_support(&d, x), "{d:?} at u = {u}: {x}");
            }
        }
    }

    #[test]
    fn normal_tails_are_finite_and_symmetric() {
        let d = Dist::Normal {
            mean: 0.0,
            std: 1.0,
        };
        let (lo, hi) = (d.sample(0.0), d.sample(1.0 - EPS));
        assert!(lo.is_finite() && hi.is_finite());
        assert!((lo + hi).abs() < 1e-6, "{lo} {hi}");
        assert!(lo < -8.0 && lo > -8.5, "{lo}");
    }

    #[test]
    fn far_tail_truncation_spans_its_window() {
        let d = Dist::TruncatedNormal {
            mean: 0.0,
            std: 1.0,
            low: 6.0,
            high: 7.0,
        };
        assert!((d.sample(0.0) - 6.0).abs() < 1e-9);
        // Most of the mass sits within 1/6 of the lower bound.
        let median = d.sample(0.5);
        assert!(median > 6.05 && median < 6.2, "{median}");
        assert!(d.sample(1.0 - 1e-12) > 6.5);
    }

    #[test]
    fn stratified_means_match_analytic_means() {
        const N: usize = 20_000;
        for d in examples() {
            let avg = (0..N)
                .map(|i| d.sample((i as f64 + 0.5) / N as f64))
                .sum::<f64>()
                / N as f64;
            let mean = d.mean();
            assert!(
                (avg - mean).abs() <= 1e-3 * mean.abs(),
                "{d:?}: stratified {avg}, analytic {mean}"
            );
        }
    }

    #[test]
    fn truncated_mean_agrees_with_known_value() {
        // Half-normal: mean sqrt(2 / pi).
        let d = Dist::TruncatedNormal {
            mean: 0.0,
            std: 1.0,
            low: 0.0,
            high: 50.0,
        };
        assert!((d.mean() - (2.0 / std::f64::consts::PI).sqrt()).abs() < 1e-12);
    }

    /// The u at which [`scipy_ppf`] holds the reference quantiles.
    const U: [f64; 6] = [1e-6, 0.025, 0.3, 0.5, 0.9, 0.999999];

    /// Each distribution the campaign file offers, with a scale and scipy's ppf at [`U`] for
    /// the same parameters, as printed by scripts/reference-values.py (section "dist.rs
    /// inverse_cdfs_match_scipy_ppf"). Errors count relative to the larger of the value and
    /// the scale (the spread), so they are absolute near 0. Where scipy's truncnorm.ppf is
    /// more than 1e-13 off, the script prints mpmath's 50-digit quantile instead (marked `*`
    /// there, `// exact` here).
    fn scipy_ppf() -> Vec<(Dist, f64, [f64; 6])> {
        let truncated = |mean, std, low, high| Dist::TruncatedNormal {
            mean,
            std,
            low,
            high,
        };
        vec![
            (
                Dist::Fixed { value: 0.02 },
                0.02,
                [0.02, 0.02, 0.02, 0.02, 0.02, 0.02],
            ),
            (
                Dist::Uniform {
                    low: 0.5,
                    high: 1.5,
                },
                1.0,
                [0.500001, 0.525, 0.8, 1.0, 1.4, 1.4999989999999999],
            ),
            (
                Dist::Uniform {
                    low: 0.0,
                    high: 120.0,
                },
                120.0,
                [
                    0.00011999999999999999,
                    3.0,
                    36.0,
                    60.0,
                    108.0,
                    119.99987999999999,
                ],
            ),
            (
                Dist::Normal {
                    mean: 50.0,
                    std: 10.0,
                },
                10.0,
                [
                    2.4657569117710096,
                    30.400360154599454,
                    44.755994872919594,
                    50.0,
                    62.815515655446006,
                    97.53424308817088,
                ],
            ),
            (
                Dist::Normal {
                    mean: 0.0,
                    std: 1.0,
                },
                1.0,
                [
                    -4.753424308822899,
                    -1.9599639845400545,
                    -0.5244005127080409,
                    0.0,
                    1.2815515655446004,
                    4.753424308817087,
                ],
            ),
            (
                Dist::Normal {
                    mean: -0.002,
                    std: 0.0005,
                },
                0.0005,
                [
                    -0.004376712154411449,
                    -0.002979981992270027,
                    -0.0022622002563540203,
                    -0.002,
                    -0.0013592242172276998,
                    0.00037671215440854364,
                ],
            ),
            (
                truncated(0.1, 0.05, 0.02, 0.2),
                0.05,
                [
                    0.020000415812070835,
                    0.02901947591743037,
                    0.07821600073806462,
                    0.10200892362355028,
                    0.16001918206375843,
                    0.1999991457507839,
                ],
            ),
            // The nightly campaign's delay_ms.
            (
                truncated(40.0, 30.0, 0.0, 150.0),
                30.0,
                [
                    0.0001662085502081398, // exact; scipy 0.00016620855020477165
                    3.822975455241739,
                    29.551283407028983,
                    43.43234316492333,
                    80.04060033922629,
                    149.9434363242853,
                ],
            ),
            // Windows that straddle the mean with one bound far in a tail.
            (
                truncated(0.0, 1.0, -5.0, 1.0),
                1.0,
                [
                    -4.729026260010875,
                    -2.0328488479083946,
                    -0.6669450259616145,
                    -0.20017331963207546,
                    0.6973570077886798,
                    0.9999965229554176,
                ],
            ),
            (
                truncated(0.0, 1.0, -1.0, 5.0),
                1.0,
                [
                    -0.9999965229554176,
                    -0.9165514582929768,
                    -0.2248227289744947,
                    0.20017331963207546,
                    1.3777856909070976,
                    4.7290262600065205, // exact; scipy 4.729026260015147
                ],
            ),
            // Half-normal, and windows in either tail.
            (
                truncated(0.0, 1.0, 0.0, 50.0),
                1.0,
                [
                    1.2533141373158284e-6, // exact; scipy 1.2533141372127224e-06
                    0.03133798202142648,
                    0.3853204664075676,
                    0.6744897501960817,
                    1.6448536269514729,
                    4.8916384756929325,
                ],
            ),
            (
                truncated(0.0, 1.0, 6.0, 7.0),
                1.0,
                [
                    6.000000162167103,
                    6.004104310690136,
                    6.0575631913034345,
                    6.111358215508885,
                    6.361632044375848,
                    6.999892176662224,
                ],
            ),
            (
                truncated(0.0, 1.0, -7.0, -6.0),
                1.0,
                [
                    -6.999892176662227,
                    -6.565596387454304,
                    -6.1920825692586865,
                    -6.111358215508885,
                    -6.01706172326798,
                    -6.000000162167103,
                ],
            ),
            (
                truncated(1.0, 1.0, 31.0, 33.0),
                1.0,
                [
                    31.000000033296438,
                    31.000842980527217,
                    31.011873653870605,
                    31.023070467827313,
                    31.076570337034944,
                    31.45654084246196,
                ],
            ),
            // Beyond FAR_TAIL, where the tail mass underflows.
            (
                truncated(0.0, 1.0, 40.0, 41.0),
                1.0,
                [
                    40.00000002498442,
                    40.00063254535309,
                    40.00891031978352,
                    40.01731412676465,
                    40.05748745803603,
                    40.34369753494174,
                ],
            ),
            (
                Dist::LogUniform {
                    low: 100.0,
                    high: 10000.0,
                },
                100.0,
                [
                    100.00046051807898,
                    112.20184543019644,
                    398.10717055349727,
                    1000.0000000000007,
                    6309.573444801938,
                    9999.953948404182,
                ],
            ),
            (
                Dist::LogUniform {
                    low: 0.005,
                    high: 0.05,
                },
                0.005,
                [
                    0.005000011512938723,
                    0.005296268625886445,
                    0.0099763115748444,
                    0.015811388300841896,
                    0.03971641173621408,
                    0.04999988487087789,
                ],
            ),
            // scipy's rv_discrete sorts the values; these are written in ascending order, the
            // only order in which taking slices of [0, 1) in the order written is the inverse
            // CDF. No u above is on a slice boundary, where the conventions differ.
            (
                Dist::Choice {
                    values: vec![0.0, 50.0, 100.0],
                    weights: Some(vec![1.0, 2.0, 4.0]),
                },
                1.0,
                [0.0, 0.0, 50.0, 100.0, 100.0, 100.0],
            ),
            (
                Dist::Choice {
                    values: vec![1.0, 2.0, 3.0],
                    weights: None,
                },
                1.0,
                [1.0, 1.0, 1.0, 2.0, 3.0, 3.0],
            ),
        ]
    }

    /// The largest error of `d.sample` against `expected` at [`U`], relative to the larger of
    /// the expected value and `scale`, with the u where it occurs.
    fn ppf_error(d: &Dist, scale: f64, expected: &[f64; 6]) -> (f64, f64) {
        U.iter()
            .zip(expected)
            .map(|(&u, &e)| ((d.sample(u) - e).abs() / e.abs().max(scale), u))
            .fold(
                (0.0, f64::NAN),
                |worst, this| {
                    if this.0 > worst.0 { this } else { worst }
                },
            )
    }

    #[test]
    fn inverse_cdfs_match_scipy_ppf() {
        for (d, scale, expected) in scipy_ppf() {
            let (error, u) = ppf_error(&d, scale, &expected);
            assert!(error <= 1e-12, "{d:?}: relative error {error:e} at u = {u}");
        }
    }

    #[test]
    fn a_wrong_scale_fails_the_scipy_comparison() {
        // The comparison is sharp enough to catch a std off by one part in 1e9, and a
        // variance read as a std.
        let right = Dist::Normal {
            mean: 50.0,
            std: 10.0,
        };
        let (_, scale, expected) = scipy_ppf().into_iter().find(|(d, ..)| *d == right).unwrap();
        assert!(ppf_error(&right, scale, &expected).0 <= 1e-12);
        for std in [10.0 * (1.0 + 1e-9), 100.0, 10.0_f64.sqrt()] {
            let wrong = Dist::Normal { mean: 50.0, std };
            assert!(ppf_error(&wrong, scale, &expected).0 > 1e-12, "std {std}");
        }
    }

    #[test]
    fn choice_respects_weights_and_order() {
        let d = Dist::Choice {
            values: vec![0.0, 50.0, 100.0],
            weights: Some(vec![1.0, 0.0, 3.0]),
        };
        assert_eq!(d.sample(0.0), 0.0);
        assert_eq!(d.sample(0.2499), 0.0);
        assert_eq!(d.sample(0.25), 100.0);
        assert_eq!(d.sample(1.0), 100.0);
        assert_eq!(d.support(), (0.0, 100.0));
        let first_zero = Dist::Choice {
            values: vec![7.0, 8.0],
            weights: Some(vec![0.0, 1.0]),
        };
        assert_eq!(first_zero.sample(0.0), 8.0);
        assert!(first_zero.is_fixed());
        assert_eq!(first_zero.support(), (8.0, 8.0));
    }

    #[test]
    fn is_fixed() {
        assert!(Dist::Fixed { value: 1.0 }.is_fixed());
        let one = Dist::Choice {
            values: vec![4.0],
            weights: None,
        };
        assert!(one.is_fixed());
        let two = Dist::Choice {
            values: vec![4.0, 5.0],
            weights: None,
        };
        assert!(!two.is_fixed());
        assert!(
            !Dist::Uniform {
                low: 0.0,
                high: 1.0
            }
            .is_fixed()
        );
    }

    fn parse(src: &str) -> Result<BTreeMap<String, Dist>, String> {
        toml::from_str(src).map_err(|e| e.to_string())
    }

    #[test]
    fn parses_every_form() {
        let src = r#"
            theta_star_scale = { dist = "uniform", low = 0.5, high = 1.5 }
            delay_ms = { dist = "normal", mean = 50.0, std = 10.0 }
            step_rad = { dist = "truncated-normal", mean = 0.1, std = 0.05, low = 0.02, high = 0.2 }
            gamma = { dist = "log-uniform", low = 100.0, high = 10000.0 }
            kind_weight = { dist = "choice", values = [0.0, 50.0, 100.0], weights = [1.0, 1.0, 2.0] }
            equal = { dist = "choice", values = [1, 2] }
            reset_threshold = { dist = "fixed", value = 0.02 }
            duration = 40.0
            count = 50
            negative = -3
            int_bounds = { dist = "uniform", low = 0, high = 1 }
        "#;
        let m = parse(src).unwrap();
        let expect = [
            (
                "theta_star_scale",
                Dist::Uniform {
                    low: 0.5,
                    high: 1.5,
                },
            ),
            (
                "delay_ms",
                Dist::Normal {
                    mean: 50.0,
                    std: 10.0,
                },
            ),
            (
                "step_rad",
                Dist::TruncatedNormal {
                    mean: 0.1,
                    std: 0.05,
                    low: 0.02,
                    high: 0.2,
                },
            ),
            (
                "gamma",
                Dist::LogUniform {
                    low: 100.0,
                    high: 10000.0,
                },
            ),
            (
                "kind_weight",
                Dist::Choice {
                    values: vec![0.0, 50.0, 100.0],
                    weights: Some(vec![1.0, 1.0, 2.0]),
                },
            ),
            (
                "equal",
                Dist::Choice {
                    values: vec![1.0, 2.0],
                    weights: None,
                },
            ),
            ("reset_threshold", Dist::Fixed { value: 0.02 }),
            ("duration", Dist::Fixed { value: 40.0 }),
            ("count", Dist::Fixed { value: 50.0 }),
            ("negative", Dist::Fixed { value: -3.0 }),
            (
                "int_bounds",
                Dist::Uniform {
                    low: 0.0,
                    high: 1.0,
                },
            ),
        ];
        assert_eq!(m.len(), expect.len());
        for (key, dist) in expect {
            assert_eq!(m[key], dist, "{key}");
        }
    }

    #[test]
    fn unknown_key_is_named() {
        let err = parse(r#"x = { dist = "uniform", low = 0, high = 1, hgih = 2 }"#).unwrap_err();
        assert!(err.contains("hgih"), "{err}");
    }

    #[test]
    fn unknown_dist_lists_valid_names() {
        let err = parse(r#"x = { dist = "gaussian", mean = 0, std = 1 }"#).unwrap_err();
        for name in [
            "gaussian",
            "fixed",
            "uniform",
            "normal",
            "truncated-normal",
            "log-uniform",
            "choice",
        ] {
            assert!(err.contains(name), "{name} missing from: {err}");
        }
    }

    #[test]
    fn shape_errors_are_clear() {
        let err = parse(r#"x = { dist = "uniform", low = 0 }"#).unwrap_err();
        assert!(err.contains("high"), "{err}");
        let err = parse(r#"x = { low = 0, high = 1 }"#).unwrap_err();
        assert!(err.contains("dist"), "{err}");
        let err = parse(r#"x = "uniform""#).unwrap_err();
        assert!(err.contains("a number or a table"), "{err}");
        let err = parse(r#"x = { dist = "normal", mean = "fifty", std = 1 }"#).unwrap_err();
        assert!(err.contains("fifty"), "{err}");
    }

    #[test]
    fn validation_messages_name_field_and_fix() {
        let cases = [
            (
                Dist::Uniform {
                    low: 2.0,
                    high: 1.0,
                },
                "uniform needs low < high, got low = 2, high = 1",
            ),
            (
                Dist::Normal {
                    mean: 0.0,
                    std: -1.0,
                },
                "normal needs std > 0, got std = -1",
            ),
            (
                Dist::Normal {
                    mean: 0.0,
                    std: 1e308,
                },
                "mean ± 9 std to be finite",
            ),
            (
                Dist::TruncatedNormal {
                    mean: f64::NAN,
                    std: 1.0,
                    low: 0.0,
                    high: 1.0,
                },
                "got mean = NaN",
            ),
            (
                Dist::TruncatedNormal {
                    mean: 0.0,
                    std: 1.0,
                    low: 1.0,
                    high: 1.0,
                },
                "truncated-normal needs low < high, got low = 1, high = 1",
            ),
            (
                Dist::LogUniform {
                    low: 0.0,
                    high: 1.0,
                },
                "log-uniform needs low > 0, got low = 0; use uniform",
            ),
            (
                Dist::Fixed {
                    value: f64::INFINITY,
                },
                "fixed needs finite numbers, got value = inf",
            ),
            (
                Dist::Choice {
                    values: vec![],
                    weights: None,
                },
                "choice needs at least one value",
            ),
            (
                Dist::Choice {
                    values: vec![1.0, f64::NAN],
                    weights: None,
                },
                "got values[1] = NaN",
            ),
            (
                Dist::Choice {
                    values: vec![1.0, 2.0],
                    weights: Some(vec![1.0]),
                },
                "got 2 values and 1 weight",
            ),
            (
                Dist::Choice {
                    values: vec![1.0, 2.0],
                    weights: Some(vec![1.0, -1.0]),
                },
                "choice needs weights >= 0, got weights[1] = -1",
            ),
            (
                Dist::Choice {
                    values: vec![1.0, 2.0],
                    weights: Some(vec![0.0, 0.0]),
                },
                "got sum = 0",
            ),
            (
                Dist::Choice {
                    values: vec![1.0, 2.0],
                    weights: Some(vec![1e308, 1e308]),
                },
                "got sum = inf",
            ),
        ];
        for (d, expected) in cases {
            let msg = d.validate().unwrap_err().to_string();
            assert!(msg.contains(expected), "{msg:?} lacks {expected:?}");
        }
    }

    #[test]
    fn parsed_then_validated() {
        let m = parse(r#"x = { dist = "uniform", low = 2, high = 1 }"#).unwrap();
        let msg = m["x"].validate().unwrap_err().to_string();
        assert_eq!(msg, "uniform needs low < high, got low = 2, high = 1");
    }

    fn any_dist() -> impl Strategy<Value = Dist> {
        let x = || proptest::num::f64::ANY;
        prop_oneof![
            x().prop_map(|value| Dist::Fixed { value }),
            (x(), x()).prop_map(|(low, high)| Dist::Uniform { low, high }),
            (x(), x()).prop_map(|(mean, std)| Dist::Normal { mean, std }),
            (x(), x(), x(), x()).prop_map(|(mean, std, low, high)| Dist::TruncatedNormal {
                mean,
                std,
                low,
                high
            }),
            (x(), x()).prop_map(|(low, high)| Dist::LogUniform { low, high }),
            (
                proptest::collection::vec(x(), 0..4),
                proptest::option::of(proptest::collection::vec(x(), 0..4))
            )
                .prop_map(|(values, weights)| Dist::Choice { values, weights }),
        ]
    }

    fn plausible_dist() -> impl Strategy<Value = Dist> {
        let x = || -1e6..1e6f64;
        let s = || 1e-6..1e4f64;
        prop_oneof![
            (x(), s()).prop_map(|(low, w)| Dist::Uniform { low, high: low + w }),
            (x(), s()).prop_map(|(mean, std)| Dist::Normal { mean, std }),
            (x(), s(), -60.0..60.0f64, 1e-3..20.0f64).prop_map(|(mean, std, a, w)| {
                Dist::TruncatedNormal {
                    mean,
                    std,
                    low: mean + a * std,
                    high: mean + (a + w) * std,
                }
            }),
            (1e-9..1e6f64, 1.0001..1e6f64)
                .prop_map(|(low, r)| Dist::LogUniform { low, high: low * r }),
            (
                proptest::collection::vec(x(), 1..5),
                proptest::collection::vec(0.0..10.0f64, 5)
            )
                .prop_map(|(values, mut w)| {
                    w.truncate(values.len());
                    w[0] += 0.1;
                    Dist::Choice {
                        values,
                        weights: Some(w),
                    }
                }),
        ]
    }

    proptest! {
        #[test]
        fn arbitrary_numbers_never_panic(d in any_dist(), u in proptest::num::f64::ANY) {
            let valid = d.validate().is_ok();
            let x = d.sample(u);
            let _ = (d.support(), d.is_fixed(), d.name());
            if valid {
                let _ = d.mean();
                prop_assert!(in_support(&d, x), "{:?} at {}: {}", d, u, x);
            }
        }

        #[test]
        fn valid_dists_sample_inside_support(d in plausible_dist(), u in 0.0..1.0f64) {
            prop_assert_eq!(d.validate(), Ok(()));
            let x = d.sample(u);
            prop_assert!(in_support(&d, x), "{:?} at {}: {}", d, u, x);
            let m = d.mean();
            let (lo, hi) = d.support();
            prop_assert!(m.is_finite() && lo <= m && m <= hi, "{:?} mean {}", d, m);
        }
    }
}

//! Time-delay margins: analytic for a linear loop, the optimal control modification's Γ → ∞
//! limit, and a search by simulation for any controller.
//!
//! A loop u = -K x on ẋ = A x + B u(t - td) (single input) loses stability at the smallest
//! td ≥ 0 with 1 + L(jω) e^{-jω td} = 0, L(s) = K (sI - A)⁻¹ B: at a crossover |L(jω)| = 1,
//! td = ((arg L(jω) - π) mod 2π) / ω.

use nalgebra::{Complex, DMatrix};

use crate::law::Law;
use crate::metrics::{RunMetrics, measure, measure_all};
use crate::model::{Model, max_real_eigenvalue};
use crate::sim::{Flight, SimConfig};

/// Errors of margin computations.
#[derive(Debug, thiserror::Error)]
pub enum MarginError {
    #[error("the analytic margin needs a single-input loop, this one has {0} inputs")]
    MultiInput(usize),
    #[error("the Γ → ∞ limit is defined for the ocm law with nu > 0, not for {0}")]
    NotOcm(String),
    #[error("{0}")]
    Invalid(String),
}

/// The delay margin of a linear loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinearMargin {
    /// Smallest destabilising delay (s); `None` when no delay destabilises the loop
    /// (|L| < 1 at every frequency), 0 when it is unstable without delay.
    pub delay_s: Option<f64>,
    /// Crossover frequency where the margin is taken (rad/s), when there is one.
    pub crossover_rad_s: Option<f64>,
    /// Phase margin at that crossover (degrees).
    pub phase_margin_deg: Option<f64>,
}

/// Frequency range scanned for crossovers (rad/s), log-spaced.
const W_MIN: f64 = 1e-4;
const W_MAX: f64 = 1e4;
const W_POINTS: usize = 8000;

/// Delay margin of u = -K x on ẋ = A x + B u(t - td).
pub fn linear_margin(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> Result<LinearMargin, MarginError> {
    if b.ncols() != 1 {
        return Err(MarginError::MultiInput(b.ncols()));
    }
    let closed = a - b * k;
    if max_real_eigenvalue(&closed).is_none_or(|re| re >= 0.0) {
        return Ok(LinearMargin {
            delay_s: Some(0.0),
            crossover_rad_s: None,
            phase_margin_deg: None,
        });
    }
    let n = a.nrows();
    let ac = a.map(|v| Complex::new(v, 0.0));
    let bc = b.map(|v| Complex::new(v, 0.0));
    let kc = k.map(|v| Complex::new(v, 0.0));
    let loop_at = |w: f64| -> Complex<f64> {
        let si_a = DMatrix::from_diagonal_element(n, n, Complex::new(0.0, w)) - &ac;
        let x = si_a
            .lu()
            .solve(&bc)
            .expect("jω is not an eigenvalue of a Hurwitz-free scan");
        (&kc * x)[(0, 0)]
    };
    let gain_minus_one = |w: f64| loop_at(w).norm() - 1.0;
    let ratio = (W_MAX / W_MIN).powf(1.0 / (W_POINTS - 1) as f64);
    let mut best: Option<(f64, f64, f64)> = None;
    let mut w0 = W_MIN;
    let mut f0 = gain_minus_one(w0);
    for _ in 1..W_POINTS {
        let w1 = w0 * ratio;
        let f1 = gain_minus_one(w1);
        if f0.signum() != f1.signum() {
            let wc = bisect(&gain_minus_one, w0, w1);
            let arg = loop_at(wc).arg();
            let pm = (arg - std::f64::consts::PI).rem_euclid(std::f64::consts::TAU);
            let td = pm / wc;
            if best.is_none_or(|(t, _, _)| td < t) {
                best = Some((td, wc, pm.to_degrees()));
            }
        }
        (w0, f0) = (w1, f1);
    }
    Ok(match best {
        Some((td, wc, pm)) => LinearMargin {
            delay_s: Some(td),
            crossover_rad_s: Some(wc),
            phase_margin_deg: Some(pm),
        },
        None => LinearMargin {
            delay_s: None,
            crossover_rad_s: None,
            phase_margin_deg: None,
        },
    })
}

fn bisect(f: &impl Fn(f64) -> f64, mut lo: f64, mut hi: f64) -> f64 {
    let f_lo = f(lo);
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if f(mid).signum() == f_lo.signum() {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// Margin of the nominal controller (no adaptation) on the uncertain plant.
pub fn nominal_margin(model: &Model) -> Result<LinearMargin, MarginError> {
    let plant = &model.plant;
    linear_margin(&plant.uncertain_a(), &plant.b, &model.design.kx)
}

/// The linear feedback the optimal control modification tends to as Γ → ∞: the bracket of
/// eq. 9 vanishes, so Θᵀ Φ → W⁻ᵀ Bᵀ P e / ν with W = Bᵀ P Am⁻¹ B, and the loop on x has the gain
/// Kx - W⁻ᵀ Bᵀ P / ν. Its margin bounds the law's margin from below at large Γ.
pub fn ocm_limit_margin(model: &Model, law: Law) -> Result<LinearMargin, MarginError> {
    let nu = match law.ocm_nu() {
        Some(nu) if nu > 0.0 => nu,
        _ => return Err(MarginError::NotOcm(law.to_string())),
    };
    let d = &model.design;
    let w_inv_t = d
        .bt_p_aminv_b
        .transpose()
        .try_inverse()
        .ok_or_else(|| MarginError::Invalid("B' P Am^-1 B is singular".into()))?;
    let k = &d.kx - w_inv_t * d.pb.transpose() / nu;
    let plant = &model.plant;
    linear_margin(&plant.uncertain_a(), &plant.b, &k)
}

/// Settings of a margin search by simulation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Search {
    /// Largest delay tried (s).
    pub max_s: f64,
    /// Spacing of the first scan (s).
    pub grid_s: f64,
    /// Bisection stops when the bracket is this narrow (s).
    pub resolution_s: f64,
}

impl Search {
    pub fn validate(&self) -> Result<(), MarginError> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !(ok(self.max_s) && ok(self.grid_s) && ok(self.resolution_s)) {
            return Err(MarginError::Invalid(format!(
                "margin search settings must be finite and > 0, got max {} s, grid {} s, \
                 resolution {} s",
                self.max_s, self.grid_s, self.resolution_s
            )));
        }
        if self.grid_s > self.max_s {
            return Err(MarginError::Invalid(
                "the margin search grid must not be coarser than its maximum delay".into(),
            ));
        }
        Ok(())
    }
}

/// Result of a margin search.
#[derive(Clone, Debug, PartialEq)]
pub struct SearchResult {
    /// Largest delay found stable below the first unstable one (s); with `censored` it is the
    /// largest delay tried.
    pub margin_s: f64,
    /// Largest grid delay found stable before the first unstable one (s), before bisection.
    pub grid_margin_s: f64,
    /// No delay up to `Search::max_s` was unstable: the margin is at least `margin_s`.
    pub censored: bool,
    /// The smallest delay found unstable (s), when one was.
    pub first_unstable_s: Option<f64>,
    /// Every delay flown, in order, with its metrics.
    pub trials: Vec<(f64, RunMetrics)>,
}

/// Flies `flight` at one delay and returns its metrics.
pub fn fly_at(flight: &Flight, config: &SimConfig, delay_s: f64) -> RunMetrics {
    let mut f = flight.clone();
    f.delay_s = delay_s;
    measure(&f, config, &mut ())
}

/// Searches the delay margin of `flight` by simulation (see [`search_all`]).
pub fn search(flight: &Flight, config: &SimConfig, search: &Search) -> SearchResult {
    search_all(std::slice::from_ref(flight), config, search)
        .pop()
        .expect("one flight, one search")
}

/// Searches the delay margins of `flights` by simulation, in rounds: each round flies the
/// next trial of every search that is not done, all of them together in the batched kernel.
///
/// A search bisects the grid (multiples of the grid up to the maximum) down to neighbouring
/// grid delays, one stable and one unstable (bounded or a limit cycle is stable, see
/// [`crate::metrics::verdict`]), then bisects delays down to the resolution. It assumes
/// stability is lost once in the range, delay 0 stable and the last grid delay unstable, and
/// flies either end only when the bracket has narrowed to it: unstable at 0 is a margin of 0,
/// stable at the last grid delay a censored one. So most searches fly neither end, and an
/// unstable band between stable delays can be missed.
pub fn search_all(flights: &[Flight], config: &SimConfig, s: &Search) -> Vec<SearchResult> {
    let mut searches: Vec<Searching> = flights.iter().map(|_| Searching::new(s)).collect();
    loop {
        let pending: Vec<(usize, Flight)> = searches
            .iter()
            .enumerate()
            .filter_map(|(i, search)| {
                search.next().map(|d| {
                    let mut f = flights[i].clone();
                    f.delay_s = d;
                    (i, f)
                })
            })
            .collect();
        if pending.is_empty() {
            break;
        }
        let trials: Vec<Flight> = pending.iter().map(|(_, f)| f.clone()).collect();
        for ((i, f), m) in pending.into_iter().zip(measure_all(&trials, config)) {
            searches[i].record(f.delay_s, m);
        }
    }
    searches.into_iter().map(Searching::finish).collect()
}

/// Where a search stands.
#[derive(Clone, Copy, Debug)]
enum Stage {
    /// Grid index `lo` is stable, `hi` unstable: flown, or assumed at the ends of the grid.
    Grid { lo: usize, hi: usize },
    /// The bracket narrowed to delay 0 and grid index `hi`, with delay 0 not flown: it is next.
    Zero { hi: usize },
    /// The bracket narrowed to grid index `lo` and the last grid delay, not flown: it is next.
    Top { lo: usize },
    /// Delay `lo` is stable, `hi` unstable; `grid_margin_s` the stable grid delay.
    Bisect {
        lo: f64,
        hi: f64,
        grid_margin_s: f64,
    },
    /// Nothing is left to fly.
    Done {
        margin_s: f64,
        grid_margin_s: f64,
        censored: bool,
        first_unstable_s: Option<f64>,
    },
}

/// One margin search, a trial at a time: [`Searching::next`] says which delay to fly,
/// [`Searching::record`] takes its metrics.
struct Searching {
    search: Search,
    /// The grid delays are `i * grid` for i in 0..=last.
    last: usize,
    /// Whether delay 0 and the last grid delay have flown.
    zero_flown: bool,
    top_flown: bool,
    stage: Stage,
    trials: Vec<(f64, RunMetrics)>,
}

impl Searching {
    fn new(search: &Search) -> Self {
        let mut s = Searching {
            search: *search,
            last: (search.max_s / search.grid_s + 1e-9).floor() as usize,
            zero_flown: false,
            top_flown: false,
            stage: Stage::Zero { hi: 0 },
            trials: Vec::new(),
        };
        if s.last > 0 {
            s.stage = s.on_grid(0, s.last);
        }
        s
    }

    fn grid(&self, i: usize) -> f64 {
        i as f64 * self.search.grid_s
    }

    /// The delay to fly next, or `None` when the search is done.
    fn next(&self) -> Option<f64> {
        match self.stage {
            Stage::Zero { .. } => Some(0.0),
            Stage::Top { .. } => Some(self.grid(self.last)),
            Stage::Grid { lo, hi } => Some(self.grid((lo + hi) / 2)),
            Stage::Bisect { lo, hi, .. } => Some(0.5 * (lo + hi)),
            Stage::Done { .. } => None,
        }
    }

    /// The metrics of the delay [`Searching::next`] gave.
    fn record(&mut self, delay_s: f64, metrics: RunMetrics) {
        let stable = metrics.outcome.is_stable();
        self.trials.push((delay_s, metrics));
        self.advance(delay_s, stable);
    }

    /// Moves on from the delay [`Searching::next`] gave, found `stable` or not.
    fn advance(&mut self, delay_s: f64, stable: bool) {
        self.stage = match self.stage {
            Stage::Zero { .. } if !stable => Stage::Done {
                margin_s: 0.0,
                grid_margin_s: 0.0,
                censored: false,
                first_unstable_s: Some(0.0),
            },
            Stage::Zero { .. } if self.last == 0 => self.censored(0.0),
            Stage::Zero { hi } => {
                self.zero_flown = true;
                self.on_grid(0, hi)
            }
            Stage::Top { .. } if stable => self.censored(delay_s),
            Stage::Top { lo } => {
                self.top_flown = true;
                self.on_grid(lo, self.last)
            }
            Stage::Grid { lo, hi } => {
                let mid = (lo + hi) / 2;
                if stable {
                    self.on_grid(mid, hi)
                } else {
                    self.on_grid(lo, mid)
                }
            }
            Stage::Bisect {
                lo,
                hi,
                grid_margin_s,
            } => {
                let (lo, hi) = if stable { (delay_s, hi) } else { (lo, delay_s) };
                self.bisecting(lo, hi, grid_margin_s)
            }
            done @ Stage::Done { .. } => done,
        };
    }

    fn censored(&self, margin_s: f64) -> Stage {
        Stage::Done {
            margin_s,
            grid_margin_s: margin_s,
            censored: true,
            first_unstable_s: None,
        }
    }

    fn on_grid(&self, lo: usize, hi: usize) -> Stage {
        if hi - lo > 1 {
            Stage::Grid { lo, hi }
        } else if lo == 0 && !self.zero_flown {
            Stage::Zero { hi }
        } else if hi == self.last && !self.top_flown {
            Stage::Top { lo }
        } else {
            self.bisecting(self.grid(lo), self.grid(hi), self.grid(lo))
        }
    }

    fn bisecting(&self, lo: f64, hi: f64, grid_margin_s: f64) -> Stage {
        if hi - lo > self.search.resolution_s * (1.0 + 1e-9) {
            Stage::Bisect {
                lo,
                hi,
                grid_margin_s,
            }
        } else {
            Stage::Done {
                margin_s: lo,
                grid_margin_s,
                censored: false,
                first_unstable_s: Some(hi),
            }
        }
    }

    fn finish(self) -> SearchResult {
        let Stage::Done {
            margin_s,
            grid_margin_s,
            censored,
            first_unstable_s,
        } = self.stage
        else {
            unreachable!("a search is finished when it is done");
        };
        SearchResult {
            margin_s,
            grid_margin_s,
            censored,
            first_unstable_s,
            trials: self.trials,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Runs a search against a loop stable exactly below `margin_s`; returns the delays flown
    /// and where it ended.
    fn against(margin_s: f64, search: &Search) -> (Vec<f64>, Stage) {
        let mut s = Searching::new(search);
        let mut flown = Vec::new();
        while let Some(d) = s.next() {
            assert!(flown.len() < 100, "the search does not end");
            flown.push(d);
            s.advance(d, d < margin_s);
        }
        (flown, s.stage)
    }

    const PAPER: Search = Search {
        max_s: 0.6,
        grid_s: 0.01,
        resolution_s: 0.005,
    };

    /// The margin found, rounded to the microsecond, and whether it is censored.
    fn margin(stage: Stage) -> (f64, bool) {
        let Stage::Done {
            margin_s, censored, ..
        } = stage
        else {
            panic!("not done: {stage:?}");
        };
        ((margin_s * 1e6).round() / 1e6, censored)
    }

    #[test]
    fn a_margin_inside_the_range_flies_neither_end() {
        for true_margin in [0.0123, 0.0871, 0.155, 0.3333, 0.5801] {
            let (flown, stage) = against(true_margin, &PAPER);
            let (m, censored) = margin(stage);
            assert!(!censored);
            assert!(m < true_margin && true_margin <= m + PAPER.resolution_s + 1e-12);
            assert!(!flown.contains(&0.0) && !flown.contains(&0.6), "{flown:?}");
            assert!(flown.len() <= 8, "{} runs: {flown:?}", flown.len());
        }
    }

    #[test]
    fn the_ends_fly_when_the_bracket_reaches_them() {
        // Unstable everywhere: the margin is 0, found by flying delay 0 last.
        let (flown, stage) = against(0.0, &PAPER);
        assert_eq!(margin(stage), (0.0, false));
        assert_eq!(flown.last(), Some(&0.0));
        // Stable up to 3 ms: the bracket reaches delay 0, then bisects to the resolution.
        let (flown, stage) = against(0.003, &PAPER);
        assert!(flown.contains(&0.0));
        assert_eq!(margin(stage), (0.0, false));
        // Stable everywhere: censored at the largest grid delay.
        let (flown, stage) = against(1.0, &PAPER);
        assert_eq!(margin(stage), (0.6, true));
        assert_eq!(flown.last(), Some(&0.6));
        // Stable up to 595 ms: the top flies, unstable, then the last grid step is bisected.
        let (_, stage) = against(0.595, &PAPER);
        assert_eq!(margin(stage), (0.59, false));
        // A grid of one step.
        let one = Search {
            max_s: 0.01,
            grid_s: 0.01,
            resolution_s: 0.005,
        };
        assert_eq!(margin(against(1.0, &one).1), (0.01, true));
        assert_eq!(margin(against(0.0, &one).1), (0.0, false));
        assert_eq!(margin(against(0.007, &one).1), (0.005, false));
    }
}

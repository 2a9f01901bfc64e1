//! Per-run metrics from the samples of a closed loop, and the run's outcome.
//!
//! The outcome says whether the loop is stable ([`verdict`]): `bounded`, `limit_cycle` (a
//! sustained oscillation), `growing_oscillation` (unstable, not yet diverged), `undecided` (the
//! data show neither, with the reason; with `extend_until_decided_s` such a run flies again,
//! longer), or how it stopped: `diverged` (‖x‖ past the bound), `non_finite`,
//! `integrator_limit` (the law too stiff to integrate even in sub-steps).
//!
//! A run that diverged has its metrics up to the stop (`t_end_s`), the divergence included.
//! One whose state went non-finite has +inf for the integrals and peaks of its error and sizes
//! (`ise_theta`, `l2_e`, `max_abs_*`), which were not finite at the stop; one stopped because its
//! law was too stiff to integrate (`integrator_limit`) has NaN for them, unknown past the stop
//! (gates and the summary rank NaN worst). Metrics of the verdict's window are null for every
//! run that stopped early.
//!
//! Every metric but the limit-cycle test (which keeps at most 8192 samples) is accumulated
//! sample by sample in constant memory.

mod lanes;
mod theorem;
pub mod verdict;

use lanes::LaneRecorder;

use theorem::Theorem;
use verdict::{Adaptation, Stability, Verdict};

use rayon::prelude::*;

use crate::law::AdaptiveLaw;
use crate::sim::kernel::{self, Isa, Shape};
use crate::sim::{Flight, Flown, Observer, SimConfig, Stop};

/// How a run ended, as stored in the result tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Bounded,
    LimitCycle,
    GrowingOscillation,
    Undecided,
    Diverged,
    NonFinite,
    IntegratorLimit,
}

impl Outcome {
    /// Every outcome, in the order of the summary's `outcome_*` columns.
    pub const ALL: [Outcome; 7] = [
        Outcome::Bounded,
        Outcome::LimitCycle,
        Outcome::GrowingOscillation,
        Outcome::Undecided,
        Outcome::Diverged,
        Outcome::NonFinite,
        Outcome::IntegratorLimit,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Bounded => "bounded",
            Outcome::LimitCycle => "limit_cycle",
            Outcome::GrowingOscillation => "growing_oscillation",
            Outcome::Undecided => "undecided",
            Outcome::Diverged => "diverged",
            Outcome::NonFinite => "non_finite",
            Outcome::IntegratorLimit => "integrator_limit",
        }
    }

    /// A label of at most 8 characters, for tables printed on a terminal.
    pub fn label(self) -> &'static str {
        match self {
            Outcome::Bounded => "bounded",
            Outcome::LimitCycle => "lim.cyc",
            Outcome::GrowingOscillation => "growing",
            Outcome::Undecided => "undecid",
            Outcome::Diverged => "diverged",
            Outcome::NonFinite => "nonfin",
            Outcome::IntegratorLimit => "int.lim",
        }
    }

    /// Stable: bounded, with or without a sustained oscillation. Everything else is unstable,
    /// undecided or stopped.
    pub fn is_stable(self) -> bool {
        matches!(self, Outcome::Bounded | Outcome::LimitCycle)
    }
}

/// Oscillations of e in the last fifth of the run are compared with the fifth before when
/// their amplitude exceeds this fraction of the reference model's peak ‖xm‖.
const GROWTH_FLOOR: f64 = 1e-6;

/// How the runs table stores a scalar metric.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stored {
    /// A Float64 column, never null.
    Number,
    /// A Float64 column, null where the value is not finite (NaN: the metric does not apply to
    /// the run).
    NumberOrNull,
    /// An Int64 column: a count.
    Count,
}

/// A scalar metric as `run_metrics!` declares it: its name (the field's, the column's, and
/// what campaign files, gates and the summary call it), unit, meaning, how the runs table
/// stores it, and its value in a run (as [`RunMetrics::get`] gives it).
#[derive(Clone, Copy, Debug)]
pub struct Metric {
    pub name: &'static str,
    /// Empty for none.
    pub unit: &'static str,
    pub doc: &'static str,
    pub stored: Stored,
    pub value: fn(&RunMetrics) -> f64,
}

/// The type of a declared metric, as [`Stored`] says it.
macro_rules! stored {
    (f64) => {
        Stored::Number
    };
    (f64 or null) => {
        Stored::NumberOrNull
    };
    (u32) => {
        Stored::Count
    };
}

/// Declares [`RunMetrics`]: its scalar metrics, one a line, then its other fields.
///
/// A line `name: type, "unit", "doc";` makes the field `name` (documented by `doc`), its entry
/// in [`RunMetrics::METRICS`] and so its name in [`RunMetrics::NAMES`], its value by
/// [`RunMetrics::get`] and its column of the runs table (see `src/table/runs.rs`), in the
/// order of the lines. `type` is `f64` (a column never null), `f64 or null` (NaN in the struct
/// where the table has null: the metric does not apply to the run) or `u32` (a count).
macro_rules! run_metrics {
    (
        scalars {
            $($name:ident: $ty:ident $(or $null:ident)?, $unit:literal, $doc:literal;)*
        }
        others {
            $($(#[$attr:meta])* $field:ident: $field_ty:ty,)*
        }
    ) => {
        /// The metrics of one run: the scalar metrics (one a line in `run_metrics!`'s
        /// table), then what else a run gives.
        #[derive(Clone, Debug, PartialEq)]
        pub struct RunMetrics {
            $(#[doc = $doc] pub $name: $ty,)*
            $($(#[$attr])* pub $field: $field_ty,)*
        }

        impl RunMetrics {
            /// The scalar metrics, in the order of their columns.
            pub const METRICS: [Metric; [$(stringify!($name)),*].len()] = [$(Metric {
                name: stringify!($name),
                unit: $unit,
                doc: $doc,
                stored: stored!($ty $(or $null)?),
                value: |m| f64::from(m.$name),
            }),*];

            /// Names of the scalar metrics, as the result tables and campaign files spell them.
            pub const NAMES: [&'static str; Self::METRICS.len()] = [$(stringify!($name)),*];
        }
    };
}

// The metrics of a run. To add one: a line here, and its computation in `lanes.rs` (the
// kernel's recorder, which every path flies) and `Recorder` below; docs/adding-a-metric.md.
run_metrics! {
    scalars {
        ise_theta: f64, "rad^2 s", "integral of (theta_m - theta)^2 dt, the tracked state's squared error";
        l2_e: f64, "state units s^0.5", "sqrt of the integral of e'e dt, e = xm - x";
        max_abs_e: f64, "state units", "largest |e_i| over time and states";
        max_abs_e_window: f64 or null, "state units", "largest |e_i| over time and states in the verdict's evaluation window (verdict_window_s); null when the run stopped early";
        max_abs_theta_error_rad: f64, "rad", "largest |theta_m - theta|";
        max_abs_q: f64, "rad/s", "largest |q|, the pitch rate (the plant's rate state)";
        max_abs_u: f64, "rad", "largest |u|, the elevator command after actuator limits";
        max_abs_du_rad_s: f64, "rad/s", "largest control rate |u_k - u_(k-1)| / dt";
        ultimate_bound_e: f64 or null, "state units", "ultimate-bound estimate: largest |e| over the last fifth of the run; null when it stopped early";
        rho_bound: f64 or null, "state units", "Theorem 1's ultimate bound rho (eq. 13) with the run's smallest lambda_min(gamma); null where the theorem does not cover the run";
        hf_index_q: f64 or null, "", "fraction of the energy of q above the reference model's bandwidth (2nd-order high-pass)";
        hf_index_u: f64 or null, "", "fraction of the energy of u above the reference model's bandwidth";
        theta_error_norm_final: f64, "", "Frobenius norm of theta - theta* at the end";
        gamma_norm_final: f64, "", "Frobenius norm of the adaptive gain the law used at the end";
        oscillation_growth: f64 or null, "", "oscillation amplitude of e in the last fifth over the fifth before (descriptive: the outcome comes from the verdict); null when not measurable";
        growth_rate_per_s: f64 or null, "1/s", "the verdict's growth rate of a small perturbation (the twin's distance) over its evaluation window; null when the run stopped early";
        growth_rate_se_per_s: f64 or null, "1/s", "standard error of growth_rate_per_s: a rate is growth when it exceeds the growth threshold (the reference model's bandwidth / 1200; 0.0010 /s on the paper's aircraft) by 5.2 standard errors, and bounded when 1.44 standard errors above it stay below the threshold or ln 10 over the window; null when the run stopped early";
        verdict_window_s: f64 or null, "s", "length of the verdict's evaluation window: the span after the last plant change less its first quarter; null when the run stopped early";
        gamma_growth_per_s: f64 or null, "1/s", "growth of the adaptive gain over the evaluation window: (ln |gamma| at the end - ln |gamma| at the window's start) / window, Frobenius norms before normalization; null when the run stopped early";
        theta_growth_per_s: f64 or null, "1/s", "growth of the adaptive parameters over the evaluation window, as gamma_growth_per_s of |theta|";
        saturated_share: f64 or null, "", "share of the evaluation window's samples with an input at its position limit; null when the run stopped early";
        limit_cycle_amplitude_rad: f64 or null, "rad", "amplitude of a limit cycle in the tracked state's error; null unless the outcome is limit_cycle";
        limit_cycle_frequency_hz: f64 or null, "Hz", "frequency of a limit cycle; null unless the outcome is limit_cycle";
        stiffness_max_per_s: f64, "1/s", "largest estimated |eigenvalue| of the loop's fast modes (the adaptive law's stiffness)";
        substeps_max: u32, "", "most sub-steps one step needed to integrate the law stably (1: never too stiff for dt)";
        dt_needed_s: f64 or null, "s", "with outcome integrator_limit, the step that would have integrated the law stably; null otherwise";
        resets: u32, "", "gain resets that fired (eq. 40)";
        t_end_s: f64, "s", "time the run ended: its duration (longer when it was extended), or when it diverged";
    }
    others {
        /// Why `rho_bound` is NaN: the first condition of Theorem 1 the run breaks; `None`
        /// when it is given.
        rho_bound_note: Option<&'static str>,
        /// Θ at the end (m × p, column-major).
        theta_final: Vec<f64>,
        /// The gain the law used at the end (Γ, or Γ / (1 + Φᵀ R Φ) with normalization), m × m.
        gamma_final: Vec<f64>,
        /// Why the verdict is `undecided` (see [`verdict::Unsettled`]); `None` otherwise.
        undecided_reason: Option<&'static str>,
        /// With `[sim] extend_until_decided_s`, why the run flew past the campaign's duration:
        /// the undecided reason of its last shorter flight; `None` when it did not.
        extended_because: Option<&'static str>,
        outcome: Outcome,
    }
}

impl RunMetrics {
    /// A scalar metric by name.
    pub fn get(&self, name: &str) -> Option<f64> {
        Self::METRICS
            .iter()
            .find(|m| m.name == name)
            .map(|m| (m.value)(self))
    }
}

/// Flies `flights` in the batched kernel, blocks of compatible flights in lockstep and the
/// blocks in parallel, and returns their metrics in order.
pub fn measure_all(flights: &[Flight], config: &SimConfig) -> Vec<RunMetrics> {
    measure_all_on(Isa::preferred(), flights, config)
}

/// [`measure_all`] on a given instruction set. With `extend_until_decided_s`, the undecided
/// runs fly again, together, for twice as long (at most that), until none is undecided or
/// they reach it; an extended run's metrics are those of its longest flight.
pub fn measure_all_on(isa: Isa, flights: &[Flight], config: &SimConfig) -> Vec<RunMetrics> {
    let mut out = fly_all_on(isa, flights, config);
    let Some(longest) = config.extend_until_decided_s else {
        return out;
    };
    let mut duration = config.duration_s;
    while duration < longest {
        let undecided: Vec<usize> = (0..out.len())
            .filter(|&i| out[i].outcome == Outcome::Undecided)
            .collect();
        if undecided.is_empty() {
            break;
        }
        duration = (2.0 * duration).min(longest);
        let longer = SimConfig {
            duration_s: duration,
            ..config.clone()
        };
        let again: Vec<Flight> = undecided.iter().map(|&i| flights[i].clone()).collect();
        for (&i, mut m) in undecided.iter().zip(fly_all_on(isa, &again, &longer)) {
            m.extended_because = out[i].undecided_reason;
            out[i] = m;
        }
    }
    out
}

/// Flies `flights` for `config`'s duration.
fn fly_all_on(isa: Isa, flights: &[Flight], config: &SimConfig) -> Vec<RunMetrics> {
    // Flights that can share a block, in order: each group a list of indices.
    let mut groups: Vec<Vec<usize>> = Vec::new();
    for (i, f) in flights.iter().enumerate() {
        match groups
            .iter_mut()
            .find(|g| kernel::compatible(&flights[g[0]], f))
        {
            Some(g) => g.push(i),
            None => groups.push(vec![i]),
        }
    }
    let blocks: Vec<&[usize]> = groups.iter().flat_map(|g| g.chunks(isa.width())).collect();
    let flown: Vec<Vec<RunMetrics>> = blocks
        .par_iter()
        .map(|block| {
            let lanes: Vec<&Flight> = block.iter().map(|&i| &flights[i]).collect();
            lanes[0]
                .controller
                .law
                .def()
                .measure_block(Width::Of(isa), &lanes, config, Vec::new())
        })
        .collect();
    let mut out: Vec<Option<RunMetrics>> = vec![None; flights.len()];
    for (block, metrics) in blocks.iter().zip(flown) {
        for (&i, m) in block.iter().zip(metrics) {
            out[i] = Some(m);
        }
    }
    out.into_iter()
        .map(|m| m.expect("every flight flown"))
        .collect()
}

/// How wide a block flies: the width of an instruction set, or one lane.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Width {
    Of(Isa),
    One,
}

/// Flies a block of compatible flights of law `L` (at most `width` lanes) in the
/// batched kernel and returns their metrics; `observers` see the samples of the first lanes.
/// [`crate::law::LawDef::measure_block`] calls it for each law, so that a law defined
/// anywhere, a test included, flies in the kernel.
pub fn measure_block<L: AdaptiveLaw>(
    width: Width,
    flights: &[&Flight],
    config: &SimConfig,
    observers: Vec<&mut dyn Observer>,
) -> Vec<RunMetrics> {
    let job = Measure::<L> {
        flights,
        config,
        observers,
        law: std::marker::PhantomData,
    };
    match width {
        Width::Of(isa) => kernel::run(isa, flights[0], job),
        Width::One => kernel::run_one_lane(flights[0], job),
    }
}

/// A block's metrics, accumulated in its lanes, and observers of its first lanes' samples.
struct Measure<'a, 'o, L> {
    flights: &'a [&'a Flight],
    config: &'a SimConfig,
    observers: Vec<&'o mut dyn Observer>,
    law: std::marker::PhantomData<L>,
}

impl<L: AdaptiveLaw> kernel::Job for Measure<'_, '_, L> {
    type Output = Vec<RunMetrics>;

    #[inline(always)]
    fn fly<const W: usize, S: Shape<W>>(self, shape: S) -> Vec<RunMetrics> {
        let mut recorder = LaneRecorder::<W>::new(self.flights, self.config, self.observers);
        let flown = kernel::fly::<W, S, L, _>(self.flights, self.config, shape, &mut recorder);
        recorder.finish(&flown)
    }
}

/// Flies `flight` and returns its metrics; `also` sees every sample too (a trace, or `()`).
/// It flies in the batched kernel as a block of one, so that one run gives the same numbers
/// as it does in a campaign.
///
/// Not generic, so that the kernel is compiled once, in this crate.
pub fn measure(flight: &Flight, config: &SimConfig, also: &mut dyn Observer) -> RunMetrics {
    measure_on(Width::Of(Isa::preferred()), flight, config, also)
}

/// Flies `flight` on a block of one lane: the same closed loop, one number where the kernel
/// has a vector of them (the same numbers, bit for bit).
pub fn measure_scalar(flight: &Flight, config: &SimConfig, also: &mut dyn Observer) -> RunMetrics {
    measure_on(Width::One, flight, config, also)
}

fn measure_on(
    width: Width,
    flight: &Flight,
    config: &SimConfig,
    also: &mut dyn Observer,
) -> RunMetrics {
    if let Some(longest) = config.extend_until_decided_s {
        // How long the run flies, then that flight again for the observer.
        let mut at = SimConfig {
            extend_until_decided_s: None,
            ..config.clone()
        };
        let mut because = None;
        while at.duration_s < longest {
            let m = measure_on(width, flight, &at, &mut ());
            if m.outcome != Outcome::Undecided {
                break;
            }
            because = m.undecided_reason;
            at.duration_s = (2.0 * at.duration_s).min(longest);
        }
        let mut m = measure_on(width, flight, &at, also);
        m.extended_because = because;
        return m;
    }
    let blocks = flight
        .controller
        .law
        .def()
        .measure_block(width, &[flight], config, vec![also]);
    let [metrics] = <[RunMetrics; 1]>::try_from(blocks).expect("one flight, one result");
    metrics
}

/// A second-order Butterworth high-pass filter (bilinear transform, prewarped): its
/// coefficients, and the energy of its input and output (filtered in lanes by the recorder).
#[derive(Clone, Copy, Debug)]
struct HighPass {
    b: [f64; 3],
    a: [f64; 2],
    energy_in: f64,
    energy_out: f64,
    valid: bool,
}

impl HighPass {
    fn new(cutoff_rad_s: f64, dt: f64) -> Self {
        let valid = cutoff_rad_s * dt < std::f64::consts::PI;
        let k = (0.5 * cutoff_rad_s * dt).tan();
        let sqrt2 = std::f64::consts::SQRT_2;
        let norm = 1.0 / (1.0 + sqrt2 * k + k * k);
        HighPass {
            b: [norm, -2.0 * norm, norm],
            a: [2.0 * (k * k - 1.0) * norm, (1.0 - sqrt2 * k + k * k) * norm],
            energy_in: 0.0,
            energy_out: 0.0,
            valid,
        }
    }

    /// Output energy over input energy; NaN for a signal that is zero throughout, or when the
    /// cutoff is past the Nyquist frequency of the step (nothing to measure above it).
    fn index(&self) -> f64 {
        if self.energy_in > 0.0 && self.valid {
            self.energy_out / self.energy_in
        } else {
            f64::NAN
        }
    }
}

/// One run's totals, handed over by the lane recorder, and what finishing them needs.
pub(crate) struct Recorder {
    tracked: usize,
    rate: usize,
    ise: f64,
    e2: f64,
    max_abs_e: f64,
    max_abs_e_window: f64,
    max_abs_theta_error: f64,
    max_abs_q: f64,
    max_abs_u: f64,
    max_abs_du: f64,
    ultimate_bound: f64,
    max_xm_norm: f64,
    /// Per-component (min, max) of e in the fifth before last and the last fifth.
    windows: [Vec<(f64, f64)>; 2],
    hf_q: HighPass,
    hf_u: HighPass,
    theorem: Theorem,
    verdict: Verdict,
    theta: Vec<f64>,
    theta_star: Vec<f64>,
    gamma: Vec<f64>,
    gamma_raw: Vec<f64>,
}

impl Recorder {
    /// A recorder for `flight` flown with `config`.
    pub fn new(flight: &Flight, config: &SimConfig) -> Self {
        let plant = &flight.model.plant;
        let cutoff = flight.model.design.reference_bandwidth_rad_s;
        Recorder {
            tracked: plant.tracked,
            rate: plant.rate,
            ise: 0.0,
            e2: 0.0,
            max_abs_e: 0.0,
            max_abs_e_window: 0.0,
            max_abs_theta_error: 0.0,
            max_abs_q: 0.0,
            max_abs_u: 0.0,
            max_abs_du: 0.0,
            ultimate_bound: 0.0,
            max_xm_norm: 0.0,
            windows: [Vec::new(), Vec::new()],
            hf_q: HighPass::new(cutoff, config.dt_s),
            hf_u: HighPass::new(cutoff, config.dt_s),
            theorem: Theorem::new(flight),
            verdict: Verdict::new(
                config.duration_s,
                config.dt_s,
                flight.last_plant_change_s(config.duration_s),
                &flight.command,
                flight.model.design.reference_bandwidth_rad_s,
            ),
            theta: Vec::new(),
            theta_star: Vec::new(),
            gamma: Vec::new(),
            gamma_raw: Vec::new(),
        }
    }

    /// The metrics once the run is over.
    pub fn finish(self, flown: &Flown) -> RunMetrics {
        let amplitude = |w: &Vec<(f64, f64)>| {
            w.iter()
                .map(|(lo, hi)| (0.5 * (hi - lo)).powi(2))
                .sum::<f64>()
                .sqrt()
        };
        let floor = GROWTH_FLOOR * self.max_xm_norm;
        let (previous, last) = (amplitude(&self.windows[0]), amplitude(&self.windows[1]));
        let measurable = flown.stop == Stop::Completed && previous > floor && last > floor;
        let oscillation_growth = if measurable {
            last / previous
        } else {
            f64::NAN
        };
        let completed = flown.stop == Stop::Completed;
        let norm = |v: &mut dyn Iterator<Item = f64>| v.map(|x| x * x).sum::<f64>().sqrt();
        let end = Adaptation {
            theta_norm: norm(&mut self.theta.iter().copied()),
            gamma_norm: norm(&mut self.gamma_raw.iter().copied()),
        };
        let findings = completed.then(|| self.verdict.finish(end));
        let outcome = match (flown.stop, findings.map(|f| f.stability)) {
            (Stop::Diverged, _) => Outcome::Diverged,
            (Stop::NonFinite, _) => Outcome::NonFinite,
            (Stop::IntegratorLimit, _) => Outcome::IntegratorLimit,
            (Stop::Completed, Some(Stability::Unstable)) => Outcome::GrowingOscillation,
            (Stop::Completed, Some(Stability::Undecided(_))) => Outcome::Undecided,
            (Stop::Completed, Some(Stability::LimitCycle { .. })) => Outcome::LimitCycle,
            (Stop::Completed, _) => Outcome::Bounded,
        };
        let (limit_cycle_amplitude_rad, limit_cycle_frequency_hz) =
            match findings.map(|f| f.stability) {
                Some(Stability::LimitCycle {
                    amplitude,
                    frequency_hz,
                }) => (amplitude, frequency_hz),
                _ => (f64::NAN, f64::NAN),
            };
        let rho = if completed {
            self.theorem.rho(&self.gamma_raw)
        } else {
            Err("the run stopped early")
        };
        let undecided_reason = match findings.map(|f| f.stability) {
            Some(Stability::Undecided(why)) => Some(why.as_str()),
            _ => None,
        };
        let finding = |f: fn(&verdict::Findings) -> f64| findings.as_ref().map_or(f64::NAN, f);
        // A state gone non-finite stops the run before the sample is taken in: its error and
        // sizes at the stop were not finite, so their integrals and peaks are +inf. A law too
        // stiff to integrate stops the run with the rest of it unknown: NaN, which gates and
        // the summary rank worst. Never what the samples before the stop sum to (zero at the
        // first step).
        let blown = |v: f64| match flown.stop {
            Stop::NonFinite => f64::INFINITY,
            Stop::IntegratorLimit => f64::NAN,
            _ => v,
        };
        RunMetrics {
            ise_theta: blown(self.ise),
            l2_e: blown(self.e2.sqrt()),
            max_abs_e: blown(self.max_abs_e),
            max_abs_e_window: if completed {
                self.max_abs_e_window
            } else {
                f64::NAN
            },
            max_abs_theta_error_rad: blown(self.max_abs_theta_error),
            max_abs_q: blown(self.max_abs_q),
            max_abs_u: blown(self.max_abs_u),
            max_abs_du_rad_s: blown(self.max_abs_du),
            ultimate_bound_e: if completed {
                self.ultimate_bound
            } else {
                f64::NAN
            },
            rho_bound: rho.unwrap_or(f64::NAN),
            rho_bound_note: rho.err(),
            hf_index_q: self.hf_q.index(),
            hf_index_u: self.hf_u.index(),
            theta_error_norm_final: norm(
                &mut self.theta.iter().zip(&self.theta_star).map(|(a, b)| a - b),
            ),
            gamma_norm_final: norm(&mut self.gamma.iter().copied()),
            theta_final: self.theta,
            gamma_final: self.gamma,
            oscillation_growth,
            growth_rate_per_s: findings.map_or(f64::NAN, |f| f.growth_rate),
            growth_rate_se_per_s: findings.map_or(f64::NAN, |f| f.growth_rate_se),
            verdict_window_s: findings.map_or(f64::NAN, |f| f.window_s),
            undecided_reason,
            gamma_growth_per_s: finding(|f| f.gamma_growth_per_s),
            theta_growth_per_s: finding(|f| f.theta_growth_per_s),
            saturated_share: finding(|f| f.saturated_share),
            extended_because: None,
            limit_cycle_amplitude_rad,
            limit_cycle_frequency_hz,
            stiffness_max_per_s: flown.stiffness_max,
            substeps_max: flown.substeps_max,
            dt_needed_s: flown.dt_needed_s.unwrap_or(f64::NAN),
            outcome,
            t_end_s: flown.t_end_s,
            resets: flown.resets,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_metrics_are_listed_once_each() {
        let names: Vec<&str> = RunMetrics::METRICS.iter().map(|m| m.name).collect();
        assert_eq!(names, RunMetrics::NAMES);
        for (i, name) in names.iter().enumerate() {
            assert!(!names[..i].contains(name), "{name} is declared twice");
            assert!(!RunMetrics::METRICS[i].doc.is_empty(), "{name} has no doc");
        }
    }

    /// `get(name)` is the field `name`: the struct's derived Debug, which names each field as
    /// the compiler has it, shows the same value.
    #[test]
    fn get_gives_each_metric_its_own_field() {
        use crate::law::preset;
        use crate::model::Model;
        use crate::sim::{Command, Integrator};
        let flight = Flight::new(
            Model::gtm_pitch(1.2),
            preset("mrac").unwrap(),
            0.04,
            Command::step(0.1),
        );
        let config = SimConfig::new(2.0, 0.001, Integrator::Rk4).unwrap();
        let m = measure(&flight, &config, &mut ());
        let debug = format!("{m:?}");
        for name in RunMetrics::NAMES {
            let (_, after) = debug
                .split_once(&format!(" {name}: "))
                .unwrap_or_else(|| panic!("no field {name} in {debug}"));
            let shown = after.split([',', ' ']).next().unwrap();
            let field: f64 = shown.parse().unwrap();
            let got = m.get(name).unwrap();
            assert!(
                got.to_bits() == field.to_bits() || (got.is_nan() && field.is_nan()),
                "get({name}) is {got}, the field {shown}"
            );
        }
        assert_eq!(m.get("max_abs_e"), Some(m.max_abs_e));
        assert_eq!(m.get("resets"), Some(f64::from(m.resets)));
        assert_eq!(m.get("theta_final"), None);
        assert_eq!(m.get("no_such_metric"), None);
    }

    #[test]
    fn high_pass_separates_slow_from_fast_signals() {
        let dt = 0.001;
        let energy = |omega: f64| {
            let mut f = HighPass::new(1.5, dt);
            let mut lanes = lanes::HighPassLanes::<1>::new(&f);
            for k in 0..200_000 {
                lanes.push(crate::sim::kernel::Lanes([(omega * k as f64 * dt).sin()]));
            }
            lanes.finish(0, &mut f);
            f.index()
        };
        // A Butterworth high-pass has |H|² = w⁴ / (w⁴ + wc⁴): 1/2 at the cutoff.
        assert!((energy(1.5) - 0.5).abs() < 0.01, "{}", energy(1.5));
        assert!(energy(0.15) < 1e-3);
        assert!(energy(30.0) > 0.99);
    }
}

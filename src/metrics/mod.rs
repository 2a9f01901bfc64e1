//! Per-run metrics from the samples of a closed loop, and the run's outcome.
//!
//! The outcome says whether the loop is stable ([`verdict`]): `bounded`, `limit_cycle` (a
//! sustained oscillation), `growing_oscillation` (unstable, not yet diverged), `undecided` (the
//! data show neither, with the reason; with `extend_until_decided_s` such a run flies again,
//! longer), or how it stopped: `diverged` (‖x‖ past the bound), `non_finite`,
//! `integrator_limit` (the law too stiff to integrate even in sub-steps).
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

/// The metrics of one run.
#[derive(Clone, Debug, PartialEq)]
pub struct RunMetrics {
    /// ∫ (θm - θ)² dt over the tracked state (rad² s).
    pub ise_theta: f64,
    /// sqrt(∫ eᵀ e dt).
    pub l2_e: f64,
    /// max over time and components of |e_i|.
    pub max_abs_e: f64,
    /// max |θm - θ| of the tracked state (rad).
    pub max_abs_theta_error_rad: f64,
    /// max |q| of the rate state (rad/s).
    pub max_abs_q: f64,
    /// max |u| over time and inputs, after the actuator (rad).
    pub max_abs_u: f64,
    /// max |u_k - u_(k-1)| / dt (rad/s).
    pub max_abs_du_rad_s: f64,
    /// Ultimate-bound estimate: max ‖e‖ over the last fifth of the run.
    pub ultimate_bound_e: f64,
    /// Theorem 1's ultimate bound ρ (eq. 13) with the run's smallest λmin(Γ); NaN where the
    /// theorem does not cover the run, with the reason in `rho_bound_note`.
    pub rho_bound: f64,
    pub rho_bound_note: Option<&'static str>,
    /// Fraction of the energy of q above the reference model's bandwidth.
    pub hf_index_q: f64,
    /// Fraction of the energy of u above the reference model's bandwidth.
    pub hf_index_u: f64,
    /// Θ at the end (m × p, column-major).
    pub theta_final: Vec<f64>,
    /// Frobenius norm of Θ - Θ* at the end (Θ* in effect then).
    pub theta_error_norm_final: f64,
    /// The gain the law used at the end (Γ, or Γ / (1 + Φᵀ R Φ) with normalization), m × m.
    pub gamma_final: Vec<f64>,
    /// Frobenius norm of `gamma_final`.
    pub gamma_norm_final: f64,
    /// Oscillation amplitude of e in the last fifth over that of the fifth before (NaN when the
    /// run stopped early or did not oscillate measurably); descriptive, not the verdict.
    pub oscillation_growth: f64,
    /// The verdict's growth rate of a small perturbation over its evaluation window (1/s; NaN
    /// when the run stopped early or the window was too short).
    pub growth_rate_per_s: f64,
    /// The growth rate's standard error (1/s): rates within a few of it are not resolved.
    pub growth_rate_se_per_s: f64,
    /// Length of the verdict's evaluation window (s).
    pub verdict_window_s: f64,
    /// Why the verdict is `undecided` (see [`verdict::Unsettled`]); `None` otherwise.
    pub undecided_reason: Option<&'static str>,
    /// Growth of ‖Γ‖ (before normalization) and of ‖Θ‖ over the evaluation window: (ln of the
    /// end's norm - ln of the window start's) / window (1/s; NaN when the run stopped early or
    /// a norm is 0). β > 0 makes ‖Γ‖ grow at up to β.
    pub gamma_growth_per_s: f64,
    pub theta_growth_per_s: f64,
    /// Share of the evaluation window's samples with an input at its position limit
    /// (NaN when the run stopped early).
    pub saturated_share: f64,
    /// With `[sim] extend_until_decided_s`, why the run flew past the campaign's duration: the
    /// undecided reason of its last shorter flight; `None` when it did not.
    pub extended_because: Option<&'static str>,
    /// A limit cycle's amplitude in the tracked state (rad) and frequency (Hz); NaN otherwise.
    pub limit_cycle_amplitude_rad: f64,
    pub limit_cycle_frequency_hz: f64,
    /// Largest estimated |λ| of the loop's fast modes (1/s), most sub-steps a step needed, and
    /// with `integrator_limit` the step that would have been stable (s; NaN otherwise).
    pub stiffness_max_per_s: f64,
    pub substeps_max: u32,
    pub dt_needed_s: f64,
    pub outcome: Outcome,
    pub t_end_s: f64,
    /// Gain resets (eq. 40) that fired.
    pub resets: u32,
}

impl RunMetrics {
    /// Names of the scalar metrics, as the result tables and campaign files spell them.
    pub const NAMES: [&'static str; 27] = [
        "ise_theta",
        "l2_e",
        "max_abs_e",
        "max_abs_theta_error_rad",
        "max_abs_q",
        "max_abs_u",
        "max_abs_du_rad_s",
        "ultimate_bound_e",
        "rho_bound",
        "hf_index_q",
        "hf_index_u",
        "theta_error_norm_final",
        "gamma_norm_final",
        "oscillation_growth",
        "growth_rate_per_s",
        "growth_rate_se_per_s",
        "verdict_window_s",
        "gamma_growth_per_s",
        "theta_growth_per_s",
        "saturated_share",
        "limit_cycle_amplitude_rad",
        "limit_cycle_frequency_hz",
        "stiffness_max_per_s",
        "substeps_max",
        "dt_needed_s",
        "resets",
        "t_end_s",
    ];

    /// A scalar metric by name.
    pub fn get(&self, name: &str) -> Option<f64> {
        Some(match name {
            "ise_theta" => self.ise_theta,
            "l2_e" => self.l2_e,
            "max_abs_e" => self.max_abs_e,
            "max_abs_theta_error_rad" => self.max_abs_theta_error_rad,
            "max_abs_q" => self.max_abs_q,
            "max_abs_u" => self.max_abs_u,
            "max_abs_du_rad_s" => self.max_abs_du_rad_s,
            "ultimate_bound_e" => self.ultimate_bound_e,
            "rho_bound" => self.rho_bound,
            "hf_index_q" => self.hf_index_q,
            "hf_index_u" => self.hf_index_u,
            "theta_error_norm_final" => self.theta_error_norm_final,
            "gamma_norm_final" => self.gamma_norm_final,
            "oscillation_growth" => self.oscillation_growth,
            "growth_rate_per_s" => self.growth_rate_per_s,
            "growth_rate_se_per_s" => self.growth_rate_se_per_s,
            "verdict_window_s" => self.verdict_window_s,
            "gamma_growth_per_s" => self.gamma_growth_per_s,
            "theta_growth_per_s" => self.theta_growth_per_s,
            "saturated_share" => self.saturated_share,
            "limit_cycle_amplitude_rad" => self.limit_cycle_amplitude_rad,
            "limit_cycle_frequency_hz" => self.limit_cycle_frequency_hz,
            "stiffness_max_per_s" => self.stiffness_max_per_s,
            "substeps_max" => f64::from(self.substeps_max),
            "dt_needed_s" => self.dt_needed_s,
            "resets" => f64::from(self.resets),
            "t_end_s" => self.t_end_s,
            _ => return None,
        })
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
        RunMetrics {
            ise_theta: self.ise,
            l2_e: self.e2.sqrt(),
            max_abs_e: self.max_abs_e,
            max_abs_theta_error_rad: self.max_abs_theta_error,
            max_abs_q: self.max_abs_q,
            max_abs_u: self.max_abs_u,
            max_abs_du_rad_s: self.max_abs_du,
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

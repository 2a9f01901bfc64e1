//! Is the closed loop stable? The verdict of a run, from its twin and its own oscillation.
//!
//! **Instability.** The simulator flies a twin of the loop a tiny distance away, injected at
//! t = 0 and again at every change of the plant (see [`crate::sim::kernel`]); it sees the
//! same command and noise, so its distance from the loop grows or decays as a perturbation of
//! the loop does, and for a linear loop at the rate of its rightmost pole. The verdict fits
//! that rate, λ, with its standard error, over the *evaluation window*: the span after the
//! last change of the plant, without its first quarter (where faster modes still decay). The
//! fit is the slope of the distance's peaks in [`SEGMENTS`] segments of the window: peaks, so
//! that an oscillating distance (a rotating mode) is read at its envelope.
//!
//! **The loop's own scale.** What counts as growth is relative to the loop: the growth
//! threshold is [`GROWTH_TOL_PER_BANDWIDTH`] times the reference model's bandwidth ω (0.0010 /s
//! on the paper's aircraft, whose ω is 1.209 rad/s), and the shortest window that decides
//! anything [`MIN_WINDOW_RAD`] / ω (2.5 s there). A loop ten times slower has ten times the
//! time constants, its rightmost pole moves ten times less per percent of delay, and it is
//! judged as sharply relative to its own margin.
//!
//! **The decision needs evidence either way.**
//!
//! - `growing_oscillation`: the data show growth, λ − [`SIGNIFICANCE_T`] SE above the
//!   threshold, and the perturbation grew at least twofold over the window;
//! - `limit_cycle`: a sustained, regular oscillation (below) that the loop holds by itself: not
//!   a harmonic of a periodic command, and not a damped mode the command keeps exciting (the
//!   twin shows a damped mode decaying, λ + [`BOUND_T`] SE below minus the threshold; a limit
//!   cycle is neutral);
//! - `bounded`: the data show the loop is not growing, the upper bound λ + [`BOUND_T`] SE below
//!   the threshold or below [`BOUNDED_GROWTH`] over the window, whichever is larger, with the
//!   actuator off its limits and the adaptive gain not drifting;
//! - `undecided` otherwise, with the reason ([`Unsettled`]): a window too short, growth too
//!   little to decide in the run's length, a rate the data do not resolve either way, an
//!   actuator held at its limits by an oscillation that does not decay, or an adaptive gain
//!   growing without bound (‖Γ‖ past every value it had before the window and doubled over
//!   it: the run is bounded only because it is short).
//!
//! An adaptive loop has neutral directions (Θ need not converge): a perturbation along them
//! neither grows nor decays, λ ≈ 0, which is not instability. The distance is measured over x
//! and Θ together, so the neutral part keeps it flat rather than letting noise-driven
//! wobbles of x alone look like growth.
//!
//! **Limit cycle.** A sustained oscillation of the rate state's tracking error, e_q = qm - q
//! (the rate shows an oscillation that commands barely move, where the attitude drifts with
//! every stick input), over the evaluation window: at least [`MIN_CYCLES`] cycles between
//! upward crossings of its mean, with periods that vary by less than 10 % and amplitudes by
//! less than 20 % (a noise-driven response is irregular), the mean amplitude of the last third
//! of the cycles at least 90 % of the first third's (not decaying). Its amplitude is that of
//! the tracked state's error e_θ = θm - θ at the cycle's frequency, over whole periods (one bin
//! of a discrete Fourier transform), in the tracked state's unit.

use crate::sim::Command;

/// Growth rates at or below this multiple of the reference model's bandwidth are not
/// instability: neutral directions, numerical rest, and a loop within about 0.5 ms of its
/// delay margin on the paper's aircraft (0.0010 /s there; its rightmost pole moves by about
/// 0.002 /s per ms of delay near the margin).
pub const GROWTH_TOL_PER_BANDWIDTH: f64 = 1.0 / 1200.0;

/// The shortest evaluation window that decides anything, in radians of the reference model's
/// bandwidth (2.5 s on the paper's aircraft).
pub const MIN_WINDOW_RAD: f64 = 3.0;

/// The evaluation window is cut into this many segments; the growth rate is the slope of
/// their peak log-distances.
pub const SEGMENTS: usize = 8;

/// Growth is shown when the fitted rate exceeds the threshold by this many standard errors:
/// Student's t at 99.9 % one-sided for the fit's 6 degrees of freedom. A linear loop's
/// distance is smooth, so its standard error is small and its rate resolved finely; an
/// adaptive loop's jumps with every command, and only growth well beyond that counts.
pub const SIGNIFICANCE_T: f64 = 5.208;

/// The upper (or lower) confidence bound on the rate that shows a loop is not growing (or is
/// decaying): Student's t at 90 % one-sided for 6 degrees of freedom.
pub const BOUND_T: f64 = 1.440;

/// Least growth of the perturbation over the window (as a natural log, ln 2) that decides an
/// instability.
pub const DECISIVE_GROWTH: f64 = std::f64::consts::LN_2;

/// Growth over the window (as a natural log, ln 10) that the rate's upper bound must stay
/// below for `bounded`, where that is more than the threshold: a window resolves rates to
/// about the inverse of its length, and an adaptive loop's distance jumps with every command.
pub const BOUNDED_GROWTH: f64 = std::f64::consts::LN_10;

/// Share of the window's samples with an input at its position limit past which a loop
/// whose twin does not show it decaying is not `bounded`.
pub const SATURATED_SHARE: f64 = 0.05;

/// Fraction of the span after the last plant change skipped before the window.
pub const SETTLE_FRACTION: f64 = 0.25;

/// Fewest full cycles that make a limit cycle.
pub const MIN_CYCLES: usize = 6;

/// Most samples kept for the limit-cycle test; longer windows are decimated.
const MAX_SAMPLES: usize = 8192;

/// What the verdict says about a run that ran its whole duration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stability {
    Stable,
    Unstable,
    Undecided(Unsettled),
    LimitCycle { amplitude: f64, frequency_hz: f64 },
}

/// Why a run is undecided.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unsettled {
    /// The window is shorter than [`MIN_WINDOW_RAD`] / ω, or a segment of it saw no sample.
    ShortWindow,
    /// Growth is shown, but less than twofold over the window.
    SlowGrowth,
    /// The rate's confidence interval holds both growth and boundedness.
    Unresolved,
    /// An input is at its limit for much of the window and the twin does not show the loop
    /// decaying.
    Saturated,
    /// The adaptive gain is growing without bound.
    GainDrift,
}

impl Unsettled {
    /// As the runs table spells it.
    pub fn as_str(self) -> &'static str {
        match self {
            Unsettled::ShortWindow => "short_window",
            Unsettled::SlowGrowth => "slow_growth",
            Unsettled::Unresolved => "unresolved_rate",
            Unsettled::Saturated => "saturated",
            Unsettled::GainDrift => "gain_drift",
        }
    }
}

/// The verdict's findings: its decision and the numbers behind it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Findings {
    pub stability: Stability,
    /// The fitted growth rate λ (1/s) and its standard error; NaN when the window is too
    /// short.
    pub growth_rate: f64,
    pub growth_rate_se: f64,
    /// Length of the evaluation window (s).
    pub window_s: f64,
    /// (ln ‖Γ‖ at the end - ln ‖Γ‖ at the window's start) / window, and the same of Θ (1/s;
    /// Frobenius norms, Γ before normalization; NaN where a norm is 0).
    pub gamma_growth_per_s: f64,
    pub theta_growth_per_s: f64,
    /// Share of the window's samples with an input at its position limit.
    pub saturated_share: f64,
}

/// The adaptation's size at a sample: Frobenius norms of Θ and of Γ before normalization.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Adaptation {
    pub theta_norm: f64,
    pub gamma_norm: f64,
}

/// One sample, as [`Verdict::push`] takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Point {
    pub t: f64,
    /// The twin's log growth.
    pub twin_growth: f64,
    /// The tracked and rate states' errors.
    pub tracked_error: f64,
    pub rate_error: f64,
    /// Whether an input is at its position limit (a rate limit that noise keeps hitting says nothing of the loop).
    pub saturated: bool,
    pub adaptation: Adaptation,
}

/// Collects what the verdict needs, sample by sample.
pub struct Verdict {
    window_start: f64,
    window_s: f64,
    /// The growth threshold (1/s) and the shortest deciding window (s), from the loop's scale.
    growth_tol: f64,
    min_window_s: f64,
    /// Peak log-distance in each of the window's segments.
    peaks: [f64; SEGMENTS],
    /// e_θ and e_q in the window, every `decimate`-th sample.
    samples: Vec<Kept>,
    decimate: usize,
    /// Samples to pass before the next one kept.
    until_kept: usize,
    /// Samples in the window, and those with an input at a limit.
    in_window: u64,
    saturated: u64,
    /// Largest ‖Γ‖ before the window, and the adaptation at the window's first sample.
    gamma_peak_before: f64,
    at_window_start: Option<Adaptation>,
    /// Periodic commands have a fundamental; their harmonics are forced, not limit cycles.
    command_hz: Option<f64>,
}

impl Verdict {
    /// A verdict for a run of `duration_s` at `dt_s` whose plant last changes at
    /// `last_change_s`, flying `command`, of a loop whose reference model has the bandwidth
    /// `bandwidth_rad_s`.
    pub fn new(
        duration_s: f64,
        dt_s: f64,
        last_change_s: f64,
        command: &Command,
        bandwidth_rad_s: f64,
    ) -> Self {
        let span = (duration_s - last_change_s).max(0.0);
        let window_start = last_change_s + SETTLE_FRACTION * span;
        let window_s = duration_s - window_start;
        let steps = (window_s / dt_s).ceil() as usize + 1;
        Verdict {
            window_start,
            window_s,
            growth_tol: GROWTH_TOL_PER_BANDWIDTH * bandwidth_rad_s,
            min_window_s: MIN_WINDOW_RAD / bandwidth_rad_s,
            peaks: [f64::NEG_INFINITY; SEGMENTS],
            samples: Vec::new(),
            decimate: steps.div_ceil(MAX_SAMPLES).max(1),
            until_kept: 0,
            in_window: 0,
            saturated: 0,
            gamma_peak_before: 0.0,
            at_window_start: None,
            command_hz: command.fundamental_hz(),
        }
    }

    /// Takes one sample.
    pub fn push(&mut self, p: Point) {
        if p.t < self.window_start {
            self.before_window(p.adaptation.gamma_norm);
            return;
        }
        if self.at_window_start.is_none() {
            self.start_window(p.adaptation);
        }
        let segment = ((p.t - self.window_start) / self.window_s * SEGMENTS as f64) as usize;
        self.raise_peak(segment.min(SEGMENTS - 1), p.twin_growth);
        self.keep(p.t, p.tracked_error, p.rate_error, p.saturated);
    }

    /// Where the evaluation window starts (s), and its length (s).
    pub fn window_start(&self) -> f64 {
        self.window_start
    }

    pub fn window_s(&self) -> f64 {
        self.window_s
    }

    /// ‖Γ‖ at a sample before the window.
    pub(super) fn before_window(&mut self, gamma_norm: f64) {
        self.gamma_peak_before = self.gamma_peak_before.max(gamma_norm);
    }

    /// The adaptation at the window's first sample.
    pub(super) fn start_window(&mut self, a: Adaptation) {
        self.gamma_peak_before = self.gamma_peak_before.max(a.gamma_norm);
        self.at_window_start = Some(a);
    }

    /// A sample's log growth in segment `segment` of the window.
    pub(super) fn raise_peak(&mut self, segment: usize, twin_growth: f64) {
        let peak = &mut self.peaks[segment];
        *peak = peak.max(twin_growth);
    }

    /// A sample in the window: counted, and every `decimate`-th kept for the limit-cycle test.
    #[inline(always)]
    pub(super) fn keep(&mut self, t: f64, tracked: f64, rate: f64, saturated: bool) {
        self.in_window += 1;
        self.saturated += u64::from(saturated);
        if self.until_kept == 0 {
            self.samples.push(Kept { t, tracked, rate });
            self.until_kept = self.decimate;
        }
        self.until_kept -= 1;
    }

    /// The verdict on a run that ran its whole duration, whose adaptation is `end` at its
    /// last sample.
    pub fn finish(self, end: Adaptation) -> Findings {
        let (growth_rate, standard_error) = fit(&self.peaks, self.window_s);
        let start = self.at_window_start.unwrap_or_default();
        let per_window = |from: f64, to: f64| (to.ln() - from.ln()) / self.window_s;
        let gamma_growth = per_window(start.gamma_norm, end.gamma_norm);
        let theta_growth = per_window(start.theta_norm, end.theta_norm);
        let finite_or_nan = |v: f64| if v.is_finite() { v } else { f64::NAN };
        let saturated_share = if self.in_window > 0 {
            self.saturated as f64 / self.in_window as f64
        } else {
            f64::NAN
        };
        let stability = self.decide(growth_rate, standard_error, end, saturated_share);
        Findings {
            stability,
            growth_rate,
            growth_rate_se: standard_error,
            window_s: self.window_s,
            gamma_growth_per_s: finite_or_nan(gamma_growth),
            theta_growth_per_s: finite_or_nan(theta_growth),
            saturated_share,
        }
    }

    fn decide(&self, rate: f64, se: f64, end: Adaptation, saturated_share: f64) -> Stability {
        let tol = self.growth_tol;
        if self.window_s < self.min_window_s || rate.is_nan() {
            return Stability::Undecided(Unsettled::ShortWindow);
        }
        if rate - SIGNIFICANCE_T * se > tol {
            return if rate * self.window_s >= DECISIVE_GROWTH {
                Stability::Unstable
            } else {
                Stability::Undecided(Unsettled::SlowGrowth)
            };
        }
        let start = self.at_window_start.unwrap_or_default();
        // A new high of ‖Γ‖, twice its size at the window's start: not a reset's return.
        let drifting = end.gamma_norm > self.gamma_peak_before
            && end.gamma_norm >= 2.0 * start.gamma_norm
            && start.gamma_norm > 0.0;
        if drifting {
            return Stability::Undecided(Unsettled::GainDrift);
        }
        let upper = rate + BOUND_T * se;
        let decaying = upper < -tol;
        if !decaying
            && let Some((amplitude, frequency_hz)) = limit_cycle(&self.samples, self.command_hz)
        {
            return Stability::LimitCycle {
                amplitude,
                frequency_hz,
            };
        }
        if !decaying && saturated_share > SATURATED_SHARE {
            return Stability::Undecided(Unsettled::Saturated);
        }
        if upper < tol.max(BOUNDED_GROWTH / self.window_s) {
            Stability::Stable
        } else {
            Stability::Undecided(Unsettled::Unresolved)
        }
    }
}

/// The least-squares slope of the segments' peaks against the segments' midpoints, and its
/// standard error from the residuals; NaN when a segment saw no sample.
fn fit(peaks: &[f64; SEGMENTS], window_s: f64) -> (f64, f64) {
    if peaks.iter().any(|p| !p.is_finite()) {
        return (f64::NAN, f64::NAN);
    }
    let n = SEGMENTS as f64;
    let t = |i: usize| (i as f64 + 0.5) * window_s / n;
    let t_mean = (0..SEGMENTS).map(t).sum::<f64>() / n;
    let y_mean = peaks.iter().sum::<f64>() / n;
    let sxx: f64 = (0..SEGMENTS).map(|i| (t(i) - t_mean).powi(2)).sum();
    let sxy: f64 = (0..SEGMENTS)
        .map(|i| (t(i) - t_mean) * (peaks[i] - y_mean))
        .sum();
    let slope = sxy / sxx;
    let residual2: f64 = (0..SEGMENTS)
        .map(|i| (peaks[i] - y_mean - slope * (t(i) - t_mean)).powi(2))
        .sum();
    (slope, (residual2 / (n - 2.0) / sxx).sqrt())
}

/// Mean and coefficient of variation of positive values.
fn mean_cv(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
    (mean, var.sqrt() / mean)
}

/// One sample kept for the limit-cycle test: time and the tracked and rate states' errors.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Kept {
    pub t: f64,
    pub tracked: f64,
    pub rate: f64,
}

/// A limit cycle in `samples`, if there is one that is not a harmonic of `command_hz`: its
/// amplitude in the tracked state and its frequency (Hz).
pub fn limit_cycle(samples: &[Kept], command_hz: Option<f64>) -> Option<(f64, f64)> {
    let rate: Vec<(f64, f64)> = samples.iter().map(|s| (s.t, s.rate)).collect();
    let frequency = regular_oscillation(&rate, command_hz)?;
    let tracked: Vec<(f64, f64)> = samples.iter().map(|s| (s.t, s.tracked)).collect();
    Some((tone_amplitude(&tracked, frequency), frequency))
}

/// The frequency (Hz) of a sustained, regular oscillation in `samples` (time, value).
fn regular_oscillation(samples: &[(f64, f64)], command_hz: Option<f64>) -> Option<f64> {
    if samples.len() < 4 * MIN_CYCLES {
        return None;
    }
    let n = samples.len() as f64;
    let mean = samples.iter().map(|s| s.1).sum::<f64>() / n;
    let rms = (samples.iter().map(|s| (s.1 - mean).powi(2)).sum::<f64>() / n).sqrt();
    if !(rms > 0.0 && rms.is_finite()) {
        return None;
    }
    // Upward crossings of the mean with hysteresis: armed below -h, counted above +h, timed
    // at the last sample at or below the mean.
    let h = 0.25 * rms;
    let mut armed = false;
    let mut last_below = None;
    let mut crossings = Vec::new();
    let mut cycles: Vec<(f64, f64)> = Vec::new();
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for &(t, v) in samples {
        let v = v - mean;
        lo = lo.min(v);
        hi = hi.max(v);
        if v <= 0.0 {
            last_below = Some(t);
        }
        if v < -h {
            armed = true;
        } else if armed && v > h {
            armed = false;
            let at = last_below.unwrap_or(t);
            if let Some(&previous) = crossings.last() {
                cycles.push((at - previous, 0.5 * (hi - lo)));
            }
            crossings.push(at);
            (lo, hi) = (v, v);
        }
    }
    if cycles.len() < MIN_CYCLES {
        return None;
    }
    let periods: Vec<f64> = cycles.iter().map(|c| c.0).collect();
    let amplitudes: Vec<f64> = cycles.iter().map(|c| c.1).collect();
    let (period, period_cv) = mean_cv(&periods);
    let (_, amplitude_cv) = mean_cv(&amplitudes);
    let third = cycles.len() / 3;
    let (first, _) = mean_cv(&amplitudes[..third]);
    let (last, _) = mean_cv(&amplitudes[amplitudes.len() - third..]);
    let sustained = last >= 0.9 * first;
    let frequency = 1.0 / period;
    let forced = command_hz.is_some_and(|f| {
        let k = (frequency / f).round();
        k >= 1.0 && (frequency - k * f).abs() <= 0.05 * f
    });
    (period_cv < 0.1 && amplitude_cv < 0.2 && sustained && !forced).then_some(frequency)
}

/// The amplitude of the tone at `frequency_hz` in `samples` (time, value), over the last whole
/// periods they span, less its least-squares line (a drift would leak into the tone):
/// 2 |Σ r e^(-2πi f t)| / N of the residuals r.
fn tone_amplitude(samples: &[(f64, f64)], frequency_hz: f64) -> f64 {
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return f64::NAN;
    };
    let periods = ((last.0 - first.0) * frequency_hz).floor();
    let from = last.0 - periods / frequency_hz;
    let span: Vec<(f64, f64)> = samples.iter().copied().filter(|s| s.0 > from).collect();
    let n = span.len() as f64;
    let (t_mean, v_mean) = span
        .iter()
        .fold((0.0, 0.0), |(a, b), (t, v)| (a + t / n, b + v / n));
    let sxx: f64 = span.iter().map(|(t, _)| (t - t_mean).powi(2)).sum();
    let sxy: f64 = span.iter().map(|(t, v)| (t - t_mean) * (v - v_mean)).sum();
    let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
    let omega = std::f64::consts::TAU * frequency_hz;
    let (re, im) = span.iter().fold((0.0, 0.0), |(re, im), (t, v)| {
        let r = v - v_mean - slope * (t - t_mean);
        let (sin, cos) = (omega * t).sin_cos();
        (re + r * cos, im - r * sin)
    });
    2.0 * re.hypot(im) / n
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The reference model's bandwidth on the paper's aircraft (rad/s).
    const GTM_BANDWIDTH: f64 = 1.2089;

    /// Samples of a tracked error `f` and its rate, every 10 ms.
    fn sampled(f: impl Fn(f64) -> f64, seconds: f64) -> Vec<Kept> {
        (0..(seconds * 100.0) as usize)
            .map(|k| {
                let t = k as f64 * 0.01;
                Kept {
                    t,
                    tracked: f(t),
                    rate: (f(t + 1e-6) - f(t - 1e-6)) / 2e-6,
                }
            })
            .collect()
    }

    #[test]
    fn a_steady_sine_is_a_limit_cycle_with_its_amplitude_and_frequency() {
        let s = sampled(
            |t| 0.01 + 0.002 * (std::f64::consts::TAU * 1.6 * t).sin(),
            20.0,
        );
        let (amplitude, frequency) = limit_cycle(&s, None).unwrap();
        assert!((amplitude - 0.002).abs() < 2e-5, "{amplitude}");
        assert!((frequency - 1.6).abs() < 0.01, "{frequency}");
    }

    #[test]
    fn decaying_forced_and_irregular_oscillations_are_not() {
        let decaying = sampled(
            |t| (-0.05 * t).exp() * (std::f64::consts::TAU * t).sin(),
            20.0,
        );
        assert_eq!(limit_cycle(&decaying, None), None);
        let forced = sampled(|t| (std::f64::consts::TAU * 0.4 * t).sin(), 30.0);
        assert_eq!(limit_cycle(&forced, Some(0.2)), None);
        assert!(limit_cycle(&forced, None).is_some());
        // Two incommensurate tones beat: amplitudes vary by far more than 20 %.
        let beating = sampled(
            |t| (std::f64::consts::TAU * t).sin() + 0.8 * (std::f64::consts::TAU * 1.37 * t).sin(),
            30.0,
        );
        assert_eq!(limit_cycle(&beating, None), None);
    }

    /// The verdict on a perturbation growing at `rate` whose log-distance ripples by
    /// `ripple` (a rotating mode, as in a linear loop) or jumps by `jumps` every 2 s (an
    /// adaptive loop's transients under a pilot's commands).
    fn verdict(rate: f64, duration: f64, ripple: f64, jumps: f64) -> Findings {
        let dt = 0.001;
        let mut v = Verdict::new(duration, dt, 0.0, &Command::step(0.1), GTM_BANDWIDTH);
        let adaptation = Adaptation {
            theta_norm: 1.0,
            gamma_norm: 1.0,
        };
        for k in 0..=(duration / dt) as usize {
            let t = k as f64 * dt;
            let jump = jumps * ((t / 2.0).floor() * 2.399).sin();
            let g = rate * t + (1.0 + ripple * (3.0 * t).sin()).ln() + jump;
            v.push(Point {
                t,
                twin_growth: g,
                tracked_error: 0.0,
                rate_error: 0.0,
                saturated: false,
                adaptation,
            });
        }
        v.finish(adaptation)
    }

    #[test]
    fn growth_rates_are_fitted_and_judged() {
        let f = verdict(0.05, 60.0, 0.5, 0.0);
        assert!((f.growth_rate - 0.05).abs() < 2e-3, "{f:?}");
        assert_eq!(f.stability, Stability::Unstable);
        assert_eq!(verdict(-0.3, 60.0, 0.5, 0.0).stability, Stability::Stable);
        assert_eq!(verdict(0.0, 60.0, 0.5, 0.0).stability, Stability::Stable);
        // Growth that a 60 s run shows but a 10 s one cannot decide.
        assert_eq!(verdict(0.03, 60.0, 0.0, 0.0).stability, Stability::Unstable);
        assert_eq!(
            verdict(0.03, 10.0, 0.0, 0.0).stability,
            Stability::Undecided(Unsettled::SlowGrowth)
        );
        assert_eq!(
            verdict(-0.3, 2.0, 0.0, 0.0).stability,
            Stability::Undecided(Unsettled::ShortWindow)
        );
        // Jumps of the distance are not growth unless the trend stands out of them.
        let jumpy = verdict(0.01, 40.0, 0.0, 1.0);
        assert_eq!(jumpy.stability, Stability::Stable, "{jumpy:?}");
        assert!(jumpy.growth_rate_se > 0.005, "{jumpy:?}");
        assert_eq!(verdict(0.3, 40.0, 0.0, 1.0).stability, Stability::Unstable);
    }

    /// The verdict on `duration` s of samples every 10 ms from `f(t)`: the twin's log growth,
    /// the rate error, whether the actuator is at its limit, and ‖Γ‖.
    fn judge(duration: f64, f: impl Fn(f64) -> (f64, f64, bool, f64)) -> Findings {
        let dt = 0.01;
        let mut v = Verdict::new(duration, dt, 0.0, &Command::step(0.1), GTM_BANDWIDTH);
        let at = |t: f64| {
            let (twin_growth, rate_error, saturated, gamma_norm) = f(t);
            let adaptation = Adaptation {
                theta_norm: 1.0,
                gamma_norm,
            };
            let point = Point {
                t,
                twin_growth,
                tracked_error: rate_error,
                rate_error,
                saturated,
                adaptation,
            };
            (point, adaptation)
        };
        for k in 0..=(duration / dt) as usize {
            v.push(at(k as f64 * dt).0);
        }
        v.finish(at(duration).1)
    }

    #[test]
    fn bounded_needs_evidence_and_the_rest_is_undecided_with_its_reason() {
        use std::f64::consts::TAU;
        // A rate the jumps leave unresolved: neither growth nor boundedness is shown.
        let jumps = |t: f64| 3.0 * ((t / 2.0).floor() * 2.399).sin();
        let unresolved = judge(40.0, |t| (0.06 * t + jumps(t), 0.0, false, 1.0));
        assert_eq!(
            unresolved.stability,
            Stability::Undecided(Unsettled::Unresolved),
            "{unresolved:?}"
        );
        // The same jumps on a flat distance are bounded.
        let flat = judge(40.0, |t| (jumps(t), 0.0, false, 1.0));
        assert_eq!(flat.stability, Stability::Stable, "{flat:?}");
        // An actuator at its limit a fifth of the time, the loop not shown decaying.
        let saturated = judge(40.0, |t| (jumps(t), 0.0, (t % 5.0) < 1.0, 1.0));
        assert_eq!(
            saturated.stability,
            Stability::Undecided(Unsettled::Saturated)
        );
        assert!(
            (saturated.saturated_share - 0.2).abs() < 0.01,
            "{saturated:?}"
        );
        // ‖Γ‖ growing at 0.5 /s: drifting, and the growth is reported.
        let drift = judge(40.0, |t| (0.0, 0.0, false, (0.5 * t).exp()));
        assert_eq!(drift.stability, Stability::Undecided(Unsettled::GainDrift));
        assert!((drift.gamma_growth_per_s - 0.5).abs() < 1e-9, "{drift:?}");
        // A gain reset back to a value it had before the window is not drift.
        let reset = judge(40.0, |t| {
            (
                0.0,
                0.0,
                false,
                if t < 39.0 { 1.0 / (1.0 + t) } else { 1.0 },
            )
        });
        assert_eq!(reset.stability, Stability::Stable, "{reset:?}");
        // A regular oscillation of a decaying loop is a damped mode kept excited, not a limit
        // cycle; of a neutral loop it is one.
        let sine = |t: f64| (TAU * 0.5 * t).sin();
        let damped = judge(40.0, |t| (-0.05 * t, sine(t), false, 1.0));
        assert_eq!(damped.stability, Stability::Stable, "{damped:?}");
        let neutral = judge(40.0, |t| (0.0, sine(t), false, 1.0));
        assert!(
            matches!(neutral.stability, Stability::LimitCycle { .. }),
            "{neutral:?}"
        );
    }
}

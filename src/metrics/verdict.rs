//! Is the closed loop stable? The verdict of a run, from its twin and its own oscillation.
//!
//! **Instability.** The simulator flies a twin of the loop a tiny distance away, injected at
//! t = 0 and again at every change of the plant (see [`crate::sim::kernel`]); it sees the
//! same command and noise, so its distance from the loop grows or decays as a perturbation of
//! the loop does, and for a linear loop at the rate of its rightmost pole. The verdict fits
//! that rate, λ, over the *evaluation window*: the span after the last change of the plant,
//! without its first quarter (where faster modes still decay). λ compares the peak of the
//! distance over the window's last third with its peak over the first third, two thirds of
//! the window apart: peaks, so that an oscillating distance (a rotating mode) is read at its
//! envelope.
//!
//! - λ > [`GROWTH_RATE_TOL`] and the fit grew the perturbation at least twofold over the
//!   window: `growing_oscillation` (unstable, not yet diverged);
//! - λ > [`GROWTH_RATE_TOL`] with less growth than that, or a window shorter than
//!   [`MIN_WINDOW_S`]: `undecided`: the run is too short to tell a slow instability from a
//!   stable loop;
//! - otherwise stable: `limit_cycle` when the loop holds a sustained oscillation (below),
//!   else `bounded`.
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
//! of the cycles at least 90 % of the first third's (not decaying), and a frequency that is not
//! a harmonic of a periodic command (a forced response is not a limit cycle). Its amplitude is
//! that of the tracked state's error e_θ = θm - θ at the cycle's frequency, over whole
//! periods (one bin of a discrete Fourier transform), in the tracked state's unit.

use crate::sim::Command;

/// Growth rates at or below this (1/s) are not instability: neutral directions, numerical
/// rest, and a loop within about 1 ms of its delay margin (the non-adaptive loop's rightmost
/// pole moves by about 0.002 /s per ms of delay near its margin).
pub const GROWTH_RATE_TOL: f64 = 0.002;

/// The evaluation window is cut into this many segments; the growth rate is the slope of
/// their peak log-distances.
pub const SEGMENTS: usize = 8;

/// Growth is significant when the fitted rate exceeds [`GROWTH_RATE_TOL`] by this many
/// standard errors: Student's t at 99.9 % one-sided for the fit's 6 degrees of freedom. A
/// linear loop's distance is smooth, so its standard error is small and its rate resolved
/// finely; an adaptive loop's jumps with every command, and only growth well beyond that
/// counts.
pub const SIGNIFICANCE_T: f64 = 5.208;

/// Least growth of the perturbation over the window (as a natural log, ln 2) that decides an
/// instability.
pub const DECISIVE_GROWTH: f64 = std::f64::consts::LN_2;

/// Fraction of the span after the last plant change skipped before the window.
pub const SETTLE_FRACTION: f64 = 0.25;

/// The shortest evaluation window that decides anything (s).
pub const MIN_WINDOW_S: f64 = 2.5;

/// Fewest full cycles that make a limit cycle.
pub const MIN_CYCLES: usize = 6;

/// Most samples kept for the limit-cycle test; longer windows are decimated.
const MAX_SAMPLES: usize = 8192;

/// What the verdict says about a run that ran its whole duration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Stability {
    Stable,
    Unstable,
    Undecided,
    LimitCycle { amplitude: f64, frequency_hz: f64 },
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
}

/// Collects what the verdict needs, sample by sample.
pub struct Verdict {
    window_start: f64,
    window_s: f64,
    /// Peak log-distance in each of the window's segments.
    peaks: [f64; SEGMENTS],
    /// e_θ and e_q in the window, every `decimate`-th sample.
    samples: Vec<Kept>,
    decimate: usize,
    /// Samples to pass before the next one kept.
    until_kept: usize,
    /// Periodic commands have a fundamental; their harmonics are forced, not limit cycles.
    command_hz: Option<f64>,
}

impl Verdict {
    /// A verdict for a run of `duration_s` at `dt_s` whose plant last changes at
    /// `last_change_s`, flying `command`.
    pub fn new(duration_s: f64, dt_s: f64, last_change_s: f64, command: &Command) -> Self {
        let span = (duration_s - last_change_s).max(0.0);
        let window_start = last_change_s + SETTLE_FRACTION * span;
        let window_s = duration_s - window_start;
        let steps = (window_s / dt_s).ceil() as usize + 1;
        Verdict {
            window_start,
            window_s,
            peaks: [f64::NEG_INFINITY; SEGMENTS],
            samples: Vec::new(),
            decimate: steps.div_ceil(MAX_SAMPLES).max(1),
            until_kept: 0,
            command_hz: command.fundamental_hz(),
        }
    }

    /// Takes one sample: time, the twin's log growth, and the tracked and rate states' errors.
    pub fn push(&mut self, t: f64, twin_growth: f64, tracked_error: f64, rate_error: f64) {
        if t < self.window_start {
            return;
        }
        let segment = ((t - self.window_start) / self.window_s * SEGMENTS as f64) as usize;
        self.raise_peak(segment.min(SEGMENTS - 1), twin_growth);
        self.keep(t, tracked_error, rate_error);
    }

    /// Where the evaluation window starts (s), and its length (s).
    pub(super) fn window_start(&self) -> f64 {
        self.window_start
    }

    pub(super) fn window_s(&self) -> f64 {
        self.window_s
    }

    /// A sample's log growth in segment `segment` of the window.
    pub(super) fn raise_peak(&mut self, segment: usize, twin_growth: f64) {
        let peak = &mut self.peaks[segment];
        *peak = peak.max(twin_growth);
    }

    /// A sample in the window for the limit-cycle test: every `decimate`-th is kept.
    #[inline(always)]
    pub(super) fn keep(&mut self, t: f64, tracked: f64, rate: f64) {
        if self.until_kept == 0 {
            self.samples.push(Kept { t, tracked, rate });
            self.until_kept = self.decimate;
        }
        self.until_kept -= 1;
    }

    /// The verdict on a run that ran its whole duration.
    pub fn finish(self) -> Findings {
        let (growth_rate, standard_error) = fit(&self.peaks, self.window_s);
        let stability = if self.window_s < MIN_WINDOW_S || growth_rate.is_nan() {
            Stability::Undecided
        } else if growth_rate - SIGNIFICANCE_T * standard_error > GROWTH_RATE_TOL {
            if growth_rate * self.window_s >= DECISIVE_GROWTH {
                Stability::Unstable
            } else {
                Stability::Undecided
            }
        } else {
            match limit_cycle(&self.samples, self.command_hz) {
                Some((amplitude, frequency_hz)) => Stability::LimitCycle {
                    amplitude,
                    frequency_hz,
                },
                None => Stability::Stable,
            }
        };
        Findings {
            stability,
            growth_rate,
            growth_rate_se: standard_error,
            window_s: self.window_s,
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
        let mut v = Verdict::new(duration, dt, 0.0, &Command::step(0.1));
        for k in 0..=(duration / dt) as usize {
            let t = k as f64 * dt;
            let jump = jumps * ((t / 2.0).floor() * 2.399).sin();
            let g = rate * t + (1.0 + ripple * (3.0 * t).sin()).ln() + jump;
            v.push(t, g, 0.0, 0.0);
        }
        v.finish()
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
            Stability::Undecided
        );
        assert_eq!(verdict(-0.3, 2.0, 0.0, 0.0).stability, Stability::Undecided);
        // Jumps of the distance are not growth unless the trend stands out of them.
        let jumpy = verdict(0.01, 40.0, 0.0, 1.0);
        assert_eq!(jumpy.stability, Stability::Stable, "{jumpy:?}");
        assert!(jumpy.growth_rate_se > 0.005, "{jumpy:?}");
        assert_eq!(verdict(0.3, 40.0, 0.0, 1.0).stability, Stability::Unstable);
    }
}

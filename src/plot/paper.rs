//! The paper's Figures 1 to 9 re-made from adaptmc's own flights (`adaptmc figures`): the
//! pitch-rate responses of its six controllers at td = 50 ms (Figures 1 to 6), and the elements
//! of the adaptive gain Γ(t) of the two covariance updates and of the normalization
//! (Figures 7 to 9), titled as the paper titles them.
//!
//! The paper gives neither the command nor the run length; the flights are those of the Table 1
//! reproduction ([`crate::reproduce`]): a 0.1 rad pitch-attitude step at t = 0 from rest, RK4 at
//! dt = 1 ms, here for 40 s.

use rayon::prelude::*;

use super::trace::{gamma_entries, gamma_label};
use super::{Data, Figure, Panel, Series};
use crate::law::preset;
use crate::metrics::{RunMetrics, measure};
use crate::model::Model;
use crate::sim::{Command, Flight, Integrator, SimConfig};
use crate::table::Trace;

/// The paper's delay for Figures 1 to 9 (s).
pub const DELAY_S: f64 = 0.05;
/// The pitch-attitude step (rad), run length (s) and time step (s) of the flights.
pub const STEP_RAD: f64 = 0.1;
pub const DURATION_S: f64 = 40.0;
pub const DT_S: f64 = 0.001;
/// Frequency above which q's energy counts as high-frequency in the figures' descriptions (Hz):
/// four times the loop's bandwidth (the reference model's 1.5 rad/s is 0.24 Hz, the
/// non-adaptive loop's crossover 2.9 rad/s is 0.46 Hz). At 1 Hz the step response of the loop
/// without adaptation has 6 % of its energy above the cutoff; at 2 Hz, 1 %.
pub const HF_CUTOFF_HZ: f64 = 2.0;

/// What a figure plots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// q(t) with the reference model's qm(t).
    PitchRate,
    /// The distinct elements of Γ(t) as the law uses it (normalized where it normalizes).
    Gain,
}

/// One of the paper's figures.
#[derive(Clone, Copy, Debug)]
pub struct PaperFigure {
    pub number: u8,
    /// The paper's caption.
    pub title: &'static str,
    /// The controller preset it flies.
    pub preset: &'static str,
    pub kind: Kind,
}

impl PaperFigure {
    /// File name without extension: `fig2-pitch-rate-mrac`.
    pub fn stem(&self) -> String {
        let what = match self.kind {
            Kind::PitchRate => "pitch-rate",
            Kind::Gain => "gain",
        };
        format!("fig{}-{what}-{}", self.number, self.preset)
    }
}

/// Figures 1 to 9 as the paper numbers and titles them.
pub const FIGURES: [PaperFigure; 9] = [
    PaperFigure {
        number: 1,
        title: "Fig. 1 - Pitch Rate Response (No Adaptation)",
        preset: "none",
        kind: Kind::PitchRate,
    },
    PaperFigure {
        number: 2,
        title: "Fig. 2 - Pitch Rate Response (MRAC with Γ = 3000)",
        preset: "mrac",
        kind: Kind::PitchRate,
    },
    PaperFigure {
        number: 3,
        title: "Fig. 3 - Pitch Rate Response (OCM with Γ = 3000 and ν = 0.2, No Covariance Update)",
        preset: "ocm",
        kind: Kind::PitchRate,
    },
    PaperFigure {
        number: 4,
        title: "Fig. 4 - Pitch Rate Response (OCM with Γ = 3000 and ν = 0.2, Covariance Update with η = 0.4 and β = 0)",
        preset: "ocm-cov",
        kind: Kind::PitchRate,
    },
    PaperFigure {
        number: 5,
        title: "Fig. 5 - Pitch Rate Response (OCM with Γ = 3000 and ν = 0.2, Covariance Update with η = 0.4 and β = 0.5)",
        preset: "ocm-cov-beta0.5",
        kind: Kind::PitchRate,
    },
    PaperFigure {
        number: 6,
        title: "Fig. 6 - Pitch Rate Response (OCM with Γ = 3000 and ν = 0.2, Adaptive Gain Normalization with R = 1000)",
        preset: "ocm-norm",
        kind: Kind::PitchRate,
    },
    PaperFigure {
        number: 7,
        title: "Fig. 7 - Time Varying Adaptive Gain (OCM with Γ = 3000 and ν = 0.2, Covariance Update with η = 0.4 and β = 0)",
        preset: "ocm-cov",
        kind: Kind::Gain,
    },
    PaperFigure {
        number: 8,
        title: "Fig. 8 - Time Varying Adaptive Gain (OCM with Γ = 3000 and ν = 0.2, Covariance Update with η = 0.4 and β = 0.5)",
        preset: "ocm-cov-beta0.5",
        kind: Kind::Gain,
    },
    PaperFigure {
        number: 9,
        title: "Fig. 9 - Time Varying Adaptive Gain (OCM with Γ = 3000 and ν = 0.2, Adaptive Gain Normalization with R = 1000)",
        preset: "ocm-norm",
        kind: Kind::Gain,
    },
];

/// One controller's flight for the figures: its trace and metrics.
pub struct Flown {
    pub preset: &'static str,
    pub trace: Trace,
    pub metrics: RunMetrics,
}

/// The simulation settings of the figures.
pub fn config() -> SimConfig {
    SimConfig::new(DURATION_S, DT_S, Integrator::Rk4).expect("valid settings")
}

/// Flies every controller the figures show, in parallel, in the order of first use.
pub fn fly_all() -> Vec<Flown> {
    let mut presets: Vec<&'static str> = Vec::new();
    for f in &FIGURES {
        if !presets.contains(&f.preset) {
            presets.push(f.preset);
        }
    }
    presets
        .into_par_iter()
        .map(|name| {
            let model = Model::gtm_pitch(1.0);
            let plant = model.plant.clone();
            let controller = preset(name).expect("a preset");
            let flight = Flight::new(model, controller, DELAY_S, Command::step(STEP_RAD));
            let mut trace = Some(Trace::new(&plant.state_names, plant.p(), plant.m()));
            let metrics = measure(&flight, &config(), &mut trace);
            Flown {
                preset: name,
                trace: trace.expect("traced"),
                metrics,
            }
        })
        .collect()
}

/// The share of a signal's energy above `cutoff_hz`: the energy of what a centred moving
/// average over one period of the cutoff leaves, over the signal's energy (0 for a zero
/// signal). A boxcar is a rough low-pass, which is enough to tell an oscillation of a few hertz
/// from a response of a fraction of one.
pub fn high_frequency_share(values: &[f64], dt: f64, cutoff_hz: f64) -> f64 {
    let half = ((0.5 / cutoff_hz) / dt).round().max(1.0) as usize;
    let mut prefix = Vec::with_capacity(values.len() + 1);
    prefix.push(0.0);
    for v in values {
        prefix.push(prefix.last().expect("non-empty") + v);
    }
    let (mut high, mut all) = (0.0, 0.0);
    for (i, v) in values.iter().enumerate() {
        let (a, b) = (i.saturating_sub(half), (i + half + 1).min(values.len()));
        let mean = (prefix[b] - prefix[a]) / (b - a) as f64;
        high += (v - mean).powi(2);
        all += v * v;
    }
    if all > 0.0 { high / all } else { 0.0 }
}

/// The distinct elements of Γ the figure shows, as trace columns with labels: all six of a
/// symmetric 3 × 3 Γ, or the diagonal alone where the off-diagonal ones are zero throughout
/// (normalization of a diagonal Γ(0)).
pub fn gain_elements(trace: &Trace) -> Vec<(String, &[f64])> {
    let entries = gamma_entries(trace);
    let element = |(i, j): (usize, usize)| {
        let column = trace
            .column(&format!("gamma_{i}{j}"))
            .expect("a gain column");
        (gamma_label(i, j), column)
    };
    let diagonal_only = entries
        .iter()
        .filter(|(i, j)| i != j)
        .all(|&e| element(e).1.iter().all(|v| *v == 0.0));
    entries
        .into_iter()
        .filter(|&(i, j)| i == j || !diagonal_only)
        .map(element)
        .collect()
}

/// A number to four significant digits, in words' width.
fn rounded(v: f64) -> String {
    if v == 0.0 {
        // log10(0) is -inf: no digits, as the release build (which wraps on overflow) had it.
        format!("{v:.0}")
    } else if (1e-3..1e6).contains(&v.abs()) {
        let digits = (3 - v.abs().log10().floor() as i32).clamp(0, 6) as usize;
        format!("{v:.digits$}")
    } else {
        format!("{v:.3e}")
    }
}

/// The figure drawn from the flight of its controller.
pub fn figure(spec: &PaperFigure, flown: &Flown) -> Figure {
    let trace = &flown.trace;
    let t = trace.column("t_s").expect("a time column");
    let points =
        |y: &[f64]| -> Vec<(f64, f64)> { t.iter().copied().zip(y.iter().copied()).collect() };
    let (panel, description) = match spec.kind {
        Kind::PitchRate => {
            let q = trace.column("x_q").expect("a pitch-rate column");
            let qm = trace.column("xm_q").expect("a reference pitch-rate column");
            let peak = q.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
            let share = high_frequency_share(q, DT_S, HF_CUTOFF_HZ);
            let panel = Panel {
                x_label: "t (s)".into(),
                y_label: "q (rad/s)".into(),
                series: vec![
                    Series::line("q, aircraft", 1, points(q)),
                    Series {
                        label: "qm, reference model".into(),
                        color: 0,
                        data: Data::Dashed(points(qm)),
                    },
                ],
                ..Panel::default()
            };
            let description = format!(
                "Pitch rate q of the aircraft and qm of the reference model against time, \
                 0 to {DURATION_S} s, for a {STEP_RAD} rad pitch-attitude step with a \
                 {:.0} ms input delay. Peak |q| {peak:.3} rad/s; {:.1} % of the energy of q is above \
                 {HF_CUTOFF_HZ} Hz. Outcome: {}.",
                DELAY_S * 1e3,
                100.0 * share,
                flown.metrics.outcome.as_str()
            );
            (panel, description)
        }
        Kind::Gain => {
            let elements = gain_elements(trace);
            let mut description = format!(
                "Elements of the adaptive gain Γ(t) the law uses, against time, 0 to \
                 {DURATION_S} s, {:.0} ms input delay.",
                DELAY_S * 1e3
            );
            for (label, v) in &elements {
                let at = |time: f64| v[((time / DT_S).round() as usize).min(v.len() - 1)];
                description.push_str(&format!(
                    " {label}: {} at 0 s, {} at 10 s, {} at {DURATION_S} s.",
                    rounded(v[0]),
                    rounded(at(10.0)),
                    rounded(v[v.len() - 1])
                ));
            }
            let panel = Panel {
                x_label: "t (s)".into(),
                y_label: "Γ elements".into(),
                series: elements
                    .iter()
                    .enumerate()
                    .map(|(k, (label, v))| Series::line(label.as_str(), k + 1, points(v)))
                    .collect(),
                ..Panel::default()
            };
            (panel, description)
        }
    };
    Figure {
        title: spec.title.to_string(),
        description,
        panels: vec![panel],
        size: (1000, 520),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::OnceLock;

    /// The six flights, flown once for all the tests.
    fn flights() -> &'static [Flown] {
        static FLOWN: OnceLock<Vec<Flown>> = OnceLock::new();
        FLOWN.get_or_init(fly_all)
    }

    fn flown(preset: &str) -> &'static Flown {
        flights().iter().find(|f| f.preset == preset).unwrap()
    }

    fn q(preset: &str) -> &'static [f64] {
        flown(preset).trace.column("x_q").unwrap()
    }

    fn hf(preset: &str) -> f64 {
        high_frequency_share(q(preset), DT_S, HF_CUTOFF_HZ)
    }

    #[test]
    fn high_frequency_share_of_known_signals() {
        let dt = 1e-3;
        let t: Vec<f64> = (0..40_000).map(|i| i as f64 * dt).collect();
        let tau = std::f64::consts::TAU;
        let slow: Vec<f64> = t.iter().map(|t| (tau * 0.05 * t).sin()).collect();
        let fast: Vec<f64> = t.iter().map(|t| (tau * 6.0 * t).sin()).collect();
        assert!(high_frequency_share(&slow, dt, 1.0) < 0.01);
        assert!(high_frequency_share(&fast, dt, 1.0) > 0.95);
        // Equal amplitudes: half the energy is fast.
        let both: Vec<f64> = slow.iter().zip(&fast).map(|(a, b)| a + b).collect();
        let share = high_frequency_share(&both, dt, 1.0);
        assert!((share - 0.5).abs() < 0.02, "{share}");
        assert_eq!(high_frequency_share(&[0.0; 10], dt, 1.0), 0.0);
    }

    /// Figures 2 and 3: MRAC's pitch rate oscillates at high frequency at 50 ms; OCM reduces
    /// the oscillation, and the covariance update with β = 0 reduces it further (Figure 4).
    /// Without adaptation (Figure 1) only the step response's own share is left.
    #[test]
    fn mrac_oscillates_and_ocm_reduces_it() {
        let (none, mrac, ocm, cov) = (hf("none"), hf("mrac"), hf("ocm"), hf("ocm-cov"));
        assert!(mrac > 0.1, "MRAC's high-frequency share {mrac}");
        assert!(mrac > 5.0 * ocm, "MRAC {mrac} against OCM {ocm}");
        assert!(cov < ocm, "covariance beta = 0 {cov} against OCM {ocm}");
        for p in ["mrac", "ocm", "ocm-cov", "ocm-cov-beta0.5", "ocm-norm"] {
            assert!(none < hf(p), "no adaptation {none} against {p} {}", hf(p));
        }
        // The simulator's own high-frequency index (a Butterworth filter at the reference
        // model's bandwidth) puts MRAC above OCM too.
        let index = |p: &str| flown(p).metrics.hf_index_q;
        assert!(index("mrac") > index("ocm"));
        // MRAC's oscillation is large: a peak pitch rate above the others'.
        let peak = |p: &str| q(p).iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        assert!(peak("mrac") > peak("ocm") && peak("mrac") > peak("ocm-cov"));
    }

    /// Figure 5 against 4: with β = 0.5 the later part of the pitch rate is more oscillatory
    /// than with β = 0; Figure 6: normalization reduces MRAC's oscillation.
    #[test]
    fn forgetting_makes_it_worse_and_normalization_better() {
        let late = |p: &str| {
            let q = q(p);
            high_frequency_share(&q[q.len() / 2..], DT_S, HF_CUTOFF_HZ)
        };
        let (forgetting, settled) = (late("ocm-cov-beta0.5"), late("ocm-cov"));
        assert!(
            forgetting > 2.0 * settled,
            "beta = 0.5 {forgetting} against beta = 0 {settled}"
        );
        assert!(hf("ocm-norm") < hf("mrac") / 5.0);
    }

    fn gain(preset: &str, name: &str) -> &'static [f64] {
        flown(preset).trace.column(name).unwrap()
    }

    /// Figure 7: with β = 0 every element of Γ starts large and settles to a value well below
    /// Γ(0) = 3000 I (here: below half of it).
    #[test]
    fn covariance_gain_settles_for_beta_zero() {
        let elements = gain_elements(&flown("ocm-cov").trace);
        assert_eq!(elements.len(), 6);
        let g11 = gain("ocm-cov", "gamma_00");
        let n = g11.len();
        assert_eq!(g11[0], 3000.0);
        for (label, v) in &elements {
            let (end, ten_before) = (v[n - 1], v[n - 1 - 10_000]);
            assert!(end.abs() < 0.5 * 3000.0, "{label} ends at {end}");
            // Settled: the last 10 s move it by less than 1 % of Γ(0).
            assert!(
                (end - ten_before).abs() < 30.0,
                "{label}: {ten_before} -> {end}"
            );
        }
    }

    /// Figure 8: with β = 0.5 the elements of Γ grow without bound.
    #[test]
    fn covariance_gain_grows_for_beta_half() {
        let norm = |k: usize| {
            gain_elements(&flown("ocm-cov-beta0.5").trace)
                .iter()
                .map(|(_, v)| v[k] * v[k])
                .sum::<f64>()
                .sqrt()
        };
        let n = gain("ocm-cov-beta0.5", "gamma_00").len();
        let (at10, at20, at30, end) = (norm(10_000), norm(20_000), norm(30_000), norm(n - 1));
        assert!(
            at10 < at20 && at20 < at30 && at30 < end,
            "{at10} {at20} {at30} {end}"
        );
        assert!(end > 10.0 * 3000.0, "{end}");
    }

    /// Figure 9: the three normalized elements collapse onto one another, and dip below Γ(0)
    /// where the state is large.
    #[test]
    fn normalized_gain_elements_coincide() {
        let elements = gain_elements(&flown("ocm-norm").trace);
        let labels: Vec<&str> = elements.iter().map(|(l, _)| l.as_str()).collect();
        assert_eq!(labels, ["Γ11", "Γ22", "Γ33"]);
        let (a, b, c) = (elements[0].1, elements[1].1, elements[2].1);
        assert!(a.iter().zip(b).zip(c).all(|((a, b), c)| a == b && b == c));
        let least = a.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(least < 0.5 * 3000.0 && a[0] == 3000.0, "{least}");
    }

    #[test]
    fn nine_figures_with_the_paper_titles_and_their_words() {
        for spec in &FIGURES {
            let fig = figure(spec, flown(spec.preset));
            assert!(fig.title.starts_with(&format!("Fig. {} - ", spec.number)));
            assert!(!fig.description.is_empty());
            assert!(fig.panels[0].series.iter().all(|s| !s.label.is_empty()));
        }
        let stems: Vec<String> = FIGURES.iter().map(PaperFigure::stem).collect();
        assert_eq!(stems[1], "fig2-pitch-rate-mrac");
        assert_eq!(stems[8], "fig9-gain-ocm-norm");
    }
}

//! One run's time history as a figure (`simulate --plot`, `replay --plot`, the report's worst
//! scenarios): the pitch rate q; θ against the reference model's θm; u as the controller
//! computes it and as the plant gets it, td later; the elements of the gain Γ the law uses;
//! with the run's events marked: the uncertainty's onset and later changes, gain resets, and
//! the verdict's evaluation window.

use super::{Data, Figure, Panel, Series};
use crate::metrics::RunMetrics;
use crate::sim::Flight;
use crate::table::Trace;

/// What happened in a run, to mark on its trace.
#[derive(Clone, Debug, Default)]
pub struct Events {
    /// Changes of the plant, with what changed.
    pub changes: Vec<(f64, String)>,
    /// The verdict's evaluation window (start, end), s.
    pub window: Option<(f64, f64)>,
}

impl Events {
    /// The events of `flight` flown to `metrics`.
    pub fn of(flight: &Flight, metrics: &RunMetrics) -> Events {
        let mut changes = Vec::new();
        if flight.uncertainty_onset_s > 0.0 {
            changes.push((flight.uncertainty_onset_s, "uncertainty onset".to_string()));
        }
        for c in &flight.uncertainty_changes {
            changes.push((c.at_s, "plant change".to_string()));
        }
        let w = metrics.verdict_window_s;
        let window = (w.is_finite() && w > 0.0).then_some((metrics.t_end_s - w, metrics.t_end_s));
        Events { changes, window }
    }
}

/// The trace as a figure of four panels titled `title`.
pub fn figure(trace: &Trace, title: &str, events: &Events) -> Figure {
    let t = trace.column("t_s").unwrap_or(&[]);
    let series = |label: &str, color: usize, name: &str, dashed: bool| {
        let y = trace.column(name)?;
        let points: Vec<(f64, f64)> = t.iter().copied().zip(y.iter().copied()).collect();
        Some(Series {
            label: label.to_string(),
            color,
            data: if dashed {
                Data::Dashed(points)
            } else {
                Data::Line(points)
            },
        })
    };
    let mut marks: Vec<(f64, String)> = events.changes.clone();
    marks.extend(
        trace
            .resets_s()
            .iter()
            .map(|&t| (t, "gain reset".to_string())),
    );
    let spans: Vec<(f64, f64, String)> = events
        .window
        .iter()
        .map(|&(a, b)| (a, b, "verdict window".to_string()))
        .collect();
    let x_range = match (t.first(), t.last()) {
        (Some(&a), Some(&b)) if b > a => Some((a, b)),
        _ => None,
    };
    let panel = |y_label: &str, series: Vec<Option<Series>>| Panel {
        x_label: "t (s)".into(),
        y_label: y_label.into(),
        x_range,
        series: series.into_iter().flatten().collect(),
        marks: marks.clone(),
        spans: spans.clone(),
        ..Panel::default()
    };
    let gamma: Vec<Option<Series>> = gamma_entries(trace)
        .into_iter()
        .enumerate()
        .map(|(k, (i, j))| series(&gamma_label(i, j), k + 1, &format!("gamma_{i}{j}"), false))
        .collect();
    let panels = vec![
        panel("q (rad/s)", vec![series("q", 1, "x_q", false)]),
        panel(
            "θ (rad)",
            vec![
                series("θ", 1, "x_theta", false),
                series("θm (reference)", 0, "xm_theta", true),
            ],
        ),
        panel(
            "u = δe (rad)",
            vec![
                series("u computed", 2, "u", false),
                series("u at the plant", 3, "u_delayed", true),
            ],
        ),
        panel("Γ elements", gamma),
    ];
    let peak = |name: &str| {
        trace
            .column(name)
            .map(|v| v.iter().fold(0.0_f64, |m, x| m.max(x.abs())))
            .unwrap_or(f64::NAN)
    };
    let mut description = format!(
        "Time history from {:.3} to {:.3} s in four panels: pitch rate q (peak |q| {:.3e} rad/s); \
         pitch attitude θ against the reference model's θm; the elevator command u as computed \
         and as the plant receives it after the delay (peak |u| {:.3e} rad); and the elements \
         of the adaptive gain Γ.",
        t.first().unwrap_or(&0.0),
        t.last().unwrap_or(&0.0),
        peak("x_q"),
        peak("u"),
    );
    for (at, what) in &marks {
        description.push_str(&format!(" A {what} at {at:.3} s."));
    }
    for (a, b, _) in &spans {
        description.push_str(&format!(
            " The verdict's evaluation window is {a:.3} to {b:.3} s."
        ));
    }
    Figure {
        title: title.to_string(),
        description,
        panels,
        size: (900, 1000),
    }
}

/// The entries (i, j), i ≤ j, of the gain Γ a trace holds (its columns `gamma_ij`), row by row
/// along the upper triangle: Γ is symmetric.
pub(super) fn gamma_entries(trace: &Trace) -> Vec<(usize, usize)> {
    let side = (0..)
        .take_while(|i| trace.column(&format!("gamma_{i}{i}")).is_some())
        .count();
    (0..side)
        .flat_map(|i| (i..side).map(move |j| (i, j)))
        .collect()
}

/// Γ's entry (i, j) as a figure names it, counted from 1: Γ12.
pub(super) fn gamma_label(i: usize, j: usize) -> String {
    format!("Γ{}{}", i + 1, j + 1)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::law::{Controller, Gain, Law, Ocm};
    use crate::metrics::measure;
    use crate::model::Model;
    use crate::sim::{Command, Integrator, SimConfig};

    #[test]
    fn resets_and_the_window_are_marked() {
        let model = Model::gtm_pitch(1.0);
        let mut gain = Gain::covariance(3000.0, 0.0, 0.4);
        gain.reset = Some(crate::law::Reset {
            threshold: 0.005,
            gamma_c: None,
        });
        let controller = Controller {
            law: Law::new(&Ocm, &[0.2]),
            gain,
        };
        let mut flight = Flight::new(model.clone(), controller, 0.05, Command::step(0.1));
        flight.uncertainty_onset_s = 2.0;
        let config = SimConfig::new(10.0, 0.002, Integrator::Rk4).unwrap();
        let plant = &model.plant;
        let mut trace = Some(Trace::new(&plant.state_names, plant.p(), plant.m()));
        let metrics = measure(&flight, &config, &mut trace);
        let trace = trace.unwrap();
        assert!(metrics.resets > 0, "the threshold is low enough to fire");
        assert_eq!(trace.resets_s().len(), metrics.resets as usize);
        let fig = figure(&trace, "one run", &Events::of(&flight, &metrics));
        let description = &fig.description;
        assert!(
            description.contains("A uncertainty onset at 2.000 s"),
            "{description}"
        );
        assert!(description.contains("A gain reset at"), "{description}");
        assert!(description.contains("evaluation window"), "{description}");
        assert_eq!(fig.panels.len(), 4);
        assert_eq!(
            fig.panels[3].series.len(),
            6,
            "the six elements of a symmetric 3x3 Γ"
        );
        assert!(fig.panels.iter().all(|p| !p.series.is_empty()));
        let svg = fig.to_svg().unwrap();
        assert!(svg.contains("gain reset") && svg.contains("verdict window"));
    }
}

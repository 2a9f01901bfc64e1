//! The paper's Table 1 (time-delay margins of the six controllers) computed by adaptmc.
//!
//! The paper does not say how its margins were found. adaptmc flies each controller on the
//! paper's aircraft with a pitch-attitude step and searches the delay at which the loop stops
//! being bounded (see [`crate::margin::search`]); the settings are fixed here, the same for
//! every row, and printed with the table.

use crate::law::{PRESETS, preset};
use crate::margin::{self, LinearMargin, Search, SearchResult};
use crate::model::Model;
use crate::sim::{Command, Flight, Integrator, SimConfig};

/// The paper's Table 1 (ms), in the order of [`PRESETS`].
pub const PAPER_MS: [f64; 6] = [550.0, 50.0, 90.0, 180.0, 80.0, 190.0];

/// Settings of the reproduction.
#[derive(Clone, Debug, PartialEq)]
pub struct Table1Settings {
    pub step_rad: f64,
    pub sim: SimConfig,
    pub search: Search,
}

impl Default for Table1Settings {
    /// A 0.1 rad step at t = 0 from rest, 60 s runs at dt = 1 ms with RK4 (undecided runs
    /// flown on up to 240 s); delays scanned every 10 ms up to 700 ms, then bisected to 1 ms.
    fn default() -> Self {
        Table1Settings {
            step_rad: 0.1,
            sim: SimConfig::new(60.0, 0.001, Integrator::Rk4)
                .expect("valid")
                .extended(),
            search: Search {
                max_s: 0.7,
                grid_s: 0.01,
                resolution_s: 0.001,
            },
        }
    }
}

/// One row of the comparison.
#[derive(Clone, Debug)]
pub struct Row {
    pub controller: &'static str,
    pub label: &'static str,
    pub paper_ms: f64,
    pub search: SearchResult,
    /// The non-adaptive loop's analytic margin (the `none` row).
    pub analytic: Option<LinearMargin>,
    /// The OCM rows' Γ → ∞ limit.
    pub ocm_limit: Option<LinearMargin>,
}

/// Computes every row, the searches in parallel.
pub fn table1(settings: &Table1Settings) -> Vec<Row> {
    let model = Model::gtm_pitch(1.0);
    let flights: Vec<Flight> = PRESETS
        .iter()
        .map(|(name, _)| {
            let controller = preset(name).expect("a preset");
            Flight::new(
                model.clone(),
                controller,
                0.0,
                Command::step(settings.step_rad),
            )
        })
        .collect();
    let searches = margin::search_all(&flights, &settings.sim, &settings.search);
    PRESETS
        .iter()
        .zip(PAPER_MS)
        .zip(flights.iter().zip(searches))
        .map(|(((controller, label), paper_ms), (flight, search))| Row {
            controller,
            label,
            paper_ms,
            search,
            analytic: (!flight.controller.law.adapts())
                .then(|| margin::nominal_margin(&model).ok())
                .flatten(),
            ocm_limit: margin::ocm_limit_margin(&model, flight.controller.law).ok(),
        })
        .collect()
}

//! adaptmc: batch Monte Carlo robustness analysis of adaptive flight-control laws.
//!
//! The data flow, one module a step: [`model`] (plant, reference model, design) and [`law`]
//! (adaptive laws and gains) make a closed loop that [`sim`] flies; [`metrics`] turns its samples
//! into the numbers of a run; [`margin`] searches time-delay margins; [`reproduce`] checks the
//! paper's Table 1; [`campaign`] and [`run`] fly campaigns into run directories of Parquet
//! tables ([`table`], [`summary`]) that [`gate`] and [`report`] judge.
//!
//! The library prints nothing and never exits: its functions return results, verdicts and
//! statuses, and report progress through [`run::Events`]. The `adaptmc` command (its `cli`
//! and `app` modules, in the binary) prints them and chooses the exit code.

pub mod campaign;
pub mod gate;
pub mod law;
pub mod margin;
pub mod metrics;
pub mod model;
pub mod plot;
pub mod report;
pub mod reproduce;
pub mod run;
pub mod sequential;
pub mod setting;
pub mod sim;
pub mod stats;
pub mod summary;
pub mod table;
pub mod text;

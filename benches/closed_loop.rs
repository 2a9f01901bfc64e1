//! Speed of one closed loop flown alone (a block of one lane): a 40 s flight of the paper's
//! aircraft at dt = 1 ms (40,000 RK4 steps) for each preset, and the Table 1 margin search of
//! one law.

use adaptmc::law::{PRESETS, preset};
use adaptmc::margin::{Search, search};
use adaptmc::metrics::measure;
use adaptmc::model::Model;
use adaptmc::sim::{Command, Flight, Integrator, SimConfig};
use criterion::{Criterion, criterion_group, criterion_main};

fn closed_loop(c: &mut Criterion) {
    let config = SimConfig::new(40.0, 0.001, Integrator::Rk4).unwrap();
    let mut group = c.benchmark_group("fly_40s");
    group.sample_size(20);
    for (name, _) in PRESETS {
        let flight = Flight::new(
            Model::gtm_pitch(1.0),
            preset(name).unwrap(),
            0.05,
            Command::step(0.1),
        );
        group.bench_function(name, |b| b.iter(|| measure(&flight, &config, &mut ())));
    }
    group.finish();
}

fn margin_search(c: &mut Criterion) {
    let config = SimConfig::new(60.0, 0.001, Integrator::Rk4).unwrap();
    let flight = Flight::new(
        Model::gtm_pitch(1.0),
        preset("ocm").unwrap(),
        0.0,
        Command::step(0.1),
    );
    let s = Search {
        max_s: 0.7,
        grid_s: 0.01,
        resolution_s: 0.001,
    };
    let mut group = c.benchmark_group("margin_search");
    group.sample_size(10);
    group.bench_function("ocm", |b| b.iter(|| search(&flight, &config, &s)));
    group.finish();
}

criterion_group!(benches, closed_loop, margin_search);
criterion_main!(benches);

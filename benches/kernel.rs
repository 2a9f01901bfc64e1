//! Speed of the batched kernel and of the Parquet writer: the bench campaign's flights
//! (`ocm-cov`, delays uniform in 0-100 ms, a 0.1 rad step) flown in blocks on every thread,
//! and its runs table written to memory. `adaptmc bench` prints run-steps per second; these
//! track the same work from commit to commit.

use std::path::Path;

use adaptmc::campaign::{Campaign, load};
use adaptmc::metrics::{measure_all, measure_all_on};
use adaptmc::sim::SimConfig;
use adaptmc::sim::kernel::Isa;
use adaptmc::table::runs::{Row, batch, properties};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use parquet::arrow::ArrowWriter;

fn campaign() -> Campaign {
    load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("campaigns/bench.toml")).unwrap()
}

fn kernel(c: &mut Criterion) {
    let campaign = campaign();
    let sampler = campaign.sampler().unwrap();
    let flights: Vec<_> = (0..64)
        .map(|i| campaign.flight(&campaign.scenario(&sampler, i), 0))
        .collect();
    let config = SimConfig {
        duration_s: 10.0,
        ..campaign.sim.clone()
    };
    let mut group = c.benchmark_group("kernel_64_runs_10s");
    group.sample_size(10);
    // Run-steps of the loops and their twins.
    group.throughput(Throughput::Elements(2 * 64 * config.steps() as u64));
    group.bench_function("preferred", |b| b.iter(|| measure_all(&flights, &config)));
    group.bench_function("portable", |b| {
        b.iter(|| measure_all_on(Isa::portable(), &flights, &config))
    });
    group.finish();
}

fn parquet_writer(c: &mut Criterion) {
    let campaign = campaign();
    let sampler = campaign.sampler().unwrap();
    let scenarios: Vec<_> = (0..campaign.samples)
        .map(|i| campaign.scenario(&sampler, i))
        .collect();
    let config = SimConfig {
        duration_s: 1.0,
        ..campaign.sim.clone()
    };
    let flights: Vec<_> = scenarios.iter().map(|s| campaign.flight(s, 0)).collect();
    let metrics = measure_all(&flights, &config);
    let rows: Vec<Row> = scenarios
        .iter()
        .zip(&metrics)
        .map(|(scenario, metrics)| Row {
            campaign: &campaign.name,
            run_id: "bench",
            seed: campaign.seed,
            scenario,
            controller: "ocm-cov",
            command_kind: "step",
            reset_threshold: None,
            metrics,
            failure: None,
            delay_margin: Some((120.0, false)),
        })
        .collect();
    let mut group = c.benchmark_group("parquet_runs_table");
    group.sample_size(20);
    group.throughput(Throughput::Elements(rows.len() as u64));
    group.bench_function("512_rows", |b| {
        b.iter(|| {
            let mut out = Vec::new();
            let mut writer = ArrowWriter::try_new(
                &mut out,
                batch(&rows).unwrap().schema(),
                Some(properties(vec![])),
            )
            .unwrap();
            writer.write(&batch(&rows).unwrap()).unwrap();
            writer.close().unwrap();
            out.len()
        })
    });
    group.finish();
}

criterion_group!(benches, kernel, parquet_writer);
criterion_main!(benches);

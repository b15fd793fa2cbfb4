//! Per-sample cost of the estimator on the HTS (ESTIMATOR.md sections 2-4).
//!
//! `cargo bench --bench estimator`: each iteration runs a fresh estimator
//! over the same 10,000 simulated samples (100 s at T = 0.01 s); the
//! reported throughput is samples per second, its inverse the cost of one sample.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use sved::core::estimator::{Estimator, Measurement};
use sved::core::model::{HtsModel, Model};
use sved::core::simulation::{Simulation, SimulationConfig};
use sved::wire::{Estimate, write_estimate};

/// (t, y, u) of one simulated sample.
type Row = (f64, [Option<f64>; 2], [f64; 1]);

fn samples() -> Vec<Row> {
    Simulation::new(SimulationConfig {
        duration: 100.0,
        ..SimulationConfig::default()
    })
    .map(|s| (s.t, [Some(s.y[0]), Some(s.y[1])], [s.u]))
    .collect()
}

/// `data` through a fresh estimator, `write` after each sample.
fn run_writing(model: &Model, data: &[Row], mut write: impl FnMut(&Estimator)) -> f64 {
    let mut est = Estimator::new(model);
    for (t, y, u) in data {
        est.step(&Measurement {
            t: *t,
            y,
            u: Some(u),
        })
        .unwrap();
        write(&est);
    }
    est.sve_view().rho
}

fn bench(c: &mut Criterion) {
    let data = samples();
    let mut g = c.benchmark_group("hts_sample");
    g.throughput(Throughput::Elements(data.len() as u64));
    let plain = Model::Hts(HtsModel::paper());
    let ident = Model::Hts(HtsModel::paper_with_identification());
    g.bench_function("sve_constant_bounds", |b| {
        b.iter(|| run_writing(black_box(&plain), black_box(&data), |_| {}))
    });
    g.bench_function("sve_mmae_identification", |b| {
        b.iter(|| run_writing(black_box(&ident), black_box(&data), |_| {}))
    });
    g.bench_function("identification_plus_serde_estimate", |b| {
        let mut buf = Vec::with_capacity(1 << 11);
        b.iter(|| {
            run_writing(&ident, &data, |est| {
                buf.clear();
                serde_json::to_writer(&mut buf, &Estimate::of(est)).unwrap();
            })
        })
    });
    g.bench_function("identification_plus_estimate_json", |b| {
        let mut buf = String::with_capacity(1 << 11);
        b.iter(|| {
            run_writing(&ident, &data, |est| {
                buf.clear();
                write_estimate(est, None, &mut buf);
            })
        })
    });
    g.finish();
    // One estimate's JSON alone, the estimator fixed after the run.
    let mut est = Estimator::new(&ident);
    for (t, y, u) in &data {
        est.step(&Measurement {
            t: *t,
            y,
            u: Some(u),
        })
        .unwrap();
    }
    let mut g = c.benchmark_group("estimate_json");
    g.bench_function("serde_estimate_of", |b| {
        let mut buf = Vec::with_capacity(1 << 11);
        b.iter(|| {
            buf.clear();
            serde_json::to_writer(&mut buf, &Estimate::of(black_box(&est))).unwrap();
            buf.len()
        })
    });
    g.bench_function("write_estimate", |b| {
        let mut buf = String::with_capacity(1 << 11);
        b.iter(|| {
            buf.clear();
            write_estimate(black_box(&est), None, &mut buf);
            buf.len()
        })
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(20).measurement_time(std::time::Duration::from_secs(4));
    targets = bench
}
criterion_main!(benches);

//! Per-sample cost of the estimator on the HTS (ESTIMATOR.md sections 2-4).
//!
//! `cargo bench --bench estimator`: each iteration runs a fresh estimator
//! over the same 10,000 simulated samples (100 s at T = 0.01 s); the
//! reported throughput is samples per second, its inverse the cost of one sample.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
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

/// The same samples with time stamps jittered by up to +-0.5 ms (a sensor
/// stamped by a real clock): every interval is new to the MMAE's cache, so
/// each sample pays one discretisation per hypothesis.
fn jittered(data: &[Row]) -> Vec<Row> {
    let mut rng = StdRng::seed_from_u64(7);
    data.iter()
        .map(|(t, y, u)| (t + rng.random_range(-5e-4..5e-4), *y, *u))
        .collect()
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
    let jitter = jittered(&data);
    g.bench_function("sve_mmae_identification_jittered_intervals", |b| {
        b.iter(|| run_writing(black_box(&ident), black_box(&jitter), |_| {}))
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
    // A session's start: a new estimator and its first sample (the SVE's
    // first interval from P0, and the bank's discretisations of it).
    let mut g = c.benchmark_group("session_start");
    g.bench_function("new_estimator_and_first_sample", |b| {
        let (t, y, u) = &data[0];
        b.iter(|| {
            let mut est = Estimator::new(black_box(&ident));
            est.step(&Measurement {
                t: *t,
                y,
                u: Some(u),
            })
            .unwrap();
            est.sve_view().rho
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

//! Per-sample cost of parametric models (ESTIMATOR.md section 8), the
//! general dynamic-size path.
//!
//! `cargo bench --bench parametric`: each iteration runs a fresh estimator
//! over the same simulated samples; the reported throughput is samples per
//! second, its inverse the cost of one sample. Two models:
//! - `msd_n2_11_points`: examples/mass_spring_damper.json (n = 2, one
//!   output, 11 grid points, 3 terms) with identification, 50 Hz;
//! - `chain_n6_21_points_2_terms`: three masses on springs, the middle one
//!   unknown (n = 6, two outputs, 21 grid points, one a-term and one
//!   b2-term) with identification, 100 Hz.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use serde_json::json;
use std::hint::black_box;
use sved::core::estimator::{Estimator, Measurement};
use sved::core::linear_simulation::{InputSignal, LinearSimulation, LinearSimulationConfig};
use sved::core::model::Model;
use sved::wire::ModelSpec;

/// (t, y, u) of one simulated sample.
type Row = (f64, Vec<Option<f64>>, Vec<f64>);

fn model(json: &str) -> Model {
    ModelSpec::from_json(json).expect("model")
}

/// The chain of three masses (1, theta, 1 kg) on springs k = 4 with dampers
/// c = 0.3; the force acts on the middle mass; positions 1 and 3 measured.
fn chain() -> String {
    let grid: Vec<f64> = (0..21).map(|i| 0.5 + 0.05 * i as f64).collect();
    let inv: Vec<f64> = grid.iter().map(|m| 1.0 / m).collect();
    let (k, c) = (4.0, 0.3);
    let mut a = vec![vec![0.0; 6]; 6];
    for i in 0..3 {
        a[i][i + 3] = 1.0;
    }
    // Masses 1 and 3 (1 kg) coupled to the middle one.
    for (row, pos) in [(3, 0), (5, 2)] {
        a[row][pos] = -k;
        a[row][1] = k;
        a[row][pos + 3] = -c;
        a[row][4] = c;
    }
    let mut middle = vec![vec![0.0; 6]; 6];
    middle[4] = vec![k, -2.0 * k, k, c, -2.0 * c, c];
    json!({
        "kind": "parametric",
        "parameter": {"name": "middle mass", "grid": grid},
        "a": a,
        "a_terms": [{"matrix": middle, "values": inv}],
        "b2": [[0.0], [0.0], [0.0], [0.0], [0.0], [0.0]],
        "b2_terms": [{"matrix": [[0.0], [0.0], [0.0], [0.0], [1.0], [0.0]], "values": inv}],
        "b1": [[0, 0, 0], [0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]],
        "q": [[100, 0, 0], [0, 100, 0], [0, 0, 100]],
        "c": [[1, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0]],
        "r": [[10, 0], [0, 10]],
        "p0": (0..6).map(|i| (0..6).map(|j| if i == j { 0.25 } else { 0.0 }).collect::<Vec<f64>>()).collect::<Vec<_>>(),
        "x0": [0, 0, 0, 0, 0, 0],
        "d": 1, "forgetting": 0.2,
        "identification": {
            "process_noise": [[1e-4, 0, 0], [0, 1e-4, 0], [0, 0, 1e-4]],
            "measurement_noise": [[1e-4, 0], [0, 1e-4]]
        }
    })
    .to_string()
}

/// `seconds` of the true system at `theta`, sampled at `rate`.
fn samples(model: &Model, theta: f64, seconds: f64, rate: f64) -> Vec<Row> {
    let Model::Parametric(p) = model else {
        unreachable!()
    };
    let (a, b2) = p.system_at(theta);
    let sys = &p.system;
    LinearSimulation::new(LinearSimulationConfig {
        a,
        b2,
        b1: sys.b1.clone(),
        c: sys.c.clone(),
        x0: sys.x0.clone(),
        t0: 0.0,
        duration: seconds,
        period: 1.0 / rate,
        noise_sd: vec![0.01; sys.outputs()],
        process_noise_sd: vec![0.01; sys.b1.ncols()],
        input: InputSignal::default(),
        seed: 1,
    })
    .map(|s| (s.t, s.y.iter().map(|v| Some(*v)).collect(), s.u))
    .collect()
}

fn run(model: &Model, data: &[Row]) -> f64 {
    let mut est = Estimator::new(model);
    for (t, y, u) in data {
        est.step(&Measurement {
            t: *t,
            y,
            u: Some(u),
        })
        .unwrap();
    }
    est.sve_view().rho
}

fn bench(c: &mut Criterion) {
    let msd = model(include_str!("../examples/mass_spring_damper.json"));
    let data = samples(&msd, 0.83, 20.0, 50.0);
    // `SVED_BENCH_ONCE=msd` (or `chain`): one pass and out, for an
    // instruction count that does not depend on the machine's load
    // (`valgrind --tool=callgrind`).
    if let Some(which) = std::env::var_os("SVED_BENCH_ONCE") {
        let rho = if which == "msd" {
            run(&msd, &data)
        } else {
            run(
                &model(&chain()),
                &samples(&model(&chain()), 0.83, 10.0, 100.0),
            )
        };
        println!("rho {rho}");
        return;
    }
    let mut g = c.benchmark_group("parametric_sample");
    g.throughput(Throughput::Elements(data.len() as u64));
    g.bench_function("msd_n2_11_points", |b| {
        b.iter(|| run(black_box(&msd), black_box(&data)))
    });
    let chain = model(&chain());
    let data = samples(&chain, 0.83, 10.0, 100.0);
    g.throughput(Throughput::Elements(data.len() as u64));
    g.bench_function("chain_n6_21_points_2_terms", |b| {
        b.iter(|| run(black_box(&chain), black_box(&data)))
    });
    g.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10).measurement_time(std::time::Duration::from_secs(4));
    targets = bench
}
criterion_main!(benches);

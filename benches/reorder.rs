//! The cost of a late sample in a session with a reorder window
//! (docs/api.md, late and out-of-order samples): put in its place from the
//! checkpoint before it, the later samples re-applied and their revised
//! estimates written.
//!
//! `cargo bench --bench reorder`: an HTS session with identification and a
//! 1 s window has had 300 samples at 100 Hz, one frame each, through the
//! server's own stepping (`step::run`); then one sample arrives 0.995 s
//! before the last (about 100 later samples re-applied), or 0.095 s before
//! it (about 10), or in order, for comparison (and in order in the same
//! session without a window: the machine's speed at the time, by which runs
//! of different hours compare). The session is cloned for
//! each iteration outside the timed part. The allocator is the server's.
//! An estimate's JSON is written when a reader first needs it: the
//! `, written` cases also write the whole JSON of every estimate the
//! sample produced (its own and the revisions), as a full-JSON subscriber
//! or a read of the history would have it.

use criterion::{BatchSize, Criterion, criterion_group, criterion_main};
use sved::core::Estimator;
use sved::core::simulation::{Simulation, SimulationConfig};
use sved::service::bench_support::{
    Batch, Budget, DEFAULT_MAX_REQUEST, Metrics, Reorder, Track, run,
};
use sved::wire::batch::Shape;
use sved::wire::{Control, ModelSpec, Sample};

#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Samples before the timed one.
const SAMPLES: usize = 300;

/// In-order samples timed one after the other (a frame each): what a
/// session pays per sample for its window, checkpoints included.
const STREAK: usize = 100;

fn samples(n: usize) -> Vec<Sample> {
    Simulation::new(SimulationConfig {
        duration: (n as f64 + 1.0) * 0.01,
        ..SimulationConfig::default()
    })
    .take(n)
    .map(|s| Sample {
        t: s.t,
        y: Some(vec![Some(s.y[0]), Some(s.y[1])]),
        u: Some(Control(vec![s.u])),
        sensor: None,
    })
    .collect()
}

fn bench(c: &mut Criterion) {
    // The model as `sved load` creates its sessions: the HTS, identification
    // matched to the simulator's noise.
    let v = SimulationConfig::default().matched_measurement_noise();
    let spec: ModelSpec = serde_json::from_value(serde_json::json!({"kind": "hts",
        "identification": {"measurement_noise": [[v[0], 0.0], [0.0, v[1]]]}}))
    .unwrap();
    let model = spec.validate().unwrap();
    let budget = Budget::new(&model, DEFAULT_MAX_REQUEST);
    let metrics = Metrics::default();

    let data = samples(SAMPLES + STREAK);
    let (fed, next) = data.split_at(SAMPLES);
    let est = Estimator::new(&model);
    let t0 = est.t();
    let mut track = Track {
        est: est.clone(),
        seq: Some(0),
        reorder: Some(Reorder::new(1.0, t0)),
    };
    let mut plain = Track {
        est,
        seq: Some(0),
        reorder: None,
    };
    for s in fed {
        for t in [&mut track, &mut plain] {
            run(
                t,
                Batch::of(std::slice::from_ref(s), Shape::One),
                &metrics,
                &budget,
            )
            .unwrap();
        }
    }
    let last = fed[SAMPLES - 1].t;
    // A late sample `back` s before the last: the measurement of the sample
    // before its place, at its own time.
    let late = |back: f64| {
        let t = last - back;
        let before = fed.iter().rev().find(|s| s.t <= t).unwrap();
        let later = fed.iter().filter(|s| s.t > t).count();
        (
            Sample {
                t,
                ..before.clone()
            },
            later,
        )
    };

    let mut g = c.benchmark_group("reorder");
    let mut case = |name: &str, track: &Track, frames: &[Sample], write: bool| {
        g.bench_function(name, |b| {
            b.iter_batched(
                || track.clone(),
                |mut tr| {
                    let mut bytes = 0;
                    let outs: Vec<_> = (frames.iter())
                        .map(|sample| {
                            let frame = Batch::of(std::slice::from_ref(sample), Shape::One);
                            let out = run(&mut tr, frame, &metrics, &budget).unwrap();
                            if write {
                                bytes += out
                                    .held
                                    .iter()
                                    .map(|h| h.json.as_str().len())
                                    .sum::<usize>();
                            }
                            out
                        })
                        .collect();
                    (tr, outs, bytes)
                },
                BatchSize::PerIteration,
            )
        });
    };
    let (far, far_later) = late(0.995);
    let (near, near_later) = late(0.095);
    eprintln!(
        "late samples: 0.995 s back re-applies {far_later} later samples, 0.095 s back {near_later}"
    );
    let (far, near, next) = (&[far][..], &[near][..], &next[..1]);
    case("late_0.995s", &track, far, false);
    case("late_0.995s, written", &track, far, true);
    case("late_0.095s", &track, near, false);
    case("late_0.095s, written", &track, near, true);
    case("in_order", &track, next, false);
    case("in_order, written", &track, next, true);
    case("in_order_no_window", &plain, next, false);
    let streak = &data[SAMPLES..];
    case("in_order_x100", &track, streak, false);
    case("in_order_x100_no_window", &plain, streak, false);
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);

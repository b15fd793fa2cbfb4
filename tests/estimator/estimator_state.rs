//! `Estimator::state` / `Estimator::restore`: a restored estimator continues
//! bit for bit like the one it was taken from.

use serde_json::Value;
use sved::core::{Estimator, Model};
use sved::wire::{Estimate, ModelSpec, Sample};

fn model(v: &Value) -> Model {
    let spec: ModelSpec = serde_json::from_value(v.clone()).expect("model");
    spec.validate().expect("valid")
}

fn estimate(est: &Estimator) -> String {
    serde_json::to_string(&Estimate::of(est)).expect("json")
}

/// Steps an uninterrupted estimator and one restored from a state export
/// every `every` samples; their estimates must be identical.
fn check(model_json: &Value, samples: &[Sample], every: usize) {
    let m = model(model_json);
    let mut a = Estimator::new(&m);
    let mut b = Estimator::new(&m);
    for (i, s) in samples.iter().enumerate() {
        if i % every == every - 1 {
            let state = b.state();
            b = Estimator::restore(&m, &state).expect("restore");
            assert_eq!(b.state(), state, "state round trip at {i}");
        }
        a.step(&s.measurement()).expect("step a");
        b.step(&s.measurement()).expect("step b");
        assert_eq!(estimate(&a), estimate(&b), "sample {i}");
    }
}

#[test]
fn hts_with_identification_restores_exactly() {
    // Irregular intervals (dropped samples) and missing outputs exercise the
    // MMAE's discretisation cache and every observation mask.
    let mut samples = crate::support::samples(3_000, 7);
    samples.retain(|s| ((s.t * 100.0).round() as u64) % 7 != 3);
    for (i, s) in samples.iter_mut().enumerate() {
        if let Some(y) = &mut s.y {
            if i % 11 == 0 {
                y[0] = None;
            }
            if i % 13 == 0 {
                y[1] = None;
            }
        }
    }
    check(&crate::support::hts_model(), &samples, 97);
}

#[test]
fn hts_with_identification_restores_exactly_with_jittered_time_stamps() {
    // Every interval new: the discretisation cache is full and each sample
    // evicts (and reuses) its oldest entry, before and after a restore.
    let mut samples = crate::support::samples(1_500, 5);
    for (i, s) in samples.iter_mut().enumerate() {
        s.t += 4e-4 * ((i as f64) * 2.399).sin();
    }
    check(&crate::support::hts_model(), &samples, 61);
}

#[test]
fn hts_without_identification_restores_exactly() {
    check(
        &serde_json::json!({"kind": "hts"}),
        &crate::support::samples(1_000, 3),
        50,
    );
}

#[test]
fn linear_restores_exactly() {
    check(
        &crate::support::linear_model(),
        &crate::support::linear_samples(1_000),
        33,
    );
}

#[test]
fn a_state_of_another_model_is_refused() {
    let hts = model(&crate::support::hts_model());
    let lin = model(&crate::support::linear_model());
    let state = Estimator::new(&hts).state();
    assert!(Estimator::restore(&lin, &state).is_err());
    let plain = model(&serde_json::json!({"kind": "hts"}));
    assert!(Estimator::restore(&plain, &state).is_err());
}

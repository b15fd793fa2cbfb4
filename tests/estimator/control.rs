//! A running estimator under control: a reset equals a fresh estimator of
//! the model edited by hand to start there (x0, P0, t0, identification's
//! prior), a model carried over continues as the state says, and the
//! changes that cannot keep the state are refused.

use serde_json::{Value, json};
use sved::core::Estimator;
use sved::core::estimator::{ModelChangeError, ResetTo};
use sved::core::model::Model;
use sved::wire::model::ResetSpec;
use sved::wire::{ModelSpec, Sample, write_estimate};

use crate::support::{hts_model, linear_model, linear_samples, parametric_model, samples};

fn model(v: &Value) -> Model {
    ModelSpec::from_json(&v.to_string()).expect("model")
}

/// Steps `est` through `samples`, returning each estimate's JSON.
fn run(est: &mut Estimator, samples: &[Sample]) -> Vec<String> {
    samples
        .iter()
        .map(|s| {
            est.step(&s.measurement()).expect("step");
            let mut out = String::new();
            write_estimate(est, None, &mut out);
            out
        })
        .collect()
}

#[test]
fn a_reset_equals_a_fresh_estimator_of_the_model_started_there() {
    let mut all = samples(300, 3);
    // The held control is kept through a reset, and a fresh estimator holds
    // u = 0 until its first sample: zero before the reset makes them agree.
    all[149].u = Some(sved::wire::Control(vec![0.0]));
    let base = hts_model();
    let m = model(&base);
    let mut est = Estimator::new(&m);
    run(&mut est, &all[..150]);
    let t = all[149].t + 0.004;
    let probabilities: Vec<f64> = (0..11).map(|i| if i == 6 { 0.5 } else { 0.05 }).collect();
    let to = ResetSpec {
        t: Some(t),
        x0: Some(vec![0.05, -0.1]),
        p0: Some(vec![vec![0.5, 0.1], vec![0.1, 2.0]]),
        p0_inv: None,
        probabilities: Some(probabilities.clone()),
    }
    .validate(&m, est.t())
    .expect("a valid reset");
    let mut reset = est.reset(&m, &to);
    // The oracle: the model's JSON with x0, p0, t0 and the prior written in.
    let mut edited = base.clone();
    edited["x0"] = json!([0.05, -0.1]);
    edited["p0"] = json!([[0.5, 0.1], [0.1, 2.0]]);
    edited["t0"] = json!(t);
    edited["identification"]["prior"] = json!(probabilities);
    let mut fresh = Estimator::new(&model(&edited));
    let rest = &all[150..];
    assert_eq!(run(&mut reset, rest), run(&mut fresh, rest));
}

#[test]
fn a_reset_to_the_models_initial_set_keeps_only_the_time() {
    let all = linear_samples(200);
    let base = linear_model();
    let m = model(&base);
    let mut est = Estimator::new(&m);
    run(&mut est, &all[..100]);
    let to = ResetTo {
        t: all[99].t,
        ..ResetTo::default()
    };
    let mut reset = est.reset(&m, &to);
    let mut edited = base.clone();
    edited["t0"] = json!(all[99].t);
    let mut fresh = Estimator::new(&model(&edited));
    assert_eq!(run(&mut reset, &all[100..]), run(&mut fresh, &all[100..]));
}

#[test]
fn the_same_model_carried_over_changes_nothing() {
    let all = samples(200, 5);
    for base in [hts_model(), json!({"kind": "hts"})] {
        let m = model(&base);
        let mut a = Estimator::new(&m);
        let mut b = Estimator::new(&m);
        run(&mut a, &all[..100]);
        run(&mut b, &all[..100]);
        let mut b = b.with_model(&m).expect("same model");
        assert_eq!(run(&mut a, &all[100..]), run(&mut b, &all[100..]));
    }
}

#[test]
fn a_new_d_carries_p_xhat_rho_and_the_filters_over() {
    let all = samples(200, 5);
    let base = hts_model();
    let mut est = Estimator::new(&model(&base));
    run(&mut est, &all[..100]);
    let before = est.state();
    let mut edited = base.clone();
    edited["d"] = json!(2.5);
    edited["identification"]["confidence"] = json!(2.0);
    let new = model(&edited);
    let changed = est.with_model(&new).expect("same dimensions and grid");
    let after = changed.state();
    assert_eq!(after.sve.p, before.sve.p);
    assert_eq!(after.sve.xhat, before.sve.xhat);
    assert_eq!(after.sve.rho, before.sve.rho);
    assert_eq!(after.sve.d, 2.5);
    let (a, b) = (
        after.identification.as_ref().unwrap(),
        before.identification.as_ref().unwrap(),
    );
    assert_eq!(a.mmae.filters, b.mmae.filters);
    assert_eq!(a.mmae.probabilities, b.mmae.probabilities);
    assert!(
        a.interval.1 - a.interval.0 <= b.interval.1 - b.interval.0,
        "a confidence of 2 narrows the interval"
    );
    // It continues as a fresh estimator of the new model restored to that state.
    let mut restored = Estimator::restore(&new, &after).expect("fits");
    let mut changed = changed;
    assert_eq!(
        run(&mut changed, &all[100..]),
        run(&mut restored, &all[100..])
    );
}

#[test]
fn changes_that_cannot_keep_the_state_are_refused() {
    let hts = Estimator::new(&model(&json!({"kind": "hts"})));
    let with_id = Estimator::new(&model(&hts_model()));
    let linear = Estimator::new(&model(&linear_model()));
    assert!(matches!(
        hts.with_model(&model(&linear_model())),
        Err(ModelChangeError::Kind {
            old: "hts",
            new: "linear"
        })
    ));
    assert!(matches!(
        hts.with_model(&model(&hts_model())),
        Err(ModelChangeError::IdentificationAdded)
    ));
    let mut other_grid = hts_model();
    other_grid["identification"]["masses"] = json!([50, 60, 70, 80, 90, 100]);
    assert!(matches!(
        with_id.with_model(&model(&other_grid)),
        Err(ModelChangeError::Grid)
    ));
    let mut three = linear_model();
    three["a"] = json!([[0, 1, 0], [0, 0, 1], [-1, -1, -1]]);
    three["b1"] = json!([[0], [0], [1]]);
    three["c"] = json!([[1, 0, 0]]);
    three["p0"] = json!([[1, 0, 0], [0, 1, 0], [0, 0, 1]]);
    three["x0"] = json!([0, 0, 0]);
    assert!(matches!(
        linear.with_model(&model(&three)),
        Err(ModelChangeError::Dimension {
            what: "states",
            old: 2,
            new: 3
        })
    ));
    // Turning identification off keeps the SVE.
    let off = with_id
        .with_model(&model(&json!({"kind": "hts"})))
        .expect("identification off");
    assert!(off.identification().is_none());
    assert_eq!(off.state().sve, with_id.state().sve);
}

#[test]
fn a_parametric_reset_with_probabilities_equals_its_prior() {
    let base = parametric_model();
    let m = model(&base);
    let grid = m.grid().expect("identification").len();
    let mut est = Estimator::new(&m);
    let all = linear_samples(120);
    run(&mut est, &all[..60]);
    let mut p = vec![0.0; grid];
    p[0] = 0.25;
    p[grid - 1] = 0.75;
    let to = ResetTo {
        t: all[59].t,
        probabilities: Some(p.clone()),
        ..ResetTo::default()
    };
    let mut reset = est.reset(&m, &to);
    let mut edited = base.clone();
    edited["t0"] = json!(all[59].t);
    edited["identification"]["prior"] = json!(p);
    let mut fresh = Estimator::new(&model(&edited));
    // The example has one control: the samples set none, so both hold u = 0.
    assert_eq!(run(&mut reset, &all[60..]), run(&mut fresh, &all[60..]));
}

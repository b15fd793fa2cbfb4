//! Diagnostics, the outlier gate and named sensors against independent
//! references: the innovation energy against the drop of rho of a
//! measurement-only jump and the closed form e'(R^-1 + C P C')^-1 e; the
//! gate against the same run without the outliers' y; two sensors against
//! the one-sensor model with missing outputs.

use nalgebra::{DMatrix, DVector};
use serde_json::{Value, json};
use sved::core::estimator::{Estimator, Measurement};
use sved::core::model::Model;
use sved::core::simulation::{Simulation, SimulationConfig};
use sved::wire::{ModelSpec, Sample, write_estimate};

use crate::support::{hts_model, parametric_model, samples};

fn model(v: &Value) -> Model {
    ModelSpec::from_json(&v.to_string()).expect("model")
}

fn estimate(est: &Estimator) -> String {
    let mut out = String::new();
    write_estimate(est, None, &mut out);
    out
}

/// The estimate as JSON without the named fields.
fn without(json: &str, keys: &[&str]) -> Value {
    let mut v: Value = serde_json::from_str(json).expect("estimate");
    for k in keys {
        v.as_object_mut().unwrap().remove(*k);
    }
    v
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * a.abs().max(b.abs()).max(1e-300) + 1e-14
}

/// A linear model with R invertible and no Kd: the measurement's energy has
/// the closed form of docs/estimator.md section 2.
fn oscillator() -> Value {
    json!({"kind": "linear", "a": [[0.0, 1.0], [-4.0, -0.4]], "b1": [[0.0], [1.0]],
           "b2": [[0.0], [1.0]], "k": [[0.3, 0.0]],
           "c": [[1.0, 0.0], [0.0, 1.0]], "q": [[2.0]], "r": [[3.0, 0.5], [0.5, 1.0]],
           "p0": [[1.0, 0.0], [0.0, 1.0]], "x0": [0.2, 0.0], "d": 2.0})
}

fn oscillator_samples(n: usize) -> Vec<Sample> {
    (1..=n)
        .map(|j| {
            let t = 0.02 * j as f64;
            let y1 = (2.0 * t).cos() * 0.2 + 0.01 * (37.0 * t).sin();
            let y2 = if j % 3 == 0 {
                None
            } else {
                Some(-(2.0 * t).sin() * 0.4)
            };
            Sample {
                t,
                y: Some(vec![Some(y1), y2]),
                u: Some(sved::wire::Control(vec![0.1 * (t).sin()])),
                sensor: None,
            }
        })
        .collect()
}

#[test]
fn the_energy_is_the_drop_of_rho_and_its_closed_form() {
    let m = model(&oscillator());
    let r = DMatrix::from_row_slice(2, 2, &[3.0, 0.5, 0.5, 1.0]);
    let mut est = Estimator::new(&m);
    est.set_diagnostics(true);
    for s in oscillator_samples(300) {
        // Before the jump: the same propagation, with a sample without y
        // (for Kd = 0 its jump leaves P, xhat and rho as they are).
        let mut minus = est.clone();
        let u = s.u.as_ref().map(|c| &c.0[..]);
        minus
            .step(&Measurement { t: s.t, y: &[], u })
            .expect("step");
        est.step(&s.measurement()).expect("step");
        let (before, after) = (minus.sve_view(), est.sve_view());
        let d = est.diagnostics().expect("on");
        let energy = d.energy.expect("a measurement");
        assert!(
            close(energy, before.rho - after.rho, 1e-9),
            "t = {}: energy {energy:e}, drop of rho {:e}",
            s.t,
            before.rho - after.rho
        );
        assert_eq!(d.budget, before.d + before.rho);
        let share = d.budget_share().expect("budget left");
        assert!(share >= 0.0 && share.is_finite());
        // The closed form over the observed outputs.
        let y = s.y.as_ref().unwrap();
        let obs: Vec<usize> = (0..2).filter(|&i| y[i].is_some()).collect();
        let p = DMatrix::from_column_slice(2, 2, before.p);
        let x = DVector::from_column_slice(before.centre);
        let c = DMatrix::identity(2, 2).select_rows(&obs);
        let e = DVector::from_iterator(obs.len(), obs.iter().map(|&i| y[i].unwrap() - x[i]));
        // The missing output's weight is the Schur complement, so R_o^-1 is
        // the marginal of R^-1: (R^-1)_oo.
        let r_inv = r.clone().try_inverse().unwrap();
        let s_mat = r_inv.select_rows(&obs).select_columns(&obs) + &c * &p * c.transpose();
        let closed = e.dot(&(s_mat.try_inverse().unwrap() * &e));
        assert!(
            close(energy, closed, 1e-9),
            "t = {}: {energy:e} vs {closed:e}",
            s.t
        );
        for (k, &i) in obs.iter().enumerate() {
            let got = d.innovation[i].expect("observed");
            assert!(close(got, e[k], 1e-12), "innovation {i}: {got} vs {}", e[k]);
        }
        for i in (0..2).filter(|i| y[*i].is_none()) {
            assert_eq!(d.innovation[i], None);
        }
    }
}

#[test]
fn diagnostics_change_no_estimate() {
    let hts = hts_model();
    let all = samples(300, 2);
    let osc = oscillator_samples(300);
    for (m, s) in [
        (hts, &all),
        (oscillator(), &osc),
        (parametric_model(), &crate::support::linear_samples(300)),
    ] {
        let mut plain = Estimator::new(&model(&m));
        let mut diag = plain.clone();
        diag.set_diagnostics(true);
        for s in s {
            plain.step(&s.measurement()).expect("step");
            diag.step(&s.measurement()).expect("step");
            let (a, b) = (estimate(&plain), estimate(&diag));
            assert_eq!(
                serde_json::from_str::<Value>(&a).unwrap(),
                without(&b, &["diagnostics"])
            );
        }
    }
}

#[test]
fn the_log_likelihoods_are_the_filters_own() {
    let mut est = Estimator::new(&model(&hts_model()));
    est.set_diagnostics(true);
    for s in samples(200, 4) {
        est.step(&s.measurement()).expect("step");
        let Estimator::Hts(h) = &est else {
            unreachable!()
        };
        let bank = h.mmae().expect("identification").log_likelihoods();
        assert_eq!(est.diagnostics().unwrap().log_likelihoods(), bank);
        assert!(bank.is_some_and(|ll| ll.len() == 11 && ll.iter().all(|v| v.is_finite())));
    }
    // A sample without y scores nothing.
    let t = est.t() + 0.01;
    est.step(&Measurement { t, y: &[], u: None }).unwrap();
    assert_eq!(est.diagnostics().unwrap().log_likelihoods(), None);
    assert_eq!(est.diagnostics().unwrap().energy, None);
}

/// The HTS run at 75 kg with outliers of 1.5 rad planted on theta every
/// 2.5 s (samples 125, 375, ...); returns (sample, truth) pairs.
fn with_outliers() -> Vec<(Sample, [f64; 2])> {
    let sim = Simulation::new(SimulationConfig {
        mass: 75.0,
        duration: 20.0,
        ..Default::default()
    });
    sim.enumerate()
        .map(|(i, s)| {
            let mut y0 = s.y[0];
            if i % 250 == 125 {
                y0 += 1.5;
            }
            let sample = Sample {
                t: s.t,
                y: Some(vec![Some(y0), Some(s.y[1])]),
                u: Some(sved::wire::Control(vec![s.u])),
                sensor: None,
            };
            (sample, s.x)
        })
        .collect()
}

fn contains(est: &Estimator, x: &[f64; 2]) -> bool {
    let v = est.sve_view();
    let p = DMatrix::from_column_slice(2, 2, v.p);
    let e = DVector::from_column_slice(x) - DVector::from_column_slice(v.centre);
    let q = e.dot(&p.cholesky().expect("P positive definite").solve(&e));
    q <= (v.d + v.rho) * (1.0 + 1e-9) + 1e-12
}

#[test]
fn the_gate_keeps_the_set_through_outliers_that_invalidate_it_without() {
    let run = with_outliers();
    let mut open = Estimator::new(&model(&json!({"kind": "hts"})));
    let mut invalidated = None;
    for (i, (s, _)) in run.iter().enumerate() {
        open.step(&s.measurement()).expect("step");
        if !open.sve_view().realizable() && invalidated.is_none() {
            invalidated = Some(i);
        }
    }
    assert!(
        invalidated.is_some(),
        "without the gate the outliers invalidate the model"
    );
    let gate = json!({"kind": "hts", "gate": {"budget_share": 0.5}});
    let mut gated = Estimator::new(&model(&gate));
    let mut refused = Vec::new();
    for (i, (s, x)) in run.iter().enumerate() {
        gated.step(&s.measurement()).expect("step");
        assert!(gated.sve_view().realizable(), "sample {i}: realizable");
        assert!(contains(&gated, x), "sample {i}: the truth is in the set");
        if gated.gated() {
            refused.push(i);
        }
    }
    let planted: Vec<usize> = (0..run.len()).filter(|i| i % 250 == 125).collect();
    for i in &planted {
        assert!(
            refused.contains(i),
            "outlier {i} gated (gated: {refused:?})"
        );
    }
    assert!(
        refused.len() <= 2 * planted.len(),
        "few samples gated: {refused:?}"
    );
    // Gated samples are samples without y: the run with their y removed
    // gives the same estimates, sample for sample.
    let mut again = Estimator::new(&model(&gate));
    let mut bare = Estimator::new(&model(&gate));
    for (i, (s, _)) in run.iter().enumerate() {
        again.step(&s.measurement()).expect("step");
        let mut s = s.clone();
        if refused.contains(&i) {
            s.y = None;
        }
        bare.step(&s.measurement()).expect("step");
        assert_eq!(
            without(&estimate(&again), &["gated"]),
            without(&estimate(&bare), &["gated"]),
            "sample {i}"
        );
    }
}

/// Two sensors at different rates (`fast` every 0.01 s, `slow` every
/// 0.025 s), as samples of the named-sensor model and as samples of the
/// stacked one-sensor model with the other output missing.
fn two_rates() -> (Vec<Sample>, Vec<Sample>) {
    let mut named = Vec::new();
    let mut stacked = Vec::new();
    for k in 1..=400 {
        let t = 0.005 * k as f64;
        let (fast, slow) = (k % 2 == 0, k % 5 == 0);
        if !(fast || slow) {
            continue;
        }
        let y1 = (1.3 * t).sin() * 0.2;
        let y2 = (1.3 * t).cos() * 0.26 + 0.01;
        for (on, sensor, y, full) in [
            (fast, None, y1, vec![Some(y1), None]),
            (slow, Some("speed"), y2, vec![None, Some(y2)]),
        ] {
            if !on {
                continue;
            }
            let u = Some(sved::wire::Control(vec![0.05 * t]));
            named.push(Sample {
                t,
                y: Some(vec![Some(y)]),
                u: u.clone(),
                sensor: sensor.map(String::from),
            });
            stacked.push(Sample {
                t,
                y: Some(full),
                u,
                sensor: None,
            });
        }
    }
    (named, stacked)
}

fn run_all(m: &Model, samples: &[Sample], diagnostics: bool) -> Vec<String> {
    let mut est = Estimator::new(m);
    est.set_diagnostics(diagnostics);
    let mut placed = Vec::new();
    samples
        .iter()
        .map(|s| {
            let m = s
                .measurement_of(est.sensors(), est.outputs(), &mut placed)
                .expect("known sensor");
            est.step(&m).expect("step");
            estimate(&est)
        })
        .collect()
}

#[test]
fn two_sensors_equal_the_stacked_model_with_missing_outputs() {
    let (named, stacked) = two_rates();
    let mut msd = parametric_model();
    msd["b2"] = json!([[0.0], [1.0]]);
    let mut msd_stacked = msd.clone();
    msd["sensors"] = json!([{"name": "speed", "c": [[0, 1]], "r": [[2.0]],
                             "measurement_noise": [[0.0004]]}]);
    msd_stacked["c"] = json!([[1, 0], [0, 1]]);
    msd_stacked["r"] = json!([[10, 0], [0, 2.0]]);
    msd_stacked["identification"]["measurement_noise"] = json!([[0.0001, 0], [0, 0.0004]]);
    let mut lin = oscillator();
    lin["c"] = json!([[1.0, 0.0]]);
    lin["r"] = json!([[3.0]]);
    let mut lin_stacked = lin.clone();
    lin["sensors"] = json!([{"name": "speed", "c": [[0.0, 1.0]], "r": [[0.5]]}]);
    lin_stacked["c"] = json!([[1.0, 0.0], [0.0, 1.0]]);
    lin_stacked["r"] = json!([[3.0, 0.0], [0.0, 0.5]]);
    for (with, without) in [(msd, msd_stacked), (lin, lin_stacked)] {
        for diagnostics in [false, true] {
            assert_eq!(
                run_all(&model(&with), &named, diagnostics),
                run_all(&model(&without), &stacked, diagnostics)
            );
        }
    }
}

#[test]
fn a_sample_of_an_unknown_sensor_or_of_the_wrong_size_is_refused() {
    let mut lin = oscillator();
    lin["c"] = json!([[1.0, 0.0]]);
    lin["r"] = json!([[3.0]]);
    lin["sensors"] = json!([{"name": "speed", "c": [[0.0, 1.0]], "r": [[0.5]]}]);
    let est = Estimator::new(&model(&lin));
    let mut placed = Vec::new();
    let sample = |sensor: &str, y: Vec<Option<f64>>| Sample {
        t: 0.1,
        y: Some(y),
        u: None,
        sensor: Some(sensor.into()),
    };
    let unknown = sample("sped", vec![Some(1.0)]);
    let e = unknown
        .measurement_of(est.sensors(), est.outputs(), &mut placed)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "sensor: the model has no sensor \"sped\" (its named sensors: speed)"
    );
    let long = sample("speed", vec![Some(1.0), Some(2.0)]);
    let e = long
        .measurement_of(est.sensors(), est.outputs(), &mut placed)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "y has 2 entries, sensor \"speed\" has 1 outputs"
    );
    let default = Sample {
        sensor: None,
        ..sample("speed", vec![Some(1.0), None])
    };
    let e = default
        .measurement_of(est.sensors(), est.outputs(), &mut placed)
        .unwrap_err();
    assert_eq!(
        e.to_string(),
        "y has 2 entries, the default sensor has 1 outputs"
    );
}

#[test]
fn sensors_gates_and_priors_are_validated_naming_the_field() {
    let mut lin = oscillator();
    let bad = |patch: &dyn Fn(&mut Value)| {
        let mut m = lin.clone();
        patch(&mut m);
        ModelSpec::from_json(&m.to_string())
            .unwrap_err()
            .to_string()
    };
    let s = |v: Value| move |m: &mut Value| m["sensors"] = v.clone();
    assert_eq!(
        bad(&s(json!([{"name": "a", "c": [[1.0]], "r": [[1.0]]}]))),
        "sensors[0].c: must have 2 columns, has 1"
    );
    assert_eq!(
        bad(&s(json!([{"name": "a", "c": [[1.0, 0.0]], "r": [[1.0]]},
                       {"name": "a", "c": [[1.0, 0.0]], "r": [[1.0]]}]))),
        "sensors[1].name: \"a\" is given twice"
    );
    assert_eq!(
        bad(&s(json!([{"name": "", "c": [[1.0, 0.0]], "r": [[1.0]]}]))),
        "sensors[0].name: must have 1 to 64 characters, has 0"
    );
    assert_eq!(
        bad(&s(json!([{"name": "a", "c": [[1.0, 0.0]], "r": [[-1.0]]}]))),
        "sensors[0].r: must be positive semi-definite (an eigenvalue is -1)"
    );
    assert_eq!(
        bad(&|m: &mut Value| m["gate"] = json!({"budget_share": 0})),
        "gate.budget_share: must be > 0, got 0"
    );
    let mut msd = parametric_model();
    msd["sensors"] = json!([{"name": "v", "c": [[0, 1]], "r": [[1]]}]);
    assert_eq!(
        ModelSpec::from_json(&msd.to_string())
            .unwrap_err()
            .to_string(),
        "sensors[0].measurement_noise: required with identification: the sensor's 1x1 \
         measurement-noise covariance"
    );
    let mut hts = hts_model();
    hts["identification"]["prior"] = json!([0.5, 0.5]);
    assert_eq!(
        ModelSpec::from_json(&hts.to_string())
            .unwrap_err()
            .to_string(),
        "identification.prior: must have 11 entries (one per grid point), has 2"
    );
    hts["identification"]["prior"] = json!(vec![0.1; 11]);
    assert!(
        ModelSpec::from_json(&hts.to_string())
            .unwrap_err()
            .to_string()
            .starts_with("identification.prior: must sum to 1, sums to 1.09")
    );
    lin["sensors"] = json!([]);
    ModelSpec::from_json(&lin.to_string()).expect("no named sensors is fine");
}

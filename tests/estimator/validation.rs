//! Model validation (realizable), verifiability (Riccati escape), bad input
//! of every kind, and property tests of the parsers and the SVE invariants.

use proptest::prelude::*;
use serde_json::json;
use sved::core::estimator::{Estimator, Measurement, StepError};
use sved::core::model::{HtsModel, Model};
use sved::core::simulation::{Simulation, SimulationConfig};
use sved::wire::{Estimate, ModelSpec, Sample};

fn model(v: serde_json::Value) -> Result<Model, sved::wire::ModelError> {
    ModelSpec::from_json(&v.to_string())
}

fn scalar_system(k: f64, r: f64) -> serde_json::Value {
    json!({"kind": "linear", "a": [[0.0]], "b1": [[1.0]], "k": [[k]], "c": [[1.0]],
           "q": [[1.0]], "r": [[r]], "p0": [[1.0]], "x0": [0.5], "d": 1.0})
}

#[test]
fn data_from_a_different_system_turn_realizable_false() {
    // The model: a nearly constant state, measured precisely (R = 1e4).
    let m = model(scalar_system(0.0, 1e4)).unwrap();
    // Consistent data: the state is 0.5, measured with tiny noise.
    let mut est = Estimator::new(&m);
    for j in 1..=100 {
        let y = 0.5 + 1e-3 * ((j * 7919) % 13) as f64 / 13.0;
        est.step(&Measurement {
            t: 0.01 * j as f64,
            y: &[Some(y)],
            u: None,
        })
        .unwrap();
        assert!(
            est.sve_view().realizable(),
            "consistent data invalidated the model at sample {j}"
        );
    }
    // Data from another system: a square wave of amplitude 1 that the model cannot follow.
    let mut est = Estimator::new(&m);
    let mut invalidated = None;
    for j in 1..=100 {
        let y = if (j / 5) % 2 == 0 { 0.0 } else { 1.0 };
        est.step(&Measurement {
            t: 0.01 * j as f64,
            y: &[Some(y)],
            u: None,
        })
        .unwrap();
        if !est.sve_view().realizable() {
            invalidated.get_or_insert(j);
        }
    }
    let j = invalidated.expect("a square wave never invalidated the model");
    assert!(j <= 20, "invalidated only at sample {j}");
    let e = Estimate::of(&est);
    assert!(!e.realizable && e.verifiable);
}

#[test]
fn hts_data_from_a_heavier_rider_invalidate_a_narrow_precise_model() {
    // Precise measurements (R = 1e5 I) and a 50..51 kg model; the rider weighs 100 kg.
    let spec = json!({"kind": "hts", "mass_range": [50, 51], "r": [[1e5, 0], [0, 1e5]],
                      "x0": [0.0, 0.0], "p0": [[0.01, 0], [0, 0.01]]});
    let m = model(spec).unwrap();
    let run = |mass: f64| {
        let mut est = Estimator::new(&m);
        let sim = Simulation::new(SimulationConfig {
            mass,
            noise_sd: [1e-4, 1e-4],
            ..Default::default()
        });
        sim.take(1000).all(|s| {
            est.step(&Measurement {
                t: s.t,
                y: &[Some(s.y[0]), Some(s.y[1])],
                u: Some(&[s.u]),
            })
            .unwrap();
            est.sve_view().realizable()
        })
    };
    assert!(
        !run(100.0),
        "a 100 kg rider did not invalidate the 50..51 kg model"
    );
}

#[test]
fn a_riccati_escape_reports_verifiable_false_and_never_nan() {
    // p' = 1 + 100 p^2 from p = 1 escapes before t = pi/20; no measurements to stop it.
    let m = model(scalar_system(10.0, 1.0)).unwrap();
    let mut est = Estimator::new(&m);
    let mut escaped_at = None;
    for j in 1..=20 {
        let t = 0.01 * j as f64;
        est.step(&Measurement { t, y: &[], u: None }).unwrap();
        let e = Estimate::of(&est);
        let text = serde_json::to_string(&e).unwrap();
        assert!(!text.contains("NaN") && !text.contains("inf"), "{text}");
        if !e.verifiable {
            escaped_at.get_or_insert(t);
            assert!(e.p.is_none() && e.centre.is_none() && e.rho.is_none() && !e.realizable);
        }
    }
    let t = escaped_at.expect("no escape reported");
    // Exact escape time of p' = 1 + 100 p^2, p(0) = 1: (pi/2 - atan(10)) / 10 = 0.00997 s.
    assert!(t <= 0.02, "escape reported only at {t}");
    // Measurements do not bring it back: unverifiable for ever after.
    est.step(&Measurement {
        t: 0.5,
        y: &[Some(0.1)],
        u: None,
    })
    .unwrap();
    assert!(!est.sve_view().verifiable);
}

fn expect_model_error(v: serde_json::Value, field: &str, words: &str) {
    match model(v.clone()) {
        Ok(_) => panic!("accepted {v}"),
        Err(e) => {
            let msg = e.to_string();
            assert!(
                e.field.contains(field),
                "field {:?} does not name {field}: {msg}",
                e.field
            );
            assert!(
                msg.contains(words),
                "message {msg:?} does not say {words:?}"
            );
        }
    }
}

#[test]
fn every_bad_model_gets_an_error_naming_the_field() {
    let lin = scalar_system(0.0, 1.0);
    let with = |k: &str, v: serde_json::Value| {
        let mut m = lin.clone();
        m[k] = v;
        m
    };
    expect_model_error(
        json!({"kind": "hts", "colour": 1}),
        "model",
        "unknown field `colour`",
    );
    expect_model_error(json!({"kind": "spaceship"}), "model", "unknown variant");
    // Forgetting (docs/estimator.md section 7), every kind: finite and >= 0.
    expect_model_error(
        json!({"kind": "hts", "forgetting": -0.5}),
        "forgetting",
        ">= 0",
    );
    expect_model_error(with("forgetting", json!(-1e-9)), "forgetting", ">= 0");
    expect_model_error(with("forgetting", json!("fast")), "model", "invalid type");
    expect_model_error(
        json!({"kind": "hts", "mass_range": [100, 50]}),
        "mass_range",
        "above",
    );
    expect_model_error(
        json!({"kind": "hts", "mass_range": [-1, 50]}),
        "mass_range",
        "> 0",
    );
    expect_model_error(json!({"kind": "hts", "d": 0}), "d", "> 0");
    expect_model_error(json!({"kind": "hts", "d": -1}), "d", "> 0");
    expect_model_error(
        json!({"kind": "hts", "p0": [[1, 0], [0, -1]]}),
        "p0",
        "positive definite",
    );
    expect_model_error(
        json!({"kind": "hts", "p0_inv": [[1, 2], [0, 1]]}),
        "p0_inv",
        "symmetric",
    );
    expect_model_error(json!({"kind": "hts", "p0": [[1, 0]]}), "p0", "2 rows");
    expect_model_error(
        json!({"kind": "hts", "p0": [[1, 0], [0, 1]], "p0_inv": [[1, 0], [0, 1]]}),
        "p0",
        "not both",
    );
    expect_model_error(
        json!({"kind": "hts", "r": [[1, 0], [0, -1]]}),
        "r",
        "semi-definite",
    );
    expect_model_error(json!({"kind": "hts", "q": [[0]]}), "q", "positive definite");
    expect_model_error(json!({"kind": "hts", "x0": [1, 2, 3]}), "x0", "2 entries");
    expect_model_error(
        json!({"kind": "hts", "plant": {"m1": -80}}),
        "plant.m1",
        "> 0",
    );
    expect_model_error(
        json!({"kind": "hts", "plant": {"mass": 80}}),
        "model",
        "unknown field",
    );
    expect_model_error(
        json!({"kind": "hts", "identification": {"masses": [60, 50]}}),
        "identification.masses",
        "increasing",
    );
    expect_model_error(
        json!({"kind": "hts", "identification": {"masses": [40, 60]}}),
        "identification.masses",
        "outside",
    );
    expect_model_error(
        json!({"kind": "hts", "identification": {"masses": [60]}}),
        "identification.masses",
        "2 to",
    );
    expect_model_error(
        json!({"kind": "hts", "identification": {"confidence": 0}}),
        "identification.confidence",
        "> 0",
    );
    expect_model_error(
        json!({"kind": "hts", "identification": {"probability_floor": 0.5}}),
        "identification.probability_floor",
        "[0, 1/11)",
    );
    expect_model_error(
        json!({"kind": "hts", "identification": {"measurement_noise": [[1, 0], [0, 0]]}}),
        "identification.measurement_noise",
        "positive definite",
    );
    expect_model_error(
        json!({"kind": "hts", "integrator": {"step_factor": 2}}),
        "integrator.step_factor",
        "at most 1",
    );
    expect_model_error(with("a", json!([[1, 2]])), "a", "square");
    expect_model_error(with("b1", json!([[1], [2]])), "b1", "1 rows");
    expect_model_error(with("c", json!([[1, 2]])), "c", "1 columns");
    expect_model_error(with("a", json!([[1], [2, 3]])), "a", "row 1 has 2 entries");
    expect_model_error(with("k", json!([[1, 1]])), "k", "1 columns");
    expect_model_error(with("gd", json!([[1]])), "gd", "without kd");
    expect_model_error(with("r", json!([[-1]])), "r", "semi-definite");
    expect_model_error(with("a", json!(vec![vec![0.0; 40]; 40])), "a", "at most 32");
    expect_model_error(
        json!({"kind": "linear", "a": [[0]], "b1": [[1]], "c": [[1]], "q": [[1]], "r": [[1]], "x0": [0]}),
        "p0",
        "required",
    );
    expect_model_error(
        json!({"kind": "linear", "b1": [[1]]}),
        "model",
        "missing field",
    );
    // JSON cannot carry NaN or infinity; an overflowing literal is a parse error.
    let e = ModelSpec::from_json(r#"{"kind": "hts", "d": 1e999}"#).unwrap_err();
    assert!(e.to_string().contains("number out of range"), "{e}");
}

#[test]
fn every_bad_sample_gets_an_error_naming_the_field() {
    let m = Model::Hts(HtsModel::paper());
    let mut est = Estimator::new(&m);
    est.step(&Measurement {
        t: 1.0,
        y: &[Some(0.1), Some(0.0)],
        u: Some(&[1.0]),
    })
    .unwrap();
    let cases: Vec<(Measurement, &str)> = vec![
        (
            Measurement {
                t: 0.5,
                y: &[],
                u: None,
            },
            "before the previous sample time",
        ),
        (
            Measurement {
                t: f64::NAN,
                y: &[],
                u: None,
            },
            "t is not a finite number",
        ),
        (
            Measurement {
                t: 2.0,
                y: &[Some(1.0)],
                u: None,
            },
            "y has 1 entries, the model has 2",
        ),
        (
            Measurement {
                t: 2.0,
                y: &[Some(f64::INFINITY), None],
                u: None,
            },
            "y is not a finite number",
        ),
        (
            Measurement {
                t: 2.0,
                y: &[],
                u: Some(&[1.0, 2.0]),
            },
            "u has 2 entries, the model has 1",
        ),
        (
            Measurement {
                t: 2.0,
                y: &[],
                u: Some(&[f64::NAN]),
            },
            "u is not a finite number",
        ),
    ];
    let before = Estimate::of(&est);
    for (s, words) in cases {
        let e: StepError = est.step(&s).unwrap_err();
        assert!(e.to_string().contains(words), "{e} does not say {words}");
        assert_eq!(
            Estimate::of(&est),
            before,
            "a rejected sample changed the state"
        );
    }
    for (text, words) in [
        (r#"{"t": 1, "y": [1, 2], "w": 3}"#, "unknown field `w`"),
        (r#"{"y": [1, 2]}"#, "missing field `t`"),
        (r#"{"t": "soon"}"#, "invalid type"),
        (r#"{"t": 1, "u": "up"}"#, "a number or an array of numbers"),
        (r#"{"t": 1, "y": [1, "x"]}"#, "invalid type"),
    ] {
        let e = serde_json::from_str::<Sample>(text)
            .unwrap_err()
            .to_string();
        assert!(e.contains(words), "{text}: {e} does not say {words}");
    }
}

#[test]
fn too_stiff_an_interval_is_refused_without_changing_anything() {
    // Stable and fast: P stays bounded, but 1000 s at this rate needs ~1e10 RK4 steps.
    let m = model(
        json!({"kind": "linear", "a": [[-1e6]], "b1": [[1.0]], "c": [[1.0]], "q": [[1.0]],
                         "r": [[1.0]], "p0": [[1.0]], "x0": [0.0]}),
    )
    .unwrap();
    let mut est = Estimator::new(&m);
    let e = est
        .step(&Measurement {
            t: 1e3,
            y: &[Some(0.0)],
            u: None,
        })
        .unwrap_err();
    assert!(e.to_string().contains("integration steps"), "{e}");
    assert_eq!(est.t(), 0.0);
}

#[test]
fn repeated_timestamps_apply_both_samples_at_one_instant() {
    let m = model(scalar_system(0.0, 1.0)).unwrap();
    let mut twice = Estimator::new(&m);
    twice
        .step(&Measurement {
            t: 0.1,
            y: &[Some(0.3)],
            u: None,
        })
        .unwrap();
    twice
        .step(&Measurement {
            t: 0.1,
            y: &[Some(0.3)],
            u: None,
        })
        .unwrap();
    // Two identical measurements with weight R equal one with weight 2R.
    let mut once = Estimator::new(&model(scalar_system(0.0, 2.0)).unwrap());
    once.step(&Measurement {
        t: 0.1,
        y: &[Some(0.3)],
        u: None,
    })
    .unwrap();
    let (a, b) = (twice.sve_view(), once.sve_view());
    assert!((a.p[0] - b.p[0]).abs() < 1e-12 && (a.centre[0] - b.centre[0]).abs() < 1e-12);
    assert!((a.rho - b.rho).abs() < 1e-12, "{} vs {}", a.rho, b.rho);
}

#[test]
fn a_missing_output_uses_the_schur_complement_weight() {
    // With R coupled, observing only output 0 must weigh it by R00 - R01^2 / R11.
    let spec = |r: serde_json::Value, c: serde_json::Value| {
        json!({"kind": "linear", "a": [[0.0, 0.0], [0.0, 0.0]], "b1": [[1.0], [1.0]], "c": c,
               "q": [[1.0]], "r": r, "p0": [[1.0, 0.0], [0.0, 1.0]], "x0": [0.0, 0.0]})
    };
    let coupled = model(spec(
        json!([[2.0, 1.0], [1.0, 4.0]]),
        json!([[1.0, 0.0], [0.0, 1.0]]),
    ))
    .unwrap();
    let single = model(spec(
        json!([[1.75, 0.0], [0.0, 0.0]]),
        json!([[1.0, 0.0], [0.0, 1.0]]),
    ))
    .unwrap();
    let mut a = Estimator::new(&coupled);
    let mut b = Estimator::new(&single);
    a.step(&Measurement {
        t: 0.0,
        y: &[Some(0.4), None],
        u: None,
    })
    .unwrap();
    b.step(&Measurement {
        t: 0.0,
        y: &[Some(0.4), Some(0.0)],
        u: None,
    })
    .unwrap();
    let (va, vb) = (a.sve_view(), b.sve_view());
    for i in 0..4 {
        assert!((va.p[i] - vb.p[i]).abs() < 1e-12);
    }
    assert!((va.rho - vb.rho).abs() < 1e-12 && (va.centre[0] - vb.centre[0]).abs() < 1e-12);
}

fn arb_json() -> impl Strategy<Value = serde_json::Value> {
    let leaf = prop_oneof![
        Just(serde_json::Value::Null),
        any::<bool>().prop_map(serde_json::Value::from),
        (-1e3f64..1e3).prop_map(serde_json::Value::from),
        "[a-z_]{0,8}".prop_map(serde_json::Value::from),
    ];
    leaf.prop_recursive(4, 64, 8, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(serde_json::Value::Array),
            prop::collection::hash_map(
                prop_oneof![
                    Just("kind".to_string()),
                    Just("a".to_string()),
                    Just("p0".to_string()),
                    Just("mass_range".to_string()),
                    Just("identification".to_string()),
                    Just("masses".to_string()),
                    Just("parameter".to_string()),
                    Just("grid".to_string()),
                    Just("a_terms".to_string()),
                    Just("matrix".to_string()),
                    Just("values".to_string()),
                    Just("forgetting".to_string()),
                    Just("y".to_string()),
                    Just("t".to_string()),
                    "[a-z0]{1,6}",
                ],
                inner,
                0..6
            )
            .prop_map(|m| serde_json::Value::Object(m.into_iter().collect())),
        ]
    })
}

proptest! {
    #![proptest_config(crate::support::beside_source(ProptestConfig { cases: 512, ..ProptestConfig::default() }))]

    #[test]
    fn parsers_never_panic_on_arbitrary_json(
        v in arb_json(),
        kind in prop_oneof![Just("hts"), Just("linear"), Just("parametric")],
    ) {
        let mut v = v;
        if let serde_json::Value::Object(m) = &mut v {
            m.insert("kind".into(), kind.into());
        }
        let _ = model(v.clone());
        let _ = serde_json::from_value::<Sample>(v);
    }

    #[test]
    fn valid_hts_models_parse_and_keep_p_symmetric_positive_definite(
        lo in 40.0f64..80.0, width in 0.0f64..60.0, d in 0.1f64..10.0,
        n11 in 0.01f64..10.0, n22 in 0.001f64..1.0, ident in any::<bool>(),
        noise in 0.0f64..0.05, mass_frac in 0.0f64..1.0, seed in 0u64..1000,
    ) {
        let hi = lo + width;
        let mut spec = json!({"kind": "hts", "mass_range": [lo, hi], "d": d,
                              "p0_inv": [[n11, 0.0], [0.0, n22]]});
        if ident {
            spec["identification"] = json!({});
        }
        let m = model(spec).unwrap();
        let mut est = Estimator::new(&m);
        let sim = Simulation::new(SimulationConfig {
            mass: lo + width * mass_frac, duration: 2.0, noise_sd: [noise, noise], seed, ..Default::default()
        });
        let mut escaped = false;
        for s in sim {
            est.step(&Measurement { t: s.t, y: &[Some(s.y[0]), Some(s.y[1])], u: Some(&[s.u]) }).unwrap();
            let v = est.sve_view();
            if !v.verifiable {
                // A large P0 with wide bounds can escape before the first sample
                // (P11' >= k_alpha^2 P11^2): then it must stay unverifiable, with nulls.
                escaped = true;
                let e = Estimate::of(&est);
                prop_assert!(e.p.is_none() && e.centre.is_none() && !e.realizable);
                continue;
            }
            prop_assert!(!escaped, "verifiable again after an escape");
            let p = nalgebra::Matrix2::from_column_slice(v.p);
            prop_assert!((p[(0, 1)] - p[(1, 0)]).abs() <= 1e-15 * p.norm());
            prop_assert!(p[(0, 0)] > 0.0 && p.determinant() > 0.0, "P not positive definite: {p}");
            if let Some(id) = est.identification() {
                let sum: f64 = id.probabilities.iter().sum();
                prop_assert!((sum - 1.0).abs() < 1e-12);
            }
            let text = serde_json::to_string(&Estimate::of(&est)).unwrap();
            prop_assert!(!text.contains("null"), "{text}");
        }
    }
}

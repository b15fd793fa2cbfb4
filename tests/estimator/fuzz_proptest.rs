//! A short fuzzing run for CI (the long one is `cargo fuzz`, see fuzz/): the
//! Model and Sample parsers on random bytes and random JSON, and the estimator
//! on random finite-but-extreme sample sequences. Nothing panics and no
//! non-finite number leaves as a number: serde_json writes `null` for one, so
//! an Estimate's JSON must have `null` exactly where the schema allows it.
//!
//! PROPTEST_CASES scales the run (default 32 per property: a sample with a
//! huge time step costs up to `max_steps_per_interval` integration steps).

use crate::support::{parse_array, parse_frame, parse_ndjson};
use proptest::prelude::*;
use serde_json::{Value, json};
use sved::core::Estimator;
use sved::wire::{Control, Estimate, ModelSpec, Sample, write_estimate};

fn cases() -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(32)
}

/// A number that is finite but may be anything: huge, tiny, subnormal, zero.
fn extreme() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -10.0..10.0f64,
        1 => Just(0.0),
        1 => Just(-0.0),
        1 => Just(f64::MAX),
        1 => Just(f64::MIN),
        1 => Just(f64::MIN_POSITIVE),
        1 => Just(5e-324),
        1 => Just(1e300),
        1 => Just(-1e300),
        1 => Just(1e-300),
        1 => Just(1e154),
        2 => any::<f64>().prop_filter("finite", |v| v.is_finite()),
    ]
}

/// A time step: zero (repeated t), tiny, ordinary, huge.
fn step() -> impl Strategy<Value = f64> {
    prop_oneof![
        2 => Just(0.0),
        1 => Just(5e-324),
        1 => Just(1e-12),
        4 => Just(0.01),
        1 => 0.0..1.0f64,
        1 => Just(1.0),
        1 => Just(1e3),
        1 => Just(1e6),
        1 => Just(1e12),
        1 => Just(1e300),
        1 => Just(f64::MAX),
    ]
}

/// Random JSON, biased towards the shapes of Models and Samples.
fn json_value() -> impl Strategy<Value = Value> {
    let leaf = prop_oneof![
        Just(Value::Null),
        any::<bool>().prop_map(Value::Bool),
        extreme().prop_map(|v| json!(v)),
        any::<i64>().prop_map(|v| json!(v)),
        prop_oneof![
            Just("hts"),
            Just("linear"),
            Just("t"),
            Just("y"),
            Just("u"),
            Just(""),
            Just("\u{0}"),
        ]
        .prop_map(|s| json!(s)),
    ];
    leaf.prop_recursive(4, 64, 8, |inner| {
        let keys = prop_oneof![
            Just("kind".to_string()),
            Just("a".to_string()),
            Just("b1".to_string()),
            Just("b2".to_string()),
            Just("c".to_string()),
            Just("q".to_string()),
            Just("r".to_string()),
            Just("p0".to_string()),
            Just("p0_inv".to_string()),
            Just("x0".to_string()),
            Just("d".to_string()),
            Just("t0".to_string()),
            Just("identification".to_string()),
            Just("masses".to_string()),
            Just("t".to_string()),
            Just("y".to_string()),
            Just("u".to_string()),
            "[a-z_]{1,8}",
        ];
        prop_oneof![
            prop::collection::vec(inner.clone(), 0..6).prop_map(Value::Array),
            prop::collection::btree_map(keys, inner, 0..8)
                .prop_map(|m| Value::Object(m.into_iter().collect())),
        ]
    })
}

/// Checks one Estimate's JSON: numbers only where the schema wants numbers,
/// `null` only where it allows it, consistent with the flags.
fn check_estimate_json(text: &str) {
    assert!(
        !text.contains("NaN") && !text.contains("inf"),
        "non-finite text in {text}"
    );
    let v: Value = serde_json::from_str(text).expect("estimate JSON parses");
    let nums = |v: &Value, what: &str| {
        fn all_numbers(v: &Value) -> bool {
            match v {
                Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
                Value::Array(a) => a.iter().all(all_numbers),
                _ => false,
            }
        }
        assert!(all_numbers(v), "{what} is not all finite numbers: {text}");
    };
    nums(&v["t"], "t");
    let verifiable = v["verifiable"].as_bool().expect("verifiable flag");
    let realizable = v["realizable"].as_bool().expect("realizable flag");
    for field in ["centre", "p", "shape", "bounds", "semi_axes", "axes"] {
        if verifiable && (matches!(field, "centre" | "p") || !v[field].is_null()) {
            // The set itself always; what is derived from it unless it overflowed.
            nums(&v[field], field);
        } else if !verifiable {
            assert!(
                v[field].is_null(),
                "{field} given though not verifiable: {text}"
            );
        }
    }
    if !verifiable {
        assert!(!realizable, "realizable without verifiable: {text}");
    }
    for field in ["rho", "volume"] {
        assert!(
            v[field].is_null() || v[field].is_number(),
            "{field}: {text}"
        );
    }
    if realizable {
        assert!(v["rho"].is_number(), "realizable needs rho: {text}");
    }
    if let Some(id) = v.get("identification") {
        // The HTS's shape or a parametric model's: all numbers, whichever.
        let fields: &[&str] = if id.get("mass_mean").is_some() {
            &[
                "mass_mean",
                "mass_std",
                "mass_interval",
                "alpha",
                "beta",
                "k_alpha",
                "k_beta",
            ]
        } else {
            &[
                "parameter_mean",
                "parameter_std",
                "parameter_interval",
                "coefficients",
                "half_widths",
            ]
        };
        for field in ["probabilities", "mmae_centre", "mmae_p"]
            .iter()
            .chain(fields)
        {
            nums(&id[*field], field);
        }
        assert_eq!(
            id.as_object().map(|o| o.len()),
            Some(3 + fields.len()),
            "{text}"
        );
    }
}

/// Steps `est` through `samples`; after each, the Estimate must be clean.
fn run(est: &mut Estimator, samples: &[Sample]) {
    for s in samples {
        let before = serde_json::to_string(&Estimate::of(est)).unwrap();
        match est.step(&s.measurement()) {
            Ok(()) => {}
            Err(_) => {
                // Refused: nothing changed.
                let after = serde_json::to_string(&Estimate::of(est)).unwrap();
                assert_eq!(before, after, "a refused sample changed the estimator");
            }
        }
        let text = serde_json::to_string(&Estimate::of(est)).expect("serializes");
        check_estimate_json(&text);
        // The server's direct writer: the same bytes, with and without truth.
        let mut fast = String::new();
        write_estimate(est, None, &mut fast);
        assert_eq!(fast, text, "write_estimate differs from Estimate::of");
        let truth = [s.t, -0.0];
        let mut e = Estimate::of(est);
        e.truth = Some(truth.to_vec());
        fast.clear();
        write_estimate(est, Some(&truth), &mut fast);
        assert_eq!(fast, serde_json::to_string(&e).unwrap());
    }
}

fn estimator(model: &Value) -> Estimator {
    let spec: ModelSpec = serde_json::from_value(model.clone()).expect("model parses");
    Estimator::new(&spec.validate().expect("model valid"))
}

/// Extreme sample sequences for a model with `ny` outputs and `nu` inputs.
fn sequence(ny: usize, nu: usize) -> impl Strategy<Value = Vec<Sample>> {
    let one = (
        step(),
        prop::option::of(prop::collection::vec(prop::option::of(extreme()), ny..=ny)),
        prop::option::of(prop::collection::vec(extreme(), nu..=nu)),
    );
    prop::collection::vec(one, 1..24).prop_map(|steps| {
        let mut t = 0.0f64;
        steps
            .into_iter()
            .map(|(dt, y, u)| {
                t += dt;
                if !t.is_finite() {
                    t = f64::MAX;
                }
                Sample {
                    t,
                    y,
                    u: u.map(Control),
                    sensor: None,
                }
            })
            .collect()
    })
}

/// A random (small) linear model, entries maybe extreme, with a sample
/// sequence of its dimensions.
fn linear_case() -> impl Strategy<Value = (Value, Vec<Sample>)> {
    linear_model().prop_flat_map(|(m, p, nu)| (Just(m), sequence(p, nu)))
}

/// A random (small) linear model: dimensions 1..=3, entries maybe extreme;
/// with its numbers of outputs and inputs.
fn linear_model() -> impl Strategy<Value = (Value, usize, usize)> {
    (1usize..=3, 1usize..=2, 1usize..=2, 0usize..=1).prop_flat_map(|(n, m, p, nu)| {
        let mat = |r: usize, c: usize| {
            prop::collection::vec(prop::collection::vec(extreme(), c..=c), r..=r)
        };
        let diag = move |k: usize| {
            prop::collection::vec(0.001..1e3f64, k..=k).prop_map(move |d| {
                (0..k)
                    .map(|i| (0..k).map(|j| if i == j { d[i] } else { 0.0 }).collect())
                    .collect::<Vec<Vec<f64>>>()
            })
        };
        (
            mat(n, n),
            mat(n, m),
            mat(p, n),
            diag(m),
            diag(p),
            diag(n),
            mat(n, nu.max(1)),
        )
            .prop_map(move |(a, b1, c, q, r, p0, b2)| {
                let mut v = json!({"kind": "linear", "a": a, "b1": b1, "c": c, "q": q,
                                   "r": r, "p0": p0, "x0": vec![0.0; n]});
                if nu > 0 {
                    v["b2"] = json!(b2);
                }
                (v, p, nu)
            })
    })
}

proptest! {
    #![proptest_config(crate::support::beside_source(ProptestConfig { cases: cases(), ..ProptestConfig::default() }))]

    #[test]
    fn parsers_never_panic_on_bytes(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        if let Ok(spec) = serde_json::from_slice::<ModelSpec>(&bytes) {
            let _ = spec.validate();
        }
        let _ = serde_json::from_slice::<Sample>(&bytes);
        let _ = parse_array(&bytes, 100);
        let _ = parse_ndjson(&bytes, 100);
        if let Ok(text) = std::str::from_utf8(&bytes) {
            let _ = parse_frame(text, 100);
        }
    }

    #[test]
    fn parsers_never_panic_on_json(v in json_value()) {
        if let Ok(spec) = serde_json::from_value::<ModelSpec>(v.clone())
            && let Ok(model) = spec.validate()
        {
            // A model that validates gives an estimator whose first estimate is clean.
            let est = Estimator::new(&model);
            check_estimate_json(&serde_json::to_string(&Estimate::of(&est)).unwrap());
        }
        let text = v.to_string();
        let _ = parse_array(text.as_bytes(), 100);
        let _ = parse_ndjson(text.as_bytes(), 100);
        let _ = parse_frame(&text, 100);
        if let Ok(s) = serde_json::from_value::<Sample>(v) {
            // What parses serializes back to finite JSON.
            let back = serde_json::to_string(&s).unwrap();
            prop_assert!(!back.contains("NaN") && !back.contains("inf"));
        }
    }

    #[test]
    fn hts_estimator_survives_extreme_sequences(samples in sequence(2, 1)) {
        let mut est = estimator(&crate::support::hts_model());
        run(&mut est, &samples);
    }

    #[test]
    fn hts_without_identification_survives_extreme_sequences(samples in sequence(2, 1)) {
        let mut est = estimator(&json!({"kind": "hts"}));
        run(&mut est, &samples);
    }

    #[test]
    fn parametric_estimator_survives_extreme_sequences(samples in sequence(1, 1)) {
        let mut est = estimator(&crate::support::parametric_model());
        run(&mut est, &samples);
    }

    #[test]
    fn linear_estimator_survives_extreme_sequences(samples in sequence(1, 0)) {
        let mut est = estimator(&crate::support::linear_model());
        run(&mut est, &samples);
    }

    #[test]
    fn random_linear_models_survive_extreme_sequences(
        (model, seq) in linear_case(),
    ) {
        let spec: ModelSpec = serde_json::from_value(model).unwrap();
        if let Ok(model) = spec.validate() {
            let mut est = Estimator::new(&model);
            run(&mut est, &seq);
        }
    }
}

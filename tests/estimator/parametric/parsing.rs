//! Every bad parametric model gets an error naming the field (one case per
//! field, and random faults in an otherwise valid model).

use super::*;

// ------------------------------------------------------------ parsing

fn msd_json() -> serde_json::Value {
    serde_json::from_str(crate::support::MSD_JSON).unwrap()
}

/// The error of `v` names `field` (and says `words`).
fn refused(v: &serde_json::Value, field: &str, words: &str) -> Result<(), String> {
    match ModelSpec::from_json(&v.to_string()) {
        Ok(_) => Err(format!("accepted: {v}")),
        Err(e) if e.field == field && e.to_string().contains(words) => Ok(()),
        Err(e) => Err(format!("expected {field} ({words}), got {e}")),
    }
}

/// Every kind of bad parametric model is refused, naming the field.
#[test]
fn every_bad_parametric_model_gets_an_error_naming_the_field() {
    use serde_json::json;
    let cases: Vec<(&str, serde_json::Value, &str)> = vec![
        ("parameter.grid", json!([1.0]), "needs 2 to 256 points"),
        (
            "parameter.grid",
            json!([1.0, 1.0, 2.0]),
            "strictly increasing",
        ),
        (
            "parameter.grid",
            json!([0.0, 2.0, 1.0]),
            "strictly increasing",
        ),
        (
            "parameter.name",
            json!("x".repeat(65)),
            "at most 64 characters",
        ),
        ("parameter.name", json!("a\nb"), "control characters"),
        ("a_terms[0].matrix", json!([[1, 0]]), "must have 2 rows"),
        (
            "a_terms[0].matrix",
            json!([[0, 0], [0, 0]]),
            "must not be all zero",
        ),
        (
            "a_terms[1].values",
            json!([1, 2, 3]),
            "one value per grid point (11)",
        ),
        (
            "b2_terms[0].matrix",
            json!([[0, 1], [1, 0]]),
            "must have 1 columns",
        ),
        ("forgetting", json!(-0.1), "must be >= 0"),
        (
            "identification.process_noise",
            json!([[1, 0], [0, 1]]),
            "must have 1 rows",
        ),
        (
            "identification.measurement_noise",
            json!([[0]]),
            "positive definite",
        ),
        (
            "identification.probability_floor",
            json!(0.5),
            "must be in [0, 1/11)",
        ),
        ("identification.confidence", json!(0), "must be > 0"),
    ];
    for (field, value, words) in cases {
        let mut v = msd_json();
        let (path, last) = field.rsplit_once('.').map_or(("", field), |(p, l)| (p, l));
        let mut target = &mut v;
        for part in path.split('.').filter(|p| !p.is_empty()) {
            target = match part.split_once('[') {
                Some((name, index)) => {
                    let i: usize = index.trim_end_matches(']').parse().unwrap();
                    &mut target[name][i]
                }
                None => &mut target[part],
            };
        }
        match last.split_once('[') {
            Some((name, index)) => {
                let i: usize = index.trim_end_matches(']').parse().unwrap();
                target[name][i] = value;
            }
            None => target[last] = value,
        }
        refused(&v, field, words).unwrap();
    }
    // Fields that must be there, and fields that must not.
    let mut v = msd_json();
    v.as_object_mut().unwrap().remove("a_terms");
    v.as_object_mut().unwrap().remove("b2_terms");
    refused(&v, "a_terms", "at least one term").unwrap();
    let mut v = msd_json();
    v["identification"]
        .as_object_mut()
        .unwrap()
        .remove("process_noise");
    refused(&v, "identification.process_noise", "required").unwrap();
    let mut v = msd_json();
    v["a_terms"][0]["scale"] = json!(2);
    refused(&v, "model", "unknown field `scale`").unwrap();
    let mut v = msd_json();
    v["masses"] = json!([1, 2]);
    refused(&v, "model", "unknown field `masses`").unwrap();
}

proptest::proptest! {
    #![proptest_config(crate::support::beside_source(proptest::prelude::ProptestConfig { cases: 256, ..Default::default() }))]

    /// One random fault in an otherwise valid parametric model: the parser
    /// refuses it and names the faulty field; a model without a fault parses.
    #[test]
    fn a_random_fault_is_refused_by_its_field(
        fault in 0usize..8, size in 0usize..40, value in -1e3f64..1e3, term in 0usize..2,
    ) {
        use serde_json::json;
        let mut v = msd_json();
        let field = match fault {
            0 => {
                v["parameter"]["grid"] = json!((0..size).map(|_| value).collect::<Vec<_>>());
                "parameter.grid"
            }
            1 => {
                let len = if size == 11 { 12 } else { size };
                v["a_terms"][term]["values"] = json!(vec![value; len]);
                if term == 0 { "a_terms[0].values" } else { "a_terms[1].values" }
            }
            2 => {
                let rows = if size == 2 { 3 } else { size.min(32) };
                v["a_terms"][term]["matrix"] = json!(vec![vec![value, 1.0]; rows]);
                if term == 0 { "a_terms[0].matrix" } else { "a_terms[1].matrix" }
            }
            3 => {
                v["forgetting"] = json!(-(value.abs() + 1e-9));
                "forgetting"
            }
            4 => {
                let n = if size == 1 { 2 } else { size.min(32) };
                v["identification"]["measurement_noise"] = json!(vec![vec![value.abs() + 1.0; n]; n]);
                "identification.measurement_noise"
            }
            5 => {
                v["b2_terms"][0]["matrix"] = json!([[0.0], [0.0]]);
                "b2_terms[0].matrix"
            }
            6 => {
                let mut g: Vec<f64> = (0..11).map(|i| i as f64).collect();
                g[size % 10 + 1] = g[size % 10];
                v["parameter"]["grid"] = json!(g);
                "parameter.grid"
            }
            _ => {
                // No fault: a valid model parses.
                proptest::prop_assert!(ModelSpec::from_json(&v.to_string()).is_ok());
                return Ok(());
            }
        };
        match ModelSpec::from_json(&v.to_string()) {
            Ok(_) if fault == 0 && (2..=256).contains(&size) => {}
            Ok(_) => proptest::prop_assert!(false, "accepted a fault in {field}: {v}"),
            Err(e) => proptest::prop_assert!(
                e.field == field || (fault == 0 && e.field.starts_with("a_terms")) || (fault == 0 && e.field.starts_with("b2_terms")),
                "fault in {field}, error names {}: {e}", e.field
            ),
        }
    }
}

//! `select` against serde's output of the same fields, on random Estimates
//! and on the estimator's own; the strategies are shared with the CBOR tests.

use proptest::prelude::*;
use proptest::strategy::ValueTree;
use serde::Serialize;

use super::{ESTIMATE_FIELDS, Fields, FieldsError, select};
use crate::wire::Estimate;

mod inputs;

pub(crate) use inputs::{estimates, estimator_outputs, estimator_runs, fields};

/// serde_json's text of field `name` of `e`, None where serde skips it.
fn member(e: &Estimate, name: &str) -> Option<String> {
    fn json<T: Serialize + ?Sized>(v: &T) -> Option<String> {
        Some(serde_json::to_string(v).expect("serializes"))
    }
    match name {
        "seq" => e.seq.as_ref().and_then(json),
        "revises" => e.revises.as_ref().and_then(json),
        "t" => json(&e.t),
        "centre" => json(&e.centre),
        "p" => json(&e.p),
        "rho" => json(&e.rho),
        "shape" => json(&e.shape),
        "bounds" => json(&e.bounds),
        "semi_axes" => json(&e.semi_axes),
        "axes" => json(&e.axes),
        "volume" => json(&e.volume),
        "realizable" => json(&e.realizable),
        "verifiable" => json(&e.verifiable),
        "identification" => e.identification.as_ref().and_then(json),
        "gated" => e.gated.as_ref().and_then(json),
        "diagnostics" => e.diagnostics.as_ref().and_then(json),
        "truth" => e.truth.as_ref().and_then(json),
        _ => panic!("no field {name}"),
    }
}

/// The reference: each selected field serde does not skip, serialized alone
/// and joined in the struct's order.
pub(crate) fn reference(e: &Estimate, fields: Fields) -> String {
    let members: Vec<String> = ESTIMATE_FIELDS
        .iter()
        .filter(|name| fields.contains(name))
        .filter_map(|name| member(e, name).map(|v| format!("\"{name}\":{v}")))
        .collect();
    format!("{{{}}}", members.join(","))
}

fn selected(json: &str, fields: Fields) -> String {
    let mut out = String::from("x");
    select(json, fields, &mut out);
    out.split_off(1)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn select_matches_serde_on_random_estimates(e in estimates(), f in fields()) {
        let json = serde_json::to_string(&e).expect("serializes");
        prop_assert_eq!(selected(&json, f), reference(&e, f));
    }

    #[test]
    fn select_never_panics(text in "[{}\\[\\]\",:\\\\a-z0-9 ]{0,40}", bits in any::<u32>()) {
        selected(&text, Fields::from_bits(bits));
    }
}

#[test]
fn the_reference_of_all_fields_is_serde_itself() {
    // Holds ESTIMATE_FIELDS to the struct's order and names.
    let mut runner = proptest::test_runner::TestRunner::deterministic();
    for _ in 0..64 {
        let e = estimates().new_tree(&mut runner).expect("value").current();
        let json = serde_json::to_string(&e).expect("serializes");
        assert_eq!(reference(&e, Fields::ALL), json);
        assert_eq!(selected(&json, Fields::ALL), json);
    }
}

#[test]
fn select_matches_serde_on_estimator_output() {
    let mut some = vec![Fields::ALL, Fields::NONE];
    some.extend((0..ESTIMATE_FIELDS.len()).map(|i| Fields::from_bits(1 << i)));
    some.push(Fields::parse("t,centre,bounds,realizable,verifiable").expect("parses"));
    let mut bits = 0x2545_f491u32;
    for _ in 0..24 {
        bits ^= bits << 13;
        bits ^= bits >> 17;
        bits ^= bits << 5;
        some.push(Fields::from_bits(bits));
    }
    let outputs = estimator_outputs();
    for key in [
        "parameter_mean",
        "mass_mean",
        "gated",
        "seq",
        "revises",
        "truth",
    ] {
        let key = format!("\"{key}\":");
        assert!(outputs.iter().any(|o| o.json.contains(&key)), "{key}");
    }
    for o in &outputs {
        let (json, e) = (&o.json, &o.estimate);
        assert_eq!(json, &serde_json::to_string(e).expect("serializes"));
        for &f in &some {
            let by_members = {
                let mut out = String::from("x");
                o.members.select(json, f, &mut out);
                out.split_off(1)
            };
            assert_eq!(selected(json, f), reference(e, f), "{f}");
            assert_eq!(by_members, reference(e, f), "{f}: by the recorded members");
        }
    }
}

#[test]
fn recorded_members_are_skipped_when_they_do_not_fit_the_text() {
    let o = &estimator_outputs()[0];
    let f = Fields::parse("t,truth").expect("parses");
    let mut out = String::new();
    o.members.select(&o.json[..10], f, &mut out);
    assert_eq!(out, "{}");
}

#[test]
fn select_keeps_the_text_order_and_drops_unknown_keys() {
    let f = Fields::parse("volume, t").expect("parses");
    let json = r#"{ "t" : 1.5 , "x":{"t":[1,"}"]}, "volume":[{"a":"\","}] }"#;
    assert_eq!(selected(json, f), r#"{"t" : 1.5,"volume":[{"a":"\","}]}"#);
    assert_eq!(selected(json, Fields::NONE), "{}");
    assert_eq!(selected("[1,2]", f), "[1,2]");
    assert_eq!(selected("", f), "");
    assert_eq!(selected(r#"{"t":1,"volume""#, f), r#"{"t":1}"#);
}

#[test]
fn parse_and_display() {
    let f = Fields::parse(" truth,t , centre,t").expect("parses");
    assert_eq!(f.to_string(), "t,centre,truth");
    assert!(f.contains("t") && f.contains("truth") && !f.contains("p") && !f.contains("nope"));
    assert_eq!(Fields::parse(&Fields::ALL.to_string()), Ok(Fields::ALL));
    assert!(Fields::ALL.is_all() && !f.is_all() && Fields::NONE.is_empty());
    assert_eq!(Fields::ALL.names().collect::<Vec<_>>(), ESTIMATE_FIELDS);
    assert_eq!(Fields::from_bits(u32::MAX), Fields::ALL);
}

#[test]
fn parse_errors_name_the_field() {
    let e = Fields::parse("t,centr").unwrap_err();
    assert_eq!(
        e,
        FieldsError::Unknown {
            name: "centr".into()
        }
    );
    assert_eq!(
        e.to_string(),
        format!(
            "fields: no field \"centr\" in an Estimate (its fields: {})",
            ESTIMATE_FIELDS.join(", ")
        )
    );
    assert!(e.to_string().contains("seq, revises, t, centre, p,"), "{e}");
    assert_eq!(e.code(), crate::wire::ErrorCode::InvalidRequest);
    assert_eq!(Fields::parse(""), Err(FieldsError::Empty));
    assert_eq!(Fields::parse("  "), Err(FieldsError::Empty));
    let e = Fields::parse("t,,centre").unwrap_err();
    assert_eq!(
        e.to_string(),
        "fields: an empty name in \"t,,centre\" (names are separated by single commas)"
    );
    assert!(matches!(
        Fields::parse("t,"),
        Err(FieldsError::EmptyName { .. })
    ));
    assert!(
        Fields::parse("T")
            .unwrap_err()
            .to_string()
            .contains("\"T\"")
    );
}

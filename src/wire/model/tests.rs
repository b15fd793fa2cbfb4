//! The model parser refuses a key given twice, at any depth, naming it.

use super::ModelSpec;

#[test]
fn a_key_given_twice_is_refused_at_any_depth_naming_the_key() {
    let msd = include_str!("../../../examples/mass_spring_damper.json");
    let cases = [
        (r#"{"kind": "hts", "kind": "linear"}"#.to_string(), "kind"),
        (r#"{"kind": "hts", "d": 1, "d": 2}"#.to_string(), "d"),
        (
            r#"{"kind": "hts", "identification": {"masses": [60, 70], "masses": [80, 90]}}"#
                .to_string(),
            "masses",
        ),
        (
            msd.replacen(r#""name": "mass","#, r#""name": "mass", "name": "m","#, 1),
            "name",
        ),
        (
            msd.replacen(
                r#""matrix": [[0, 0], [1, 0]],"#,
                r#""matrix": [[0, 0], [1, 0]], "matrix": [[0, 0], [2, 0]],"#,
                1,
            ),
            "matrix",
        ),
    ];
    for (text, key) in cases {
        let e = ModelSpec::from_json(&text).expect_err(&text);
        assert!(
            e.reason.contains(&format!("duplicate field `{key}`")),
            "{text}: {e}"
        );
    }
    // The same models without the second key parse.
    ModelSpec::from_json(r#"{"kind": "hts", "d": 1}"#).unwrap();
    ModelSpec::from_json(msd).unwrap();
}

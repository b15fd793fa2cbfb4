//! The transcoder on chosen texts: frames of errors and events, numbers at
//! the edges of the integers, long containers, what is not JSON, deep nesting.

use serde_json::Value;

use super::{cbor, decoded, json};
use crate::wire::cbor::{CborError, json_to_cbor};

#[test]
fn error_and_event_frames_transcode_to_their_values() {
    let frames = [
        r#"{"error":{"code":"x","message":"a \"quoted\" é \u00e9 \ud83d\ude00"}}"#,
        r#"{"lagged":3}"#,
        r#"{"gap":{"after":5,"resumes_at":9}}"#,
        r#"{"s":"\\ \/ \b \f \n \r \t \u0000 \u001f \u20ac \uFFFF \uDBFF\uDFFF"}"#,
    ];
    for text in frames {
        assert_eq!(decoded(&cbor(text)), json(text), "{text}");
    }
    assert_eq!(cbor(r#"{"lagged":3}"#), b"\xa1\x66lagged\x03");
    let message = &decoded(&cbor(frames[0]))["error"]["message"];
    assert_eq!(message, "a \"quoted\" é é \u{1f600}");
}

#[test]
fn numbers_are_integers_or_float64() {
    let float = |v: f64| [&[0xfb][..], &v.to_bits().to_be_bytes()].concat();
    for (text, bytes) in [
        ("0", vec![0x00]),
        ("23", vec![0x17]),
        ("24", vec![0x18, 24]),
        ("-1", vec![0x20]),
        ("-25", vec![0x38, 24]),
        ("65536", vec![0x1a, 0, 1, 0, 0]),
        (
            "18446744073709551615",
            vec![0x1b, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
        ),
        ("18446744073709551616", float(18446744073709551616.0)),
        (
            "-9223372036854775808",
            vec![0x3b, 0x7f, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff],
        ),
        ("-9223372036854775809", float(-9223372036854775809.0)),
        ("-0", float(-0.0)),
        ("1.5", float(1.5)),
        ("1.0", float(1.0)),
        ("1e2", float(100.0)),
        ("0.1", float(0.1)),
        ("5e-324", float(5e-324)),
        ("1.7976931348623157e308", float(f64::MAX)),
    ] {
        assert_eq!(cbor(text), bytes, "{text}");
    }
}

#[test]
fn long_containers_get_wide_heads() {
    for n in [0, 1, 23, 24, 255, 256, 65535, 65536] {
        let items = vec!["1.5"; n].join(",");
        let text = format!("[{items}]");
        let bytes = cbor(&text);
        assert_eq!(decoded(&bytes), json(&text), "{n}");
        let keys: Vec<String> = (0..n.min(300)).map(|i| format!("\"k{i}\":[{i}]")).collect();
        let text = format!("{{{}}}", keys.join(","));
        assert_eq!(decoded(&cbor(&text)), json(&text), "{n}");
    }
    let row = format!("[{}]", vec!["0.5"; 30].join(","));
    let nested = format!(" [ {} ] ", vec![row.as_str(); 30].join(" , "));
    assert_eq!(decoded(&cbor(&nested)), json(&nested));
    let long = format!("\"{}\\n{}\"", "a".repeat(300), "é".repeat(40_000));
    assert_eq!(decoded(&cbor(&long)), json(&long));
}

#[test]
fn what_is_not_json_is_refused() {
    for text in [
        "",
        " ",
        "{",
        "[1,]",
        "[1 2]",
        "{\"a\"}",
        "{\"a\":1,}",
        "{1:2}",
        "01",
        "1.",
        "1e",
        "-",
        "+1",
        ".5",
        "tru",
        "nul",
        "\"\\x\"",
        "\"\\u12\"",
        "\"\\ud800\"",
        "\"\\udc00\"",
        "\"\\ud800\\u0041\"",
        "\"a\u{1}\"",
        "\"open",
        "1 2",
        "1e400",
        "-1e400",
        "NaN",
    ] {
        let mut out = vec![1, 2];
        assert!(json_to_cbor(text, &mut out).is_err(), "{text:?}");
        assert!(serde_json::from_str::<Value>(text).is_err(), "{text:?}");
        assert_eq!(out, [1, 2], "{text:?}");
    }
    let e = json_to_cbor("[1,]", &mut Vec::new()).unwrap_err();
    assert_eq!(
        e,
        CborError {
            at: 3,
            what: "expected a value"
        }
    );
    assert_eq!(e.to_string(), "invalid JSON at byte 3: expected a value");
}

#[test]
fn nesting_is_bounded_as_serde_json_bounds_it() {
    for depth in [126, 127, 128, 100_000] {
        let text = format!("{}{}", "[".repeat(depth), "]".repeat(depth));
        let ours = json_to_cbor(&text, &mut Vec::new());
        assert_eq!(ours.is_ok(), depth <= 127, "{depth}");
        assert_eq!(serde_json::from_str::<Value>(&text).is_ok(), depth <= 127);
        let text = format!("{}1{}", "{\"a\":".repeat(depth), "}".repeat(depth));
        assert_eq!(json_to_cbor(&text, &mut Vec::new()).is_ok(), depth <= 127);
    }
}

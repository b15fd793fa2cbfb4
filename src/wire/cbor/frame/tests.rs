//! Binary sample frames against the JSON path: the same Samples back, the
//! same codes and sample-naming messages on bad frames, no panic on any bytes.

use proptest::collection::vec;
use proptest::option::of;
use proptest::prelude::*;

use super::parse_cbor_frame;
use crate::wire::batch::{BatchError, Frame, parse_frame};
use crate::wire::cbor::tests::cbor;
use crate::wire::{Control, ErrorCode, Sample};

fn num() -> impl Strategy<Value = f64> {
    prop_oneof![
        proptest::num::f64::NORMAL | proptest::num::f64::SUBNORMAL | proptest::num::f64::ZERO,
        -1e3f64..1e3,
        (-100i32..100).prop_map(f64::from),
        Just(0.5),
    ]
}

fn samples() -> impl Strategy<Value = Sample> {
    let y = of(vec(of(num()), 0..5));
    let u = of(vec(num(), 1..4).prop_map(Control));
    (num(), y, u, of("[a-z]{1,8}")).prop_map(|(t, y, u, sensor)| Sample { t, y, u, sensor })
}

fn encoded<T: serde::Serialize>(v: &T) -> Vec<u8> {
    let mut out = Vec::new();
    ciborium::into_writer(v, &mut out).expect("encodes");
    out
}

fn samples_of(frame: Frame) -> (bool, Vec<Sample>) {
    match frame {
        Frame::One(s) => (true, vec![s]),
        Frame::Many(v) => (false, v),
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn samples_come_back_as_they_were_sent(s in samples(), many in vec(samples(), 0..6)) {
        let one = parse_cbor_frame(&encoded(&s), 10).expect("parses");
        prop_assert_eq!(samples_of(one), (true, vec![s]));
        let frame = parse_cbor_frame(&encoded(&many), 10).expect("parses");
        prop_assert_eq!(samples_of(frame), (false, many));
    }

    #[test]
    fn any_bytes_are_parsed_or_refused(bytes in vec(any::<u8>(), 0..48)) {
        let _ = parse_cbor_frame(&bytes, 4);
    }

    #[test]
    fn damaged_frames_are_parsed_or_refused(
        many in vec(samples(), 1..4),
        at in any::<proptest::sample::Index>(),
        byte in any::<u8>(),
    ) {
        let mut bytes = encoded(&many);
        let i = at.index(bytes.len());
        bytes[i] = byte;
        let _ = parse_cbor_frame(&bytes, 4);
        bytes.truncate(i);
        let e = parse_cbor_frame(&bytes, 4).expect_err("cut short");
        prop_assert_eq!(e.code(), ErrorCode::InvalidJson, "{}", e);
    }
}

#[test]
fn numbers_of_any_width_and_integers() {
    // {"t": f16 1.5, "y": [1, f32 0.25, null, f64 -2.5], "u": -2}
    let mut bytes = b"\xa3\x61t\xf9\x3e\x00\x61y\x84\x01\xfa\x3e\x80\x00\x00\xf6".to_vec();
    bytes.extend(b"\xfb\xc0\x04\x00\x00\x00\x00\x00\x00\x61u\x21");
    let (_, s) = samples_of(parse_cbor_frame(&bytes, 1).expect("parses"));
    let y = Some(vec![Some(1.0), Some(0.25), None, Some(-2.5)]);
    let expected = Sample {
        t: 1.5,
        y,
        u: Some(Control(vec![-2.0])),
        sensor: None,
    };
    assert_eq!(s, [expected]);
    let (_, s) = samples_of(parse_cbor_frame(&cbor(r#"{"t":7,"u":[1,2.5]}"#), 1).unwrap());
    assert_eq!((s[0].t, &s[0].u), (7.0, &Some(Control(vec![1.0, 2.5]))));
    // An indefinite-length array of indefinite-length maps.
    let bytes = b"\x9f\xbf\x61t\x01\xff\xbf\x61t\x02\xff\xff";
    let (one, s) = samples_of(parse_cbor_frame(bytes, 2).expect("parses"));
    assert!(!one && s.len() == 2 && s[1].t == 2.0);
}

/// The JSON frame's error and the same frame's in CBOR.
fn both(json: &str, max: usize) -> (BatchError, BatchError) {
    let text = parse_frame(json, max).expect_err(json);
    let binary = parse_cbor_frame(&cbor(json), max).expect_err(json);
    assert_eq!(text.code(), binary.code(), "{json}: {text} / {binary}");
    (text, binary)
}

#[test]
fn bad_frames_fail_as_their_json_does() {
    for (json, message) in [
        (
            r#"[{"t":0.1},{"t":0.2,"x":1}]"#,
            "sample 1: unknown field `x`, expected one of `t`, `y`, `u`, `sensor`",
        ),
        (
            r#"{"t":"a"}"#,
            "sample: invalid type: string \"a\", expected f64",
        ),
        (r#"[{"t":1},{"y":[1]}]"#, "sample 1: missing field `t`"),
        (
            r#"[{"t":1,"u":[1,"a"]}]"#,
            "sample 0: invalid type: string \"a\", expected f64",
        ),
        (
            r#"[{"t":1,"y":[true]}]"#,
            "sample 0: invalid type: boolean `true`, expected f64",
        ),
    ] {
        let (text, binary) = both(json, 5);
        assert_eq!(text.to_string(), message);
        assert_eq!(binary.to_string(), message);
    }
    // Messages of ciborium's own wording still name the sample.
    for (json, at) in [
        (r#"{"t":1,"y":{"a":1}}"#, "sample: "),
        (r#"[{"t":1},5]"#, "sample 1: "),
        (r#"{"t":1,"sensor":3}"#, "sample: "),
    ] {
        let (_, binary) = both(json, 5);
        assert!(binary.to_string().starts_with(at), "{binary}");
    }
    let (_, binary) = both(r#"[{"t":1},{"t":2},{"t":3}]"#, 2);
    assert!(matches!(binary, BatchError::TooLarge { max: 2 }));
    for json in ["5", "\"x\"", "null"] {
        let (_, binary) = both(json, 2);
        assert!(
            binary.to_string().starts_with("a binary frame holds"),
            "{binary}"
        );
    }
}

#[test]
fn bad_bytes_are_invalid_cbor() {
    let two = cbor(r#"[{"t":1},{"t":2}]"#);
    for cut in 0..two.len() {
        let e = parse_cbor_frame(&two[..cut], 5).unwrap_err();
        assert_eq!(e.code(), ErrorCode::InvalidJson, "{cut}: {e}");
        if cut > 4 {
            assert_eq!(e.to_string(), "sample 1: invalid CBOR: cut short");
        }
    }
    let e = parse_cbor_frame(&[two.as_slice(), b"\x00"].concat(), 5).unwrap_err();
    assert_eq!(
        e.to_string(),
        "invalid CBOR: trailing bytes after the item (from byte 9)"
    );
    let one = cbor(r#"{"t":1}"#);
    let e = parse_cbor_frame(&[one.as_slice(), b"\xf6"].concat(), 5).unwrap_err();
    assert_eq!(e.code(), ErrorCode::InvalidJson);
    for bytes in [
        &b""[..],
        b"\xff",
        b"\x1c",
        b"\x9c",
        b"\xf8",
        b"\xa1\x61t\x7f\x61a",
    ] {
        let e = parse_cbor_frame(bytes, 5).unwrap_err();
        assert_eq!(e.code(), ErrorCode::InvalidJson, "{bytes:?}: {e}");
    }
    // Invalid UTF-8 in a key.
    let e = parse_cbor_frame(b"\xa1\x61\xff\x01", 5).unwrap_err();
    assert_eq!(e.code(), ErrorCode::InvalidJson, "{e}");
}

#[test]
fn long_arrays_are_refused_before_being_read() {
    // Claims 2^40 samples, holds none.
    let e = parse_cbor_frame(b"\x9b\x00\x00\x01\x00\x00\x00\x00\x00", 10).unwrap_err();
    assert!(matches!(e, BatchError::TooLarge { max: 10 }), "{e}");
    // Indefinite length: refused at the sample after the tenth, an invalid one.
    let mut bytes = b"\x9f".to_vec();
    for _ in 0..10 {
        bytes.extend(cbor(r#"{"t":1}"#));
    }
    bytes.extend(b"\x05\xff");
    let e = parse_cbor_frame(&bytes, 10).unwrap_err();
    assert!(matches!(e, BatchError::TooLarge { max: 10 }), "{e}");
    assert!(matches!(parse_cbor_frame(b"\x80", 0), Ok(Frame::Many(v)) if v.is_empty()));
}

#[test]
fn hostile_nesting_is_an_error() {
    let deep = 200_000;
    let nest = |head: &[u8], inner: &[u8]| [head.repeat(deep), inner.to_vec()].concat();
    for bytes in [
        nest(b"\x81", b"\x00"),
        nest(b"\xc6", b"\x00"),
        [b"\xc6".to_vec(), nest(b"\x81", b"\x00")].concat(),
        [b"\xd9\xd9\xf7".to_vec(), nest(b"\xa1\x61a", b"\x00")].concat(),
        nest(b"\xa1\x61t", b"\x01"),
        [b"\xa2\x61t\x01\x61y".to_vec(), nest(b"\x81", b"\x00")].concat(),
        [b"\x81\xa2\x61t\x01\x61u".to_vec(), nest(b"\x9f", b"\x00")].concat(),
    ] {
        assert!(parse_cbor_frame(&bytes, 5).is_err());
    }
}

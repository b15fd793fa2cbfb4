//! The transcoder against serde_json: the CBOR of a text decodes (with
//! ciborium) to the values serde_json reads from it, in the encoding promised
//! (definite lengths, shortest heads, every float a float64).

use proptest::prelude::*;
use serde_json::Value;

use super::json_to_cbor;
use crate::wire::fields::tests::{estimates, estimator_outputs, fields};
use crate::wire::fields::{ESTIMATE_FIELDS, Fields, select};

mod cases;

/// The CBOR of `json`, checked well-formed as promised by [`walk`].
pub(crate) fn cbor(json: &str) -> Vec<u8> {
    let mut out = vec![0x42];
    json_to_cbor(json, &mut out).expect("transcodes");
    assert_eq!(walk(&out, 1), out.len(), "one item, nothing after it");
    out.split_off(1)
}

/// ciborium's reading of one CBOR item, all of `bytes`.
fn decoded(bytes: &[u8]) -> Value {
    let mut rest = bytes;
    let v = ciborium::from_reader(&mut rest).expect("decodes");
    assert!(rest.is_empty(), "bytes after the item");
    v
}

fn json(text: &str) -> Value {
    serde_json::from_str(text).expect("JSON")
}

/// Walks the CBOR item at `b[i..]`, asserting what the transcoder promises
/// (definite lengths, shortest heads, valid UTF-8 text, floats as float64,
/// no tags); the index just after it.
fn walk(b: &[u8], i: usize) -> usize {
    let (major, info) = (b[i] >> 5, b[i] & 0x1f);
    if major == 7 {
        return match b[i] {
            0xf4..=0xf6 => i + 1,
            0xfb => i + 9,
            other => panic!("simple value or float {other:#x} at {i}"),
        };
    }
    let (arg, next) = match info {
        0..=23 => (u64::from(info), i + 1),
        24..=27 => {
            let size = 1usize << (info - 24);
            let arg = b[i + 1..=i + size]
                .iter()
                .fold(0u64, |n, &x| (n << 8) | u64::from(x));
            let least = [24, 0x100, 0x1_0000, 0x1_0000_0000][usize::from(info - 24)];
            assert!(arg >= least, "head longer than needed at {i}");
            (arg, i + 1 + size)
        }
        _ => panic!("indefinite length or reserved head {:#x} at {i}", b[i]),
    };
    let n = usize::try_from(arg).expect("fits");
    match major {
        0 | 1 => next,
        2 => panic!("byte string at {i}"),
        3 => {
            std::str::from_utf8(&b[next..next + n]).expect("UTF-8");
            next + n
        }
        4 => (0..n).fold(next, |j, _| walk(b, j)),
        5 => (0..n).fold(next, |j, _| {
            assert_eq!(b[j] >> 5, 3, "a text key at {j}");
            walk(b, walk(b, j))
        }),
        _ => panic!("tag at {i}"),
    }
}

/// The CBOR of the selection `f` of `json`, as the server sends it.
fn selected_cbor(json: &str, f: Fields) -> Vec<u8> {
    let mut out = vec![0x42];
    let mut text = String::new();
    select(json, f, &mut text);
    json_to_cbor(&text, &mut out).expect("transcodes");
    assert_eq!(walk(&out, 1), out.len());
    out.split_off(1)
}

fn selected(json: &str, f: Fields) -> String {
    let mut out = String::new();
    select(json, f, &mut out);
    out
}

/// Pieces of JSON and of not quite JSON, for random texts.
const TOKENS: [&str; 38] = [
    "{",
    "}",
    "[",
    "]",
    ",",
    ":",
    " ",
    "\"a\"",
    "\"\\u00e9\\n\"",
    "\"\\ud83d\\ude00\"",
    "\"\\ud800\"",
    "\"\\udc00\"",
    "\"\\ud800\\u0041\"",
    "\"\\x\"",
    "\"",
    "\\",
    "0",
    "-0",
    "1",
    "-12",
    "1.5e3",
    "2E-2",
    "01",
    "1.",
    ".5",
    "-",
    "1e400",
    "18446744073709551615",
    "18446744073709551616",
    "-9223372036854775808",
    "-9223372036854775809",
    "true",
    "false",
    "null",
    "nul",
    "x",
    "\u{1}",
    "é",
];

fn token() -> impl Strategy<Value = &'static str> {
    proptest::sample::select(&TOKENS[..])
}

/// Random JSON texts: nested arrays and objects of the tokens that are
/// values, with whitespace between.
fn json_texts() -> impl Strategy<Value = String> {
    let ws = || proptest::sample::select(vec!["", "", " ", "\n\t ", "\r"]);
    let values = TOKENS
        .iter()
        .filter(|t| serde_json::from_str::<Value>(t).is_ok());
    let leaf = proptest::sample::select(values.copied().collect::<Vec<_>>());
    let leaf = (leaf, ws()).prop_map(|(t, w)| format!("{w}{t}{w}"));
    leaf.prop_recursive(4, 64, 8, move |inner| {
        let items = proptest::collection::vec(inner, 0..8);
        prop_oneof![
            items.clone().prop_map(|v| format!("[{}]", v.join(","))),
            (items, ws()).prop_map(|(v, w)| {
                let members: Vec<String> = v
                    .iter()
                    .enumerate()
                    .map(|(i, x)| format!("{w}\"k\\u00e9{i}\"{w}:{x}"))
                    .collect();
                format!("{{{}}}", members.join(","))
            }),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn json_texts_decode_to_their_values(text in json_texts()) {
        let v = json(&text);
        prop_assert_eq!(decoded(&cbor(&text)), v);
    }

    #[test]
    fn select_cbor_decodes_to_the_values_of_select(e in estimates(), f in fields()) {
        let text = serde_json::to_string(&e).expect("serializes");
        let bytes = selected_cbor(&text, f);
        prop_assert_eq!(decoded(&bytes), json(&selected(&text, f)));
    }

    #[test]
    fn texts_transcode_exactly_when_serde_json_reads_them(
        tokens in proptest::collection::vec(token(), 0..16),
    ) {
        let text = tokens.concat();
        let mut out = vec![7];
        let result = json_to_cbor(&text, &mut out);
        match serde_json::from_str::<Value>(&text) {
            Ok(v) => {
                prop_assert_eq!(result, Ok(()));
                prop_assert_eq!(walk(&out, 1), out.len());
                prop_assert_eq!(decoded(&out[1..]), v);
            }
            Err(e) => {
                prop_assert!(result.is_err(), "serde_json: {}", e);
                prop_assert_eq!(out, vec![7]);
            }
        }
    }

    #[test]
    fn any_text_is_transcoded_or_refused(text in any::<String>()) {
        let mut out = Vec::new();
        if json_to_cbor(&text, &mut out).is_ok() {
            prop_assert_eq!(walk(&out, 0), out.len());
        }
    }
}

#[test]
fn estimator_output_transcodes_to_its_values() {
    let some = [
        Fields::ALL,
        Fields::NONE,
        Fields::parse("t,centre,bounds,realizable,verifiable").expect("parses"),
        Fields::parse("identification,diagnostics").expect("parses"),
    ];
    for out in estimator_outputs() {
        let text = out.json;
        assert_eq!(decoded(&cbor(&text)), json(&text));
        assert_eq!(selected_cbor(&text, Fields::ALL), cbor(&text));
        for f in some {
            assert_eq!(decoded(&selected_cbor(&text, f)), json(&selected(&text, f)));
        }
    }
}

#[test]
fn select_cbor_of_each_field() {
    let text = &estimator_outputs()[5].json;
    for name in ESTIMATE_FIELDS {
        let f = Fields::parse(name).expect("parses");
        assert_eq!(decoded(&selected_cbor(text, f)), json(&selected(text, f)));
    }
}

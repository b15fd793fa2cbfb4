//! The Sample parsers (a Sample, an HTTP JSON array, NDJSON, a WebSocket
//! frame) on arbitrary bytes: no panic; every sample that parses holds only
//! finite numbers and writes back as JSON that reads back as the same sample.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sved::wire::batch::{parse_array, parse_frame, parse_ndjson};
use sved::wire::Sample;

fn check(s: &Sample) {
    let back = serde_json::to_string(s).expect("a Sample serializes");
    assert!(!back.contains("NaN") && !back.contains("inf"), "{back}");
    assert!(s.t.is_finite(), "{back}");
    let y = s.y.iter().flatten().flatten();
    let u = s.u.iter().flat_map(|u| u.0.iter());
    assert!(y.chain(u).all(|v| v.is_finite()), "{back}");
    let again: Sample = serde_json::from_str(&back).expect("a Sample reads back");
    assert_eq!(&again, s, "{back}");
}

fuzz_target!(|data: &[u8]| {
    if let Ok(s) = serde_json::from_slice::<Sample>(data) {
        check(&s);
    }
    if let Ok(v) = parse_array(data, 1000) {
        v.iter().for_each(check);
    }
    if let Ok(v) = parse_ndjson(data, 1000) {
        v.iter().for_each(check);
    }
    if let Ok(text) = std::str::from_utf8(data) {
        match parse_frame(text, 1000) {
            Ok(f) => f.samples().iter().for_each(check),
            Err(e) => {
                let _ = e.to_string();
            }
        }
    }
});

//! The Sample parsers (a Sample, an HTTP JSON array, NDJSON, a WebSocket
//! frame) on arbitrary bytes: no panic; what parses writes back finite JSON.
#![no_main]

use libfuzzer_sys::fuzz_target;
use sved::service::batch::{parse_array, parse_frame, parse_ndjson};
use sved::wire::Sample;

fuzz_target!(|data: &[u8]| {
    if let Ok(s) = serde_json::from_slice::<Sample>(data) {
        let back = serde_json::to_string(&s).expect("serializes");
        assert!(!back.contains("NaN") && !back.contains("inf"), "{back}");
        assert!(s.t.is_finite(), "{back}");
    }
    if let Ok(v) = parse_array(data, 1000) {
        assert!(v.iter().all(|s| s.t.is_finite()));
    }
    let _ = parse_ndjson(data, 1000);
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = parse_frame(text, 1000);
    }
});

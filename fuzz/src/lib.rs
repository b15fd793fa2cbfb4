//! What the fuzz targets share: the check that an Estimate's JSON holds no
//! non-finite number (serde_json writes one as `null`, so: `null` only where
//! openapi.yaml allows it) and is consistent with its flags.

use serde_json::Value;

fn all_numbers(v: &Value) -> bool {
    match v {
        Value::Number(n) => n.as_f64().is_some_and(f64::is_finite),
        Value::Array(a) => a.iter().all(all_numbers),
        _ => false,
    }
}

/// Panics if `text` is not a clean Estimate.
pub fn check_estimate_json(text: &str) {
    assert!(!text.contains("NaN") && !text.contains("inf"), "{text}");
    let v: Value = serde_json::from_str(text).expect("estimate JSON parses");
    assert!(all_numbers(&v["t"]), "t: {text}");
    let verifiable = v["verifiable"].as_bool().expect("verifiable");
    let realizable = v["realizable"].as_bool().expect("realizable");
    for field in ["centre", "p", "shape", "bounds", "semi_axes", "axes"] {
        if verifiable && (matches!(field, "centre" | "p") || !v[field].is_null()) {
            assert!(all_numbers(&v[field]), "{field}: {text}");
        } else if !verifiable {
            assert!(v[field].is_null(), "{field}: {text}");
        }
    }
    assert!(verifiable || !realizable, "{text}");
    for field in ["rho", "volume"] {
        assert!(v[field].is_null() || all_numbers(&v[field]), "{field}: {text}");
    }
    if realizable {
        assert!(v["rho"].is_number(), "{text}");
    }
    if let Some(id) = v.get("identification") {
        for (k, x) in id.as_object().expect("identification object") {
            assert!(all_numbers(x), "identification.{k}: {text}");
        }
    }
}

/// A little-endian reader over the fuzzer's bytes.
pub struct Bytes<'a>(pub &'a [u8]);

impl<'a> Bytes<'a> {
    /// The next byte (0 when exhausted).
    pub fn u8(&mut self) -> u8 {
        match self.0.split_first() {
            Some((b, rest)) => {
                self.0 = rest;
                *b
            }
            None => 0,
        }
    }

    /// The next f64 as it is: NaN and infinities included.
    pub fn raw_f64(&mut self) -> f64 {
        let mut b = [0u8; 8];
        for x in &mut b {
            *x = self.u8();
        }
        f64::from_le_bytes(b)
    }

    /// The next finite f64 (non-finite bit patterns are mapped to finite ones).
    pub fn f64(&mut self) -> f64 {
        let v = self.raw_f64();
        if v.is_finite() { v } else { f64::MAX.copysign(v) }
    }

    /// The next `n` bytes (fewer when exhausted).
    pub fn take(&mut self, n: usize) -> &'a [u8] {
        let (head, rest) = self.0.split_at(n.min(self.0.len()));
        self.0 = rest;
        head
    }

    /// Whether bytes are left.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

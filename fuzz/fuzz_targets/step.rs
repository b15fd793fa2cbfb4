//! The estimator step on arbitrary sample sequences, for the HTS (with and
//! without identification) and a small linear model: no panic, a refused
//! sample changes nothing, and every Estimate's JSON is clean.
//!
//! Bytes: one to pick the model, then per sample one of flags (which of y
//! entries and u are present, whether t repeats) and little-endian f64s.
#![no_main]

use libfuzzer_sys::fuzz_target;
use serde_json::json;
use sved::core::Estimator;
use sved::wire::{Control, Estimate, ModelSpec, Sample};
use sved_fuzz::{Bytes, check_estimate_json};

fn model(pick: u8) -> (serde_json::Value, usize, usize) {
    match pick % 3 {
        0 => (json!({"kind": "hts"}), 2, 1),
        1 => (
            json!({"kind": "hts", "identification": {"measurement_noise": [[4e-6, 0.0], [0.0, 1e-4]]}}),
            2,
            1,
        ),
        _ => (
            json!({"kind": "linear", "a": [[0.0, 1.0], [-1.0, -0.5]], "b1": [[0.0], [1.0]],
                   "b2": [[0.0], [1.0]], "c": [[1.0, 0.0]], "q": [[1.0]], "r": [[1.0]],
                   "p0": [[1.0, 0.0], [0.0, 1.0]], "x0": [0.0, 0.0]}),
            1,
            1,
        ),
    }
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let (m, ny, nu) = model(b.u8());
    let spec: ModelSpec = serde_json::from_value(m).expect("model");
    let mut est = Estimator::new(&spec.validate().expect("valid"));
    let mut t = 0.0f64;
    let mut n = 0;
    while !b.is_empty() && n < 64 {
        n += 1;
        let flags = b.u8();
        if flags & 1 == 0 {
            // A step: small (exponent from the flags) or raw.
            let dt = if flags & 2 == 0 {
                (b.u8() as f64) * 10f64.powi(i32::from(flags >> 4) - 12)
            } else {
                b.f64().abs()
            };
            t = (t + dt).min(f64::MAX);
        }
        let y = (flags & 4 != 0).then(|| {
            (0..ny)
                .map(|i| (flags & (8 << i) == 0).then(|| b.f64()))
                .collect::<Vec<_>>()
        });
        let u = (flags & 32 != 0).then(|| Control((0..nu).map(|_| b.f64()).collect()));
        let s = Sample { t, y, u };
        let before = serde_json::to_string(&Estimate::of(&est)).expect("serializes");
        if est.step(&s.measurement()).is_err() {
            let after = serde_json::to_string(&Estimate::of(&est)).expect("serializes");
            assert_eq!(before, after, "a refused sample changed the estimator");
        }
        let text = serde_json::to_string(&Estimate::of(&est)).expect("serializes");
        check_estimate_json(&text);
    }
});

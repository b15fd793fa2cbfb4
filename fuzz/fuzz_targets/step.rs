//! The estimator step on arbitrary sample sequences: no panic, a refused
//! sample (an `Err`, never a panic) changes nothing, an applied one moves t,
//! and every Estimate's JSON is clean (numbers finite, `null` where allowed).
//!
//! Bytes: one to pick the model, then the model's own bytes, then per sample
//! one byte of flags and what they ask for. The model is
//! - 0, 1, 2: the HTS, the HTS with identification, a small linear system;
//! - 3: an HTS or a linear system (n <= 3) whose numbers come from the input,
//!   built as JSON and validated like a client's model (an invalid one ends
//!   the run: validation errors are fuzzed by the model target);
//! - 4: a u16 length and that many bytes of JSON ModelSpec (the seeds carry
//!   the tests' models this way).
//!
//! Per sample, the flags: bit 0 repeats t (else a step: bit 1 a raw f64,
//! else a byte times 10^(next byte % 24 - 12)); bit 2 y present, bits 3 and 4
//! leave y[0] / y[1] out; bit 5 u present; bit 6 hostile: raw bit patterns
//! (NaN, inf), a time that goes back, y and u of a wrong length; bit 7 raw
//! f64 values for y and u instead of scaled small ones.
#![no_main]

use libfuzzer_sys::fuzz_target;
use serde_json::{Value, json};
use sved::core::Estimator;
use sved::core::model::Model;
use sved::wire::{Control, Estimate, ModelSpec};
use sved_fuzz::{Bytes, check_estimate_json};

/// Integration steps allowed per interval: far below the server's 200,000 so
/// that a stiff model or a huge step costs well under a millisecond; the
/// refusal path is the same.
const MAX_STEPS: u32 = 200;

/// A number from two bytes: a signed mantissa and a decimal exponent in
/// [-12, 12], so that ordinary magnitudes are likely.
fn num(b: &mut Bytes) -> f64 {
    let m = f64::from(b.u8() as i8) / 16.0;
    m * 10f64.powi(i32::from(b.u8() % 25) - 12)
}

/// A positive number (for diagonals, d, noise levels).
fn pos(b: &mut Bytes) -> f64 {
    num(b).abs().max(1e-12)
}

fn rows(r: usize, c: usize, b: &mut Bytes) -> Value {
    json!((0..r)
        .map(|_| (0..c).map(|_| num(b)).collect::<Vec<_>>())
        .collect::<Vec<_>>())
}

fn diag(n: usize, b: &mut Bytes) -> Value {
    let d: Vec<f64> = (0..n).map(|_| pos(b)).collect();
    json!((0..n)
        .map(|i| (0..n)
            .map(|j| if i == j { d[i] } else { 0.0 })
            .collect::<Vec<_>>())
        .collect::<Vec<_>>())
}

fn built(b: &mut Bytes) -> Value {
    let shape = b.u8();
    if shape & 1 == 0 {
        let lo = 1.0 + f64::from(b.u8());
        let mut m = json!({"kind": "hts", "mass_range": [lo, lo + f64::from(b.u8())],
                           "d": pos(b), "x0": [num(b), num(b)], "q": [[pos(b)]]});
        if shape & 2 != 0 {
            let (a, c, off) = (pos(b), pos(b), num(b));
            m["p0"] = json!([[a, off], [off, c]]);
        }
        if shape & 4 != 0 {
            m["r"] = diag(2, b);
        }
        if shape & 8 != 0 {
            m["identification"] = json!({"measurement_noise": diag(2, b),
                                         "probability_floor": pos(b) * 1e-3});
        }
        if shape & 16 != 0 {
            m["integrator"] = json!({"max_step": pos(b)});
        }
        m
    } else {
        let n = 1 + usize::from(shape >> 1) % 3;
        let p = 1 + usize::from(shape >> 3) % 2;
        let nu = usize::from(shape >> 4) % 2;
        let mut m = json!({"kind": "linear", "a": rows(n, n, b), "b1": rows(n, 1, b),
                           "c": rows(p, n, b), "q": diag(1, b), "r": diag(p, b),
                           "p0": diag(n, b), "x0": (0..n).map(|_| num(b)).collect::<Vec<_>>(),
                           "d": pos(b)});
        if nu > 0 {
            m["b2"] = rows(n, nu, b);
        }
        if shape & 32 != 0 {
            m["k"] = rows(1, n, b);
            m["g"] = rows(1, nu, b);
        }
        if shape & 64 != 0 {
            m["kd"] = rows(1, n, b);
            m["gd"] = rows(1, nu, b);
        }
        m
    }
}

/// The model and its numbers of outputs and controls, or None when the
/// input's model does not validate (or is too large to step quickly).
fn model(b: &mut Bytes) -> Option<(Model, usize, usize)> {
    let spec: Value = match b.u8() % 5 {
        0 => json!({"kind": "hts"}),
        1 => json!({"kind": "hts", "identification": {"measurement_noise": [[4e-6, 0.0], [0.0, 1e-4]]}}),
        2 => json!({"kind": "linear", "a": [[0.0, 1.0], [-1.0, -0.5]], "b1": [[0.0], [1.0]],
                    "b2": [[0.0], [1.0]], "c": [[1.0, 0.0]], "q": [[1.0]], "r": [[1.0]],
                    "p0": [[1.0, 0.0], [0.0, 1.0]], "x0": [0.0, 0.0]}),
        3 => built(b),
        _ => {
            let len = usize::from(u16::from_le_bytes([b.u8(), b.u8()]));
            let text = b.take(len);
            serde_json::from_slice(text).ok()?
        }
    };
    let spec: ModelSpec = serde_json::from_value(spec).ok()?;
    let mut model = spec.validate().ok()?;
    let (ny, nu) = match &mut model {
        Model::Hts(h) => {
            h.integrator.max_steps_per_interval = MAX_STEPS;
            (2, 1)
        }
        Model::Linear(l) => {
            if l.states() > 8 || l.outputs() > 8 {
                return None;
            }
            l.integrator.max_steps_per_interval = MAX_STEPS;
            (l.outputs(), l.controls())
        }
        Model::Parametric(p) => {
            let l = &mut p.system;
            if l.states() > 8 || l.outputs() > 8 || p.grid.len() > 16 {
                return None;
            }
            l.integrator.max_steps_per_interval = MAX_STEPS;
            (l.outputs(), l.controls())
        }
    };
    Some((model, ny, nu))
}

fn estimate_json(est: &Estimator) -> String {
    serde_json::to_string(&Estimate::of(est)).expect("an Estimate serializes")
}

fuzz_target!(|data: &[u8]| {
    let mut b = Bytes(data);
    let Some((model, ny, nu)) = model(&mut b) else {
        return;
    };
    let mut est = Estimator::new(&model);
    check_estimate_json(&estimate_json(&est));
    let mut n = 0;
    while !b.is_empty() && n < 64 {
        n += 1;
        let flags = b.u8();
        let hostile = flags & 64 != 0;
        let value = |b: &mut Bytes| {
            if hostile {
                b.raw_f64()
            } else if flags & 128 != 0 {
                b.f64()
            } else {
                num(b)
            }
        };
        let mut t = est.t();
        if flags & 1 == 0 {
            let dt = if flags & 2 != 0 {
                b.f64().abs()
            } else {
                f64::from(b.u8()) * 10f64.powi(i32::from(b.u8() % 24) - 12)
            };
            t = (t + dt).min(f64::MAX);
        }
        if hostile && flags & 1 != 0 {
            t = b.raw_f64();
        }
        let y_len = if hostile { usize::from(b.u8() % 4) } else { ny };
        let y = (flags & 4 != 0).then(|| {
            (0..y_len)
                .map(|i| (flags & (8 << i.min(1)) == 0).then(|| value(&mut b)))
                .collect::<Vec<_>>()
        });
        let u_len = if hostile { usize::from(b.u8() % 3) } else { nu };
        let u = (flags & 32 != 0).then(|| Control((0..u_len).map(|_| value(&mut b)).collect()));
        let s = sved::wire::Sample {
            t,
            y,
            u,
            sensor: None,
        };
        let before = est.clone();
        match est.step(&s.measurement()) {
            Ok(()) => assert_eq!(est.t().to_bits(), t.to_bits(), "t did not move to the sample's"),
            Err(e) => {
                let _ = e.to_string();
                let (a, b) = (estimate_json(&before), estimate_json(&est));
                assert_eq!(a, b, "a refused sample changed the estimator");
            }
        }
        check_estimate_json(&estimate_json(&est));
    }
});

//! The models and samples the tests share: the HTS model, a small linear
//! model, the parametric example, simulated samples, and the replay
//! reference (what `sved replay` gives for them).

use serde_json::{Value, json};
use sved::core::simulation::{Simulation, SimulationConfig};
use sved::wire::{Control, ModelSpec, Sample};

/// The HTS model with identification matched to the default simulation.
pub fn hts_model() -> Value {
    let v = SimulationConfig::default().matched_measurement_noise();
    json!({"kind": "hts", "identification": {"measurement_noise": [[v[0], 0.0], [0.0, v[1]]]}})
}

/// A small linear model (fast to step).
pub fn linear_model() -> Value {
    json!({"kind": "linear", "a": [[0.0, 1.0], [-1.0, -0.5]], "b1": [[0.0], [1.0]],
           "c": [[1.0, 0.0]], "q": [[1.0]], "r": [[1.0]], "p0": [[1.0, 0.0], [0.0, 1.0]],
           "x0": [0.0, 0.0]})
}

/// The text of the parametric mass-spring-damper of examples/ (one output,
/// one control).
pub const MSD_JSON: &str = include_str!("../../examples/mass_spring_damper.json");

/// The parametric mass-spring-damper of examples/, as JSON.
pub fn parametric_model() -> Value {
    serde_json::from_str(MSD_JSON).expect("example")
}

/// `n` simulated HTS samples (seed `seed`).
pub fn samples(n: usize, seed: u64) -> Vec<Sample> {
    let config = SimulationConfig {
        duration: (n as f64 + 0.5) * 0.01,
        seed,
        ..SimulationConfig::default()
    };
    let v: Vec<Sample> = Simulation::new(config)
        .take(n)
        .map(|s| Sample {
            t: s.t,
            y: Some(vec![Some(s.y[0]), Some(s.y[1])]),
            u: Some(Control(vec![s.u])),
            sensor: None,
        })
        .collect();
    assert_eq!(v.len(), n, "simulation long enough");
    v
}

/// Samples for a one-output linear model (y: first entry only).
pub fn linear_samples(n: usize) -> Vec<Sample> {
    (1..=n)
        .map(|j| {
            let t = j as f64 * 0.01;
            Sample {
                t,
                y: Some(vec![Some((t * 3.0).sin() * 0.1)]),
                u: None,
                sensor: None,
            }
        })
        .collect()
}

/// What `sved replay` gives for these samples, one Value per estimate.
pub fn replay(model: &Value, samples: &[Sample]) -> Vec<Value> {
    let spec: ModelSpec = serde_json::from_value(model.clone()).expect("model");
    let model = spec.validate().expect("valid model");
    let mut input = Vec::new();
    for s in samples {
        serde_json::to_writer(&mut input, s).expect("sample json");
        input.push(b'\n');
    }
    let mut out = Vec::new();
    sved::cli::replay::replay(&model, &input[..], &mut out).expect("replay");
    String::from_utf8(out)
        .expect("utf8")
        .lines()
        .map(|l| serde_json::from_str(l).expect("estimate json"))
        .collect()
}

/// `text` without the `"seq":N,` that starts each estimate in it: for
/// comparing a session's estimates with a reference that numbers them
/// otherwise (a replay from a restart or an exported state).
pub fn unseq(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(i) = rest.find("{\"seq\":") {
        out.push_str(&rest[..=i]);
        let after = &rest[i + 7..];
        let digits = after.bytes().take_while(u8::is_ascii_digit).count();
        rest = after[digits..]
            .strip_prefix(',')
            .unwrap_or(&after[digits..]);
    }
    out.push_str(rest);
    out
}

/// An estimate (or an event frame with one) without its `seq`.
pub fn without_seq(mut v: Value) -> Value {
    if let Some(o) = v.as_object_mut() {
        o.remove("seq");
        if let Some(e) = o.get_mut("estimate") {
            *e = without_seq(e.take());
        }
    }
    v
}

//! openapi.yaml against the server: the same routes, the same error codes,
//! and responses that validate against its schemas.

use std::collections::BTreeSet;

use crate::support::ErrorCode;
use crate::support::{hts_model, next_json, samples, send_text, start};
use serde_json::{Value, json};
use sved::wire::{Control, Sample};

mod control;
mod examples;
mod responses;
mod routes;
mod simulations;

pub(crate) fn spec() -> Value {
    serde_yaml_ng::from_str(crate::support::OPENAPI_YAML).expect("openapi.yaml parses")
}

const METHODS: [&str; 8] = [
    "get", "put", "post", "delete", "options", "head", "patch", "trace",
];

fn spec_routes(spec: &Value) -> BTreeSet<(String, String)> {
    let mut out = BTreeSet::new();
    for (path, item) in spec["paths"].as_object().expect("paths") {
        for m in METHODS {
            if item.get(m).is_some() {
                out.insert((m.to_uppercase(), path.clone()));
            }
        }
    }
    out
}

/// A validator for `#/components/schemas/{name}` of the spec.
fn validator(spec: &Value, name: &str) -> jsonschema::Validator {
    let schema = json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "components": spec["components"],
        "$ref": format!("#/components/schemas/{name}"),
    });
    jsonschema::draft202012::new(&schema).expect("schema compiles")
}

pub(crate) fn assert_valid(spec: &Value, name: &str, instance: &Value) {
    let v = validator(spec, name);
    let errors: Vec<String> = v
        .iter_errors(instance)
        .map(|e| format!("{} at {}", e, e.instance_path))
        .collect();
    assert!(
        errors.is_empty(),
        "{name} does not validate: {errors:#?}\n{instance:#}"
    );
}

/// The ready model `name` of `examples/`, as the server embeds it.
fn example(name: &str) -> Value {
    let text = sved::wire::examples::example(name).unwrap_or_else(|| panic!("no example {name}"));
    serde_json::from_str(text).expect("example parses")
}

/// `{"model": ..., ...}` bodies of the spec's request examples of `operation`
/// (POST `path`), by example name.
fn request_examples(spec: &Value, path: &str) -> Vec<(String, Value)> {
    spec["paths"][path]["post"]["requestBody"]["content"]["application/json"]["examples"]
        .as_object()
        .unwrap_or_else(|| panic!("{path} has request examples"))
        .iter()
        .map(|(name, e)| (name.clone(), e["value"].clone()))
        .collect()
}

/// The status codes the spec documents for `method path`.
fn documented_statuses(spec: &Value, method: &str, path: &str) -> BTreeSet<u16> {
    spec["paths"][path][method]["responses"]
        .as_object()
        .unwrap_or_else(|| panic!("{method} {path} documented"))
        .keys()
        .map(|k| k.parse().unwrap())
        .collect()
}

/// Samples of the true mass-spring-damper at `theta` (the server's own
/// linear simulator), as a client would send them.
fn parametric_samples(model: &Value, theta: f64, duration: f64) -> Vec<Sample> {
    use sved::core::linear_simulation::{LinearSimulation, LinearSimulationConfig, TruthOptions};
    let spec: sved::wire::ModelSpec = serde_json::from_value(model.clone()).unwrap();
    let model = spec.validate().expect("valid model");
    let config = LinearSimulationConfig::of_model(
        &model,
        TruthOptions {
            theta: Some(theta),
            duration,
            seed: 2,
            ..TruthOptions::default()
        },
    )
    .expect("simulable");
    LinearSimulation::new(config)
        .map(|s| Sample {
            t: s.t,
            y: Some(s.y.iter().map(|v| Some(*v)).collect()),
            u: Some(Control(s.u)),
            sensor: None,
        })
        .collect()
}

/// Creates a simulation from `body`, waits for the end of its run and
/// returns (the creation answer, the final detail, the estimates kept).
async fn run_simulation(s: &crate::support::Server, body: &Value) -> (Value, Value, Vec<Value>) {
    let r = s
        .http
        .post(s.url("/v1/simulations"))
        .json(body)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201, "{body}");
    let created: Value = r.json().await.unwrap();
    let id = created["id"].as_str().unwrap().to_string();
    for _ in 0..1200 {
        let (_, d) = s.get_json(&format!("/v1/sessions/{id}")).await;
        if d["status"] != "running" {
            let (_, e) = s.get_json(&format!("/v1/sessions/{id}/estimates")).await;
            return (created, d, e.as_array().unwrap().clone());
        }
        tokio::time::sleep(std::time::Duration::from_millis(25)).await;
    }
    panic!("simulation {id} did not finish: {body}");
}

/// A parametric estimate's identification is the parametric shape, not the HTS's.
fn assert_parametric_identification(spec: &Value, e: &Value, points: usize, terms: usize) {
    let id = &e["identification"];
    assert_valid(spec, "ParametricIdentificationOutput", id);
    assert!(!validator(spec, "HtsIdentificationOutput").is_valid(id));
    assert_eq!(id["probabilities"].as_array().unwrap().len(), points);
    assert_eq!(id["coefficients"].as_array().unwrap().len(), terms);
    assert_eq!(id["half_widths"].as_array().unwrap().len(), terms);
}

//! openapi.yaml against the server: the same routes, the same error codes,
//! and responses that validate against its schemas.

use std::collections::BTreeSet;

use crate::support::ErrorCode;
use crate::support::{hts_model, next_json, samples, send_text, start};
use serde_json::{Value, json};
use sved::wire::{Control, Sample};

fn spec() -> Value {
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

fn assert_valid(spec: &Value, name: &str, instance: &Value) {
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

#[test]
fn routes_served_are_the_routes_documented() {
    let spec = spec();
    assert_eq!(spec["openapi"], "3.1.0");
    let served: BTreeSet<(String, String)> = crate::support::routes::served()
        .into_iter()
        .map(|(m, p)| (m, p.to_string()))
        .collect();
    assert_eq!(
        served,
        spec_routes(&spec),
        "router and openapi.yaml disagree"
    );
}

#[test]
fn error_codes_documented_are_the_codes_used() {
    let spec = spec();
    let documented: BTreeSet<String> = spec["components"]["schemas"]["ErrorCode"]["enum"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c.as_str().unwrap().to_string())
        .collect();
    let used: BTreeSet<String> = ErrorCode::ALL
        .iter()
        .map(|c| c.as_str().to_string())
        .collect();
    assert_eq!(documented, used);
    let description = spec["components"]["schemas"]["ErrorCode"]["description"]
        .as_str()
        .unwrap();
    for c in ErrorCode::ALL {
        if c != ErrorCode::UnsupportedFrame {
            let entry = format!("`{}` {}", c.as_str(), c.status().as_u16());
            assert!(description.contains(&entry), "ErrorCode lacks {entry}");
        }
    }
}

/// Every documented route answers as a route (not the fallback's "no route").
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_documented_route_is_served() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    let (id, _) = s.create(&hts_model()).await;
    for (method, path) in spec_routes(&spec) {
        let url = s.url(&path.replace("{id}", &id).replace("{name}", "dc_motor"));
        let m = reqwest::Method::from_bytes(method.as_bytes()).unwrap();
        let r = s.http.request(m, &url).send().await.unwrap();
        let status = r.status().as_u16();
        let body = r.text().await.unwrap();
        assert_ne!(status, 405, "{method} {path}: {body}");
        assert!(!body.contains("no route for"), "{method} {path}: {body}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn responses_validate_against_the_schemas() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    let model = hts_model();
    assert_valid(&spec, "Model", &model);
    assert_valid(&spec, "Model", &crate::support::linear_model());
    let data = samples(20, 2);
    for x in &data {
        assert_valid(&spec, "Sample", &serde_json::to_value(x).unwrap());
    }

    let (_, health) = s.get_json("/healthz").await;
    assert_valid(&spec, "Health", &health);
    let (st, ready) = s.get_json("/readyz").await;
    assert_eq!(st, 200, "{ready}");
    assert_valid(&spec, "Ready", &ready);
    let (st, quarantine) = s.get_json("/v1/quarantine").await;
    assert_eq!((st, &quarantine), (200, &json!([])));

    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&json!({"model": model, "label": "x"}))
        .send()
        .await
        .unwrap();
    let created: Value = r.json().await.unwrap();
    assert_valid(&spec, "CreatedSession", &created);
    let id = created["id"].as_str().unwrap();
    let token = created["token"].as_str().unwrap();

    let (_, detail) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_valid(&spec, "SessionDetail", &detail);
    let (st, estimates) = s.post_samples(id, token, &data[..10]).await;
    assert_eq!(st, 200);
    for e in estimates.as_array().unwrap() {
        assert_valid(&spec, "Estimate", e);
    }
    let (_, detail) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_valid(&spec, "SessionDetail", &detail);
    let (_, hist) = s.get_json(&format!("/v1/sessions/{id}/estimates")).await;
    for e in hist.as_array().unwrap() {
        assert_valid(&spec, "Estimate", e);
    }

    // A linear session: different dimensions.
    let (lid, ltoken) = s.create(&crate::support::linear_model()).await;
    let (st, le) = s
        .post_samples(&lid, &ltoken, &crate::support::linear_samples(5))
        .await;
    assert_eq!(st, 200);
    for e in le.as_array().unwrap() {
        assert_valid(&spec, "Estimate", e);
    }

    // A simulation: created, detail, estimates with truth.
    let r = s
        .http
        .post(s.url("/v1/simulations"))
        .json(&json!({"mass": 70, "duration": 0.2, "speed": 0}))
        .send()
        .await
        .unwrap();
    let sim: Value = r.json().await.unwrap();
    assert_valid(&spec, "CreatedSession", &sim);
    let sid = sim["id"].as_str().unwrap();
    let mut finished = false;
    for _ in 0..600 {
        let (_, d) = s.get_json(&format!("/v1/sessions/{sid}")).await;
        if d["status"] == "finished" {
            assert_valid(&spec, "SessionDetail", &d);
            assert!(d["latest"]["truth"].is_array());
            finished = true;
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(50)).await;
    }
    assert!(finished);
    let (_, list) = s.get_json("/v1/sessions").await;
    for x in list.as_array().unwrap() {
        assert_valid(&spec, "Session", x);
    }

    // Errors over HTTP and over the WebSocket.
    let (_, e) = s.get_json("/v1/sessions/nope").await;
    assert_valid(&spec, "Error", &e);
    let (_, e) = s.post_samples(id, token, &data[..3]).await;
    assert_valid(&spec, "Error", &e);
    let mut prod = s
        .ws(&format!("/v1/sessions/{id}/stream?token={token}"))
        .await;
    send_text(&mut prod, "nonsense".into()).await;
    assert_valid(&spec, "Error", &next_json(&mut prod).await);
    send_text(&mut prod, serde_json::to_string(&data[10]).unwrap()).await;
    assert_valid(&spec, "Estimate", &next_json(&mut prod).await);
    assert_valid(&spec, "Lagged", &json!({"lagged": 3}));
    s.stop().await;

    // The validation is not vacuous.
    let bad_error = json!({"error": {"code": "bogus", "message": "x"}});
    assert!(!validator(&spec, "Error").is_valid(&bad_error));
    let mut bad_estimate = estimates[0].clone();
    bad_estimate.as_object_mut().unwrap().remove("t");
    assert!(!validator(&spec, "Estimate").is_valid(&bad_estimate));
    bad_estimate["t"] = json!(1.0);
    bad_estimate["extra"] = json!(1);
    assert!(!validator(&spec, "Estimate").is_valid(&bad_estimate));
    assert!(!validator(&spec, "Model").is_valid(&json!({"kind": "hts", "foo": 1})));
}

/// With `--data-dir`: `/healthz` and `/readyz` with the store's fields, a
/// store that cannot commit and a quarantine entry validate against their
/// schemas.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn store_health_and_quarantine_validate_against_the_schemas() {
    use crate::support::store::Quarantined;
    use crate::support::store::{Failure, StoreState};
    let spec = spec();
    let dir = tempfile::tempdir().unwrap();
    let config = crate::support::Config {
        data_dir: Some(dir.path().to_path_buf()),
        ..crate::support::config()
    };
    let s = start(config).await;
    let (st, health) = s.get_json("/healthz").await;
    assert_eq!(
        (st, &health["store"], &health["quarantined"]),
        (200, &json!("ok"), &json!(0))
    );
    assert_valid(&spec, "Health", &health);
    let (st, ready) = s.get_json("/readyz").await;
    assert_eq!(st, 200, "{ready}");
    assert_valid(&spec, "Ready", &ready);
    s.stop().await;
    // A store that cannot commit, as the server reports it.
    let failed = StoreState::Failed(Failure {
        error: "commit: No space left on device".into(),
        since: std::time::SystemTime::now(),
        failed_commits: 2,
    });
    let mut degraded = health.clone();
    degraded["status"] = json!("degraded");
    degraded
        .as_object_mut()
        .unwrap()
        .extend(failed.json().as_object().unwrap().clone());
    assert_valid(&spec, "Health", &degraded);
    let mut not_ready = ready.clone();
    not_ready["status"] = json!("not_ready");
    not_ready["reasons"] = json!(["the store cannot commit"]);
    not_ready
        .as_object_mut()
        .unwrap()
        .extend(StoreState::Stopped.json().as_object().unwrap().clone());
    assert_valid(&spec, "Ready", &not_ready);
    let q = Quarantined::now("0123abcd", "session 0123abcd: snapshot: EOF".into()).json();
    assert_valid(&spec, "Quarantined", &q);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn read_access_token_responses_validate_against_the_schemas() {
    let spec = spec();
    let s = start(crate::support::Config {
        read_access: crate::support::ReadAccess::Token,
        ..crate::support::config()
    })
    .await;
    let (id, token) = s.create(&crate::support::linear_model()).await;
    let (_, list) = s.get_json("/v1/sessions").await;
    let list = list.as_array().unwrap();
    assert_eq!(list.len(), 1);
    assert_valid(&spec, "SessionSummary", &list[0]);
    assert!(!validator(&spec, "Session").is_valid(&list[0]));
    for path in [
        format!("/v1/sessions/{id}"),
        format!("/v1/sessions/{id}/estimates"),
    ] {
        let (st, e) = s.get_json(&path).await;
        assert_eq!(st, 401, "{path}");
        assert_valid(&spec, "Error", &e);
        let (st, e) = s.get_json(&format!("{path}?token=x")).await;
        assert_eq!(st, 403, "{path}");
        assert_valid(&spec, "Error", &e);
    }
    let (st, detail) = s
        .get_json(&format!("/v1/sessions/{id}?token={token}"))
        .await;
    assert_eq!(st, 200);
    assert_valid(&spec, "SessionDetail", &detail);
    s.stop().await;
    // A full session is not a summary (the two branches of the list's anyOf differ).
    let s = start(crate::support::config()).await;
    s.create(&crate::support::linear_model()).await;
    let (_, list) = s.get_json("/v1/sessions").await;
    assert_valid(&spec, "Session", &list[0]);
    assert!(!validator(&spec, "SessionSummary").is_valid(&list[0]));
    s.stop().await;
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn parametric_and_linear_responses_validate_against_the_schemas() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    let msd = example("mass_spring_damper");
    let motor = example("dc_motor");
    for m in [&msd, &motor, &example("linear_oscillator")] {
        assert_valid(&spec, "Model", m);
    }

    // A parametric estimator session: created, detail, estimates with the
    // parametric identification (11 grid points, 2 a-terms + 1 b2-term).
    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&json!({"model": msd, "label": "msd"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let created: Value = r.json().await.unwrap();
    assert_valid(&spec, "CreatedSession", &created);
    let id = created["id"].as_str().unwrap();
    let token = created["token"].as_str().unwrap();
    let data = parametric_samples(&msd, 0.83, 0.5);
    assert_eq!(data.len(), 50);
    for x in &data {
        assert_valid(&spec, "Sample", &serde_json::to_value(x).unwrap());
    }
    let (st, estimates) = s.post_samples(id, token, &data).await;
    assert_eq!(st, 200, "{estimates}");
    let estimates = estimates.as_array().unwrap().clone();
    for e in &estimates {
        assert_valid(&spec, "Estimate", e);
        assert_parametric_identification(&spec, e, 11, 3);
    }
    let (_, detail) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_valid(&spec, "SessionDetail", &detail);
    assert_eq!(detail["model"]["kind"], "parametric");
    let (_, hist) = s.get_json(&format!("/v1/sessions/{id}/estimates")).await;
    for e in hist.as_array().unwrap() {
        assert_valid(&spec, "Estimate", e);
    }

    // A parametric simulation: the linear plant's info, truth of n = 2, the
    // model's own forgetting kept.
    let (created, detail, sim_estimates) = run_simulation(
        &s,
        &json!({"model": msd, "theta": 0.83, "duration": 1, "period": 0.02, "speed": 0,
                "input": {"kind": "multisine", "amplitude": 1}, "seed": 3}),
    )
    .await;
    assert_valid(&spec, "CreatedSession", &created);
    assert_valid(&spec, "SessionDetail", &detail);
    assert_eq!(detail["status"], "finished");
    assert_valid(&spec, "LinearSimulationInfo", &detail["simulation"]);
    assert!(!validator(&spec, "HtsSimulationInfo").is_valid(&detail["simulation"]));
    assert_eq!(detail["simulation"]["samples"], 50);
    assert_eq!(detail["model"]["forgetting"], 0.2);
    assert_eq!(detail["latest"]["truth"].as_array().unwrap().len(), 2);
    assert_eq!(sim_estimates.len(), 50);
    for e in &sim_estimates {
        assert_valid(&spec, "Estimate", e);
        assert_parametric_identification(&spec, e, 11, 3);
    }

    // The DC motor: three states, two outputs, a sine input.
    let (_, detail, motor_estimates) = run_simulation(
        &s,
        &json!({"model": motor, "theta": 0.01, "duration": 0.3, "speed": 0,
                "input": {"kind": "sine", "amplitude": 1, "frequency": 0.5},
                "noise": [0.001, 0.01], "initial_state": [0, 0, 0]}),
    )
    .await;
    assert_valid(&spec, "SessionDetail", &detail);
    assert_valid(&spec, "LinearSimulationInfo", &detail["simulation"]);
    assert_eq!(detail["simulation"]["noise"], json!([0.001, 0.01]));
    for e in &motor_estimates {
        assert_valid(&spec, "Estimate", e);
        assert_eq!(e["truth"].as_array().unwrap().len(), 3);
        assert_parametric_identification(&spec, e, 13, 2);
    }

    // A linear simulation without forgetting in its model: 0.1 by default;
    // no identification in its estimates.
    let (_, detail, linear_estimates) = run_simulation(
        &s,
        &json!({"model": crate::support::linear_model(), "duration": 0.2, "speed": 0,
                "input": {"kind": "step", "amplitude": 0.5}, "process_noise": [0.1],
                "noise": [0.02], "initial_state": [0.1, 0]}),
    )
    .await;
    assert_valid(&spec, "SessionDetail", &detail);
    assert_valid(&spec, "LinearSimulationInfo", &detail["simulation"]);
    assert_eq!(detail["model"]["forgetting"], 0.1);
    assert_eq!(detail["simulation"]["process_noise"], json!([0.1]));
    for e in &linear_estimates {
        assert_valid(&spec, "Estimate", e);
        assert!(e.get("identification").is_none());
    }

    // An HTS simulation's info is the HTS's shape, not the linear plant's.
    let (_, detail, _) =
        run_simulation(&s, &json!({"mass": 70, "duration": 0.1, "speed": 0})).await;
    assert_valid(&spec, "HtsSimulationInfo", &detail["simulation"]);
    assert!(!validator(&spec, "LinearSimulationInfo").is_valid(&detail["simulation"]));
    assert_valid(
        &spec,
        "HtsIdentificationOutput",
        &detail["latest"]["identification"],
    );

    let (_, list) = s.get_json("/v1/sessions").await;
    for x in list.as_array().unwrap() {
        assert_valid(&spec, "Session", x);
    }
    s.stop().await;

    // The validation is not vacuous: the two identification shapes do not mix,
    // and the models' rules that JSON Schema can state are stated.
    let estimate = &sim_estimates[sim_estimates.len() - 1];
    let mut mixed = estimate.clone();
    mixed["identification"]["mass_mean"] = json!(70.0);
    assert!(!validator(&spec, "Estimate").is_valid(&mixed));
    let mut partial = estimate.clone();
    partial["identification"]
        .as_object_mut()
        .unwrap()
        .remove("coefficients");
    assert!(!validator(&spec, "Estimate").is_valid(&partial));
    let mut wider = estimate.clone();
    wider["truth"] = json!([1.0, 2.0, 3.0, 4.0]);
    assert!(
        validator(&spec, "Estimate").is_valid(&wider),
        "truth has any length"
    );
    let model = validator(&spec, "Model");
    let with = |base: &Value, key: &str, v: Value| {
        let mut m = base.clone();
        m[key] = v;
        m
    };
    assert!(!model.is_valid(&with(&msd, "extra", json!(1))));
    assert!(!model.is_valid(&with(&msd, "parameter", json!({"grid": [1.0]}))));
    assert!(!model.is_valid(&with(&msd, "parameter", json!({"grid": [1.0, 1.0]}))));
    assert!(!model.is_valid(&with(
        &msd,
        "parameter",
        json!({"name": "x".repeat(65), "grid": [1.0, 2.0]})
    )));
    assert!(!model.is_valid(&with(
        &msd,
        "identification",
        json!({"process_noise": [[1.0]]})
    )));
    assert!(!model.is_valid(&with(&msd, "a_terms", json!([{"matrix": [[1.0]]}]))));
    let mut no_parameter = msd.clone();
    no_parameter.as_object_mut().unwrap().remove("parameter");
    assert!(!model.is_valid(&no_parameter));
    for m in [
        &msd,
        &crate::support::linear_model(),
        &json!({"kind": "hts"}),
    ] {
        assert!(model.is_valid(&with(m, "forgetting", json!(0.5))));
        assert!(!model.is_valid(&with(m, "forgetting", json!(-0.1))), "{m}");
    }
    let input = validator(&spec, "SimulationInput");
    assert!(input.is_valid(&json!({"kind": "multisine"})));
    assert!(input.is_valid(&json!({"kind": "zero"})));
    assert!(!input.is_valid(&json!({"kind": "sine", "amplitude": 1})));
    assert!(!input.is_valid(&json!({"kind": "step", "amplitude": 1, "frequency": 1})));
    assert!(!input.is_valid(&json!({"kind": "chirp"})));
}

/// Each field of a simulation request that belongs to the other kind of
/// plant, or is out of range, is refused as the spec says (400
/// invalid_request for the request, 422 invalid_model for the model), with
/// a message that names the field.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulation_errors_are_the_documented_ones() {
    let spec = spec();
    let documented = documented_statuses(&spec, "post", "/v1/simulations");
    let request = validator(&spec, "SimulationRequest");
    let s = start(crate::support::config()).await;
    let msd = example("mass_spring_damper");
    let linear = example("linear_oscillator");
    let mut no_grid = msd.clone();
    no_grid["parameter"]["grid"] = json!([1.0]);
    let mut typo = msd.clone();
    typo["forgeting"] = json!(0.1);
    // (request, status, the field the message starts with, whether the
    // schema alone already refuses it)
    let cases = [
        (json!({}), 400, "mass", false),
        (json!({"mass": 70, "theta": 1}), 400, "theta", false),
        (json!({"mass": 70, "period": 0.02}), 400, "period", false),
        (
            json!({"mass": 70, "input": {"kind": "zero"}}),
            400,
            "input",
            false,
        ),
        (
            json!({"mass": 70, "process_noise": [0.1]}),
            400,
            "process_noise",
            false,
        ),
        (json!({"mass": 70, "noise": [0.1]}), 400, "noise", false),
        (
            json!({"mass": 70, "initial_state": [0, 0, 0]}),
            400,
            "initial_state",
            false,
        ),
        (json!({"model": msd}), 400, "theta", false),
        (json!({"model": msd, "theta": 2.0}), 400, "theta", false),
        (
            json!({"model": msd, "theta": 1, "mass": 70}),
            400,
            "mass",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "identification": true}),
            400,
            "identification",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "disturbance": {"amplitude": 0, "frequency": 0}}),
            400,
            "disturbance",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "noise": [0.1, 0.1]}),
            400,
            "noise",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "process_noise": [0.1, 0.1]}),
            400,
            "process_noise",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "initial_state": [0]}),
            400,
            "initial_state",
            false,
        ),
        (
            json!({"model": msd, "theta": 1, "period": 0.0001}),
            400,
            "period",
            true,
        ),
        (
            json!({"model": msd, "theta": 1, "input": {"kind": "sine", "amplitude": 1, "frequency": -1}}),
            400,
            "input.frequency",
            true,
        ),
        (json!({"model": linear, "theta": 1}), 400, "theta", false),
        (
            json!({"model": no_grid, "theta": 1}),
            422,
            "model.parameter.grid",
            true,
        ),
        (json!({"model": typo, "theta": 1}), 422, "model", true),
        (json!({"model": {"kind": "bogus"}}), 422, "model", true),
    ];
    for (body, status, field, schema_refuses) in cases {
        assert!(documented.contains(&status), "{status} not documented");
        assert_eq!(!request.is_valid(&body), schema_refuses, "schema on {body}");
        let r = s
            .http
            .post(s.url("/v1/simulations"))
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), status, "{body}");
        let e: Value = r.json().await.unwrap();
        assert_valid(&spec, "Error", &e);
        let code = if status == 400 {
            "invalid_request"
        } else {
            "invalid_model"
        };
        assert_eq!(e["error"]["code"], code, "{body}");
        let message = e["error"]["message"].as_str().unwrap();
        assert!(
            message.starts_with(&format!("{field}:")),
            "{body}: {message} does not name {field}"
        );
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn examples_routes_validate_against_the_schemas() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    let (st, list) = s.get_json("/v1/examples").await;
    assert_eq!(st, 200);
    let list = list.as_array().unwrap();
    let names: Vec<&str> = list.iter().map(|e| e["name"].as_str().unwrap()).collect();
    let embedded: Vec<&str> = sved::wire::examples::EXAMPLES.iter().map(|e| e.0).collect();
    assert_eq!(names, embedded);
    for summary in list {
        assert_valid(&spec, "ExampleSummary", summary);
        let name = summary["name"].as_str().unwrap();
        let link = summary["links"]["model"].as_str().unwrap();
        assert_eq!(link, format!("/v1/examples/{name}"));
        let r = s.http.get(s.url(link)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{link}");
        let content_type = r.headers()["content-type"].to_str().unwrap().to_string();
        assert!(
            content_type.starts_with("application/json"),
            "{content_type}"
        );
        let model: Value = r.json().await.unwrap();
        assert_valid(&spec, "Model", &model);
        assert_eq!(model["kind"], summary["kind"], "{name}");
        assert_eq!(model, example(name));
        // Valid as it is, as the description promises.
        s.create(&model).await;
    }
    let (st, e) = s.get_json("/v1/examples/nope").await;
    assert_eq!(st, 404);
    assert_valid(&spec, "Error", &e);
    assert_eq!(e["error"]["code"], "not_found");
    assert!(documented_statuses(&spec, "get", "/v1/examples/{name}").contains(&404));

    // The spec's own examples are the server's.
    let ops = &spec["paths"];
    let shown =
        &ops["/v1/examples"]["get"]["responses"]["200"]["content"]["application/json"]["example"];
    for entry in shown.as_array().unwrap() {
        assert!(
            list.contains(entry),
            "listExamples example {entry} is not served"
        );
    }
    let parameter = &ops["/v1/examples/{name}"]["get"]["parameters"][0];
    for e in parameter["examples"].as_object().unwrap().values() {
        assert!(names.contains(&e["value"].as_str().unwrap()), "{e}");
    }
    s.stop().await;
}

/// The request examples of the spec are real: valid against their schemas,
/// accepted by the server, and the parametric one is examples/mass_spring_damper.json.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn request_examples_are_accepted() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    for (path, schema) in [
        ("/v1/sessions", "SessionRequest"),
        ("/v1/simulations", "SimulationRequest"),
    ] {
        let examples = request_examples(&spec, path);
        assert!(examples.iter().any(|(n, _)| n == "parametric"), "{path}");
        for (name, body) in examples {
            assert_valid(&spec, schema, &body);
            if name == "parametric" {
                assert_eq!(body["model"], example("mass_spring_damper"), "{path}");
            }
            let r = s.http.post(s.url(path)).json(&body).send().await.unwrap();
            let status = r.status().as_u16();
            let answer: Value = r.json().await.unwrap();
            assert_eq!(status, 201, "{path} example {name}: {answer}");
            assert_valid(&spec, "CreatedSession", &answer);
        }
    }
    s.stop().await;
}

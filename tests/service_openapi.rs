//! openapi.yaml against the server: the same routes, the same error codes,
//! and responses that validate against its schemas.

mod common;

use std::collections::BTreeSet;

use common::{hts_model, next_json, samples, send_text, start};
use serde_json::{Value, json};
use sved::service::ErrorCode;

fn spec() -> Value {
    serde_yaml_ng::from_str(sved::service::http::OPENAPI_YAML).expect("openapi.yaml parses")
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
    let served: BTreeSet<(String, String)> = sved::service::routes::served()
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
    let s = start(common::config()).await;
    let (id, _) = s.create(&hts_model()).await;
    for (method, path) in spec_routes(&spec) {
        let url = s.url(&path.replace("{id}", &id));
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
    let s = start(common::config()).await;
    let model = hts_model();
    assert_valid(&spec, "Model", &model);
    assert_valid(&spec, "Model", &common::linear_model());
    let data = samples(20, 2);
    for x in &data {
        assert_valid(&spec, "Sample", &serde_json::to_value(x).unwrap());
    }

    let (_, health) = s.get_json("/healthz").await;
    assert_valid(&spec, "Health", &health);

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
    let (lid, ltoken) = s.create(&common::linear_model()).await;
    let (st, le) = s
        .post_samples(&lid, &ltoken, &common::linear_samples(5))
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

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn read_access_token_responses_validate_against_the_schemas() {
    let spec = spec();
    let s = start(sved::service::Config {
        read_access: sved::service::ReadAccess::Token,
        ..common::config()
    })
    .await;
    let (id, token) = s.create(&common::linear_model()).await;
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
    let s = start(common::config()).await;
    s.create(&common::linear_model()).await;
    let (_, list) = s.get_json("/v1/sessions").await;
    assert_valid(&spec, "Session", &list[0]);
    assert!(!validator(&spec, "SessionSummary").is_valid(&list[0]));
    s.stop().await;
}

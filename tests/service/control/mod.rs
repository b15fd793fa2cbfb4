//! Session control over HTTP: reset, model change, the export and import of
//! an estimator's state, prediction, their events and their durability,
//! each held to `sved replay` (of the restarted model, or `--state` of the
//! export) bit for bit: the answers' JSON texts are compared.

use std::io::Write;
use std::process::Stdio;

use serde_json::Value;
use sved::wire::{ModelSpec, Sample};

use crate::support::{Api, sved, unseq};

mod durable;
mod events;
mod model;
mod predict;
mod requests;
mod reset;
mod state;

/// `POST .../reset` with `body` (none: no body at all): status and JSON.
async fn reset(api: &Api, id: &str, token: &str, body: Option<&Value>) -> (u16, Value) {
    let mut r = api
        .http
        .post(api.url(&format!("/v1/sessions/{id}/reset")))
        .bearer_auth(token);
    if let Some(b) = body {
        r = r.json(b);
    }
    let r = r.send().await.expect("reset");
    let status = r.status().as_u16();
    (status, r.json().await.expect("json body"))
}

/// `PUT .../model{query}` of `model`: status and JSON.
async fn put_model(api: &Api, id: &str, token: &str, model: &Value, query: &str) -> (u16, Value) {
    let r = api
        .http
        .put(api.url(&format!("/v1/sessions/{id}/model{query}")))
        .bearer_auth(token)
        .json(model)
        .send()
        .await
        .expect("put model");
    let status = r.status().as_u16();
    (status, r.json().await.expect("json body"))
}

/// `GET .../state` with the token: its text (asserting 200).
async fn state_text(api: &Api, id: &str, token: &str) -> String {
    let r = api
        .http
        .get(api.url(&format!("/v1/sessions/{id}/state")))
        .bearer_auth(token)
        .send()
        .await
        .expect("get state");
    let status = r.status().as_u16();
    let text = r.text().await.expect("text");
    assert_eq!(status, 200, "{text}");
    text
}

/// `GET .../state`, parsed.
async fn state(api: &Api, id: &str, token: &str) -> Value {
    serde_json::from_str(&state_text(api, id, token).await).expect("state json")
}

/// `GET .../predict?t={t}` with the token: status and JSON.
async fn predict(api: &Api, id: &str, token: &str, t: &str) -> (u16, Value) {
    api.get_json(&format!("/v1/sessions/{id}/predict?t={t}&token={token}"))
        .await
}

/// `POST .../samples`, asserting 200: the answer's text.
async fn post_text(api: &Api, id: &str, token: &str, samples: &[Sample]) -> String {
    let r = api
        .http
        .post(api.url(&format!("/v1/sessions/{id}/samples")))
        .bearer_auth(token)
        .json(samples)
        .send()
        .await
        .expect("post");
    let status = r.status().as_u16();
    let text = r.text().await.expect("text");
    assert_eq!(status, 200, "{text}");
    // Compared with replays that number their estimates from 1.
    unseq(&text)
}

/// The JSON lines of estimates as one array text, as the server answers,
/// without their seqs (see [`post_text`]).
fn array_text(lines: &str) -> String {
    unseq(&format!(
        "[{}]",
        lines.lines().collect::<Vec<_>>().join(",")
    ))
}

fn samples_text(samples: &[Sample]) -> Vec<u8> {
    let mut input = Vec::new();
    for s in samples {
        serde_json::to_writer(&mut input, s).expect("sample json");
        input.push(b'\n');
    }
    input
}

/// `sved replay` of `model` (in this process) fed `samples`: the array text.
fn replay_text(model: &Value, samples: &[Sample]) -> String {
    let spec: ModelSpec = serde_json::from_value(model.clone()).expect("model");
    let model = spec.validate().expect("valid model");
    let mut out = Vec::new();
    sved::cli::replay::replay(&model, &samples_text(samples)[..], &mut out).expect("replay");
    array_text(&String::from_utf8(out).expect("utf8"))
}

/// `sved replay --state FILE` (the binary) of `export` fed `samples`: the
/// array text.
fn replay_state_text(export: &str, samples: &[Sample]) -> String {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("state.json");
    std::fs::write(&path, export).expect("write state");
    let mut child = sved()
        .args(["replay", "--state"])
        .arg(&path)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("sved replay");
    let mut stdin = child.stdin.take().expect("stdin");
    stdin.write_all(&samples_text(samples)).expect("samples");
    drop(stdin);
    let out = child.wait_with_output().expect("replay output");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "sved replay --state: {err}");
    array_text(&String::from_utf8(out.stdout).expect("utf8"))
}

/// The Estimate a fresh estimator of `model` writes (at t0, no sample).
fn initial_estimate(model: &Value) -> Value {
    let spec: ModelSpec = serde_json::from_value(model.clone()).expect("model");
    let est = sved::core::Estimator::new(&spec.validate().expect("valid model"));
    let mut text = String::new();
    sved::wire::write_estimate(&est, None, &mut text);
    serde_json::from_str(&text).expect("estimate json")
}

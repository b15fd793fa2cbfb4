//! The export of a session's state and a session created from it: given
//! the same samples, the two answer the same texts, for every kind of
//! model, after a Riccati escape (P not verifiable) and after the data
//! invalidated the model (realizable false); `sved replay --state` too.

use serde_json::{Value, json};
use sved::wire::Sample;

use super::*;
use crate::support::{
    config, hts_model, linear_model, linear_samples, parametric_model, samples, start, without_seq,
};

/// Feeds `data[..split]` to a session of `model`, exports it, creates a
/// second session from the export, feeds `data[split..]` to both: the
/// answers and the exports after are the same texts. Returns the export.
async fn round_trip(model: &Value, data: &[Sample], split: usize) -> String {
    let s = start(config()).await;
    let (a, ta) = s.create(model).await;
    post_text(&s, &a, &ta, &data[..split]).await;
    let export = state_text(&s, &a, &ta).await;
    let mut body: Value = serde_json::from_str(&export).unwrap();
    body["label"] = json!("imported");
    let (b, tb) = s.create_with(&body).await;
    assert_eq!(
        state_text(&s, &b, &tb).await,
        export,
        "the import is the export"
    );
    let (_, view) = s.get_json(&format!("/v1/sessions/{b}")).await;
    let (_, original) = s.get_json(&format!("/v1/sessions/{a}")).await;
    assert_eq!(view["last_t"], json!(data[split - 1].t));
    assert_eq!(view["model"], original["model"]);
    // The import's latest is its state's estimate: no estimate of its own yet.
    assert_eq!(view["latest"], without_seq(original["latest"].clone()));
    let from_a = post_text(&s, &a, &ta, &data[split..]).await;
    let from_b = post_text(&s, &b, &tb, &data[split..]).await;
    assert_eq!(from_a, from_b);
    assert_eq!(state_text(&s, &a, &ta).await, state_text(&s, &b, &tb).await);
    assert_eq!(from_a, replay_state_text(&export, &data[split..]));
    s.stop().await;
    export
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn hts_with_and_without_identification_round_trips() {
    let data = samples(90, 12);
    round_trip(&json!({"kind": "hts"}), &data, 45).await;
    let export = round_trip(&hts_model(), &data, 45).await;
    assert!(export.contains("\"identification\":{\"mmae\""), "{export}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn linear_and_identifying_parametric_models_round_trip() {
    round_trip(&linear_model(), &linear_samples(60), 30).await;
    let data = linear_samples(80);
    round_trip(&parametric_model(), &data, 40).await;
}

fn scalar(k: f64, r: f64) -> Value {
    json!({"kind": "linear", "a": [[0.0]], "b1": [[1.0]], "k": [[k]], "c": [[1.0]],
           "q": [[1.0]], "r": [[r]], "p0": [[1.0]], "x0": [0.5], "d": 1.0})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_state_after_an_escape_round_trips() {
    // p' = 1 + 100 p^2 from p = 1 escapes before t = 0.01: no measurement stops it.
    let data: Vec<Sample> = (1..=40)
        .map(|j| Sample {
            t: 0.01 * j as f64,
            y: (j > 20).then(|| vec![Some(0.1)]),
            u: None,
            sensor: None,
        })
        .collect();
    let export = round_trip(&scalar(10.0, 1.0), &data, 10).await;
    let v: Value = serde_json::from_str(&export).unwrap();
    assert_eq!(v["state"]["sve"]["verifiable"], false, "{export}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_state_after_invalidation_round_trips() {
    // A precise model of a constant state fed a square wave.
    let data: Vec<Sample> = (1..=60)
        .map(|j| Sample {
            t: 0.01 * j as f64,
            y: Some(vec![Some(if (j / 5) % 2 == 0 { 0.0 } else { 1.0 })]),
            u: None,
            sensor: None,
        })
        .collect();
    let s = start(config()).await;
    let (id, token) = s.create(&scalar(0.0, 1e4)).await;
    let text = post_text(&s, &id, &token, &data[..30]).await;
    let out: Value = serde_json::from_str(&text).unwrap();
    let invalidated = out
        .as_array()
        .unwrap()
        .iter()
        .any(|e| e["realizable"] == false);
    assert!(
        invalidated,
        "the square wave did not invalidate the model: {text}"
    );
    s.stop().await;
    round_trip(&scalar(0.0, 1e4), &data, 30).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_state_that_does_not_fit_is_refused_naming_state() {
    let s = start(config()).await;
    let (id, token) = s.create(&linear_model()).await;
    post_text(&s, &id, &token, &linear_samples(5)).await;
    let export: Value = state(&s, &id, &token).await;
    let mut cases = Vec::new();
    let mut other = export.clone();
    other["model"] = json!({"kind": "hts"});
    cases.push((other, "state: estimator state does not fit"));
    let mut short = export.clone();
    short["state"]["sve"]["xhat"] = json!([0.0]);
    cases.push((short, "state: estimator state does not fit"));
    let mut missing = export.clone();
    missing["state"]["sve"]
        .as_object_mut()
        .unwrap()
        .remove("rho");
    cases.push((missing, "state: missing field `rho`"));
    let mut word = export.clone();
    word["state"]["t"] = json!("never");
    cases.push((word, "state: "));
    let mut nan_t = export.clone();
    nan_t["state"]["t"] = json!("NaN");
    cases.push((nan_t, "state: estimator state does not fit the model: t"));
    for (body, words) in cases {
        let r = s
            .http
            .post(s.url("/v1/sessions"))
            .json(&body)
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        let e: Value = r.json().await.unwrap();
        assert_eq!(
            (status, crate::support::code(&e)),
            (422, "invalid_state"),
            "{e}"
        );
        let msg = e["error"]["message"].as_str().unwrap();
        assert!(msg.contains(words), "{msg:?} does not say {words:?}");
    }
    let (_, list) = s.get_json("/v1/sessions").await;
    assert_eq!(
        list.as_array().unwrap().len(),
        1,
        "a refused import made a session"
    );
    s.stop().await;
}

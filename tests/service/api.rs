//! HTTP endpoints and error codes of the service, against a real server.

use std::time::Duration;

use crate::support::Config;
use crate::support::{code, hts_model, linear_model, replay, samples, start};
use serde_json::{Value, json};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn operations_endpoints() {
    let s = start(crate::support::config()).await;
    let (st, v) = s.get_json("/healthz").await;
    assert_eq!(st, 200);
    assert_eq!(v["status"], "ok");

    let r = s.http.get(s.url("/openapi.yaml")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.text().await.unwrap().starts_with("openapi: 3.1"));

    let r = s.http.get(s.url("/")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/html")
    );
    assert!(r.text().await.unwrap().contains("<html"));

    let r = s.http.get(s.url("/metrics")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let text = r.text().await.unwrap();
    for name in [
        "sved_sessions{kind=\"estimator\"}",
        "sved_samples_total",
        "sved_sample_processing_seconds_bucket",
        "sved_batch_latency_seconds_bucket",
        "sved_websocket_connections{role=\"subscriber\"}",
        "sved_lagged_messages_total",
        "sved_errors_total{code=\"stale_sample\"}",
    ] {
        assert!(text.contains(name), "metrics lack {name}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn session_lifecycle_matches_replay() {
    let s = start(crate::support::config()).await;
    let model = hts_model();
    let data = samples(300, 7);
    let expected = replay(&model, &data);

    // Create.
    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&json!({"model": model, "label": "test"}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let location = r.headers()["location"].to_str().unwrap().to_string();
    let created: Value = r.json().await.unwrap();
    let id = created["id"].as_str().unwrap().to_string();
    let token = created["token"].as_str().unwrap().to_string();
    assert_eq!(location, format!("/v1/sessions/{id}"));
    assert_eq!(id.len(), 16);
    assert_eq!(token.len(), 64);
    assert_eq!(created["kind"], "estimator");
    assert_eq!(created["label"], "test");
    assert_eq!(created["samples"], 0);
    assert_eq!(created["last_t"], Value::Null);
    assert!(created["created_at"].as_str().unwrap().ends_with('Z'));

    // Batches of JSON.
    let (st, first) = s.post_samples(&id, &token, &data[..100]).await;
    assert_eq!(st, 200);
    let (st, second) = s.post_samples(&id, &token, &data[100..200]).await;
    assert_eq!(st, 200);
    // NDJSON.
    let mut nd = String::new();
    for x in &data[200..] {
        nd.push_str(&serde_json::to_string(x).unwrap());
        nd.push('\n');
    }
    let r = s
        .http
        .post(s.url(&format!("/v1/sessions/{id}/samples")))
        .bearer_auth(&token)
        .header("content-type", "application/x-ndjson")
        .body(nd)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let third: Value = r.json().await.unwrap();
    let got: Vec<Value> = [first, second, third]
        .into_iter()
        .flat_map(|v| v.as_array().unwrap().clone())
        .collect();
    assert_eq!(got.len(), expected.len());
    assert_eq!(
        got, expected,
        "HTTP estimates equal replay, number for number"
    );

    // Get and list.
    let (st, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(st, 200);
    assert_eq!(v["samples"], 300);
    assert_eq!(v["last_t"], json!(data[299].t));
    assert_eq!(v["latest"], expected[299]);
    assert_eq!(v["model"], model);
    assert!(
        v.get("token").is_none(),
        "the token is shown only at creation"
    );
    let (st, list) = s.get_json("/v1/sessions").await;
    assert_eq!(st, 200);
    assert!(
        list.as_array()
            .unwrap()
            .iter()
            .any(|x| x["id"] == id.as_str())
    );

    // History (default 256 kept).
    let (st, h) = s
        .get_json(&format!("/v1/sessions/{id}/estimates?limit=5"))
        .await;
    assert_eq!(st, 200);
    assert_eq!(h.as_array().unwrap(), &expected[295..]);
    let since = data[279].t;
    let (_, h) = s
        .get_json(&format!(
            "/v1/sessions/{id}/estimates?since={since}&limit=3"
        ))
        .await;
    assert_eq!(h.as_array().unwrap(), &expected[280..283]);
    let (_, h) = s.get_json(&format!("/v1/sessions/{id}/estimates")).await;
    assert_eq!(h.as_array().unwrap().len(), 256);

    // Delete.
    let r = s
        .http
        .delete(s.url(&format!("/v1/sessions/{id}")))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    let (st, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(st, 404);
    assert_eq!(code(&v), "not_found");
    s.stop().await;
}

async fn raw_post(
    s: &crate::support::Server,
    path: &str,
    ct: Option<&str>,
    body: &str,
) -> (u16, Value) {
    let mut r = s.http.post(s.url(path)).body(body.to_string());
    if let Some(ct) = ct {
        r = r.header("content-type", ct);
    }
    let r = r.send().await.unwrap();
    let st = r.status().as_u16();
    (st, r.json().await.unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_http_error_code() {
    let config = Config {
        max_sessions: 3,
        max_batch: 50,
        max_body_bytes: 64 << 10,
        ..crate::support::config()
    };
    let s = start(config).await;
    let json_ct = Some("application/json");
    let model = hts_model();
    let data = samples(60, 3);

    // invalid_json (400).
    let (st, v) = raw_post(&s, "/v1/sessions", json_ct, r#"{"model": "#).await;
    assert_eq!((st, code(&v)), (400, "invalid_json"), "{v}");
    // invalid_request (400): missing model, unknown field, bad query.
    let (st, v) = raw_post(&s, "/v1/sessions", json_ct, r#"{"label": "x"}"#).await;
    assert_eq!((st, code(&v)), (400, "invalid_request"), "{v}");
    assert!(v["error"]["message"].as_str().unwrap().contains("model"));
    let body = json!({"model": model, "colour": 1}).to_string();
    let (st, v) = raw_post(&s, "/v1/sessions", json_ct, &body).await;
    assert_eq!((st, code(&v)), (400, "invalid_request"), "{v}");
    // invalid_model (422), naming the field.
    let body = json!({"model": {"kind": "hts", "d": -1}}).to_string();
    let (st, v) = raw_post(&s, "/v1/sessions", json_ct, &body).await;
    assert_eq!((st, code(&v)), (422, "invalid_model"), "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("model.d:"),
        "{v}"
    );
    let body = json!({"model": {"kind": "quadratic"}}).to_string();
    let (st, v) = raw_post(&s, "/v1/sessions", json_ct, &body).await;
    assert_eq!((st, code(&v)), (422, "invalid_model"), "{v}");
    // unsupported_media_type (415).
    let (st, v) = raw_post(&s, "/v1/sessions", Some("text/plain"), "{}").await;
    assert_eq!((st, code(&v)), (415, "unsupported_media_type"), "{v}");
    let (st, v) = raw_post(&s, "/v1/sessions", None, "{}").await;
    assert_eq!((st, code(&v)), (415, "unsupported_media_type"), "{v}");
    // payload_too_large (413).
    let big = format!(r#"{{"label": "{}"}}"#, "x".repeat(70 << 10));
    let (st, v) = raw_post(&s, "/v1/sessions", json_ct, &big).await;
    assert_eq!((st, code(&v)), (413, "payload_too_large"), "{v}");
    // not_found (404): route and session.
    let (st, v) = s.get_json("/v2/nothing").await;
    assert_eq!((st, code(&v)), (404, "not_found"));
    let (st, v) = s.get_json("/v1/sessions/0123456789abcdef").await;
    assert_eq!((st, code(&v)), (404, "not_found"));
    // method_not_allowed (405).
    let r = s.http.put(s.url("/v1/sessions")).send().await.unwrap();
    assert_eq!(r.status(), 405);
    let v: Value = r.json().await.unwrap();
    assert_eq!(code(&v), "method_not_allowed");

    let (id, token) = s.create(&model).await;
    let samples_path = format!("/v1/sessions/{id}/samples");
    // unauthorized (401) and forbidden (403).
    let (st, v) = raw_post(&s, &samples_path, json_ct, "[]").await;
    assert_eq!((st, code(&v)), (401, "unauthorized"), "{v}");
    let r = s
        .http
        .post(s.url(&samples_path))
        .bearer_auth("0".repeat(64))
        .json(&data[..1])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403);
    assert_eq!(code(&r.json::<Value>().await.unwrap()), "forbidden");
    let r = s
        .http
        .delete(s.url(&format!("/v1/sessions/{id}")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 401);

    // Apply 10 good samples.
    let (st, _) = s.post_samples(&id, &token, &data[..10]).await;
    assert_eq!(st, 200);
    // invalid_sample (422) naming the index; the batch changes nothing.
    let mut bad = data[10..20].to_vec();
    bad[3].y = Some(vec![Some(1.0)]);
    let (st, v) = s.post_samples(&id, &token, &bad).await;
    assert_eq!((st, code(&v)), (422, "invalid_sample"), "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("sample 3:"),
        "{v}"
    );
    let (st, v) = s
        .http
        .post(s.url(&samples_path))
        .bearer_auth(&token)
        .header("content-type", "application/json")
        .body(r#"[{"t": 1}, {"t": 2, "z": 0}]"#)
        .send()
        .await
        .map(|r| (r.status().as_u16(), r))
        .unwrap();
    let v: Value = v.json().await.unwrap();
    assert_eq!((st, code(&v)), (422, "invalid_sample"), "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("sample 1:"),
        "{v}"
    );
    // stale_sample (409).
    let mut stale = data[10..20].to_vec();
    stale[5].t = data[0].t;
    let (st, v) = s.post_samples(&id, &token, &stale).await;
    assert_eq!((st, code(&v)), (409, "stale_sample"), "{v}");
    assert!(
        v["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("sample 5: t = "),
        "{v}"
    );
    // batch_too_large (413).
    let (st, v) = s.post_samples(&id, &token, &data[..51]).await;
    assert_eq!((st, code(&v)), (413, "batch_too_large"), "{v}");
    // unsupported_media_type on samples.
    let r = s
        .http
        .post(s.url(&samples_path))
        .bearer_auth(&token)
        .header("content-type", "text/csv")
        .body("1,2")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 415);
    // invalid_request: bad query.
    let (st, v) = s
        .get_json(&format!("/v1/sessions/{id}/estimates?limit=x"))
        .await;
    assert_eq!((st, code(&v)), (400, "invalid_request"), "{v}");

    // Nothing of the rejected batches was applied: the rest equals replay.
    let (st, v) = s.post_samples(&id, &token, &data[10..40]).await;
    assert_eq!(st, 200);
    let expected = replay(&model, &data[..40]);
    assert_eq!(v.as_array().unwrap(), &expected[10..40]);
    let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(v["samples"], 40);
    assert_eq!(v["rejected"], 4);

    // upgrade_required (426).
    let (st, v) = s.get_json(&format!("/v1/sessions/{id}/subscribe")).await;
    assert_eq!((st, code(&v)), (426, "upgrade_required"), "{v}");

    // read_only_session (409).
    let r = s
        .http
        .post(s.url("/v1/simulations"))
        .json(&json!({"mass": 70, "duration": 0.5, "speed": 0}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let sim: Value = r.json().await.unwrap();
    let sim_path = format!("/v1/sessions/{}/samples", sim["id"].as_str().unwrap());
    let r = s
        .http
        .post(s.url(&sim_path))
        .bearer_auth(sim["token"].as_str().unwrap())
        .json(&data[..1])
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 409);
    assert_eq!(code(&r.json::<Value>().await.unwrap()), "read_only_session");

    // too_many_sessions (503): 2 held, limit 3.
    s.create(&linear_model()).await;
    let body = json!({"model": linear_model()}).to_string();
    let (st, v) = raw_post(&s, "/v1/sessions", json_ct, &body).await;
    assert_eq!((st, code(&v)), (503, "too_many_sessions"), "{v}");

    // Every error answered is counted by code.
    let text = s
        .http
        .get(s.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    for c in [
        "invalid_json",
        "stale_sample",
        "too_many_sessions",
        "forbidden",
    ] {
        let line = text
            .lines()
            .find(|l| l.starts_with(&format!("sved_errors_total{{code=\"{c}\"}}")))
            .unwrap();
        assert!(!line.ends_with(" 0"), "{line}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn api_key_guards_v1_and_metrics() {
    let config = Config {
        api_key: Some("sesame".into()),
        ..crate::support::config()
    };
    let s = start(config).await;
    let (st, v) = s.get_json("/v1/sessions").await;
    assert_eq!((st, code(&v)), (401, "unauthorized"));
    let r = s
        .http
        .get(s.url("/v1/sessions"))
        .header("x-api-key", "wrong")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403);
    let r = s
        .http
        .get(s.url("/v1/sessions"))
        .header("x-api-key", "sesame")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let (st, _) = s.get_json("/v1/sessions?api_key=sesame").await;
    assert_eq!(st, 200);
    let r = s.http.get(s.url("/metrics")).send().await.unwrap();
    assert_eq!(r.status(), 401);
    let (st, _) = s.get_json("/healthz").await;
    assert_eq!(st, 200);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_sessions_expire() {
    let config = Config {
        idle_timeout: Duration::from_millis(300),
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, _) = s.create(&linear_model()).await;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(20);
    loop {
        let (st, _) = s.get_json(&format!("/v1/sessions/{id}")).await;
        if st == 404 {
            break;
        }
        assert!(
            tokio::time::Instant::now() < deadline,
            "session not expired"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    s.stop().await;
}

/// `GET /v1/sessions` pages: `limit` sessions, oldest first, and a `Link:
/// <...>; rel="next"` header while more follow; the pages together are the
/// whole list, each session once.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_session_list_is_paged_with_a_cursor() {
    let s = start(crate::support::config()).await;
    let mut ids = Vec::new();
    for _ in 0..5 {
        ids.push(s.create(&crate::support::linear_model()).await.0);
    }
    let (listed, pages) = s.list_all(2).await;
    let seen: Vec<String> = listed
        .iter()
        .map(|v| v["id"].as_str().unwrap().to_string())
        .collect();
    assert_eq!((pages, seen), (3, ids));
    let (st, v) = s.get_json("/v1/sessions?limit=0").await;
    assert_eq!(
        (st, crate::support::code(&v)),
        (400, "invalid_request"),
        "{v}"
    );
    for bad in [
        "nonsense",
        "0.5",
        "+1.0123456789abcdef",
        "1.0123456789ABCDEF",
        ".0123456789abcdef",
    ] {
        let (st, v) = s.get_json(&format!("/v1/sessions?cursor={bad}")).await;
        assert_eq!(
            (st, crate::support::code(&v)),
            (400, "invalid_request"),
            "{bad}: {v}"
        );
    }
    s.stop().await;
}

/// A key given twice in a model is refused, naming the key (422
/// `invalid_model`), by `POST /v1/sessions` and `POST /v1/simulations` as by
/// `sved replay`: the model is parsed from its text by the one model parser
/// (before, the request went through a `serde_json::Value`, which keeps the
/// last of the two silently).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_model_with_a_key_given_twice_is_refused_naming_the_key() {
    let s = start(crate::support::config()).await;
    let json_ct = Some("application/json");
    let cases = [
        (
            "/v1/sessions",
            r#"{"model": {"kind": "hts", "d": 1, "d": 2}}"#,
            "d",
        ),
        (
            "/v1/sessions",
            r#"{"model": {"kind": "hts", "identification": {"masses": [60, 70], "masses": [80]}}}"#,
            "masses",
        ),
        (
            "/v1/sessions",
            r#"{"model": {"kind": "linear", "kind": "hts"}}"#,
            "kind",
        ),
        (
            "/v1/simulations",
            r#"{"mass": 75, "speed": 0, "duration": 0.1,
                "model": {"kind": "hts", "forgetting": 0.1, "forgetting": 0.2}}"#,
            "forgetting",
        ),
    ];
    for (path, body, key) in cases {
        let (st, v) = raw_post(&s, path, json_ct, body).await;
        assert_eq!((st, code(&v)), (422, "invalid_model"), "{body}: {v}");
        let msg = v["error"]["message"].as_str().unwrap();
        assert!(msg.contains(&format!("duplicate field `{key}`")), "{msg}");
    }
    // The same models without the second key are taken.
    let (st, v) = raw_post(
        &s,
        "/v1/sessions",
        json_ct,
        r#"{"model": {"kind": "hts", "d": 1}}"#,
    )
    .await;
    assert_eq!(st, 201, "{v}");
    let body =
        r#"{"mass": 75, "speed": 0, "duration": 0.1, "model": {"kind": "hts", "forgetting": 0.1}}"#;
    let (st, v) = raw_post(&s, "/v1/simulations", json_ct, body).await;
    assert_eq!(st, 201, "{v}");
    s.stop().await;
}

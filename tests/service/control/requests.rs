//! Every bad request to the control routes is a clear 4xx naming what is
//! wrong, and changes nothing.

use serde_json::Value;

use super::*;
use crate::support::{code, config, hts_model, linear_model, linear_samples, start};

/// A raw request to `path` of `method` with `body` and `content_type`, with
/// `token` if any: status and JSON body.
async fn raw(
    api: &Api,
    method: reqwest::Method,
    path: &str,
    token: Option<&str>,
    content_type: &str,
    body: &str,
) -> (u16, Value) {
    let mut r = api
        .http
        .request(method, api.url(path))
        .header("content-type", content_type)
        .body(body.to_string());
    if let Some(t) = token {
        r = r.bearer_auth(t);
    }
    let r = r.send().await.expect("request");
    let status = r.status().as_u16();
    (status, r.json().await.expect("json body"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_resets_are_clear_4xx_and_change_nothing() {
    let s = start(config()).await;
    let (id, token) = s.create(&linear_model()).await;
    let (hid, htoken) = s.create(&hts_model()).await;
    post_text(&s, &id, &token, &linear_samples(20)).await;
    let before = state_text(&s, &id, &token).await;
    let path = format!("/v1/sessions/{id}/reset");
    let json = "application/json";
    let cases: [(&str, &str, u16, &str, &str); 11] = [
        ("{\"x0\": [1,", json, 400, "invalid_json", "invalid JSON"),
        ("{\"x1\": [0, 0]}", json, 400, "invalid_request", "x1"),
        ("[1, 2]", json, 400, "invalid_request", "reset"),
        (
            "{\"t\": 0.1}",
            json,
            422,
            "invalid_reset",
            "t: 0.1 is before",
        ),
        ("{\"x0\": [0, 0, 0]}", json, 422, "invalid_reset", "x0"),
        (
            "{\"p0\": [[1, 0], [0, -1]]}",
            json,
            422,
            "invalid_reset",
            "p0",
        ),
        ("{\"p0\": [[1, 0]]}", json, 422, "invalid_reset", "p0"),
        (
            "{\"p0\": [[1, 0], [0, 1]], \"p0_inv\": [[1, 0], [0, 1]]}",
            json,
            422,
            "invalid_reset",
            "p0",
        ),
        (
            "{\"probabilities\": [0.5, 0.5]}",
            json,
            422,
            "invalid_reset",
            "probabilities",
        ),
        ("{\"t\": \"soon\"}", json, 400, "invalid_request", "t"),
        (
            "{\"x0\": [0, 0]}",
            "text/plain",
            415,
            "unsupported_media_type",
            "Content-Type",
        ),
    ];
    for (body, ct, status, want, words) in cases {
        let (got, e) = raw(&s, reqwest::Method::POST, &path, Some(&token), ct, body).await;
        assert_eq!((got, code(&e)), (status, want), "{body}: {e}");
        let msg = e["error"]["message"].as_str().unwrap();
        assert!(
            msg.contains(words),
            "{body}: {msg:?} does not say {words:?}"
        );
    }
    // Probabilities that do not sum to 1, or of the wrong count (HTS with identification).
    let hpath = format!("/v1/sessions/{hid}/reset");
    for body in [
        "{\"probabilities\": [1, 1]}",
        "{\"probabilities\": [0.2, 0.2, 0.2]}",
    ] {
        let (got, e) = raw(&s, reqwest::Method::POST, &hpath, Some(&htoken), json, body).await;
        assert_eq!((got, code(&e)), (422, "invalid_reset"), "{body}: {e}");
        assert!(
            e["error"]["message"]
                .as_str()
                .unwrap()
                .contains("probabilities")
        );
    }
    // No token, another session's token.
    let (got, e) = raw(&s, reqwest::Method::POST, &path, None, json, "{}").await;
    assert_eq!((got, code(&e)), (401, "unauthorized"));
    let (got, e) = raw(&s, reqwest::Method::POST, &path, Some(&htoken), json, "{}").await;
    assert_eq!((got, code(&e)), (403, "forbidden"));
    assert_eq!(
        state_text(&s, &id, &token).await,
        before,
        "a refused reset changed the session"
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_model_changes_state_reads_and_predictions_are_clear_4xx() {
    let s = start(config()).await;
    let (id, token) = s.create(&linear_model()).await;
    let (_, other) = s.create(&hts_model()).await;
    post_text(&s, &id, &token, &linear_samples(10)).await;
    let before = state_text(&s, &id, &token).await;
    let path = format!("/v1/sessions/{id}/model");
    let json = "application/json";
    let put = reqwest::Method::PUT;
    // (body, query, token, status, code, words of the message)
    type Case<'a> = (&'a str, &'a str, Option<&'a str>, u16, &'a str, &'a str);
    let cases: [Case; 7] = [
        (
            "{\"kind\": \"linear\"",
            "",
            Some(&token),
            400,
            "invalid_json",
            "invalid JSON",
        ),
        (
            "{\"kind\": \"linear\", \"a\": [[1]]}",
            "",
            Some(&token),
            422,
            "invalid_model",
            "model",
        ),
        (
            "{\"kind\": \"hts\", \"d\": -1}",
            "",
            Some(&token),
            422,
            "invalid_model",
            "model.d",
        ),
        (
            "{\"kind\": \"hts\"}",
            "",
            Some(&token),
            409,
            "incompatible_model",
            "?reset=true",
        ),
        (
            "{\"kind\": \"hts\"}",
            "?reset=maybe",
            Some(&token),
            400,
            "invalid_request",
            "reset",
        ),
        (
            "{\"kind\": \"hts\"}",
            "",
            None,
            401,
            "unauthorized",
            "token",
        ),
        (
            "{\"kind\": \"hts\"}",
            "",
            Some(&other),
            403,
            "forbidden",
            "token",
        ),
    ];
    for (body, query, tok, status, want, words) in cases {
        let p = format!("{path}{query}");
        let (got, e) = raw(&s, put.clone(), &p, tok, json, body).await;
        assert_eq!((got, code(&e)), (status, want), "{body}{query}: {e}");
        let msg = e["error"]["message"].as_str().unwrap();
        assert!(
            msg.contains(words),
            "{body}: {msg:?} does not say {words:?}"
        );
    }
    assert_eq!(state_text(&s, &id, &token).await, before);
    // The export needs the token even where reads are public.
    let spath = format!("/v1/sessions/{id}/state");
    let (got, e) = s.get_json(&spath).await;
    assert_eq!((got, code(&e)), (401, "unauthorized"));
    let r = s
        .http
        .get(s.url(&spath))
        .bearer_auth(&other)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 403);
    // Predictions: t required, finite, not before last_t, within the budget.
    for (t, status, want) in [
        ("", 400, "invalid_request"),
        ("abc", 400, "invalid_request"),
        ("inf", 400, "invalid_request"),
        ("NaN", 400, "invalid_request"),
        ("0.05", 422, "invalid_sample"),
        ("1e12", 422, "invalid_sample"),
    ] {
        let (got, e) = predict(&s, &id, &token, t).await;
        assert_eq!((got, code(&e)), (status, want), "t={t}: {e}");
        assert!(e["error"]["message"].as_str().unwrap().contains('t'), "{e}");
    }
    let (got, e) = s
        .get_json("/v1/sessions/0123456789abcdef/predict?t=1")
        .await;
    assert_eq!((got, code(&e)), (404, "not_found"));
    // A prediction spends CPU: the token, as for samples.
    let (got, e) = s.get_json(&format!("/v1/sessions/{id}/predict?t=1")).await;
    assert_eq!((got, code(&e)), (401, "unauthorized"), "{e}");
    assert_eq!(state_text(&s, &id, &token).await, before);
    s.stop().await;
}

//! The control routes' answers (reset, model change, state, prediction,
//! their errors) and the subscribers' event frames validate against the
//! schemas; the control routes' request bodies are the documented ones.

use super::*;

async fn send(r: reqwest::RequestBuilder) -> (u16, Value) {
    let r = r.send().await.unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn control_responses_validate_against_the_schemas() {
    let spec = spec();
    let s = start(crate::support::config()).await;
    let body = json!({"model": hts_model(), "diagnostics": true});
    assert_valid(&spec, "SessionRequest", &body);
    let (id, token) = s.create_with(&body).await;
    let mut ws = s.ws(&format!("/v1/sessions/{id}/subscribe")).await;
    let data = samples(10, 3);
    assert_eq!(s.post_samples(&id, &token, &data).await.0, 200);
    let base = s.url(&format!("/v1/sessions/{id}"));
    let reset = json!({"x0": [0.01, 0.0], "p0": [[0.1, 0.0], [0.0, 0.1]]});
    assert_valid(&spec, "ResetRequest", &reset);
    let (st, e) = send(
        s.http
            .post(format!("{base}/reset"))
            .bearer_auth(&token)
            .json(&reset),
    )
    .await;
    assert_eq!(st, 200, "{e}");
    assert_valid(&spec, "Estimate", &e);
    let (st, v) = send(
        s.http
            .put(format!("{base}/model"))
            .bearer_auth(&token)
            .json(&hts_model()),
    )
    .await;
    assert_eq!(st, 200, "{v}");
    assert_valid(&spec, "SessionDetail", &v);
    assert_eq!(v["diagnostics"], true);
    let (st, export) = send(s.http.get(format!("{base}/state")).bearer_auth(&token)).await;
    assert_eq!(st, 200, "{export}");
    assert_valid(&spec, "StateExport", &export);
    assert_valid(&spec, "SessionRequest", &export);
    let (st, p) = s
        .get_json(&format!("/v1/sessions/{id}/predict?t=1&token={token}"))
        .await;
    assert_eq!(st, 200, "{p}");
    assert_valid(&spec, "Estimate", &p);
    for _ in 0..data.len() {
        assert_valid(&spec, "Estimate", &next_json(&mut ws).await);
    }
    for _ in 0..2 {
        assert_valid(&spec, "ControlEvent", &next_json(&mut ws).await);
    }
    // The errors: each documented for its route, each an Error body.
    let reset_at = s
        .http
        .post(format!("{base}/reset"))
        .bearer_auth(&token)
        .json(&json!({"t": -1}));
    let linear = crate::support::linear_model();
    let put = s
        .http
        .put(format!("{base}/model"))
        .bearer_auth(&token)
        .json(&linear);
    let errors = [
        ("post", "/v1/sessions/{id}/reset", send(reset_at).await),
        ("put", "/v1/sessions/{id}/model", send(put).await),
        (
            "get",
            "/v1/sessions/{id}/state",
            send(s.http.get(format!("{base}/state"))).await,
        ),
        (
            "get",
            "/v1/sessions/{id}/predict",
            s.get_json(&format!("/v1/sessions/{id}/predict?t=0&token={token}"))
                .await,
        ),
    ];
    for (method, path, (status, e)) in errors {
        assert!(status >= 400, "{method} {path}: {e}");
        assert_valid(&spec, "Error", &e);
        let documented = documented_statuses(&spec, method, path);
        assert!(
            documented.contains(&status),
            "{method} {path}: {status} undocumented"
        );
    }
    s.stop().await;
}

//! Responses validate against openapi.yaml's schemas: the estimator's
//! routes, the store's health and quarantine, `--read-access token`.

use super::*;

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

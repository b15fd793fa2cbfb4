//! Resets, model changes and imported sessions survive kill -9 (and a
//! graceful restart): the state after the restart is the state before it,
//! byte for byte, and the estimates after it those of `sved replay --state`.

use serde_json::{Value, json};

use super::*;
use crate::durability::Sved;
use crate::support::{hts_model, linear_model, linear_samples, samples};

async fn controlled_session_survives_restarts(extra: &[&str]) {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut server = Sved::start(dir.path(), extra).await;
    let model = hts_model();
    let (id, token) = server.create(&model).await;
    let data = samples(200, 21);
    post_text(&server, &id, &token, &data[..40]).await;
    let (status, e) = reset(&server, &id, &token, Some(&json!({"x0": [0.02, 0.0]}))).await;
    assert_eq!(status, 200, "{e}");
    post_text(&server, &id, &token, &data[40..80]).await;
    let mut new = model.clone();
    new["d"] = json!(2.0);
    let (status, v) = put_model(&server, &id, &token, &new, "").await;
    assert_eq!(status, 200, "{v}");
    post_text(&server, &id, &token, &data[80..100]).await;
    let before = state_text(&server, &id, &token).await;
    server.restart_after_kill().await;
    assert_eq!(
        state_text(&server, &id, &token).await,
        before,
        "after kill -9"
    );
    let (_, view) = server.get(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["model"], new);
    assert_eq!(view["samples"], 100);
    let after = post_text(&server, &id, &token, &data[100..140]).await;
    assert_eq!(after, replay_state_text(&before, &data[100..140]));
    // A model change with a reset, then a graceful restart (a snapshot).
    let mut other = new.clone();
    other.as_object_mut().unwrap().remove("identification");
    let (status, v) = put_model(&server, &id, &token, &other, "?reset=true").await;
    assert_eq!(status, 200, "{v}");
    post_text(&server, &id, &token, &data[140..160]).await;
    let before = state_text(&server, &id, &token).await;
    server.terminate();
    server.spawn().await;
    assert_eq!(
        state_text(&server, &id, &token).await,
        before,
        "after SIGTERM"
    );
    let (_, view) = server.get(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["model"], other);
    let before_kill = state_text(&server, &id, &token).await;
    server.restart_after_kill().await;
    assert_eq!(state_text(&server, &id, &token).await, before_kill);
    let after = post_text(&server, &id, &token, &data[160..]).await;
    assert_eq!(after, replay_state_text(&before, &data[160..]));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resets_and_model_changes_survive_kill_9_from_the_log() {
    controlled_session_survives_restarts(&[]).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn resets_and_model_changes_survive_kill_9_with_snapshots_between() {
    controlled_session_survives_restarts(&["--snapshot-every", "30"]).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_imported_session_survives_kill_9() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut server = Sved::start(dir.path(), &[]).await;
    let (a, ta) = server.create(&linear_model()).await;
    let data = linear_samples(60);
    post_text(&server, &a, &ta, &data[..20]).await;
    let export = state_text(&server, &a, &ta).await;
    let mut body: Value = serde_json::from_str(&export).unwrap();
    body["diagnostics"] = json!(true);
    let (b, tb) = server.create_with(&body).await;
    let imported = state_text(&server, &b, &tb).await;
    server.restart_after_kill().await;
    assert_eq!(state_text(&server, &b, &tb).await, imported);
    let (_, view) = server.get(&format!("/v1/sessions/{b}")).await;
    assert_eq!(view["diagnostics"], true);
    assert_eq!(view["last_t"], json!(data[19].t));
    let (_, view) = server.get(&format!("/v1/sessions/{a}")).await;
    assert_eq!(view["diagnostics"], false);
    let from_b = post_text(&server, &b, &tb, &data[20..]).await;
    assert_eq!(from_b, replay_state_text(&imported, &data[20..]));
}

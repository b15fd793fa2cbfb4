//! A model change: the same model changes nothing; another model's
//! estimates are `sved replay --state` of the state right after the change;
//! one that cannot take the state over is refused unless `?reset=true`.

use serde_json::json;

use super::*;
use crate::support::{code, config, hts_model, linear_model, linear_samples, samples, start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn putting_the_same_model_changes_nothing() {
    let s = start(config()).await;
    let model = hts_model();
    let data = samples(80, 8);
    let (a, ta) = s.create(&model).await;
    let (b, tb) = s.create(&model).await;
    post_text(&s, &a, &ta, &data[..40]).await;
    post_text(&s, &b, &tb, &data[..40]).await;
    let before = state_text(&s, &a, &ta).await;
    let (status, view) = put_model(&s, &a, &ta, &model, "").await;
    assert_eq!(status, 200, "{view}");
    assert_eq!(view["model"], model);
    assert_eq!(state_text(&s, &a, &ta).await, before);
    let changed = post_text(&s, &a, &ta, &data[40..]).await;
    let uninterrupted = post_text(&s, &b, &tb, &data[40..]).await;
    assert_eq!(changed, uninterrupted);
    s.stop().await;
}

/// Another d, q and r: the estimates are the replay of the state taken
/// right after the change, and not those of the unchanged model.
async fn check_new_model(
    model: serde_json::Value,
    new: serde_json::Value,
    data: &[sved::wire::Sample],
) {
    let s = start(config()).await;
    let (a, ta) = s.create(&model).await;
    let (b, tb) = s.create(&model).await;
    let half = data.len() / 2;
    post_text(&s, &a, &ta, &data[..half]).await;
    post_text(&s, &b, &tb, &data[..half]).await;
    let (status, view) = put_model(&s, &a, &ta, &new, "").await;
    assert_eq!(status, 200, "{view}");
    assert_eq!(view["model"], new);
    let export = state_text(&s, &a, &ta).await;
    let parsed: serde_json::Value = serde_json::from_str(&export).unwrap();
    assert_eq!(parsed["model"], new);
    let changed = post_text(&s, &a, &ta, &data[half..]).await;
    assert_eq!(changed, replay_state_text(&export, &data[half..]));
    let unchanged = post_text(&s, &b, &tb, &data[half..]).await;
    assert_ne!(changed, unchanged, "the new model made no difference");
    let r = s.http.get(s.url("/metrics")).send().await.unwrap();
    let text = r.text().await.unwrap();
    assert!(text.contains("\nsved_model_changes_total 1\n"), "{text}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_linear_model_with_another_d_q_r_continues_as_replay_of_its_state() {
    let model = linear_model();
    let mut new = model.clone();
    new["d"] = json!(2.5);
    new["q"] = json!([[3.0]]);
    new["r"] = json!([[0.25]]);
    check_new_model(model, new, &linear_samples(60)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_identifying_hts_model_with_another_d_and_r_keeps_its_filters() {
    let model = hts_model();
    let mut new = model.clone();
    new["d"] = json!(3.0);
    new["r"] = json!([[2000.0, 0.0], [0.0, 50.0]]);
    check_new_model(model, new, &samples(60, 9)).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dimension_change_is_refused_unless_reset() {
    let s = start(config()).await;
    let model = linear_model();
    let (id, token) = s.create(&model).await;
    let data = linear_samples(60);
    post_text(&s, &id, &token, &data[..30]).await;
    let before = state_text(&s, &id, &token).await;
    let three = json!({"kind": "linear",
        "a": [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, -1.0, -1.0]],
        "b1": [[0.0], [0.0], [1.0]], "c": [[1.0, 0.0, 0.0]], "q": [[1.0]], "r": [[1.0]],
        "p0": [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], "x0": [0.0, 0.0, 0.0]});
    for refused in [three.clone(), crate::support::hts_model()] {
        let (status, e) = put_model(&s, &id, &token, &refused, "").await;
        assert_eq!((status, code(&e)), (409, "incompatible_model"), "{e}");
        let msg = e["error"]["message"].as_str().unwrap();
        assert!(msg.contains("?reset=true"), "{msg}");
    }
    assert_eq!(
        state_text(&s, &id, &token).await,
        before,
        "a refused change changed it"
    );
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["model"], model);
    let (status, view) = put_model(&s, &id, &token, &three, "?reset=true").await;
    assert_eq!(status, 200, "{view}");
    assert_eq!(view["model"], three);
    assert_eq!(view["last_t"], json!(data[29].t));
    let mut restarted = three.clone();
    restarted["t0"] = json!(data[29].t);
    assert_eq!(view["latest"], initial_estimate(&restarted));
    let after = post_text(&s, &id, &token, &data[30..]).await;
    assert_eq!(after, replay_text(&restarted, &data[30..]));
    s.stop().await;
}

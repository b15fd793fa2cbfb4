//! A reset restarts the estimator as a fresh one of the model restarted at
//! the reset's set would be: its estimates equal a replay of that model.

use serde_json::{Value, json};
use sved::wire::Control;

use super::*;
use crate::support::{
    config, hts_model, linear_model, linear_samples, parametric_model, samples, start,
};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_linear_reset_with_x0_and_p0_continues_as_the_restarted_model() {
    let s = start(config()).await;
    let model = linear_model();
    let (id, token) = s.create(&model).await;
    let data = linear_samples(60);
    post_text(&s, &id, &token, &data[..30]).await;
    let body = json!({"t": 0.305, "x0": [0.1, -0.2], "p0": [[2.0, 0.1], [0.1, 1.0]]});
    let (status, e) = reset(&s, &id, &token, Some(&body)).await;
    assert_eq!(status, 200, "{e}");
    let mut restarted = model.clone();
    restarted["x0"] = body["x0"].clone();
    restarted["p0"] = body["p0"].clone();
    restarted["t0"] = json!(0.305);
    assert_eq!(e, initial_estimate(&restarted));
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["last_t"], json!(0.305));
    assert_eq!(view["latest"], e);
    assert_eq!(view["samples"], 30, "a reset is not a sample");
    let after = post_text(&s, &id, &token, &data[30..]).await;
    assert_eq!(after, replay_text(&restarted, &data[30..]));
    // Later samples may not be before the reset's t.
    let (status, _) = s.post_samples(&id, &token, &data[29..30]).await;
    assert_eq!(status, 409);
    // An empty body: the model's initial set at last_t.
    let (status, e) = reset(&s, &id, &token, None).await;
    assert_eq!(status, 200, "{e}");
    let mut initial = model.clone();
    initial["t0"] = json!(data[59].t);
    assert_eq!(e, initial_estimate(&initial));
    let (status, e2) = reset(&s, &id, &token, Some(&json!({}))).await;
    assert_eq!((status, &e2), (200, &e));
    s.stop().await;
}

/// The probabilities of `n` grid points: (i + 1) / sum, unequal.
fn unequal(n: usize) -> Vec<f64> {
    let total = (n * (n + 1) / 2) as f64;
    (0..n).map(|i| (i + 1) as f64 / total).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_hts_reset_with_probabilities_continues_as_a_replay_with_that_prior() {
    let s = start(config()).await;
    let model = hts_model();
    let (id, token) = s.create(&model).await;
    let mut data = samples(80, 5);
    // The control held over the reset is the plant's; zero, as a replay starts.
    data[39].u = Some(Control(vec![0.0]));
    post_text(&s, &id, &token, &data[..40]).await;
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    let n = view["latest"]["identification"]["probabilities"]
        .as_array()
        .expect("identification")
        .len();
    let probabilities = unequal(n);
    let body = json!({"x0": [0.05, 0.0], "p0_inv": [[4.0, 0.0], [0.0, 2.0]],
                      "probabilities": probabilities});
    let (status, e) = reset(&s, &id, &token, Some(&body)).await;
    assert_eq!(status, 200, "{e}");
    let mut restarted = model.clone();
    restarted["x0"] = body["x0"].clone();
    restarted["p0_inv"] = body["p0_inv"].clone();
    restarted["t0"] = json!(data[39].t);
    restarted["identification"]["prior"] = json!(probabilities);
    assert_eq!(e, initial_estimate(&restarted));
    assert_eq!(e["identification"]["probabilities"], json!(probabilities));
    let after = post_text(&s, &id, &token, &data[40..]).await;
    assert_eq!(after, replay_text(&restarted, &data[40..]));
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_parametric_reset_with_probabilities_continues_as_a_replay_with_that_prior() {
    let s = start(config()).await;
    let model = parametric_model();
    let (id, token) = s.create(&model).await;
    // No sample sets a control: the held one is zero throughout.
    let data = linear_samples(80);
    post_text(&s, &id, &token, &data[..50]).await;
    let points = model["parameter"]["grid"].as_array().unwrap().len();
    let probabilities = unequal(points);
    let t = data[49].t + 0.002;
    let body = json!({"t": t, "probabilities": probabilities});
    let (status, e) = reset(&s, &id, &token, Some(&body)).await;
    assert_eq!(status, 200, "{e}");
    let mut restarted = model.clone();
    restarted["t0"] = json!(t);
    restarted["identification"]["prior"] = json!(probabilities);
    assert_eq!(e, initial_estimate(&restarted));
    let after = post_text(&s, &id, &token, &data[50..]).await;
    assert_eq!(after, replay_text(&restarted, &data[50..]));
    // The metrics count it.
    let r = s.http.get(s.url("/metrics")).send().await.unwrap();
    let text = r.text().await.unwrap();
    assert!(text.contains("\nsved_resets_total 1\n"), "{text}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_reset_before_any_sample_restarts_at_t0_and_a_simulation_is_reset_at_its_time() {
    let s = start(config()).await;
    let (id, token) = s.create(&linear_model()).await;
    let (status, e) = reset(&s, &id, &token, None).await;
    assert_eq!(status, 200, "{e}");
    assert_eq!(e, initial_estimate(&linear_model()));
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["last_t"], json!(0.0));
    // A simulation: its estimator restarts at its last sample; no t of its own.
    let r = s
        .http
        .post(s.url("/v1/simulations"))
        .json(&json!({"mass": 70, "duration": 30, "speed": 1}))
        .send()
        .await
        .unwrap();
    let sim: Value = r.json().await.unwrap();
    let (sid, stoken) = (sim["id"].as_str().unwrap(), sim["token"].as_str().unwrap());
    let (status, e) = reset(&s, sid, stoken, Some(&json!({"t": 1000.0}))).await;
    assert_eq!(status, 422, "{e}");
    assert_eq!(crate::support::code(&e), "invalid_reset");
    assert!(
        e["error"]["message"].as_str().unwrap().contains("t:"),
        "{e}"
    );
    let (status, e) = reset(&s, sid, stoken, Some(&json!({"x0": [0.01, 0.0]}))).await;
    assert_eq!(status, 200, "{e}");
    assert!(
        e.get("truth").is_none(),
        "a reset's estimate has no truth: {e}"
    );
    assert_eq!(e["centre"], json!([0.01, 0.0]));
    tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    let (_, view) = s.get_json(&format!("/v1/sessions/{sid}")).await;
    assert_eq!(view["status"], "running", "the simulator goes on: {view}");
    s.stop().await;
}

//! Late and out-of-order samples: a session with a `reorder_window` puts a
//! late sample in its place and revises the later estimates; whatever the
//! order within the window, its final estimates are `sved replay` of the
//! samples sorted by time, and so after kill -9 and restore; before the
//! window a sample is still `stale_sample` and changes nothing.

use proptest::prelude::*;
use rand::{Rng, SeedableRng};
use serde_json::{Value, json};

use super::*;
use crate::durability::Sved;
use crate::support::{Server, code, config, hts_model, next_json, samples, start};

/// A session of the HTS with identification and a reorder window.
async fn create(api: &Api, window: f64) -> (String, String) {
    api.create_with(&json!({"model": hts_model(), "reorder_window": window}))
        .await
}

/// The samples in an order of arrival: each one delayed by up to `late`
/// seconds (uniformly), the order that of their arrival times.
fn arrival_order(data: &[Sample], late: f64, seed: u64) -> Vec<Sample> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let mut keyed: Vec<(f64, Sample)> = data
        .iter()
        .map(|s| (s.t + rng.random_range(0.0..late), s.clone()))
        .collect();
    keyed.sort_by(|a, b| a.0.total_cmp(&b.0));
    keyed.into_iter().map(|(_, s)| s).collect()
}

/// A server whose history holds every estimate and revision of a test.
async fn roomy() -> Server {
    let mut c = config();
    c.history = 200_000;
    c.max_history_bytes = 1 << 30;
    start(c).await
}

/// Posts `arrived` in batches of `batch`: every answer, in arrival order.
async fn post_all(
    api: &Api,
    id: &str,
    token: &str,
    arrived: &[Sample],
    batch: usize,
) -> Vec<Value> {
    let mut answers = Vec::new();
    for chunk in arrived.chunks(batch) {
        let (status, e) = api.post_samples(id, token, chunk).await;
        assert_eq!(status, 200, "{e}");
        answers.extend(e.as_array().unwrap().clone());
    }
    answers
}

#[tokio::test]
async fn samples_out_of_order_within_the_window_end_as_the_sorted_replay() {
    let s = roomy().await;
    let model = hts_model();
    let data = samples(300, 11);
    let arrived = arrival_order(&data, 0.4, 1);
    assert_ne!(arrived, data, "some samples come late");
    let (id, token) = create(&s, 0.5).await;
    let mut ws = s.ws(&format!("/v1/sessions/{id}/subscribe")).await;
    let answers = post_all(&s, &id, &token, &arrived, 1).await;
    let (_, held) = estimates(&s, &id, &token, "since_seq=0").await;
    let held = held.as_array().unwrap().clone();
    assert!(
        held.len() > data.len(),
        "late samples revised later estimates"
    );
    assert_eq!(
        seqs(&Value::Array(held.clone())),
        (1..=held.len() as u64).collect::<Vec<_>>()
    );
    assert_eq!(finals(&held), sorted_replay(&model, &data));
    // Each answer is its sample's own estimate, as the history has it.
    for a in &answers {
        let seq = a["seq"].as_u64().unwrap() as usize;
        assert_eq!(a, &held[seq - 1]);
        assert!(a.get("revises").is_none());
    }
    // Subscribers got the revisions too, in the same order.
    for e in &held {
        assert_eq!(&next_json(&mut ws).await, e);
    }
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["samples"], 300);
    assert_eq!(view["last_t"], json!(data[299].t));
    assert_eq!(view["seq"], json!(held.len()));
    assert_eq!(bare(&view["latest"]), sorted_replay(&model, &data)[299]);
    s.stop().await;
}

#[tokio::test]
async fn batches_with_late_samples_inside_them_end_as_the_sorted_replay() {
    let s = roomy().await;
    let model = hts_model();
    let data = samples(200, 12);
    let arrived = arrival_order(&data, 0.25, 2);
    let (id, token) = create(&s, 0.3).await;
    post_all(&s, &id, &token, &arrived, 7).await;
    let (_, held) = estimates(&s, &id, &token, "since_seq=0").await;
    assert_eq!(
        finals(held.as_array().unwrap()),
        sorted_replay(&model, &data)
    );
    s.stop().await;
}

#[tokio::test]
async fn before_the_window_a_sample_is_stale_and_changes_nothing() {
    let s = roomy().await;
    let data = samples(100, 13);
    let (id, token) = create(&s, 0.2).await;
    post_all(&s, &id, &token, &data, 10).await;
    let state = |s: &Server| {
        let (api, id, token) = (Api::clone(s), id.clone(), token.clone());
        async move {
            let r = api
                .http
                .get(api.url(&format!("/v1/sessions/{id}/state")))
                .bearer_auth(&token)
                .send()
                .await
                .unwrap();
            r.text().await.unwrap()
        }
    };
    let before = state(&s).await;
    let (_, view_before) = s.get_json(&format!("/v1/sessions/{id}")).await;
    // 0.99 s: 0.21 s before the last (1.0 s), past the 0.2 s window.
    let mut old = data[98].clone();
    old.t = data[99].t - 0.21;
    let (status, e) = s.post_samples(&id, &token, &[old]).await;
    assert_eq!((status, code(&e)), (409, "stale_sample"), "{e}");
    let message = e["error"]["message"].as_str().unwrap();
    assert!(message.contains("reorder_window"), "{message}");
    // A batch with a good sample first and a stale one is refused whole.
    let mut late_ok = data[99].clone();
    late_ok.t = data[99].t - 0.05;
    let mut stale = late_ok.clone();
    stale.t = data[99].t - 0.5;
    let (status, e) = s.post_samples(&id, &token, &[late_ok, stale]).await;
    assert_eq!((status, code(&e)), (409, "stale_sample"), "{e}");
    assert!(
        e["error"]["message"]
            .as_str()
            .unwrap()
            .starts_with("sample 1"),
        "{e}"
    );
    assert_eq!(state(&s).await, before);
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["seq"], view_before["seq"]);
    assert_eq!(view["samples"], 100);
    // Without a window (the default) any earlier sample is stale.
    let (plain, tp) = s.create(&hts_model()).await;
    post_all(&s, &plain, &tp, &data[..10], 10).await;
    let (status, e) = s.post_samples(&plain, &tp, &data[5..6]).await;
    assert_eq!((status, code(&e)), (409, "stale_sample"), "{e}");
    s.stop().await;
}

#[tokio::test]
async fn a_reset_lets_go_of_what_came_before_it() {
    let s = roomy().await;
    let data = samples(50, 14);
    let (id, token) = create(&s, 1.0).await;
    post_all(&s, &id, &token, &data[..40], 40).await;
    let r = s
        .http
        .post(s.url(&format!("/v1/sessions/{id}/reset")))
        .bearer_auth(&token)
        .json(&json!({}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status().as_u16(), 200);
    let (status, e) = s.post_samples(&id, &token, &data[30..31]).await;
    assert_eq!((status, code(&e)), (409, "stale_sample"), "{e}");
    let (status, _) = s.post_samples(&id, &token, &data[40..]).await;
    assert_eq!(status, 200);
    s.stop().await;
}

#[tokio::test]
async fn a_reorder_window_is_checked_at_creation() {
    let s = start(config()).await;
    for bad in [json!(-1.0), json!(1e9), json!("1")] {
        let r = s
            .http
            .post(s.url("/v1/sessions"))
            .json(&json!({"model": hts_model(), "reorder_window": bad}))
            .send()
            .await
            .unwrap();
        let status = r.status().as_u16();
        let body: Value = r.json().await.unwrap();
        assert!(status == 400 || status == 422, "{bad}: {status} {body}");
        assert!(
            body["error"]["message"]
                .as_str()
                .unwrap()
                .contains("reorder_window"),
            "{body}"
        );
    }
    let (id, _) = create(&s, 0.5).await;
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["reorder_window"], 0.5);
    s.stop().await;
}

#[tokio::test]
async fn a_durable_session_with_late_samples_restores_to_the_same_state() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut server = Sved::start(
        dir.path(),
        &["--snapshot-every", "45", "--history", "100000"],
    )
    .await;
    let model = hts_model();
    let data = samples(260, 15);
    let arrived = arrival_order(&data, 0.3, 3);
    let (id, token) = server
        .create_with(&json!({"model": model, "reorder_window": 0.4}))
        .await;
    let (twin, ttwin) = server
        .create_with(&json!({"model": model, "reorder_window": 0.4}))
        .await;
    post_all(&server, &id, &token, &arrived[..170], 3).await;
    server.restart_after_kill().await;
    // An uninterrupted twin fed the same: the same state.
    post_all(&server, &twin, &ttwin, &arrived[..170], 3).await;
    let state = |id: &str, token: &str| {
        let (api, path, token) = (
            Api::clone(&server),
            format!("/v1/sessions/{id}/state"),
            token.to_string(),
        );
        async move {
            let r = api
                .http
                .get(api.url(&path))
                .bearer_auth(&token)
                .send()
                .await
                .unwrap();
            r.text().await.unwrap()
        }
    };
    assert_eq!(state(&id, &token).await, state(&twin, &ttwin).await);
    post_all(&server, &id, &token, &arrived[170..], 4).await;
    post_all(&server, &twin, &ttwin, &arrived[170..], 4).await;
    let (_, held) = estimates(&server, &id, &token, "since_seq=0").await;
    let (_, twin_held) = estimates(&server, &twin, &ttwin, "since_seq=0").await;
    assert_eq!(
        held, twin_held,
        "seqs and revisions as if never interrupted"
    );
    assert_eq!(
        finals(held.as_array().unwrap()),
        sorted_replay(&model, &data)
    );
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 6, ..ProptestConfig::default() })]

    #[test]
    fn any_order_within_the_window_ends_as_the_sorted_replay(
        seed in 0u64..1000,
        late in 0.02f64..0.3,
        batch in 1usize..6,
    ) {
        let rt = tokio::runtime::Runtime::new().unwrap();
        rt.block_on(async {
            let s = roomy().await;
            let model = hts_model();
            let data = samples(120, seed);
            let arrived = arrival_order(&data, late, seed);
            let (id, token) = create(&s, 0.3).await;
            post_all(&s, &id, &token, &arrived, batch).await;
            let (_, held) = estimates(&s, &id, &token, "since_seq=0").await;
            assert_eq!(finals(held.as_array().unwrap()), sorted_replay(&model, &data));
            s.stop().await;
        });
    }
}

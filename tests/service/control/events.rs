//! Subscribers get a reset and a model change as event frames, in order
//! with the estimates.

use serde_json::{Value, json};

use super::*;
use crate::support::{config, linear_model, linear_samples, next_json, start, without_seq};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn subscribers_get_reset_and_model_events_in_order() {
    let s = start(config()).await;
    let model = linear_model();
    let (id, token) = s.create(&model).await;
    let mut ws = s.ws(&format!("/v1/sessions/{id}/subscribe")).await;
    let data = linear_samples(9);
    let first: Value = serde_json::from_str(&post_text(&s, &id, &token, &data[..3]).await).unwrap();
    let (status, reset_estimate) = reset(&s, &id, &token, Some(&json!({"x0": [0.3, 0.0]}))).await;
    assert_eq!(status, 200);
    let second: Value =
        serde_json::from_str(&post_text(&s, &id, &token, &data[3..6]).await).unwrap();
    let mut new = model.clone();
    new["d"] = json!(4.0);
    let (status, view) = put_model(&s, &id, &token, &new, "").await;
    assert_eq!(status, 200, "{view}");
    let (status, view2) = put_model(&s, &id, &token, &new, "?reset=true").await;
    assert_eq!(status, 200, "{view2}");
    let third: Value = serde_json::from_str(&post_text(&s, &id, &token, &data[6..]).await).unwrap();
    let mut frames = Vec::new();
    for _ in 0..12 {
        frames.push(next_json(&mut ws).await);
    }
    let t2 = json!(data[2].t);
    let t5 = json!(data[5].t);
    let expected = [
        first[0].clone(),
        first[1].clone(),
        first[2].clone(),
        json!({"event": "reset", "t": t2, "estimate": reset_estimate}),
        second[0].clone(),
        second[1].clone(),
        second[2].clone(),
        json!({"event": "model", "t": t5, "reset": false, "estimate": view["latest"]}),
        json!({"event": "model", "t": t5, "reset": true, "estimate": view2["latest"]}),
        third[0].clone(),
        third[1].clone(),
        third[2].clone(),
    ];
    for (i, (got, want)) in frames.iter().zip(&expected).enumerate() {
        // The estimates are numbered; the references, posted, are not.
        assert_eq!(
            without_seq(got.clone()),
            without_seq(want.clone()),
            "frame {i}"
        );
    }
    s.stop().await;
}

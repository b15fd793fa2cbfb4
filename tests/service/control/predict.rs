//! A prediction changes nothing, and is the estimate a copy of the session
//! gives for a sample `{t}` without a measurement.

use serde_json::{Value, json};
use sved::wire::Sample;

use super::*;
use crate::support::{config, hts_model, samples, start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_prediction_changes_nothing_and_is_a_copy_stepped_without_y() {
    let s = start(config()).await;
    let model = hts_model();
    let data = samples(60, 4);
    let (a, ta) = s.create(&model).await;
    let (b, tb) = s.create(&model).await;
    post_text(&s, &a, &ta, &data[..30]).await;
    post_text(&s, &b, &tb, &data[..30]).await;
    let export = state_text(&s, &a, &ta).await;
    let t = data[30].t + 0.0125;
    let (status, p) = predict(&s, &a, &ta, &t.to_string()).await;
    assert_eq!(status, 200, "{p}");
    assert_eq!(p["t"], json!(t));
    // As often as asked, the same; at last_t too.
    assert_eq!(predict(&s, &a, &ta, &t.to_string()).await.1, p);
    let (status, _) = predict(&s, &a, &ta, &data[29].t.to_string()).await;
    assert_eq!(status, 200);
    assert_eq!(
        state_text(&s, &a, &ta).await,
        export,
        "a prediction changed the state"
    );
    let (_, view) = s.get_json(&format!("/v1/sessions/{a}")).await;
    assert_eq!(
        (view["samples"].clone(), view["last_t"].clone()),
        (json!(30), json!(data[29].t))
    );
    // A copy of the session, stepped with {t} and no y, gives the prediction.
    let body: Value = serde_json::from_str(&export).unwrap();
    let (c, tc) = s.create_with(&body).await;
    let bare = [Sample {
        t,
        y: None,
        u: None,
        sensor: None,
    }];
    let stepped: Value = serde_json::from_str(&post_text(&s, &c, &tc, &bare).await).unwrap();
    assert_eq!(stepped[0], p);
    // The session goes on as one that was never asked.
    let asked = post_text(&s, &a, &ta, &data[30..]).await;
    let never = post_text(&s, &b, &tb, &data[30..]).await;
    assert_eq!(asked, never);
    s.stop().await;
}

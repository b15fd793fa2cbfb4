//! Named sensors, the outlier gate and diagnostics through the service:
//! estimates over HTTP equal `sved replay`'s of the same samples, a sample
//! of an unknown sensor refuses its batch whole, gated samples are counted
//! in /metrics.

use serde_json::{Value, json};
use sved::wire::{Control, Sample};

use crate::support::{code, config, replay, start};

/// A two-state model with a position sensor (the default) and a named
/// speed sensor, gated at half the budget.
fn model() -> Value {
    json!({"kind": "linear", "a": [[0.0, 1.0], [-4.0, -0.4]], "b1": [[0.0], [1.0]],
           "b2": [[0.0], [1.0]], "c": [[1.0, 0.0]], "q": [[2.0]], "r": [[3.0]],
           "p0": [[1.0, 0.0], [0.0, 1.0]], "x0": [0.2, 0.0], "d": 2.0,
           "gate": {"budget_share": 0.5},
           "sensors": [{"name": "speed", "c": [[0.0, 1.0]], "r": [[0.5]]}]})
}

/// Position samples every 0.02 s, speed every 0.05 s, one outlier.
fn samples() -> Vec<Sample> {
    let mut out = Vec::new();
    for k in 1..=200 {
        let t = 0.01 * k as f64;
        let u = Some(Control(vec![0.1 * t.sin()]));
        if k % 2 == 0 {
            let outlier = if k == 120 { 40.0 } else { 0.0 };
            out.push(Sample {
                t,
                y: Some(vec![Some((2.0 * t).cos() * 0.2 + outlier)]),
                u: u.clone(),
                sensor: None,
            });
        }
        if k % 5 == 0 {
            out.push(Sample {
                t,
                y: Some(vec![Some(-(2.0 * t).sin() * 0.4)]),
                u,
                sensor: Some("speed".into()),
            });
        }
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sensors_gate_and_diagnostics_over_http_equal_replay() {
    let s = start(config()).await;
    let (id, token) = s
        .create_with(&json!({"model": model(), "diagnostics": true}))
        .await;
    let data = samples();
    let (status, body) = s.post_samples(&id, &token, &data).await;
    assert_eq!(status, 200, "{body}");
    let got = body.as_array().expect("estimates");
    assert_eq!(got.len(), data.len());
    // sved replay has no diagnostics: compare everything else.
    let reference = replay(&model(), &data);
    for (i, (g, r)) in got.iter().zip(&reference).enumerate() {
        let mut g = g.clone();
        let d = g
            .as_object_mut()
            .unwrap()
            .remove("diagnostics")
            .expect("diagnostics");
        assert_eq!(&g, r, "estimate {i}");
        let share = &d["budget_share"];
        assert!(share.is_null() || share.as_f64().unwrap() >= 0.0, "{d}");
        assert_eq!(d["innovation"].as_array().unwrap().len(), 2, "{d}");
    }
    let gated: Vec<usize> = (0..got.len())
        .filter(|i| got[*i]["gated"] == true)
        .collect();
    let outlier = data
        .iter()
        .position(|s| s.y.as_ref().unwrap()[0].unwrap() > 10.0)
        .unwrap();
    assert_eq!(gated, [outlier], "only the outlier is gated");
    let r = s.http.get(s.url("/metrics")).send().await.unwrap();
    let metrics = r.text().await.unwrap();
    assert!(
        metrics.contains("\nsved_samples_gated_total 1\n"),
        "{metrics}"
    );
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sample_of_an_unknown_sensor_refuses_its_batch() {
    let s = start(config()).await;
    let (id, token) = s.create(&model()).await;
    let mut data = samples()[..10].to_vec();
    data[6].sensor = Some("sped".into());
    let (status, body) = s.post_samples(&id, &token, &data).await;
    assert_eq!((status, code(&body)), (422, "invalid_sample"), "{body}");
    let message = body["error"]["message"].as_str().unwrap();
    assert!(
        message.contains("sample 6") && message.contains("no sensor \"sped\""),
        "{message}"
    );
    let (_, view) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["samples"], 0, "nothing applied");
    data[6].sensor = Some("speed".into());
    data[6].y = Some(vec![Some(1.0), Some(2.0)]);
    let (status, body) = s.post_samples(&id, &token, &data).await;
    assert_eq!(status, 422, "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("sensor \"speed\" has 1 outputs")
    );
    s.stop().await;
}

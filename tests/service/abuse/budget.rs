//! The work budget: a batch of long gaps is refused before it holds a
//! worker for long, /healthz answers while worst-case requests run, a model
//! too costly for the budget is refused.

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::support::{code, linear_model, linear_samples, start};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_batch_of_long_gaps_is_refused_before_it_holds_a_worker_for_long() {
    let s = start(crate::support::config()).await;
    let (id, token) = s.create(&linear_model()).await;
    let (st, _) = s.post_samples(&id, &token, &linear_samples(2)).await;
    assert_eq!(st, 200);
    // Gaps of 1,900 s: about 190,000 RK4 steps each (max step 10 ms), under
    // the per-interval limit; eight of them are over the batch's budget.
    let mut far = linear_samples(8);
    for (k, s) in far.iter_mut().enumerate() {
        s.t = 1_900.0 * (k + 1) as f64;
    }
    let started = Instant::now();
    let (st, body) = s.post_samples(&id, &token, &far).await;
    let took = started.elapsed();
    assert_eq!((st, code(&body)), (422, "invalid_sample"), "{body}");
    let msg = body["error"]["message"].as_str().unwrap();
    assert!(
        msg.contains("per-request budget") && msg.contains("smaller batches"),
        "{msg}"
    );
    println!("a refused batch of long gaps took {took:?}");
    // Nothing of it was applied; one by one the same samples go in.
    let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(v["samples"], 2, "{v}");
    for chunk in far.chunks(1) {
        let (st, body) = s.post_samples(&id, &token, chunk).await;
        assert_eq!(st, 200, "{body}");
    }
    let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(v["samples"], 10, "{v}");
}

/// A 32-state model whose integrator takes microsecond steps: the costliest
/// sample a client can ask for (before the budget, one such request held a
/// worker for 14-24 s and two kept `/healthz` waiting 12-31 s).
pub(super) fn stiff_model(n: usize) -> serde_json::Value {
    let eye = |v: f64| -> Vec<Vec<f64>> {
        (0..n)
            .map(|i| (0..n).map(|j| if i == j { v } else { 0.0 }).collect())
            .collect()
    };
    let mut a = eye(-1.0);
    for i in 0..n - 1 {
        a[i][i + 1] = 1.0;
    }
    json!({"kind": "linear", "a": a, "b1": eye(1.0), "k": [vec![0.1; n]], "c": [vec![1.0; n]],
           "q": eye(1.0), "r": [[1.0]], "p0": eye(1.0), "x0": vec![0.0; n],
           "integrator": {"max_step": 1e-6}})
}

/// Two clients sending the costliest batches they can (a 32-state model
/// with microsecond steps) in a loop for 3 s: each request is refused or
/// answered within a fraction of a second, and `/healthz` on another
/// connection answers within 100 ms throughout (the heavy batches run on
/// the blocking pool, not on the runtime's workers).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn healthz_answers_while_two_worst_case_requests_run() {
    let s = start(crate::support::config()).await;
    let mut clients = Vec::new();
    for _ in 0..2 {
        let (id, token) = s.create(&stiff_model(32)).await;
        let (http, base) = (s.http.clone(), s.base.clone());
        clients.push(tokio::spawn(async move {
            let deadline = Instant::now() + Duration::from_secs(3);
            let (mut longest, mut requests, mut t) = (Duration::ZERO, 0, 0.0);
            while Instant::now() < deadline {
                // Intervals of 0.9 ms: 900 RK4 steps each, as many as fit in the budget.
                let batch: Vec<Value> = (0..50)
                    .map(|_| {
                        t += 9e-4;
                        json!({"t": t, "y": [0.1]})
                    })
                    .collect();
                let started = Instant::now();
                let r = http
                    .post(format!("{base}/v1/sessions/{id}/samples"))
                    .bearer_auth(&token)
                    .json(&batch)
                    .send()
                    .await
                    .expect("post");
                let status = r.status().as_u16();
                let _ = r.bytes().await;
                longest = longest.max(started.elapsed());
                requests += 1;
                assert!(status == 200 || status == 422, "status {status}");
            }
            (longest, requests)
        }));
    }
    let probe = reqwest::Client::new();
    let deadline = Instant::now() + Duration::from_secs(3);
    let mut worst = Duration::ZERO;
    let mut probes = 0;
    while Instant::now() < deadline {
        let started = Instant::now();
        let r = probe.get(s.url("/healthz")).send().await.expect("healthz");
        assert_eq!(r.status(), 200);
        worst = worst.max(started.elapsed());
        probes += 1;
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut longest = Duration::ZERO;
    for c in clients {
        let (l, n) = c.await.unwrap();
        assert!(n >= 2, "a client got only {n} requests through in 3 s");
        longest = longest.max(l);
    }
    println!(
        "worst-case requests: the longest took {longest:?}; /healthz: worst {worst:?} over {probes} probes"
    );
    assert!(
        worst < Duration::from_millis(100),
        "/healthz took {worst:?}"
    );
    assert!(
        longest < Duration::from_millis(1_500),
        "a request held the server {longest:?}"
    );
}

/// A model one sample of which would cost more than the budget (a bank of
/// 256 filters on 32 states) is refused at creation, naming the budget.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_model_too_costly_for_the_budget_is_refused() {
    let s = start(crate::support::config()).await;
    let n = 32;
    let eye = |v: f64| -> Vec<Vec<f64>> {
        (0..n)
            .map(|i| (0..n).map(|j| if i == j { v } else { 0.0 }).collect())
            .collect()
    };
    let mut term = eye(0.0);
    term[n - 1][0] = 1.0;
    let grid: Vec<f64> = (0..256).map(|i| i as f64).collect();
    let model = json!({"kind": "parametric", "parameter": {"grid": grid.clone()}, "a": eye(-1.0),
        "a_terms": [{"matrix": term, "values": grid}], "b1": eye(1.0), "c": [vec![1.0; n]],
        "q": eye(1.0), "r": [[1.0]], "p0": eye(1.0), "x0": vec![0.0; n],
        "identification": {"process_noise": eye(1e-4), "measurement_noise": [[1.0]]}});
    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&json!({"model": model}))
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    let body: Value = r.json().await.unwrap();
    assert_eq!((status, code(&body)), (422, "invalid_model"), "{body}");
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("per-request budget"),
        "{body}"
    );
}

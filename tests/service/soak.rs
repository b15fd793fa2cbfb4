//! A bounded soak on the real binary: sessions created, streamed (producer
//! and subscriber WebSockets, and an HTTP batch) and deleted in a loop for
//! SVED_SOAK_SECS seconds (default 20). At the end no session, socket or
//! task is left and the resident memory is back near its baseline. The
//! figures are printed (`--nocapture`); only generous bounds are asserted.

use std::time::{Duration, Instant};

use crate::support::{ServerProcess, get_json, hts_model, next_json, samples, send_text};
use serde_json::{Value, json};

fn soak_secs() -> f64 {
    std::env::var("SVED_SOAK_SECS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(20.0)
}

/// A gauge of the Prometheus text.
fn gauge(metrics: &str, name: &str) -> f64 {
    metrics
        .lines()
        .find_map(|l| l.strip_prefix(name)?.trim().parse().ok())
        .unwrap_or_else(|| panic!("no {name} in the metrics"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn soak_sessions_come_and_go_without_leaks() {
    let server = ServerProcess::start(&[]);
    let (http, url) = (&server.http, |p: &str| server.url(p));
    let ws = |p: String| {
        let u = server.ws_url(&p);
        async move {
            tokio_tungstenite::connect_async(u)
                .await
                .expect("websocket")
                .0
        }
    };
    let data = samples(300, 9);
    let model = hts_model();
    let secs = soak_secs();
    let start = Instant::now();
    let mut rounds = 0u64;
    let mut baseline = None;
    let mut peak = 0u64;
    while start.elapsed().as_secs_f64() < secs || rounds < 4 {
        let r = http
            .post(url("/v1/sessions"))
            .json(&json!({"model": model, "label": format!("soak {rounds}")}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        let v: Value = r.json().await.unwrap();
        let id = v["id"].as_str().unwrap().to_string();
        let token = v["token"].as_str().unwrap().to_string();
        let mut sub = ws(format!("/v1/sessions/{id}/subscribe")).await;
        let mut prod = ws(format!("/v1/sessions/{id}/stream?token={token}")).await;
        for c in data[..200].chunks(50) {
            send_text(&mut prod, serde_json::to_string(c).unwrap()).await;
            assert_eq!(
                next_json(&mut prod).await.as_array().map(Vec::len),
                Some(50)
            );
        }
        let r = http
            .post(url(&format!("/v1/sessions/{id}/samples")))
            .bearer_auth(&token)
            .json(&data[200..])
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        for x in &data {
            assert_eq!(next_json(&mut sub).await["t"], x.t);
        }
        prod.close(None).await.unwrap();
        // Half the subscribers leave by themselves, half are closed by the delete.
        if rounds.is_multiple_of(2) {
            sub.close(None).await.unwrap();
        }
        let r = http
            .delete(url(&format!("/v1/sessions/{id}")))
            .bearer_auth(&token)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 204);
        drop(sub);
        rounds += 1;
        let rss = server.rss_kib();
        peak = peak.max(rss);
        if rounds == 3 {
            // After warm-up: allocator pools and lazily built state exist.
            baseline = Some(rss);
        }
    }
    let baseline = baseline.expect("warm-up done");

    // Everything ends: sessions, sockets, tasks.
    let deadline = Instant::now() + Duration::from_secs(30);
    let (h, metrics) = loop {
        let (_, h) = get_json(http, &url("/healthz")).await;
        let m = http
            .get(url("/metrics"))
            .send()
            .await
            .unwrap()
            .text()
            .await
            .unwrap();
        let open = gauge(&m, "sved_websocket_connections{role=\"producer\"}")
            + gauge(&m, "sved_websocket_connections{role=\"subscriber\"}");
        if h["tasks"] == 0 && h["sessions"] == 0 && open == 0.0 {
            break (h, m);
        }
        assert!(Instant::now() < deadline, "left over: {h}\n{m}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let (_, list) = get_json(http, &url("/v1/sessions")).await;
    assert_eq!(list, json!([]));
    assert_eq!(gauge(&metrics, "sved_sessions{kind=\"estimator\"}"), 0.0);
    assert_eq!(h["status"], "ok");
    tokio::time::sleep(Duration::from_millis(500)).await;
    let end = server.rss_kib();
    println!(
        "soak: {rounds} rounds in {:.1} s (each: 1 HTS session with identification, 300 samples \
         over a producer WebSocket and HTTP, 1 subscriber, deleted); VmRSS after warm-up \
         {baseline} KiB, peak {peak} KiB, end {end} KiB ({:+} KiB); tasks 0, sessions 0, sockets 0",
        start.elapsed().as_secs_f64(),
        end as i64 - baseline as i64
    );
    assert!(
        end <= baseline + baseline / 2 + 16 * 1024,
        "memory did not come back: baseline {baseline} KiB, end {end} KiB"
    );
}

//! Memory, measured on the real binary (a child process, so that the figures
//! are the server's alone): a thousand idle connections and memory per
//! session, answers too large for memory, histories and sessions bounded in
//! bytes. Only generous bounds are asserted; the figures are printed
//! (`--nocapture`).

use std::time::{Duration, Instant};

use serde_json::{Value, json};

use super::budget::stiff_model;
use super::frames::round_trip;
use crate::support::{ServerProcess, code, get_json, hts_model, linear_model};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_thousand_idle_connections_and_memory_per_session() {
    const N: usize = 1_000;
    let server = ServerProcess::start(&["--max-sessions", "5000"]);
    let (http, url) = (&server.http, |p: &str| server.url(p));
    assert_eq!(
        http.get(url("/healthz")).send().await.unwrap().status(),
        200
    );
    // Warm up (allocator pools, first session), then the baseline.
    let create = |model: Value| {
        let http = http.clone();
        let u = url("/v1/sessions");
        async move {
            let r = http
                .post(u)
                .json(&serde_json::json!({"model": model}))
                .send()
                .await
                .unwrap();
            assert_eq!(r.status(), 201);
            let v: Value = r.json().await.unwrap();
            (
                v["id"].as_str().unwrap().to_string(),
                v["token"].as_str().unwrap().to_string(),
            )
        }
    };
    let (probe, probe_token) = create(linear_model()).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let rss0 = server.rss_kib();
    let mut sessions = Vec::with_capacity(N);
    for _ in 0..N {
        sessions.push(create(hts_model()).await);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let rss1 = server.rss_kib();
    // One idle subscriber on each session.
    let mut sockets = Vec::with_capacity(N);
    for (id, _) in &sessions {
        let (ws, _) = tokio_tungstenite::connect_async(format!(
            "ws://{}/v1/sessions/{id}/subscribe",
            server.addr
        ))
        .await
        .expect("idle connection");
        sockets.push(ws);
    }
    tokio::time::sleep(Duration::from_millis(300)).await;
    let rss2 = server.rss_kib();
    // The server is healthy and another session is served.
    let (_, h) = get_json(http, &url("/healthz")).await;
    assert_eq!(h["status"], "ok");
    assert_eq!(h["tasks"], N);
    let (mut prod, _) = tokio_tungstenite::connect_async(format!(
        "ws://{}/v1/sessions/{probe}/stream?token={probe_token}",
        server.addr
    ))
    .await
    .unwrap();
    for j in 1..=20 {
        round_trip(&mut prod, j as f64 * 0.01).await;
    }
    prod.close(None).await.unwrap();
    for mut ws in sockets.drain(..) {
        let _ = ws.close(None).await;
    }
    for (id, token) in &sessions {
        let r = http
            .delete(url(&format!("/v1/sessions/{id}")))
            .bearer_auth(token)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 204);
    }
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (_, h) = get_json(http, &url("/healthz")).await;
        if h["tasks"] == 0 && h["sessions"] == 1 {
            break;
        }
        assert!(Instant::now() < deadline, "tasks not ended: {h}");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let rss3 = server.rss_kib();
    let per_session = (rss1.saturating_sub(rss0)) as f64 / N as f64;
    let per_conn = (rss2.saturating_sub(rss1)) as f64 / N as f64;
    println!(
        "memory (VmRSS of the server): baseline {rss0} KiB; +{N} HTS sessions with identification \
         {rss1} KiB ({per_session:.1} KiB each); +{N} idle subscriber WebSockets {rss2} KiB \
         ({per_conn:.1} KiB each); all closed and deleted {rss3} KiB"
    );
    assert!(per_session < 1024.0, "{per_session} KiB per session");
    assert!(per_conn < 512.0, "{per_conn} KiB per idle connection");
}

/// A plain 32-state model (default integrator): its estimates are about 76
/// KB of JSON each.
fn large_model() -> Value {
    let mut m = stiff_model(32);
    m.as_object_mut().unwrap().remove("integrator");
    m
}

async fn post_raw(http: &reqwest::Client, url: String, token: &str, body: String) -> (u16, Value) {
    let r = http
        .post(url)
        .bearer_auth(token)
        .header("Content-Type", "application/json")
        .body(body)
        .send()
        .await
        .unwrap();
    let status = r.status().as_u16();
    (status, r.json().await.unwrap())
}

/// A 150 KB request of 10,000 bare time stamps on a 32-state model asked
/// for a 630 MB answer (1.25 GB resident): it is refused before anything is
/// computed, saying how many samples fit, and the largest batch that fits is
/// answered with the server's resident memory growing by less than 150 MB.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_answer_too_large_for_memory_is_refused_before_it_is_built() {
    let server = ServerProcess::start(&[]);
    let http = &server.http;
    let r = http
        .post(server.url("/v1/sessions"))
        .json(&json!({"model": large_model()}))
        .send()
        .await
        .unwrap();
    let v: Value = r.json().await.unwrap();
    let (id, token) = (v["id"].as_str().unwrap(), v["token"].as_str().unwrap());
    let url = server.url(&format!("/v1/sessions/{id}/samples"));
    let rss0 = server.rss_kib();
    let stamps: Vec<Value> = (1..=10_000)
        .map(|k| json!({"t": k as f64 * 1e-3}))
        .collect();
    let body = serde_json::to_string(&stamps).unwrap();
    let (st, err) = post_raw(http, url.clone(), token, body.clone()).await;
    assert_eq!((st, code(&err)), (413, "batch_too_large"), "{err}");
    let msg = err["error"]["message"].as_str().unwrap();
    let fits: usize = msg
        .split("send at most ")
        .nth(1)
        .and_then(|m| m.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| panic!("no count in {msg:?}"));
    let rss1 = server.rss_kib();
    let fitting = serde_json::to_string(&stamps[..fits]).unwrap();
    let r = http
        .post(url)
        .bearer_auth(token)
        .header("Content-Type", "application/json")
        .body(fitting)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let answer = r.bytes().await.unwrap();
    let rss2 = server.rss_kib();
    println!(
        "10,000 stamps ({} KB) on 32 states: refused; {fits} fit, answered with {} MB; \
         resident {rss0} -> {rss1} -> {rss2} KiB",
        body.len() >> 10,
        answer.len() >> 20
    );
    assert!((100..10_000).contains(&fits));
    assert!(answer.len() <= 32 << 20);
    assert!(
        rss1 - rss0 < 20 << 10,
        "a refused request grew the server by {} KiB",
        rss1 - rss0
    );
    assert!(
        rss2 - rss0 < 150 << 10,
        "the largest answer grew the server by {} KiB",
        rss2 - rss0
    );
}

/// Histories are bounded in bytes, and all sessions together by the memory
/// budget: a session that would pass it is refused with 503 and a message
/// naming the budget; deleting one makes room again.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn histories_and_sessions_are_bounded_in_bytes() {
    let server = ServerProcess::start(&[
        "--max-sessions-memory-mb",
        "64",
        "--max-history-bytes",
        "1048576",
    ]);
    let http = &server.http;
    let create = || {
        http.post(server.url("/v1/sessions"))
            .json(&json!({"model": large_model()}))
            .send()
    };
    let mut made = Vec::new();
    let refused = loop {
        let r = create().await.unwrap();
        let status = r.status().as_u16();
        let v: Value = r.json().await.unwrap();
        if status != 201 {
            break (status, v);
        }
        made.push(v);
        assert!(
            made.len() < 200,
            "64 MiB held more than 200 sessions of 32 states"
        );
    };
    assert_eq!(
        (refused.0, code(&refused.1)),
        (503, "too_many_sessions"),
        "{}",
        refused.1
    );
    assert!(
        refused.1["error"]["message"]
            .as_str()
            .unwrap()
            .contains("memory budget")
    );
    // A full history of one of them stays within its bytes.
    let (id, token) = (
        made[0]["id"].as_str().unwrap(),
        made[0]["token"].as_str().unwrap(),
    );
    let url = server.url(&format!("/v1/sessions/{id}/samples"));
    for k in 0..4 {
        let batch: Vec<Value> = (1..=100)
            .map(|j| json!({"t": (k * 100 + j) as f64 * 1e-3, "y": [0.1]}))
            .collect();
        let (st, v) = post_raw(
            http,
            url.clone(),
            token,
            serde_json::to_string(&batch).unwrap(),
        )
        .await;
        assert_eq!(st, 200, "{v}");
    }
    let history: Vec<Value> = http
        .get(format!(
            "{}/v1/sessions/{id}/estimates?limit=1000",
            server.base
        ))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let bytes: usize = history.iter().map(|e| e.to_string().len()).sum();
    println!(
        "{} sessions of 32 states in 64 MiB; a history of {} estimates, {bytes} bytes",
        made.len(),
        history.len()
    );
    assert!(
        bytes <= 1 << 20 && history.len() >= 5,
        "{} estimates, {bytes} bytes",
        history.len()
    );
    // Room again after a deletion.
    let r = http
        .delete(server.url(&format!("/v1/sessions/{id}")))
        .bearer_auth(token)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    assert_eq!(create().await.unwrap().status(), 201);
}

//! WebSocket abuse: oversized, binary and non-UTF-8 frames, a flood of frames,
//! clients that never read, a thousand idle connections; and memory per
//! session and per connection, measured on the real binary (a child process,
//! so that the figures are the server's alone). Only generous bounds are
//! asserted; the figures are printed (`--nocapture`).

use std::time::{Duration, Instant};

use crate::support::Config;
use crate::support::{
    ServerProcess, Ws, close_code, code, get_json, hts_model, linear_model, linear_samples,
    next_json, raw_ws, read_close, send_text, start,
};
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::Frame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::{CloseCode, Data, OpCode};

/// One round trip on a producer; its time.
async fn round_trip(prod: &mut Ws, t: f64) -> Duration {
    let start = Instant::now();
    send_text(prod, format!(r#"{{"t": {t}, "y": [0.01]}}"#)).await;
    let v = next_json(prod).await;
    assert_eq!(v["t"], t, "{v}");
    start.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_frames_get_clear_answers() {
    let config = Config {
        max_frame_bytes: 1000,
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&linear_model()).await;
    let path = format!("/v1/sessions/{id}/stream?token={token}");
    let mut prod = s.ws(&path).await;
    // Binary: an error frame, and the socket stays usable.
    for _ in 0..3 {
        prod.send(Message::Binary(vec![0xff; 10].into()))
            .await
            .unwrap();
        assert_eq!(code(&next_json(&mut prod).await), "unsupported_frame");
    }
    round_trip(&mut prod, 0.01).await;
    // Over the limit: an error frame; the socket stays.
    send_text(&mut prod, format!("[{}]", " ".repeat(1500))).await;
    assert_eq!(code(&next_json(&mut prod).await), "payload_too_large");
    round_trip(&mut prod, 0.02).await;
    // Far over it: closed with 1009.
    send_text(&mut prod, " ".repeat(200_000)).await;
    assert_eq!(close_code(&mut prod).await, Some(CloseCode::Size));

    // A text frame that is not UTF-8 (a raw frame: tungstenite's Text type
    // cannot hold one): closed with 1007, invalid frame payload data.
    let mut prod = s.ws(&path).await;
    let raw = Frame::message(vec![b'{', 0xff, 0xfe, b'}'], OpCode::Data(Data::Text), true);
    prod.send(Message::Frame(raw)).await.unwrap();
    assert_eq!(close_code(&mut prod).await, Some(CloseCode::Invalid));
    // The session is untouched and takes new producers.
    let mut prod = s.ws(&path).await;
    round_trip(&mut prod, 0.03).await;
    let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(v["samples"], 3);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_flood_of_frames_does_not_hurt_another_session() {
    let s = start(crate::support::config()).await;
    let (flood_id, flood_token) = s.create(&linear_model()).await;
    let (other_id, other_token) = s.create(&linear_model()).await;
    let mut other = s
        .ws(&format!(
            "/v1/sessions/{other_id}/stream?token={other_token}"
        ))
        .await;
    let base = round_trip(&mut other, 0.01).await;

    let flood = s
        .ws(&format!(
            "/v1/sessions/{flood_id}/stream?token={flood_token}"
        ))
        .await;
    let (mut tx, mut rx) = flood.split();
    const N: usize = 5_000;
    // Sent as fast as possible, answers not read for a while.
    let sender = tokio::spawn(async move {
        for s in linear_samples(N) {
            let text = serde_json::to_string(&s).unwrap();
            tx.send(Message::Text(text.into())).await.unwrap();
        }
        tx
    });
    let mut worst = Duration::ZERO;
    for j in 0..50 {
        worst = worst.max(round_trip(&mut other, 0.02 + j as f64 * 0.01).await);
    }
    let (st, h) = s.get_json("/healthz").await;
    assert_eq!((st, h["status"].as_str()), (200, Some("ok")));
    // Now read every answer, in order.
    let mut got = 0;
    while got < N {
        let msg = tokio::time::timeout(Duration::from_secs(60), rx.next())
            .await
            .expect("answers keep coming")
            .expect("open")
            .expect("frame");
        if let Message::Text(t) = msg {
            let v: Value = serde_json::from_str(t.as_str()).unwrap();
            got += 1;
            assert_eq!(v["t"], got as f64 * 0.01, "in order");
        }
    }
    let _tx = tokio::time::timeout(Duration::from_secs(60), sender)
        .await
        .expect("the flood is sent")
        .unwrap();
    println!(
        "flood of {N} frames: another session's round trip {:.2} ms before, worst {:.2} ms during",
        base.as_secs_f64() * 1e3,
        worst.as_secs_f64() * 1e3
    );
    assert!(worst < Duration::from_secs(10), "another session is served");
    let (_, v) = s.get_json(&format!("/v1/sessions/{flood_id}")).await;
    assert_eq!(v["samples"], N);
    s.stop().await;
}

/// A raw WebSocket whose receive buffer is tiny, that never reads.
async fn never_reads(
    s: &crate::support::Server,
    path: &str,
) -> tokio_tungstenite::WebSocketStream<tokio::net::TcpStream> {
    s.ws_small_buffer(path).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn clients_that_never_read_are_dropped_and_hold_nothing() {
    let config = Config {
        ping_interval: Duration::from_millis(300),
        subscriber_buffer: 64,
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&hts_model()).await;
    // A subscriber that never reads and a producer that never reads its answers.
    let _sub = never_reads(&s, &format!("/v1/sessions/{id}/subscribe")).await;
    let mut deaf = never_reads(&s, &format!("/v1/sessions/{id}/stream?token={token}")).await;
    let data = crate::support::samples(20_000, 3);
    let push = async {
        for c in data.chunks(50) {
            let text = serde_json::to_string(c).unwrap();
            if deaf.send(Message::Text(text.into())).await.is_err() {
                break;
            }
        }
    };
    // Its sends block once the buffers fill, or fail once it is dropped.
    let _ = tokio::time::timeout(Duration::from_secs(20), push).await;
    // Meanwhile the server is healthy and another producer is served.
    let (other, other_token) = s.create(&linear_model()).await;
    let mut prod = s
        .ws(&format!("/v1/sessions/{other}/stream?token={other_token}"))
        .await;
    round_trip(&mut prod, 0.01).await;
    // Both deaf sockets are dropped within a few write limits (3 pings each).
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
        if v["producers"] == 0 && v["subscribers"] == 0 {
            break;
        }
        assert!(Instant::now() < deadline, "deaf sockets still held: {v}");
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    // Deleting the session then frees it at once.
    let r = s
        .http
        .delete(s.url(&format!("/v1/sessions/{id}")))
        .bearer_auth(&token)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    // (`prod`, idle and unread, has meanwhile been closed by the keep-alive.)
    let mut prod = s
        .ws(&format!("/v1/sessions/{other}/stream?token={other_token}"))
        .await;
    round_trip(&mut prod, 0.02).await;
    let (_, h) = s.get_json("/healthz").await;
    assert_eq!(h["sessions"], 1);
    s.stop().await;
}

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
fn stiff_model(n: usize) -> serde_json::Value {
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

/// The header (and masking key) of a client's text frame of `len` bytes.
fn frame_header(len: u64) -> Vec<u8> {
    let mut h = vec![0x81, 0x80 | 127];
    h.extend_from_slice(&len.to_be_bytes());
    h.extend_from_slice(&[0, 0, 0, 0]);
    h
}

/// A raw socket that has begun a frame and sends one more byte of it every
/// `period` (space: with a zero mask, a text frame of blanks), until the
/// server closes it: the close code and when it came.
async fn trickle(
    mut tcp: tokio::net::TcpStream,
    len: u64,
    period: Duration,
) -> (Option<u16>, Duration) {
    use sved::wire::websocket::{Message as Frame, Reader, Role};
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let started = Instant::now();
    tcp.write_all(&frame_header(len)).await.unwrap();
    let (mut rx, mut tx) = tcp.into_split();
    let writer = tokio::spawn(async move {
        for _ in 1..len {
            tokio::time::sleep(period).await;
            if tx.write_all(b" ").await.is_err() {
                break;
            }
        }
        tx
    });
    let mut r = Reader::new(Role::Client { key: [0; 4] }, 1 << 20, &[]);
    let code = loop {
        match r.next_message() {
            Ok(Some(Frame::Close(code))) => break code,
            Ok(Some(_)) => continue,
            Ok(None) => {}
            Err(e) => panic!("{e}"),
        }
        match rx.read(r.spare()).await {
            Ok(0) | Err(_) => break None,
            Ok(n) => r.filled(n),
        }
    };
    writer.abort();
    (code, started.elapsed())
}

/// A frame begun and then trickled a byte at a time, each byte well within
/// the keep-alive (which counts any byte as life), is closed with 1008 at
/// the frame timeout, on a producer and on a subscriber; another producer
/// is served meanwhile. Without the timeout it stayed open for ever,
/// holding the room reserved for the whole frame.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_frame_trickled_a_byte_at_a_time_is_closed_at_the_frame_timeout() {
    let timeout = Duration::from_secs(3);
    let config = Config {
        ping_interval: Duration::from_millis(500),
        frame_timeout: timeout,
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&linear_model()).await;
    let addr = s.addr.to_string();
    let stream = format!("/v1/sessions/{id}/stream?token={token}");
    let period = Duration::from_millis(100);
    let producer = trickle(raw_ws(&addr, &stream).await, 1 << 20, period);
    let sub = raw_ws(&addr, &format!("/v1/sessions/{id}/subscribe")).await;
    let subscriber = trickle(sub, 32 << 10, period);
    let served = async {
        let mut prod = s.ws(&stream).await;
        for j in 1..=20 {
            round_trip(&mut prod, j as f64 * 0.01).await;
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    };
    // Without the frame timeout both stay open for ever: a failure, not a hang.
    let ((p_code, p_after), (s_code, s_after), ()) =
        tokio::time::timeout(Duration::from_secs(120), async {
            tokio::join!(producer, subscriber, served)
        })
        .await
        .expect("the trickling sockets are closed within 120 s");
    println!("trickling producer closed after {p_after:?}, subscriber after {s_after:?}");
    for (code, after) in [(p_code, p_after), (s_code, s_after)] {
        assert_eq!(code, Some(1008));
        // Past three ping periods (the keep-alive alone would have kept it),
        // at the timeout (a generous margin after it for a busy machine).
        assert!(after >= timeout && after < timeout * 10, "{after:?}");
    }
    s.stop().await;
}

/// Unfinished frames share one budget (`--max-partial-frame-bytes`): with
/// room for five 1 MB frames (5.5 MiB), of eight sockets that have begun
/// one, five are held and three are closed with 1013 (try again later);
/// once a frame is complete (and the socket reads on) its room is free for
/// another. Without the budget all eight are held.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unfinished_frames_share_one_budget_and_the_rest_are_told_to_retry() {
    use tokio::io::AsyncWriteExt;
    let config = Config {
        max_partial_frame_bytes: (11 << 20) / 2,
        frame_timeout: Duration::from_secs(300),
        ..crate::support::config()
    };
    let s = start(config).await;
    let (id, token) = s.create(&linear_model()).await;
    let addr = s.addr.to_string();
    let stream = format!("/v1/sessions/{id}/stream?token={token}");
    // A text frame of an empty array padded with blanks, just under 1 MiB.
    let len = 1_000_000u64;
    let mut sockets = Vec::new();
    for _ in 0..8 {
        let mut tcp = raw_ws(&addr, &stream).await;
        tcp.write_all(&frame_header(len)).await.unwrap();
        tcp.write_all(b"[").await.unwrap();
        sockets.push(tcp);
    }
    // Three are refused (whichever came last to the budget): their tasks end.
    wait_for_tasks(&s, 5).await;
    let mut held = Vec::new();
    let mut refused = 0;
    for mut tcp in sockets {
        // A refused socket's close frame was written before its task ended;
        // a held one sends nothing.
        match tokio::time::timeout(Duration::from_secs(2), read_close(&mut tcp)).await {
            Ok(code) => {
                assert_eq!(code, Some(1013));
                refused += 1;
            }
            Err(_) => held.push(tcp),
        }
    }
    assert_eq!((held.len(), refused), (5, 3));
    // One completes its frame and is answered; its next message (read
    // after the big one is given back) too.
    let mut first = held.remove(0);
    let mut rest = vec![b' '; len as usize - 2];
    rest.push(b']');
    first.write_all(&rest).await.unwrap();
    assert_eq!(read_text(&mut first).await, "[]");
    first.write_all(&text_frame(b"[]")).await.unwrap();
    assert_eq!(read_text(&mut first).await, "[]");
    // Its room is free again: a new socket's whole frame fits.
    let mut again = raw_ws(&addr, &stream).await;
    again.write_all(&frame_header(len)).await.unwrap();
    again.write_all(b"[").await.unwrap();
    again.write_all(&rest).await.unwrap();
    assert_eq!(read_text(&mut again).await, "[]");
    drop(held);
    s.stop().await;
}

/// A client's text frame holding `payload` (zero mask).
fn text_frame(payload: &[u8]) -> Vec<u8> {
    let mut f = frame_header(payload.len() as u64);
    f.extend_from_slice(payload);
    f
}

/// Waits (up to 60 s) until the server runs `n` tasks (sockets).
async fn wait_for_tasks(s: &crate::support::Server, n: u64) {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let (_, h) = s.get_json("/healthz").await;
        if h["tasks"] == n {
            return;
        }
        assert!(Instant::now() < deadline, "not {n} tasks: {h}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// The next text message the server sends on `tcp`.
async fn read_text(tcp: &mut tokio::net::TcpStream) -> String {
    use sved::wire::websocket::{Message as Frame, Reader, Role};
    use tokio::io::AsyncReadExt;
    let mut r = Reader::new(Role::Client { key: [0; 4] }, 1 << 20, &[]);
    tokio::time::timeout(Duration::from_secs(30), async {
        loop {
            match r.next_message().unwrap() {
                Some(Frame::Text(t)) => return String::from_utf8(t.to_vec()).unwrap(),
                Some(other) => panic!("{other:?}"),
                None => {}
            }
            let n = tcp.read(r.spare()).await.unwrap();
            assert!(n > 0, "closed");
            r.filled(n);
        }
    })
    .await
    .expect("an answer within 30 s")
}

/// Memory held by 200 sockets that have each begun a 2 MiB frame and
/// trickle it (the real binary, its VmRSS): without the limits every one
/// holds the room of its whole frame; with the defaults all of them
/// together hold at most `--max-partial-frame-bytes` (128 MiB), the others
/// are closed with 1013, and the frame timeout (10 s) closes the rest.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_hundred_trickling_sockets_hold_at_most_the_budget() {
    use tokio::io::AsyncWriteExt;
    const N: usize = 200;
    let unlimited: &[&str] = &["--max-partial-frame-bytes", "0", "--frame-timeout", "0"];
    let mut held = Vec::new();
    for (args, label) in [(unlimited, "no limits"), (&[][..], "defaults")] {
        let server = ServerProcess::start(args);
        let (http, url) = (&server.http, |p: &str| server.url(p));
        let r = http
            .post(url("/v1/sessions"))
            .json(&serde_json::json!({"model": linear_model()}))
            .send()
            .await
            .unwrap();
        let v: Value = r.json().await.unwrap();
        let path = format!(
            "/v1/sessions/{}/stream?token={}",
            v["id"].as_str().unwrap(),
            v["token"].as_str().unwrap()
        );
        tokio::time::sleep(Duration::from_millis(300)).await;
        let rss0 = server.rss_kib();
        let mut sockets = Vec::with_capacity(N);
        for _ in 0..N {
            let mut tcp = raw_ws(&server.addr, &path).await;
            tcp.write_all(&frame_header((2 << 20) - 64)).await.unwrap();
            sockets.push(tcp);
        }
        // Trickled: a byte per socket every 500 ms for 4 s.
        let begun = Instant::now();
        while begun.elapsed() < Duration::from_secs(4) {
            for tcp in &mut sockets {
                let _ = tcp.write_all(b" ").await;
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
        }
        let rss1 = server.rss_kib();
        let (_, h) = get_json(http, &url("/healthz")).await;
        let open = h["tasks"].as_u64().unwrap();
        println!(
            "{label}: {N} sockets trickling 2 MiB frames: VmRSS {rss0} KiB before, {rss1} KiB \
             after 4 s (+{} MiB), {open} sockets open",
            rss1.saturating_sub(rss0) / 1024
        );
        held.push((rss1.saturating_sub(rss0), open));
        if label == "defaults" {
            // The frame timeout closes the rest; their memory is given back.
            let deadline = Instant::now() + Duration::from_secs(30);
            loop {
                let (_, h) = get_json(http, &url("/healthz")).await;
                if h["tasks"] == 0 {
                    break;
                }
                assert!(Instant::now() < deadline, "sockets still open: {h}");
                tokio::time::sleep(Duration::from_millis(200)).await;
            }
            tokio::time::sleep(Duration::from_millis(500)).await;
            println!(
                "defaults: every socket closed after {:?}: VmRSS {} KiB",
                begun.elapsed(),
                server.rss_kib()
            );
        }
    }
    let (unlimited, open_unlimited) = held[0];
    let (limited, open_limited) = held[1];
    assert_eq!(
        open_unlimited, N as u64,
        "without limits every socket is held"
    );
    assert!(
        open_limited < 70,
        "{open_limited} sockets held with the budget"
    );
    assert!(limited < 200 << 10, "{limited} KiB held with the defaults");
    assert!(unlimited > 2 * limited, "{unlimited} KiB vs {limited} KiB");
}

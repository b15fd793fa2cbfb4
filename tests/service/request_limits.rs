//! tower's request timeout and concurrency limit (`--request-timeout`,
//! `--max-concurrent-requests`): a durable server whose group commit waits a
//! whole second holds its requests; a request past its time is answered 503
//! `timeout` (and its write, already handed to the store, lands), and with one
//! request at a time a second one waits for the first to be answered.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use crate::support::{Config, Server, code, hts_model, samples, start};

/// A durable server whose commits wait `commit` (their group's interval).
fn durable(dir: &std::path::Path, commit: Duration) -> Config {
    Config {
        data_dir: Some(dir.to_path_buf()),
        commit_interval: commit,
        ..crate::support::config()
    }
}

/// POSTs an HTS session: the status and the body.
async fn create_request(s: &Server) -> (u16, Value) {
    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&json!({"model": hts_model()}))
        .send()
        .await
        .expect("create");
    let status = r.status().as_u16();
    (status, r.json().await.expect("json"))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_request_past_its_time_is_answered_timeout_and_its_write_still_lands() {
    let dir = tempfile::tempdir().expect("dir");
    let s = start(Config {
        request_timeout: Duration::from_millis(200),
        ..durable(dir.path(), Duration::from_secs(1))
    })
    .await;
    // A creation is answered once its record is committed: a second away.
    let (status, v) = create_request(&s).await;
    assert_eq!((status, code(&v)), (503, "timeout"), "{v}");
    let message = v["error"]["message"].as_str().unwrap();
    assert!(message.contains("--request-timeout"), "{message}");
    // Its outcome was unknown to the client; here it took effect.
    let (status, list) = s.get_json("/v1/sessions").await;
    assert_eq!(status, 200);
    assert_eq!(list.as_array().map(Vec::len), Some(1), "{list}");
    s.stop().await;
}

/// Sends a write whose commit takes a second and, 300 ms into it, a
/// `/healthz`: how long the `/healthz` took, and whether it was answered
/// before the write.
async fn health_behind_a_write(limit: usize) -> (Duration, bool) {
    let dir = tempfile::tempdir().expect("dir");
    let s = start(Config {
        max_concurrent_requests: limit,
        ..durable(dir.path(), Duration::from_secs(1))
    })
    .await;
    let (id, token) = s.create(&hts_model()).await;
    let written = AtomicBool::new(false);
    let write = async {
        let (status, v) = s.post_samples(&id, &token, &samples(3, 1)).await;
        assert_eq!(status, 200, "{v}");
        written.store(true, Ordering::SeqCst);
    };
    let health = async {
        tokio::time::sleep(Duration::from_millis(300)).await;
        let start = Instant::now();
        let (status, _) = s.get_json("/healthz").await;
        assert_eq!(status, 200);
        (start.elapsed(), !written.load(Ordering::SeqCst))
    };
    let ((), (took, before)) = tokio::join!(write, health);
    s.stop().await;
    (took, before)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_one_request_at_a_time_a_second_waits_for_the_first() {
    // The write holds the one turn until its commit, 700 ms after /healthz
    // asked (at least: a slow machine only makes it later).
    let (took, _) = health_behind_a_write(1).await;
    assert!(took >= Duration::from_millis(500), "{took:?}");
    // The control: without the limit, /healthz does not wait for the write.
    let (took, before) = health_behind_a_write(0).await;
    assert!(before, "/healthz waited {took:?} for the write");
}

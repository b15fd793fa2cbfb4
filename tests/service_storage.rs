//! The durable store failing under a running server (`--data-dir`): a real
//! filesystem failure, a full disk, made with a file-size limit
//! (RLIMIT_FSIZE) set on the server process while it runs: the database file
//! cannot grow, writes past its end fail with EFBIG. The write that hits it is
//! answered 503 `storage_unavailable` and applies nothing; the server stays up
//! and says it is degraded (`/healthz` and `/readyz` 503: every later write
//! fails until it restarts).

mod common;

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command};
use std::time::Duration;

use common::{code, linear_model, linear_samples};
use futures_util::StreamExt;
use serde_json::{Value, json};
use sved::wire::Sample;

/// `sved serve` on an ephemeral port with `--data-dir dir`, ignoring
/// SIGXFSZ (so that a write over the file-size limit fails with EFBIG
/// instead of killing the process, as with a full disk).
struct Sved {
    child: Child,
    base: String,
}

impl Sved {
    fn start(dir: &Path) -> Self {
        let mut cmd = Command::new(env!("CARGO_BIN_EXE_sved"));
        cmd.args([
            "serve",
            "--no-demo",
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
        ])
        .arg(dir)
        // Room for a batch larger than the whole store file (the full disk's test).
        .args(["--max-batch", "1000000", "--max-body-bytes", "268435456"])
        .args([
            "--max-answer-bytes",
            "1073741824",
            "--max-request-ms",
            "60000",
        ])
        .env("RUST_LOG", "error");
        // SAFETY: signal() is async-signal-safe; nothing else runs in the child.
        unsafe {
            cmd.pre_exec(|| {
                libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
                Ok(())
            });
        }
        let (child, base) = common::spawn_server(&mut cmd);
        Self { child, base }
    }

    fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    /// Limits the size of the files the server writes (None: no limit).
    fn limit_file_size(&self, bytes: Option<u64>) {
        let lim = libc::rlimit {
            rlim_cur: bytes.unwrap_or(libc::RLIM_INFINITY),
            rlim_max: libc::RLIM_INFINITY,
        };
        // SAFETY: plain system call on our own child, valid pointers.
        let r = unsafe {
            libc::prlimit(
                self.child.id() as libc::pid_t,
                libc::RLIMIT_FSIZE,
                &lim,
                std::ptr::null_mut(),
            )
        };
        assert_eq!(r, 0, "prlimit: {}", std::io::Error::last_os_error());
    }
}

impl Drop for Sved {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

async fn get(http: &reqwest::Client, url: String) -> (u16, Value) {
    let r = http.get(url).send().await.unwrap();
    (r.status().as_u16(), r.json().await.unwrap())
}

async fn post(
    http: &reqwest::Client,
    s: &Sved,
    id: &str,
    token: &str,
    samples: &[Sample],
) -> (u16, Value) {
    let r = http
        .post(s.url(&format!("/v1/sessions/{id}/samples")))
        .bearer_auth(token)
        .json(samples)
        .send()
        .await
        .unwrap();
    (r.status().as_u16(), r.json().await.unwrap())
}

/// `/healthz` and `/readyz` say the store commits.
async fn assert_healthy(http: &reqwest::Client, s: &Sved) {
    let (st, h) = get(http, s.url("/healthz")).await;
    assert_eq!(
        (st, &h["status"], &h["store"]),
        (200, &json!("ok"), &json!("ok")),
        "{h}"
    );
    let (st, r) = get(http, s.url("/readyz")).await;
    assert_eq!((st, &r["status"]), (200, &json!("ready")), "{r}");
}

/// `/healthz` and `/readyz` say the store cannot commit: the health.
async fn assert_degraded(http: &reqwest::Client, s: &Sved) -> Value {
    let (st, h) = get(http, s.url("/healthz")).await;
    assert_eq!(
        (st, &h["status"], &h["store"]),
        (503, &json!("degraded"), &json!("failed")),
        "{h}"
    );
    let error = h["store_error"].as_str().unwrap();
    assert!(
        !error.is_empty() && h["store_failed_since"].is_string(),
        "{h}"
    );
    let (st, r) = get(http, s.url("/readyz")).await;
    assert_eq!((st, &r["status"]), (503, &json!("not_ready")), "{r}");
    assert!(r["reasons"][0].as_str().unwrap().contains("store"), "{r}");
    h
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failing_store_answers_503_applies_nothing_and_the_server_stays_up() {
    let dir = tempfile::tempdir().unwrap();
    let http = reqwest::Client::new();
    let s = Sved::start(dir.path());
    let r = http
        .post(s.url("/v1/sessions"))
        .json(&json!({"model": linear_model()}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let created: Value = r.json().await.unwrap();
    let id = created["id"].as_str().unwrap().to_string();
    let token = created["token"].as_str().unwrap().to_string();
    let data = linear_samples(200_000);
    let (st, _) = post(&http, &s, &id, &token, &data[..10]).await;
    assert_eq!(st, 200);
    assert_healthy(&http, &s).await;

    // A subscriber, to see that nothing of the refused batch is published.
    let (mut sub, _) = tokio_tungstenite::connect_async(format!(
        "{}/v1/sessions/{id}/subscribe",
        s.base.replace("http://", "ws://")
    ))
    .await
    .unwrap();
    let (_, before) = get(&http, s.url(&format!("/v1/sessions/{id}"))).await;
    let (_, history_before) = get(&http, s.url(&format!("/v1/sessions/{id}/estimates"))).await;
    assert_eq!(
        (&before["samples"], &before["subscribers"]),
        (&json!(10), &json!(1))
    );

    // The disk is full: the database file cannot grow any more.
    let db = dir.path().join("sved.redb");
    let size = std::fs::metadata(&db).unwrap().len();
    s.limit_file_size(Some(size));
    // A batch larger than the whole file cannot fit in its free pages.
    let mut n = 10;
    while serde_json::to_vec(&data[10..10 + n]).unwrap().len() as u64 <= 2 * size + (1 << 20) {
        n *= 2;
    }
    let (st, body) = post(&http, &s, &id, &token, &data[10..10 + n]).await;
    assert_eq!((st, code(&body)), (503, "storage_unavailable"), "{body}");
    let msg = body["error"]["message"].as_str().unwrap();
    assert!(msg.contains("nothing was applied"), "{msg}");

    // The session is as it was: nothing of the batch was applied or published.
    let (st, after) = get(&http, s.url(&format!("/v1/sessions/{id}"))).await;
    assert_eq!(st, 200);
    assert_eq!(after, before, "the refused batch changed the session");
    let (_, history) = get(&http, s.url(&format!("/v1/sessions/{id}/estimates"))).await;
    assert_eq!(history, history_before);
    let nothing = tokio::time::timeout(Duration::from_millis(300), sub.next()).await;
    assert!(nothing.is_err(), "a subscriber got {nothing:?}");

    // The server is up and answers everything else properly, but says that
    // its store cannot commit: liveness and readiness fail.
    assert_degraded(&http, &s).await;
    let (st, list) = get(&http, s.url("/v1/sessions")).await;
    assert_eq!((st, list.as_array().unwrap().len()), (200, 1));
    let (st, body) = post(&http, &s, &id, "wrong", &data[10..11]).await;
    assert_eq!((st, code(&body)), (403, "forbidden"));
    // The session's estimator ran ahead of its log: it takes nothing more,
    // not even a sample it would otherwise call stale.
    let (st, body) = post(&http, &s, &id, &token, &data[..1]).await;
    assert_eq!((st, code(&body)), (503, "storage_unavailable"), "{body}");
    // redb refuses every later transaction after an I/O error ("Previous I/O
    // error occurred"), even once the disk has room again, until the server
    // restarts: every write is 503 and applies nothing, reads still answer.
    let (st, body) = post(&http, &s, &id, &token, &data[10..11]).await;
    assert_eq!((st, code(&body)), (503, "storage_unavailable"), "{body}");
    s.limit_file_size(None);
    let (st, body) = post(&http, &s, &id, &token, &data[10..12]).await;
    assert_eq!((st, code(&body)), (503, "storage_unavailable"), "{body}");
    // The producer WebSocket: an error frame, and the socket stays open.
    let (mut prod, _) = tokio_tungstenite::connect_async(format!(
        "{}/v1/sessions/{id}/stream?token={token}",
        s.base.replace("http://", "ws://")
    ))
    .await
    .unwrap();
    common::send_text(&mut prod, serde_json::to_string(&data[10]).unwrap()).await;
    let frame = common::next_json(&mut prod).await;
    assert_eq!(code(&frame), "storage_unavailable", "{frame}");
    common::send_text(&mut prod, "nonsense".into()).await;
    assert_eq!(code(&common::next_json(&mut prod).await), "invalid_json");
    drop(prod);
    // A new session cannot be made durable: 503, and it is not kept.
    let r = http
        .post(s.url("/v1/sessions"))
        .json(&json!({"model": linear_model()}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 503);
    assert_eq!(code(&r.json().await.unwrap()), "storage_unavailable");
    let (_, list) = get(&http, s.url("/v1/sessions")).await;
    assert_eq!(list.as_array().unwrap().len(), 1, "{list}");
    let (st, after) = get(&http, s.url(&format!("/v1/sessions/{id}"))).await;
    assert_eq!(st, 200);
    assert_eq!(
        (&after["samples"], &after["last_t"]),
        (&json!(10), &json!(data[9].t))
    );
    let nothing = tokio::time::timeout(Duration::from_millis(100), sub.next()).await;
    assert!(nothing.is_err(), "a subscriber got {nothing:?}");
    // Even with room on the disk again, until the server restarts.
    let health = assert_degraded(&http, &s).await;
    assert!(
        health["store_failed_commits"].as_u64().unwrap() >= 2,
        "{health}"
    );

    // After a restart the store has exactly what was acknowledged.
    drop(s);
    let s = Sved::start(dir.path());
    let (st, v) = get(&http, s.url(&format!("/v1/sessions/{id}"))).await;
    assert_eq!(st, 200);
    assert_eq!(
        (&v["samples"], &v["last_t"]),
        (&json!(10), &json!(data[9].t))
    );
    assert_eq!(v["latest"], before["latest"]);
    let (_, list) = get(&http, s.url("/v1/sessions")).await;
    assert_eq!(list.as_array().unwrap().len(), 1, "{list}");
    // And it works again, and says so.
    assert_healthy(&http, &s).await;
    let (st, out) = post(&http, &s, &id, &token, &data[10..12]).await;
    assert_eq!((st, out.as_array().map(Vec::len)), (200, Some(2)), "{out}");
}

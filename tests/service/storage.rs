//! The durable store failing under a running server (`--data-dir`): a real
//! filesystem failure, a full disk, made with a file-size limit
//! (RLIMIT_FSIZE) set on the server process while it runs: the database file
//! cannot grow, writes past its end fail with EFBIG. The write that hits it is
//! answered 503 `storage_unavailable` and applies nothing; the server stays up
//! and says it is degraded (`/healthz` and `/readyz` 503: every later write
//! fails until it restarts).

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::Stdio;
use std::time::Duration;

use futures_util::StreamExt;
use serde_json::{Value, json};

use crate::support::{ServerProcess, code, linear_model, linear_samples, serve_command};

/// `sved serve` on an ephemeral port with `--data-dir dir`, ignoring
/// SIGXFSZ (so that a write over the file-size limit fails with EFBIG
/// instead of killing the process, as with a full disk).
fn start(dir: &Path) -> ServerProcess {
    let mut cmd = serve_command();
    cmd.arg("--data-dir")
        .arg(dir)
        // Room for a batch larger than the whole store file (the full disk's test).
        .args(["--max-batch", "1000000", "--max-body-bytes", "268435456"])
        .args([
            "--max-answer-bytes",
            "1073741824",
            "--max-request-ms",
            "60000",
        ])
        .env("RUST_LOG", "error")
        .stderr(Stdio::null());
    // SAFETY: signal() is async-signal-safe; nothing else runs in the child.
    // (pre_exec runs in the forked child only: nothing of it reaches this
    // process, which the other tests share.)
    unsafe {
        cmd.pre_exec(|| {
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    ServerProcess::spawn(&mut cmd)
}

/// Limits the size of the files the server `s` writes (None: no limit):
/// prlimit on the child's pid, never on this process.
fn limit_file_size(s: &ServerProcess, bytes: Option<u64>) {
    let lim = libc::rlimit {
        rlim_cur: bytes.unwrap_or(libc::RLIM_INFINITY),
        rlim_max: libc::RLIM_INFINITY,
    };
    // SAFETY: plain system call on our own child, valid pointers.
    let r = unsafe {
        libc::prlimit(
            s.pid() as libc::pid_t,
            libc::RLIMIT_FSIZE,
            &lim,
            std::ptr::null_mut(),
        )
    };
    assert_eq!(r, 0, "prlimit: {}", std::io::Error::last_os_error());
}

/// `/healthz` and `/readyz` say the store commits.
async fn assert_healthy(s: &ServerProcess) {
    let (st, h) = s.get_json("/healthz").await;
    assert_eq!(
        (st, &h["status"], &h["store"]),
        (200, &json!("ok"), &json!("ok")),
        "{h}"
    );
    let (st, r) = s.get_json("/readyz").await;
    assert_eq!((st, &r["status"]), (200, &json!("ready")), "{r}");
}

/// `/healthz` and `/readyz` say the store cannot commit: the health.
async fn assert_degraded(s: &ServerProcess) -> Value {
    let (st, h) = s.get_json("/healthz").await;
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
    let (st, r) = s.get_json("/readyz").await;
    assert_eq!((st, &r["status"]), (503, &json!("not_ready")), "{r}");
    assert!(r["reasons"][0].as_str().unwrap().contains("store"), "{r}");
    h
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_failing_store_answers_503_applies_nothing_and_the_server_stays_up() {
    let dir = tempfile::tempdir().unwrap();
    let s = start(dir.path());
    let (id, token) = s.create(&linear_model()).await;
    let data = linear_samples(200_000);
    let (st, _) = s.post_samples(&id, &token, &data[..10]).await;
    assert_eq!(st, 200);
    assert_healthy(&s).await;

    // A subscriber, to see that nothing of the refused batch is published.
    let (mut sub, _) =
        tokio_tungstenite::connect_async(s.ws_url(&format!("/v1/sessions/{id}/subscribe")))
            .await
            .unwrap();
    let (_, before) = s.get_json(&format!("/v1/sessions/{id}")).await;
    let (_, history_before) = s.get_json(&format!("/v1/sessions/{id}/estimates")).await;
    assert_eq!(
        (&before["samples"], &before["subscribers"]),
        (&json!(10), &json!(1))
    );

    // The disk is full: the database file cannot grow any more.
    let db = dir.path().join("sved.redb");
    let size = std::fs::metadata(&db).unwrap().len();
    limit_file_size(&s, Some(size));
    // A batch larger than the whole file cannot fit in its free pages.
    let mut n = 10;
    while serde_json::to_vec(&data[10..10 + n]).unwrap().len() as u64 <= 2 * size + (1 << 20) {
        n *= 2;
    }
    let (st, body) = s.post_samples(&id, &token, &data[10..10 + n]).await;
    assert_eq!((st, code(&body)), (503, "storage_unavailable"), "{body}");
    let msg = body["error"]["message"].as_str().unwrap();
    assert!(msg.contains("nothing was applied"), "{msg}");

    // The session is as it was: nothing of the batch was applied or published.
    let (st, after) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(st, 200);
    assert_eq!(after, before, "the refused batch changed the session");
    let (_, history) = s.get_json(&format!("/v1/sessions/{id}/estimates")).await;
    assert_eq!(history, history_before);
    let nothing = tokio::time::timeout(Duration::from_millis(300), sub.next()).await;
    assert!(nothing.is_err(), "a subscriber got {nothing:?}");

    // The server is up and answers everything else properly, but says that
    // its store cannot commit: liveness and readiness fail.
    assert_degraded(&s).await;
    let (st, list) = s.get_json("/v1/sessions").await;
    assert_eq!((st, list.as_array().unwrap().len()), (200, 1));
    let (st, body) = s.post_samples(&id, "wrong", &data[10..11]).await;
    assert_eq!((st, code(&body)), (403, "forbidden"));
    // The session's estimator ran ahead of its log: it takes nothing more,
    // not even a sample it would otherwise call stale.
    let (st, body) = s.post_samples(&id, &token, &data[..1]).await;
    assert_eq!((st, code(&body)), (503, "storage_unavailable"), "{body}");
    // redb refuses every later transaction after an I/O error ("Previous I/O
    // error occurred"), even once the disk has room again, until the server
    // restarts: every write is 503 and applies nothing, reads still answer.
    let (st, body) = s.post_samples(&id, &token, &data[10..11]).await;
    assert_eq!((st, code(&body)), (503, "storage_unavailable"), "{body}");
    limit_file_size(&s, None);
    let (st, body) = s.post_samples(&id, &token, &data[10..12]).await;
    assert_eq!((st, code(&body)), (503, "storage_unavailable"), "{body}");
    // The producer WebSocket: an error frame, and the socket stays open.
    let (mut prod, _) = tokio_tungstenite::connect_async(
        s.ws_url(&format!("/v1/sessions/{id}/stream?token={token}")),
    )
    .await
    .unwrap();
    crate::support::send_text(&mut prod, serde_json::to_string(&data[10]).unwrap()).await;
    let frame = crate::support::next_json(&mut prod).await;
    assert_eq!(code(&frame), "storage_unavailable", "{frame}");
    crate::support::send_text(&mut prod, "nonsense".into()).await;
    assert_eq!(
        code(&crate::support::next_json(&mut prod).await),
        "invalid_json"
    );
    drop(prod);
    // A new session cannot be made durable: 503, and it is not kept.
    let r = s
        .http
        .post(s.url("/v1/sessions"))
        .json(&json!({"model": linear_model()}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 503);
    assert_eq!(code(&r.json().await.unwrap()), "storage_unavailable");
    let (_, list) = s.get_json("/v1/sessions").await;
    assert_eq!(list.as_array().unwrap().len(), 1, "{list}");
    let (st, after) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(st, 200);
    assert_eq!(
        (&after["samples"], &after["last_t"]),
        (&json!(10), &json!(data[9].t))
    );
    let nothing = tokio::time::timeout(Duration::from_millis(100), sub.next()).await;
    assert!(nothing.is_err(), "a subscriber got {nothing:?}");
    // Even with room on the disk again, until the server restarts.
    let health = assert_degraded(&s).await;
    assert!(
        health["store_failed_commits"].as_u64().unwrap() >= 2,
        "{health}"
    );

    // After a restart the store has exactly what was acknowledged.
    drop(s);
    let s = start(dir.path());
    let (st, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(st, 200);
    assert_eq!(
        (&v["samples"], &v["last_t"]),
        (&json!(10), &json!(data[9].t))
    );
    assert_eq!(v["latest"], before["latest"]);
    let (_, list) = s.get_json("/v1/sessions").await;
    assert_eq!(list.as_array().unwrap().len(), 1, "{list}");
    // And it works again, and says so.
    assert_healthy(&s).await;
    let (st, out) = s.post_samples(&id, &token, &data[10..12]).await;
    assert_eq!((st, out.as_array().map(Vec::len)), (200, Some(2)), "{out}");
}

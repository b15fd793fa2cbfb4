//! Durable sessions with the real binary as a child process: kill -9
//! mid-stream and resume, graceful restart, snapshots and log compaction,
//! deletion (each on both stores: `--data-dir` and `--store` PostgreSQL);
//! a corrupt redb file.

use std::net::TcpListener;
use std::ops::Deref;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use crate::stores::{Backing, on_both};
use crate::support::{Api, store, sved, wait_healthy};

/// The binary, serving on a fixed port (the same across restarts) with its
/// store in a directory; its HTTP client is the [`Api`].
pub(crate) struct Sved {
    child: Option<Child>,
    pub(crate) port: u16,
    dir: PathBuf,
    store: Vec<String>,
    extra: Vec<String>,
    api: Api,
}

impl Deref for Sved {
    type Target = Api;
    fn deref(&self) -> &Api {
        &self.api
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .expect("bind")
        .local_addr()
        .expect("addr")
        .port()
}

impl Sved {
    pub(crate) async fn start(dir: &Path, extra: &[&str]) -> Sved {
        let store = vec!["--data-dir".to_string(), dir.display().to_string()];
        Self::start_with(dir, store, extra).await
    }

    /// The binary on store `b` (its log in `b.dir()`).
    pub(crate) async fn start_on(b: &Backing, extra: &[&str]) -> Sved {
        Self::start_with(&b.dir(), b.args(), extra).await
    }

    /// The binary with `store`'s arguments and `extra`, its log in `dir`.
    pub(crate) async fn start_with(dir: &Path, store: Vec<String>, extra: &[&str]) -> Sved {
        let port = free_port();
        let mut s = Sved {
            child: None,
            port,
            dir: dir.to_path_buf(),
            store,
            extra: extra.iter().map(|s| s.to_string()).collect(),
            api: Api::new(format!("http://127.0.0.1:{port}")),
        };
        s.spawn().await;
        s
    }

    fn command(&self) -> Command {
        let mut c = sved();
        c.args(["serve", "--no-demo", "--listen"])
            .arg(format!("127.0.0.1:{}", self.port))
            .args(&self.store)
            .args(&self.extra)
            // SVED_TEST_LOG=info: the servers' logs say more (debugging).
            .env(
                "RUST_LOG",
                std::env::var("SVED_TEST_LOG").unwrap_or("warn".into()),
            );
        c
    }

    pub(crate) async fn spawn(&mut self) {
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(self.dir.join("server.log"))
            .expect("log file");
        let child = self
            .command()
            .stdout(Stdio::null())
            .stderr(log)
            .spawn()
            .expect("start sved");
        self.child = Some(child);
        assert!(
            wait_healthy(&self.api).await,
            "sved did not come up; see {}",
            self.dir.display()
        );
    }

    /// Its process id, while it runs.
    pub(crate) fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id)
    }

    /// SIGKILL.
    pub(crate) fn kill9(&mut self) {
        if let Some(mut c) = self.child.take() {
            c.kill().expect("kill");
            c.wait().expect("wait");
        }
    }

    /// SIGTERM, and wait for a clean exit.
    pub(crate) fn terminate(&mut self) {
        if let Some(mut c) = self.child.take() {
            let pid = c.id().to_string();
            let ok = Command::new("kill")
                .args(["-TERM", &pid])
                .status()
                .expect("kill -TERM");
            assert!(ok.success());
            let status = c.wait().expect("wait");
            assert!(status.success(), "graceful exit: {status}");
        }
    }

    pub(crate) async fn restart_after_kill(&mut self) {
        self.kill9();
        self.spawn().await;
    }

    /// Creates a session of `model` labelled "durable": (id, token).
    pub(crate) async fn create(&self, model: &Value) -> (String, String) {
        self.create_with(&json!({"model": model, "label": "durable"}))
            .await
    }

    /// GET: the status and the body (`Null` if it is not JSON).
    pub(crate) async fn get(&self, path: &str) -> (u16, Value) {
        let r = self.http.get(self.url(path)).send().await.expect("get");
        let status = r.status().as_u16();
        (status, r.json().await.unwrap_or(Value::Null))
    }
}

impl Drop for Sved {
    fn drop(&mut self) {
        self.kill9();
    }
}

on_both!(
    kill_9_mid_stream_then_resume_loses_no_acknowledged_sample,
    graceful_restart_keeps_sessions_counters_and_history,
    snapshots_compact_the_log_and_restore_exactly,
    a_deleted_session_does_not_come_back,
);

fn last_t(v: &Value) -> Option<f64> {
    v["last_t"].as_f64()
}

/// (a) kill -9 at random points of a WebSocket stream, restart, resume from
/// `last_t`: the acknowledged estimates are those of an uninterrupted replay,
/// and every acknowledged sample survives each crash.
async fn kill_9_mid_stream_then_resume_loses_no_acknowledged_sample(backing: Backing) {
    let mut rng = StdRng::seed_from_u64(20_261_212);
    let model = crate::support::hts_model();
    let samples = crate::support::samples(3_000, 11);
    let expected = crate::support::replay(&model, &samples);
    // Snapshots during the run too, so that restore is snapshot + log.
    let mut server = Sved::start_on(&backing, &["--snapshot-every", "700"]).await;
    let (id, token) = server.create(&model).await;
    let mut acked: Vec<Value> = Vec::new();
    let kills = 4;
    for round in 0..=kills {
        let (status, view) = server.get(&format!("/v1/sessions/{id}")).await;
        assert_eq!(status, 200, "session restored after crash {round}");
        let last = last_t(&view);
        // Every acknowledged sample is covered by last_t.
        if let Some(a) = acked.last() {
            let t = a["t"].as_f64().unwrap();
            assert!(
                last.is_some_and(|l| l >= t),
                "round {round}: {last:?} < {t}"
            );
        }
        // Samples the server logged but whose answer was lost: from history.
        let since = acked.last().map(|a| a["t"].as_f64().unwrap());
        if let (Some(since), Some(last)) = (since, last)
            && last > since
        {
            let (_, missed) = server
                .get(&format!("/v1/sessions/{id}/estimates?since={since}"))
                .await;
            let missed = missed.as_array().unwrap();
            eprintln!(
                "round {round}: {} logged samples were not acknowledged",
                missed.len()
            );
            acked.extend(missed.iter().cloned());
        }
        eprintln!("round {round}: resuming after last_t = {last:?}");
        assert_eq!(view["samples"].as_u64().unwrap() as usize, acked.len());
        let next = samples
            .iter()
            .position(|s| last.is_none_or(|l| s.t > l))
            .unwrap_or(samples.len());
        assert_eq!(next, acked.len(), "resume point");
        let url = format!(
            "ws://127.0.0.1:{}/v1/sessions/{id}/stream?token={token}",
            server.port
        );
        let (mut ws, _) = tokio_tungstenite::connect_async(url).await.expect("ws");
        let kill_after = if round < kills {
            Some(rng.random_range(3..40))
        } else {
            None
        };
        let mut i = next;
        let mut frames = 0;
        while i < samples.len() {
            let n = rng.random_range(1..=25).min(samples.len() - i);
            let text = serde_json::to_string(&samples[i..i + n]).unwrap();
            ws.send(Message::text(text)).await.expect("send");
            frames += 1;
            if kill_after == Some(frames) {
                // The frame in flight may or may not be logged.
                tokio::time::sleep(Duration::from_micros(rng.random_range(0..3_000))).await;
                break;
            }
            let reply = loop {
                match ws.next().await.expect("reply").expect("frame") {
                    Message::Text(t) => break t,
                    _ => continue,
                }
            };
            let v: Value = serde_json::from_str(reply.as_str()).unwrap();
            let arr = v.as_array().expect("estimates, not an error");
            assert_eq!(arr.len(), n);
            acked.extend(arr.iter().cloned());
            i += n;
        }
        if round < kills {
            server.restart_after_kill().await;
        }
    }
    assert_eq!(acked.len(), samples.len());
    for (k, (a, e)) in acked.iter().zip(&expected).enumerate() {
        assert_eq!(a, e, "estimate {k}");
    }
    // A resumed producer sends strictly after last_t; before it is stale.
    let (status, body) = server.post_samples(&id, &token, &samples[..1]).await;
    assert_eq!(status, 409);
    assert_eq!(crate::support::code(&body), "stale_sample");
}

/// (b) SIGTERM and restart keep every session, its counters and history.
async fn graceful_restart_keeps_sessions_counters_and_history(backing: Backing) {
    let mut server = Sved::start_on(&backing, &[]).await;
    let (a, ta) = server.create(&crate::support::hts_model()).await;
    let (b, tb) = server.create(&crate::support::linear_model()).await;
    let (c, tc) = server.create(&crate::support::parametric_model()).await;
    let hts = crate::support::samples(400, 3);
    let lin = crate::support::linear_samples(300);
    for chunk in hts.chunks(37) {
        assert_eq!(server.post_samples(&a, &ta, chunk).await.0, 200);
    }
    for chunk in lin.chunks(1) {
        assert_eq!(server.post_samples(&b, &tb, chunk).await.0, 200);
    }
    for chunk in lin.chunks(7) {
        assert_eq!(server.post_samples(&c, &tc, chunk).await.0, 200);
    }
    // A rejected batch counts.
    assert_eq!(server.post_samples(&a, &ta, &hts[..2]).await.0, 409);
    let r = server
        .http
        .post(server.url("/v1/simulations"))
        .json(&json!({"mass": 70, "duration": 1.0, "speed": 0}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let sim: Value = r.json().await.unwrap();
    let sim = sim["id"].as_str().unwrap().to_string();
    // A parametric model's simulation: truth of its own dimension in the log.
    let r = server
        .http
        .post(server.url("/v1/simulations"))
        .json(&json!({"model": crate::support::parametric_model(), "theta": 1.13, "duration": 2.0, "speed": 0}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let psim: Value = r.json().await.unwrap();
    let psim = psim["id"].as_str().unwrap().to_string();
    for id in [&sim, &psim] {
        for _ in 0..400 {
            let (_, v) = server.get(&format!("/v1/sessions/{id}")).await;
            if v["status"] != "running" {
                break;
            }
            tokio::time::sleep(Duration::from_millis(25)).await;
        }
    }
    let ids = [a.clone(), b.clone(), sim.clone(), c.clone(), psim.clone()];
    let mut before = Vec::new();
    for id in &ids {
        let (_, v) = server.get(&format!("/v1/sessions/{id}")).await;
        let (_, h) = server
            .get(&format!("/v1/sessions/{id}/estimates?limit=1000"))
            .await;
        before.push((v, h));
    }
    assert_eq!(before[2].0["status"], "finished");
    assert_eq!(before[4].0["status"], "finished");
    assert!(before[3].0["latest"]["identification"]["parameter_interval"].is_array());
    assert_eq!(
        before[4].0["latest"]["truth"].as_array().map(Vec::len),
        Some(2)
    );
    assert_eq!(before[0].0["rejected"], 1);
    server.terminate();
    server.spawn().await;
    let (_, list) = server.get("/v1/sessions").await;
    assert_eq!(list.as_array().unwrap().len(), 5);
    for (id, (v0, h0)) in ids.iter().zip(&before) {
        let (_, v) = server.get(&format!("/v1/sessions/{id}")).await;
        let (_, h) = server
            .get(&format!("/v1/sessions/{id}/estimates?limit=1000"))
            .await;
        for key in [
            "id",
            "kind",
            "label",
            "created_at",
            "status",
            "model",
            "samples",
            "rejected",
            "last_t",
            "latest",
            "simulation",
        ] {
            assert_eq!(v[key], v0[key], "{id}: {key}");
        }
        assert_eq!(&h, h0, "{id}: history");
    }
    // The token still works, and only it.
    let more = crate::support::samples(401, 3);
    assert_eq!(server.post_samples(&a, &ta, &more[400..]).await.0, 200);
    assert_eq!(server.post_samples(&a, &tb, &more[400..]).await.0, 403);
    // The parametric session continues exactly as an uninterrupted replay.
    let lin = crate::support::linear_samples(320);
    let (st, next) = server.post_samples(&c, &tc, &lin[300..]).await;
    assert_eq!(st, 200);
    let expected = crate::support::replay(&crate::support::parametric_model(), &lin);
    assert_eq!(next.as_array().unwrap(), &expected[300..]);
    server.terminate();
}

/// (c) Snapshots compact the log; restore from snapshot + log is exact.
async fn snapshots_compact_the_log_and_restore_exactly(backing: Backing) {
    let model = crate::support::hts_model();
    let samples = crate::support::samples(2_300, 5);
    let expected = crate::support::replay(&model, &samples);
    let mut server = Sved::start_on(&backing, &["--snapshot-every", "500"]).await;
    let (id, token) = server.create(&model).await;
    let mut got: Vec<Value> = Vec::new();
    // 2100 samples in 42 batches: snapshots at 500, 1000, 1500, 2000.
    for chunk in samples[..2_100].chunks(50) {
        let (status, v) = server.post_samples(&id, &token, chunk).await;
        assert_eq!(status, 200);
        got.extend(v.as_array().unwrap().iter().cloned());
    }
    server.kill9();
    let stats = backing.stats().await;
    assert_eq!(stats.sessions, 1);
    assert_eq!(stats.snapshots, 1);
    assert_eq!(stats.log, 2, "log compacted up to the snapshot: {stats:?}");
    server.spawn().await;
    let (_, v) = server.get(&format!("/v1/sessions/{id}")).await;
    assert_eq!(v["samples"], 2_100);
    assert_eq!(v["last_t"].as_f64(), Some(samples[2_099].t));
    assert_eq!(v["latest"], expected[2_099]);
    let (_, h) = server
        .get(&format!("/v1/sessions/{id}/estimates?limit=256"))
        .await;
    assert_eq!(h.as_array().unwrap()[..], expected[2_100 - 256..2_100]);
    for chunk in samples[2_100..].chunks(50) {
        let (status, v) = server.post_samples(&id, &token, chunk).await;
        assert_eq!(status, 200);
        got.extend(v.as_array().unwrap().iter().cloned());
    }
    assert_eq!(got, expected);
    // Graceful shutdown snapshots: no log left.
    server.terminate();
    let stats = backing.stats().await;
    assert_eq!(stats.log, 0, "{stats:?}");
    assert_eq!(stats.snapshots, 1);
}

/// (d) A deleted session does not come back.
async fn a_deleted_session_does_not_come_back(backing: Backing) {
    let mut server = Sved::start_on(&backing, &["--snapshot-every", "10"]).await;
    let (a, ta) = server.create(&crate::support::hts_model()).await;
    let (b, tb) = server.create(&crate::support::hts_model()).await;
    let s = crate::support::samples(50, 1);
    assert_eq!(server.post_samples(&a, &ta, &s).await.0, 200);
    assert_eq!(server.post_samples(&b, &tb, &s).await.0, 200);
    let r = server
        .http
        .delete(server.url(&format!("/v1/sessions/{a}")))
        .bearer_auth(&ta)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 204);
    server.restart_after_kill().await;
    assert_eq!(server.get(&format!("/v1/sessions/{a}")).await.0, 404);
    assert_eq!(server.get(&format!("/v1/sessions/{b}")).await.0, 200);
    server.terminate();
    let stats = backing.stats().await;
    assert_eq!(
        stats,
        store::StoreStats {
            sessions: 1,
            log: 0,
            snapshots: 1
        }
    );
}

/// A store that is not a redb database stops the server with a clear error.
#[test]
fn a_corrupt_store_is_a_startup_error() {
    let dir = tempfile::tempdir().expect("tempdir");
    std::fs::write(dir.path().join(store::FILE_NAME), vec![0x5a; 64 << 10]).unwrap();
    let out = sved()
        .args([
            "serve",
            "--no-demo",
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
        ])
        .arg(dir.path())
        .output()
        .expect("run sved");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    let db = dir.path().join(store::FILE_NAME);
    assert!(
        err.contains(&format!("the store at {} is damaged", db.display())),
        "{err}"
    );
}

/// A store file cut short (a disk that filled mid-write, a copy that
/// stopped) makes redb panic on open ("assertion failed:
/// storage.raw_file_len()? >= header.layout().len()"): the server stops
/// with "the store at PATH is damaged" and the reason, no panic report or
/// backtrace.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_truncated_store_is_a_clear_startup_error_not_a_panic() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut server = Sved::start(dir.path(), &[]).await;
    for _ in 0..3 {
        let (id, token) = server.create(&crate::support::hts_model()).await;
        assert_eq!(
            server
                .post_samples(&id, &token, &crate::support::samples(200, 1))
                .await
                .0,
            200
        );
    }
    server.terminate();
    let db = dir.path().join(store::FILE_NAME);
    let len = std::fs::metadata(&db).unwrap().len();
    for cut in [len / 2, 4096, 100] {
        let f = std::fs::OpenOptions::new().write(true).open(&db).unwrap();
        f.set_len(cut).unwrap();
        drop(f);
        let out = server
            .command()
            .env("RUST_BACKTRACE", "1")
            .output()
            .expect("run sved");
        assert!(!out.status.success(), "cut to {cut} bytes");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            err.contains(&format!("the store at {} is damaged", db.display())),
            "cut to {cut}: {err}"
        );
        for noise in ["thread '", "stack backtrace", "RUST_BACKTRACE"] {
            assert!(!err.contains(noise), "cut to {cut}: {err}");
        }
        println!("a store cut to {cut} of {len} bytes: {}", err.trim());
    }
}

/// Replaces the value of `key` in table `table` of the store at `db`.
fn overwrite(db: &Path, table: &str, key: &str, value: &[u8]) -> Vec<u8> {
    use redb::ReadableTable;
    let db = redb::Database::open(db).expect("open the store");
    let def = redb::TableDefinition::<&str, &[u8]>::new(table);
    let txn = db.begin_write().unwrap();
    let old = {
        let mut t = txn.open_table(def).unwrap();
        let old = t.get(key).unwrap().map(|v| v.value().to_vec());
        t.insert(key, value).unwrap();
        old.expect("the key is there")
    };
    txn.commit().unwrap();
    old
}

/// One session's snapshot damaged on disk no longer stops the server: the
/// session is moved to the store's quarantine (kept byte for byte, listed by
/// `GET /v1/quarantine`, counted by `/healthz`, named in the log) and the
/// others are served. Each start tries it again: repaired, it is served
/// again. With `--quarantine-damaged false` a damaged session stops the
/// start, naming it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_damaged_session_is_quarantined_and_the_others_are_served() {
    let dir = tempfile::tempdir().expect("tempdir");
    let db = dir.path().join(store::FILE_NAME);
    let samples = crate::support::samples(300, 2);
    let mut server = Sved::start(dir.path(), &[]).await;
    let mut ids = Vec::new();
    for _ in 0..3 {
        let (id, token) = server.create(&crate::support::hts_model()).await;
        assert_eq!(
            server.post_samples(&id, &token, &samples[..200]).await.0,
            200
        );
        ids.push((id, token));
    }
    // A graceful stop snapshots all three.
    server.terminate();
    let (bad, bad_token) = ids[1].clone();
    let snapshot = overwrite(&db, "snapshots", &bad, b"{\"seq\": 1, \"samples\": ");
    server.spawn().await;
    let (st, h) = server.get("/healthz").await;
    assert_eq!(
        (st, &h["status"], &h["sessions"]),
        (200, &json!("ok"), &json!(2)),
        "{h}"
    );
    assert_eq!(h["quarantined"], 1, "{h}");
    let (st, q) = server.get("/v1/quarantine").await;
    assert_eq!(st, 200);
    let q = q.as_array().unwrap();
    assert_eq!((q.len(), &q[0]["id"]), (1, &json!(bad)), "{q:?}");
    let reason = q[0]["reason"].as_str().unwrap();
    assert!(
        reason.contains(&format!("session {bad}: snapshot")),
        "{reason}"
    );
    assert!(q[0]["quarantined_at"].is_string());
    assert_eq!(server.get(&format!("/v1/sessions/{bad}")).await.0, 404);
    for (id, token) in [&ids[0], &ids[2]] {
        let (_, v) = server.get(&format!("/v1/sessions/{id}")).await;
        assert_eq!(v["samples"], 200, "{v}");
        assert_eq!(
            server.post_samples(id, token, &samples[200..250]).await.0,
            200
        );
    }
    let log = std::fs::read_to_string(dir.path().join("server.log")).unwrap();
    assert!(
        log.lines()
            .any(|l| l.contains(&bad) && l.contains("quarantined")),
        "{log}"
    );
    server.terminate();
    assert_eq!(store::stats(&db).unwrap().sessions, 2);

    // A session already set aside does not stop a strict start.
    server.extra = vec!["--quarantine-damaged".into(), "false".into()];
    server.spawn().await;
    assert_eq!(server.get("/healthz").await.1["quarantined"], 1);
    server.terminate();

    // Repaired in the quarantine: served again at the next start, as it was.
    overwrite(&db, "quarantine_snapshots", &bad, &snapshot);
    server.spawn().await;
    let (st, v) = server.get(&format!("/v1/sessions/{bad}")).await;
    assert_eq!((st, &v["samples"]), (200, &json!(200)), "{v}");
    assert_eq!(server.get("/v1/quarantine").await.1, json!([]));
    assert_eq!(
        server
            .post_samples(&bad, &bad_token, &samples[200..250])
            .await
            .0,
        200
    );
    server.terminate();

    // A live session damaged with --quarantine-damaged false: no start.
    let (strict, _) = &ids[2];
    overwrite(&db, "sessions", strict, b"{");
    let out = server.command().output().expect("run sved");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("holds a damaged session and --quarantine-damaged is off")
            && err.contains(&format!("session {strict}: creation record")),
        "{err}"
    );
    assert_eq!(store::stats(&db).unwrap().sessions, 3, "nothing moved");
}

/// Durable sessions pipeline a producer's frames (the next ones are estimated
/// while earlier ones are logged): many frames sent before any answer is
/// read come back in order, a bad frame among them answered in its place,
/// the estimates equal `sved replay`, and readers see only logged batches.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn pipelined_frames_are_answered_in_order_and_equal_replay() {
    let dir = tempfile::tempdir().unwrap();
    let config = crate::support::Config {
        data_dir: Some(dir.path().to_path_buf()),
        ..crate::support::config()
    };
    let s = crate::support::start(config).await;
    let model = crate::support::hts_model();
    let (id, token) = s.create(&model).await;
    let data = crate::support::samples(400, 3);
    let mut ws = s
        .ws(&format!("/v1/sessions/{id}/stream?token={token}"))
        .await;
    // 40 frames of 10, a bad frame after the 20th; nothing read meanwhile.
    for (k, chunk) in data.chunks(10).enumerate() {
        crate::support::send_text(&mut ws, serde_json::to_string(chunk).unwrap()).await;
        if k == 19 {
            crate::support::send_text(&mut ws, "[{\"t\": \"soon\"}]".into()).await;
        }
        if k == 29 {
            // A single stale sample (answered with a bare error) in the stream.
            let one = &data[5];
            crate::support::send_text(&mut ws, serde_json::to_string(one).unwrap()).await;
        }
    }
    let mut got: Vec<Value> = Vec::new();
    for k in 0..42 {
        let frame = crate::support::next_json(&mut ws).await;
        match k {
            20 => assert_eq!(crate::support::code(&frame), "invalid_sample", "{frame}"),
            31 => assert_eq!(crate::support::code(&frame), "stale_sample", "{frame}"),
            _ => got.extend(frame.as_array().expect("an array").iter().cloned()),
        }
    }
    let want = crate::support::replay(&model, &data);
    assert_eq!(got.len(), want.len());
    assert_eq!(got, want, "pipelined estimates differ from replay");
    let (_, v) = s.get_json(&format!("/v1/sessions/{id}")).await;
    assert_eq!(v["samples"], 400, "{v}");
    assert_eq!(v["last_t"], json!(data[399].t), "{v}");
    let (_, history) = s
        .get_json(&format!("/v1/sessions/{id}/estimates?limit=5"))
        .await;
    assert_eq!(history.as_array().unwrap()[..], want[395..]);
    s.stop().await;
}

//! Nodes of a cluster on one PostgreSQL database (`--node`), reached
//! directly (the proxy's tests are the cluster script's): a node killed
//! mid-stream hands every session to another, which serves it exactly as
//! an uninterrupted replay; a node paused past its leases, its sessions
//! taken over, never writes what it held when it resumes: it serves a
//! session again only by taking it back from the store.

use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::durability::Sved;
use crate::support::postgres;
use crate::support::{code, hts_model, replay, samples};
use sved::wire::Sample;

/// The lease period of the tests' nodes, ms.
const LEASE_MS: u64 = 600;

async fn node(url: &str, name: &str) -> (Sved, tempfile::TempDir) {
    let dir = tempfile::tempdir().unwrap();
    let store = vec![
        "--store".into(),
        url.to_string(),
        "--node".into(),
        name.into(),
    ];
    let lease = LEASE_MS.to_string();
    let s = Sved::start_with(dir.path(), store, &["--lease-ms", &lease]).await;
    (s, dir)
}

async fn database() -> String {
    tokio::task::spawn_blocking(|| postgres::shared().database())
        .await
        .unwrap()
}

/// Posts `batch` to `node` until it is taken (a session held by a dead or
/// paused node is `session_moved` until its lease runs out): the answer
/// and how long it took.
async fn post_until_taken(
    node: &Sved,
    id: &str,
    token: &str,
    batch: &[Sample],
) -> (Value, Duration) {
    let start = Instant::now();
    loop {
        let (status, body) = node.post_samples(id, token, batch).await;
        if status == 200 {
            return (body, start.elapsed());
        }
        assert_eq!((status, code(&body)), (503, "session_moved"), "{body}");
        assert!(
            start.elapsed() < Duration::from_secs(20),
            "never taken over"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_node_hands_every_session_to_another_exactly() {
    let url = database().await;
    let (mut a, _da) = node(&url, "a").await;
    let (b, _db) = node(&url, "b").await;
    let model = hts_model();
    let data = samples(400, 23);
    let expected = replay(&model, &data);
    let mut sessions = Vec::new();
    for _ in 0..12 {
        sessions.push(a.create(&model).await);
    }
    let mut answers: Vec<Vec<Value>> = vec![Vec::new(); sessions.len()];
    for chunk in data[..200].chunks(25) {
        for ((id, token), got) in sessions.iter().zip(&mut answers) {
            let (status, body) = a.post_samples(id, token, chunk).await;
            assert_eq!(status, 200, "{body}");
            got.extend(body.as_array().unwrap().iter().cloned());
        }
    }
    // B cannot have them while A holds them.
    let (id0, token0) = &sessions[0];
    let (status, body) = b.post_samples(id0, token0, &data[200..210]).await;
    assert_eq!((status, code(&body)), (503, "session_moved"), "{body}");
    a.kill9();
    let killed = Instant::now();
    let mut failover = Duration::ZERO;
    for ((id, token), got) in sessions.iter().zip(&mut answers) {
        let (body, _) = post_until_taken(&b, id, token, &data[200..300]).await;
        failover = failover.max(killed.elapsed());
        got.extend(body.as_array().unwrap().iter().cloned());
        let (status, body) = b.post_samples(id, token, &data[300..]).await;
        assert_eq!(status, 200, "{body}");
        got.extend(body.as_array().unwrap().iter().cloned());
    }
    eprintln!(
        "failover: every session served by b {failover:?} after a was killed (lease {LEASE_MS} ms)"
    );
    assert!(
        failover < Duration::from_millis(2 * LEASE_MS + 1_500),
        "failover {failover:?}"
    );
    for (k, got) in answers.iter().enumerate() {
        assert_eq!(got.len(), data.len());
        assert!(
            got == &expected,
            "session {k}: the estimates differ from a replay"
        );
    }
}

fn signal(pid: u32, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &pid.to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_paused_node_never_writes_a_session_taken_over() {
    let url = database().await;
    let (mut a, _da) = node(&url, "a").await;
    let (mut b, _db) = node(&url, "b").await;
    let model = hts_model();
    let data = samples(300, 29);
    let expected = replay(&model, &data);
    let (id, token) = a.create(&model).await;
    assert_eq!(a.post_samples(&id, &token, &data[..100]).await.0, 200);
    let pid = a.pid().unwrap();
    signal(pid, "-STOP");
    tokio::time::sleep(Duration::from_millis(3 * LEASE_MS)).await;
    let (_, took) = post_until_taken(&b, &id, &token, &data[100..150]).await;
    eprintln!("taken over {took:?} after a paused node's lease had run out");
    assert_eq!(b.post_samples(&id, &token, &data[150..200]).await.0, 200);
    signal(pid, "-CONT");
    // A resumes with the session in memory at 100 samples and a lease run
    // out. It never writes that state: it is refused until A has taken the
    // session back from the store (asked for, b lets it go), and then it
    // continues b's history, not its own.
    let (first, took) = post_until_taken(&a, &id, &token, &data[200..201]).await;
    eprintln!("a took the session back {took:?} after it resumed");
    assert_eq!(first.as_array().unwrap()[..], expected[200..201]);
    let (status, rest) = a.post_samples(&id, &token, &data[201..]).await;
    assert_eq!(status, 200, "{rest}");
    assert_eq!(rest.as_array().unwrap()[..], expected[201..]);
    let (status, body) = b.post_samples(&id, &token, &data[299..]).await;
    assert_eq!((status, code(&body)), (503, "session_moved"), "{body}");
    // The log has one history: a third node restores exactly b's.
    a.terminate();
    b.terminate();
    let (c, _dc) = node(&url, "c").await;
    let (status, view) = c.get(&format!("/v1/sessions/{id}")).await;
    assert_eq!(status, 200, "{view}");
    assert_eq!(view["samples"], 300);
    assert_eq!(view["latest"], expected[299]);
    let db = url.rsplit('/').next().unwrap().to_string();
    let pg = postgres::shared();
    let fence = pg.psql(
        &db,
        &format!("SELECT owner || ' ' || fence FROM sved_leases WHERE id = '{id}'"),
    );
    // Created by a (1) and let go, taken by a (2), b (3), a (4), then c
    // (5): every takeover a new fence.
    assert_eq!(fence, "c 5");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_database_that_comes_back_lets_a_node_serve_its_sessions_again() {
    let mut pg = tokio::task::spawn_blocking(postgres::Postgres::start)
        .await
        .unwrap();
    let url = pg.url("postgres");
    let (a, _da) = node(&url, "a").await;
    let model = hts_model();
    let data = samples(300, 31);
    let expected = replay(&model, &data);
    let (id, token) = a.create(&model).await;
    assert_eq!(a.post_samples(&id, &token, &data[..100]).await.0, 200);
    let mut pg = tokio::task::spawn_blocking(move || {
        pg.stop();
        pg
    })
    .await
    .unwrap();
    let (status, body) = a.post_samples(&id, &token, &data[100..150]).await;
    assert_eq!(status, 503, "{body}");
    let pg = tokio::task::spawn_blocking(move || {
        pg.launch();
        pg
    })
    .await
    .unwrap();
    // No restart: once the database is back, the node lets the session go
    // and takes it again from what the store holds (100 samples), so the
    // batch that was refused is taken now and the run is a replay.
    let start = Instant::now();
    let rest = loop {
        let (status, body) = a.post_samples(&id, &token, &data[100..]).await;
        if status == 200 {
            break body;
        }
        assert_eq!(status, 503, "{body}");
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "never served again: {body}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    eprintln!(
        "served again {:?} after the database came back",
        start.elapsed()
    );
    assert_eq!(rest.as_array().unwrap()[..], expected[100..]);
    drop(pg);
}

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

/// Asks `ask` until the session is taken (one held by a dead or paused
/// node is `session_moved` until its lease runs out): the answer and how
/// long it took.
async fn until_taken(mut ask: impl AsyncFnMut() -> (u16, Value)) -> (Value, Duration) {
    let start = Instant::now();
    loop {
        let (status, body) = ask().await;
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

/// Posts `batch` to `node` until it is taken: the answer and how long it
/// took.
async fn post_until_taken(
    node: &Sved,
    id: &str,
    token: &str,
    batch: &[Sample],
) -> (Value, Duration) {
    until_taken(async || node.post_samples(id, token, batch).await).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_node_hands_every_session_to_another_exactly() {
    let url = postgres::fresh_database().await;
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
    let url = postgres::fresh_database().await;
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
    // a's lease runs out after it stops, if c came up before that.
    let path = format!("/v1/sessions/{id}");
    let (view, _) = until_taken(async || c.get(&path).await).await;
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
    let pg = postgres::Postgres::start_off_runtime().await;
    let url = pg.url("postgres");
    let (a, _da) = node(&url, "a").await;
    let model = hts_model();
    let data = samples(300, 31);
    let expected = replay(&model, &data);
    let (id, token) = a.create(&model).await;
    assert_eq!(a.post_samples(&id, &token, &data[..100]).await.0, 200);
    let pg = pg.set_running(false).await;
    let (status, body) = a.post_samples(&id, &token, &data[100..150]).await;
    assert_eq!(status, 503, "{body}");
    let pg = pg.set_running(true).await;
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

/// The session list from any node is the cluster's: every session once, in
/// creation order, page by page; the node's own in full, the others'
/// without the counters that live on their node, and with that node (none
/// for a session no node holds). A simulation whose node was killed shows
/// as interrupted, as a takeover would restore it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_session_list_from_any_node_is_the_clusters() {
    let url = postgres::fresh_database().await;
    let (mut a, _da) = node(&url, "a").await;
    let (b, _db) = node(&url, "b").await;
    let model = hts_model();
    let data = samples(20, 31);
    let mut made = Vec::new();
    for k in 0..7 {
        made.push(if k % 2 == 0 { &a } else { &b }.create(&model).await);
    }
    // a serves the first three, b the next two, no node the last two.
    for (k, (id, token)) in made.iter().enumerate().take(5) {
        let (status, body) = if k < 3 { &a } else { &b }
            .post_samples(id, token, &data)
            .await;
        assert_eq!(status, 200, "{body}");
    }
    let r = a
        .http
        .post(a.url("/v1/simulations"))
        .json(&serde_json::json!({"mass": 70, "duration": 600.0}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 201);
    let sim = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_string();
    let mut ids: Vec<String> = made.iter().map(|(id, _)| id.clone()).collect();
    ids.push(sim.clone());

    let spec = crate::openapi::spec();
    let mut lists = Vec::new();
    for (from, me) in [(&b, "b"), (&a, "a")] {
        let (listed, pages) = from.list_all(3).await;
        let got: Vec<&str> = listed.iter().map(|v| v["id"].as_str().unwrap()).collect();
        assert_eq!((got, pages), (ids.iter().map(String::as_str).collect(), 3));
        for (k, v) in listed.iter().enumerate() {
            let node = match k {
                0..3 | 7 => Some("a"),
                3..5 => Some("b"),
                _ => None,
            };
            assert_eq!(v["node"].as_str(), node, "from {me}: {v}");
            let own = node == Some(me);
            assert_eq!(v.get("samples").is_some(), own, "from {me}: {v}");
            let schema = if own { "Session" } else { "StoredSession" };
            crate::openapi::assert_valid(&spec, schema, v);
            if own && k < 5 {
                assert_eq!(v["samples"], 20, "from {me}: {v}");
            }
            let (kind, label) = match k {
                7 => ("simulation", Value::Null),
                _ => ("estimator", Value::from("durable")),
            };
            assert_eq!(
                (&v["kind"], &v["label"]),
                (&Value::from(kind), &label),
                "{v}"
            );
            assert_eq!(v["status"], "running", "{v}");
        }
        lists.push(listed);
    }
    // What a node shows of another's session is what that node shows of it.
    for (theirs, own) in lists[0].iter().zip(&lists[1]) {
        for field in [
            "created_at",
            "model",
            "epoch",
            "links",
            "diagnostics",
            "reorder_window",
        ] {
            assert_eq!(theirs[field], own[field], "{field}: {theirs} and {own}");
        }
    }

    a.kill9();
    tokio::time::sleep(Duration::from_millis(2 * LEASE_MS + 200)).await;
    let (listed, _) = b.list_all(100).await;
    assert_eq!(listed.len(), 8);
    for v in &listed[..3] {
        assert_eq!(v["node"], Value::Null, "{v}");
    }
    assert_eq!(listed[7]["status"], "interrupted", "{}", listed[7]);
}

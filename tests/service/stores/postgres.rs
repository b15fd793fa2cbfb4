//! The binary on PostgreSQL (`--store`): bad configuration stops it at start
//! with a clear message (never the password); the schema is created at the
//! first start and one newer than the server knows is refused; a database
//! that goes away while it runs gives 503 `storage_unavailable`, the server
//! commits again once it is back, and no acknowledged sample is lost.

use std::io::Read;
use std::process::Stdio;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

use super::Backing;
use crate::durability::Sved;
use crate::support::postgres::{self, Postgres};
use crate::support::serve_command;

/// `sved serve --store url`, which must exit: its status and stderr.
fn exits(url: &str) -> (std::process::ExitStatus, String) {
    let mut child = serve_command()
        .args(["--store", url])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start sved");
    let deadline = Instant::now() + Duration::from_secs(60);
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("sved --store {url} did not stop");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let mut err = String::new();
    child
        .stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();
    (status, err)
}

#[test]
fn an_unreachable_database_or_a_bad_url_stops_the_server_with_a_clear_message() {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let (status, err) = exits(&format!("postgres://sved:hunter2@127.0.0.1:{port}/fleet"));
    assert!(!status.success());
    assert!(
        err.contains(&format!(
            "cannot reach the PostgreSQL store at 127.0.0.1:{port}/fleet"
        )),
        "{err}"
    );
    assert!(err.contains("refused"), "the driver's reason: {err}");
    assert!(
        !err.contains("hunter2"),
        "the password is never shown: {err}"
    );
    let (status, err) = exits("mysql://sved@127.0.0.1/fleet");
    assert!(!status.success());
    assert!(
        err.contains("--store: not a PostgreSQL connection URL"),
        "{err}"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_schema_is_made_at_first_start_and_a_newer_one_is_refused() {
    let b = Backing::postgres().await;
    let Backing::Postgres(url, _) = &b else {
        unreachable!()
    };
    let db = url.rsplit('/').next().unwrap().to_string();
    let mut server = Sved::start_on(&b, &[]).await;
    server.terminate();
    let pg = postgres::shared();
    assert_eq!(pg.psql(&db, "SELECT version FROM sved_schema"), "3");
    // A second start finds it current and changes nothing.
    let (id, token) = server_with_a_session(&mut server).await;
    server.terminate();
    assert_eq!(pg.psql(&db, "SELECT count(*) FROM sved_schema"), "1");
    // A database at version 1 (before the leases and the list's order) is
    // migrated, its sessions kept and put in the list's order.
    pg.psql(
        &db,
        "DROP TABLE sved_leases; ALTER TABLE sved_sessions DROP COLUMN created_ns; \
         DROP FUNCTION sved_created_ns; UPDATE sved_schema SET version = 1",
    );
    server.spawn().await;
    server.terminate();
    assert_eq!(pg.psql(&db, "SELECT version FROM sved_schema"), "3");
    assert_eq!(pg.psql(&db, "SELECT count(*) FROM sved_leases"), "0");
    let created = pg.psql(&db, "SELECT created_ns FROM sved_sessions");
    let record = pg.psql(
        &db,
        "SELECT convert_from(record, 'UTF8') FROM sved_sessions",
    );
    let record: serde_json::Value = serde_json::from_str(&record).unwrap();
    assert_eq!(created, record["created_at_ns"].to_string());
    server.spawn().await;
    let (status, view) = server.get(&format!("/v1/sessions/{id}")).await;
    assert_eq!((status, &view["samples"]), (200, &json!(10)));
    assert_eq!(
        server
            .post_samples(&id, &token, &crate::support::samples(11, 1)[10..])
            .await
            .0,
        200
    );
    server.terminate();
    pg.psql(&db, "UPDATE sved_schema SET version = 99");
    let url = url.clone();
    let (status, err) = tokio::task::spawn_blocking(move || exits(&url))
        .await
        .unwrap();
    assert!(!status.success());
    assert!(
        err.contains("has schema version 99; this sved knows versions up to 3"),
        "{err}"
    );
}

/// Starts `server` and makes a session of 10 samples in it: (id, token).
async fn server_with_a_session(server: &mut Sved) -> (String, String) {
    server.spawn().await;
    let (id, token) = server.create(&crate::support::hts_model()).await;
    let s = crate::support::samples(10, 1);
    assert_eq!(server.post_samples(&id, &token, &s).await.0, 200);
    (id, token)
}

/// `/healthz`: its status and `store` field.
async fn health(server: &Sved) -> (u16, Value) {
    let (status, h) = server.get("/healthz").await;
    (status, h["store"].clone())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_database_that_goes_away_answers_503_and_loses_no_acknowledged_sample() {
    let pg = Postgres::start_off_runtime().await;
    let url = pg.url("postgres");
    let dir = tempfile::tempdir().unwrap();
    let b = Backing::Postgres(url, dir);
    let mut server = Sved::start_on(&b, &[]).await;
    let model = crate::support::hts_model();
    let samples = crate::support::samples(300, 7);
    let expected = crate::support::replay(&model, &samples);
    let (id, token) = server.create(&model).await;
    for chunk in samples[..100].chunks(20) {
        assert_eq!(server.post_samples(&id, &token, chunk).await.0, 200);
    }
    let pg = pg.set_running(false).await;
    // Not acknowledged: 503 storage_unavailable, and it is not applied.
    let (status, body) = server.post_samples(&id, &token, &samples[100..120]).await;
    assert_eq!(status, 503, "{body}");
    assert_eq!(crate::support::code(&body), "storage_unavailable");
    let (status, store) = health(&server).await;
    assert_eq!((status, store), (503, json!("failed")));
    let (_, view) = server.get(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["samples"], 100);
    let r = server
        .http
        .post(server.url("/v1/sessions"))
        .json(&json!({"model": model}))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 503, "no session is created without the store");
    // Back: the next commit succeeds (the pool makes a new connection).
    let pg = pg.set_running(true).await;
    let (other, other_token) = server.create(&model).await;
    assert_eq!(
        server
            .post_samples(&other, &other_token, &samples[..10])
            .await
            .0,
        200
    );
    assert_eq!(health(&server).await, (200, json!("ok")));
    // The session whose batch failed restores from the store: exactly what
    // was acknowledged, and it continues as an uninterrupted replay.
    server.restart_after_kill().await;
    let (_, view) = server.get(&format!("/v1/sessions/{id}")).await;
    assert_eq!(view["samples"], 100);
    assert_eq!(view["latest"], expected[99]);
    let (status, rest) = server.post_samples(&id, &token, &samples[100..]).await;
    assert_eq!(status, 200, "{rest}");
    assert_eq!(rest.as_array().unwrap()[..], expected[100..]);
    let (_, view) = server.get(&format!("/v1/sessions/{other}")).await;
    assert_eq!(view["samples"], 10);
    server.terminate();
    drop(pg);
}

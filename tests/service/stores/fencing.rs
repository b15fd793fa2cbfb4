//! The fence check of a cluster node's commits, on the store's handle: a
//! session whose lease another node has taken (a newer fence) gets none of
//! this node's writes again, whether its group is appends only (one
//! statement) or mixed (one transaction), and the other sessions of the
//! same group are committed.

use std::time::Duration;

use crate::support::postgres;
use crate::support::store::{Node, Opened, Store, StoreError};

const A: &str = "00000000000000aa";
const B: &str = "00000000000000bb";
const C: &str = "00000000000000cc";

/// A creation record as the server writes it (for the list's order).
fn record(id: &str) -> Vec<u8> {
    format!("{{\"id\":\"{id}\",\"created_at_ns\":1}}").into_bytes()
}

/// The store of node `name` on database `url`, its writer grouping what
/// arrives within `interval`.
async fn open(url: &str, name: &str, interval: Duration) -> Store {
    let (url, name) = (url.to_string(), name.to_string());
    tokio::task::spawn_blocking(move || {
        let node = Node {
            name,
            lease: Duration::from_secs(30),
        };
        let opened = Opened::postgres(&url, Some(node)).expect("open");
        opened.start(interval).expect("start")
    })
    .await
    .expect("open task")
}

fn psql(db: &str, sql: &str) -> String {
    postgres::shared().psql(db, sql)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_session_taken_over_gets_no_write_of_the_old_owner() {
    let url = postgres::fresh_database().await;
    let db = url.rsplit('/').next().unwrap().to_string();
    let store = open(&url, "a", Duration::from_millis(100)).await;
    for id in [A, B, C] {
        store.create(id, record(id)).await.expect("create");
        store
            .fenced(1)
            .append(id, 1, b"one".to_vec())
            .await
            .expect("append");
    }
    // Another node takes B over, then C.
    let take = |id: &str| {
        let sql = format!("UPDATE sved_leases SET owner = 'b', fence = 2 WHERE id = '{id}'");
        psql(&db, &sql)
    };
    take(B);

    // Appends only, one group: A's is committed, B's left out.
    let a2 = store.fenced(1).append_later(A, 2, b"two".to_vec());
    let b2 = store.fenced(1).append(B, 2, b"two".to_vec()).await;
    assert!(matches!(b2, Err(StoreError::Fenced)), "{b2:?}");
    assert!(a2.await.expect("answered").is_ok());
    // Mixed, one group: a snapshot of A with appends of A and C.
    take(C);
    let a3 = store.fenced(1).append_later(A, 3, b"three".to_vec());
    store.fenced(1).snapshot_later(A, 2, b"snap".to_vec());
    let c2 = store.fenced(1).append(C, 2, b"two".to_vec()).await;
    assert!(matches!(c2, Err(StoreError::Fenced)), "{c2:?}");
    assert!(a3.await.expect("answered").is_ok());
    store.barrier().await.expect("barrier");

    let log = |id: &str| {
        psql(
            &db,
            &format!(
                "SELECT string_agg(seq::text, ',' ORDER BY seq) FROM sved_log WHERE id = '{id}'"
            ),
        )
    };
    assert_eq!(log(A), "3", "A: the snapshot compacted 1 and 2");
    assert_eq!(log(B), "1", "B: nothing after the takeover");
    assert_eq!(log(C), "1", "C: nothing after the takeover");
    let snapshot = psql(
        &db,
        &format!("SELECT convert_from(snapshot, 'UTF8') FROM sved_snapshots WHERE id = '{A}'"),
    );
    assert_eq!(snapshot, "snap");
    // The new owner writes on at its fence.
    let b = open(&url, "b", Duration::from_millis(2)).await;
    b.fenced(2)
        .append(B, 2, b"theirs".to_vec())
        .await
        .expect("new owner");
    assert_eq!(log(B), "1,2");
    store.close().await;
    b.close().await;
}

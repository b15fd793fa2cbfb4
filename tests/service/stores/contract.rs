//! The store's contract, on the handle a server uses: what is acknowledged
//! comes back bit for bit after a close and an open; a snapshot compacts
//! the log it covers, in the same commit; a deleted session's records are
//! gone and its later writes dropped; a group of writes sent without
//! waiting is acknowledged whole, in order; the quarantine keeps a session's
//! records and gives them back; a closed store says so.

use std::collections::BTreeMap;
use std::time::{Duration, SystemTime};

use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

use super::{Backing, on_both};
use crate::support::store::{Quarantined, Store, StoreError, StoreStats, StoredSession};

on_both!(
    acknowledged_writes_come_back_bit_for_bit,
    a_snapshot_compacts_the_log_it_covers,
    a_deleted_session_is_gone_and_its_later_writes_dropped,
    writes_sent_without_waiting_are_committed_together_in_order,
    the_quarantine_keeps_a_session_and_gives_it_back,
    a_closed_store_refuses_writes,
);

/// What a test expects the store to hold: id → (record, snapshot, log).
type Expected = BTreeMap<String, (Vec<u8>, Option<Vec<u8>>, BTreeMap<u64, Vec<u8>>)>;

/// Random bytes, not always UTF-8 nor JSON: the store keeps bytes.
fn bytes(rng: &mut StdRng, max: usize) -> Vec<u8> {
    let n = rng.random_range(0..=max);
    (0..n).map(|_| rng.random()).collect()
}

/// Opens the store and starts its writer: the store and what it holds.
async fn open(b: &Backing) -> (Store, Vec<StoredSession>) {
    open_with(b, Duration::from_millis(2)).await
}

/// [`open`] with the writer's commit interval.
async fn open_with(b: &Backing, interval: Duration) -> (Store, Vec<StoredSession>) {
    let mut opened = b.open().await.expect("open");
    let sessions = std::mem::take(&mut opened.sessions);
    let store = off_runtime(move || opened.start(interval).expect("start")).await;
    (store, sessions)
}

/// Runs `f` where a backend may block (as the server opens its store).
async fn off_runtime<T: Send + 'static>(f: impl FnOnce() -> T + Send + 'static) -> T {
    tokio::task::spawn_blocking(f).await.expect("blocking task")
}

fn held(sessions: Vec<StoredSession>) -> Expected {
    sessions
        .into_iter()
        .map(|s| {
            let log = s.log.into_iter().collect();
            (s.id, (s.record, s.snapshot, log))
        })
        .collect()
}

async fn acknowledged_writes_come_back_bit_for_bit(b: Backing) {
    let mut rng = StdRng::seed_from_u64(19);
    let (store, sessions) = open(&b).await;
    assert!(sessions.is_empty());
    let mut expected = Expected::new();
    for k in 0..5 {
        let id = format!("s{k}-{}", rng.random::<u32>());
        let record = bytes(&mut rng, 3_000);
        store.create(&id, record.clone()).await.expect("create");
        let mut log = BTreeMap::new();
        for seq in 1..=rng.random_range(0..60u64) {
            let batch = bytes(&mut rng, 20_000);
            store.append(&id, seq, batch.clone()).await.expect("append");
            log.insert(seq, batch);
        }
        expected.insert(id, (record, None, log));
    }
    // A large entry (a batch of thousands of samples) and an empty one.
    let id = expected.keys().next().unwrap().clone();
    let e = expected.get_mut(&id).unwrap();
    let seq = e.2.keys().last().copied().unwrap_or(0) + 1;
    let big: Vec<u8> = (0..3 << 20).map(|i| (i % 251) as u8).collect();
    store.append(&id, seq, big.clone()).await.unwrap();
    store.append(&id, seq + 1, Vec::new()).await.unwrap();
    e.2.insert(seq, big);
    e.2.insert(seq + 1, Vec::new());
    store.close().await;
    let (store, sessions) = open(&b).await;
    assert_eq!(held(sessions), expected);
    store.close().await;
    let logged: usize = expected.values().map(|e| e.2.len()).sum();
    assert_eq!(
        b.stats().await,
        StoreStats {
            sessions: 5,
            log: logged as u64,
            snapshots: 0
        }
    );
}

async fn a_snapshot_compacts_the_log_it_covers(b: Backing) {
    let (store, _) = open(&b).await;
    store.create("a", b"record a".to_vec()).await.unwrap();
    store.create("b", b"record b".to_vec()).await.unwrap();
    for seq in 1..=10 {
        store.append("a", seq, vec![seq as u8]).await.unwrap();
        store.append("b", seq, vec![100 + seq as u8]).await.unwrap();
    }
    store.snapshot("a", 6, b"snap 6".to_vec()).await.unwrap();
    // A later snapshot replaces it; the log after it stays.
    store.snapshot("a", 8, b"snap 8".to_vec()).await.unwrap();
    store.close().await;
    assert_eq!(
        b.stats().await,
        StoreStats {
            sessions: 2,
            log: 2 + 10,
            snapshots: 1
        }
    );
    let (store, sessions) = open(&b).await;
    let got = held(sessions);
    let a = &got["a"];
    assert_eq!(a.1.as_deref(), Some(&b"snap 8"[..]));
    assert_eq!(a.2.keys().copied().collect::<Vec<_>>(), [9, 10]);
    assert_eq!(got["b"].1, None);
    assert_eq!(got["b"].2.len(), 10);
    // A snapshot sent without waiting is behind the appends sent before it.
    for seq in 11..=20 {
        drop(store.append_later("b", seq, vec![seq as u8]));
    }
    store.snapshot_later("b", 20, b"snap b".to_vec());
    store.barrier().await.unwrap();
    store.close().await;
    let (store, sessions) = open(&b).await;
    let got = held(sessions);
    assert_eq!(got["b"].1.as_deref(), Some(&b"snap b"[..]));
    assert!(got["b"].2.is_empty());
    store.close().await;
}

async fn a_deleted_session_is_gone_and_its_later_writes_dropped(b: Backing) {
    let (store, _) = open(&b).await;
    store.create("gone", b"r".to_vec()).await.unwrap();
    store.create("kept", b"k".to_vec()).await.unwrap();
    for seq in 1..=5 {
        store.append("gone", seq, b"x".to_vec()).await.unwrap();
        store.append("kept", seq, b"y".to_vec()).await.unwrap();
    }
    store.snapshot("gone", 3, b"s".to_vec()).await.unwrap();
    store.delete("gone").await.unwrap();
    // Writes for a session without a record are acknowledged and dropped.
    store.append("gone", 6, b"late".to_vec()).await.unwrap();
    store.snapshot("gone", 6, b"late".to_vec()).await.unwrap();
    store.append("never", 1, b"?".to_vec()).await.unwrap();
    store.close().await;
    let (store, sessions) = open(&b).await;
    let got = held(sessions);
    assert_eq!(got.keys().collect::<Vec<_>>(), ["kept"]);
    store.close().await;
    assert_eq!(
        b.stats().await,
        StoreStats {
            sessions: 1,
            log: 5,
            snapshots: 0
        }
    );
}

async fn writes_sent_without_waiting_are_committed_together_in_order(b: Backing) {
    // A long interval: the writer gathers what arrives into few commits.
    let (store, _) = open_with(&b, Duration::from_millis(50)).await;
    let ids: Vec<String> = (0..50).map(|k| format!("g{k}")).collect();
    for id in &ids {
        store.create_later(id, id.as_bytes().to_vec());
    }
    let mut acks = Vec::new();
    for seq in 1..=40u64 {
        for id in &ids {
            let entry = format!("{id}:{seq}").into_bytes();
            acks.push(store.append_later(id, seq, entry));
        }
    }
    let started = std::time::Instant::now();
    for ack in acks {
        ack.await.expect("answered").expect("committed");
    }
    eprintln!(
        "2,000 appends of 50 sessions committed in {:?}",
        started.elapsed()
    );
    store.close().await;
    let (store, sessions) = open(&b).await;
    let got = held(sessions);
    assert_eq!(got.len(), 50);
    for id in &ids {
        let (record, snapshot, log) = &got[id];
        assert_eq!(record, id.as_bytes());
        assert_eq!(snapshot, &None);
        let want: BTreeMap<u64, Vec<u8>> = (1..=40)
            .map(|s| (s, format!("{id}:{s}").into_bytes()))
            .collect();
        assert_eq!(log, &want, "{id}");
    }
    store.close().await;
}

async fn the_quarantine_keeps_a_session_and_gives_it_back(b: Backing) {
    let (store, _) = open(&b).await;
    store.create("bad", b"not a record".to_vec()).await.unwrap();
    store.create("good", b"fine".to_vec()).await.unwrap();
    for seq in 1..=4 {
        store.append("bad", seq, vec![seq as u8; 7]).await.unwrap();
    }
    store.snapshot("bad", 2, b"snap".to_vec()).await.unwrap();
    store.close().await;
    let mut opened = b.open().await.unwrap();
    let before = held(std::mem::take(&mut opened.sessions));
    let since = SystemTime::UNIX_EPOCH + Duration::from_secs(1_800_000_000);
    let q = Quarantined {
        id: "bad".into(),
        reason: "creation record: expected value at line 1 column 1".into(),
        since,
    };
    let qq = q.clone();
    let opened = off_runtime(move || {
        opened.quarantine(qq).unwrap();
        opened
    })
    .await;
    assert_eq!(opened.reason("bad"), Some(&q));
    off_runtime(move || opened.start(Duration::ZERO).unwrap())
        .await
        .close()
        .await;
    assert_eq!(
        b.stats().await,
        StoreStats {
            sessions: 1,
            log: 0,
            snapshots: 0
        },
        "the live tables hold only the good session"
    );
    // The next start finds it quarantined, records intact, reason kept.
    let mut opened = b.open().await.unwrap();
    assert_eq!(
        held(std::mem::take(&mut opened.sessions))
            .keys()
            .collect::<Vec<_>>(),
        ["good"]
    );
    let quarantined = held(std::mem::take(&mut opened.quarantined));
    assert_eq!(quarantined["bad"], before["bad"]);
    assert_eq!(opened.reason("bad"), Some(&q));
    let opened = off_runtime(move || {
        opened.release("bad").unwrap();
        opened
    })
    .await;
    assert_eq!(opened.reason("bad"), None);
    let store = off_runtime(move || opened.start(Duration::ZERO).unwrap()).await;
    assert!(store.quarantined().is_empty());
    // Released, it is live again: it takes writes.
    store.append("bad", 5, b"five".to_vec()).await.unwrap();
    store.close().await;
    let (store, sessions) = open(&b).await;
    let got = held(sessions);
    assert_eq!(got["bad"].1, before["bad"].1);
    assert_eq!(got["bad"].2.keys().copied().collect::<Vec<_>>(), [3, 4, 5]);
    store.close().await;
}

async fn a_closed_store_refuses_writes(b: Backing) {
    let (store, _) = open(&b).await;
    store.create("s", b"r".to_vec()).await.unwrap();
    store.close().await;
    assert!(matches!(
        store.append("s", 1, b"x".to_vec()).await,
        Err(StoreError::Closed | StoreError::WriterStopped)
    ));
    assert!(matches!(store.barrier().await, Err(StoreError::Closed)));
    assert!(!store.state().can_commit());
}

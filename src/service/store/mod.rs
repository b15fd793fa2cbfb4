//! The durable store (`--data-dir`): one redb database, `DIR/sved.redb`,
//! owned by one writer thread that commits with group commit.
//!
//! - [`tables`]: what the database holds; [`open`]: opening and reading it,
//!   and what goes wrong; [`quarantine`]: sessions whose records do not
//!   restore, set aside; [`health`]: whether the store can commit;
//!   [`unwind`]: a panic inside redb, caught.
//!
//! Every command sent to the writer is acknowledged only once the write
//! transaction holding it has been committed with `Durability::Immediate`
//! (fsync). The writer gathers the commands that arrive within the commit
//! interval (or until a size threshold) into one transaction: one fsync for
//! all of them. A snapshot and the deletion of the log entries it covers are
//! in the same transaction, so the log is compacted only once the snapshot
//! is durable.

pub mod health;
pub mod open;
pub mod quarantine;
pub mod tables;
pub mod unwind;

use std::collections::HashSet;
use std::sync::mpsc::{self, RecvTimeoutError, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use redb::{Database, Durability};
use tokio::sync::oneshot;

pub use health::StoreState;
pub use open::{Damage, OpenError, Opened, db_path, stats};
pub use quarantine::Quarantined;

use health::Health;
use tables::LIVE;

/// The file name of the database inside the data directory.
pub const FILE_NAME: &str = "sved.redb";

/// Most commands in one transaction.
const MAX_GROUP: usize = 8_192;
/// Most payload bytes in one transaction.
const MAX_GROUP_BYTES: usize = 16 << 20;

/// Why a write to the running store failed. Cloned to every command of a
/// failed transaction, so redb's error (not `Clone`) is shared.
#[derive(Clone, Debug, thiserror::Error)]
pub enum StoreError {
    /// The store was closed (the server is stopping).
    #[error("the store is closed")]
    Closed,
    /// The writer thread ended before it answered.
    #[error("the store writer stopped")]
    WriterStopped,
    /// An earlier batch of the session failed: the log would have a gap.
    #[error("an earlier batch of this session could not be logged")]
    EarlierBatchFailed,
    /// The transaction holding the command did not commit.
    #[error("store commit")]
    Commit(#[source] Arc<redb::Error>),
    /// redb panicked inside the transaction (caught; see [`unwind`]).
    #[error("store commit: redb panicked: {0}")]
    Panicked(String),
    /// Opening or reading the store outside the server ([`stats`]).
    #[error("{what}")]
    Read {
        /// "opening the store" or "reading the store".
        what: &'static str,
        /// redb's account.
        #[source]
        source: Arc<redb::Error>,
    },
}

impl StoreError {
    fn read(what: &'static str, e: impl Into<redb::Error>) -> Self {
        StoreError::Read {
            what,
            source: Arc::new(e.into()),
        }
    }
}

type Ack = oneshot::Sender<Result<(), StoreError>>;

enum Cmd {
    Create {
        id: String,
        record: Vec<u8>,
    },
    Append {
        id: String,
        seq: u64,
        batch: Vec<u8>,
    },
    Snapshot {
        id: String,
        seq: u64,
        snapshot: Vec<u8>,
    },
    Delete {
        id: String,
    },
    Barrier,
}

impl Cmd {
    /// The session a log write is for (appends and snapshots).
    fn session(&self) -> Option<&str> {
        match self {
            Cmd::Append { id, .. } | Cmd::Snapshot { id, .. } => Some(id),
            _ => None,
        }
    }

    fn size(&self) -> usize {
        match self {
            Cmd::Create { record, .. } => record.len(),
            Cmd::Append { batch, .. } => batch.len(),
            Cmd::Snapshot { snapshot, .. } => snapshot.len(),
            Cmd::Delete { .. } | Cmd::Barrier => 0,
        }
    }
}

enum Msg {
    Cmd(Cmd, Option<Ack>),
    Stop,
}

/// One session as stored.
pub struct StoredSession {
    /// Its id.
    pub id: String,
    /// Its creation record.
    pub record: Vec<u8>,
    /// Its latest snapshot, if any.
    pub snapshot: Option<Vec<u8>>,
    /// Its log entries, in seq order: (seq, batch).
    pub log: Vec<(u64, Vec<u8>)>,
}

/// Entries per table (tests, diagnostics).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StoreStats {
    /// Sessions.
    pub sessions: u64,
    /// Log entries (batches) of all sessions.
    pub log: u64,
    /// Snapshots.
    pub snapshots: u64,
}

struct Inner {
    tx: Mutex<Option<mpsc::Sender<Msg>>>,
    join: Mutex<Option<JoinHandle<()>>>,
    health: Arc<Health>,
    quarantined: Mutex<Vec<Quarantined>>,
}

/// A handle on the writer thread (cheap to clone).
#[derive(Clone)]
pub struct Store(Arc<Inner>);

impl std::fmt::Debug for Store {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Store")
    }
}

impl Store {
    /// A handle whose commands wait in `tx` until [`Store::started`].
    fn unstarted(tx: mpsc::Sender<Msg>) -> Self {
        Store(Arc::new(Inner {
            tx: Mutex::new(Some(tx)),
            join: Mutex::new(None),
            health: Arc::new(Health::default()),
            quarantined: Mutex::new(Vec::new()),
        }))
    }

    /// The writer runs as `join`; `quarantined` are set aside.
    fn started(&self, join: JoinHandle<()>, quarantined: Vec<Quarantined>) {
        *self.0.join.lock().unwrap_or_else(|e| e.into_inner()) = Some(join);
        *self.0.quarantined.lock().unwrap_or_else(|e| e.into_inner()) = quarantined;
    }

    /// Whether the store can commit now (as its last commit found).
    pub fn state(&self) -> StoreState {
        let closed = self
            .0
            .tx
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .is_none();
        let ended = self
            .0
            .join
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .as_ref()
            .is_none_or(JoinHandle::is_finished);
        if closed || ended {
            return StoreState::Stopped;
        }
        match self.0.health.failure() {
            Some(f) => StoreState::Failed(f),
            None => StoreState::Ok,
        }
    }

    /// The sessions set aside at start, and why.
    pub fn quarantined(&self) -> Vec<Quarantined> {
        self.0
            .quarantined
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    fn send(&self, cmd: Cmd, ack: Option<Ack>) -> bool {
        let tx = self.0.tx.lock().unwrap_or_else(|e| e.into_inner());
        match tx.as_ref() {
            Some(tx) => tx.send(Msg::Cmd(cmd, ack)).is_ok(),
            None => false,
        }
    }

    async fn call(&self, cmd: Cmd) -> Result<(), StoreError> {
        let (ack, done) = oneshot::channel();
        if !self.send(cmd, Some(ack)) {
            return Err(StoreError::Closed);
        }
        done.await
            .unwrap_or_else(|_| Err(StoreError::WriterStopped))
    }

    /// Records a new session; resolves once durable.
    pub async fn create(&self, id: &str, record: Vec<u8>) -> Result<(), StoreError> {
        self.call(Cmd::Create {
            id: id.to_string(),
            record,
        })
        .await
    }

    /// Records a new session without waiting (the commands that follow are
    /// committed after it, in the same or a later transaction).
    pub fn create_later(&self, id: &str, record: Vec<u8>) {
        self.send(
            Cmd::Create {
                id: id.to_string(),
                record,
            },
            None,
        );
    }

    /// Appends batch `seq` of session `id` to the log; resolves once durable.
    /// Batches of a session whose record is gone (deleted) are dropped.
    pub async fn append(&self, id: &str, seq: u64, batch: Vec<u8>) -> Result<(), StoreError> {
        self.append_later(id, seq, batch)
            .await
            .unwrap_or_else(|_| Err(StoreError::WriterStopped))
    }

    /// [`Store::append`] without waiting: the receiver gets the outcome once
    /// the batch is durable (or refused; closed if the store has stopped).
    /// After a failed commit, later batches of the same sessions are refused,
    /// so that the log never has a gap.
    pub fn append_later(
        &self,
        id: &str,
        seq: u64,
        batch: Vec<u8>,
    ) -> oneshot::Receiver<Result<(), StoreError>> {
        let (ack, done) = oneshot::channel();
        // Dropped unsent if the store is closed: the receiver then says so.
        self.send(
            Cmd::Append {
                id: id.to_string(),
                seq,
                batch,
            },
            Some(ack),
        );
        done
    }

    /// Stores a snapshot covering the log up to `seq` and deletes those log
    /// entries, in one transaction; without waiting.
    pub fn snapshot_later(&self, id: &str, seq: u64, snapshot: Vec<u8>) {
        self.send(
            Cmd::Snapshot {
                id: id.to_string(),
                seq,
                snapshot,
            },
            None,
        );
    }

    /// [`Store::snapshot_later`], resolving once durable.
    pub async fn snapshot(&self, id: &str, seq: u64, snapshot: Vec<u8>) -> Result<(), StoreError> {
        self.call(Cmd::Snapshot {
            id: id.to_string(),
            seq,
            snapshot,
        })
        .await
    }

    /// Deletes every record of session `id`; resolves once durable.
    pub async fn delete(&self, id: &str) -> Result<(), StoreError> {
        self.call(Cmd::Delete { id: id.to_string() }).await
    }

    /// Deletes every record of session `id`, without waiting.
    pub fn delete_later(&self, id: &str) {
        self.send(Cmd::Delete { id: id.to_string() }, None);
    }

    /// Resolves once everything sent before is durable.
    pub async fn barrier(&self) -> Result<(), StoreError> {
        self.call(Cmd::Barrier).await
    }

    /// Commits what was sent, stops the writer and closes the database.
    /// Later commands fail with "the store is closed".
    pub async fn close(&self) {
        let tx = self.0.tx.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(tx) = tx {
            let _ = tx.send(Msg::Stop);
        }
        let join = self.0.join.lock().unwrap_or_else(|e| e.into_inner()).take();
        if let Some(join) = join {
            let _ = tokio::task::spawn_blocking(move || join.join()).await;
        }
    }
}

/// The writer thread: group commit until stopped.
/// `live`: the sessions with a record (kept in memory, so that an append
/// needs no look-up in the database). `health`: each commit's outcome.
fn writer(
    db: Database,
    rx: mpsc::Receiver<Msg>,
    interval: Duration,
    mut live: HashSet<String>,
    health: Arc<Health>,
) {
    // Sessions with a batch that failed to commit.
    let mut failed = HashSet::new();
    let mut stop = false;
    while !stop {
        let first = match rx.recv() {
            Ok(Msg::Cmd(c, a)) => (c, a),
            Ok(Msg::Stop) | Err(_) => break,
        };
        let group;
        (group, stop) = gather(&rx, first, interval);
        // Batches of a session whose earlier batch failed are refused, not
        // logged: the log must not have a gap.
        let refused: Vec<bool> = group
            .iter()
            .map(|(c, _)| c.session().is_some_and(|id| failed.contains(id)))
            .collect();
        let result = commit_checked(&db, &group, &refused, &mut live, &health);
        for (c, _) in &group {
            match c {
                Cmd::Delete { id } => {
                    failed.remove(id);
                }
                Cmd::Append { id, .. } | Cmd::Snapshot { id, .. } if result.is_err() => {
                    failed.insert(id.clone());
                }
                _ => {}
            }
        }
        for ((_, ack), refused) in group.into_iter().zip(refused) {
            if let Some(ack) = ack {
                let _ = ack.send(if refused {
                    Err(StoreError::EarlierBatchFailed)
                } else {
                    result.clone()
                });
            }
        }
    }
    tracing::info!("store closed");
}

/// `first` and the commands that arrive within `interval` after it (up to
/// the group limits); and whether the store is to stop after them.
fn gather(
    rx: &mpsc::Receiver<Msg>,
    first: (Cmd, Option<Ack>),
    interval: Duration,
) -> (Vec<(Cmd, Option<Ack>)>, bool) {
    let mut bytes = first.0.size();
    let mut group = vec![first];
    let deadline = Instant::now() + interval;
    while group.len() < MAX_GROUP && bytes < MAX_GROUP_BYTES {
        let next = match rx.try_recv() {
            Ok(m) => Ok(m),
            Err(TryRecvError::Disconnected) => Err(true),
            Err(TryRecvError::Empty) => {
                let now = Instant::now();
                if now >= deadline {
                    break;
                }
                rx.recv_timeout(deadline - now)
                    .map_err(|e| e == RecvTimeoutError::Disconnected)
            }
        };
        match next {
            Ok(Msg::Cmd(c, a)) => {
                bytes += c.size();
                group.push((c, a));
            }
            Ok(Msg::Stop) | Err(true) => return (group, true),
            Err(false) => break,
        }
    }
    (group, false)
}

/// [`commit`], a panic inside redb included, its outcome recorded in `health`.
#[allow(clippy::result_large_err)]
fn commit_checked(
    db: &Database,
    group: &[(Cmd, Option<Ack>)],
    refused: &[bool],
    live: &mut HashSet<String>,
    health: &Health,
) -> Result<(), StoreError> {
    let error = match unwind::catch(|| commit(db, group, refused, live)) {
        Ok(Ok(())) => {
            health.committed();
            return Ok(());
        }
        Ok(Err(e)) => StoreError::Commit(Arc::new(e)),
        Err(p) => StoreError::Panicked(p.to_string()),
    };
    // What the failed transaction did to `live` is undone from the database.
    if let Ok(ids) = open::live_ids(db) {
        *live = ids;
    }
    let reason = crate::service::report::chain(&error);
    tracing::error!(error = %reason, commands = group.len(), "store commit failed");
    health.failed(reason.strip_prefix("store commit: ").unwrap_or(&reason));
    Err(error)
}

// redb::Error is large, and rare: not worth boxing on this path.
#[allow(clippy::result_large_err)]
fn commit(
    db: &Database,
    group: &[(Cmd, Option<Ack>)],
    refused: &[bool],
    live: &mut HashSet<String>,
) -> Result<(), redb::Error> {
    let mut txn = db.begin_write()?;
    txn.set_durability(Durability::Immediate);
    {
        let mut sessions = txn.open_table(LIVE.sessions)?;
        let mut log = txn.open_table(LIVE.log)?;
        let mut snapshots = txn.open_table(LIVE.snapshots)?;
        for ((cmd, _), &refused) in group.iter().zip(refused) {
            if refused {
                continue;
            }
            match cmd {
                Cmd::Create { id, record } => {
                    sessions.insert(id.as_str(), record.as_slice())?;
                    live.insert(id.clone());
                }
                Cmd::Append { id, seq, batch } => {
                    if live.contains(id) {
                        log.insert((id.as_str(), *seq), batch.as_slice())?;
                    }
                }
                Cmd::Snapshot { id, seq, snapshot } => {
                    if live.contains(id) {
                        snapshots.insert(id.as_str(), snapshot.as_slice())?;
                        log.retain_in((id.as_str(), 0u64)..=(id.as_str(), *seq), |_, _| false)?;
                    }
                }
                Cmd::Barrier => {}
                Cmd::Delete { id } => {
                    sessions.remove(id.as_str())?;
                    live.remove(id);
                    snapshots.remove(id.as_str())?;
                    log.retain_in((id.as_str(), 0u64)..=(id.as_str(), u64::MAX), |_, _| false)?;
                }
            }
        }
    }
    txn.commit()?;
    Ok(())
}

//! The durable store: a write-ahead log of every session's batches and
//! snapshots that compact it, owned by one writer thread that commits with
//! group commit, in one of two backends: an embedded redb file
//! (`--data-dir`, the default) or a PostgreSQL database (`--store`).
//!
//! - [`backend`]: what a backend does ([`Backend`]); [`redb`] and
//!   [`postgres`]: the two; [`open`]: opening a store and reading it;
//!   [`error`]: what goes wrong; [`quarantine`]: sessions whose records do
//!   not restore, set aside; [`health`]: whether the store can commit.
//!
//! Every command sent to the writer is acknowledged only once the
//! transaction holding it has been committed durably (an fsync). The writer gathers the commands that arrive within the commit
//! interval (or until a size threshold) into one transaction: one fsync for
//! all of them. A snapshot and the deletion of the log entries it covers are
//! in the same transaction, so the log is compacted only once the snapshot
//! is durable.

pub mod backend;
pub mod error;
pub mod health;
pub mod open;
pub mod postgres;
pub mod quarantine;
pub mod redb;

use std::collections::HashSet;
use std::sync::mpsc::{self, RecvTimeoutError, TryRecvError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tokio::sync::oneshot;

pub use backend::{Backend, Op, StoreStats, StoredSession};
pub use error::{CommitError, Damage, OpenError, StoreError};
pub use health::StoreState;
pub use open::Opened;
pub use quarantine::Quarantined;
pub use redb::{FILE_NAME, db_path, stats};

use health::Health;

/// Most commands in one transaction.
const MAX_GROUP: usize = 8_192;
/// Most payload bytes in one transaction.
const MAX_GROUP_BYTES: usize = 16 << 20;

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
    mut backend: Box<dyn Backend>,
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
        let result = commit_checked(&mut *backend, &group, &refused, &mut live, &health);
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

/// The writes of `group` (those not `refused`, and no log write for a
/// session without a record), `live` updated as they go.
fn ops<'a>(
    group: &'a [(Cmd, Option<Ack>)],
    refused: &[bool],
    live: &mut HashSet<String>,
) -> Vec<Op<'a>> {
    let mut ops = Vec::with_capacity(group.len());
    for ((cmd, _), &refused) in group.iter().zip(refused) {
        if refused {
            continue;
        }
        match cmd {
            Cmd::Create { id, record } => {
                live.insert(id.clone());
                ops.push(Op::Create { id, record });
            }
            Cmd::Append { id, seq, batch } if live.contains(id) => {
                ops.push(Op::Append {
                    id,
                    seq: *seq,
                    batch,
                });
            }
            Cmd::Snapshot { id, seq, snapshot } if live.contains(id) => {
                ops.push(Op::Snapshot {
                    id,
                    seq: *seq,
                    snapshot,
                });
            }
            Cmd::Delete { id } => {
                live.remove(id);
                ops.push(Op::Delete { id });
            }
            Cmd::Append { .. } | Cmd::Snapshot { .. } | Cmd::Barrier => {}
        }
    }
    ops
}

/// Commits the writes of `group` in one transaction, its outcome recorded
/// in `health`.
fn commit_checked(
    backend: &mut dyn Backend,
    group: &[(Cmd, Option<Ack>)],
    refused: &[bool],
    live: &mut HashSet<String>,
    health: &Health,
) -> Result<(), StoreError> {
    let ops = ops(group, refused, live);
    let error = match backend.commit(&ops) {
        Ok(()) => {
            health.committed();
            return Ok(());
        }
        Err(e) => StoreError::Commit(Arc::new(e)),
    };
    // What the failed transaction did to `live` is undone from the database.
    if let Ok(ids) = backend.live_ids() {
        *live = ids;
    }
    let reason = crate::service::report::chain(&error);
    tracing::error!(error = %reason, commands = group.len(), "store commit failed");
    health.failed(reason.strip_prefix("store commit: ").unwrap_or(&reason));
    Err(error)
}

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
mod writer;

use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;

use tokio::sync::oneshot;

pub use backend::{Backend, Op, StoreStats, StoredSession};
pub use error::{CommitError, Damage, OpenError, StoreError};
pub use health::StoreState;
pub use open::Opened;
pub use quarantine::Quarantined;
pub use redb::{FILE_NAME, db_path, stats};

use health::Health;
use postgres::leases::Leases;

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
        fence: u64,
        seq: u64,
        batch: Vec<u8>,
    },
    Snapshot {
        id: String,
        fence: u64,
        seq: u64,
        snapshot: Vec<u8>,
    },
    Delete {
        id: String,
        fence: u64,
    },
    /// A session this server took over from another (its record is in the
    /// store): its writes are to be made.
    Adopt {
        id: String,
    },
    Barrier,
}

impl Cmd {
    /// The session a log write is for (appends and snapshots).
    /// The session a write is for, and the fence it is made under.
    fn session(&self) -> Option<(&str, u64)> {
        match self {
            Cmd::Append { id, fence, .. }
            | Cmd::Snapshot { id, fence, .. }
            | Cmd::Delete { id, fence } => Some((id, *fence)),
            _ => None,
        }
    }

    fn size(&self) -> usize {
        match self {
            Cmd::Create { record, .. } => record.len(),
            Cmd::Append { batch, .. } => batch.len(),
            Cmd::Snapshot { snapshot, .. } => snapshot.len(),
            Cmd::Delete { .. } | Cmd::Adopt { .. } | Cmd::Barrier => 0,
        }
    }
}

enum Msg {
    Cmd(Cmd, Option<Ack>),
    Stop,
}

struct Inner {
    tx: Mutex<Option<mpsc::Sender<Msg>>>,
    leases: Option<Leases>,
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
    fn unstarted(tx: mpsc::Sender<Msg>, leases: Option<Leases>) -> Self {
        Store(Arc::new(Inner {
            tx: Mutex::new(Some(tx)),
            leases,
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

    /// The node's leases, when the store is a cluster's (PostgreSQL with
    /// `--node`): its sessions are taken over, renewed and released.
    pub fn leases(&self) -> Option<&Leases> {
        self.0.leases.as_ref()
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

    /// Session `id`, whose record another server made, is written by this
    /// one from now on (a cluster's node took it over); before its writes.
    pub fn adopt(&self, id: &str) {
        self.send(Cmd::Adopt { id: id.to_string() }, None);
    }

    /// The store's writes as the owner of a session's lease `fence` makes
    /// them (0: a session without a lease, as in a store of one server).
    pub fn fenced(&self, fence: u64) -> Fenced<'_> {
        Fenced { store: self, fence }
    }

    /// [`Fenced::append`] of a session without a lease.
    pub async fn append(&self, id: &str, seq: u64, batch: Vec<u8>) -> Result<(), StoreError> {
        self.fenced(0).append(id, seq, batch).await
    }

    /// [`Fenced::append_later`] of a session without a lease.
    pub fn append_later(
        &self,
        id: &str,
        seq: u64,
        batch: Vec<u8>,
    ) -> oneshot::Receiver<Result<(), StoreError>> {
        self.fenced(0).append_later(id, seq, batch)
    }

    /// [`Fenced::snapshot_later`] of a session without a lease.
    pub fn snapshot_later(&self, id: &str, seq: u64, snapshot: Vec<u8>) {
        self.fenced(0).snapshot_later(id, seq, snapshot)
    }

    /// [`Fenced::snapshot`] of a session without a lease.
    pub async fn snapshot(&self, id: &str, seq: u64, snapshot: Vec<u8>) -> Result<(), StoreError> {
        self.fenced(0).snapshot(id, seq, snapshot).await
    }

    /// [`Fenced::delete`] of a session without a lease.
    pub async fn delete(&self, id: &str) -> Result<(), StoreError> {
        self.fenced(0).delete(id).await
    }

    /// [`Fenced::delete_later`] of a session without a lease.
    pub fn delete_later(&self, id: &str) {
        self.fenced(0).delete_later(id)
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

/// The store's writes of one session's owner: each carries the fence of
/// the lease it holds, and a backend with leases refuses it
/// ([`StoreError::Fenced`]) once another node has taken the session over.
#[derive(Clone, Copy)]
pub struct Fenced<'a> {
    store: &'a Store,
    fence: u64,
}

impl Fenced<'_> {
    /// Appends batch `seq` of session `id` to the log; resolves once durable.
    /// Batches of a session whose record is gone (deleted) are dropped.
    pub async fn append(&self, id: &str, seq: u64, batch: Vec<u8>) -> Result<(), StoreError> {
        self.append_later(id, seq, batch)
            .await
            .unwrap_or_else(|_| Err(StoreError::WriterStopped))
    }

    /// [`Fenced::append`] without waiting: the receiver gets the outcome
    /// once the batch is durable (or refused; closed if the store has
    /// stopped). After a failed commit, later batches of the same sessions
    /// are refused, so that the log never has a gap.
    pub fn append_later(
        &self,
        id: &str,
        seq: u64,
        batch: Vec<u8>,
    ) -> oneshot::Receiver<Result<(), StoreError>> {
        let (ack, done) = oneshot::channel();
        // Dropped unsent if the store is closed: the receiver then says so.
        self.store.send(
            Cmd::Append {
                id: id.to_string(),
                fence: self.fence,
                seq,
                batch,
            },
            Some(ack),
        );
        done
    }

    fn snapshot_cmd(&self, id: &str, seq: u64, snapshot: Vec<u8>) -> Cmd {
        Cmd::Snapshot {
            id: id.to_string(),
            fence: self.fence,
            seq,
            snapshot,
        }
    }

    /// Stores a snapshot covering the log up to `seq` and deletes those log
    /// entries, in one transaction; without waiting.
    pub fn snapshot_later(&self, id: &str, seq: u64, snapshot: Vec<u8>) {
        self.store.send(self.snapshot_cmd(id, seq, snapshot), None);
    }

    /// [`Fenced::snapshot_later`], resolving once durable.
    pub async fn snapshot(&self, id: &str, seq: u64, snapshot: Vec<u8>) -> Result<(), StoreError> {
        self.store.call(self.snapshot_cmd(id, seq, snapshot)).await
    }

    fn delete_cmd(&self, id: &str) -> Cmd {
        Cmd::Delete {
            id: id.to_string(),
            fence: self.fence,
        }
    }

    /// Deletes every record of session `id`; resolves once durable.
    pub async fn delete(&self, id: &str) -> Result<(), StoreError> {
        self.store.call(self.delete_cmd(id)).await
    }

    /// Deletes every record of session `id`, without waiting.
    pub fn delete_later(&self, id: &str) {
        self.store.send(self.delete_cmd(id), None);
    }
}

//! What a store's backend does, whatever holds the records: the embedded
//! redb file ([`super::redb`]) or a PostgreSQL database ([`super::postgres`]).
//! The store's writer thread decides what a group of commands
//! writes; a backend commits it, reads it back at start and keeps the
//! quarantine. Every test of the store's contract runs on both.

use std::collections::HashSet;

use super::error::{CommitError, OpenError};
use super::quarantine::Quarantined;

/// One write of a group, in the order the writer received it.
#[derive(Clone, Copy, Debug)]
pub enum Op<'a> {
    /// A new session's creation record.
    Create {
        /// The session.
        id: &'a str,
        /// Its record.
        record: &'a [u8],
    },
    /// Log entry `seq` of a session with a record.
    Append {
        /// The session.
        id: &'a str,
        /// The fence of the writer's lease (0: none).
        fence: u64,
        /// The entry's seq.
        seq: u64,
        /// The entry (a batch or a control change).
        batch: &'a [u8],
    },
    /// A snapshot covering the log up to `seq`, which those entries leave.
    Snapshot {
        /// The session.
        id: &'a str,
        /// The fence of the writer's lease (0: none).
        fence: u64,
        /// The last seq it covers.
        seq: u64,
        /// The snapshot.
        snapshot: &'a [u8],
    },
    /// Every record of a session, gone.
    Delete {
        /// The session.
        id: &'a str,
        /// The fence of the writer's lease (0: none).
        fence: u64,
    },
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

/// The sessions whose writes a commit left out: their lease has a newer
/// fence, another node's.
pub type Fenced = HashSet<String>;

/// Where the store's records are kept. Used by one thread at a time: the
/// opener, then the writer.
pub trait Backend: Send + 'static {
    /// Where the records are, for messages (a path; host, port and database).
    fn place(&self) -> String;

    /// Commits `ops` in order in one durable transaction: all or nothing,
    /// except the writes of sessions whose lease is no longer the writer's
    /// (another node took them over): those are left out, and named.
    fn commit(&mut self, ops: &[Op<'_>]) -> Result<Fenced, CommitError>;

    /// The live sessions (those served) with their snapshots and logs, or
    /// the quarantined ones.
    fn load(&mut self, quarantined: bool) -> Result<Vec<StoredSession>, OpenError>;

    /// The ids of the live sessions.
    fn live_ids(&mut self) -> Result<HashSet<String>, OpenError>;

    /// Every quarantine entry.
    fn quarantine_entries(&mut self) -> Result<Vec<Quarantined>, OpenError>;

    /// Sets live session `q.id` aside, with its reason; durable on return.
    fn quarantine(&mut self, q: &Quarantined) -> Result<(), OpenError>;

    /// Serves quarantined session `id` again; durable on return.
    fn release(&mut self, id: &str) -> Result<(), OpenError>;

    /// Entries per table of the live sessions.
    fn stats(&mut self) -> Result<StoreStats, OpenError>;
}

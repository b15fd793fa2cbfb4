//! The store's tables. Values are JSON (written by `session::records`).
//!
//! The live sessions:
//! - `sessions`: id → creation record (kind, label, model, token hash, ...);
//! - `log`: (id, seq) → one accepted batch of samples;
//! - `snapshots`: id → the latest snapshot (estimator state, counters,
//!   history, and the last seq it covers).
//!
//! The quarantined sessions (records that did not parse or restore at a
//! start), kept byte for byte in tables of the same shape, and why:
//! - `quarantine_sessions`, `quarantine_log`, `quarantine_snapshots`;
//! - `quarantine`: id → `{"reason": "...", "quarantined_at_ns": ...}`.

use redb::TableDefinition;

/// A table of records keyed by session id.
pub type ById = TableDefinition<'static, &'static str, &'static [u8]>;
/// A table of log entries keyed by (session id, seq).
pub type BySeq = TableDefinition<'static, (&'static str, u64), &'static [u8]>;

/// The three tables that hold sessions.
#[derive(Clone, Copy)]
pub struct Tables {
    /// Creation records.
    pub sessions: ById,
    /// Log entries.
    pub log: BySeq,
    /// Snapshots.
    pub snapshots: ById,
}

/// The sessions served.
pub const LIVE: Tables = Tables {
    sessions: TableDefinition::new("sessions"),
    log: TableDefinition::new("log"),
    snapshots: TableDefinition::new("snapshots"),
};

/// The sessions quarantined.
pub const QUARANTINED: Tables = Tables {
    sessions: TableDefinition::new("quarantine_sessions"),
    log: TableDefinition::new("quarantine_log"),
    snapshots: TableDefinition::new("quarantine_snapshots"),
};

/// Why and when each quarantined session was quarantined.
pub const QUARANTINE: ById = TableDefinition::new("quarantine");

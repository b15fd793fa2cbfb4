//! What goes wrong with the store: opening it ([`OpenError`]), a write to
//! the running store ([`StoreError`]), and a backend's transaction
//! ([`CommitError`]).

use std::path::PathBuf;
use std::sync::Arc;

use super::postgres::error::{PgError, PostgresOpenError};
use super::redb::unwind::Panicked;

/// Why the store could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The data directory could not be created.
    #[error("cannot create the data directory {}", dir.display())]
    DataDir {
        /// The directory.
        dir: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The file is not a database redb can read.
    #[error(
        "the store at {} is damaged (move it aside to start with an empty store, or restore \
         it from a backup)",
        path.display()
    )]
    Damaged {
        /// The database file.
        path: PathBuf,
        /// What redb found.
        #[source]
        cause: Damage,
    },
    /// The file could not be opened (another server holds it, permissions).
    #[error("the store at {} cannot be opened", path.display())]
    Unavailable {
        /// The database file.
        path: PathBuf,
        /// redb's error.
        #[source]
        source: Box<redb::Error>,
    },
    /// The PostgreSQL store (`--store`) cannot be used.
    #[error(transparent)]
    Postgres(#[from] PostgresOpenError),
    /// The writer thread could not be started.
    #[error("cannot start the store's writer thread")]
    Writer(#[source] std::io::Error),
}

/// What is wrong with a damaged store file.
#[derive(Debug, thiserror::Error)]
pub enum Damage {
    /// redb refused it.
    #[error("redb cannot read it")]
    Refused(#[source] Box<redb::Error>),
    /// redb panicked reading it.
    #[error("redb panicked reading it")]
    Panicked(#[source] Panicked),
}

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
    /// Another node has taken the session over (its lease has a newer
    /// fence): this node may not write it again.
    #[error("another node has taken this session over")]
    Fenced,
    /// The transaction holding the command did not commit.
    #[error("store commit")]
    Commit(#[source] Arc<CommitError>),
    /// Opening or reading the store outside the server ([`super::stats`]).
    #[error("{what}")]
    Read {
        /// "opening the store" or "reading the store".
        what: &'static str,
        /// redb's account.
        #[source]
        source: Arc<::redb::Error>,
    },
}

impl StoreError {
    pub(super) fn read(what: &'static str, e: impl Into<::redb::Error>) -> Self {
        StoreError::Read {
            what,
            source: Arc::new(e.into()),
        }
    }
}

/// Why a backend's transaction did not commit.
#[derive(Debug, thiserror::Error)]
pub enum CommitError {
    /// redb refused it (boxed: redb's error is large, and rare).
    #[error(transparent)]
    Redb(Box<redb::Error>),
    /// redb panicked inside it (caught).
    #[error("redb panicked: {0}")]
    RedbPanicked(#[from] Panicked),
    /// PostgreSQL, or the way to it, failed.
    #[error(transparent)]
    Postgres(#[from] PgError),
}

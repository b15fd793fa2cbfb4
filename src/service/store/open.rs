//! Opening the store: the database file, every session in it (live and
//! quarantined), and what goes wrong. A file redb cannot read (truncated,
//! overwritten) is [`OpenError::Damaged`], a panic inside redb included;
//! one it may not open (locked by another server, permissions) is
//! [`OpenError::Unavailable`].

use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::time::Duration;

use redb::{Database, ReadableTable, ReadableTableMetadata};

use super::quarantine::{self, Quarantined};
use super::tables::{LIVE, QUARANTINE, QUARANTINED, Tables};
use super::unwind::{Panicked, catch};
use super::{Msg, Store, StoreError, StoreStats, StoredSession, writer};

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

/// `e` (from opening or reading the file at `path`) as an [`OpenError`].
fn classify(path: &Path, e: redb::Error) -> OpenError {
    let damaged = match &e {
        redb::Error::Corrupted(_)
        | redb::Error::RepairAborted
        | redb::Error::TableTypeMismatch { .. }
        | redb::Error::TableIsMultimap(_)
        | redb::Error::TypeDefinitionChanged { .. } => true,
        redb::Error::Io(io) => matches!(
            io.kind(),
            std::io::ErrorKind::InvalidData | std::io::ErrorKind::UnexpectedEof
        ),
        _ => false,
    };
    if damaged {
        OpenError::Damaged {
            path: path.to_path_buf(),
            cause: Damage::Refused(Box::new(e)),
        }
    } else {
        OpenError::Unavailable {
            path: path.to_path_buf(),
            source: Box::new(e),
        }
    }
}

/// Runs `f` on the file at `path`, its errors and panics classified.
// redb::Error is large, and rare: not worth boxing on this path.
#[allow(clippy::result_large_err)]
fn guarded<T>(path: &Path, f: impl FnOnce() -> Result<T, redb::Error>) -> Result<T, OpenError> {
    match catch(f) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(classify(path, e)),
        Err(p) => Err(OpenError::Damaged {
            path: path.to_path_buf(),
            cause: Damage::Panicked(p),
        }),
    }
}

/// Opens (or creates) the database and every table, so that readers find them.
#[allow(clippy::result_large_err)]
fn open_db(path: &Path) -> Result<Database, redb::Error> {
    let db = Database::create(path)?;
    let txn = db.begin_write()?;
    for t in [LIVE, QUARANTINED] {
        txn.open_table(t.sessions)?;
        txn.open_table(t.log)?;
        txn.open_table(t.snapshots)?;
    }
    txn.open_table(QUARANTINE)?;
    txn.commit()?;
    Ok(db)
}

/// Every session in `tables`, with its snapshot and log.
#[allow(clippy::result_large_err)]
fn load(db: &Database, tables: Tables) -> Result<Vec<StoredSession>, redb::Error> {
    let txn = db.begin_read()?;
    let sessions = txn.open_table(tables.sessions)?;
    let snapshots = txn.open_table(tables.snapshots)?;
    let log = txn.open_table(tables.log)?;
    let mut out = Vec::new();
    for row in sessions.iter()? {
        let (id, record) = row?;
        let id = id.value().to_string();
        let snapshot = snapshots.get(id.as_str())?.map(|v| v.value().to_vec());
        let mut entries = Vec::new();
        for row in log.range((id.as_str(), 0u64)..=(id.as_str(), u64::MAX))? {
            let (k, v) = row?;
            entries.push((k.value().1, v.value().to_vec()));
        }
        out.push(StoredSession {
            id,
            record: record.value().to_vec(),
            snapshot,
            log: entries,
        });
    }
    Ok(out)
}

/// The ids of the live sessions.
#[allow(clippy::result_large_err)]
pub(super) fn live_ids(db: &Database) -> Result<HashSet<String>, redb::Error> {
    let txn = db.begin_read()?;
    let sessions = txn.open_table(LIVE.sessions)?;
    let mut ids = HashSet::new();
    for row in sessions.iter()? {
        ids.insert(row?.0.value().to_string());
    }
    Ok(ids)
}

/// Counts the entries of the store at `path` (which no server may hold open).
#[allow(clippy::result_large_err)]
pub fn stats(path: &Path) -> Result<StoreStats, StoreError> {
    let db = Database::open(path).map_err(|e| StoreError::read("opening the store", e))?;
    let f = || -> Result<StoreStats, redb::Error> {
        let txn = db.begin_read()?;
        Ok(StoreStats {
            sessions: txn.open_table(LIVE.sessions)?.len()?,
            log: txn.open_table(LIVE.log)?.len()?,
            snapshots: txn.open_table(LIVE.snapshots)?.len()?,
        })
    };
    f().map_err(|e| StoreError::read("reading the store", e))
}

/// The database path in data directory `dir` (created if missing).
pub fn db_path(dir: &Path) -> Result<PathBuf, OpenError> {
    std::fs::create_dir_all(dir).map_err(|source| OpenError::DataDir {
        dir: dir.to_path_buf(),
        source,
    })?;
    Ok(dir.join(super::FILE_NAME))
}

/// A store opened and read, its writer not started yet: sessions are
/// restored (with a [`Store`] handle whose commands wait for the writer),
/// damaged ones quarantined or released, then [`Opened::start`].
pub struct Opened {
    path: PathBuf,
    db: Database,
    rx: mpsc::Receiver<Msg>,
    store: Store,
    /// The live sessions as stored.
    pub sessions: Vec<StoredSession>,
    /// The quarantined sessions as stored (each is tried again at a start).
    pub quarantined: Vec<StoredSession>,
    entries: Vec<Quarantined>,
}

// redb::Error is large, and rare: not worth boxing inside the closures.
#[allow(clippy::result_large_err)]
impl Opened {
    /// Opens (or creates) the database at `path` and reads every session.
    pub fn new(path: &Path) -> Result<Self, OpenError> {
        let (db, sessions, quarantined, entries) = guarded(path, || {
            let db = open_db(path)?;
            let sessions = load(&db, LIVE)?;
            let quarantined = load(&db, QUARANTINED)?;
            let entries = quarantine::list(&db)?;
            Ok((db, sessions, quarantined, entries))
        })?;
        let (tx, rx) = mpsc::channel();
        Ok(Self {
            path: path.to_path_buf(),
            db,
            rx,
            store: Store::unstarted(tx),
            sessions,
            quarantined,
            entries,
        })
    }

    /// The handle sessions are restored with.
    pub fn store(&self) -> &Store {
        &self.store
    }

    /// Why session `id` was quarantined, if it was.
    pub fn reason(&self, id: &str) -> Option<&Quarantined> {
        self.entries.iter().find(|q| q.id == id)
    }

    /// Moves the records of live session `q.id` to the quarantine tables.
    pub fn quarantine(&mut self, q: Quarantined) -> Result<(), OpenError> {
        guarded(&self.path, || quarantine::quarantine(&self.db, &q))?;
        self.entries.retain(|e| e.id != q.id);
        self.entries.push(q);
        Ok(())
    }

    /// Moves the records of quarantined session `id` back to the live tables.
    pub fn release(&mut self, id: &str) -> Result<(), OpenError> {
        guarded(&self.path, || quarantine::release(&self.db, id))?;
        self.entries.retain(|e| e.id != id);
        Ok(())
    }

    /// Starts the writer with the given commit interval.
    pub fn start(self, commit_interval: Duration) -> Result<Store, OpenError> {
        let live = guarded(&self.path, || live_ids(&self.db))?;
        let (db, rx, health) = (self.db, self.rx, self.store.0.health.clone());
        let join = std::thread::Builder::new()
            .name("sved-store".into())
            .spawn(move || writer(db, rx, commit_interval, live, health))
            .map_err(OpenError::Writer)?;
        self.store.started(join, self.entries);
        Ok(self.store)
    }
}

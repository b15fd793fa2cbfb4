//! The embedded backend (`--data-dir`): one redb file, `DIR/sved.redb`.
//!
//! - [`tables`]: what the file holds; [`quarantine`]: moving a session's
//!   records between the live and the quarantine tables; [`unwind`]: a
//!   panic inside redb, caught.
//!
//! Every transaction commits with `Durability::Immediate` (fsync). A file
//! redb cannot read (truncated, overwritten) is [`OpenError::Damaged`], a
//! panic inside redb included; one it may not open (locked by another
//! server, permissions) is [`OpenError::Unavailable`].

// redb::Error is large, and rare: not worth boxing on these paths.
#![allow(clippy::result_large_err)]

pub mod quarantine;
pub mod tables;
pub mod unwind;

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use redb::{Database, Durability, ReadableTable, ReadableTableMetadata};

use super::backend::{Backend, Fenced, Op, StoreStats, StoredSession};
use super::error::{CommitError, Damage, OpenError, StoreError};
use super::quarantine::Quarantined;
use tables::{LIVE, QUARANTINED, Tables};
use unwind::catch;

/// The file name of the database inside the data directory.
pub const FILE_NAME: &str = "sved.redb";

/// A redb file as the store's backend.
pub struct Redb {
    path: PathBuf,
    db: Database,
}

impl Redb {
    /// Opens (or creates) the database at `path` with every table.
    pub fn open(path: &Path) -> Result<Self, OpenError> {
        let db = guarded(path, || open_db(path))?;
        Ok(Self {
            path: path.to_path_buf(),
            db,
        })
    }

    fn guarded<T>(
        &self,
        f: impl FnOnce(&Database) -> Result<T, redb::Error>,
    ) -> Result<T, OpenError> {
        guarded(&self.path, || f(&self.db))
    }
}

impl Backend for Redb {
    fn place(&self) -> String {
        self.path.display().to_string()
    }

    fn commit(&mut self, ops: &[Op<'_>]) -> Result<Fenced, CommitError> {
        // One server holds the file: there are no leases to lose.
        match catch(|| commit(&self.db, ops)) {
            Ok(r) => r
                .map(|()| Fenced::new())
                .map_err(|e| CommitError::Redb(Box::new(e))),
            Err(p) => Err(CommitError::RedbPanicked(p)),
        }
    }

    fn load(&mut self, quarantined: bool) -> Result<Vec<StoredSession>, OpenError> {
        let tables = if quarantined { QUARANTINED } else { LIVE };
        self.guarded(|db| load(db, tables))
    }

    fn live_ids(&mut self) -> Result<HashSet<String>, OpenError> {
        self.guarded(live_ids)
    }

    fn quarantine_entries(&mut self) -> Result<Vec<Quarantined>, OpenError> {
        self.guarded(quarantine::list)
    }

    fn quarantine(&mut self, q: &Quarantined) -> Result<(), OpenError> {
        self.guarded(|db| quarantine::quarantine(db, q))
    }

    fn release(&mut self, id: &str) -> Result<(), OpenError> {
        self.guarded(|db| quarantine::release(db, id))
    }

    fn stats(&mut self) -> Result<StoreStats, OpenError> {
        self.guarded(count)
    }
}

fn commit(db: &Database, ops: &[Op<'_>]) -> Result<(), redb::Error> {
    let mut txn = db.begin_write()?;
    txn.set_durability(Durability::Immediate);
    {
        let mut sessions = txn.open_table(LIVE.sessions)?;
        let mut log = txn.open_table(LIVE.log)?;
        let mut snapshots = txn.open_table(LIVE.snapshots)?;
        for op in ops {
            match *op {
                Op::Create { id, record } => {
                    sessions.insert(id, record)?;
                }
                Op::Append { id, seq, batch, .. } => {
                    log.insert((id, seq), batch)?;
                }
                Op::Snapshot {
                    id, seq, snapshot, ..
                } => {
                    snapshots.insert(id, snapshot)?;
                    log.retain_in((id, 0u64)..=(id, seq), |_, _| false)?;
                }
                Op::Delete { id, .. } => {
                    sessions.remove(id)?;
                    snapshots.remove(id)?;
                    log.retain_in((id, 0u64)..=(id, u64::MAX), |_, _| false)?;
                }
            }
        }
    }
    txn.commit()?;
    Ok(())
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
fn open_db(path: &Path) -> Result<Database, redb::Error> {
    let db = Database::create(path)?;
    let txn = db.begin_write()?;
    for t in [LIVE, QUARANTINED] {
        txn.open_table(t.sessions)?;
        txn.open_table(t.log)?;
        txn.open_table(t.snapshots)?;
    }
    txn.open_table(tables::QUARANTINE)?;
    txn.commit()?;
    Ok(db)
}

/// Every session in `tables`, with its snapshot and log.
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
fn live_ids(db: &Database) -> Result<HashSet<String>, redb::Error> {
    let txn = db.begin_read()?;
    let sessions = txn.open_table(LIVE.sessions)?;
    let mut ids = HashSet::new();
    for row in sessions.iter()? {
        ids.insert(row?.0.value().to_string());
    }
    Ok(ids)
}

fn count(db: &Database) -> Result<StoreStats, redb::Error> {
    let txn = db.begin_read()?;
    Ok(StoreStats {
        sessions: txn.open_table(LIVE.sessions)?.len()?,
        log: txn.open_table(LIVE.log)?.len()?,
        snapshots: txn.open_table(LIVE.snapshots)?.len()?,
    })
}

/// Counts the entries of the store at `path` (which no server may hold open).
pub fn stats(path: &Path) -> Result<StoreStats, StoreError> {
    let db = Database::open(path).map_err(|e| StoreError::read("opening the store", e))?;
    count(&db).map_err(|e| StoreError::read("reading the store", e))
}

/// The database path in data directory `dir` (created if missing).
pub fn db_path(dir: &Path) -> Result<PathBuf, OpenError> {
    std::fs::create_dir_all(dir).map_err(|source| OpenError::DataDir {
        dir: dir.to_path_buf(),
        source,
    })?;
    Ok(dir.join(FILE_NAME))
}

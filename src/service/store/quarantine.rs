//! Quarantine: a session whose records do not parse or do not restore is
//! moved, byte for byte, from the live tables to the quarantine tables
//! (see [`super::tables`]) with the reason, at start, so that the server
//! serves the others. Nothing is deleted: each start tries the quarantined
//! sessions again and moves back any that restores now (a bug fixed, a
//! limit raised); `GET /v1/quarantine` and the log list the others.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use redb::{Database, Durability, ReadableTable};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use super::tables::{LIVE, QUARANTINE, QUARANTINED, Tables};
use crate::service::ops::time::rfc3339;

/// One quarantined session.
#[derive(Clone, Debug, PartialEq)]
pub struct Quarantined {
    /// Its id.
    pub id: String,
    /// Why its records could not be restored.
    pub reason: String,
    /// When it was quarantined.
    pub since: SystemTime,
}

/// The `quarantine` table's value.
#[derive(Serialize, Deserialize)]
struct EntryJson {
    reason: String,
    quarantined_at_ns: u64,
}

impl Quarantined {
    /// Session `id`, quarantined now for `reason`.
    pub fn now(id: &str, reason: String) -> Self {
        Self {
            id: id.to_string(),
            reason,
            since: SystemTime::now(),
        }
    }

    /// Its entry in `GET /v1/quarantine`.
    pub fn json(&self) -> Value {
        json!({"id": self.id, "reason": self.reason, "quarantined_at": rfc3339(self.since)})
    }

    fn to_bytes(&self) -> Vec<u8> {
        let ns = self
            .since
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        serde_json::to_vec(&EntryJson {
            reason: self.reason.clone(),
            quarantined_at_ns: ns,
        })
        .unwrap_or_default()
    }

    /// The entry of `id`; one that does not parse says so in its reason.
    fn from_bytes(id: &str, bytes: &[u8]) -> Self {
        let (reason, since) = match serde_json::from_slice::<EntryJson>(bytes) {
            Ok(e) => (
                e.reason,
                UNIX_EPOCH + Duration::from_nanos(e.quarantined_at_ns),
            ),
            Err(e) => (
                format!("(its quarantine entry does not parse: {e})"),
                UNIX_EPOCH,
            ),
        };
        Self {
            id: id.to_string(),
            reason,
            since,
        }
    }
}

/// Moves every record of session `id` from the tables `from` to `to`.
#[allow(clippy::result_large_err)]
fn move_records(
    txn: &redb::WriteTransaction,
    from: Tables,
    to: Tables,
    id: &str,
) -> Result<(), redb::Error> {
    for (f, t) in [(from.sessions, to.sessions), (from.snapshots, to.snapshots)] {
        let mut f = txn.open_table(f)?;
        let value = f.remove(id)?.map(|v| v.value().to_vec());
        if let Some(value) = value {
            txn.open_table(t)?.insert(id, value.as_slice())?;
        }
    }
    let range = (id, 0u64)..=(id, u64::MAX);
    let mut f = txn.open_table(from.log)?;
    let mut entries = Vec::new();
    for row in f.range(range.clone())? {
        let (k, v) = row?;
        entries.push((k.value().1, v.value().to_vec()));
    }
    f.retain_in(range, |_, _| false)?;
    let mut t = txn.open_table(to.log)?;
    for (seq, v) in entries {
        t.insert((id, seq), v.as_slice())?;
    }
    Ok(())
}

/// Moves live session `q.id` to the quarantine, with its reason; durable
/// when this returns.
#[allow(clippy::result_large_err)]
pub(super) fn quarantine(db: &Database, q: &Quarantined) -> Result<(), redb::Error> {
    let mut txn = db.begin_write()?;
    txn.set_durability(Durability::Immediate);
    move_records(&txn, LIVE, QUARANTINED, &q.id)?;
    txn.open_table(QUARANTINE)?
        .insert(q.id.as_str(), q.to_bytes().as_slice())?;
    txn.commit()?;
    Ok(())
}

/// Moves quarantined session `id` back to the live tables; durable when
/// this returns.
#[allow(clippy::result_large_err)]
pub(super) fn release(db: &Database, id: &str) -> Result<(), redb::Error> {
    let mut txn = db.begin_write()?;
    txn.set_durability(Durability::Immediate);
    move_records(&txn, QUARANTINED, LIVE, id)?;
    txn.open_table(QUARANTINE)?.remove(id)?;
    txn.commit()?;
    Ok(())
}

/// Every quarantine entry.
#[allow(clippy::result_large_err)]
pub(super) fn list(db: &Database) -> Result<Vec<Quarantined>, redb::Error> {
    let txn = db.begin_read()?;
    let table = txn.open_table(QUARANTINE)?;
    let mut out = Vec::new();
    for row in table.iter()? {
        let (id, v) = row?;
        out.push(Quarantined::from_bytes(id.value(), v.value()));
    }
    Ok(out)
}

//! The quarantine in redb: a session's records moved between the live
//! tables and the quarantine tables of the same shape (see [`super::tables`]),
//! and its entry in `quarantine`.

use redb::{Database, Durability, ReadableTable};

use super::tables::{LIVE, QUARANTINE, QUARANTINED, Tables};
use crate::service::store::Quarantined;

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

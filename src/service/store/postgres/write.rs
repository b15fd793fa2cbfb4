//! A group's writes in one PostgreSQL transaction: the appends of a run in
//! one statement (`unnest` of arrays), and, on a cluster's node, the fence
//! of every session checked in the same transaction. The check locks the
//! sessions' lease rows (`FOR SHARE`, in id order), so that a takeover,
//! which updates the row, waits until this commit is done and then reads a
//! log that holds it; and every later commit of the old owner sees the new
//! fence and leaves its writes out.

use std::collections::HashMap;

use deadpool_postgres::ClientWrapper as Client;
use deadpool_postgres::Transaction;
use tokio_postgres::Row;

use super::{Node, PgError, seq};
use crate::service::store::backend::{Fenced, Op};

/// Log entries in one statement: ids, seqs and batches as arrays.
const INSERT_LOG: &str = "INSERT INTO sved_log (id, seq, batch)
     SELECT * FROM unnest($1::text[], $2::bigint[], $3::bytea[])";

/// The appends gathered since the last other write: one statement.
#[derive(Default)]
struct Appends<'a> {
    ids: Vec<&'a str>,
    seqs: Vec<i64>,
    batches: Vec<&'a [u8]>,
}

impl<'a> Appends<'a> {
    /// Gathers the append of `batch` as seq `s` of session `id`.
    fn push(&mut self, id: &'a str, s: u64, batch: &'a [u8]) -> Result<(), PgError> {
        self.ids.push(id);
        self.seqs.push(seq(s)?);
        self.batches.push(batch);
        Ok(())
    }

    async fn flush(&mut self, txn: &Transaction<'_>) -> Result<(), PgError> {
        if self.ids.is_empty() {
            return Ok(());
        }
        let insert = txn.prepare_cached(INSERT_LOG).await?;
        txn.execute(&insert, &[&self.ids, &self.seqs, &self.batches])
            .await?;
        self.ids.clear();
        self.seqs.clear();
        self.batches.clear();
        Ok(())
    }
}

/// The fence and id a write of `op` is made under, if it needs one.
fn fenced_write<'a>(op: &Op<'a>) -> Option<(&'a str, u64)> {
    match *op {
        Op::Append { id, fence, .. }
        | Op::Snapshot { id, fence, .. }
        | Op::Delete { id, fence } => Some((id, fence)),
        Op::Create { .. } => None,
    }
}

/// The sessions of `ops` whose fence is not the one `node` holds now.
async fn fences(txn: &Transaction<'_>, node: &Node, ops: &[Op<'_>]) -> Result<Fenced, PgError> {
    let mut ids: Vec<&str> = ops
        .iter()
        .filter_map(|op| fenced_write(op).map(|w| w.0))
        .collect();
    if ids.is_empty() {
        return Ok(Fenced::new());
    }
    ids.sort_unstable();
    ids.dedup();
    let check = txn
        .prepare_cached(
            "SELECT id, fence FROM sved_leases WHERE id = ANY($1) AND owner = $2
             ORDER BY id FOR SHARE",
        )
        .await?;
    let held = txn.query(&check, &[&ids, &node.name]).await?;
    Ok(fenced_of(ops, &held))
}

/// The sessions of `ops` whose fence is not the one in `held` (rows of id
/// and fence: the leases the node holds).
fn fenced_of(ops: &[Op<'_>], held: &[Row]) -> Fenced {
    let held: HashMap<&str, i64> = held.iter().map(|r| (r.get(0), r.get(1))).collect();
    ops.iter()
        .filter_map(fenced_write)
        .filter(|(id, fence)| held.get(*id).is_none_or(|&f| f as u64 != *fence))
        .map(|(id, _)| id.to_string())
        .collect()
}

/// Whether every write of `ops` is an append: the group that
/// [`write_appends`] commits in one statement.
pub(super) fn appends_only(ops: &[Op<'_>]) -> bool {
    ops.iter().all(|op| matches!(op, Op::Append { .. }))
}

/// A group of appends only, committed as one statement outside any
/// explicit transaction (one round trip: a statement is a transaction of
/// its own, its WAL flushed before it returns). On a node, the statement
/// locks the sessions' lease rows `FOR SHARE` in id order, as [`write`]'s
/// check does, and inserts only the entries whose fence the node holds.
pub(super) async fn write_appends(
    client: &Client,
    node: Option<&Node>,
    ops: &[Op<'_>],
) -> Result<Fenced, PgError> {
    let mut appends = Appends::default();
    let mut fences = Vec::with_capacity(ops.len());
    for op in ops {
        if let Op::Append {
            id,
            fence,
            seq: s,
            batch,
        } = *op
        {
            appends.push(id, s, batch)?;
            fences.push(seq(fence)?);
        }
    }
    let Some(node) = node else {
        let insert = client.prepare_cached(INSERT_LOG).await?;
        let a = &appends;
        client
            .execute(&insert, &[&a.ids, &a.seqs, &a.batches])
            .await?;
        return Ok(Fenced::new());
    };
    let insert = client
        .prepare_cached(
            "WITH w AS (
                 SELECT * FROM unnest($1::text[], $2::bigint[], $3::bytea[], $4::bigint[])
                     AS w(id, seq, batch, fence)),
             held AS (
                 SELECT l.id, l.fence FROM sved_leases l
                  WHERE l.id IN (SELECT id FROM w) AND l.owner = $5
                  ORDER BY l.id FOR SHARE),
             ins AS (
                 INSERT INTO sved_log (id, seq, batch)
                 SELECT w.id, w.seq, w.batch FROM w JOIN held h ON h.id = w.id AND h.fence = w.fence
                 ORDER BY w.id, w.seq
                 RETURNING 1)
             SELECT id, fence FROM held",
        )
        .await?;
    let a = &appends;
    let held = client
        .query(&insert, &[&a.ids, &a.seqs, &a.batches, &fences, &node.name])
        .await?;
    Ok(fenced_of(ops, &held))
}

/// The writes of `ops`, in order, inside `txn`; on a node (`node`), those
/// of sessions it still holds: the others are named.
pub(super) async fn write(
    txn: &Transaction<'_>,
    node: Option<&Node>,
    ops: &[Op<'_>],
) -> Result<Fenced, PgError> {
    let fenced = match node {
        Some(node) => fences(txn, node, ops).await?,
        None => Fenced::new(),
    };
    let mut appends = Appends::default();
    for op in ops {
        if fenced_write(op).is_some_and(|(id, _)| fenced.contains(id)) {
            continue;
        }
        if let Op::Append {
            id, seq: s, batch, ..
        } = *op
        {
            appends.push(id, s, batch)?;
            continue;
        }
        appends.flush(txn).await?;
        match *op {
            Op::Create { id, record } => {
                txn.execute(
                    "INSERT INTO sved_sessions (id, record) VALUES ($1, $2)",
                    &[&id, &record],
                )
                .await?;
                if let Some(node) = node {
                    // A new session is its creator's, at the first fence.
                    txn.execute(
                        "INSERT INTO sved_leases (id, owner, fence, expires_at)
                         VALUES ($1, $2, 1, now() + make_interval(secs => $3))",
                        &[&id, &node.name, &node.lease.as_secs_f64()],
                    )
                    .await?;
                }
            }
            Op::Snapshot {
                id,
                seq: s,
                snapshot,
                ..
            } => {
                txn.execute(
                    "INSERT INTO sved_snapshots (id, snapshot) VALUES ($1, $2)
                     ON CONFLICT (id) DO UPDATE SET snapshot = EXCLUDED.snapshot",
                    &[&id, &snapshot],
                )
                .await?;
                txn.execute(
                    "DELETE FROM sved_log WHERE id = $1 AND seq <= $2",
                    &[&id, &seq(s)?],
                )
                .await?;
            }
            Op::Delete { id, .. } => {
                txn.execute("DELETE FROM sved_sessions WHERE id = $1", &[&id])
                    .await?;
            }
            Op::Append { .. } => unreachable!("appends are gathered above"),
        }
    }
    appends.flush(txn).await?;
    Ok(fenced)
}

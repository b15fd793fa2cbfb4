//! A cluster node's leases on its sessions, on PostgreSQL: taking a session
//! over (its records read in the same transaction), renewing the leases it
//! serves, and letting one go. The database's clock decides expiry, so the
//! nodes' clocks need not agree.
//!
//! A takeover raises the session's fence; the row is never deleted (a
//! released lease is expired in place), so a fence is never given twice.

use std::collections::HashSet;
use std::time::Duration;

use deadpool_postgres::Pool;

use super::{Node, PgError, seq};
use crate::service::store::backend::StoredSession;

/// A node's handle on the leases (cheap to clone; used from async code).
#[derive(Clone)]
pub struct Leases {
    pool: Pool,
    node: Node,
}

/// The outcome of [`Leases::renew`].
#[derive(Debug, Default)]
pub struct Renewal {
    /// The sessions no longer this node's.
    pub lost: HashSet<String>,
    /// Renewed, but another node asked for them.
    pub wanted: HashSet<String>,
}

/// The outcome of [`Leases::acquire`].
pub enum Acquired {
    /// The session is this node's now, at `fence`, with its records.
    Taken {
        /// The lease's fence.
        fence: u64,
        /// Its records as the store holds them after the last owner's last commit.
        stored: StoredSession,
    },
    /// Another node holds an unexpired lease on it.
    Held {
        /// That node.
        owner: String,
        /// How long its lease runs unless renewed.
        expires_in: Duration,
    },
    /// There is no such session (or it is quarantined).
    Missing,
}

impl Leases {
    pub(super) fn new(pool: Pool, node: Node) -> Self {
        Self { pool, node }
    }

    pub(super) fn pool(&self) -> &Pool {
        &self.pool
    }

    /// This node's name.
    pub fn node(&self) -> &str {
        &self.node.name
    }

    /// How long a lease lasts unless renewed.
    pub fn period(&self) -> Duration {
        self.node.lease
    }

    /// Takes session `id` over if its lease is free, expired or this
    /// node's (raising its fence), and reads its records.
    pub async fn acquire(&self, id: &str) -> Result<Acquired, PgError> {
        let mut client = self.pool.get().await?;
        let txn = client.transaction().await?;
        let secs = self.node.lease.as_secs_f64();
        let taken = txn
            .query_opt(
                "INSERT INTO sved_leases (id, owner, fence, expires_at)
                 SELECT id, $2, 1, now() + make_interval(secs => $3)
                   FROM sved_sessions WHERE id = $1 AND quarantine IS NULL
                 ON CONFLICT (id) DO UPDATE
                   SET owner = EXCLUDED.owner, fence = sved_leases.fence + 1,
                       expires_at = EXCLUDED.expires_at, wanted_by = NULL
                   WHERE sved_leases.expires_at < now() OR sved_leases.owner = EXCLUDED.owner
                 RETURNING fence",
                &[&id, &self.node.name, &secs],
            )
            .await?;
        let Some(row) = taken else {
            // Asked for: its owner lets it go at its next renewal.
            txn.execute(
                "UPDATE sved_leases SET wanted_by = $2 WHERE id = $1 AND owner <> $2",
                &[&id, &self.node.name],
            )
            .await?;
            let held = txn
                .query_opt(
                    "SELECT l.owner, extract(epoch FROM l.expires_at - now())::float8
                       FROM sved_leases l JOIN sved_sessions s USING (id)
                      WHERE id = $1 AND s.quarantine IS NULL",
                    &[&id],
                )
                .await?;
            txn.commit().await?;
            return Ok(match held {
                Some(r) => Acquired::Held {
                    owner: r.get(0),
                    expires_in: Duration::from_secs_f64(r.get::<_, f64>(1).max(0.0)),
                },
                None => Acquired::Missing,
            });
        };
        let fence = row.get::<_, i64>(0) as u64;
        let record = txn
            .query_one("SELECT record FROM sved_sessions WHERE id = $1", &[&id])
            .await?
            .get(0);
        let snapshot = txn
            .query_opt("SELECT snapshot FROM sved_snapshots WHERE id = $1", &[&id])
            .await?
            .map(|r| r.get(0));
        let log = txn
            .query(
                "SELECT seq, batch FROM sved_log WHERE id = $1 ORDER BY seq",
                &[&id],
            )
            .await?
            .iter()
            .map(|r| (r.get::<_, i64>(0) as u64, r.get(1)))
            .collect();
        txn.commit().await?;
        let stored = StoredSession {
            id: id.to_string(),
            record,
            snapshot,
            log,
        };
        Ok(Acquired::Taken { fence, stored })
    }

    /// Renews the leases of `held` (id, fence) this node still holds: those
    /// it no longer holds (taken over, deleted), and those another node
    /// asked for. Rows are locked in id order, as the writer's fence check
    /// locks them: no deadlock.
    pub async fn renew(&self, held: &[(String, u64)]) -> Result<Renewal, PgError> {
        if held.is_empty() {
            return Ok(Renewal::default());
        }
        let ids: Vec<&str> = held.iter().map(|(id, _)| id.as_str()).collect();
        let fences = held
            .iter()
            .map(|&(_, f)| seq(f))
            .collect::<Result<Vec<i64>, _>>()?;
        let client = self.pool.get().await?;
        let rows = client
            .query(
                "WITH mine AS (
                     SELECT l.id FROM sved_leases l
                       JOIN unnest($1::text[], $2::bigint[]) AS h(id, fence)
                         ON l.id = h.id AND l.fence = h.fence
                      WHERE l.owner = $3
                      ORDER BY l.id FOR UPDATE OF l)
                 UPDATE sved_leases SET expires_at = now() + make_interval(secs => $4)
                  WHERE id IN (SELECT id FROM mine)
                 RETURNING id, wanted_by IS NOT NULL",
                &[
                    &ids,
                    &fences,
                    &self.node.name,
                    &self.node.lease.as_secs_f64(),
                ],
            )
            .await?;
        let renewed: HashSet<String> = rows.iter().map(|r| r.get(0)).collect();
        let lost = held
            .iter()
            .filter(|(id, _)| !renewed.contains(id))
            .map(|(id, _)| id.clone())
            .collect();
        let wanted = rows.iter().filter(|r| r.get(1)).map(|r| r.get(0)).collect();
        Ok(Renewal { lost, wanted })
    }

    /// Lets session `id` go (its lease expired in place, its fence kept),
    /// if this node holds it at `fence`.
    pub async fn release(&self, id: &str, fence: u64) -> Result<(), PgError> {
        let client = self.pool.get().await?;
        client
            .execute(
                "UPDATE sved_leases SET expires_at = '-infinity'
                  WHERE id = $1 AND owner = $2 AND fence = $3",
                &[&id, &self.node.name, &seq(fence)?],
            )
            .await?;
        Ok(())
    }
}

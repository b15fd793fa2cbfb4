//! The session list of a cluster, read from the database: every live
//! session whichever node serves it, in the list's order (creation time,
//! then id), a page at a time, with the node that holds its lease now.

use std::collections::HashMap;

use super::PgError;
use super::leases::Leases;

/// One session of a page, as the database has it.
pub struct Listed {
    /// Its id.
    pub id: String,
    /// Its creation time, ns after the Unix epoch (the list's order).
    pub created_ns: u64,
    /// Its creation record.
    pub record: Vec<u8>,
    /// The node whose lease on it has not expired, if one has.
    pub owner: Option<String>,
}

impl Leases {
    /// The first `limit` live sessions after `after` (creation time in ns,
    /// id) in the list's order.
    pub async fn page(
        &self,
        after: Option<(u64, &str)>,
        limit: usize,
    ) -> Result<Vec<Listed>, PgError> {
        let (ns, id) = after.unwrap_or((0, ""));
        // No session is created after i64::MAX ns (the year 2262).
        let ns = i64::try_from(ns).unwrap_or(i64::MAX);
        let limit = i64::try_from(limit).unwrap_or(i64::MAX);
        let client = self.pool().get().await?;
        let rows = client
            .query(
                "SELECT s.id, s.created_ns, s.record, l.owner
                   FROM sved_sessions s
                   LEFT JOIN sved_leases l ON l.id = s.id AND l.expires_at > now()
                  WHERE s.quarantine IS NULL
                    AND (s.created_ns, s.id COLLATE \"C\") > ($1, $2::text COLLATE \"C\")
                  ORDER BY s.created_ns, s.id COLLATE \"C\"
                  LIMIT $3",
                &[&ns, &id, &limit],
            )
            .await?;
        Ok(rows
            .iter()
            .map(|r| Listed {
                id: r.get(0),
                created_ns: r.get::<_, i64>(1).max(0) as u64,
                record: r.get(2),
                owner: r.get(3),
            })
            .collect())
    }

    /// The status in the latest snapshot of each of `ids` that has one.
    pub async fn snapshot_status(&self, ids: &[&str]) -> Result<HashMap<String, String>, PgError> {
        if ids.is_empty() {
            return Ok(HashMap::new());
        }
        let client = self.pool().get().await?;
        let rows = client
            .query(
                "SELECT id, convert_from(snapshot, 'UTF8')::jsonb ->> 'status'
                   FROM sved_snapshots WHERE id = ANY($1)",
                &[&ids],
            )
            .await?;
        Ok(rows
            .iter()
            .filter_map(|r| Some((r.get(0), r.get::<_, Option<String>>(1)?)))
            .collect())
    }
}

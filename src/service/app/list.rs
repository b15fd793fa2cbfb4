//! The session list, a page at a time, oldest first (creation time, then
//! id): the sessions this server holds, or, on a cluster's node, every live
//! session in the store, whichever node serves it (the node's own in full,
//! the others as their creation records and leases show them).

use std::sync::Arc;

use serde_json::Value;

use crate::service::app::App;
use crate::service::session::records::unix_ns;
use crate::service::session::view::Stored;
use crate::service::session::{Session, View};
use crate::service::store::postgres::PgError;
use crate::service::store::postgres::leases::Leases;

/// Where a page ends, and the next begins: a session's creation time (ns
/// after the Unix epoch) and id.
pub type Mark = (u64, String);

/// One page of the list.
pub struct Page {
    /// The sessions' views ([`View::Summary`], or [`Stored::view`]).
    pub sessions: Vec<Value>,
    /// Where the page ended, if more sessions follow.
    pub next: Option<Mark>,
}

/// Why the list could not be read (a cluster's node).
#[derive(Debug, thiserror::Error)]
#[error("the store could not be read for the session list")]
pub struct ListError(#[source] pub PgError);

/// Where session `s` is in the list.
pub fn mark_of(s: &Session) -> Mark {
    (unix_ns(s.created_at), s.id.clone())
}

impl App {
    /// The first `limit` sessions after `after`.
    pub async fn page(&self, after: Option<&Mark>, limit: usize) -> Result<Page, ListError> {
        match self.leases() {
            Some(leases) => self.cluster_page(leases, after, limit).await,
            None => Ok(self.local_page(after, limit).await),
        }
    }

    async fn local_page(&self, after: Option<&Mark>, limit: usize) -> Page {
        let all = self.registry.list();
        let start = after.map_or(0, |m| all.partition_point(|s| mark_of(s) <= *m));
        let end = all.len().min(start + limit);
        let mut sessions = Vec::with_capacity(end - start);
        for s in &all[start..end] {
            sessions.push(s.view(View::Summary).await);
        }
        let next = (end < all.len()).then(|| mark_of(&all[end - 1]));
        Page { sessions, next }
    }

    async fn cluster_page(
        &self,
        leases: &Leases,
        after: Option<&Mark>,
        limit: usize,
    ) -> Result<Page, ListError> {
        let after = after.map(|(ns, id)| (*ns, id.as_str()));
        let mut rows = leases.page(after, limit + 1).await.map_err(ListError)?;
        let more = rows.len() > limit;
        rows.truncate(limit);
        let next = rows
            .last()
            .filter(|_| more)
            .map(|l| (l.created_ns, l.id.clone()));
        let me = leases.node();
        // This node's own sessions in full; the others as stored (parsed
        // first: their simulations need their snapshot's status).
        let mut shown = Vec::with_capacity(rows.len());
        for l in rows {
            let own = self.registry.get(&l.id).ok();
            let own = own.filter(|s| l.owner.as_deref() == Some(me) && s.lease_valid());
            match (own, Stored::parse(&l.record)) {
                (Some(s), _) => shown.push(Entry::Own(s)),
                (None, Ok(stored)) => shown.push(Entry::Other(Box::new(stored), l.owner)),
                (None, Err(e)) => {
                    tracing::warn!(id = %l.id, error = %e, "a creation record does not parse: left out of the list");
                }
            }
        }
        let simulations: Vec<&str> = shown
            .iter()
            .filter_map(|s| match s {
                Entry::Other(stored, _) if stored.is_simulation() => Some(stored.id()),
                _ => None,
            })
            .collect();
        let status = leases
            .snapshot_status(&simulations)
            .await
            .map_err(ListError)?;
        let mut sessions = Vec::with_capacity(shown.len());
        for s in shown {
            sessions.push(match s {
                Entry::Own(s) => {
                    let mut v = s.view(View::Summary).await;
                    v["node"] = Value::from(me);
                    v
                }
                Entry::Other(stored, owner) => {
                    let st = status.get(stored.id()).map(String::as_str);
                    stored.view(st, owner.as_deref())
                }
            });
        }
        Ok(Page { sessions, next })
    }
}

/// A session of a cluster's page: this node's, or another's (or none's).
enum Entry {
    Own(Arc<Session>),
    Other(Box<Stored>, Option<String>),
}

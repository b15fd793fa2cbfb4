//! A cluster's node (`--store postgres://... --node NAME`): a session is
//! served by the node that holds its lease. A request for a session this
//! node does not hold takes it over if its lease is free or expired: the
//! lease's fence is raised and the session restored from the store in the
//! same transaction's view. One held elsewhere is refused (`session_moved`)
//! and asked for: its owner lets it go at its next renewal. A session whose
//! lease has run out locally (the node was paused) is not served until a
//! renewal says it is still this node's.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::service::app::App;
use crate::service::session::restore::{SessionDamage, restore_one};
use crate::service::session::{RegistryError, Session};
use crate::service::store::postgres::PgError;
use crate::service::store::postgres::leases::{Acquired, Leases};

/// Why a session could not be had.
#[derive(Debug, thiserror::Error)]
pub enum LookupError {
    /// No such session.
    #[error(transparent)]
    NotFound(#[from] RegistryError),
    /// Another node holds its lease.
    #[error(
        "session {id} is served by node {owner} now (its lease runs {:.1} s more unless \
         renewed; it has been asked to let the session go): nothing was applied; retry",
        expires_in.as_secs_f64()
    )]
    Held {
        /// The session.
        id: String,
        /// The node holding it.
        owner: String,
        /// How long its lease runs unless renewed.
        expires_in: Duration,
    },
    /// This node's lease on it ran out before it was renewed.
    #[error(
        "this node's lease on session {0} ran out before it was renewed (the node was paused \
         or cut off from the store): nothing was applied; retry"
    )]
    Lapsed(String),
    /// The store could not be read to take it over.
    #[error("the store could not be read to take session {id} over")]
    Store {
        /// The session.
        id: String,
        /// Why.
        #[source]
        source: PgError,
    },
    /// Its records do not restore.
    #[error("session {id} could not be restored from the store")]
    Damaged {
        /// The session.
        id: String,
        /// What is wrong with them.
        #[source]
        source: Box<SessionDamage>,
    },
}

impl App {
    /// The node's leases, on a cluster's node.
    pub fn leases(&self) -> Option<&Leases> {
        self.store.as_ref().and_then(|s| s.leases())
    }

    /// Session `id` as this server serves it: registered here (and, on a
    /// cluster's node, its lease not run out), or taken over from the store.
    pub async fn session(&self, id: &str) -> Result<Arc<Session>, LookupError> {
        let found = self.registry.get(id);
        let Some(leases) = self.leases() else {
            return Ok(found?);
        };
        if let Ok(s) = found {
            return match s.lease_valid() {
                true => Ok(s),
                false => Err(LookupError::Lapsed(id.to_string())),
            };
        }
        // One takeover at a time: two requests for a session take it once.
        let _one = self.takeovers.lock().await;
        if let Ok(s) = self.registry.get(id) {
            return Ok(s);
        }
        self.take_over(leases, id).await
    }

    async fn take_over(&self, leases: &Leases, id: &str) -> Result<Arc<Session>, LookupError> {
        let from = Instant::now();
        let store_error = |source| LookupError::Store {
            id: id.to_string(),
            source,
        };
        let (fence, stored) = match leases.acquire(id).await.map_err(store_error)? {
            Acquired::Taken { fence, stored } => (fence, stored),
            Acquired::Held { owner, expires_in } => {
                return Err(LookupError::Held {
                    id: id.to_string(),
                    owner,
                    expires_in,
                });
            }
            Acquired::Missing => return Err(RegistryError::NotFound(id.to_string()).into()),
        };
        let (app, period) = (self.clone(), leases.period());
        if let Some(store) = &self.store {
            store.adopt(id);
        }
        // Replaying its log is CPU work: off the runtime's workers.
        let restored = tokio::task::spawn_blocking(move || {
            let store = app.store.as_ref().expect("a node has a store");
            restore_one(&app.config, store, stored).map(|s| s.with_lease(fence, from, period))
        })
        .await
        .expect("the restore task does not panic");
        let session = Arc::new(restored.map_err(|e| LookupError::Damaged {
            id: id.to_string(),
            source: Box::new(e),
        })?);
        session.touch();
        self.registry.restore(session.clone());
        tracing::info!(session = %id, fence, node = leases.node(), "session taken over");
        Ok(session)
    }

    /// Lets session `s` go to another node: no more writes, its last
    /// snapshot, then its lease released.
    pub async fn let_go(&self, s: &Session) {
        let Some(leases) = self.leases() else {
            return;
        };
        self.registry.let_go(&s.id);
        if let Err(e) = s.retire().await {
            tracing::warn!(session = %s.id, error = %e, "last snapshot before release failed");
            return;
        }
        match leases.release(&s.id, s.fence()).await {
            Ok(()) => tracing::info!(session = %s.id, "session released"),
            Err(e) => tracing::warn!(session = %s.id, error = %e, "lease release failed"),
        }
    }
}

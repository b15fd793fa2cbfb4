//! Creating and deleting sessions: the model's cost checked, an id and a
//! token made, the creation record sent to the store ahead of any batch,
//! the session registered; confirmed once the store has it.

use std::sync::Arc;
use std::time::Instant;

use crate::core::RestoreError;
use crate::service::app::App;
use crate::service::limits::cpu::{Budget, TooCostly};
use crate::service::session::records::{self, Origin};
use crate::service::session::token::{TokenHash, new_id, new_token};
use crate::service::session::{RegistryError, Session, SessionInit};
use crate::service::store::StoreError;

/// Longest label, characters.
pub const MAX_LABEL: usize = 200;

/// Where a new session lives.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Durability {
    /// In the store when the server has one (`--data-dir`).
    Stored,
    /// In memory only, whatever the server has (the demo simulation).
    InMemory,
}

/// Why a session was not created.
#[derive(Debug, thiserror::Error)]
pub enum CreateError {
    /// The label is longer than [`MAX_LABEL`].
    #[error("label: at most {MAX_LABEL} characters")]
    Label,
    /// One sample of the model could cost more than the request's budget.
    #[error(transparent)]
    TooCostly(#[from] TooCostly),
    /// The state to start from does not fit the model.
    #[error("state")]
    State(#[source] RestoreError),
    /// The server holds as many sessions, or as much memory, as it may.
    #[error(transparent)]
    Registry(#[from] RegistryError),
    /// The store could not record the session.
    #[error("the store could not record this; nothing was applied")]
    NotStored(#[source] StoreError),
}

impl App {
    /// Registers a new session of `init`; returns it and its write token
    /// (shown once). With a store, the session's creation record is sent
    /// before anything can be logged for it: [`App::confirm`] waits for it.
    pub fn create(
        &self,
        init: SessionInit,
        durability: Durability,
    ) -> Result<(Arc<Session>, String), CreateError> {
        if init
            .label
            .as_ref()
            .is_some_and(|l| l.chars().count() > MAX_LABEL)
        {
            return Err(CreateError::Label);
        }
        Budget::new(&init.model, self.config.max_request).check_model()?;
        let store = self
            .store
            .as_ref()
            .filter(|_| durability == Durability::Stored);
        // What the creation record keeps beside the session itself.
        let origin = store.map(|_| (init.spec.clone(), init.state.clone(), init.diagnostics));
        let token = new_token();
        let mut session =
            Session::new(new_id(), TokenHash::of(&token), init).map_err(CreateError::State)?;
        if let (Some(store), Some((spec, state, diagnostics))) = (store, &origin) {
            let origin = Origin {
                spec,
                state: state.as_ref(),
                diagnostics: *diagnostics,
            };
            store.create_later(&session.id, records::record_json(&session, &origin));
            session = session.with_store(store.clone(), self.config.snapshot_every);
            if let Some(leases) = store.leases() {
                // A cluster's node holds what it creates, at the first fence.
                session = session.with_lease(1, Instant::now(), leases.period());
            }
        }
        let session = Arc::new(session);
        if let Err(e) = self.registry.insert(session.clone()) {
            if let Some(store) = store {
                store.fenced(session.fence()).delete_later(&session.id);
            }
            return Err(e.into());
        }
        session.touch();
        tracing::info!(session = %session.id, kind = session.kind.as_str(), "session created");
        Ok((session, token))
    }

    /// Resolves once a new session's creation record is durable; if it
    /// cannot be, the session is removed again.
    pub async fn confirm(&self, session: &Session) -> Result<(), CreateError> {
        let Some(store) = &self.store else {
            return Ok(());
        };
        if let Err(e) = store.barrier().await {
            self.registry.remove(&session.id);
            store.fenced(session.fence()).delete_later(&session.id);
            return Err(CreateError::NotStored(e));
        }
        Ok(())
    }

    /// Deletes session `id`: from the store first (durably), then from the
    /// registry, which closes its sockets and stops its simulation.
    pub async fn delete(&self, id: &str) -> Result<(), StoreError> {
        if let Some(store) = &self.store {
            let fence = self.registry.get(id).map_or(0, |s| s.fence());
            store.fenced(fence).delete(id).await?;
        }
        self.registry.remove(id);
        tracing::info!(session = %id, "session deleted");
        Ok(())
    }
}

//! Opening the server's state from the store (`--data-dir`): every session
//! restored, a damaged one quarantined (`--quarantine-damaged`, the default)
//! or refused; and the snapshots of every session at shutdown.
//!
//! A quarantined session's records are kept in the store's quarantine
//! tables; each start tries them again and serves any that restores now.

use std::path::PathBuf;
use std::sync::Arc;

use crate::service::app::App;
use crate::service::config::Config;
use crate::service::report::chain;
use crate::service::session::Session;
use crate::service::session::restore::{SessionDamage, restore_one};
use crate::service::store::postgres::Node;
use crate::service::store::{OpenError, Opened, Quarantined, db_path};

/// Why the durable sessions could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum DurableError {
    /// The store itself.
    #[error(transparent)]
    Store(#[from] OpenError),
    /// A session does not restore and `--quarantine-damaged` is off.
    #[error(
        "the store at {place} holds a damaged session and --quarantine-damaged is off (with it \
         on, the session is set aside in the store and the others are served)"
    )]
    Damaged {
        /// The store (its file, or its database).
        place: String,
        /// The session and what is wrong with it.
        #[source]
        damage: Box<SessionDamage>,
    },
    /// The blocking task that opens the store failed.
    #[error("opening the store")]
    Task(#[source] tokio::task::JoinError),
}

/// Opens the store of `config.store_url` or `config.data_dir`, restores
/// every session in it, and returns the server state holding them. A store
/// that cannot be read is an error (the server does not start); so is a
/// damaged session unless `config.quarantine_damaged`.
pub async fn open(config: Config) -> Result<App, DurableError> {
    let at = match (&config.store_url, &config.data_dir) {
        (Some(url), _) => At::Postgres(url.clone()),
        (None, Some(dir)) => At::Dir(dir.clone()),
        (None, None) => return Ok(App::new(config)),
    };
    tokio::task::spawn_blocking(move || open_blocking(config, at))
        .await
        .map_err(DurableError::Task)?
}

/// Where the store is.
enum At {
    Dir(PathBuf),
    Postgres(String),
}

fn open_blocking(config: Config, at: At) -> Result<App, DurableError> {
    let mut opened = match at {
        At::Dir(dir) => Opened::new(&db_path(&dir)?)?,
        At::Postgres(url) => {
            let node = config.node.clone().map(|name| Node {
                name,
                lease: config.lease,
            });
            Opened::postgres(&url, node)?
        }
    };
    let app = App::with_store(config, Some(opened.store().clone()));
    let live = std::mem::take(&mut opened.sessions);
    let (n, logged) = (live.len(), live.iter().map(|s| s.log.len()).sum::<usize>());
    for s in live {
        let id = s.id.clone();
        match restore_one(&app.config, opened.store(), s) {
            Ok(session) => register(&app, session),
            Err(damage) if app.config.quarantine_damaged => {
                let reason = chain(&damage);
                tracing::error!(session = %id, %reason,
                    "damaged session quarantined (its records are kept in the store)");
                opened.quarantine(Quarantined::now(&id, reason))?;
            }
            Err(damage) => {
                let damage = Box::new(damage);
                let place = opened.place();
                return Err(DurableError::Damaged { place, damage });
            }
        }
    }
    retry_quarantined(&app, &mut opened)?;
    let store = opened.start(app.config.commit_interval)?;
    let quarantined = store.quarantined();
    for q in &quarantined {
        tracing::warn!(session = %q.id, reason = %q.reason,
            since = %crate::service::ops::time::rfc3339(q.since), "session quarantined, not served");
    }
    tracing::info!(
        sessions = app.registry.len(),
        stored = n,
        log_entries = logged,
        quarantined = quarantined.len(),
        "sessions restored"
    );
    Ok(app)
}

fn register(app: &App, session: Session) {
    session.touch();
    app.registry.restore(Arc::new(session));
}

/// Tries each quarantined session again: one that restores now is moved
/// back and served; the others stay, with their first reason.
fn retry_quarantined(app: &App, opened: &mut Opened) -> Result<(), DurableError> {
    for s in std::mem::take(&mut opened.quarantined) {
        let id = s.id.clone();
        if app.registry.get(&id).is_ok() {
            continue;
        }
        if let Ok(session) = restore_one(&app.config, opened.store(), s) {
            opened.release(&id)?;
            tracing::warn!(session = %id, "a quarantined session restores now: served again");
            register(app, session);
        }
    }
    Ok(())
}

/// Snapshots every session (graceful shutdown), so that the next start
/// replays no log.
pub async fn snapshot_all(app: &App) {
    for s in app.registry.list() {
        if let Err(e) = s.persist().await {
            tracing::error!(session = %s.id, error = %e, "snapshot at shutdown failed");
        }
    }
}

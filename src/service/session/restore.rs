//! Restoring a session from its records: the latest snapshot (if any)
//! gives its model, estimator state, counters and history (without one, the
//! creation record's model, and the state an imported session started
//! from); the log entries after it (batches, resets, model changes) are
//! replayed through that estimator, which is deterministic, so the session
//! is exactly what it was after its last logged entry. A simulation
//! is not resumed: one that was running is restored as `interrupted`. The
//! `rejected` counter is as of the latest snapshot (refusals are not logged).

use std::time::{Duration, UNIX_EPOCH};

use crate::core::estimator::RestoreError;
use crate::service::config::Config;
use crate::service::session::control::ControlError;
use crate::service::session::error::SessionError;
use crate::service::session::fit::SessionLimits;
use crate::service::session::live::{Session, SessionInit};
use crate::service::session::records::{Batch, SessionRecord, SnapshotJson};
use crate::service::session::step;
use crate::service::session::token::TokenHash;
use crate::service::store::{Store, StoredSession};
use crate::wire::ModelError;
use crate::wire::batch::Shape;
use crate::wire::session::{Kind, Status};

/// Why a stored session cannot be restored.
#[derive(Debug, thiserror::Error)]
#[error("session {id}: {part}")]
pub struct SessionDamage {
    /// The session.
    pub id: String,
    /// Which record: "creation record", "snapshot", "log entry 12", ...
    pub part: String,
    /// What is wrong with it.
    #[source]
    pub cause: DamageCause,
}

/// What is wrong with a stored record.
#[derive(Debug, thiserror::Error)]
pub enum DamageCause {
    /// Its JSON does not parse.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// Its model does not validate.
    #[error(transparent)]
    Model(#[from] ModelError),
    /// Its estimator state does not fit its model.
    #[error(transparent)]
    State(#[from] RestoreError),
    /// A logged batch is refused by the estimator.
    #[error(transparent)]
    Replay(#[from] SessionError),
    /// A logged reset or model change is refused.
    #[error(transparent)]
    Control(Box<ControlError>),
    /// It parses but contradicts itself.
    #[error("{0}")]
    Inconsistent(String),
}

impl From<ControlError> for DamageCause {
    fn from(e: ControlError) -> Self {
        DamageCause::Control(Box::new(e))
    }
}

fn damage(id: &str, part: &str, cause: impl Into<DamageCause>) -> SessionDamage {
    SessionDamage {
        id: id.to_string(),
        part: part.to_string(),
        cause: cause.into(),
    }
}

fn inconsistent(id: &str, part: &str, what: impl std::fmt::Display) -> SessionDamage {
    damage(id, part, DamageCause::Inconsistent(what.to_string()))
}

/// The session of stored records `s`, made with the limits of `config` and
/// made durable in `store`; or what is wrong with them.
pub fn restore_one(
    config: &Config,
    store: &Store,
    s: StoredSession,
) -> Result<Session, SessionDamage> {
    let id = s.id.as_str();
    let rec: SessionRecord =
        serde_json::from_slice(&s.record).map_err(|e| damage(id, "creation record", e))?;
    if rec.id != id {
        return Err(inconsistent(
            id,
            "creation record",
            "id differs from its key",
        ));
    }
    let kind = Kind::parse(&rec.kind).ok_or_else(|| inconsistent(id, "kind", &rec.kind))?;
    let token = TokenHash::from_hex(&rec.token_sha256)
        .ok_or_else(|| inconsistent(id, "token hash", "not 64 hex digits"))?;
    let created_at = UNIX_EPOCH + Duration::from_nanos(rec.created_at_ns);
    let epoch = rec.epoch_of();
    let mut snapshot = match &s.snapshot {
        None => None,
        Some(bytes) => {
            let snap: SnapshotJson =
                serde_json::from_slice(bytes).map_err(|e| damage(id, "snapshot", e))?;
            let snap = snap.into_snapshot();
            Some(snap.map_err(|what| inconsistent(id, "snapshot", what))?)
        }
    };
    let covered = snapshot.as_ref().map_or(0, |s| s.seq);
    // The model then: the snapshot's, else the creation record's.
    let (spec, part) = match snapshot.as_mut().and_then(|s| s.model.take()) {
        Some(spec) => (spec, "snapshot model"),
        None => (rec.model, "model"),
    };
    let model = spec.validate().map_err(|e| damage(id, part, e))?;
    let init = SessionInit {
        kind,
        label: rec.label,
        spec,
        model,
        simulation: rec.simulation,
        limits: SessionLimits::of(config),
        // Where an imported session started, unless a snapshot says more.
        state: match snapshot {
            None => rec.state.as_ref().map(Into::into),
            Some(_) => None,
        },
        diagnostics: rec.diagnostics,
        reorder_window: rec.reorder_window,
        epoch: Some(epoch),
    };
    let part = if snapshot.is_some() {
        "snapshot"
    } else {
        "creation record state"
    };
    let session = Session::restored(s.id.clone(), token, init, created_at, snapshot)
        .map_err(|e| damage(id, part, e))?;
    let mut session = session.with_store(store.clone(), config.snapshot_every);
    replay_log(&mut session, &s.log, covered)?;
    if kind == Kind::Simulation && session.status() == Status::Running {
        session.set_status(Status::Interrupted);
    }
    Ok(session)
}

/// Replays the log entries after seq `covered` (batches, resets, model
/// changes) through `session`.
fn replay_log(
    session: &mut Session,
    log: &[(u64, Vec<u8>)],
    covered: u64,
) -> Result<(), SessionDamage> {
    let id = session.id.clone();
    for (seq, bytes) in log {
        if *seq <= covered {
            continue;
        }
        let at = format!("log entry {seq}");
        let batch: Batch = serde_json::from_slice(bytes).map_err(|e| damage(&id, &at, e))?;
        if let Some(control) = batch.control {
            session
                .replay_control(*seq, control)
                .map_err(|e| damage(&id, &at, e))?;
            continue;
        }
        let replayed = step::Batch {
            samples: &batch.samples,
            truth: batch.truth.as_deref(),
            shape: Shape::Many,
        };
        session
            .replay(*seq, replayed)
            .map_err(|e| damage(&id, &at, e))?;
    }
    Ok(())
}

//! Durable sessions: the JSON of the store's records (creation record, log
//! batch, snapshot with the serde mirror of [`EstimatorState`]) and the
//! restore on start.
//!
//! Restore: each session's latest snapshot (if any) gives its estimator
//! state, counters and history; the log entries after it are replayed
//! through that estimator, which is deterministic, so the session is exactly
//! what it was after its last logged batch. A simulation is not resumed: one
//! that was running is restored with status `interrupted`. The `rejected`
//! counter is as of the latest snapshot (rejected batches are not logged).
//!
//! A session whose records do not parse or do not restore is a
//! [`SessionDamage`]: with `--quarantine-damaged` (the default) it is set
//! aside in the store's quarantine tables and the others are served;
//! without, the server does not start. Each start tries the quarantined
//! sessions again and serves any that restores now.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::Value;
use tokio_tungstenite::tungstenite::Utf8Bytes;

use super::auth::TokenHash;
use super::error::ApiError;
use super::session::{
    Kind, RestoredState, Session, SessionInit, SessionLimits, SnapshotData, Status,
};
use super::state::App;
use super::store::{OpenError, Opened, Quarantined, Store, StoredSession, db_path};
use crate::core::estimator::{IdentificationStateData, RestoreError, SveState};
use crate::core::mmae::MmaeState;
use crate::core::{Estimator, EstimatorState};
use crate::wire::{ModelError, ModelSpec, Sample};

use super::Config;

/// An f64 that survives JSON exactly: finite numbers as numbers (shortest
/// round-trip form), others as `"NaN"`, `"inf"`, `"-inf"`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct F(pub f64);

impl Serialize for F {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_finite() {
            s.serialize_f64(v)
        } else if v.is_nan() {
            s.serialize_str("NaN")
        } else if v > 0.0 {
            s.serialize_str("inf")
        } else {
            s.serialize_str("-inf")
        }
    }
}

impl<'de> Deserialize<'de> for F {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = F;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a number, \"NaN\", \"inf\" or \"-inf\"")
            }
            fn visit_f64<E>(self, v: f64) -> Result<F, E> {
                Ok(F(v))
            }
            fn visit_u64<E>(self, v: u64) -> Result<F, E> {
                Ok(F(v as f64))
            }
            fn visit_i64<E>(self, v: i64) -> Result<F, E> {
                Ok(F(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<F, E> {
                match v {
                    "NaN" => Ok(F(f64::NAN)),
                    "inf" => Ok(F(f64::INFINITY)),
                    "-inf" => Ok(F(f64::NEG_INFINITY)),
                    _ => Err(E::invalid_value(de::Unexpected::Str(v), &self)),
                }
            }
        }
        d.deserialize_any(V)
    }
}

fn fv(v: &[f64]) -> Vec<F> {
    v.iter().map(|x| F(*x)).collect()
}

fn vf(v: &[F]) -> Vec<f64> {
    v.iter().map(|x| x.0).collect()
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SveJson {
    p: Vec<F>,
    xhat: Vec<F>,
    rho: F,
    d: F,
    verifiable: bool,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct MmaeJson {
    filters: Vec<(Vec<F>, Vec<F>)>,
    log_p: Vec<F>,
    probabilities: Vec<F>,
    mean: Vec<F>,
    cov: Vec<F>,
    cached_intervals: Vec<F>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct IdentificationJson {
    mmae: MmaeJson,
    mean: F,
    std: F,
    interval: [F; 2],
    bounds: Vec<F>,
}

/// The serde mirror of [`EstimatorState`] (the core has no serde).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimatorStateJson {
    sve: SveJson,
    t: F,
    u: Vec<F>,
    identification: Option<IdentificationJson>,
}

impl From<&EstimatorState> for EstimatorStateJson {
    fn from(s: &EstimatorState) -> Self {
        Self {
            sve: SveJson {
                p: fv(&s.sve.p),
                xhat: fv(&s.sve.xhat),
                rho: F(s.sve.rho),
                d: F(s.sve.d),
                verifiable: s.sve.verifiable,
            },
            t: F(s.t),
            u: fv(&s.u),
            identification: s.identification.as_ref().map(|i| IdentificationJson {
                mmae: MmaeJson {
                    filters: i.mmae.filters.iter().map(|(x, p)| (fv(x), fv(p))).collect(),
                    log_p: fv(&i.mmae.log_p),
                    probabilities: fv(&i.mmae.probabilities),
                    mean: fv(&i.mmae.mean),
                    cov: fv(&i.mmae.cov),
                    cached_intervals: fv(&i.mmae.cached_intervals),
                },
                mean: F(i.mean),
                std: F(i.std),
                interval: [F(i.interval.0), F(i.interval.1)],
                bounds: fv(&i.bounds),
            }),
        }
    }
}

impl From<&EstimatorStateJson> for EstimatorState {
    fn from(s: &EstimatorStateJson) -> Self {
        Self {
            sve: SveState {
                p: vf(&s.sve.p),
                xhat: vf(&s.sve.xhat),
                rho: s.sve.rho.0,
                d: s.sve.d.0,
                verifiable: s.sve.verifiable,
            },
            t: s.t.0,
            u: vf(&s.u),
            identification: s.identification.as_ref().map(|i| IdentificationStateData {
                mmae: MmaeState {
                    filters: i.mmae.filters.iter().map(|(x, p)| (vf(x), vf(p))).collect(),
                    log_p: vf(&i.mmae.log_p),
                    probabilities: vf(&i.mmae.probabilities),
                    mean: vf(&i.mmae.mean),
                    cov: vf(&i.mmae.cov),
                    cached_intervals: vf(&i.mmae.cached_intervals),
                },
                mean: i.mean.0,
                std: i.std.0,
                interval: (i.interval[0].0, i.interval[1].0),
                bounds: vf(&i.bounds),
            }),
        }
    }
}

/// A session's creation record (never its token: only the token's SHA-256).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SessionRecord {
    id: String,
    kind: String,
    label: Option<String>,
    model: ModelSpec,
    token_sha256: String,
    /// Unix time, ns.
    created_at_ns: u64,
    simulation: Option<Value>,
}

#[derive(Serialize)]
struct BatchRef<'a> {
    samples: &'a [Sample],
    #[serde(skip_serializing_if = "Option::is_none")]
    truth: Option<&'a [Vec<f64>]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct Batch {
    samples: Vec<Sample>,
    #[serde(default)]
    truth: Option<Vec<Vec<f64>>>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct SnapshotJson {
    seq: u64,
    samples: u64,
    rejected: u64,
    status: String,
    last_t: Option<F>,
    latest: Option<String>,
    history: Vec<(F, String)>,
    estimator: EstimatorStateJson,
}

fn to_vec(v: &impl Serialize) -> Vec<u8> {
    // Serializing these plain structs to memory cannot fail.
    serde_json::to_vec(v).unwrap_or_default()
}

/// The creation record of `s`.
pub fn record_json(s: &Session) -> Vec<u8> {
    let ns = unix_ns(s.created_at);
    to_vec(&SessionRecord {
        id: s.id.clone(),
        kind: s.kind.as_str().to_string(),
        label: s.label.clone(),
        model: s.spec.clone(),
        token_sha256: s.token().to_hex(),
        created_at_ns: ns,
        simulation: s.simulation.clone(),
    })
}

/// A log entry: the batch's samples (and the simulator's true states).
pub fn batch_json(samples: &[Sample], truth: Option<&[Vec<f64>]>) -> Vec<u8> {
    to_vec(&BatchRef { samples, truth })
}

/// A snapshot.
pub fn snapshot_json(d: &SnapshotData) -> Vec<u8> {
    to_vec(&SnapshotJson {
        seq: d.seq,
        samples: d.samples,
        rejected: d.rejected,
        status: d.status.as_str().to_string(),
        last_t: d.last_t.map(F),
        latest: d.latest.as_ref().map(|e| e.as_str().to_string()),
        history: d
            .history
            .iter()
            .map(|(t, e)| (F(*t), e.as_str().to_string()))
            .collect(),
        estimator: (&d.est).into(),
    })
}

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
    Replay(#[from] ApiError),
    /// It parses but contradicts itself.
    #[error("{0}")]
    Inconsistent(String),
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

/// Why the durable sessions could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum DurableError {
    /// The store itself.
    #[error(transparent)]
    Store(#[from] OpenError),
    /// A session does not restore and `--quarantine-damaged` is off.
    #[error(
        "the store at {} holds a damaged session and --quarantine-damaged is off (with it on, \
         the session is set aside in the store and the others are served)",
        path.display()
    )]
    Damaged {
        /// The database file.
        path: PathBuf,
        /// The session and what is wrong with it.
        #[source]
        damage: Box<SessionDamage>,
    },
    /// The blocking task that opens the store failed.
    #[error("opening the store")]
    Task(#[source] tokio::task::JoinError),
}

/// `e` and its sources, joined by ": ".
fn chain(e: &dyn std::error::Error) -> String {
    let mut s = e.to_string();
    let mut next = e.source();
    while let Some(cause) = next {
        s.push_str(": ");
        s.push_str(&cause.to_string());
        next = cause.source();
    }
    s
}

fn restore_one(app: &App, store: &Store, s: StoredSession) -> Result<Session, SessionDamage> {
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
    let model = rec.model.validate().map_err(|e| damage(id, "model", e))?;
    let kind = match rec.kind.as_str() {
        "estimator" => Kind::Estimator,
        "simulation" => Kind::Simulation,
        k => return Err(inconsistent(id, "kind", k)),
    };
    let token = TokenHash::from_hex(&rec.token_sha256)
        .ok_or_else(|| inconsistent(id, "token hash", "not 64 hex digits"))?;
    let created_at = UNIX_EPOCH + Duration::from_nanos(rec.created_at_ns);
    let state = match &s.snapshot {
        None => RestoredState {
            est: Estimator::new(&model),
            history: Vec::new(),
            last_t: None,
            latest: None,
            seq: 0,
            samples: 0,
            rejected: 0,
            status: Status::Running,
        },
        Some(bytes) => {
            let snap: SnapshotJson =
                serde_json::from_slice(bytes).map_err(|e| damage(id, "snapshot", e))?;
            let est = Estimator::restore(&model, &(&snap.estimator).into())
                .map_err(|e| damage(id, "snapshot", e))?;
            RestoredState {
                est,
                history: snap
                    .history
                    .into_iter()
                    .map(|(t, e)| (t.0, Utf8Bytes::from(e)))
                    .collect(),
                last_t: snap.last_t.map(|t| t.0),
                latest: snap.latest.map(Utf8Bytes::from),
                seq: snap.seq,
                samples: snap.samples,
                rejected: snap.rejected,
                status: Status::parse(&snap.status)
                    .ok_or_else(|| inconsistent(id, "snapshot status", &snap.status))?,
            }
        }
    };
    let covered = state.seq;
    let init = SessionInit {
        kind,
        label: rec.label,
        spec: rec.model,
        model,
        simulation: rec.simulation,
        limits: SessionLimits::of(&app.config),
    };
    let mut session = Session::restored(s.id.clone(), token, init, created_at, state)
        .with_store(store.clone(), app.config.snapshot_every);
    for (seq, bytes) in &s.log {
        if *seq <= covered {
            continue;
        }
        let batch: Batch = serde_json::from_slice(bytes)
            .map_err(|e| damage(id, &format!("log entry {seq}"), e))?;
        session
            .replay(*seq, &batch.samples, batch.truth.as_deref())
            .map_err(|e| damage(id, &format!("log entry {seq}"), e))?;
    }
    if kind == Kind::Simulation && session.status() == Status::Running {
        session.set_status(Status::Interrupted);
    }
    Ok(session)
}

/// Opens the store of `config.data_dir`, restores every session in it, and
/// returns the server state holding them. A store that cannot be read is an
/// error (the server does not start); so is a damaged session unless
/// `config.quarantine_damaged`.
pub async fn open(config: Config) -> Result<App, DurableError> {
    let Some(dir) = config.data_dir.clone() else {
        return Ok(App::new(config));
    };
    tokio::task::spawn_blocking(move || open_blocking(config, &dir))
        .await
        .map_err(DurableError::Task)?
}

fn open_blocking(config: Config, dir: &Path) -> Result<App, DurableError> {
    let path = db_path(dir)?;
    let mut opened = Opened::new(&path)?;
    let app = App::with_store(config, Some(opened.store().clone()));
    let live = std::mem::take(&mut opened.sessions);
    let (n, logged) = (live.len(), live.iter().map(|s| s.log.len()).sum::<usize>());
    for s in live {
        let id = s.id.clone();
        match restore_one(&app, opened.store(), s) {
            Ok(session) => register(&app, session),
            Err(damage) if app.config.quarantine_damaged => {
                let reason = chain(&damage);
                tracing::error!(session = %id, %reason,
                    "damaged session quarantined (its records are kept in the store)");
                opened.quarantine(Quarantined::now(&id, reason))?;
            }
            Err(damage) => {
                let damage = Box::new(damage);
                return Err(DurableError::Damaged { path, damage });
            }
        }
    }
    retry_quarantined(&app, &mut opened)?;
    let store = opened.start(app.config.commit_interval)?;
    let quarantined = store.quarantined();
    for q in &quarantined {
        tracing::warn!(session = %q.id, reason = %q.reason,
            since = %super::time::rfc3339(q.since), "session quarantined, not served");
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
        if let Ok(session) = restore_one(app, opened.store(), s) {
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

/// Unix time of `t` in ns, as the store keeps it.
fn unix_ns(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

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

use std::sync::Arc;
use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::Value;
use tokio_tungstenite::tungstenite::Utf8Bytes;

use super::auth::TokenHash;
use super::session::{
    Kind, RestoredState, Session, SessionInit, SessionLimits, SnapshotData, Status,
};
use super::state::App;
use super::store::{Store, StoreError, StoredSession, db_path};
use crate::core::estimator::{IdentificationStateData, SveState};
use crate::core::mmae::MmaeState;
use crate::core::{Estimator, EstimatorState};
use crate::wire::{ModelSpec, Sample};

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

fn corrupt(id: &str, what: &str, e: impl std::fmt::Display) -> StoreError {
    StoreError(format!("the store is corrupt: session {id}: {what}: {e}"))
}

fn restore_one(app: &App, store: &Store, s: StoredSession) -> Result<Session, StoreError> {
    let id = s.id.as_str();
    let rec: SessionRecord =
        serde_json::from_slice(&s.record).map_err(|e| corrupt(id, "creation record", e))?;
    if rec.id != id {
        return Err(corrupt(id, "creation record", "id differs from its key"));
    }
    let model = rec
        .model
        .validate()
        .map_err(|e| corrupt(id, "model", format!("{}: {}", e.field, e.reason)))?;
    let kind = match rec.kind.as_str() {
        "estimator" => Kind::Estimator,
        "simulation" => Kind::Simulation,
        k => return Err(corrupt(id, "kind", k)),
    };
    let token = TokenHash::from_hex(&rec.token_sha256)
        .ok_or_else(|| corrupt(id, "token hash", "not 64 hex digits"))?;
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
                serde_json::from_slice(bytes).map_err(|e| corrupt(id, "snapshot", e))?;
            let est = Estimator::restore(&model, &(&snap.estimator).into())
                .map_err(|e| corrupt(id, "snapshot", e))?;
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
                    .ok_or_else(|| corrupt(id, "snapshot status", &snap.status))?,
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
            .map_err(|e| corrupt(id, &format!("log entry {seq}"), e))?;
        session
            .replay(*seq, &batch.samples, batch.truth.as_deref())
            .map_err(|e| corrupt(id, &format!("log entry {seq}"), e))?;
    }
    if kind == Kind::Simulation && session.status() == Status::Running {
        session.set_status(Status::Interrupted);
    }
    Ok(session)
}

/// Opens the store of `config.data_dir`, restores every session in it, and
/// returns the server state holding them. A store that cannot be read is an
/// error (the server does not start).
pub async fn open(config: Config) -> Result<App, StoreError> {
    let Some(dir) = config.data_dir.clone() else {
        return Ok(App::new(config));
    };
    let interval = config.commit_interval;
    let (store, stored) = tokio::task::spawn_blocking(move || {
        let path = db_path(&dir)?;
        Store::open(&path, interval)
    })
    .await
    .map_err(|e| StoreError(format!("opening the store: {e}")))??;
    let app = App::with_store(config, Some(store.clone()));
    let n = stored.len();
    let mut logged = 0;
    for s in stored {
        logged += s.log.len();
        match restore_one(&app, &store, s) {
            Ok(session) => {
                session.touch();
                app.registry.restore(Arc::new(session));
            }
            Err(e) => {
                store.close().await;
                return Err(e);
            }
        }
    }
    tracing::info!(sessions = n, log_entries = logged, "sessions restored");
    Ok(app)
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

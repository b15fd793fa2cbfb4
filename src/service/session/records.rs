//! The JSON of a session's records in the store: its creation record (the
//! token's SHA-256, never the token; the state an imported session starts
//! from), a log entry (a batch, or a control change: a reset, a model
//! change), and a snapshot with the serde mirror of [`EstimatorState`]
//! ([`crate::wire::state`]) and the model then.

use std::time::{SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use crate::core::EstimatorState;
use crate::service::session::estimate::EstimateJson;
use crate::service::session::live::Session;
use crate::service::session::snapshot::Snapshot;
use crate::wire::model::ResetSpec;
use crate::wire::session::Status;
use crate::wire::state::{EstimatorStateJson, F};
use crate::wire::{ModelSpec, Sample};

/// A session's creation record (never its token: only the token's SHA-256).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct SessionRecord {
    pub(super) id: String,
    pub(super) kind: String,
    pub(super) label: Option<String>,
    pub(super) model: ModelSpec,
    pub(super) token_sha256: String,
    /// Unix time, ns.
    pub(super) created_at_ns: u64,
    pub(super) simulation: Option<Value>,
    /// The state an imported session starts from (none: the model's initial set).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) state: Option<EstimatorStateJson>,
    /// The per-sample diagnostics on (records from before them: off).
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub(super) diagnostics: bool,
}

#[derive(Serialize)]
struct BatchRef<'a> {
    samples: &'a [Sample],
    #[serde(skip_serializing_if = "Option::is_none")]
    truth: Option<&'a [Vec<f64>]>,
}

/// A control change as the log keeps it.
#[derive(Serialize, Deserialize)]
#[serde(untagged, deny_unknown_fields)]
pub(super) enum Control {
    /// A model change (`PUT .../model`) and whether it reset the estimator.
    Model { model: ModelSpec, reset: bool },
    /// A reset, its `t` filled in.
    Reset { reset: ResetSpec },
}

#[derive(Serialize)]
struct ControlRef<'a> {
    control: &'a Control,
}

/// A log entry: a batch (`{"samples", "truth"?}`, as every entry was before
/// control changes) or a control change (`{"control"}`).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Batch {
    #[serde(default)]
    pub(super) samples: Vec<Sample>,
    #[serde(default)]
    pub(super) truth: Option<Vec<Vec<f64>>>,
    #[serde(default)]
    pub(super) control: Option<Control>,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct SnapshotJson {
    pub(super) seq: u64,
    pub(super) samples: u64,
    pub(super) rejected: u64,
    pub(super) status: String,
    pub(super) last_t: Option<F>,
    pub(super) latest: Option<String>,
    pub(super) history: Vec<(F, String)>,
    pub(super) estimator: EstimatorStateJson,
    /// The model then (snapshots from before model changes: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) model: Option<ModelSpec>,
}

fn to_vec(v: &impl Serialize) -> Vec<u8> {
    // Serializing these plain structs to memory cannot fail.
    serde_json::to_vec(v).unwrap_or_default()
}

/// What a session was created from, beside what it holds itself.
pub struct Origin<'a> {
    /// The model as given.
    pub spec: &'a ModelSpec,
    /// The state it starts from, if imported.
    pub state: Option<&'a EstimatorState>,
    /// The per-sample diagnostics on.
    pub diagnostics: bool,
}

/// The creation record of `s`, created from `origin`.
pub fn record_json(s: &Session, origin: &Origin) -> Vec<u8> {
    let ns = unix_ns(s.created_at);
    to_vec(&SessionRecord {
        id: s.id.clone(),
        kind: s.kind.as_str().to_string(),
        label: s.label.clone(),
        model: origin.spec.clone(),
        token_sha256: s.token().to_hex(),
        created_at_ns: ns,
        simulation: s.simulation.clone(),
        state: origin.state.map(EstimatorStateJson::from),
        diagnostics: origin.diagnostics,
    })
}

/// A log entry: the batch's samples (and the simulator's true states).
pub fn batch_json(samples: &[Sample], truth: Option<&[Vec<f64>]>) -> Vec<u8> {
    to_vec(&BatchRef { samples, truth })
}

/// A log entry: a control change.
pub(super) fn control_json(control: &Control) -> Vec<u8> {
    to_vec(&ControlRef { control })
}

/// A snapshot.
pub fn snapshot_json(d: &Snapshot) -> Vec<u8> {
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
        model: d.model.clone(),
    })
}

impl SnapshotJson {
    /// The snapshot's state; `Err` with its status if this server does not
    /// know it.
    pub(super) fn into_snapshot(self) -> Result<Snapshot, String> {
        let Some(status) = Status::parse(&self.status) else {
            return Err(self.status);
        };
        Ok(Snapshot {
            est: (&self.estimator).into(),
            model: self.model,
            history: self
                .history
                .into_iter()
                .map(|(t, e)| (t.0, EstimateJson::from(e)))
                .collect(),
            last_t: self.last_t.map(|t| t.0),
            latest: self.latest.map(EstimateJson::from),
            seq: self.seq,
            samples: self.samples,
            rejected: self.rejected,
            status,
        })
    }
}

/// Unix time of `t` in ns, as the store keeps it.
fn unix_ns(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

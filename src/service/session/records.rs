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
use crate::service::session::reorder::HeldSample;
use crate::service::session::shown::Held;
use crate::service::session::snapshot::{ReorderParts, Snapshot};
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
    /// The reorder window, seconds (records from before them: none).
    #[serde(default, skip_serializing_if = "is_zero")]
    pub(super) reorder_window: f64,
    /// The epoch of its seqs (records from before them: see [`epoch_of`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) epoch: Option<String>,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

impl SessionRecord {
    /// The epoch of its seqs: the record's, or, for a record from before
    /// epochs, one made of its creation time (the same at every restart).
    pub(super) fn epoch_of(&self) -> String {
        self.epoch
            .clone()
            .unwrap_or_else(|| format!("{:08x}", (self.created_at_ns >> 20) as u32))
    }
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
    Model { model: Box<ModelSpec>, reset: bool },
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
    /// Seq of the latest estimate (snapshots from before seqs: `samples`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) produced: Option<u64>,
    /// The reorder window's samples (sessions with one).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) reorder: Option<ReorderJson>,
}

/// A reorder window in a snapshot (see [`ReorderParts`]).
#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct ReorderJson {
    floor: F,
    base: u64,
    checkpoint: EstimatorStateJson,
    samples: Vec<Sample>,
    seqs: Vec<u64>,
}

impl From<&ReorderParts> for ReorderJson {
    fn from(p: &ReorderParts) -> Self {
        Self {
            floor: F(p.floor),
            base: p.base,
            checkpoint: (&p.checkpoint).into(),
            samples: p.samples.iter().map(|h| h.sample.clone()).collect(),
            seqs: p.samples.iter().map(|h| h.seq).collect(),
        }
    }
}

impl ReorderJson {
    fn parts(self) -> Result<ReorderParts, String> {
        if self.samples.len() != self.seqs.len() {
            return Err("reorder: samples and seqs differ in length".into());
        }
        Ok(ReorderParts {
            floor: self.floor.0,
            base: self.base,
            checkpoint: (&self.checkpoint).into(),
            samples: self
                .samples
                .into_iter()
                .zip(self.seqs)
                .map(|(sample, seq)| HeldSample { sample, seq })
                .collect(),
        })
    }
}

/// The seq an estimate's JSON starts with (`{"seq":N,`), if it has one.
fn leading_seq(json: &str) -> Option<u64> {
    let rest = json.strip_prefix("{\"seq\":")?;
    let end = rest.find(|c: char| !c.is_ascii_digit())?;
    rest[..end].parse().ok()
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
        reorder_window: s.reorder_window(),
        epoch: Some(s.epoch().to_string()),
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
            .map(|h| (F(h.t), h.json.as_str().to_string()))
            .collect(),
        estimator: (&d.est).into(),
        model: d.model.clone(),
        produced: Some(d.produced),
        reorder: d.reorder.as_ref().map(ReorderJson::from),
    })
}

impl SnapshotJson {
    /// The snapshot's state; `Err` with what this server does not know of
    /// it (its status) or what contradicts itself.
    pub(super) fn into_snapshot(self) -> Result<Snapshot, String> {
        let Some(status) = Status::parse(&self.status) else {
            return Err(format!("status {:?}", self.status));
        };
        let produced = self.produced.unwrap_or(self.samples);
        // Estimates from before seqs are numbered back from the latest.
        let n = self.history.len() as u64;
        let history = self
            .history
            .into_iter()
            .enumerate()
            .map(|(i, (t, e))| Held {
                t: t.0,
                seq: leading_seq(&e).unwrap_or((produced + 1 + i as u64).saturating_sub(n)),
                json: EstimateJson::from(e),
            })
            .collect();
        Ok(Snapshot {
            est: (&self.estimator).into(),
            model: self.model,
            produced,
            reorder: self.reorder.map(ReorderJson::parts).transpose()?,
            history,
            last_t: self.last_t.map(|t| t.0),
            latest: self.latest.map(EstimateJson::from),
            seq: self.seq,
            samples: self.samples,
            rejected: self.rejected,
            status,
        })
    }
}

/// Unix time of `t` in ns (0 before the epoch), as the store keeps it.
pub fn unix_ns(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH)
        .map(|d| d.as_nanos() as u64)
        .unwrap_or(0)
}

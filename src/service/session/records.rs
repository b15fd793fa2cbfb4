//! The JSON of a session's records in the store: its creation record (the
//! token's SHA-256, never the token), a log entry (a batch), and a snapshot
//! with the serde mirror of [`EstimatorState`] (the core has no serde).

use std::time::{SystemTime, UNIX_EPOCH};

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::Value;

use crate::core::EstimatorState;
use crate::core::estimator::{IdentificationStateData, SveState};
use crate::core::mmae::MmaeState;
use crate::service::session::estimate::EstimateJson;
use crate::service::session::live::Session;
use crate::service::session::snapshot::Snapshot;
use crate::wire::session::Status;
use crate::wire::{ModelSpec, Sample};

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
pub(super) struct SessionRecord {
    pub(super) id: String,
    pub(super) kind: String,
    pub(super) label: Option<String>,
    pub(super) model: ModelSpec,
    pub(super) token_sha256: String,
    /// Unix time, ns.
    pub(super) created_at_ns: u64,
    pub(super) simulation: Option<Value>,
}

#[derive(Serialize)]
struct BatchRef<'a> {
    samples: &'a [Sample],
    #[serde(skip_serializing_if = "Option::is_none")]
    truth: Option<&'a [Vec<f64>]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Batch {
    pub(super) samples: Vec<Sample>,
    #[serde(default)]
    pub(super) truth: Option<Vec<Vec<f64>>>,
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

//! An estimator's state on the wire: the serde mirror of [`EstimatorState`]
//! (the core has no serde), with every f64 kept exactly ([`F`]), and the
//! export a session gives (`GET /v1/sessions/{id}/state`), which a new
//! session (`POST /v1/sessions` with `{"model", "state"}`) and
//! `sved replay --state` continue from, bit for bit.

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use serde_json::value::RawValue;

use crate::core::estimator::{IdentificationStateData, SveState};
use crate::core::mmae::MmaeState;
use crate::core::{Estimator, EstimatorState, Model};
use crate::wire::ModelSpec;
use crate::wire::model::{ModelInputError, parse_model};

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

/// What `GET /v1/sessions/{id}/state` answers: the session's model as
/// given, its estimator's state and whether its diagnostics are on.
#[derive(Serialize)]
pub struct StateExport<'a> {
    /// The model as given (the current one, after a model change).
    pub model: &'a ModelSpec,
    /// The estimator's state.
    pub state: EstimatorStateJson,
    /// Whether the per-sample diagnostics are on.
    pub diagnostics: bool,
}

impl<'a> StateExport<'a> {
    /// The export of `est`, an estimator of `model`.
    pub fn of(model: &'a ModelSpec, est: &Estimator) -> Self {
        Self {
            model,
            state: (&est.state()).into(),
            diagnostics: est.diagnostics_enabled(),
        }
    }
}

/// Why an exported state cannot be continued from.
#[derive(Debug, thiserror::Error)]
pub enum StateInputError {
    /// Not JSON, or not an export's shape.
    #[error("{}", crate::wire::batch::message(.0))]
    Json(serde_json::Error),
    /// Its model does not parse or validate.
    #[error(transparent)]
    Model(#[from] ModelInputError),
    /// Its `state` is not an estimator state's shape.
    #[error("state: {}", crate::wire::batch::message(.0))]
    Shape(serde_json::Error),
}

/// The text of an estimator state (the `state` of an export) as the core's
/// [`EstimatorState`]; the error names what is wrong (`state: ...`).
pub fn parse_state(text: &str) -> Result<EstimatorState, StateInputError> {
    let json: EstimatorStateJson = serde_json::from_str(text).map_err(StateInputError::Shape)?;
    Ok((&json).into())
}

/// An export as read back: the model (as given and validated), the state,
/// and the diagnostics flag. Whether the state fits the model is
/// [`Estimator::restore`]'s to say.
#[derive(Debug)]
pub struct Imported {
    /// The model as given.
    pub spec: ModelSpec,
    /// The validated model.
    pub model: Model,
    /// The estimator's state.
    pub state: EstimatorState,
    /// Whether the diagnostics were on.
    pub diagnostics: bool,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ExportText<'a> {
    #[serde(borrow)]
    model: &'a RawValue,
    #[serde(borrow)]
    state: &'a RawValue,
    #[serde(default)]
    diagnostics: bool,
}

/// Parses the text of an export (`{"model", "state", "diagnostics"?}`).
pub fn parse_export(text: &str) -> Result<Imported, StateInputError> {
    let e: ExportText = serde_json::from_str(text).map_err(StateInputError::Json)?;
    let (spec, model) = parse_model(e.model.get())?;
    Ok(Imported {
        spec,
        model,
        state: parse_state(e.state.get())?,
        diagnostics: e.diagnostics,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_numbers_round_trip() {
        for v in [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            -0.0,
            1e-308,
            0.1,
        ] {
            let text = serde_json::to_string(&F(v)).unwrap();
            let back: F = serde_json::from_str(&text).unwrap();
            assert_eq!(back.0.to_bits(), v.to_bits(), "{text}");
        }
        assert!(serde_json::from_str::<F>("\"nan\"").is_err());
    }

    #[test]
    fn an_export_round_trips_bit_for_bit() {
        let text = r#"{"kind": "hts", "identification": {}}"#;
        let (spec, model) = parse_model(text).unwrap();
        let mut est = Estimator::new(&model);
        est.step(&crate::core::Measurement {
            t: 0.01,
            y: &[Some(0.3), Some(-0.1)],
            u: Some(&[12.5]),
        })
        .unwrap();
        let export = serde_json::to_string(&StateExport::of(&spec, &est)).unwrap();
        let back = parse_export(&export).unwrap();
        assert_eq!(back.spec, spec);
        assert_eq!(back.state, est.state());
        assert!(!back.diagnostics);
        let err = parse_export(r#"{"model": {"kind": "hts"}, "state": {}}"#);
        assert!(
            err.unwrap_err()
                .to_string()
                .starts_with("state: missing field")
        );
    }
}

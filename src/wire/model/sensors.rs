//! Named sensors of a linear or parametric model, and the outlier gate of
//! any model. A sensor has its own output matrix, IQC weight and (with
//! identification) measurement-noise covariance; the model's outputs are
//! the default sensor's (`c`, `r`) followed by each named sensor's, so a
//! sample of one sensor is a sample of the stacked outputs with the others
//! missing (docs/estimator.md, several sensors).

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::{
    MAX_DIMENSION, MAX_NAME, ModelError, Rows, err, matrix, positive, positive_definite,
    positive_semidefinite,
};
use crate::core::model::Sensor;

/// Most named sensors a model may have.
pub const MAX_SENSORS: usize = 16;

/// A named sensor as it appears on the wire.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// What samples call it (`"sensor": "gps"`).
    pub name: String,
    /// Its output matrix (p_s x n).
    pub c: Rows,
    /// Its IQC weight (p_s x p_s), positive semi-definite.
    pub r: Rows,
    /// Its MMAE measurement-noise covariance (p_s x p_s); required with
    /// identification.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measurement_noise: Option<Rows>,
}

/// The outlier gate: a measurement that would spend more than
/// `budget_share` of the budget left, d + rho(t_j-), is not applied.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct GateSpec {
    /// S > 0.
    pub budget_share: f64,
}

impl GateSpec {
    /// S, checked.
    pub(super) fn validate(gate: &Option<GateSpec>) -> Result<Option<f64>, ModelError> {
        match gate {
            None => Ok(None),
            Some(g) => positive("gate.budget_share", g.budget_share).map(Some),
        }
    }
}

/// The stacked outputs: C and R of every sensor, the default's first.
pub(super) struct Stacked {
    pub(super) c: DMatrix<f64>,
    pub(super) r: DMatrix<f64>,
    pub(super) sensors: Vec<Sensor>,
}

fn field(i: usize, what: &str) -> String {
    format!("sensors[{i}].{what}")
}

/// Checks the named sensors of a model with `n` states whose default sensor
/// is (`c`, `r`), and stacks them.
pub(super) fn stack(
    specs: Option<&[SensorSpec]>,
    n: usize,
    c: DMatrix<f64>,
    r: DMatrix<f64>,
) -> Result<Stacked, ModelError> {
    let specs = specs.unwrap_or_default();
    if specs.len() > MAX_SENSORS {
        return err(
            "sensors",
            format!("at most {MAX_SENSORS} sensors, has {}", specs.len()),
        );
    }
    let mut sensors: Vec<Sensor> = Vec::with_capacity(specs.len());
    let (mut cs, mut rs) = (vec![c], vec![r]);
    let mut offset = cs[0].nrows();
    for (i, s) in specs.iter().enumerate() {
        check_name(i, &s.name, &sensors)?;
        let ci = matrix(&field(i, "c"), &s.c, None, Some(n))?;
        let p = ci.nrows();
        if p == 0 {
            return err(&field(i, "c"), "a sensor needs at least one output row");
        }
        let rf = field(i, "r");
        let ri = positive_semidefinite(&rf, matrix(&rf, &s.r, Some(p), Some(p))?)?;
        sensors.push(Sensor {
            name: s.name.clone(),
            offset,
            len: p,
        });
        offset += p;
        if offset > MAX_DIMENSION {
            return err(
                "sensors",
                format!(
                    "at most {MAX_DIMENSION} outputs in all (the default sensor's and every named one's)"
                ),
            );
        }
        cs.push(ci);
        rs.push(ri);
    }
    Ok(Stacked {
        c: rows_stacked(&cs, n),
        r: block_diagonal(&rs),
        sensors,
    })
}

fn check_name(i: usize, name: &str, before: &[Sensor]) -> Result<(), ModelError> {
    let f = field(i, "name");
    let chars = name.chars().count();
    if chars == 0 || chars > MAX_NAME {
        return err(
            &f,
            format!("must have 1 to {MAX_NAME} characters, has {chars}"),
        );
    }
    if name.chars().any(char::is_control) {
        return err(&f, "must not contain control characters");
    }
    if before.iter().any(|s| s.name == name) {
        return err(&f, format!("\"{name}\" is given twice"));
    }
    Ok(())
}

/// The identification's V with each named sensor's measurement noise on
/// the block diagonal after the default sensor's `v`.
pub(super) fn stacked_noise(
    specs: Option<&[SensorSpec]>,
    v: DMatrix<f64>,
    sensors: &[Sensor],
) -> Result<DMatrix<f64>, ModelError> {
    let mut vs = vec![v];
    for (i, (spec, s)) in specs.unwrap_or_default().iter().zip(sensors).enumerate() {
        let f = field(i, "measurement_noise");
        let Some(v) = &spec.measurement_noise else {
            return err(
                &f,
                format!(
                    "required with identification: the sensor's {0}x{0} measurement-noise covariance",
                    s.len
                ),
            );
        };
        vs.push(positive_definite(
            &f,
            matrix(&f, v, Some(s.len), Some(s.len))?,
        )?);
    }
    Ok(block_diagonal(&vs))
}

fn rows_stacked(blocks: &[DMatrix<f64>], n: usize) -> DMatrix<f64> {
    let p = blocks.iter().map(DMatrix::nrows).sum();
    let mut out = DMatrix::zeros(p, n);
    let mut at = 0;
    for b in blocks {
        out.rows_mut(at, b.nrows()).copy_from(b);
        at += b.nrows();
    }
    out
}

fn block_diagonal(blocks: &[DMatrix<f64>]) -> DMatrix<f64> {
    let p = blocks.iter().map(DMatrix::nrows).sum();
    let mut out = DMatrix::zeros(p, p);
    let mut at = 0;
    for b in blocks {
        out.view_mut((at, at), (b.nrows(), b.nrows())).copy_from(b);
        at += b.nrows();
    }
    out
}

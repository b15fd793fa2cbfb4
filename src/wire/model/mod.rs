//! The Model wire format (docs/estimator.md section 6) and its validation into
//! [`crate::core::Model`]. Unknown fields are errors; every error names the field.

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};
use serde::{Deserialize, Serialize};

use crate::core::estimator::MAX_OUTPUTS;
use crate::core::hts::HtsPlant;
use crate::core::model::{
    HtsModel, IdentificationConfig, LinearSystem, Model, default_min_half_width,
};
use crate::core::sve::Integrator;

mod parametric;
mod reset;
mod sensors;

pub use parametric::{ParameterSpec, ParametricIdentificationSpec, ParametricSpec, TermSpec};
pub use reset::ResetSpec;
pub use sensors::{GateSpec, MAX_SENSORS, SensorSpec};

/// Largest dimension (n, m, p, q, r) a linear model may have.
pub const MAX_DIMENSION: usize = 32;
/// Largest number of masses (or grid points of a parametric model) in an
/// identification grid.
pub const MAX_MASSES: usize = 256;
/// Smallest `integrator.max_step`, s: below it RK4's own error is far
/// below rounding and a step only costs CPU.
pub const MIN_MAX_STEP: f64 = 1e-6;
/// Largest number of terms (a_terms and b2_terms together) of a parametric model.
pub const MAX_TERMS: usize = 32;
/// Longest parameter name, in characters.
pub const MAX_NAME: usize = 64;

/// A matrix as a list of rows.
pub type Rows = Vec<Vec<f64>>;

/// A model as it appears on the wire.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum ModelSpec {
    /// The HTS preset.
    Hts(HtsSpec),
    /// A general linear uncertain system.
    Linear(LinearSpec),
    /// A linear system whose A and B2 depend on one unknown parameter.
    Parametric(ParametricSpec),
}

/// The HTS model; absent fields take the paper's values.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct HtsSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_range: Option<[f64; 2]>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub plant: Option<PlantSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p0: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p0_inv: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub x0: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub q: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub r: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t0: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub forgetting: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub identification: Option<IdentificationSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrator: Option<IntegratorSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate: Option<GateSpec>,
}

/// HTS plant constants; absent fields take the defaults of docs/estimator.md section 5.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub l2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub i2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub g: Option<f64>,
}

/// MMAE identification settings; absent fields take the defaults of section 4.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IdentificationSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub masses: Option<Vec<f64>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_half_width: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub process_noise: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measurement_noise: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability_floor: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<Vec<f64>>,
}

/// Integrator settings (see [`Integrator`]).
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct IntegratorSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_step: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_factor: Option<f64>,
}

/// A general linear uncertain system.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LinearSpec {
    pub a: Rows,
    pub b1: Rows,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b2: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub k: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub g: Option<Rows>,
    pub c: Rows,
    pub q: Rows,
    pub r: Rows,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub kd: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gd: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p0: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub p0_inv: Option<Rows>,
    pub x0: Vec<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t0: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub forgetting: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrator: Option<IntegratorSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensors: Option<Vec<SensorSpec>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate: Option<GateSpec>,
}

/// A model that failed validation: which field and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ModelError {
    /// Dotted path of the field, e.g. `identification.masses`.
    pub field: String,
    /// What is wrong with it.
    pub reason: String,
}

fn err<T>(field: &str, reason: impl Into<String>) -> Result<T, ModelError> {
    Err(ModelError {
        field: field.to_string(),
        reason: reason.into(),
    })
}

/// Why a model given as JSON was refused: it does not parse, or does not
/// validate (the message names the field).
#[derive(Debug, thiserror::Error)]
pub enum ModelInputError {
    /// Not JSON, or not a model's shape.
    #[error("model: {}", crate::wire::batch::message(.0))]
    Json(serde_json::Error),
    /// A model that does not validate.
    #[error("model.{}: {}", .0.field, .0.reason)]
    Invalid(ModelError),
}

/// Parses a model given as JSON ([`ModelSpec::parse`]: a key given twice is
/// refused) and validates it: the model as given, and the core's.
pub fn parse_model(text: &str) -> Result<(ModelSpec, Model), ModelInputError> {
    let spec = ModelSpec::parse(text).map_err(ModelInputError::Json)?;
    let model = spec.validate().map_err(ModelInputError::Invalid)?;
    Ok((spec, model))
}

impl ModelSpec {
    /// Parses a JSON model without validating it: the one parser of the
    /// command line (`sved replay`, `sved simulate`), the HTTP API and the
    /// store. From the text, never from a `serde_json::Value` (which keeps
    /// the last of a key given twice in an object, silently): every object
    /// of a model is a struct whose parser refuses a key given twice
    /// ("duplicate field `forgetting`"), as the sample parser does.
    pub fn parse(text: &str) -> Result<ModelSpec, serde_json::Error> {
        serde_json::from_str(text)
    }

    /// Parses and validates a JSON model, naming the field of any error.
    pub fn from_json(text: &str) -> Result<Model, ModelError> {
        let spec = Self::parse(text).map_err(|e| ModelError {
            field: "model".into(),
            reason: e.to_string(),
        })?;
        spec.validate()
    }

    /// Checks the model and builds the core one.
    pub fn validate(&self) -> Result<Model, ModelError> {
        match self {
            ModelSpec::Hts(h) => h.validate().map(Model::Hts),
            ModelSpec::Linear(l) => l.validate().map(Model::Linear),
            ModelSpec::Parametric(p) => p.validate().map(Model::Parametric),
        }
    }
}

fn finite(field: &str, v: f64) -> Result<f64, ModelError> {
    if v.is_finite() {
        Ok(v)
    } else {
        err(field, "must be a finite number")
    }
}

/// lambda of the discounted IQC (section 7): finite and >= 0, default 0.
fn forgetting(v: Option<f64>) -> Result<f64, ModelError> {
    let v = finite("forgetting", v.unwrap_or(0.0))?;
    if v < 0.0 {
        return err("forgetting", format!("must be >= 0 (1/s), got {v}"));
    }
    Ok(v)
}

/// Prior probabilities of an identification grid of `points` points
/// (`identification.prior`): finite, >= 0, summing to 1 within 1e-6;
/// normalised exactly. `None`: uniform.
pub(crate) fn prior(p: Option<&[f64]>, points: usize) -> Result<Option<Vec<f64>>, ModelError> {
    probabilities("identification.prior", p, points)
}

/// Probabilities of `points` hypotheses given in `field`: finite, >= 0,
/// summing to 1 within 1e-6; normalised exactly.
pub(crate) fn probabilities(
    field: &str,
    p: Option<&[f64]>,
    points: usize,
) -> Result<Option<Vec<f64>>, ModelError> {
    let Some(p) = p else { return Ok(None) };
    if p.len() != points {
        return err(
            field,
            format!(
                "must have {points} entries (one per grid point), has {}",
                p.len()
            ),
        );
    }
    for (i, v) in p.iter().enumerate() {
        if !(v.is_finite() && *v >= 0.0) {
            return err(field, format!("entry [{i}] = {v} is not a probability"));
        }
    }
    let sum: f64 = p.iter().sum();
    if (sum - 1.0).abs() > 1e-6 {
        return err(field, format!("must sum to 1, sums to {sum}"));
    }
    Ok(Some(p.iter().map(|v| v / sum).collect()))
}

fn positive(field: &str, v: f64) -> Result<f64, ModelError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        err(field, format!("must be > 0, got {v}"))
    }
}

/// A matrix from rows, with optional expected shape.
fn matrix(
    field: &str,
    rows: &Rows,
    nrows: Option<usize>,
    ncols: Option<usize>,
) -> Result<DMatrix<f64>, ModelError> {
    if rows.len() > MAX_DIMENSION {
        return err(
            field,
            format!("has {} rows, at most {MAX_DIMENSION} allowed", rows.len()),
        );
    }
    let cols = rows.first().map(|r| r.len()).or(ncols).unwrap_or(0);
    if cols > MAX_DIMENSION {
        return err(
            field,
            format!("has {cols} columns, at most {MAX_DIMENSION} allowed"),
        );
    }
    for (i, r) in rows.iter().enumerate() {
        if r.len() != cols {
            return err(
                field,
                format!("row {i} has {} entries, row 0 has {cols}", r.len()),
            );
        }
        for (j, v) in r.iter().enumerate() {
            if !v.is_finite() {
                return err(field, format!("entry [{i}][{j}] is not finite"));
            }
        }
    }
    if let Some(n) = nrows
        && rows.len() != n
    {
        return err(field, format!("must have {n} rows, has {}", rows.len()));
    }
    if let Some(n) = ncols
        && cols != n
        && !rows.is_empty()
    {
        return err(field, format!("must have {n} columns, has {cols}"));
    }
    Ok(DMatrix::from_fn(
        rows.len(),
        ncols.unwrap_or(cols),
        |i, j| rows[i][j],
    ))
}

fn vector(field: &str, v: &[f64], n: usize) -> Result<DVector<f64>, ModelError> {
    if v.len() != n {
        return err(field, format!("must have {n} entries, has {}", v.len()));
    }
    for (i, x) in v.iter().enumerate() {
        if !x.is_finite() {
            return err(field, format!("entry [{i}] is not finite"));
        }
    }
    Ok(DVector::from_column_slice(v))
}

fn check_symmetric(field: &str, m: &DMatrix<f64>) -> Result<(), ModelError> {
    let scale = m.amax().max(1e-300);
    if (m - m.transpose()).amax() > 1e-9 * scale {
        return err(field, "must be symmetric");
    }
    Ok(())
}

fn positive_definite(field: &str, m: DMatrix<f64>) -> Result<DMatrix<f64>, ModelError> {
    check_symmetric(field, &m)?;
    if m.nrows() > 0 && m.clone().cholesky().is_none() {
        return err(field, "must be positive definite");
    }
    Ok(m)
}

fn positive_semidefinite(field: &str, m: DMatrix<f64>) -> Result<DMatrix<f64>, ModelError> {
    check_symmetric(field, &m)?;
    if m.nrows() > 0 {
        let min = m.clone().symmetric_eigen().eigenvalues.min();
        if min < -1e-12 * m.amax().max(1e-300) {
            return err(
                field,
                format!("must be positive semi-definite (an eigenvalue is {min})"),
            );
        }
    }
    Ok(m)
}

/// P0 from exactly one of `p0` and `p0_inv` (N), positive definite.
fn initial_p(
    p0: &Option<Rows>,
    p0_inv: &Option<Rows>,
    n: usize,
    default_p0: Option<DMatrix<f64>>,
) -> Result<DMatrix<f64>, ModelError> {
    match (p0, p0_inv) {
        (Some(_), Some(_)) => err("p0", "give either p0 or p0_inv, not both"),
        (Some(p), None) => positive_definite("p0", matrix("p0", p, Some(n), Some(n))?),
        (None, Some(ni)) => {
            let ni = positive_definite("p0_inv", matrix("p0_inv", ni, Some(n), Some(n))?)?;
            let mut p = ni
                .cholesky()
                .map(|c| c.inverse())
                .expect("checked positive definite");
            p = (&p + p.transpose()) * 0.5;
            Ok(p)
        }
        (None, None) => default_p0.map_or_else(|| err("p0", "p0 or p0_inv is required"), Ok),
    }
}

fn integrator(spec: &Option<IntegratorSpec>) -> Result<Integrator, ModelError> {
    let mut i = Integrator::default();
    if let Some(s) = spec {
        if let Some(h) = s.max_step {
            i.max_step = positive("integrator.max_step", h)?;
            if h < MIN_MAX_STEP {
                return err(
                    "integrator.max_step",
                    format!(
                        "must be at least {MIN_MAX_STEP} s (a step that small only burns CPU), got {h}"
                    ),
                );
            }
        }
        if let Some(f) = s.step_factor {
            i.step_factor = positive("integrator.step_factor", f)?;
            if f > 1.0 {
                return err(
                    "integrator.step_factor",
                    "must be at most 1 (RK4 stability)",
                );
            }
        }
    }
    Ok(i)
}

fn to_matrix2(m: &DMatrix<f64>) -> Matrix2<f64> {
    Matrix2::new(m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)])
}

impl HtsSpec {
    /// Validates and fills defaults (the paper's set-up).
    pub fn validate(&self) -> Result<HtsModel, ModelError> {
        let paper = HtsModel::paper();
        let (lo, hi) = match self.mass_range {
            Some([lo, hi]) => (positive("mass_range", lo)?, positive("mass_range", hi)?),
            None => paper.mass_range,
        };
        if lo > hi {
            return err(
                "mass_range",
                format!("lower end {lo} is above upper end {hi}"),
            );
        }
        let dp = HtsPlant::default();
        let plant = match &self.plant {
            Some(p) => HtsPlant {
                m1: positive("plant.m1", p.m1.unwrap_or(dp.m1))?,
                l2: positive("plant.l2", p.l2.unwrap_or(dp.l2))?,
                i2: finite("plant.i2", p.i2.unwrap_or(dp.i2))?,
                g: positive("plant.g", p.g.unwrap_or(dp.g))?,
            },
            None => dp,
        };
        if plant.i2 < 0.0 {
            return err("plant.i2", "must be >= 0");
        }
        // alpha and beta must be finite over the whole range: m0 must keep its sign.
        for i in 0..=64 {
            let m = lo + (hi - lo) * i as f64 / 64.0;
            let m0 = plant.m0(m);
            if !(m0.is_finite() && m0 < 0.0) {
                return err(
                    "plant",
                    format!("m0(M2) = {m0} at M2 = {m} kg; it must stay negative over mass_range"),
                );
            }
        }
        let p0 = initial_p(
            &self.p0,
            &self.p0_inv,
            2,
            Some(DMatrix::from_column_slice(2, 2, paper.p0.as_slice())),
        )?;
        let x0 = match &self.x0 {
            Some(v) => vector("x0", v, 2)?,
            None => DVector::from_column_slice(paper.x0.as_slice()),
        };
        let d = positive("d", self.d.unwrap_or(paper.d))?;
        let q = match &self.q {
            Some(q) => positive_definite("q", matrix("q", q, Some(1), Some(1))?)?[(0, 0)],
            None => paper.q,
        };
        let r = match &self.r {
            Some(r) => to_matrix2(&positive_semidefinite(
                "r",
                matrix("r", r, Some(2), Some(2))?,
            )?),
            None => paper.r,
        };
        let t0 = finite("t0", self.t0.unwrap_or(0.0))?;
        let identification = match &self.identification {
            Some(spec) => Some(spec.validate((lo, hi))?),
            None => None,
        };
        Ok(HtsModel {
            plant,
            mass_range: (lo, hi),
            p0: to_matrix2(&p0),
            x0: Vector2::new(x0[0], x0[1]),
            d,
            q,
            r,
            t0,
            forgetting: forgetting(self.forgetting)?,
            identification,
            integrator: integrator(&self.integrator)?,
            gate: GateSpec::validate(&self.gate)?,
        })
    }
}

impl IdentificationSpec {
    /// Validates against the admissible mass range and fills defaults.
    pub fn validate(&self, range: (f64, f64)) -> Result<IdentificationConfig, ModelError> {
        let mut cfg = IdentificationConfig::defaults_for(range);
        if let Some(m) = &self.masses {
            let f = "identification.masses";
            if m.len() < 2 || m.len() > MAX_MASSES {
                return err(
                    f,
                    format!("needs 2 to {MAX_MASSES} masses, has {}", m.len()),
                );
            }
            for (i, v) in m.iter().enumerate() {
                finite(f, *v)?;
                if *v < range.0 || *v > range.1 {
                    return err(
                        f,
                        format!(
                            "mass [{i}] = {v} is outside mass_range [{}, {}]",
                            range.0, range.1
                        ),
                    );
                }
                if i > 0 && *v <= m[i - 1] {
                    return err(
                        f,
                        format!("must be strictly increasing (entry [{i}] = {v})"),
                    );
                }
            }
            cfg.masses = m.clone();
            cfg.min_half_width = default_min_half_width(m);
        }
        if let Some(c) = self.confidence {
            cfg.confidence = positive("identification.confidence", c)?;
        }
        if let Some(h) = self.min_half_width {
            cfg.min_half_width = finite("identification.min_half_width", h)?;
            if h < 0.0 {
                return err("identification.min_half_width", "must be >= 0");
            }
        }
        if let Some(w) = &self.process_noise {
            let f = "identification.process_noise";
            cfg.process_noise = positive_semidefinite(f, matrix(f, w, Some(1), Some(1))?)?[(0, 0)];
        }
        if let Some(v) = &self.measurement_noise {
            let f = "identification.measurement_noise";
            cfg.measurement_noise =
                to_matrix2(&positive_definite(f, matrix(f, v, Some(2), Some(2))?)?);
        }
        if let Some(p) = self.probability_floor {
            let f = "identification.probability_floor";
            finite(f, p)?;
            if !(0.0..(1.0 / cfg.masses.len() as f64)).contains(&p) {
                return err(
                    f,
                    format!("must be in [0, 1/{}), got {p}", cfg.masses.len()),
                );
            }
            cfg.probability_floor = p;
        }
        cfg.prior = prior(self.prior.as_deref(), cfg.masses.len())?;
        Ok(cfg)
    }
}

impl LinearSpec {
    /// Validates dimensions, definiteness and finiteness.
    pub fn validate(&self) -> Result<LinearSystem, ModelError> {
        let a = matrix("a", &self.a, None, None)?;
        let n = a.nrows();
        if n == 0 || a.ncols() != n {
            return err(
                "a",
                format!("must be square and non-empty, is {}x{}", n, a.ncols()),
            );
        }
        let b1 = matrix("b1", &self.b1, Some(n), None)?;
        let r_in = b1.ncols();
        let b2 = match &self.b2 {
            Some(b) => matrix("b2", b, Some(n), None)?,
            None => DMatrix::zeros(n, 0),
        };
        let m = b2.ncols();
        let k = match &self.k {
            Some(k) => matrix("k", k, None, Some(n))?,
            None => DMatrix::zeros(0, n),
        };
        let q_out = k.nrows();
        let g = match &self.g {
            Some(g) => matrix("g", g, Some(q_out), Some(m))?,
            None => DMatrix::zeros(q_out, m),
        };
        let c = matrix("c", &self.c, None, Some(n))?;
        let p = c.nrows();
        if p > MAX_OUTPUTS.min(MAX_DIMENSION) {
            return err("c", format!("at most {MAX_DIMENSION} outputs"));
        }
        let q = positive_definite("q", matrix("q", &self.q, Some(r_in), Some(r_in))?)?;
        let r = positive_semidefinite("r", matrix("r", &self.r, Some(p), Some(p))?)?;
        let sensors::Stacked { c, r, sensors } = sensors::stack(self.sensors.as_deref(), n, c, r)?;
        let (kd, gd) = match (&self.kd, &self.gd) {
            (None, None) => (None, None),
            (None, Some(_)) => return err("gd", "given without kd"),
            (Some(kd), gd) => {
                let kd = matrix("kd", kd, None, Some(n))?;
                let gd = match gd {
                    Some(gd) => matrix("gd", gd, Some(kd.nrows()), Some(m))?,
                    None => DMatrix::zeros(kd.nrows(), m),
                };
                (Some(kd), Some(gd))
            }
        };
        let p0 = initial_p(&self.p0, &self.p0_inv, n, None)?;
        let x0 = vector("x0", &self.x0, n)?;
        let d = positive("d", self.d.unwrap_or(1.0))?;
        let t0 = finite("t0", self.t0.unwrap_or(0.0))?;
        Ok(LinearSystem {
            a,
            b1,
            b2,
            k,
            g,
            c,
            q,
            r,
            kd,
            gd,
            p0,
            x0,
            d,
            t0,
            forgetting: forgetting(self.forgetting)?,
            integrator: integrator(&self.integrator)?,
            sensors,
            gate: GateSpec::validate(&self.gate)?,
        })
    }
}

#[cfg(test)]
mod tests;

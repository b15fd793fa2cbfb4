//! The parametric kind of the Model wire format (docs/estimator.md section 8)
//! and its validation: the linear kind's fields are checked as the linear
//! kind checks them, then the parameter's grid, the terms and identification.

use nalgebra::DMatrix;
use serde::{Deserialize, Serialize};

use super::sensors::{self, GateSpec, SensorSpec};
use super::{
    IntegratorSpec, LinearSpec, MAX_MASSES, MAX_NAME, MAX_TERMS, ModelError, Rows, err, finite,
    matrix, positive, positive_definite, positive_semidefinite,
};
use crate::core::model::default_min_half_width;
use crate::core::parametric::{ParametricIdentification, ParametricModel, Term};

/// The unknown parameter of a parametric model: its grid and an optional name.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ParameterSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub grid: Vec<f64>,
}

/// One term of A(theta) or B2(theta): a matrix and its coefficient's values on the grid.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct TermSpec {
    pub matrix: Rows,
    pub values: Vec<f64>,
}

/// A parametric model's MMAE settings; W and V are required, the rest take
/// the defaults of docs/estimator.md section 8.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ParametricIdentificationSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub process_noise: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub measurement_noise: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub min_half_width: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub probability_floor: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub prior: Option<Vec<f64>>,
}

/// A linear uncertain system whose A and B2 depend on one unknown parameter
/// (docs/estimator.md section 8); every field of the linear kind keeps its meaning.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ParametricSpec {
    pub parameter: ParameterSpec,
    pub a: Rows,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub a_terms: Option<Vec<TermSpec>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b2: Option<Rows>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub b2_terms: Option<Vec<TermSpec>>,
    pub b1: Rows,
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
    pub identification: Option<ParametricIdentificationSpec>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sensors: Option<Vec<SensorSpec>>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate: Option<GateSpec>,
}

impl ParametricSpec {
    /// The fields it shares with the linear kind, as a linear model.
    fn linear(&self) -> LinearSpec {
        LinearSpec {
            a: self.a.clone(),
            b1: self.b1.clone(),
            b2: self.b2.clone(),
            k: self.k.clone(),
            g: self.g.clone(),
            c: self.c.clone(),
            q: self.q.clone(),
            r: self.r.clone(),
            kd: self.kd.clone(),
            gd: self.gd.clone(),
            p0: self.p0.clone(),
            p0_inv: self.p0_inv.clone(),
            x0: self.x0.clone(),
            d: self.d,
            t0: self.t0,
            forgetting: self.forgetting,
            integrator: self.integrator.clone(),
            sensors: self.sensors.clone(),
            gate: self.gate.clone(),
        }
    }

    /// Validates the linear part, the grid, every term and identification.
    pub fn validate(&self) -> Result<ParametricModel, ModelError> {
        let system = self.linear().validate()?;
        let grid = self.parameter.grid()?;
        let name = self.parameter.name()?;
        let (n, m) = (system.states(), system.controls());
        let a_terms = terms("a_terms", self.a_terms.as_deref(), n, n, grid.len())?;
        let b2_terms = terms("b2_terms", self.b2_terms.as_deref(), n, m, grid.len())?;
        if a_terms.is_empty() && b2_terms.is_empty() {
            return err(
                "a_terms",
                "a parametric model needs at least one term in a_terms or b2_terms",
            );
        }
        if a_terms.len() + b2_terms.len() > MAX_TERMS {
            return err("a_terms", format!("at most {MAX_TERMS} terms in all"));
        }
        let named: usize = system.sensors.iter().map(|s| s.len).sum();
        let default_outputs = system.outputs() - named;
        let identification = match &self.identification {
            Some(spec) => {
                let mut id = spec.validate(&grid, system.b1.ncols(), default_outputs)?;
                id.measurement_noise = sensors::stacked_noise(
                    self.sensors.as_deref(),
                    id.measurement_noise,
                    &system.sensors,
                )?;
                Some(id)
            }
            None => None,
        };
        Ok(ParametricModel {
            name,
            grid,
            system,
            a_terms,
            b2_terms,
            identification,
        })
    }
}

impl ParameterSpec {
    /// The grid: 2 to [`MAX_MASSES`] finite points, strictly increasing.
    fn grid(&self) -> Result<Vec<f64>, ModelError> {
        let f = "parameter.grid";
        let g = &self.grid;
        if g.len() < 2 || g.len() > MAX_MASSES {
            return err(
                f,
                format!("needs 2 to {MAX_MASSES} points, has {}", g.len()),
            );
        }
        for (i, v) in g.iter().enumerate() {
            if !v.is_finite() {
                return err(f, format!("entry [{i}] is not finite"));
            }
            if i > 0 && *v <= g[i - 1] {
                return err(
                    f,
                    format!(
                        "must be strictly increasing (entry [{i}] = {v} after {})",
                        g[i - 1]
                    ),
                );
            }
        }
        Ok(g.clone())
    }

    fn name(&self) -> Result<Option<String>, ModelError> {
        match &self.name {
            Some(n) if n.chars().count() > MAX_NAME => err(
                "parameter.name",
                format!("at most {MAX_NAME} characters, has {}", n.chars().count()),
            ),
            Some(n) if n.chars().any(char::is_control) => {
                err("parameter.name", "must not contain control characters")
            }
            other => Ok(other.clone()),
        }
    }
}

/// The terms of `field`: each matrix rows x cols, finite and not all zero,
/// with one finite value per grid point.
fn terms(
    field: &str,
    specs: Option<&[TermSpec]>,
    rows: usize,
    cols: usize,
    points: usize,
) -> Result<Vec<Term>, ModelError> {
    let specs = specs.unwrap_or_default();
    if specs.len() > MAX_TERMS {
        return err(
            field,
            format!("at most {MAX_TERMS} terms, has {}", specs.len()),
        );
    }
    let mut out = Vec::with_capacity(specs.len());
    for (k, t) in specs.iter().enumerate() {
        let mf = format!("{field}[{k}].matrix");
        let matrix: DMatrix<f64> = matrix(&mf, &t.matrix, Some(rows), Some(cols))?;
        if matrix.iter().all(|v| *v == 0.0) {
            return err(&mf, "must not be all zero (the term would do nothing)");
        }
        let vf = format!("{field}[{k}].values");
        if t.values.len() != points {
            return err(
                &vf,
                format!(
                    "must have one value per grid point ({points}), has {}",
                    t.values.len()
                ),
            );
        }
        for (i, v) in t.values.iter().enumerate() {
            if !v.is_finite() {
                return err(&vf, format!("entry [{i}] is not finite"));
            }
        }
        out.push(Term {
            matrix,
            values: t.values.clone(),
        });
    }
    Ok(out)
}

impl ParametricIdentificationSpec {
    /// Validates W (r x r, positive semi-definite) and V (p x p, positive
    /// definite), both required, and fills the interval rule's defaults.
    fn validate(
        &self,
        grid: &[f64],
        r: usize,
        p: usize,
    ) -> Result<ParametricIdentification, ModelError> {
        let wf = "identification.process_noise";
        let Some(w) = &self.process_noise else {
            return err(
                wf,
                format!("required: W, the {r}x{r} process-noise intensity entering through b1"),
            );
        };
        let process_noise = positive_semidefinite(wf, matrix(wf, w, Some(r), Some(r))?)?;
        let vf = "identification.measurement_noise";
        let Some(v) = &self.measurement_noise else {
            return err(
                vf,
                format!("required: V, the {p}x{p} measurement-noise covariance"),
            );
        };
        let measurement_noise = positive_definite(vf, matrix(vf, v, Some(p), Some(p))?)?;
        let confidence = match self.confidence {
            Some(c) => positive("identification.confidence", c)?,
            None => 3.0,
        };
        let min_half_width = match self.min_half_width {
            Some(h) => {
                let h = finite("identification.min_half_width", h)?;
                if h < 0.0 {
                    return err("identification.min_half_width", "must be >= 0");
                }
                h
            }
            None => default_min_half_width(grid),
        };
        let probability_floor = match self.probability_floor {
            Some(f) => {
                let field = "identification.probability_floor";
                finite(field, f)?;
                if !(0.0..(1.0 / grid.len() as f64)).contains(&f) {
                    return err(field, format!("must be in [0, 1/{}), got {f}", grid.len()));
                }
                f
            }
            None => 1e-9,
        };
        Ok(ParametricIdentification {
            process_noise,
            measurement_noise,
            confidence,
            min_half_width,
            probability_floor,
            prior: super::prior(self.prior.as_deref(), grid.len())?,
        })
    }
}

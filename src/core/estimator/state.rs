//! The estimator's state as plain data: [`Estimator::state`] exports what
//! the samples taught it, [`Estimator::restore`] rebuilds it from that and
//! the model, bit for bit (durable sessions, export and import).

use nalgebra::allocator::Allocator;
use nalgebra::{DMatrix, DVector, DefaultAllocator, Dim, Matrix2, Vector2};

use super::hts::HtsEstimator;
use super::{Estimator, IdentificationState};
use crate::core::identification::{NormBounds, ParameterInterval};
use crate::core::mmae::MmaeState;
use crate::core::model::Model;
use crate::core::sve::Sve;

/// The SVE's state as plain data (matrices column-major).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SveState {
    /// P.
    pub p: Vec<f64>,
    /// xhat.
    pub xhat: Vec<f64>,
    /// rho.
    pub rho: f64,
    /// d.
    pub d: f64,
    /// Verifiable so far.
    pub verifiable: bool,
}

/// Identification's state as plain data.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct IdentificationStateData {
    /// The MMAE bank.
    pub mmae: MmaeState,
    /// Posterior mean of the parameter.
    pub mean: f64,
    /// Posterior standard deviation.
    pub std: f64,
    /// The identified interval.
    pub interval: (f64, f64),
    /// What the interval set for the next interval: the HTS's alpha, beta,
    /// k_alpha, k_beta; a parametric model's coefficients, then half-widths.
    pub bounds: Vec<f64>,
}

/// Everything an [`Estimator`] has learnt from its samples, as plain data:
/// [`Estimator::state`] exports it and [`Estimator::restore`] rebuilds the
/// estimator from it and the model, bit for bit. What follows from the model
/// alone (tables, weights, channels) is not in it.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct EstimatorState {
    /// The SVE.
    pub sve: SveState,
    /// Time of the last applied sample.
    pub t: f64,
    /// The held control.
    pub u: Vec<f64>,
    /// Identification, where it is on.
    pub identification: Option<IdentificationStateData>,
}

/// Why a state does not fit a model.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("estimator state does not fit the model: {0}")]
pub struct RestoreError(pub String);

fn bad(what: &str) -> RestoreError {
    RestoreError(what.to_string())
}

fn sve_state<N: Dim>(s: &Sve<N>) -> SveState
where
    DefaultAllocator: Allocator<N, N> + Allocator<N>,
{
    SveState {
        p: s.p.as_slice().to_vec(),
        xhat: s.xhat.as_slice().to_vec(),
        rho: s.rho,
        d: s.d,
        verifiable: s.verifiable,
    }
}

/// Sets a dynamic-size SVE to `s`, checking its size.
fn set_sve(sve: &mut Sve<nalgebra::Dyn>, s: &SveState) -> Result<(), RestoreError> {
    let n = sve.xhat.len();
    if s.p.len() != n * n || s.xhat.len() != n {
        return Err(bad("sve: wrong number of states"));
    }
    sve.p = DMatrix::from_column_slice(n, n, &s.p);
    sve.xhat = DVector::from_column_slice(&s.xhat);
    sve.rho = s.rho;
    sve.d = s.d;
    sve.verifiable = s.verifiable;
    Ok(())
}

fn interval_data<B>(
    id: &IdentificationState<B>,
    mmae: MmaeState,
    bounds: Vec<f64>,
) -> IdentificationStateData {
    IdentificationStateData {
        mmae,
        mean: id.interval.mean,
        std: id.interval.std,
        interval: id.interval.interval,
        bounds,
    }
}

fn interval_of(data: &IdentificationStateData) -> ParameterInterval {
    ParameterInterval {
        mean: data.mean,
        std: data.std,
        interval: data.interval,
    }
}

impl Estimator {
    /// The estimator's state as plain data.
    pub fn state(&self) -> EstimatorState {
        match self {
            Estimator::Hts(e) => EstimatorState {
                sve: sve_state(&e.sve),
                t: e.t,
                u: vec![e.u],
                identification: e.ident.as_ref().map(|id| {
                    let b = id.state.bounds;
                    let bounds = vec![b.alpha, b.beta, b.k_alpha, b.k_beta];
                    interval_data(&id.state, id.mmae.state(), bounds)
                }),
            },
            Estimator::Linear(e) => EstimatorState {
                sve: sve_state(&e.sve),
                t: e.t,
                u: e.u.as_slice().to_vec(),
                identification: None,
            },
            Estimator::Parametric(e) => EstimatorState {
                sve: sve_state(&e.linear.sve),
                t: e.linear.t,
                u: e.linear.u.as_slice().to_vec(),
                identification: e.ident.as_ref().map(|id| {
                    let b = &id.state.bounds;
                    let bounds = [&b.coefficients[..], &b.half_widths[..]].concat();
                    interval_data(&id.state, id.mmae.state(), bounds)
                }),
            },
        }
    }

    /// The estimator for `model` in `state` (taken from [`Estimator::state`]
    /// of an estimator of the same model): it continues exactly as the
    /// original would have.
    pub fn restore(model: &Model, state: &EstimatorState) -> Result<Self, RestoreError> {
        let mut est = Estimator::new(model);
        match &mut est {
            Estimator::Hts(e) => restore_hts(e, state)?,
            Estimator::Linear(e) => {
                if state.identification.is_some() {
                    return Err(bad("identification: a linear model has none"));
                }
                set_sve(&mut e.sve, &state.sve)?;
                if state.u.len() != e.u.len() {
                    return Err(bad("u: wrong number of controls"));
                }
                e.t = state.t;
                e.u = DVector::from_column_slice(&state.u);
            }
            Estimator::Parametric(e) => {
                let lin = &mut e.linear;
                set_sve(&mut lin.sve, &state.sve)?;
                if state.u.len() != lin.u.len() {
                    return Err(bad("u: wrong number of controls"));
                }
                lin.t = state.t;
                lin.u = DVector::from_column_slice(&state.u);
                match (&mut e.ident, &state.identification) {
                    (None, None) => {}
                    (Some(id), Some(data)) => {
                        let k = e.family.terms();
                        if data.bounds.len() != 2 * k {
                            return Err(bad("identification.bounds: two per term"));
                        }
                        id.mmae.set_state(&data.mmae).map_err(RestoreError)?;
                        id.state.interval = interval_of(data);
                        let (c, h) = data.bounds.split_at(k);
                        let bounds = e.family.assemble(c.to_vec(), h.to_vec());
                        e.set_bounds(bounds);
                    }
                    _ => return Err(bad("identification: on in one, off in the other")),
                }
            }
        }
        Ok(est)
    }
}

fn restore_hts(e: &mut HtsEstimator, state: &EstimatorState) -> Result<(), RestoreError> {
    let s = &state.sve;
    if s.p.len() != 4 || s.xhat.len() != 2 {
        return Err(bad("sve: the HTS has 2 states"));
    }
    let [u] = state.u[..] else {
        return Err(bad("u: the HTS has 1 control"));
    };
    e.sve.p = Matrix2::from_column_slice(&s.p);
    e.sve.xhat = Vector2::from_column_slice(&s.xhat);
    e.sve.rho = s.rho;
    e.sve.d = s.d;
    e.sve.verifiable = s.verifiable;
    e.t = state.t;
    e.u = u;
    match (&mut e.ident, &state.identification) {
        (None, None) => {}
        (Some(id), Some(data)) => {
            id.mmae.set_state(&data.mmae).map_err(RestoreError)?;
            let [alpha, beta, k_alpha, k_beta] = data.bounds[..] else {
                return Err(bad("identification.bounds: the HTS has 4"));
            };
            let bounds = NormBounds {
                alpha,
                beta,
                k_alpha,
                k_beta,
            };
            id.state = IdentificationState {
                interval: interval_of(data),
                bounds,
            };
            e.bounds = bounds;
            e.params = HtsEstimator::sve_params(&e.model, &bounds);
        }
        _ => return Err(bad("identification: on in one, off in the other")),
    }
    Ok(())
}

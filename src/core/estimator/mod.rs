//! One sample through the whole pipeline, in the order of docs/estimator.md
//! section 4: SVE propagate and jump; MMAE predict, update, posterior;
//! identification sets the SVE parameters used from t_j on.
//!
//! - `hts` ([`HtsEstimator`]): the HTS on fixed-size matrices,
//!   identification over rider masses.
//! - `linear` ([`LinearEstimator`]): a general linear system on dynamic-size
//!   matrices.
//! - `parametric` ([`ParametricEstimator`]): a parametric model: the linear
//!   estimator with the flow of an interval of theta, set by an MMAE over the
//!   grid.
//! - `bank` ([`Bank`]): a parametric model's MMAE bank, fixed-size where it
//!   is small.
//! - `state` ([`EstimatorState`]): the estimator's state as plain data,
//!   exported and restored.
//! - `control` ([`ResetTo`], [`ModelChangeError`]): reset, and a running
//!   estimator carried over to a new model.
//! - `diagnostics` ([`Diagnostics`]): what one sample told the estimator.
//!
//! Here: [`Estimator`] over the three, the sample and its checks, the views.

mod bank;
mod control;
mod diagnostics;
mod hts;
mod linear;
mod parametric;
mod state;

pub use bank::Bank;
pub use control::{ModelChangeError, ResetTo, first_change};
pub use diagnostics::Diagnostics;
pub use hts::{HtsEstimator, HtsIdentification};
pub use linear::{LinearEstimator, LinearFlow};
pub use parametric::{ParametricEstimator, ParametricIdentificationState};
pub use state::{EstimatorState, IdentificationStateData, RestoreError, SveState};

use nalgebra::allocator::Allocator;
use nalgebra::{DMatrix, DefaultAllocator, Dim};

use super::cost::Work;
use super::identification::{NormBounds, ParameterInterval};
use super::model::{Model, Sensor};
use super::sve::{Sve, SveError};

/// Largest number of measured outputs (masks are 64-bit).
pub const MAX_OUTPUTS: usize = 64;

/// One sample as the core sees it: y may be empty (no measurement) or have
/// `None` entries (outputs missing); u absent keeps the held control.
#[derive(Clone, Copy, Debug)]
pub struct Measurement<'a> {
    /// Sample time t_j.
    pub t: f64,
    /// y_j, empty when the sample carries no measurement.
    pub y: &'a [Option<f64>],
    /// Control applied from t_j on, if the sample sets one.
    pub u: Option<&'a [f64]>,
}

/// Why a sample cannot be applied. Nothing is changed when one is returned.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum StepError {
    /// t went backwards.
    #[error("t = {t} is before the previous sample time {last}")]
    TimeWentBack { t: f64, last: f64 },
    /// A field is not finite.
    #[error("{field} is not a finite number")]
    NotFinite { field: &'static str },
    /// A vector has the wrong length.
    #[error("{field} has {got} entries, the model has {expected}")]
    WrongLength {
        field: &'static str,
        expected: usize,
        got: usize,
    },
    /// The integrator refused the interval.
    #[error(transparent)]
    Integration(#[from] SveError),
}

/// What identification reports after a sample: the Gaussian summary and
/// interval of the parameter, and what it sets for the next interval (the
/// HTS's [`NormBounds`], a parametric model's
/// [`IntervalSystem`](crate::core::parametric::IntervalSystem)).
#[derive(Clone, Debug)]
pub struct IdentificationState<B> {
    /// Gaussian summary and interval of the parameter.
    pub interval: ParameterInterval,
    /// Nominal parameters and bounds set for the next interval.
    pub bounds: B,
}

/// An estimator for any kind of model.
#[derive(Clone, Debug)]
pub enum Estimator {
    /// HTS: fixed-size, allocation-free, optional identification.
    Hts(Box<HtsEstimator>),
    /// General linear system.
    Linear(Box<LinearEstimator>),
    /// Parametric linear system, optional identification.
    Parametric(Box<ParametricEstimator>),
}

impl Estimator {
    /// A fresh estimator at t0.
    pub fn new(model: &Model) -> Self {
        match model {
            Model::Hts(m) => Estimator::Hts(Box::new(HtsEstimator::new(m))),
            Model::Linear(m) => Estimator::Linear(Box::new(LinearEstimator::new(m))),
            Model::Parametric(m) => Estimator::Parametric(Box::new(ParametricEstimator::new(m))),
        }
    }

    /// Applies one sample; on error nothing changes.
    pub fn step(&mut self, s: &Measurement) -> Result<(), StepError> {
        self.step_within(s, u32::MAX).map(|_| ())
    }

    /// [`Estimator::step`] with the interval's RK4 steps limited to
    /// `max_steps` as well as by the model's integrator, returning the work
    /// the sample did (a caller bounds a request's CPU time with it and
    /// [`super::cost::CostModel`]).
    pub fn step_within(&mut self, s: &Measurement, max_steps: u32) -> Result<Work, StepError> {
        match self {
            Estimator::Hts(e) => e.step(s, max_steps),
            Estimator::Linear(e) => e.step(s, max_steps).map(Work::of_steps),
            Estimator::Parametric(e) => e.step(s, max_steps),
        }
    }

    /// Time of the last applied sample (t0 before any).
    pub fn t(&self) -> f64 {
        match self {
            Estimator::Hts(e) => e.t,
            Estimator::Linear(e) => e.t,
            Estimator::Parametric(e) => e.linear.t,
        }
    }

    /// The SVE state as plain slices: (centre, P column-major, rho, d, verifiable).
    pub fn sve_view(&self) -> SveView<'_> {
        match self {
            Estimator::Hts(e) => SveView::of(&e.sve),
            Estimator::Linear(e) => SveView::of(&e.sve),
            Estimator::Parametric(e) => SveView::of(&e.linear.sve),
        }
    }

    /// The kind of model, as the wire names it.
    pub fn kind(&self) -> &'static str {
        match self {
            Estimator::Hts(_) => "hts",
            Estimator::Linear(_) => "linear",
            Estimator::Parametric(_) => "parametric",
        }
    }

    /// Number of measured outputs.
    pub fn outputs(&self) -> usize {
        match self {
            Estimator::Hts(_) => 2,
            Estimator::Linear(e) => e.model.outputs(),
            Estimator::Parametric(e) => e.linear.model.outputs(),
        }
    }

    /// The named sensors (see [`Sensor`]).
    pub fn sensors(&self) -> &[Sensor] {
        match self {
            Estimator::Hts(_) => &[],
            Estimator::Linear(e) => &e.model.sensors,
            Estimator::Parametric(e) => &e.linear.model.sensors,
        }
    }

    /// Identification outputs, where identification is on.
    pub fn identification(&self) -> Option<IdentificationView<'_>> {
        match self {
            Estimator::Hts(e) => e.identification(),
            Estimator::Linear(_) => None,
            Estimator::Parametric(e) => e.identification(),
        }
    }
}

/// Borrowed SVE state.
#[derive(Clone, Copy, Debug)]
pub struct SveView<'a> {
    /// xhat.
    pub centre: &'a [f64],
    /// P, column-major (symmetric, so also row-major).
    pub p: &'a [f64],
    /// rho.
    pub rho: f64,
    /// d.
    pub d: f64,
    /// P finite and positive definite so far.
    pub verifiable: bool,
}

impl<'a> SveView<'a> {
    fn of<N: Dim>(s: &'a Sve<N>) -> Self
    where
        DefaultAllocator: Allocator<N, N> + Allocator<N>,
    {
        SveView {
            centre: s.xhat.as_slice(),
            p: s.p.as_slice(),
            rho: s.rho,
            d: s.d,
            verifiable: s.verifiable,
        }
    }

    /// d + rho >= 0 (and verifiable).
    pub fn realizable(&self) -> bool {
        self.verifiable && self.d + self.rho >= 0.0
    }
}

/// What identification has set for the next interval, by kind.
#[derive(Clone, Copy, Debug)]
pub enum IdentifiedBounds<'a> {
    /// The HTS: nominal alpha and beta, and the norm bounds k_alpha, k_beta.
    Hts(&'a NormBounds),
    /// A parametric model: each term's nominal coefficient and half-width,
    /// a-terms first, then b2-terms.
    Parametric {
        /// c_k.
        coefficients: &'a [f64],
        /// h_k.
        half_widths: &'a [f64],
    },
}

/// Borrowed identification state.
#[derive(Clone, Copy, Debug)]
pub struct IdentificationView<'a> {
    /// MMAE posterior probabilities.
    pub probabilities: &'a [f64],
    /// The grid of the parameter (the HTS: rider masses).
    pub grid: &'a [f64],
    /// The Gaussian summary and the identified interval.
    pub interval: &'a ParameterInterval,
    /// What the interval sets for the next interval.
    pub bounds: IdentifiedBounds<'a>,
    /// MMAE mixture mean.
    pub mmae_centre: &'a [f64],
    /// MMAE mixture covariance, column-major.
    pub mmae_p: &'a [f64],
}

pub(super) fn check_time(t: f64, last: f64) -> Result<f64, StepError> {
    if !t.is_finite() {
        return Err(StepError::NotFinite { field: "t" });
    }
    if t < last {
        return Err(StepError::TimeWentBack { t, last });
    }
    Ok(t - last)
}

pub(super) fn check_len(field: &'static str, expected: usize, got: usize) -> Result<(), StepError> {
    if expected != got {
        return Err(StepError::WrongLength {
            field,
            expected,
            got,
        });
    }
    Ok(())
}

pub(super) fn check_finite(field: &'static str, v: &[f64]) -> Result<(), StepError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(StepError::NotFinite { field })
    }
}

/// Validates y and returns the mask of observed outputs (0 when y is empty).
pub(super) fn check_y(y: &[Option<f64>], p: usize) -> Result<u64, StepError> {
    if y.is_empty() {
        return Ok(0);
    }
    check_len("y", p, y.len())?;
    let mut mask = 0u64;
    for (i, v) in y.iter().enumerate() {
        if let Some(v) = v {
            if !v.is_finite() {
                return Err(StepError::NotFinite { field: "y" });
            }
            mask |= 1 << i;
        }
    }
    Ok(mask)
}

/// R restricted to the observed outputs by the Schur complement
/// R_oo - R_om R_mm^+ R_mo, placed back in a p x p matrix with zero rows and
/// columns for the missing outputs (docs/estimator.md section 2).
pub fn effective_weight(r: &DMatrix<f64>, mask: u64) -> DMatrix<f64> {
    let p = r.nrows();
    let obs: Vec<usize> = (0..p).filter(|i| mask & (1 << i) != 0).collect();
    let mis: Vec<usize> = (0..p).filter(|i| mask & (1 << i) == 0).collect();
    let mut out = DMatrix::zeros(p, p);
    if obs.is_empty() {
        return out;
    }
    let pick = |rows: &[usize], cols: &[usize]| {
        DMatrix::from_fn(rows.len(), cols.len(), |i, j| r[(rows[i], cols[j])])
    };
    let mut roo = pick(&obs, &obs);
    if !mis.is_empty() {
        let rom = pick(&obs, &mis);
        let rmm = pick(&mis, &mis);
        let pinv = rmm
            .clone()
            .pseudo_inverse(1e-12 * rmm.norm().max(f64::MIN_POSITIVE))
            .unwrap_or_else(|_| DMatrix::zeros(mis.len(), mis.len()));
        roo -= &rom * pinv * rom.transpose();
    }
    for (a, &i) in obs.iter().enumerate() {
        for (b, &j) in obs.iter().enumerate() {
            out[(i, j)] = 0.5 * (roo[(a, b)] + roo[(b, a)]);
        }
    }
    out
}

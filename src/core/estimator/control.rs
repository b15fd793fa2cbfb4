//! A running estimator under its user's control: restarted from a stated
//! set ([`Estimator::reset`]) or carried over to a new model
//! ([`Estimator::with_model`]). Both build on [`Estimator::new`] and
//! [`Estimator::restore`], so that what follows is exactly what a fresh
//! estimator of the stated model and state would do.

use nalgebra::{DMatrix, DVector, Matrix2, Vector2};

use super::{Estimator, EstimatorState};
use crate::core::model::Model;

/// Where a reset restarts the estimator (already checked against the
/// model: sizes, definiteness, probabilities summing to 1). What is not
/// given comes from the model.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ResetTo {
    /// The restart time t0 (not before the last sample).
    pub t: f64,
    /// The centre x0.
    pub x0: Option<DVector<f64>>,
    /// P0, positive definite.
    pub p0: Option<DMatrix<f64>>,
    /// The MMAE's probabilities (identification only).
    pub probabilities: Option<Vec<f64>>,
}

/// Why a new model cannot take over a running estimator's state.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ModelChangeError {
    /// Another kind of model.
    #[error("the model's kind would change from {old} to {new}")]
    Kind {
        /// The running model's kind.
        old: &'static str,
        /// The new one's.
        new: &'static str,
    },
    /// Another number of states, controls or outputs.
    #[error("the number of {what} would change from {old} to {new}")]
    Dimension {
        /// "states", "controls" or "outputs".
        what: &'static str,
        /// The running model's.
        old: usize,
        /// The new one's.
        new: usize,
    },
    /// Identification over another grid: the filters do not correspond.
    #[error("identification's grid would change: its filters cannot carry over")]
    Grid,
    /// Identification turned on: there are no filters to carry over.
    #[error("identification would start: there are no filters to carry over")]
    IdentificationAdded,
}

/// The first of (states, controls, outputs) that differs between `old`
/// and `new`: its name and both counts.
pub fn first_change(old: [usize; 3], new: [usize; 3]) -> Option<(&'static str, usize, usize)> {
    ["states", "controls", "outputs"]
        .into_iter()
        .zip(old.into_iter().zip(new))
        .find(|(_, (a, b))| a != b)
        .map(|(what, (a, b))| (what, a, b))
}

impl Model {
    /// (states, controls, outputs).
    pub fn dimensions(&self) -> [usize; 3] {
        [self.states(), self.controls(), self.outputs()]
    }

    /// The model's kind, as the wire names it.
    pub fn kind(&self) -> &'static str {
        match self {
            Model::Hts(_) => "hts",
            Model::Linear(_) => "linear",
            Model::Parametric(_) => "parametric",
        }
    }

    /// d of the IQC (13).
    pub fn d(&self) -> f64 {
        match self {
            Model::Hts(h) => h.d,
            Model::Linear(l) => l.d,
            Model::Parametric(p) => p.system.d,
        }
    }

    /// The identification grid (the HTS's masses), where identification is on.
    pub fn grid(&self) -> Option<&[f64]> {
        match self {
            Model::Hts(h) => h.identification.as_ref().map(|i| &i.masses[..]),
            Model::Linear(_) => None,
            Model::Parametric(p) => p.identification.as_ref().map(|_| &p.grid[..]),
        }
    }

    /// The same model started at `to`: t0, and x0, P0 and the prior where
    /// given.
    pub fn restarted(&self, to: &ResetTo) -> Model {
        let mut m = self.clone();
        match &mut m {
            Model::Hts(h) => {
                h.t0 = to.t;
                if let Some(x0) = &to.x0 {
                    h.x0 = Vector2::from_column_slice(x0.as_slice());
                }
                if let Some(p0) = &to.p0 {
                    h.p0 = Matrix2::from_column_slice(p0.as_slice());
                }
                if let (Some(id), Some(p)) = (&mut h.identification, &to.probabilities) {
                    id.prior = Some(p.clone());
                }
            }
            Model::Linear(l) => restart_system(l, to),
            Model::Parametric(p) => {
                restart_system(&mut p.system, to);
                if let (Some(id), Some(pr)) = (&mut p.identification, &to.probabilities) {
                    id.prior = Some(pr.clone());
                }
            }
        }
        m
    }
}

fn restart_system(l: &mut crate::core::model::LinearSystem, to: &ResetTo) {
    l.t0 = to.t;
    if let Some(x0) = &to.x0 {
        l.x0 = x0.clone();
    }
    if let Some(p0) = &to.p0 {
        l.p0 = p0.clone();
    }
}

impl Estimator {
    /// The estimator of `model` restarted at `to` (section 2's initial
    /// values at t0 = `to.t`, rho = 0, the MMAE at its prior or the given
    /// probabilities), keeping the held control: the control is the
    /// plant's input, not something the estimator learnt.
    pub fn reset(&self, model: &Model, to: &ResetTo) -> Estimator {
        let mut est = Estimator::new(&model.restarted(to));
        est.set_held_control(&self.state().u);
        est.set_diagnostics(self.diagnostics_enabled());
        est
    }

    /// This estimator's state carried over to `model`: P, xhat, rho, the
    /// held control and, where both identify over the same grid, the
    /// filters and probabilities (the identified interval is recomputed
    /// with the new model's rule). d is the new model's. Refused when the
    /// kind or the dimensions differ, or identification would start.
    pub fn with_model(&self, model: &Model) -> Result<Estimator, ModelChangeError> {
        if self.kind() != model.kind() {
            return Err(ModelChangeError::Kind {
                old: self.kind(),
                new: model.kind(),
            });
        }
        let mut state: EstimatorState = self.state();
        let dims = [state.sve.xhat.len(), state.u.len(), self.outputs()];
        if let Some((what, old, new)) = first_change(dims, model.dimensions()) {
            return Err(ModelChangeError::Dimension { what, old, new });
        }
        let grid = self.identification().map(|i| i.grid);
        match (grid, model.grid()) {
            (None, Some(_)) => return Err(ModelChangeError::IdentificationAdded),
            (Some(a), Some(b)) if a != b => return Err(ModelChangeError::Grid),
            (Some(_), None) => state.identification = None,
            _ => {}
        }
        state.sve.d = model.d();
        let mut est = Estimator::restore(model, &state)
            .expect("same kind, dimensions and grid: the state fits");
        est.identify();
        est.set_diagnostics(self.diagnostics_enabled());
        Ok(est)
    }

    /// Recomputes the identified interval and what it sets from the
    /// current probabilities (after a model change).
    fn identify(&mut self) {
        match self {
            Estimator::Hts(e) => e.identify(),
            Estimator::Linear(_) => {}
            Estimator::Parametric(e) => e.identify(),
        }
    }

    /// Sets the held control (restore and reset; sizes checked by the caller).
    fn set_held_control(&mut self, u: &[f64]) {
        match self {
            Estimator::Hts(e) => e.u = u[0],
            Estimator::Linear(e) => e.u.copy_from_slice(u),
            Estimator::Parametric(e) => e.linear.u.copy_from_slice(u),
        }
    }
}

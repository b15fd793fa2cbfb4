//! The estimator of a parametric model (ESTIMATOR.md section 8): the linear
//! estimator with the flow of the nominal system and channels over an
//! interval of theta; with identification, an MMAE over the grid sets that
//! interval after every sample (the order of section 4).

use nalgebra::{DVector, Dyn};

use super::linear::{LinearEstimator, LinearFlow};
use super::{IdentificationState, IdentificationView, IdentifiedBounds, Measurement, StepError};
use crate::core::identification::IntervalRule;
use crate::core::mmae::{Hypothesis, Mmae, MmaeConfig, Observation};
use crate::core::parametric::{Family, IntervalSystem, ParametricModel};

/// The MMAE bank over the grid and the interval rule.
#[derive(Clone, Debug)]
pub struct ParametricIdentificationState {
    pub(super) mmae: Mmae<Dyn, Dyn, Dyn>,
    rule: IntervalRule,
    pub(super) state: IdentificationState<IntervalSystem>,
}

/// Estimator for a parametric model.
#[derive(Clone, Debug)]
pub struct ParametricEstimator {
    pub(super) linear: LinearEstimator,
    pub(super) family: Family,
    pub(super) grid: Vec<f64>,
    pub(super) ident: Option<ParametricIdentificationState>,
}

impl ParametricEstimator {
    /// Builds the estimator; the interval comes from the initial (uniform)
    /// posterior with identification, or is the whole grid without.
    pub fn new(model: &ParametricModel) -> Self {
        let family = Family::new(model);
        let sys = &model.system;
        let ident = model.identification.as_ref().map(|cfg| {
            let hyps = model
                .grid
                .iter()
                .map(|&theta| {
                    let (a, b2) = model.system_at(theta);
                    Hypothesis { a, b2 }
                })
                .collect();
            let config = MmaeConfig {
                c: sys.c.clone(),
                bwb: &sys.b1 * &cfg.process_noise * sys.b1.transpose(),
                v: cfg.measurement_noise.clone(),
                probability_floor: cfg.probability_floor,
            };
            let mmae = Mmae::new(hyps, config, sys.x0.clone(), sys.p0.clone());
            let rule = IntervalRule {
                confidence: cfg.confidence,
                min_half_width: cfg.min_half_width,
                range: model.range(),
            };
            let interval = rule.interval(&model.grid, mmae.probabilities());
            let bounds = family.over(interval.interval);
            ParametricIdentificationState {
                mmae,
                rule,
                state: IdentificationState { interval, bounds },
            }
        });
        let flow = match &ident {
            Some(id) => LinearFlow::of_interval(sys, &id.state.bounds),
            None => LinearFlow::of_interval(sys, &family.over(model.range())),
        };
        Self {
            linear: LinearEstimator::with_flow(sys, flow),
            family,
            grid: model.grid.clone(),
            ident,
        }
    }

    /// The linear estimator underneath (its SVE and flow).
    pub fn linear(&self) -> &LinearEstimator {
        &self.linear
    }

    /// The MMAE bank, where identification is on.
    pub fn mmae(&self) -> Option<&Mmae<Dyn, Dyn, Dyn>> {
        self.ident.as_ref().map(|i| &i.mmae)
    }

    /// Sets the identified interval's system as the flow from now on.
    pub(super) fn set_bounds(&mut self, bounds: IntervalSystem) {
        if let Some(id) = &mut self.ident {
            self.linear.flow = LinearFlow::of_interval(&self.linear.model, &bounds);
            id.state.bounds = bounds;
        }
    }

    /// The identification outputs, where identification is on.
    pub(super) fn identification(&self) -> Option<IdentificationView<'_>> {
        self.ident.as_ref().map(|id| IdentificationView {
            probabilities: id.mmae.probabilities(),
            grid: &self.grid,
            interval: &id.state.interval,
            bounds: IdentifiedBounds::Parametric {
                coefficients: &id.state.bounds.coefficients,
                half_widths: &id.state.bounds.half_widths,
            },
            mmae_centre: id.mmae.mean().as_slice(),
            mmae_p: id.mmae.covariance().as_slice(),
        })
    }

    pub(super) fn step(&mut self, s: &Measurement) -> Result<u32, StepError> {
        let Some(id) = &mut self.ident else {
            return self.linear.step(s);
        };
        // The interval and the control the MMAE predicts with, before the SVE moves on.
        let dt = s.t - self.linear.t;
        let u = self.linear.u.clone();
        let steps = self.linear.step(s)?;
        let obs = observation(s.y);
        id.mmae.step(dt, &u, obs.as_ref());
        let interval = id.rule.interval(&self.grid, id.mmae.probabilities());
        let bounds = self.family.over(interval.interval);
        id.state.interval = interval;
        self.set_bounds(bounds);
        Ok(steps)
    }
}

/// y as an MMAE observation (missing outputs zero, off in the mask), or
/// None when nothing is observed. `y` has been checked by the linear step.
fn observation(y: &[Option<f64>]) -> Option<Observation<Dyn>> {
    let mut mask = 0u64;
    for (i, v) in y.iter().enumerate() {
        if v.is_some() {
            mask |= 1 << i;
        }
    }
    (mask != 0).then(|| Observation {
        values: DVector::from_fn(y.len(), |i, _| y[i].unwrap_or(0.0)),
        mask,
    })
}

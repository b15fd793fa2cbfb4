//! The estimator of a parametric model (docs/estimator.md section 8): the linear
//! estimator with the flow of the nominal system and channels over an
//! interval of theta; with identification, an MMAE over the grid sets that
//! interval after every sample (the order of section 4).

use nalgebra::{DVector, Dyn};

use super::bank::{Bank, BankSpec};
use super::linear::{LinearEstimator, LinearFlow};
use super::{IdentificationState, IdentificationView, IdentifiedBounds, Measurement, StepError};
use crate::core::cost::Work;
use crate::core::identification::IntervalRule;
use crate::core::mmae::Observation;
use crate::core::parametric::{Family, IntervalSystem, ParametricModel};

/// The MMAE bank over the grid and the interval rule.
#[derive(Clone, Debug)]
pub struct ParametricIdentificationState {
    pub(super) mmae: Bank,
    rule: IntervalRule,
    pub(super) state: IdentificationState<IntervalSystem>,
    /// The held control before a sample, and the sample's observation.
    u: DVector<f64>,
    obs: Observation<Dyn>,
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
            let mmae = Bank::new(&BankSpec {
                hypotheses: model
                    .grid
                    .iter()
                    .map(|&theta| model.system_at(theta))
                    .collect(),
                c: &sys.c,
                bwb: &sys.b1 * &cfg.process_noise * sys.b1.transpose(),
                v: &cfg.measurement_noise,
                floor: cfg.probability_floor,
                x0: &sys.x0,
                p0: &sys.p0,
                prior: cfg.prior.as_deref(),
            });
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
                u: DVector::zeros(sys.controls()),
                obs: Observation {
                    values: DVector::zeros(sys.outputs()),
                    mask: 0,
                },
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
    pub fn mmae(&self) -> Option<&Bank> {
        self.ident.as_ref().map(|i| &i.mmae)
    }

    /// Sets the identified interval's system as the flow from now on.
    pub(super) fn set_bounds(&mut self, bounds: IntervalSystem) {
        if let Some(id) = &mut self.ident {
            self.linear.flow.set_interval(&bounds);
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
            mmae_centre: id.mmae.mean(),
            mmae_p: id.mmae.covariance(),
        })
    }

    /// Identification after a sample (section 4): the interval of the
    /// posterior, and the flow it sets for the next interval.
    pub(super) fn identify(&mut self) {
        if let Some(id) = &mut self.ident {
            id.state.interval = id.rule.interval(&self.grid, id.mmae.probabilities());
            self.family
                .over_into(id.state.interval.interval, &mut id.state.bounds);
            self.linear.flow.set_interval(&id.state.bounds);
        }
    }

    pub(super) fn step(&mut self, s: &Measurement, max_steps: u32) -> Result<Work, StepError> {
        let Some(id) = &mut self.ident else {
            return self.linear.step(s, max_steps).map(Work::of_steps);
        };
        // The interval and the control the MMAE predicts with, before the SVE moves on.
        let dt = s.t - self.linear.t;
        id.u.copy_from(&self.linear.u);
        let steps = self.linear.step(s, max_steps)?;
        // y has been checked by the linear step.
        id.obs.mask = 0;
        for i in 0..id.obs.values.len() {
            let v = s.y.get(i).copied().flatten();
            id.obs.values[i] = v.unwrap_or(0.0);
            if v.is_some() {
                id.obs.mask |= 1 << i;
            }
        }
        // A gated sample is one without y for the filters too.
        let obs = (id.obs.mask != 0 && !self.linear.gated).then_some(&id.obs);
        let discretisations = id.mmae.step(dt, &id.u, obs);
        if let Some(d) = &mut self.linear.diag {
            d.record_likelihoods(id.mmae.log_likelihoods());
        }
        let filters = id.mmae.len() as u32;
        self.identify();
        Ok(Work {
            rk4_steps: steps,
            filters,
            discretisations,
        })
    }
}

//! What a sample cost, and what that costs in time: the work one estimator
//! step did (RK4 steps of the SVE, Kalman filters predicted and updated,
//! discretisations of a new sample interval), and a model of its CPU time
//! by state dimension, fitted on the development machine (2 cores) to
//! within a factor of about 2 from above for n = 2..32 (RK4 step: 143 ns at
//! n = 2, 5.5 us at n = 8, 56 us at n = 32; a bank's filter: 0.12 to 47 us;
//! a filter's discretisation of a new interval: 2 to 260 us). The service
//! bounds a request's work with it, so that no request can hold a core for
//! long whatever model or samples it sends.

use super::model::Model;

/// The work one sample did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Work {
    /// RK4 steps of the SVE over the interval.
    pub rk4_steps: u32,
    /// MMAE filters predicted and updated.
    pub filters: u32,
    /// Filters whose discretisation of the interval was computed (a new interval).
    pub discretisations: u32,
}

impl Work {
    /// The work of a sample that only integrated the SVE.
    pub fn of_steps(rk4_steps: u32) -> Self {
        Self {
            rk4_steps,
            ..Self::default()
        }
    }
}

/// The CPU time of an estimator's work, by its dimensions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CostModel {
    /// States.
    n: f64,
    /// Hypotheses of the MMAE (0 without identification).
    hypotheses: u32,
}

impl CostModel {
    /// The cost model of `model`'s estimator.
    pub fn of(model: &Model) -> Self {
        let hypotheses = match model {
            Model::Hts(h) => h.identification.as_ref().map_or(0, |i| i.masses.len()),
            Model::Linear(_) => 0,
            Model::Parametric(p) => p.identification.as_ref().map_or(0, |_| p.grid.len()),
        };
        Self {
            n: model.states() as f64,
            hypotheses: hypotheses as u32,
        }
    }

    /// One RK4 step of the SVE, ns.
    pub fn rk4_step_ns(&self) -> f64 {
        let n = self.n;
        100.0 + 60.0 * n * n + 1.5 * n * n * n
    }

    /// One filter's predict and update, ns.
    pub fn filter_ns(&self) -> f64 {
        let n = self.n;
        100.0 + 20.0 * n * n + 1.2 * n * n * n
    }

    /// One filter's discretisation of a new interval, ns.
    pub fn discretisation_ns(&self) -> f64 {
        let n = self.n;
        2000.0 + 300.0 * n * n + 2.0 * n * n * n
    }

    /// The time of `w`, ns.
    pub fn ns(&self, w: &Work) -> f64 {
        f64::from(w.rk4_steps) * self.rk4_step_ns()
            + f64::from(w.filters) * self.filter_ns()
            + f64::from(w.discretisations) * self.discretisation_ns()
    }

    /// The most a sample's MMAE can cost (every filter predicted, updated
    /// and discretised anew), ns: what no step limit bounds.
    pub fn worst_bank_ns(&self) -> f64 {
        f64::from(self.hypotheses) * (self.filter_ns() + self.discretisation_ns())
    }

    /// An ordinary sample: every filter predicted and updated (the interval
    /// cached) and ten RK4 steps, ns.
    pub fn ordinary_sample_ns(&self) -> f64 {
        f64::from(self.hypotheses) * self.filter_ns() + 10.0 * self.rk4_step_ns()
    }

    /// How many RK4 steps fit in `ns` (at least 1).
    pub fn rk4_steps_within(&self, ns: f64) -> u32 {
        (ns / self.rk4_step_ns())
            .floor()
            .clamp(1.0, f64::from(u32::MAX)) as u32
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::core::model::HtsModel;

    #[test]
    fn the_hts_costs_what_was_measured_and_a_step_limit_follows() {
        let m = CostModel::of(&Model::Hts(HtsModel::paper_with_identification()));
        // 11 filters; an RK4 step of n = 2 measured at 143 ns (the HTS's stack path: 60).
        assert!((100.0..500.0).contains(&m.rk4_step_ns()));
        assert_eq!(m.rk4_steps_within(1e8), (1e8 / m.rk4_step_ns()) as u32);
        let w = Work {
            rk4_steps: 2,
            filters: 11,
            discretisations: 0,
        };
        assert!(m.ns(&w) < 5_000.0);
        assert!(m.worst_bank_ns() > 11.0 * m.discretisation_ns());
    }
}

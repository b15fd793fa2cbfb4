//! What one sample told the estimator, for the user who asked
//! (docs/estimator.md, diagnostics): the innovation, its energy (the drop of
//! rho its measurement causes), that energy's share of the budget left, and
//! each MMAE filter's log-likelihood. Buffers are sized once: nothing here
//! allocates per sample.

use super::Estimator;

/// The diagnostics of the last sample.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// e = y - C xhat(t_j-), one per output; `None` where y is missing.
    pub innovation: Vec<Option<f64>>,
    /// e'(W^-1 + C P(t_j-) C')^-1 e over the observed outputs; `None`
    /// without a measurement or once P has escaped.
    pub energy: Option<f64>,
    /// d + rho(t_j-), the budget left before the sample.
    pub budget: f64,
    /// Each filter's log-likelihood of the sample, empty without
    /// identification; `None` when the filters saw no measurement.
    pub log_likelihoods: Option<Vec<f64>>,
}

impl Diagnostics {
    /// Empty diagnostics for `outputs` outputs and `filters` filters.
    pub fn new(outputs: usize, filters: usize) -> Self {
        Self {
            innovation: vec![None; outputs],
            energy: None,
            budget: 0.0,
            log_likelihoods: (filters > 0).then(|| vec![0.0; filters]),
        }
    }

    /// The energy's share of the budget left, in [0, inf); `None` without an
    /// energy or without a budget (d + rho(t_j-) <= 0: the set was empty).
    pub fn budget_share(&self) -> Option<f64> {
        let e = self.energy?;
        (self.budget > 0.0 && e.is_finite()).then(|| e.max(0.0) / self.budget)
    }
}

impl Estimator {
    /// Turns the per-sample diagnostics on or off.
    pub fn set_diagnostics(&mut self, on: bool) {
        let (outputs, filters) = (
            self.outputs(),
            self.identification().map_or(0, |i| i.probabilities.len()),
        );
        let slot = self.diagnostics_slot();
        *slot = on.then(|| Box::new(Diagnostics::new(outputs, filters)));
    }

    /// Whether the diagnostics are on.
    pub fn diagnostics_enabled(&self) -> bool {
        self.diagnostics().is_some()
    }

    /// The diagnostics of the last sample, where they are on.
    pub fn diagnostics(&self) -> Option<&Diagnostics> {
        match self {
            Estimator::Hts(e) => e.diag.as_deref(),
            Estimator::Linear(e) => e.diag.as_deref(),
            Estimator::Parametric(e) => e.linear.diag.as_deref(),
        }
    }

    fn diagnostics_slot(&mut self) -> &mut Option<Box<Diagnostics>> {
        match self {
            Estimator::Hts(e) => &mut e.diag,
            Estimator::Linear(e) => &mut e.diag,
            Estimator::Parametric(e) => &mut e.linear.diag,
        }
    }
}

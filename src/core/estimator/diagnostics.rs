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
    /// Each filter's log-likelihood of the sample (`None` without
    /// identification); valid while `scored`.
    log_likelihoods: Option<Vec<f64>>,
    /// Whether the filters scored the last sample (it had a measurement).
    scored: bool,
}

impl Diagnostics {
    /// Empty diagnostics for `outputs` outputs and `filters` filters.
    pub fn new(outputs: usize, filters: usize) -> Self {
        Self {
            innovation: vec![None; outputs],
            energy: None,
            budget: 0.0,
            log_likelihoods: (filters > 0).then(|| vec![0.0; filters]),
            scored: false,
        }
    }

    /// The energy's share of the budget left, in [0, inf); `None` without an
    /// energy or without a budget (d + rho(t_j-) <= 0: the set was empty).
    pub fn budget_share(&self) -> Option<f64> {
        let e = self.energy?;
        (self.budget > 0.0 && e.is_finite()).then(|| e.max(0.0) / self.budget)
    }
}

impl Diagnostics {
    /// Records a sample before its jump: the innovation of each observed
    /// output (`predicted(i)` = (C xhat(t_j-))_i), the measurement's energy
    /// and the budget left.
    pub(super) fn record(
        &mut self,
        y: &[Option<f64>],
        predicted: impl Fn(usize) -> f64,
        energy: Option<f64>,
        budget: f64,
    ) {
        for (i, e) in self.innovation.iter_mut().enumerate() {
            *e = y.get(i).copied().flatten().map(|v| v - predicted(i));
        }
        self.energy = energy;
        self.budget = budget;
    }

    /// Records the filters' log-likelihoods of the sample (`None`: it had
    /// no measurement for them).
    pub(super) fn record_likelihoods(&mut self, ll: Option<&[f64]>) {
        if let Some(out) = &mut self.log_likelihoods {
            match ll {
                Some(ll) if ll.len() == out.len() => {
                    out.copy_from_slice(ll);
                    self.scored = true;
                }
                _ => self.scored = false,
            }
        }
    }

    /// The filters' log-likelihoods of the last sample, where it had a
    /// measurement and identification is on.
    pub fn log_likelihoods(&self) -> Option<&[f64]> {
        self.log_likelihoods.as_deref().filter(|_| self.scored)
    }
}

impl Estimator {
    /// Whether the gate refused the last sample's measurement.
    pub fn gated(&self) -> bool {
        match self {
            Estimator::Hts(e) => e.gated,
            Estimator::Linear(e) => e.gated,
            Estimator::Parametric(e) => e.linear.gated,
        }
    }

    /// Whether the model has an outlier gate.
    pub fn has_gate(&self) -> bool {
        match self {
            Estimator::Hts(e) => e.model.gate.is_some(),
            Estimator::Linear(e) => e.model.gate.is_some(),
            Estimator::Parametric(e) => e.linear.model.gate.is_some(),
        }
    }

    /// Turns the per-sample diagnostics on or off.
    pub fn set_diagnostics(&mut self, on: bool) {
        let (outputs, filters) = (
            self.outputs(),
            self.identification().map_or(0, |i| i.probabilities.len()),
        );
        let sve = self.sve_view();
        // Before any sample, the budget left is the set's own.
        let budget = sve.d + sve.rho;
        let slot = self.diagnostics_slot();
        *slot = on.then(|| {
            Box::new(Diagnostics {
                budget,
                ..Diagnostics::new(outputs, filters)
            })
        });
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

//! Stepping an estimator through a batch within the request's CPU budget,
//! writing each Estimate once (docs/estimator.md section 6).

use std::time::Instant;

use crate::core::sve::SveError;
use crate::core::{Estimator, StepError};
use crate::service::limits::cpu::Budget;
use crate::service::ops::metrics::Metrics;
use crate::service::session::error::{At, SessionError};
use crate::service::session::estimate::EstimateJson;
use crate::wire::batch::Shape;
use crate::wire::{Sample, write_estimate};

thread_local! {
    /// Where each estimate is written before its exact-size copy is made:
    /// a buffer that stays in cache. Written straight into a new allocation,
    /// the estimate's small writes land on memory freed from some session's
    /// history long ago (cold); profiles of 1,000 sessions put that at a
    /// quarter of the writer's time.
    static SCRATCH: std::cell::RefCell<String> = std::cell::RefCell::new(String::with_capacity(4096));
}

/// What a batch is stepped with: its samples, the simulator's true states
/// (added to each estimate), and how it came (for its errors).
#[derive(Clone, Copy)]
pub struct Batch<'a> {
    /// The samples, in order.
    pub samples: &'a [Sample],
    /// The true state of each sample (simulator sessions).
    pub truth: Option<&'a [Vec<f64>]>,
    /// One Sample or an array.
    pub shape: Shape,
}

impl<'a> Batch<'a> {
    /// A client's batch (no true states).
    pub fn of(samples: &'a [Sample], shape: Shape) -> Self {
        Self {
            samples,
            truth: None,
            shape,
        }
    }
}

fn step_error(e: StepError, at: At, budget: &Budget) -> SessionError {
    match e {
        StepError::Integration(SveError::TooManySteps { limit, .. })
            if limit == budget.max_steps() =>
        {
            SessionError::StepsOverBudget {
                at,
                max_ms: budget.max_ms(),
                states: budget.states(),
                source: e,
            }
        }
        source => SessionError::Step { at, source },
    }
}

/// The Estimate of `est` as it stands, no sample applied (after a reset, a
/// model change, an import), written as any estimate is (no true state).
pub fn estimate_of(est: &Estimator) -> EstimateJson {
    SCRATCH.with_borrow_mut(|buf| {
        buf.clear();
        write_estimate(est, None, buf);
        EstimateJson::from(buf.as_str())
    })
}

/// Steps `est` through `batch` within `budget`, serializing each estimate.
/// On an error `est` may have moved: callers step a copy, or one sample
/// (whose failed step changes nothing).
pub fn run(
    est: &mut Estimator,
    batch: Batch<'_>,
    metrics: &Metrics,
    budget: &Budget,
) -> Result<Vec<EstimateJson>, SessionError> {
    let samples = batch.samples;
    let mut out = Vec::with_capacity(samples.len());
    let mut tally = budget.tally();
    let max_steps = budget.max_steps();
    // A named sensor's y among the model's outputs (allocated only if used).
    let mut placed = Vec::new();
    for (i, s) in samples.iter().enumerate() {
        let start = Instant::now();
        let at = match batch.shape {
            Shape::Many => At::Index(i),
            Shape::One => At::Only,
        };
        let m = s
            .measurement_of(est.sensors(), est.outputs(), &mut placed)
            .map_err(|source| SessionError::Sensor { at, source })?;
        let work = est
            .step_within(&m, max_steps)
            .map_err(|e| step_error(e, at, budget))?;
        // A batch runs on a copy (one sample is bounded by the step limit):
        // refusing it here changes nothing.
        if !tally.add(&work) && samples.len() > 1 {
            return Err(SessionError::OverBudget {
                index: i,
                max_ms: budget.max_ms(),
                spent_ms: tally.spent_ms(),
            });
        }
        let json = SCRATCH.with_borrow_mut(|buf| {
            buf.clear();
            let truth = batch.truth.and_then(|t| t.get(i)).map(|x| &x[..]);
            write_estimate(est, truth, buf);
            EstimateJson::from(buf.as_str())
        });
        out.push(json);
        metrics.processing.observe(start.elapsed());
    }
    Ok(out)
}

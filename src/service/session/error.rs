//! Why a session refused a batch, in the session's terms: the edge
//! (`service::error`) gives each its API code, once.

use std::fmt;

use crate::core::StepError;
use crate::service::limits::cpu::PoolError;
use crate::service::store::StoreError;

/// Which sample an error is about: its index in a batch, or the one sample
/// of a frame that held a single Sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum At {
    /// Sample `i` of a batch.
    Index(usize),
    /// The frame's only sample.
    Only,
}

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        match self {
            At::Index(i) => write!(f, "sample {i}"),
            At::Only => f.write_str("sample"),
        }
    }
}

/// Why a batch was not applied. A refused batch changes nothing.
#[derive(Debug, thiserror::Error)]
pub enum SessionError {
    /// The answer would not fit in `--max-answer-bytes`.
    #[error(
        "the answer to {samples} samples of this model could take {} MB ({estimate_bytes} bytes \
         per estimate), over the server's --max-answer-bytes: send at most {fits} samples per batch",
        (samples * estimate_bytes) >> 20
    )]
    AnswerTooLarge {
        /// Samples in the batch.
        samples: usize,
        /// The most bytes one estimate of the model takes.
        estimate_bytes: usize,
        /// The most samples that fit.
        fits: usize,
    },
    /// The estimator refuses a sample (time went back, a wrong size, ...).
    #[error("{at}")]
    Step {
        /// Which sample.
        at: At,
        /// The estimator's reason.
        #[source]
        source: StepError,
    },
    /// A sample before the last one, too late for the reorder window.
    #[error("{at}")]
    Late {
        /// Which sample.
        at: At,
        /// How late it is.
        #[source]
        source: crate::service::session::reorder::TooLate,
    },
    /// A sample names a sensor the model does not have, or gives it the
    /// wrong number of outputs.
    #[error("{at}")]
    Sensor {
        /// Which sample.
        at: At,
        /// What is wrong with its sensor.
        #[source]
        source: crate::wire::sample::SensorError,
    },
    /// One interval needs more integration steps than the request's budget.
    #[error(
        "{at}: more integration steps than fit in the server's per-request budget of \
         {max_ms:.0} ms for a model of {states} states (--max-request-ms); send samples \
         closer together"
    )]
    StepsOverBudget {
        /// Which sample.
        at: At,
        /// The budget, ms.
        max_ms: f64,
        /// The model's states.
        states: usize,
        /// The integrator's account.
        #[source]
        source: StepError,
    },
    /// The batch as a whole needs more CPU than the request's budget.
    #[error(
        "sample {index}: the batch needs more than the server's per-request budget of \
         {max_ms:.0} ms of CPU (--max-request-ms; {spent_ms:.0} ms by sample {index}: long gaps \
         between samples, or a large model); send it in smaller batches"
    )]
    OverBudget {
        /// The sample that passed the budget.
        index: usize,
        /// The budget, ms.
        max_ms: f64,
        /// Spent by then, ms.
        spent_ms: f64,
    },
    /// The store refused the batch (durable sessions).
    #[error("the store could not record this; nothing was applied")]
    NotLogged(#[source] StoreError),
    /// An earlier batch could not be logged: the estimator is ahead of its log.
    #[error(
        "the store could not record this; nothing was applied: an earlier batch of this session \
         could not be logged; it takes no samples until the server restarts and restores it \
         from the store"
    )]
    LogBroken,
    /// Another node of the cluster serves this session now.
    #[error(
        "nothing was applied: another node of the cluster serves this session now (it took \
         the session's lease over); retry"
    )]
    Moved,
    /// The server stopped before the batch was logged.
    #[error(
        "the store could not record this; nothing was applied: the batch was not logged (the \
         server is stopping)"
    )]
    Stopping,
    /// The blocking pool a heavy batch runs on.
    #[error("the heavy-work pool")]
    Pool(#[source] PoolError),
}

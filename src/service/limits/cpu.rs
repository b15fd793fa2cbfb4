//! A request's CPU budget (`--max-request-ms`): no request may hold a core
//! for longer, whatever its model or samples. Counted in work actually
//! done ([`Work`]) and priced by the model's dimensions ([`CostModel`]), so
//! that the same batch is accepted or refused the same way on a calm or a
//! busy machine (and replays of the log never are). Three parts:
//! - at creation a model whose one sample could cost more (an MMAE too
//!   large for its dimension) is refused;
//! - every interval's RK4 steps are limited to what fits in the budget;
//! - a batch is refused, whole, once its work passes the budget.
//!
//! Sessions whose ordinary samples cost more than [`HEAVY_SAMPLE`] are
//! heavy: their batches run on the blocking pool (bounded by the cores),
//! never on the runtime's workers, and so do batches of any session whose
//! ordinary work passes [`POOL_WORK`], so that `/healthz` and every other
//! session stay answered whatever one session does. A light session's small
//! batch (the frame of a streaming producer) runs where it arrives: moving
//! it would cost more than estimating it (a 100-sample HTS frame sent to
//! the pool cost the single producer 15-25 % of its throughput).

use std::time::Duration;

use crate::core::Model;
use crate::core::cost::{CostModel, Work};

/// Default of `--max-request-ms`.
pub const DEFAULT_MAX_REQUEST: Duration = Duration::from_millis(100);

/// An ordinary sample (its filters, ten RK4 steps) costing more than this
/// makes its session heavy.
pub const HEAVY_SAMPLE: Duration = Duration::from_micros(50);

/// Batches whose ordinary work (samples times an ordinary sample's cost)
/// passes this run on the blocking pool.
pub const POOL_WORK: Duration = Duration::from_millis(1);

/// A model one of whose samples could cost more than the request's budget.
#[derive(Debug, thiserror::Error)]
#[error(
    "model: one sample of this model can take up to {worst_ms:.0} ms of CPU ({states} states, \
     its identification's filter bank), more than the server's per-request budget of \
     {max_ms:.0} ms (--max-request-ms): use fewer grid points or states"
)]
pub struct TooCostly {
    /// The worst sample's cost, ms.
    pub worst_ms: f64,
    /// The model's states.
    pub states: usize,
    /// The budget, ms.
    pub max_ms: f64,
}

/// Why a batch could not run on the blocking pool.
#[derive(Debug, thiserror::Error)]
pub enum PoolError {
    /// The pool's semaphore is closed.
    #[error("the heavy-work pool is closed")]
    Closed,
    /// The batch's thread panicked or was cancelled.
    #[error("a heavy batch failed")]
    Failed(#[source] tokio::task::JoinError),
}

/// One session's budget per request.
#[derive(Clone, Copy, Debug)]
pub struct Budget {
    cost: CostModel,
    max_ns: f64,
    states: usize,
}

impl Budget {
    /// The budget `max` for a session of `model`.
    pub fn new(model: &Model, max: Duration) -> Self {
        Self {
            cost: CostModel::of(model),
            max_ns: max.as_secs_f64() * 1e9,
            states: model.states(),
        }
    }

    /// The same without a limit (replaying what was accepted before).
    pub fn unlimited(&self) -> Self {
        Self {
            max_ns: f64::INFINITY,
            ..*self
        }
    }

    /// Refuses a model one of whose samples could cost more than the budget.
    pub fn check_model(&self) -> Result<(), TooCostly> {
        let worst = self.cost.worst_bank_ns() + self.cost.rk4_step_ns();
        if worst > self.max_ns {
            return Err(TooCostly {
                worst_ms: worst / 1e6,
                states: self.states,
                max_ms: self.max_ns / 1e6,
            });
        }
        Ok(())
    }

    /// The most RK4 steps one interval may take: what fits in the budget
    /// beside the sample's worst MMAE work.
    pub fn max_steps(&self) -> u32 {
        if self.max_ns.is_infinite() {
            return u32::MAX;
        }
        self.cost
            .rk4_steps_within(self.max_ns - self.cost.worst_bank_ns())
    }

    /// Whether a batch of `len` samples goes to the blocking pool.
    pub fn on_pool(&self, len: usize) -> bool {
        let sample = self.cost.ordinary_sample_ns();
        sample > HEAVY_SAMPLE.as_secs_f64() * 1e9
            || len as f64 * sample > POOL_WORK.as_secs_f64() * 1e9
    }

    /// The budget in ms, for messages.
    pub fn max_ms(&self) -> f64 {
        self.max_ns / 1e6
    }

    /// The states of the model, for messages.
    pub fn states(&self) -> usize {
        self.states
    }

    /// A new count of a batch's work against this budget.
    pub fn tally(&self) -> Tally {
        Tally {
            cost: self.cost,
            max_ns: self.max_ns,
            spent_ns: 0.0,
        }
    }
}

/// The work of one batch so far.
#[derive(Clone, Copy, Debug)]
pub struct Tally {
    cost: CostModel,
    max_ns: f64,
    spent_ns: f64,
}

impl Tally {
    /// Adds one sample's work; true while the batch is within its budget.
    pub fn add(&mut self, w: &Work) -> bool {
        self.spent_ns += self.cost.ns(w);
        self.spent_ns <= self.max_ns
    }

    /// The CPU time spent, by the cost model, ms.
    pub fn spent_ms(&self) -> f64 {
        self.spent_ns / 1e6
    }
}

/// The bounded pool heavy sessions' batches run on: tokio's blocking
/// threads, at most one per core at a time (a heavy batch waits its turn
/// rather than taking a core from the runtime's workers).
pub mod heavy {
    use std::sync::OnceLock;

    use tokio::sync::Semaphore;

    use super::PoolError;

    fn pool() -> &'static Semaphore {
        static POOL: OnceLock<Semaphore> = OnceLock::new();
        POOL.get_or_init(|| {
            let cores = std::thread::available_parallelism().map_or(2, |n| n.get());
            Semaphore::new(cores)
        })
    }

    /// Runs `work` on the pool and returns what it returns.
    pub async fn run<T: Send + 'static>(
        work: impl FnOnce() -> T + Send + 'static,
    ) -> Result<T, PoolError> {
        let _permit = pool().acquire().await.map_err(|_| PoolError::Closed)?;
        tokio::task::spawn_blocking(work)
            .await
            .map_err(PoolError::Failed)
    }
}

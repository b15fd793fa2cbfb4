//! What follows from a session's model and the server's limits, and
//! changes with the model (`PUT /v1/sessions/{id}/model`): its CPU budget,
//! the size of its estimates and from it the history kept and the largest
//! batch.

use crate::core::Model;
use crate::service::config::Config;
use crate::service::limits::cpu::Budget;
use crate::service::limits::memory::Footprint;
use crate::service::session::reorder::Reorder;
use crate::wire::ModelSpec;

/// The limits of the server's configuration a session is made with.
#[derive(Clone, Copy, Debug)]
pub struct SessionLimits {
    /// Estimates kept for `GET .../estimates` (`--history`).
    pub history: usize,
    /// ... and the most bytes they may take (`--max-history-bytes`).
    pub max_history_bytes: usize,
    /// Estimates buffered per subscriber.
    pub subscriber_buffer: usize,
    /// The CPU budget of one request (`--max-request-ms`).
    pub max_request: std::time::Duration,
    /// The most bytes one request's answer may take (`--max-answer-bytes`).
    pub max_answer_bytes: usize,
}

impl SessionLimits {
    /// The limits of `config`.
    pub fn of(config: &Config) -> Self {
        Self {
            history: config.history,
            max_history_bytes: config.max_history_bytes,
            subscriber_buffer: config.subscriber_buffer,
            max_request: config.max_request,
            max_answer_bytes: config.max_answer_bytes,
        }
    }
}

/// What follows from the session's model, and changes with it (`PUT
/// .../model`): the model, its CPU budget, the size of its estimates and
/// from it the history kept and the largest batch.
pub(super) struct Fit {
    /// The model as given (shown by `GET`, kept in snapshots).
    pub(super) spec: ModelSpec,
    /// The validated model (what a reset restarts from).
    pub(super) model: Model,
    pub(super) budget: Budget,
    pub(super) footprint: Footprint,
    pub(super) history_cap: usize,
    /// The most samples one batch may have for its answer to fit in `--max-answer-bytes`.
    pub(super) max_batch: usize,
    /// What a reorder window may hold, bytes (0: none).
    pub(super) reorder_bytes: u64,
}

impl Fit {
    /// What follows from `model` under `limits`.
    /// `reorder`: the session has a reorder window.
    pub(super) fn new(
        spec: ModelSpec,
        model: Model,
        limits: &SessionLimits,
        reorder: bool,
    ) -> Self {
        let footprint = Footprint::of(&model);
        let sample_bytes = 16 * (model.outputs() + model.controls()) as u64;
        Self {
            reorder_bytes: if reorder {
                Reorder::bytes(footprint.estimator_bytes, sample_bytes)
            } else {
                0
            },
            budget: Budget::new(&model, limits.max_request),
            history_cap: footprint.history(limits.history, limits.max_history_bytes),
            max_batch: footprint.batch(limits.max_answer_bytes),
            footprint,
            spec,
            model,
        }
    }

    /// What a session of this model holds at most, bytes.
    pub(super) fn bytes(&self) -> u64 {
        self.footprint.session_bytes(self.history_cap) + self.reorder_bytes
    }
}

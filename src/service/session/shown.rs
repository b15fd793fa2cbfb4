//! What readers see of a session (its history, `last_t`, its latest
//! estimate), and what a log entry makes visible once it is logged: a
//! batch's estimates, or a control change's event.

use std::collections::VecDeque;

use crate::service::session::estimate::EstimateJson;

/// An estimate as the history holds it and subscribers get it: its
/// sample's time, its seq and its JSON.
#[derive(Clone, Debug)]
pub struct Held {
    /// The sample's time.
    pub t: f64,
    /// Its seq (0: not an estimate, an event frame).
    pub seq: u64,
    /// The JSON text.
    pub json: EstimateJson,
}

/// What readers see of a session: its history, `last_t`, its latest
/// estimate and the seq of the latest estimate shown.
#[derive(Clone, Default)]
pub(super) struct Shown {
    pub(super) history: VecDeque<Held>,
    pub(super) last_t: Option<f64>,
    pub(super) latest: Option<EstimateJson>,
    pub(super) seq: u64,
}

impl Shown {
    /// Records a batch's estimates `held` (in seq order; the estimator
    /// then at `last_t`): the history, keeping at most `cap` entries (none
    /// if 0), `last_t` and the latest estimate.
    pub(super) fn record(&mut self, cap: usize, held: &[Held], last_t: f64) {
        if cap > 0 {
            let keep = held.len().min(cap);
            let over = (self.history.len() + keep).saturating_sub(cap);
            self.history.drain(..over.min(self.history.len()));
            self.history
                .extend(held[held.len() - keep..].iter().cloned());
        }
        if let Some(e) = held.last() {
            self.last_t = Some(last_t);
            self.latest = Some(e.json.clone());
            self.seq = e.seq;
        }
    }

    /// Shows `what`, made visible (a batch kept to `cap` estimates).
    pub(super) fn show(&mut self, cap: usize, what: &Visible) {
        match what {
            Visible::Batch { held, last_t, .. } => self.record(cap, held, *last_t),
            Visible::Control(e) => {
                if e.last_t.is_some() {
                    self.last_t = e.last_t;
                }
                self.latest = Some(e.latest.clone());
            }
        }
    }

    /// Drops the oldest estimates past `cap` (a model change).
    pub(super) fn trim(&mut self, cap: usize) {
        let extra = self.history.len().saturating_sub(cap);
        self.history.drain(..extra);
    }

    /// The seq of the oldest estimate held (none: nothing held).
    pub(super) fn oldest(&self) -> Option<u64> {
        self.history.front().map(|h| h.seq)
    }
}

/// A control change as readers see it (a reset, a model change): the
/// session's `last_t` after it (none: unchanged), its latest estimate, and
/// the event frame subscribers get.
pub(super) struct Event {
    pub(super) last_t: Option<f64>,
    pub(super) latest: EstimateJson,
    pub(super) frame: EstimateJson,
}

/// What a log entry makes visible once it is logged.
pub(super) enum Visible {
    /// A batch: its estimates in seq order (revisions included), the
    /// estimator's time after it, and its samples.
    Batch {
        held: Vec<Held>,
        last_t: f64,
        samples: usize,
    },
    /// A reset or a model change.
    Control(Event),
}

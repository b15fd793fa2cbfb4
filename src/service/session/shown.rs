//! What readers see of a session (its history, `last_t`, its latest
//! estimate), and what a log entry makes visible once it is logged: a
//! batch's estimates, or a control change's event.

use std::collections::VecDeque;

use crate::service::session::estimate::EstimateJson;

/// What readers see of a session: its history, `last_t` and latest estimate.
#[derive(Clone, Default)]
pub(super) struct Shown {
    pub(super) history: VecDeque<(f64, EstimateJson)>,
    pub(super) last_t: Option<f64>,
    pub(super) latest: Option<EstimateJson>,
}

impl Shown {
    /// Records a batch's estimates `out` (sample times `times`, one each):
    /// the history, keeping at most `cap` entries (none if 0), `last_t` and
    /// the latest estimate.
    pub(super) fn record(
        &mut self,
        cap: usize,
        times: impl Iterator<Item = f64>,
        out: &[EstimateJson],
    ) {
        let mut last_t = None;
        for (t, json) in times.zip(out) {
            if cap > 0 {
                if self.history.len() >= cap {
                    self.history.pop_front();
                }
                self.history.push_back((t, json.clone()));
            }
            last_t = Some(t);
        }
        if let (Some(t), Some(e)) = (last_t, out.last()) {
            self.last_t = Some(t);
            self.latest = Some(e.clone());
        }
    }

    /// Shows `what`, made visible (a batch kept to `cap` estimates).
    pub(super) fn show(&mut self, cap: usize, what: &Visible) {
        match what {
            Visible::Batch { times, out } => self.record(cap, times.iter().copied(), out),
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
    /// A batch: its samples' times and their estimates.
    Batch {
        times: Vec<f64>,
        out: Vec<EstimateJson>,
    },
    /// A reset or a model change.
    Control(Event),
}

//! A session's state as the store keeps it: what a snapshot holds, what a
//! restore starts from, and the replay of the log entries after it.

use std::sync::atomic::{AtomicU8, AtomicU64};
use std::time::SystemTime;

use crate::core::estimator::RestoreError;
use crate::core::{Estimator, EstimatorState};
use crate::service::ops::metrics::Metrics;
use crate::service::session::error::SessionError;
use crate::service::session::estimate::EstimateJson;
use crate::service::session::live::{Session, SessionInit, State};
use crate::service::session::shown::Visible;
use crate::service::session::step::{self, Batch};
use crate::service::session::token::TokenHash;
use crate::wire::ModelSpec;
use crate::wire::session::Status;

/// A session's state at a point of its log: what a snapshot holds and what
/// a restore starts from.
pub struct Snapshot {
    /// The estimator's state.
    pub est: EstimatorState,
    /// The model then (none in snapshots from before model changes: the
    /// creation record's).
    pub model: Option<ModelSpec>,
    /// The history, oldest first: (t, estimate).
    pub history: Vec<(f64, EstimateJson)>,
    /// Time of the last applied sample.
    pub last_t: Option<f64>,
    /// The latest estimate.
    pub latest: Option<EstimateJson>,
    /// Seq of the last batch covered.
    pub seq: u64,
    /// Samples applied.
    pub samples: u64,
    /// Batches rejected.
    pub rejected: u64,
    /// Status.
    pub status: Status,
}

impl Session {
    /// A session read back from the store, created at `created_at`, in the
    /// state of `snapshot` (none: as new). `init` has the model of the
    /// snapshot (if it has one) and no start state when there is a snapshot.
    pub fn restored(
        id: String,
        token: TokenHash,
        init: SessionInit,
        created_at: SystemTime,
        snapshot: Option<Snapshot>,
    ) -> Result<Self, RestoreError> {
        let est = match &snapshot {
            Some(s) => {
                let mut est = Estimator::restore(&init.model, &s.est)?;
                est.set_diagnostics(init.diagnostics);
                Some(est)
            }
            None => None,
        };
        let mut s = Self::new(id, token, init)?;
        s.created_at = created_at;
        let (Some(snap), Some(est)) = (snapshot, est) else {
            return Ok(s);
        };
        s.samples = AtomicU64::new(snap.samples);
        s.rejected = AtomicU64::new(snap.rejected);
        s.status = AtomicU8::new(snap.status as u8);
        let st = s.state.get_mut();
        let cap = st.fit.history_cap;
        st.est = est;
        let skip = snap.history.len().saturating_sub(cap);
        st.shown.history = snap.history.into_iter().skip(skip).collect();
        st.shown.last_t = snap.last_t;
        st.shown.latest = snap.latest;
        st.seq = snap.seq;
        Ok(s)
    }

    /// Replays a logged batch (restore): applies it like [`Session::apply`]
    /// but without logging, broadcasting or metrics, whatever the budget is
    /// now (what was accepted once is replayed).
    pub fn replay(&mut self, seq: u64, batch: Batch<'_>) -> Result<(), SessionError> {
        let st = self.state.get_mut();
        let (cap, budget) = (st.fit.history_cap, st.fit.budget.unlimited());
        let out = step::run(&mut st.est, batch, &Metrics::default(), &budget)?;
        st.shown
            .record(cap, batch.samples.iter().map(|s| s.t), &out);
        st.seq = seq;
        st.since_snapshot += batch.samples.len() as u64;
        self.add_samples(batch.samples.len() as u64);
        Ok(())
    }

    /// The session as it is once every entry handed to the log is logged
    /// (a snapshot is queued behind them).
    pub(super) fn snapshot_of(&self, st: &State) -> Snapshot {
        let cap = st.fit.history_cap;
        let mut shown = st.shown.clone();
        let mut pending_samples = 0;
        for p in &st.pending {
            shown.show(cap, &p.what);
            if let Visible::Batch { times, .. } = &p.what {
                pending_samples += times.len() as u64;
            }
        }
        Snapshot {
            est: st.est.state(),
            model: Some(st.fit.spec.clone()),
            history: shown.history.into_iter().collect(),
            last_t: shown.last_t,
            latest: shown.latest,
            seq: st.seq,
            samples: self.samples() + pending_samples,
            rejected: self.rejected(),
            status: self.status(),
        }
    }

    /// The session's state for a snapshot.
    pub async fn snapshot(&self) -> Snapshot {
        let st = self.state.lock().await;
        self.snapshot_of(&st)
    }
}

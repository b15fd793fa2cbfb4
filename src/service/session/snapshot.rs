//! A session's state as the store keeps it: what a snapshot holds, what a
//! restore starts from, and the replay of the log entries after it.

use std::sync::atomic::{AtomicU8, AtomicU64};
use std::time::SystemTime;

use crate::core::estimator::RestoreError;
use crate::core::{Estimator, EstimatorState};
use crate::service::limits::cpu::Budget;
use crate::service::ops::metrics::Metrics;
use crate::service::session::error::SessionError;
use crate::service::session::estimate::EstimateJson;
use crate::service::session::live::{Session, SessionInit, State};
use crate::service::session::step::{self, Batch};
use crate::service::session::token::TokenHash;
use crate::wire::session::Status;

/// A session's state at a point of its log: what a snapshot holds and what
/// a restore starts from.
pub struct Snapshot {
    /// The estimator's state.
    pub est: EstimatorState,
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
    /// state of `snapshot` (none: as new).
    pub fn restored(
        id: String,
        token: TokenHash,
        init: SessionInit,
        created_at: SystemTime,
        snapshot: Option<Snapshot>,
    ) -> Result<Self, RestoreError> {
        let est = match &snapshot {
            Some(s) => Some(Estimator::restore(&init.model, &s.est)?),
            None => None,
        };
        let mut s = Self::new(id, token, init);
        s.created_at = created_at;
        let (Some(snap), Some(est)) = (snapshot, est) else {
            return Ok(s);
        };
        s.samples = AtomicU64::new(snap.samples);
        s.rejected = AtomicU64::new(snap.rejected);
        s.status = AtomicU8::new(snap.status as u8);
        let cap = s.history_cap;
        let st = s.state.get_mut();
        st.est = est;
        let skip = snap.history.len().saturating_sub(cap);
        st.history = snap.history.into_iter().skip(skip).collect();
        st.last_t = snap.last_t;
        st.latest = snap.latest;
        st.seq = snap.seq;
        Ok(s)
    }

    /// Replays a logged batch (restore): applies it like [`Session::apply`]
    /// but without logging, broadcasting or metrics, whatever the budget is
    /// now (what was accepted once is replayed).
    pub fn replay(&mut self, seq: u64, batch: Batch<'_>) -> Result<(), SessionError> {
        let (cap, budget): (usize, Budget) = (self.history_cap, self.budget.unlimited());
        let st = self.state.get_mut();
        let out = step::run(&mut st.est, batch, &Metrics::default(), &budget)?;
        st.record(cap, batch.samples.iter().map(|s| s.t), &out);
        st.seq = seq;
        st.since_snapshot += batch.samples.len() as u64;
        self.add_samples(batch.samples.len() as u64);
        Ok(())
    }

    /// The session as it is once every batch handed to the log is logged
    /// (a snapshot is queued behind them).
    pub(super) fn snapshot_of(&self, st: &State) -> Snapshot {
        let pending = st
            .pending
            .iter()
            .flat_map(|b| b.times.iter().copied().zip(b.out.iter().cloned()));
        let mut history: Vec<(f64, EstimateJson)> =
            st.history.iter().cloned().chain(pending).collect();
        history.drain(..history.len().saturating_sub(self.history_cap));
        let last = st.pending.back();
        let pending_samples: usize = st.pending.iter().map(|b| b.times.len()).sum();
        Snapshot {
            est: st.est.state(),
            history,
            last_t: last.and_then(|b| b.times.last().copied()).or(st.last_t),
            latest: last
                .and_then(|b| b.out.last().cloned())
                .or_else(|| st.latest.clone()),
            seq: st.seq,
            samples: self.samples() + pending_samples as u64,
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

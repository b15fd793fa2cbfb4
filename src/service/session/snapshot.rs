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
use crate::service::session::reorder::{HeldSample, Reorder};
use crate::service::session::shown::{Held, Visible};
use crate::service::session::step::{self, Batch, Track};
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
    /// The history, oldest first.
    pub history: Vec<Held>,
    /// Time of the last applied sample.
    pub last_t: Option<f64>,
    /// The latest estimate.
    pub latest: Option<EstimateJson>,
    /// Seq of the last log entry covered.
    pub seq: u64,
    /// Seq of the latest estimate.
    pub produced: u64,
    /// The reorder window's samples (sessions with one).
    pub reorder: Option<ReorderParts>,
    /// Samples applied.
    pub samples: u64,
    /// Batches rejected.
    pub rejected: u64,
    /// Status.
    pub status: Status,
}

/// What a snapshot keeps of a reorder window: the time no late sample may
/// be before, the first checkpoint's position and state, the samples held.
pub struct ReorderParts {
    /// No late sample before this.
    pub floor: f64,
    /// Position of the first sample held.
    pub base: u64,
    /// The estimator before it.
    pub checkpoint: EstimatorState,
    /// The samples held, in time order, with their estimates' seqs.
    pub samples: Vec<HeldSample>,
}

impl ReorderParts {
    /// The parts of `r` (none: it holds nothing).
    fn of(r: &Reorder) -> Option<Self> {
        let (floor, base, est, samples) = r.parts()?;
        Some(Self {
            floor,
            base,
            checkpoint: est.state(),
            samples: samples.iter().cloned().collect(),
        })
    }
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
        let (window, diagnostics) = (init.reorder_window, init.diagnostics);
        let restore = |state: &EstimatorState| -> Result<Estimator, RestoreError> {
            let mut est = Estimator::restore(&init.model, state)?;
            est.set_diagnostics(diagnostics);
            Ok(est)
        };
        let est = snapshot.as_ref().map(|s| restore(&s.est)).transpose()?;
        let reorder = match snapshot.as_ref().and_then(|s| s.reorder.as_ref()) {
            Some(p) => {
                let from = restore(&p.checkpoint)?;
                let rebuilt = Reorder::rebuilt(window, p.floor, p.base, from, p.samples.clone());
                Some(rebuilt.ok_or_else(|| {
                    RestoreError("reorder: a held sample no longer applies".into())
                })?)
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
        let reorder = match reorder {
            Some(r) => Some(r),
            None => (window > 0.0).then(|| Reorder::new(window, est.t())),
        };
        st.track = Track {
            est,
            seq: Some(snap.produced),
            reorder,
        };
        let skip = snap.history.len().saturating_sub(cap);
        st.shown.history = snap.history.into_iter().skip(skip).collect();
        st.shown.last_t = snap.last_t;
        st.shown.latest = snap.latest;
        st.shown.seq = snap.produced;
        st.entry = snap.seq;
        Ok(s)
    }

    /// Replays a logged batch (restore): applies it like [`Session::apply`]
    /// but without logging, broadcasting or metrics, whatever the budget is
    /// now (what was accepted once is replayed).
    pub fn replay(&mut self, seq: u64, batch: Batch<'_>) -> Result<(), SessionError> {
        let st = self.state.get_mut();
        let (cap, budget) = (st.fit.history_cap, st.fit.budget.unlimited());
        let out = step::run(&mut st.track, batch, &Metrics::default(), &budget)?;
        st.shown.record(cap, &out.held, st.track.est.t());
        st.entry = seq;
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
            if let Visible::Batch { samples, .. } = &p.what {
                pending_samples += *samples as u64;
            }
        }
        Snapshot {
            est: st.track.est.state(),
            model: Some(st.fit.spec.clone()),
            history: shown.history.into_iter().collect(),
            last_t: shown.last_t,
            latest: shown.latest,
            seq: st.entry,
            produced: st.track.seq.unwrap_or(0),
            reorder: st.track.reorder.as_ref().and_then(ReorderParts::of),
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

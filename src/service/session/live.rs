//! One session: its estimator behind its own lock with what follows from
//! its model ([`Fit`]), what readers see of it ([`Shown`]: its bounded
//! history, `last_t`, its latest estimate), its broadcast of serialized
//! estimates and event frames, its life cycle and its counters.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant, SystemTime};

use serde_json::Value;
use tokio::sync::{Mutex, broadcast};

use crate::core::{Estimator, EstimatorState, Model, RestoreError};
use crate::service::session::end::{EndSignal, Ended};
use crate::service::session::fit::{Fit, SessionLimits};
use crate::service::session::lease::Lease;
use crate::service::session::reorder::Reorder;
use crate::service::session::shown::{Held, Shown, Visible};
use crate::service::session::step::{Track, estimate_of};
use crate::service::session::token::{TokenHash, new_epoch};
use crate::service::store::{Fenced, Store};
use crate::wire::ModelSpec;
use crate::wire::session::{Kind, Status};

/// What a session is created from.
pub struct SessionInit {
    /// Which kind.
    pub kind: Kind,
    /// The client's label, if any.
    pub label: Option<String>,
    /// The model as given (shown back by `GET`).
    pub spec: ModelSpec,
    /// The validated model.
    pub model: Model,
    /// The simulation's settings (simulator sessions).
    pub simulation: Option<Value>,
    /// The server's limits that apply to the session.
    pub limits: SessionLimits,
    /// Where the estimator starts: an exported state (`POST /v1/sessions`
    /// with `state`); none: the model's initial set.
    pub state: Option<EstimatorState>,
    /// The per-sample diagnostics on.
    pub diagnostics: bool,
    /// The reorder window, seconds (0: a sample before the last is stale).
    pub reorder_window: f64,
    /// The epoch of its estimates' seqs (a restored session's); none: a new one.
    pub epoch: Option<String>,
}

impl SessionInit {
    /// What the session steps: the estimator it starts with (the model's,
    /// or the model's in the given state, which must fit it, its time and
    /// control finite), its seqs from 1, its reorder window.
    pub fn track(&self) -> Result<Track, RestoreError> {
        let est = self.estimator()?;
        let reorder =
            (self.reorder_window > 0.0).then(|| Reorder::new(self.reorder_window, est.t()));
        Ok(Track {
            est,
            seq: Some(0),
            reorder,
        })
    }

    fn estimator(&self) -> Result<Estimator, RestoreError> {
        let mut est = match &self.state {
            None => Estimator::new(&self.model),
            Some(s) if !s.t.is_finite() => {
                return Err(RestoreError("t: not a finite number".into()));
            }
            Some(s) if !s.u.iter().all(|u| u.is_finite()) => {
                return Err(RestoreError("u: not finite numbers".into()));
            }
            Some(s) => Estimator::restore(&self.model, s)?,
        };
        est.set_diagnostics(self.diagnostics);
        Ok(est)
    }
}

/// What the session's lock guards.
pub(super) struct State {
    pub(super) track: Track,
    pub(super) fit: Fit,
    pub(super) shown: Shown,
    /// Seq of the last entry handed to the log (durable sessions).
    pub(super) entry: u64,
    /// Samples applied since the last snapshot (durable sessions).
    pub(super) since_snapshot: u64,
    /// Entries applied and handed to the log, not yet logged (oldest first).
    pub(super) pending: VecDeque<Pending>,
    /// An entry could not be logged: the session takes no more writes.
    pub(super) failed: bool,
}

/// An entry whose effect waits for the log before readers see it.
pub(super) struct Pending {
    pub(super) seq: u64,
    pub(super) what: Visible,
}

/// A session of either kind.
pub struct Session {
    /// Random id, 16 hex characters.
    pub id: String,
    /// Which kind.
    pub kind: Kind,
    /// The client's label.
    pub label: Option<String>,
    /// Simulation settings (simulator sessions).
    pub simulation: Option<Value>,
    /// Creation time.
    pub created_at: SystemTime,
    pub(super) token: TokenHash,
    pub(super) store: Option<Store>,
    /// Its lease, on a cluster's node.
    pub(super) lease: Lease,
    pub(super) snapshot_every: u64,
    pub(super) limits: SessionLimits,
    /// The reorder window, seconds (0: none).
    pub(super) reorder_window: f64,
    /// What the session holds at most, bytes (its [`Fit::bytes`]).
    pub(super) bytes: AtomicU64,
    pub(super) state: Mutex<State>,
    pub(super) tx: broadcast::Sender<Held>,
    pub(super) ended: Arc<EndSignal>,
    /// The epoch of its seqs: a new one whenever its history is lost.
    pub(super) epoch: String,
    /// What activity times are counted from.
    pub(super) clock: Instant,
    pub(super) samples: AtomicU64,
    pub(super) rejected: AtomicU64,
    pub(super) last_activity_ms: AtomicU64,
    pub(super) status: AtomicU8,
    /// Open producer sockets.
    pub producers: AtomicUsize,
    /// Open subscriber sockets (and upgrades in progress).
    pub subscribers: AtomicUsize,
}

impl Session {
    /// A new session with id `id` whose write token hashes to `token`; an
    /// error if the state it starts from does not fit its model.
    pub fn new(id: String, token: TokenHash, init: SessionInit) -> Result<Self, RestoreError> {
        let limits = init.limits;
        let track = init.track()?;
        let mut shown = Shown::default();
        if init.state.is_some() {
            // It continues from its state: its time and its estimate there.
            shown.last_t = Some(track.est.t());
            shown.latest = Some(estimate_of(&track.est));
        }
        let epoch = init.epoch.clone().unwrap_or_else(new_epoch);
        let (tx, _) = broadcast::channel(limits.subscriber_buffer.max(1));
        let reorder_window = init.reorder_window;
        let fit = Fit::new(init.spec, init.model, &limits, reorder_window > 0.0);
        shown.history = VecDeque::with_capacity(fit.history_cap.min(1024));
        Ok(Self {
            id,
            kind: init.kind,
            label: init.label,
            simulation: init.simulation,
            created_at: SystemTime::now(),
            token,
            store: None,
            lease: Default::default(),
            snapshot_every: u64::MAX,
            limits,
            reorder_window,
            bytes: AtomicU64::new(fit.bytes()),
            state: Mutex::new(State {
                track,
                fit,
                shown,
                entry: 0,
                since_snapshot: 0,
                pending: VecDeque::new(),
                failed: false,
            }),
            tx,
            ended: Arc::default(),
            epoch,
            clock: Instant::now(),
            samples: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            last_activity_ms: AtomicU64::new(0),
            status: AtomicU8::new(Status::Running as u8),
            producers: AtomicUsize::new(0),
            subscribers: AtomicUsize::new(0),
        })
    }

    /// Makes the session durable: every accepted batch is logged in `store`
    /// before it is applied, and a snapshot is taken every `snapshot_every`
    /// samples.
    pub fn with_store(mut self, store: Store, snapshot_every: u64) -> Self {
        self.store = Some(store);
        self.snapshot_every = snapshot_every.max(1);
        self
    }

    /// What the session holds in memory at most, bytes (its estimator and a
    /// full history), for the server's memory budget.
    pub fn bytes(&self) -> u64 {
        self.bytes.load(Ordering::Relaxed)
    }

    /// Sets what the session holds (its model changed; the registry's
    /// memory budget is the caller's).
    pub(super) fn set_bytes(&self, bytes: u64) {
        self.bytes.store(bytes, Ordering::Relaxed);
    }

    /// The session's write token hash.
    pub fn token(&self) -> &TokenHash {
        &self.token
    }

    /// A receiver of every estimate (and event frame) shown from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<Held> {
        self.tx.subscribe()
    }

    /// The epoch of the session's seqs.
    pub fn epoch(&self) -> &str {
        &self.epoch
    }

    /// Resolves to why the session's sockets and simulation end: deletion
    /// or server shutdown. A per-session signal, so that a socket's loop
    /// polls nothing shared with every other socket.
    pub fn ended(&self) -> Ended {
        self.ended.wait()
    }

    /// Marks the session deleted: its sockets close and its simulation stops.
    pub fn close(&self) {
        self.ended.delete();
    }

    /// Tells the session's sockets and simulation that the server is
    /// stopping (a deleted session stays deleted).
    pub fn stop(&self) {
        self.ended.stop();
    }

    /// The session held at `fence`, by a lease of `period` whose renewal
    /// (or takeover) started at `from`.
    pub fn with_lease(mut self, fence: u64, from: Instant, period: Duration) -> Self {
        self.lease = Lease::new(fence, self.clock, from, period);
        self
    }

    /// The fence of its lease (0: none).
    pub fn fence(&self) -> u64 {
        self.lease.fence()
    }

    /// Its lease was renewed by a request that started at `from`.
    pub fn renewed(&self, from: Instant, period: Duration) {
        self.lease.renewed(self.clock, from, period);
    }

    /// Another node has it: this one serves it no more.
    pub fn lease_lost(&self) {
        self.lease.lost();
    }

    /// Whether a batch failed to commit: its estimator is ahead of its log
    /// and takes no more samples (a cluster's node restores it from the
    /// store, through its lease).
    pub fn log_broken(&self) -> bool {
        self.lease.is_broken()
    }

    /// Whether this node may serve it now (see [`Lease`]).
    pub fn lease_valid(&self) -> bool {
        self.lease.valid(self.clock)
    }

    /// Its writes to the store, under its fence (durable sessions).
    pub(super) fn log_store(&self) -> Option<Fenced<'_>> {
        self.store.as_ref().map(|s| s.fenced(self.lease.fence()))
    }

    /// Tells the session's sockets that another node serves it now.
    pub fn moved(&self) {
        self.ended.moved();
    }

    /// Records activity now (samples, sockets opening or closing).
    pub fn touch(&self) {
        let ms = self.clock.elapsed().as_millis() as u64;
        self.last_activity_ms.store(ms, Ordering::Relaxed);
    }

    /// Whether the session has been idle (no activity, no open socket, no
    /// running simulation) for longer than `timeout`.
    pub fn idle_longer_than(&self, timeout: std::time::Duration) -> bool {
        if self.producers.load(Ordering::Relaxed) > 0
            || self.subscribers.load(Ordering::Relaxed) > 0
            || (self.kind == Kind::Simulation && self.status() == Status::Running)
        {
            return false;
        }
        let idle_ms = (self.clock.elapsed().as_millis() as u64)
            .saturating_sub(self.last_activity_ms.load(Ordering::Relaxed));
        idle_ms > timeout.as_millis() as u64
    }

    /// Where the session is in its life.
    pub fn status(&self) -> Status {
        match self.status.load(Ordering::Relaxed) {
            1 => Status::Finished,
            2 => Status::Fallen,
            3 => Status::Interrupted,
            _ => Status::Running,
        }
    }

    /// Sets the status (the simulation driver, at the end of its run).
    pub fn set_status(&self, s: Status) {
        self.status.store(s as u8, Ordering::Relaxed);
        self.touch();
    }

    /// Batches rejected so far.
    pub fn rejected(&self) -> u64 {
        self.rejected.load(Ordering::Relaxed)
    }

    /// Counts `n` samples made visible.
    pub(super) fn add_samples(&self, n: u64) {
        self.samples.fetch_add(n, Ordering::Relaxed);
    }

    /// Counts a rejected batch (one that did not parse or did not apply).
    pub fn reject(&self) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
    }

    /// The reorder window, seconds (0: none).
    pub fn reorder_window(&self) -> f64 {
        self.reorder_window
    }

    /// Samples applied so far.
    pub fn samples(&self) -> u64 {
        self.samples.load(Ordering::Relaxed)
    }
}

//! One session: its estimator behind its own lock, its bounded history, its
//! broadcast of serialized estimates, its life cycle and its counters.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, AtomicUsize, Ordering};
use std::time::{Instant, SystemTime};

use serde_json::Value;
use tokio::sync::{Mutex, broadcast};

use crate::core::{Estimator, Model};
use crate::service::config::Config;
use crate::service::limits::cpu::Budget;
use crate::service::limits::memory::Footprint;
use crate::service::session::end::{EndSignal, Ended};
use crate::service::session::estimate::EstimateJson;
use crate::service::session::token::TokenHash;
use crate::service::store::Store;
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
}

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

/// What the session's lock guards.
pub(super) struct State {
    pub(super) est: Estimator,
    pub(super) history: VecDeque<(f64, EstimateJson)>,
    pub(super) last_t: Option<f64>,
    pub(super) latest: Option<EstimateJson>,
    /// Seq of the last batch logged (durable sessions).
    pub(super) seq: u64,
    /// Samples applied since the last snapshot (durable sessions).
    pub(super) since_snapshot: u64,
    /// Batches applied and handed to the log, not yet logged (oldest first).
    pub(super) pending: VecDeque<Pending>,
    /// A batch could not be logged: the session takes no more samples.
    pub(super) failed: bool,
}

impl State {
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
}

/// A batch whose estimates wait for the log before readers see them.
pub(super) struct Pending {
    pub(super) seq: u64,
    pub(super) times: Vec<f64>,
    pub(super) out: Vec<EstimateJson>,
}

/// A session of either kind.
pub struct Session {
    /// Random id, 16 hex characters.
    pub id: String,
    /// Which kind.
    pub kind: Kind,
    /// The client's label.
    pub label: Option<String>,
    /// The model as given.
    pub spec: ModelSpec,
    /// Simulation settings (simulator sessions).
    pub simulation: Option<Value>,
    /// Creation time.
    pub created_at: SystemTime,
    pub(super) token: TokenHash,
    pub(super) store: Option<Store>,
    pub(super) snapshot_every: u64,
    pub(super) history_cap: usize,
    pub(super) budget: Budget,
    pub(super) footprint: Footprint,
    /// The most samples one batch may have for its answer to fit in `--max-answer-bytes`.
    pub(super) max_batch: usize,
    pub(super) state: Mutex<State>,
    pub(super) tx: broadcast::Sender<EstimateJson>,
    pub(super) ended: Arc<EndSignal>,
    pub(super) epoch: Instant,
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
    /// A new session with id `id` whose write token hashes to `token`.
    pub fn new(id: String, token: TokenHash, init: SessionInit) -> Self {
        let limits = init.limits;
        let (tx, _) = broadcast::channel(limits.subscriber_buffer.max(1));
        let footprint = Footprint::of(&init.model);
        let history_cap = footprint.history(limits.history, limits.max_history_bytes);
        Self {
            id,
            kind: init.kind,
            label: init.label,
            spec: init.spec,
            simulation: init.simulation,
            created_at: SystemTime::now(),
            token,
            store: None,
            snapshot_every: u64::MAX,
            history_cap,
            budget: Budget::new(&init.model, limits.max_request),
            footprint,
            max_batch: footprint.batch(limits.max_answer_bytes),
            state: Mutex::new(State {
                est: Estimator::new(&init.model),
                history: VecDeque::with_capacity(history_cap.min(1024)),
                last_t: None,
                latest: None,
                seq: 0,
                since_snapshot: 0,
                pending: VecDeque::new(),
                failed: false,
            }),
            tx,
            ended: Arc::default(),
            epoch: Instant::now(),
            samples: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            last_activity_ms: AtomicU64::new(0),
            status: AtomicU8::new(Status::Running as u8),
            producers: AtomicUsize::new(0),
            subscribers: AtomicUsize::new(0),
        }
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
        self.footprint.session_bytes(self.history_cap)
    }

    /// The session's write token hash.
    pub fn token(&self) -> &TokenHash {
        &self.token
    }

    /// A receiver of every estimate produced from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<EstimateJson> {
        self.tx.subscribe()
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

    /// Records activity now (samples, sockets opening or closing).
    pub fn touch(&self) {
        let ms = self.epoch.elapsed().as_millis() as u64;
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
        let idle_ms = (self.epoch.elapsed().as_millis() as u64)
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

    /// Samples applied so far.
    pub fn samples(&self) -> u64 {
        self.samples.load(Ordering::Relaxed)
    }
}

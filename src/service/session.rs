//! One session: its estimator behind its own lock, its bounded history, its
//! broadcast of pre-serialized estimates, and its counters.

use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, AtomicUsize, Ordering};
use std::time::{Instant, SystemTime};

use serde_json::{Value, json};
use tokio::sync::{Mutex, broadcast, oneshot};
use tokio_tungstenite::tungstenite::Utf8Bytes;

use super::auth::TokenHash;
use super::budget::{Budget, heavy};
use super::end::{EndSignal, Ended};
use super::error::ApiError;
use super::memory::Footprint;
use super::metrics::Metrics;
use super::store::{Store, StoreError};
use super::time::rfc3339;
use crate::core::sve::SveError;
use crate::core::{Estimator, Model, StepError};
use crate::wire::{ModelSpec, Sample, write_estimate};

/// One serialized Estimate, shared by the answer, the history and every
/// subscriber (reference-counted: serialized once).
pub type EstimateJson = Utf8Bytes;

/// The two kinds of session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kind {
    /// Fed by clients (HTTP batches, producer WebSockets).
    Estimator,
    /// Fed by the server's own HTS simulator.
    Simulation,
}

impl Kind {
    /// `"estimator"` or `"simulation"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Estimator => "estimator",
            Kind::Simulation => "simulation",
        }
    }
}

/// Where a session is in its life.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Status {
    /// Accepting samples (estimator) or simulating (simulation).
    Running = 0,
    /// The simulation ran to its end.
    Finished = 1,
    /// The simulated vehicle fell over and the run stopped.
    Fallen = 2,
    /// The server restarted during the simulation's run (it is not resumed).
    Interrupted = 3,
}

impl Status {
    /// `"running"`, `"finished"`, `"fallen"` or `"interrupted"`.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Running => "running",
            Status::Finished => "finished",
            Status::Fallen => "fallen",
            Status::Interrupted => "interrupted",
        }
    }

    /// The status named `s` (as [`Status::as_str`] writes it).
    pub fn parse(s: &str) -> Option<Self> {
        [
            Status::Running,
            Status::Finished,
            Status::Fallen,
            Status::Interrupted,
        ]
        .into_iter()
        .find(|x| x.as_str() == s)
    }
}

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
    pub fn of(config: &super::config::Config) -> Self {
        Self {
            history: config.history,
            max_history_bytes: config.max_history_bytes,
            subscriber_buffer: config.subscriber_buffer,
            max_request: config.max_request,
            max_answer_bytes: config.max_answer_bytes,
        }
    }
}

struct State {
    est: Estimator,
    history: VecDeque<(f64, EstimateJson)>,
    last_t: Option<f64>,
    latest: Option<EstimateJson>,
    /// Seq of the last batch logged (durable sessions).
    seq: u64,
    /// Samples applied since the last snapshot (durable sessions).
    since_snapshot: u64,
    /// Batches applied and handed to the log, not yet logged (oldest first).
    pending: VecDeque<Pending>,
    /// A batch could not be logged: the session takes no more samples.
    failed: bool,
}

/// A batch whose estimates wait for the log before readers see them.
struct Pending {
    seq: u64,
    times: Vec<f64>,
    out: Vec<EstimateJson>,
}

/// A batch applied by [`Session::apply_pipelined`].
pub struct Applied {
    out: Vec<EstimateJson>,
    acknowledged: Option<oneshot::Receiver<Result<(), ApiError>>>,
}

impl Applied {
    fn ready(out: Vec<EstimateJson>) -> Self {
        Self {
            out,
            acknowledged: None,
        }
    }

    /// Whether the estimates are acknowledged already (not durable).
    pub fn is_ready(&self) -> bool {
        self.acknowledged.is_none()
    }

    /// The estimates, once the batch is acknowledged (logged, if durable).
    pub async fn acknowledged(self) -> Result<Vec<EstimateJson>, ApiError> {
        match self.acknowledged {
            None => Ok(self.out),
            Some(rx) => match rx.await {
                Ok(Ok(())) => Ok(self.out),
                Ok(Err(e)) => Err(e),
                Err(_) => Err(ApiError::StorageUnavailable(
                    "the batch was not logged (the server is stopping)".into(),
                )),
            },
        }
    }
}

/// A session's state read back from the store (see [`Session::restored`]).
pub struct RestoredState {
    /// The estimator.
    pub est: Estimator,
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
    /// Batches rejected (as of the snapshot).
    pub rejected: u64,
    /// Status.
    pub status: Status,
}

/// What a snapshot holds (see [`Session::snapshot_data`]).
pub struct SnapshotData {
    /// The estimator's state.
    pub est: crate::core::EstimatorState,
    /// The history, oldest first.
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
    token: TokenHash,
    store: Option<Store>,
    snapshot_every: u64,
    history_cap: usize,
    budget: Budget,
    footprint: Footprint,
    /// The most samples one batch may have for its answer to fit in `--max-answer-bytes`.
    max_batch: usize,
    state: Mutex<State>,
    tx: broadcast::Sender<EstimateJson>,
    ended: Arc<EndSignal>,
    epoch: Instant,
    samples: AtomicU64,
    rejected: AtomicU64,
    last_activity_ms: AtomicU64,
    status: AtomicU8,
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

    /// A session read back from the store, created at `created_at`, in `state`.
    pub fn restored(
        id: String,
        token: TokenHash,
        init: SessionInit,
        created_at: SystemTime,
        state: RestoredState,
    ) -> Self {
        let mut s = Self::new(id, token, init);
        s.created_at = created_at;
        s.samples = AtomicU64::new(state.samples);
        s.rejected = AtomicU64::new(state.rejected);
        s.status = AtomicU8::new(state.status as u8);
        let st = s.state.get_mut();
        st.est = state.est;
        st.history = state.history.into_iter().collect();
        while st.history.len() > s.history_cap {
            st.history.pop_front();
        }
        st.last_t = state.last_t;
        st.latest = state.latest;
        st.seq = state.seq;
        s
    }

    /// Replays a logged batch (restore): applies it like [`Session::apply`]
    /// but without logging, broadcasting or metrics.
    pub fn replay(
        &mut self,
        seq: u64,
        samples: &[Sample],
        truth: Option<&[Vec<f64>]>,
    ) -> Result<(), ApiError> {
        let cap = self.history_cap;
        let st = self.state.get_mut();
        // What was accepted once is replayed whatever the budget is now.
        let budget = self.budget.unlimited();
        let out = run(
            &mut st.est,
            samples,
            truth,
            true,
            &Metrics::default(),
            &budget,
        )?;
        for (s, json) in samples.iter().zip(&out) {
            if cap > 0 {
                if st.history.len() >= cap {
                    st.history.pop_front();
                }
                st.history.push_back((s.t, json.clone()));
            }
        }
        if let (Some(s), Some(e)) = (samples.last(), out.last()) {
            st.last_t = Some(s.t);
            st.latest = Some(e.clone());
        }
        st.seq = seq;
        st.since_snapshot += samples.len() as u64;
        self.samples
            .fetch_add(samples.len() as u64, Ordering::Relaxed);
        Ok(())
    }

    /// The session as it is once every batch handed to the log is logged
    /// (a snapshot is queued behind them).
    fn snapshot_of(&self, st: &State) -> SnapshotData {
        let pending = st
            .pending
            .iter()
            .flat_map(|b| b.times.iter().copied().zip(b.out.iter().cloned()));
        let mut history: Vec<(f64, EstimateJson)> =
            st.history.iter().cloned().chain(pending).collect();
        history.drain(..history.len().saturating_sub(self.history_cap));
        let last = st.pending.back();
        let pending_samples: usize = st.pending.iter().map(|b| b.times.len()).sum();
        SnapshotData {
            est: st.est.state(),
            history,
            last_t: last.and_then(|b| b.times.last().copied()).or(st.last_t),
            latest: last
                .and_then(|b| b.out.last().cloned())
                .or_else(|| st.latest.clone()),
            seq: st.seq,
            samples: self.samples() + pending_samples as u64,
            rejected: self.rejected.load(Ordering::Relaxed),
            status: self.status(),
        }
    }

    /// The session's state for a snapshot.
    pub async fn snapshot_data(&self) -> SnapshotData {
        let st = self.state.lock().await;
        self.snapshot_of(&st)
    }

    /// Writes a snapshot now (shutdown, end of a simulation) and waits until
    /// it is durable. Nothing to do for a session that is not durable.
    pub async fn persist(&self) -> Result<(), StoreError> {
        let Some(store) = &self.store else {
            return Ok(());
        };
        let mut st = self.state.lock().await;
        let data = self.snapshot_of(&st);
        st.since_snapshot = 0;
        store
            .snapshot(&self.id, data.seq, super::durable::snapshot_json(&data))
            .await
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

    /// Counts a rejected batch (one that did not parse or did not apply).
    pub fn reject(&self) {
        self.rejected.fetch_add(1, Ordering::Relaxed);
    }

    /// Samples applied so far.
    pub fn samples(&self) -> u64 {
        self.samples.load(Ordering::Relaxed)
    }

    /// Applies a batch in order, all or nothing. A rejected batch changes
    /// nothing; its error names the sample index when `indexed`.
    /// `truth` (simulator sessions) adds the true state to each estimate.
    /// Resolves once the batch is acknowledged (durable sessions: logged).
    pub async fn apply(
        self: &Arc<Self>,
        samples: &[Sample],
        truth: Option<&[Vec<f64>]>,
        indexed: bool,
        metrics: &Arc<Metrics>,
    ) -> Result<Vec<EstimateJson>, ApiError> {
        self.apply_pipelined(samples, truth, indexed, metrics)
            .await?
            .acknowledged()
            .await
    }

    /// [`Session::apply`] in two stages, so that a producer socket can
    /// estimate its next frame while this one is being logged: the batch is
    /// estimated and, for a durable session, handed to the log; the returned
    /// [`Applied`] resolves to its estimates once the log has it. Readers
    /// (history, subscribers, `last_t`, counters) see a batch only then.
    pub async fn apply_pipelined(
        self: &Arc<Self>,
        samples: &[Sample],
        truth: Option<&[Vec<f64>]>,
        indexed: bool,
        metrics: &Arc<Metrics>,
    ) -> Result<Applied, ApiError> {
        if samples.is_empty() {
            return Ok(Applied::ready(Vec::new()));
        }
        if samples.len() > self.max_batch {
            self.reject();
            return Err(ApiError::AnswerTooLarge {
                samples: samples.len(),
                estimate_bytes: self.footprint.estimate_bytes,
                fits: self.max_batch,
            });
        }
        let mut guard = self.state.lock().await;
        let state = &mut *guard;
        if state.failed {
            // Its estimator is ahead of its log: nothing can be applied to it.
            return Err(ApiError::StorageUnavailable(
                "an earlier batch of this session could not be logged; it takes no \
                 samples until the server restarts and restores it from the store"
                    .into(),
            ));
        }
        let result = if self.budget.on_pool(samples.len()) {
            // Off the runtime's workers, on a copy (it moves to the pool).
            let (est, samples, truth) = (
                state.est.clone(),
                samples.to_vec(),
                truth.map(<[_]>::to_vec),
            );
            let (metrics, budget) = (metrics.clone(), self.budget);
            heavy::run(move || {
                let mut est = est;
                let r = run(
                    &mut est,
                    &samples,
                    truth.as_deref(),
                    indexed,
                    &metrics,
                    &budget,
                );
                r.map(|out| (out, Some(est)))
            })
            .await?
        } else if samples.len() == 1 {
            // A single step that fails changes nothing: no copy needed for it.
            let est = &mut state.est;
            run(est, samples, truth, indexed, metrics, &self.budget).map(|o| (o, None))
        } else {
            let mut work = state.est.clone();
            let r = run(&mut work, samples, truth, indexed, metrics, &self.budget);
            r.map(|out| (out, Some(work)))
        };
        let (out, work) = match result {
            Ok(r) => r,
            Err(e) => {
                self.reject();
                return Err(e);
            }
        };
        if let Some(work) = work {
            state.est = work;
        }
        let Some(store) = &self.store else {
            self.publish(state, samples.iter().map(|s| s.t), &out);
            drop(guard);
            metrics.samples(self.kind, samples.len() as u64);
            self.touch();
            return Ok(Applied::ready(out));
        };
        let batch = Pending {
            seq: state.seq + 1,
            times: samples.iter().map(|s| s.t).collect(),
            out: out.clone(),
        };
        // Write ahead: what readers see changes only once the log has it.
        let seq = batch.seq;
        state.seq = seq;
        let logged = store.append_later(&self.id, seq, super::durable::batch_json(samples, truth));
        state.pending.push_back(batch);
        state.since_snapshot += samples.len() as u64;
        if state.since_snapshot >= self.snapshot_every {
            // Queued behind the batch: it covers what the log will hold.
            state.since_snapshot = 0;
            let data = self.snapshot_of(state);
            store.snapshot_later(&self.id, data.seq, super::durable::snapshot_json(&data));
        }
        drop(guard);
        let (ack, acknowledged) = oneshot::channel();
        let session = self.clone();
        let metrics = metrics.clone();
        let (n, start) = (samples.len() as u64, Instant::now());
        // Published by a task of its own, so that a producer that goes away
        // before its answer does not leave a logged batch unpublished.
        tokio::spawn(async move {
            let result = match logged.await {
                Ok(Ok(())) => Ok(()),
                Ok(Err(e)) => Err(e.0),
                Err(_) => Err("the store writer stopped".to_string()),
            };
            metrics.commit.observe(start.elapsed());
            let mut state = session.state.lock().await;
            let result = match result {
                Ok(()) => {
                    while state.pending.front().is_some_and(|b| b.seq <= seq) {
                        let b = state.pending.pop_front().expect("front checked");
                        session.publish(&mut state, b.times.iter().copied(), &b.out);
                    }
                    metrics.samples(session.kind, n);
                    Ok(())
                }
                Err(e) => {
                    // Later batches of this session are refused by the log too.
                    state.failed = true;
                    state.pending.retain(|b| b.seq < seq);
                    Err(ApiError::StorageUnavailable(e))
                }
            };
            drop(state);
            session.touch();
            let _ = ack.send(result);
        });
        Ok(Applied {
            out,
            acknowledged: Some(acknowledged),
        })
    }

    /// Makes an applied (and, if durable, logged) batch visible: history,
    /// subscribers, `last_t`, the latest estimate and the sample counter.
    /// `times` are the samples' times, one per estimate of `out`.
    fn publish(&self, state: &mut State, times: impl Iterator<Item = f64>, out: &[EstimateJson]) {
        // Nobody listening is the common case: no copy is made for nobody.
        let listened = self.tx.receiver_count() > 0;
        let mut last_t = None;
        for (t, json) in times.zip(out) {
            if self.history_cap > 0 {
                if state.history.len() >= self.history_cap {
                    state.history.pop_front();
                }
                state.history.push_back((t, json.clone()));
            }
            if listened {
                // A subscriber that left meanwhile is not an error.
                let _ = self.tx.send(json.clone());
            }
            last_t = Some(t);
        }
        if let (Some(t), Some(e)) = (last_t, out.last()) {
            state.last_t = Some(t);
            state.latest = Some(e.clone());
        }
        self.samples.fetch_add(out.len() as u64, Ordering::Relaxed);
    }

    /// Estimates with `t > since` (the first `limit`), or the latest `limit`.
    pub async fn estimates(&self, since: Option<f64>, limit: usize) -> Vec<EstimateJson> {
        let state = self.state.lock().await;
        match since {
            Some(since) => state
                .history
                .iter()
                .filter(|(t, _)| *t > since)
                .take(limit)
                .map(|(_, e)| e.clone())
                .collect(),
            None => {
                let skip = state.history.len().saturating_sub(limit);
                state
                    .history
                    .iter()
                    .skip(skip)
                    .map(|(_, e)| e.clone())
                    .collect()
            }
        }
    }

    /// The session as JSON: everything but the token; the latest estimate
    /// when `detail`.
    pub async fn view(&self, detail: bool) -> Value {
        let (last_t, latest) = {
            let state = self.state.lock().await;
            (state.last_t, state.latest.clone())
        };
        let id = &self.id;
        let mut v = json!({
            "id": id,
            "kind": self.kind.as_str(),
            "label": self.label,
            "created_at": rfc3339(self.created_at),
            "status": self.status().as_str(),
            "model": self.spec,
            "samples": self.samples(),
            "rejected": self.rejected.load(Ordering::Relaxed),
            "last_t": last_t,
            "producers": self.producers.load(Ordering::Relaxed),
            "subscribers": self.subscribers.load(Ordering::Relaxed),
            "links": {
                "self": format!("/v1/sessions/{id}"),
                "samples": format!("/v1/sessions/{id}/samples"),
                "estimates": format!("/v1/sessions/{id}/estimates"),
                "stream": format!("/v1/sessions/{id}/stream"),
                "subscribe": format!("/v1/sessions/{id}/subscribe"),
            },
        });
        if let Some(sim) = &self.simulation {
            v["simulation"] = sim.clone();
        }
        if detail {
            v["latest"] = latest
                .and_then(|e| serde_json::from_str(e.as_str()).ok())
                .unwrap_or(Value::Null);
        }
        v
    }
}

fn step_error(e: StepError, i: usize, indexed: bool, budget: &Budget) -> ApiError {
    let at = if indexed {
        format!("sample {i}")
    } else {
        "sample".to_string()
    };
    match e {
        StepError::TimeWentBack { .. } => ApiError::StaleSample(format!("{at}: {e}")),
        StepError::Integration(SveError::TooManySteps { limit, .. })
            if limit == budget.max_steps() =>
        {
            ApiError::InvalidSample(format!(
                "{at}: {e}: that many fit in the server's per-request budget of {:.0} ms for a \
                 model of {} states (--max-request-ms); send samples closer together",
                budget.max_ms(),
                budget.states()
            ))
        }
        _ => ApiError::InvalidSample(format!("{at}: {e}")),
    }
}

thread_local! {
    /// Where each estimate is written before its exact-size copy is made:
    /// a buffer that stays in cache. Written straight into a new allocation,
    /// the estimate's small writes land on memory freed from some session's
    /// history long ago (cold); profiles of 1,000 sessions put that at a
    /// quarter of the writer's time.
    static SCRATCH: std::cell::RefCell<String> = std::cell::RefCell::new(String::with_capacity(4096));
}

/// Steps `est` through `samples` within `budget`, serializing each estimate.
fn run(
    est: &mut Estimator,
    samples: &[Sample],
    truth: Option<&[Vec<f64>]>,
    indexed: bool,
    metrics: &Metrics,
    budget: &Budget,
) -> Result<Vec<EstimateJson>, ApiError> {
    let mut out = Vec::with_capacity(samples.len());
    let mut tally = budget.tally();
    let max_steps = budget.max_steps();
    for (i, s) in samples.iter().enumerate() {
        let start = Instant::now();
        let work = est
            .step_within(&s.measurement(), max_steps)
            .map_err(|e| step_error(e, i, indexed, budget))?;
        // A batch runs on a copy (one sample is bounded by the step limit):
        // refusing it here changes nothing.
        if !tally.add(&work) && samples.len() > 1 {
            return Err(ApiError::InvalidSample(format!(
                "sample {i}: the batch needs more than the server's per-request budget of \
                 {:.0} ms of CPU (--max-request-ms; {:.0} ms by sample {i}: long gaps between \
                 samples, or a large model); send it in smaller batches",
                budget.max_ms(),
                tally.spent_ms()
            )));
        }
        let json = SCRATCH.with_borrow_mut(|buf| {
            buf.clear();
            write_estimate(est, truth.and_then(|t| t.get(i)).map(|x| &x[..]), buf);
            Utf8Bytes::from(String::from(buf.as_str()))
        });
        out.push(json);
        metrics.processing.observe(start.elapsed());
    }
    Ok(out)
}

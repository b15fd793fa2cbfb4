//! One session: its estimator behind its own lock, its bounded history, its
//! broadcast of pre-serialized estimates, and its counters.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU8, AtomicU64, AtomicUsize, Ordering};
use std::time::{Instant, SystemTime};

use axum::extract::ws::Utf8Bytes;
use serde_json::{Value, json};
use tokio::sync::{Mutex, broadcast, watch};

use super::auth::TokenHash;
use super::error::ApiError;
use super::metrics::Metrics;
use super::time::rfc3339;
use crate::core::{Estimator, Model, StepError};
use crate::wire::{Estimate, ModelSpec, Sample};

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
}

impl Status {
    fn as_str(self) -> &'static str {
        match self {
            Status::Running => "running",
            Status::Finished => "finished",
            Status::Fallen => "fallen",
        }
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
    /// Estimates kept for `GET .../estimates`.
    pub history: usize,
    /// Estimates buffered per subscriber.
    pub subscriber_buffer: usize,
}

struct State {
    est: Estimator,
    history: VecDeque<(f64, EstimateJson)>,
    last_t: Option<f64>,
    latest: Option<EstimateJson>,
    json_size: usize,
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
    history_cap: usize,
    state: Mutex<State>,
    tx: broadcast::Sender<EstimateJson>,
    closed: watch::Sender<bool>,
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
        let (tx, _) = broadcast::channel(init.subscriber_buffer.max(1));
        Self {
            id,
            kind: init.kind,
            label: init.label,
            spec: init.spec,
            simulation: init.simulation,
            created_at: SystemTime::now(),
            token,
            history_cap: init.history,
            state: Mutex::new(State {
                est: Estimator::new(&init.model),
                history: VecDeque::with_capacity(init.history.min(1024)),
                last_t: None,
                latest: None,
                json_size: 1024,
            }),
            tx,
            closed: watch::channel(false).0,
            epoch: Instant::now(),
            samples: AtomicU64::new(0),
            rejected: AtomicU64::new(0),
            last_activity_ms: AtomicU64::new(0),
            status: AtomicU8::new(Status::Running as u8),
            producers: AtomicUsize::new(0),
            subscribers: AtomicUsize::new(0),
        }
    }

    /// The session's write token hash.
    pub fn token(&self) -> &TokenHash {
        &self.token
    }

    /// A receiver of every estimate produced from now on.
    pub fn subscribe(&self) -> broadcast::Receiver<EstimateJson> {
        self.tx.subscribe()
    }

    /// A receiver that changes to `true` when the session is deleted.
    pub fn closed(&self) -> watch::Receiver<bool> {
        self.closed.subscribe()
    }

    /// Marks the session deleted: its sockets close and its simulation stops.
    pub fn close(&self) {
        self.closed.send_replace(true);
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
    pub async fn apply(
        &self,
        samples: &[Sample],
        truth: Option<&[[f64; 2]]>,
        indexed: bool,
        metrics: &Metrics,
    ) -> Result<Vec<EstimateJson>, ApiError> {
        if samples.is_empty() {
            return Ok(Vec::new());
        }
        let mut guard = self.state.lock().await;
        let state = &mut *guard;
        let result = if samples.len() == 1 {
            // A single step changes nothing on error: no copy needed.
            run(
                &mut state.est,
                &mut state.json_size,
                samples,
                truth,
                indexed,
                metrics,
            )
        } else {
            let mut work = state.est.clone();
            let r = run(
                &mut work,
                &mut state.json_size,
                samples,
                truth,
                indexed,
                metrics,
            );
            if r.is_ok() {
                state.est = work;
            }
            r
        };
        let out = match result {
            Ok(out) => out,
            Err(e) => {
                self.reject();
                return Err(e);
            }
        };
        for (s, json) in samples.iter().zip(&out) {
            if self.history_cap > 0 {
                if state.history.len() >= self.history_cap {
                    state.history.pop_front();
                }
                state.history.push_back((s.t, json.clone()));
            }
            // No subscriber is not an error.
            let _ = self.tx.send(json.clone());
        }
        if let (Some(s), Some(e)) = (samples.last(), out.last()) {
            state.last_t = Some(s.t);
            state.latest = Some(e.clone());
        }
        drop(guard);
        self.samples
            .fetch_add(samples.len() as u64, Ordering::Relaxed);
        metrics.samples(self.kind, samples.len() as u64);
        self.touch();
        Ok(out)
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

fn step_error(e: StepError, i: usize, indexed: bool) -> ApiError {
    let msg = if indexed {
        format!("sample {i}: {e}")
    } else {
        format!("sample: {e}")
    };
    match e {
        StepError::TimeWentBack { .. } => ApiError::StaleSample(msg),
        _ => ApiError::InvalidSample(msg),
    }
}

/// Steps `est` through `samples`, serializing each estimate.
fn run(
    est: &mut Estimator,
    size_hint: &mut usize,
    samples: &[Sample],
    truth: Option<&[[f64; 2]]>,
    indexed: bool,
    metrics: &Metrics,
) -> Result<Vec<EstimateJson>, ApiError> {
    let mut out = Vec::with_capacity(samples.len());
    for (i, s) in samples.iter().enumerate() {
        let start = Instant::now();
        est.step(&s.measurement())
            .map_err(|e| step_error(e, i, indexed))?;
        let mut e = Estimate::of(est);
        e.truth = truth.and_then(|t| t.get(i)).map(|x| x.to_vec());
        // One allocation, sized like the previous estimate (sizes barely change).
        let mut buf = Vec::with_capacity(*size_hint + 64);
        serde_json::to_writer(&mut buf, &e)
            .map_err(|e| ApiError::Internal(format!("estimate: {e}")))?;
        *size_hint = buf.len();
        let json =
            Utf8Bytes::try_from(buf).map_err(|e| ApiError::Internal(format!("estimate: {e}")))?;
        out.push(json);
        metrics.processing.observe(start.elapsed());
    }
    Ok(out)
}

//! The write-ahead pipeline of a batch: estimated on a copy (or on the
//! blocking pool), handed to the log (durable sessions), and made visible to
//! readers (history, subscribers, `last_t`, counters) only once logged. A
//! control change (a reset, a model change) takes the same path, in order
//! with the batches.

use std::sync::Arc;
use std::time::Instant;

use tokio::sync::oneshot;

use crate::service::limits::cpu::heavy;
use crate::service::ops::metrics::Metrics;
use crate::service::session::error::SessionError;
use crate::service::session::estimate::EstimateJson;
use crate::service::session::live::{Pending, Session, State};
use crate::service::session::records;
use crate::service::session::shown::{Event, Held, Visible};
use crate::service::session::step::{self, Batch, Stepped, Track};
use crate::service::store::{Fenced, StoreError};

/// The estimates of an applied batch, once it is acknowledged (logged, for
/// a durable session; at once otherwise).
pub struct Applied {
    out: Vec<EstimateJson>,
    acknowledged: Option<oneshot::Receiver<Result<(), SessionError>>>,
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
    pub async fn acknowledged(self) -> Result<Vec<EstimateJson>, SessionError> {
        match self.acknowledged {
            None => Ok(self.out),
            Some(rx) => match rx.await {
                Ok(Ok(())) => Ok(self.out),
                Ok(Err(e)) => Err(e),
                Err(_) => Err(SessionError::Stopping),
            },
        }
    }
}

/// A stepped batch, and the track after it when it was stepped on a copy.
type Outcome = (Stepped, Option<Track>);

impl Session {
    /// Applies a batch in order, all or nothing; resolves once it is
    /// acknowledged (durable sessions: logged). A refused batch changes nothing.
    pub async fn apply(
        self: &Arc<Self>,
        batch: Batch<'_>,
        metrics: &Arc<Metrics>,
    ) -> Result<Vec<EstimateJson>, SessionError> {
        self.apply_pipelined(batch, metrics)
            .await?
            .acknowledged()
            .await
    }

    /// [`Session::apply`] in two stages, so that a producer socket can
    /// estimate its next frame while this one is being logged: the batch is
    /// estimated and, for a durable session, handed to the log; the returned
    /// [`Applied`] resolves to its estimates once the log has it.
    pub async fn apply_pipelined(
        self: &Arc<Self>,
        batch: Batch<'_>,
        metrics: &Arc<Metrics>,
    ) -> Result<Applied, SessionError> {
        let samples = batch.samples;
        if samples.is_empty() {
            return Ok(Applied::ready(Vec::new()));
        }
        let mut guard = self.state.lock().await;
        let state = &mut *guard;
        if samples.len() > state.fit.max_batch {
            self.reject();
            return Err(SessionError::AnswerTooLarge {
                samples: samples.len(),
                estimate_bytes: state.fit.footprint.estimate_bytes,
                fits: state.fit.max_batch,
            });
        }
        if state.failed {
            // Its estimator is ahead of its log (or another node has it):
            // nothing can be applied to it.
            return Err(match self.lease_valid() {
                true => SessionError::LogBroken,
                false => SessionError::Moved,
            });
        }
        let (stepped, work) = match self.step(state, batch, metrics).await {
            Ok(r) => r,
            Err(e) => {
                self.reject();
                return Err(e);
            }
        };
        if let Some(work) = work {
            state.track = work;
        }
        let Stepped { answers: out, held } = stepped;
        let last_t = state.track.est.t();
        let Some(store) = self.log_store() else {
            self.publish(state, &held, last_t, samples.len());
            drop(guard);
            metrics.samples(self.kind, samples.len() as u64);
            self.touch();
            return Ok(Applied::ready(out));
        };
        let record = records::batch_json(batch.samples, batch.truth);
        let what = Visible::Batch {
            held,
            last_t,
            samples: samples.len(),
        };
        let logged = self.log(state, store, record, what, samples.len());
        drop(guard);
        Ok(Applied {
            acknowledged: Some(self.publish_when_logged(logged, samples.len(), metrics)),
            out,
        })
    }

    /// Steps the batch: a large one on the blocking pool, on a copy; one
    /// sample in place (its failed step changes nothing); others on a copy.
    async fn step(
        &self,
        state: &mut State,
        batch: Batch<'_>,
        metrics: &Arc<Metrics>,
    ) -> Result<Outcome, SessionError> {
        let (n, budget) = (batch.samples.len(), state.fit.budget);
        if budget.on_pool(n) {
            // Off the runtime's workers, on a copy (it moves to the pool).
            let track = state.track.clone();
            let (samples, truth) = (batch.samples.to_vec(), batch.truth.map(<[_]>::to_vec));
            let (metrics, shape) = (metrics.clone(), batch.shape);
            return heavy::run(move || {
                let mut track = track;
                let batch = Batch {
                    samples: &samples,
                    truth: truth.as_deref(),
                    shape,
                };
                step::run(&mut track, batch, &metrics, &budget).map(|out| (out, Some(track)))
            })
            .await
            .map_err(SessionError::Pool)?;
        }
        if n == 1 {
            return step::run(&mut state.track, batch, metrics, &budget).map(|o| (o, None));
        }
        let mut work = state.track.clone();
        let out = step::run(&mut work, batch, metrics, &budget)?;
        Ok((out, Some(work)))
    }

    /// Hands an entry (its `record`; what it makes visible; its `samples`)
    /// to the log, with a snapshot behind it when one is due. Write ahead:
    /// what readers see changes only once logged.
    fn log(
        &self,
        state: &mut State,
        store: Fenced<'_>,
        record: Vec<u8>,
        what: Visible,
        samples: usize,
    ) -> Logged {
        let seq = state.entry + 1;
        state.entry = seq;
        let receiver = store.append_later(&self.id, seq, record);
        state.pending.push_back(Pending { seq, what });
        state.since_snapshot += samples as u64;
        if state.since_snapshot >= self.snapshot_every {
            // Queued behind the entry: it covers what the log will hold.
            state.since_snapshot = 0;
            let data = self.snapshot_of(state);
            store.snapshot_later(&self.id, data.seq, records::snapshot_json(&data));
        }
        Logged { seq, receiver }
    }

    /// Hands a control change, already applied to `state` (its log entry
    /// `record`, its `event`), to readers: at once, or once logged (durable
    /// sessions), in order with the batches. The returned [`Applied`]
    /// resolves to the change's estimate once acknowledged.
    pub(super) fn hand_over(
        self: &Arc<Self>,
        state: &mut State,
        record: impl FnOnce() -> Vec<u8>,
        event: Event,
        metrics: &Arc<Metrics>,
    ) -> Applied {
        let out = vec![event.latest.clone()];
        let Some(store) = self.log_store() else {
            self.show(state, &Visible::Control(event));
            self.touch();
            return Applied::ready(out);
        };
        let logged = self.log(state, store, record(), Visible::Control(event), 0);
        Applied {
            acknowledged: Some(self.publish_when_logged(logged, 0, metrics)),
            out,
        }
    }

    /// Publishes the batch once the log has it, from a task of its own, so
    /// that a producer that goes away before its answer does not leave a
    /// logged batch unpublished; the receiver gets the outcome.
    fn publish_when_logged(
        self: &Arc<Self>,
        logged: Logged,
        n: usize,
        metrics: &Arc<Metrics>,
    ) -> oneshot::Receiver<Result<(), SessionError>> {
        let (ack, acknowledged) = oneshot::channel();
        let (session, metrics, start) = (self.clone(), metrics.clone(), Instant::now());
        tokio::spawn(async move {
            let result = match logged.receiver.await {
                Ok(r) => r.map_err(SessionError::NotLogged),
                Err(_) => Err(SessionError::NotLogged(
                    crate::service::store::StoreError::WriterStopped,
                )),
            };
            metrics.commit.observe(start.elapsed());
            let mut state = session.state.lock().await;
            let seq = logged.seq;
            if result.is_ok() {
                while state.pending.front().is_some_and(|b| b.seq <= seq) {
                    let b = state.pending.pop_front().expect("front checked");
                    session.show(&mut state, &b.what);
                }
                if n > 0 {
                    metrics.samples(session.kind, n as u64);
                }
            } else {
                if matches!(result, Err(SessionError::NotLogged(StoreError::Fenced))) {
                    // Another node has it: this one serves it no more.
                    session.lease_lost();
                } else {
                    session.lease.broke();
                }
                // Later batches of this session are refused by the log too.
                state.failed = true;
                state.pending.retain(|b| b.seq < seq);
            }
            drop(state);
            session.touch();
            let _ = ack.send(result);
        });
        acknowledged
    }

    /// Writes a snapshot now (shutdown, end of a simulation) and waits until
    /// it is durable. Nothing to do for a session that is not durable.
    pub async fn persist(&self) -> Result<(), StoreError> {
        self.snapshot_now(false).await
    }

    /// Takes no more writes, and writes its last snapshot (a cluster's node
    /// letting it go to another): the log the next owner restores is whole.
    pub async fn retire(&self) -> Result<(), StoreError> {
        self.snapshot_now(true).await
    }

    /// Writes a snapshot now, after which the session takes no more
    /// writes if `last`; waits until it is durable.
    async fn snapshot_now(&self, last: bool) -> Result<(), StoreError> {
        let Some(store) = self.log_store() else {
            return Ok(());
        };
        let mut st = self.state.lock().await;
        st.failed |= last;
        let data = self.snapshot_of(&st);
        st.since_snapshot = 0;
        store
            .snapshot(&self.id, data.seq, records::snapshot_json(&data))
            .await
    }

    /// Makes an applied (and, if durable, logged) entry visible.
    fn show(&self, state: &mut State, what: &Visible) {
        match what {
            Visible::Batch {
                held,
                last_t,
                samples,
            } => self.publish(state, held, *last_t, *samples),
            Visible::Control(event) => {
                state.shown.show(state.fit.history_cap, what);
                if self.tx.receiver_count() > 0 {
                    let _ = self.tx.send(Held {
                        t: event.last_t.unwrap_or(f64::NAN),
                        seq: 0,
                        json: event.frame.clone(),
                    });
                }
            }
        }
    }

    /// Makes an applied (and, if durable, logged) batch of `samples`
    /// visible: history, subscribers, `last_t`, the latest estimate and
    /// the sample counter. `held`: its estimates in seq order.
    pub(super) fn publish(&self, state: &mut State, held: &[Held], last_t: f64, samples: usize) {
        state.shown.record(state.fit.history_cap, held, last_t);
        // Nobody listening is the common case: no copy is made for nobody.
        if self.tx.receiver_count() > 0 {
            for h in held {
                // A subscriber that left meanwhile is not an error.
                let _ = self.tx.send(h.clone());
            }
        }
        self.add_samples(samples as u64);
    }
}

/// A batch handed to the log: its seq, and the log's answer to come.
struct Logged {
    seq: u64,
    receiver: oneshot::Receiver<Result<(), crate::service::store::StoreError>>,
}

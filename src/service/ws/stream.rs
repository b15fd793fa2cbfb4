//! `GET /v1/sessions/{id}/stream`: the producer WebSocket. Each text frame is
//! a Sample or an array of Samples, answered in order with an Estimate or an
//! array of Estimates; a bad frame gets an error frame and changes nothing.

use std::sync::Arc;
use std::time::Instant;

use axum::extract::State;
use axum::http::{HeaderMap, Uri};
use axum::response::Response;
use futures_util::StreamExt;
use futures_util::stream::FuturesOrdered;
use tracing::Instrument;

use crate::service::app::App;
use crate::service::error::ApiError;
use crate::service::http::auth::authorize;
use crate::service::http::extract::SessionId;
use crate::service::ops::metrics::{Metrics, Role};
use crate::service::session::end::End;
use crate::service::session::estimate::json_array;
use crate::service::session::{Applied, Batch, EstimateJson, Session};
use crate::service::ws::slots::Slot;
use crate::service::ws::socket::{RecvError, ServerSocket, Upgrade};
use crate::service::ws::{KeepAlive, error_frame, hard_frame_limit, limits, session_end};
use crate::wire::batch::{Shape, parse_frame};
use crate::wire::session::Kind;
use crate::wire::websocket::{CLOSE_AWAY, CLOSE_INVALID_DATA, Message};

/// The upgrade handler.
pub async fn stream(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
    ws: Result<Upgrade, ApiError>,
) -> Result<Response, ApiError> {
    let session = app.registry.get(&id)?;
    authorize(session.token(), &headers, &uri)?;
    if session.kind == Kind::Simulation {
        return Err(ApiError::ReadOnlySession(id));
    }
    let ws = ws?;
    let slot = Slot::producer(&session, app.config.max_session_sockets)?;
    let limits = limits(&app, hard_frame_limit(app.config.max_frame_bytes));
    Ok(ws.on_upgrade(limits, move |socket| run(app, session, socket, slot)))
}

/// Most frames of one socket estimated ahead of their answers: a durable
/// session answers a frame once it is logged, and meanwhile estimates the
/// next ones, so that the log's commits overlap the estimation.
const PIPELINE: usize = 16;

/// What became of one frame: its batch applied (its estimates to come once
/// logged, for a durable session), or why not; and the frame's shape.
struct Outcome {
    applied: Result<Applied, ApiError>,
    shape: Shape,
}

impl Outcome {
    /// A frame refused before anything was applied.
    fn refused(e: ApiError) -> Self {
        Self {
            applied: Err(e),
            shape: Shape::One,
        }
    }

    /// Whether the answer can be sent now (nothing to wait for).
    fn is_ready(&self) -> bool {
        self.applied.as_ref().map_or(true, Applied::is_ready)
    }
}

/// The answer frame of `outcome`, once its batch is acknowledged: estimates
/// in the frame's shape (an array for an array, else one), or an error.
async fn resolve(
    metrics: Arc<Metrics>,
    outcome: Outcome,
    received: Instant,
) -> (EstimateJson, Instant) {
    let acknowledged = match outcome.applied {
        Ok(applied) => applied.acknowledged().await.map_err(ApiError::from),
        Err(e) => Err(e),
    };
    let text = match acknowledged {
        Ok(out) if outcome.shape == Shape::Many => json_array(&out).into(),
        Ok(out) => out
            .into_iter()
            .next()
            .unwrap_or_else(|| EstimateJson::from("null")),
        Err(e) => error_frame(&metrics, &e),
    };
    (text, received)
}

/// Estimates one text frame.
async fn answer(app: &App, session: &Arc<Session>, text: &str) -> Outcome {
    if text.len() > app.config.max_frame_bytes {
        return Outcome::refused(ApiError::PayloadTooLarge {
            what: "frame",
            max: app.config.max_frame_bytes,
        });
    }
    let frame = match parse_frame(text, app.config.max_batch) {
        Ok(f) => f,
        Err(e) => {
            session.reject();
            return Outcome::refused(e.into());
        }
    };
    let shape = frame.shape();
    let batch = Batch::of(frame.samples(), shape);
    let applied = session.apply_pipelined(batch, &app.metrics).await;
    Outcome {
        applied: applied.map_err(ApiError::from),
        shape,
    }
}

/// Sends the answers still in flight, in order.
async fn drain<F: Future<Output = (EstimateJson, Instant)>>(
    socket: &mut ServerSocket,
    inflight: &mut FuturesOrdered<F>,
) {
    while let Some((text, _)) = inflight.next().await {
        if !socket.send_text(text.as_str()).await {
            return;
        }
    }
}

/// How long a producer's socket is still read at shutdown for frames that
/// have arrived: the reactor may not have seen them yet when the shutdown
/// wakes the socket's task.
const ARRIVED_WAIT: std::time::Duration = std::time::Duration::from_millis(50);

/// At shutdown, answers the frames that had already arrived (the producer
/// sent them before it could know), at most [`PIPELINE`] of them, each
/// read within [`ARRIVED_WAIT`]; hands them to `push` in order.
async fn answer_arrived(
    app: &App,
    session: &Arc<Session>,
    socket: &mut ServerSocket,
    mut push: impl FnMut(Outcome, Instant),
) {
    for _ in 0..PIPELINE {
        let received = Instant::now();
        let Ok(Ok(Some(msg))) = tokio::time::timeout(ARRIVED_WAIT, socket.recv()).await else {
            return;
        };
        let answer = match msg {
            Message::Text(text) => match std::str::from_utf8(text) {
                Ok(text) => answer(app, session, text).await,
                Err(_) => return,
            },
            Message::Binary(_) => Outcome::refused(ApiError::UnsupportedFrame),
            Message::Close(_) => return,
        };
        push(answer, received);
    }
}

/// The producer's loop: this task alone reads and writes the socket.
async fn run(app: App, session: Arc<Session>, mut socket: ServerSocket, slot: Slot) {
    let span = tracing::info_span!("producer", session = %session.id);
    async move {
        let _slot = slot;
        let _task = app.task();
        let _conn = app.metrics.connection(Role::Producer);
        tracing::debug!("producer connected");
        // Made once, not per frame: it registers with the session's end signal.
        let end = session_end(&app, &session);
        tokio::pin!(end);
        let mut keep = KeepAlive::new(app.config.ping_interval);
        // Answers waiting for their batches to be logged, in frame order.
        let mut inflight = FuturesOrdered::new();
        let (code, reason) = loop {
            tokio::select! {
                biased;
                // Checked first: frames in flight are answered, then the socket closes.
                why = &mut end => {
                    if why == End::Stopping {
                        let metrics = &app.metrics;
                        let push = |o, r| inflight.push_back(resolve(metrics.clone(), o, r));
                        answer_arrived(&app, &session, &mut socket, push).await;
                    }
                    drain(&mut socket, &mut inflight).await;
                    break why.close_frame();
                }
                Some((text, received)) = inflight.next(), if !inflight.is_empty() => {
                    let (text, received): (EstimateJson, Instant) = (text, received);
                    if !socket.send_text(text.as_str()).await {
                        tracing::debug!("producer not reading its answers: dropped");
                        return;
                    }
                    app.metrics.latency_ws.observe(received.elapsed());
                }
                msg = socket.recv(), if inflight.len() < PIPELINE => {
                    let received = Instant::now();
                    let answer: Outcome = match msg {
                        Ok(Some(Message::Text(text))) => match std::str::from_utf8(text) {
                            Ok(text) => answer(&app, &session, text).await,
                            Err(_) => {
                                drain(&mut socket, &mut inflight).await;
                                break (CLOSE_INVALID_DATA, "text frame is not UTF-8");
                            }
                        },
                        Ok(Some(Message::Binary(_))) => Outcome::refused(ApiError::UnsupportedFrame),
                        // The reader has queued the echo of the peer's close.
                        Ok(Some(Message::Close(_))) => {
                            drain(&mut socket, &mut inflight).await;
                            break (CLOSE_AWAY, "");
                        }
                        Ok(None) | Err(RecvError::Io(_)) => {
                            tracing::debug!("producer gone");
                            return;
                        }
                        Err(e) => {
                            tracing::debug!(error = %e, "producer's socket refused");
                            drain(&mut socket, &mut inflight).await;
                            break e.close_frame().unwrap_or((CLOSE_AWAY, ""));
                        }
                    };
                    let answer_ready = answer.is_ready();
                    let answer = resolve(app.metrics.clone(), answer, received);
                    if answer_ready && inflight.is_empty() {
                        // Nothing ahead of it: answered at once.
                        let (text, _) = answer.await;
                        if !socket.send_text(text.as_str()).await {
                            tracing::debug!("producer not reading its answers: dropped");
                            return;
                        }
                        app.metrics.latency_ws.observe(received.elapsed());
                    } else {
                        inflight.push_back(answer);
                    }
                }
                _ = keep.tick() => {
                    if keep.expired(socket.heard()) {
                        break (CLOSE_AWAY, "keep-alive timeout");
                    }
                    if !socket.ping().await {
                        return;
                    }
                }
            }
        };
        socket.close(code, reason).await;
        tracing::debug!("producer disconnected");
    }
    .instrument(span)
    .await
}

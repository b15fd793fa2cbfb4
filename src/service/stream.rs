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
use tokio_tungstenite::tungstenite::Utf8Bytes;
use tracing::Instrument;

use super::auth::authorize;
use super::batch::{Frame, parse_frame};
use super::end::End;
use super::error::ApiError;
use super::http::{SessionId, json_array};
use super::metrics::{Metrics, Role};
use super::session::{Applied, Kind, Session};
use super::socket::{RecvError, ServerSocket, Upgrade};
use super::state::App;
use super::ws::slots::Slot;
use super::ws::{KeepAlive, error_frame, hard_frame_limit, limits, session_end};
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

/// One frame's answer: ready, or waiting for its batch to be logged.
enum Answer {
    Ready(Utf8Bytes),
    Logged {
        applied: Applied,
        many: bool,
        metrics: Arc<Metrics>,
    },
}

impl Answer {
    /// The answer frame, once the batch is acknowledged.
    async fn resolve(self, received: Instant) -> (Utf8Bytes, Instant) {
        let text = match self {
            Answer::Ready(text) => text,
            Answer::Logged {
                applied,
                many,
                metrics,
            } => match applied.acknowledged().await {
                Ok(out) => reply(out, many),
                Err(e) => error_frame(&metrics, &e),
            },
        };
        (text, received)
    }
}

/// Estimates in the frame's shape: an array for an array, else one.
fn reply(out: Vec<Utf8Bytes>, many: bool) -> Utf8Bytes {
    if many {
        json_array(&out).into()
    } else {
        out.into_iter()
            .next()
            .unwrap_or_else(|| Utf8Bytes::from_static("null"))
    }
}

/// Estimates one text frame.
async fn answer(app: &App, session: &Arc<Session>, text: &str) -> Answer {
    if text.len() > app.config.max_frame_bytes {
        let e = ApiError::PayloadTooLarge {
            what: "frame",
            max: app.config.max_frame_bytes,
        };
        return Answer::Ready(error_frame(&app.metrics, &e));
    }
    let frame = match parse_frame(text, app.config.max_batch) {
        Ok(f) => f,
        Err(e) => {
            session.reject();
            return Answer::Ready(error_frame(&app.metrics, &e));
        }
    };
    let many = matches!(frame, Frame::Many(_));
    match session
        .apply_pipelined(frame.samples(), None, many, &app.metrics)
        .await
    {
        Ok(applied) if applied.is_ready() => match applied.acknowledged().await {
            Ok(out) => Answer::Ready(reply(out, many)),
            Err(e) => Answer::Ready(error_frame(&app.metrics, &e)),
        },
        Ok(applied) => Answer::Logged {
            applied,
            many,
            metrics: app.metrics.clone(),
        },
        Err(e) => Answer::Ready(error_frame(&app.metrics, &e)),
    }
}

/// Sends the answers still in flight, in order.
async fn drain<F: Future<Output = (Utf8Bytes, Instant)>>(
    socket: &mut ServerSocket,
    inflight: &mut FuturesOrdered<F>,
) {
    while let Some((text, _)) = inflight.next().await {
        if !socket.send_text(&text).await {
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
    mut push: impl FnMut(Answer, Instant),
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
            Message::Binary(_) => {
                Answer::Ready(error_frame(&app.metrics, &ApiError::UnsupportedFrame))
            }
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
                        let push = |a: Answer, r| inflight.push_back(a.resolve(r));
                        answer_arrived(&app, &session, &mut socket, push).await;
                    }
                    drain(&mut socket, &mut inflight).await;
                    break why.close_frame();
                }
                Some((text, received)) = inflight.next(), if !inflight.is_empty() => {
                    let (text, received): (Utf8Bytes, Instant) = (text, received);
                    if !socket.send_text(&text).await {
                        tracing::debug!("producer not reading its answers: dropped");
                        return;
                    }
                    app.metrics.latency_ws.observe(received.elapsed());
                }
                msg = socket.recv(), if inflight.len() < PIPELINE => {
                    let received = Instant::now();
                    let answer = match msg {
                        Ok(Some(Message::Text(text))) => match std::str::from_utf8(text) {
                            Ok(text) => answer(&app, &session, text).await,
                            Err(_) => {
                                drain(&mut socket, &mut inflight).await;
                                break (CLOSE_INVALID_DATA, "text frame is not UTF-8");
                            }
                        },
                        Ok(Some(Message::Binary(_))) => {
                            Answer::Ready(error_frame(&app.metrics, &ApiError::UnsupportedFrame))
                        }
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
                    match answer {
                        // Nothing ahead of it: answered at once.
                        Answer::Ready(text) if inflight.is_empty() => {
                            if !socket.send_text(&text).await {
                                tracing::debug!("producer not reading its answers: dropped");
                                return;
                            }
                            app.metrics.latency_ws.observe(received.elapsed());
                        }
                        answer => inflight.push_back(answer.resolve(received)),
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

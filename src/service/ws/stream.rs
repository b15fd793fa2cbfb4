//! `GET /v1/sessions/{id}/stream`: the producer WebSocket. Each frame is a
//! Sample or an array of Samples, answered in order with an Estimate or an
//! array of Estimates (their `?fields=`, in its `?encoding=`: JSON text
//! frames, or CBOR binary ones both ways); a bad frame gets an error frame
//! and changes nothing.

use std::sync::Arc;
use std::time::Instant;

use axum::extract::State;
use axum::http::{HeaderMap, Uri};
use axum::response::Response;
use futures_util::StreamExt;
use futures_util::stream::FuturesOrdered;

use crate::service::app::App;
use crate::service::error::ApiError;
use crate::service::http::auth::authorize;
use crate::service::http::extract::SessionId;
use crate::service::ops::metrics::{Metrics, Role};
use crate::service::session::end::End;
use crate::service::session::{Applied, Batch, EstimateJson, Session};
use crate::service::ws::render::{Encoding, Render, Wire};
use crate::service::ws::slots::Slot;
use crate::service::ws::socket::{RecvError, ServerSocket, Upgrade};
use crate::service::ws::{KeepAlive, error_frame, hard_frame_limit, limits, session_end};
use crate::wire::batch::{Shape, parse_frame};
use crate::wire::cbor::parse_cbor_frame;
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
    let session = app.session(&id).await?;
    authorize(session.token(), &headers, &uri)?;
    if session.kind == Kind::Simulation {
        return Err(ApiError::ReadOnlySession(id));
    }
    let render = Render::of(&uri)?;
    let ws = ws?;
    let slot = Slot::producer(&session, app.config.max_session_sockets)?;
    let limits = limits(&app, hard_frame_limit(app.config.max_frame_bytes));
    Ok(ws.on_upgrade(limits, move |socket| {
        run(app, session, socket, slot, render)
    }))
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

/// The answer to `outcome`, once its batch is acknowledged: estimates in
/// the frame's shape (an array for an array, else one), or an error.
async fn resolve(metrics: Arc<Metrics>, outcome: Outcome, received: Instant) -> (Wire, Instant) {
    let acknowledged = match outcome.applied {
        Ok(applied) => applied.acknowledged().await.map_err(ApiError::from),
        Err(e) => Err(e),
    };
    let wire = match acknowledged {
        Ok(out) if out.is_empty() && outcome.shape == Shape::One => {
            Wire::Notice(EstimateJson::from("null"))
        }
        Ok(out) => Wire::Estimates(out, outcome.shape),
        Err(e) => Wire::Notice(error_frame(&metrics, &e)),
    };
    (wire, received)
}

/// A frame as it came: JSON text, or CBOR on a socket that asked for it.
#[derive(Clone, Copy)]
enum Incoming<'a> {
    Json(&'a str),
    Cbor(&'a [u8]),
}

/// Estimates one frame.
async fn answer(app: &App, session: &Arc<Session>, frame: Incoming<'_>) -> Outcome {
    let len = match frame {
        Incoming::Json(text) => text.len(),
        Incoming::Cbor(bytes) => bytes.len(),
    };
    if len > app.config.max_frame_bytes {
        return Outcome::refused(ApiError::PayloadTooLarge {
            what: "frame",
            max: app.config.max_frame_bytes,
        });
    }
    let parsed = match frame {
        Incoming::Json(text) => parse_frame(text, app.config.max_batch),
        Incoming::Cbor(bytes) => parse_cbor_frame(bytes, app.config.max_batch),
    };
    let frame = match parsed {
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

/// Sends an answer as `render` writes it; false if the peer is gone or
/// not reading.
async fn send(socket: &mut ServerSocket, render: Render, wire: Wire) -> bool {
    render.queue(socket, &wire);
    socket.flush().await
}

/// What a message is to the producer's socket: a frame to answer, or what
/// ends the socket (`None`: close as asked; `Some`: with this close frame).
fn incoming<'a>(
    msg: &Message<'a>,
    render: Render,
) -> Result<Result<Incoming<'a>, ApiError>, Option<(u16, &'static str)>> {
    match *msg {
        Message::Text(text) => match std::str::from_utf8(text) {
            Ok(text) => Ok(Ok(Incoming::Json(text))),
            Err(_) => Err(Some((CLOSE_INVALID_DATA, "text frame is not UTF-8"))),
        },
        Message::Binary(bytes) if render.encoding == Encoding::Cbor => {
            Ok(Ok(Incoming::Cbor(bytes)))
        }
        Message::Binary(_) => Ok(Err(ApiError::UnsupportedFrame)),
        Message::Close(_) => Err(None),
    }
}

/// Sends the answers still in flight, in order.
async fn drain<F: Future<Output = (Wire, Instant)>>(
    socket: &mut ServerSocket,
    render: Render,
    inflight: &mut FuturesOrdered<F>,
) {
    while let Some((wire, _)) = inflight.next().await {
        if !send(socket, render, wire).await {
            return;
        }
    }
}

/// The most frames answered at shutdown beyond those in flight: a burst
/// a producer sent before it could know (more than [`PIPELINE`]).
const MAX_ARRIVED: usize = 1024;

/// How long a producer's socket is still read at shutdown for frames that
/// have arrived: the reactor may not have seen them yet when the shutdown
/// wakes the socket's task.
const ARRIVED_WAIT: std::time::Duration = std::time::Duration::from_millis(50);

/// At shutdown, answers the frames that had already arrived (the producer
/// sent them before it could know), at most [`MAX_ARRIVED`] of them, each
/// read within [`ARRIVED_WAIT`]; hands them to `push` in order.
async fn answer_arrived(
    app: &App,
    session: &Arc<Session>,
    socket: &mut ServerSocket,
    render: Render,
    mut push: impl FnMut(Outcome, Instant),
) {
    for _ in 0..MAX_ARRIVED {
        let received = Instant::now();
        let Ok(Ok(Some(msg))) = tokio::time::timeout(ARRIVED_WAIT, socket.recv()).await else {
            return;
        };
        let answer = match incoming(&msg, render) {
            Ok(Ok(frame)) => answer(app, session, frame).await,
            Ok(Err(e)) => Outcome::refused(e),
            Err(_) => return,
        };
        push(answer, received);
    }
}

/// The producer's loop: this task alone reads and writes the socket.
async fn run(
    app: App,
    session: Arc<Session>,
    mut socket: ServerSocket,
    slot: Slot,
    render: Render,
) {
    // No span around the loop: entering one at every poll of every frame
    // cost 3 % of the server's time at 100,000 frames/s. Each event names
    // its session instead.
    let id = &session.id;
    let _slot = slot;
    let _task = app.task();
    let _conn = app.metrics.connection(Role::Producer);
    tracing::debug!(session = %id, "producer connected");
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
                    let push =
                        |o, r| inflight.push_back(resolve(metrics.clone(), o, r));
                    answer_arrived(&app, &session, &mut socket, render, push).await;
                }
                drain(&mut socket, render, &mut inflight).await;
                break why.close_frame();
            }
            Some((wire, received)) = inflight.next(), if !inflight.is_empty() => {
                let (wire, received): (Wire, Instant) = (wire, received);
                if !send(&mut socket, render, wire).await {
                    tracing::debug!(session = %id, "producer not reading its answers: dropped");
                    return;
                }
                app.metrics.latency_ws.observe(received.elapsed());
            }
            msg = socket.recv(), if inflight.len() < PIPELINE => {
                let received = Instant::now();
                let answer: Outcome = match msg {
                    Ok(Some(msg)) => match incoming(&msg, render) {
                        Ok(Ok(frame)) => answer(&app, &session, frame).await,
                        Ok(Err(e)) => Outcome::refused(e),
                        // A close: the reader has queued the echo of the peer's.
                        Err(close) => {
                            drain(&mut socket, render, &mut inflight).await;
                            break close.unwrap_or((CLOSE_AWAY, ""));
                        }
                    },
                    Ok(None) | Err(RecvError::Io(_)) => {
                        tracing::debug!(session = %id, "producer gone");
                        return;
                    }
                    Err(e) => {
                        tracing::debug!(session = %id, error = %e, "producer's socket refused");
                        drain(&mut socket, render, &mut inflight).await;
                        break e.close_frame().unwrap_or((CLOSE_AWAY, ""));
                    }
                };
                let answer_ready = answer.is_ready();
                let answer = resolve(app.metrics.clone(), answer, received);
                if answer_ready && inflight.is_empty() {
                    // Nothing ahead of it: answered at once.
                    let (wire, _) = answer.await;
                    if !send(&mut socket, render, wire).await {
                        tracing::debug!(session = %id, "producer not reading its answers: dropped");
                        return;
                    }
                    app.metrics.latency_ws.observe(received.elapsed());
                } else {
                    inflight.push_back(answer);
                }
            }
            _ = keep.tick() => match keep.beat(&mut socket).await {
                Ok(()) => {}
                Err(Some(close)) => break close,
                Err(None) => return,
            },
        }
    };
    socket.close(code, reason).await;
    tracing::debug!(session = %id, "producer disconnected");
}

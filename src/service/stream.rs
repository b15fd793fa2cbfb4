//! `GET /v1/sessions/{id}/stream`: the producer WebSocket. Each text frame is
//! a Sample or an array of Samples, answered in order with an Estimate or an
//! array of Estimates; a bad frame gets an error frame and changes nothing.

use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Instant;

use axum::extract::State;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use axum::http::{HeaderMap, Uri};
use axum::response::Response;
use futures_util::StreamExt;
use tracing::Instrument;

use super::auth::authorize;
use super::batch::{Frame, parse_frame};
use super::error::ApiError;
use super::http::{SessionId, json_array};
use super::metrics::Role;
use super::session::{Kind, Session};
use super::state::App;
use super::ws::{
    CLOSE_AWAY, CLOSE_NORMAL, KeepAlive, READ_BUFFER, close, close_code_for, error_frame,
    hard_frame_limit, send_within, upgrade, write_limit,
};

/// Counts a producer on its session while alive.
struct ProducerSlot(Arc<Session>);

impl ProducerSlot {
    fn take(s: &Arc<Session>) -> Self {
        s.producers.fetch_add(1, Ordering::Relaxed);
        s.touch();
        Self(s.clone())
    }
}

impl Drop for ProducerSlot {
    fn drop(&mut self) {
        self.0.producers.fetch_sub(1, Ordering::Relaxed);
        self.0.touch();
    }
}

/// The upgrade handler.
pub async fn stream(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let session = app.registry.get(&id)?;
    authorize(session.token(), &headers, &uri)?;
    if session.kind == Kind::Simulation {
        return Err(ApiError::ReadOnlySession(id));
    }
    let ws = upgrade(ws)?;
    let slot = ProducerSlot::take(&session);
    let hard = hard_frame_limit(app.config.max_frame_bytes);
    Ok(ws
        .read_buffer_size(READ_BUFFER)
        .max_message_size(hard)
        .max_frame_size(hard)
        .on_upgrade(move |socket| run(app, session, socket, slot)))
}

/// The answer to one text frame.
async fn answer(app: &App, session: &Session, text: &str) -> Utf8Bytes {
    if text.len() > app.config.max_frame_bytes {
        let e = ApiError::PayloadTooLarge {
            what: "frame",
            max: app.config.max_frame_bytes,
        };
        return error_frame(&app.metrics, &e);
    }
    let frame = match parse_frame(text, app.config.max_batch) {
        Ok(f) => f,
        Err(e) => {
            session.reject();
            return error_frame(&app.metrics, &e);
        }
    };
    let many = matches!(frame, Frame::Many(_));
    match session
        .apply(frame.samples(), None, many, &app.metrics)
        .await
    {
        Ok(out) if many => json_array(&out).into(),
        Ok(out) => out
            .into_iter()
            .next()
            .unwrap_or_else(|| Utf8Bytes::from_static("null")),
        Err(e) => error_frame(&app.metrics, &e),
    }
}

async fn run(app: App, session: Arc<Session>, socket: WebSocket, slot: ProducerSlot) {
    let span = tracing::info_span!("producer", session = %session.id);
    async move {
        let _slot = slot;
        let _task = app.task();
        let _conn = app.metrics.connection(Role::Producer);
        tracing::debug!("producer connected");
        let (mut sink, mut stream) = socket.split();
        let mut closed = session.closed();
        let mut shutdown = app.shutdown_signal();
        if *closed.borrow() || *shutdown.borrow() {
            close(&mut sink, CLOSE_AWAY, "session closed").await;
            return;
        }
        // Made once, not per frame: each `changed()` registers with its channel.
        let deleted = closed.changed();
        let stopping = shutdown.changed();
        tokio::pin!(deleted, stopping);
        let mut keep = KeepAlive::new(app.config.ping_interval);
        let limit = write_limit(app.config.ping_interval);
        loop {
            tokio::select! {
                biased;
                // Checked first: a frame in flight is answered, then the socket closes.
                _ = &mut deleted => {
                    close(&mut sink, CLOSE_NORMAL, "session deleted").await;
                    break;
                }
                _ = &mut stopping => {
                    close(&mut sink, CLOSE_AWAY, "server shutting down").await;
                    break;
                }
                msg = stream.next() => {
                    let Some(msg) = msg else { break };
                    keep.seen();
                    match msg {
                        Ok(Message::Text(text)) => {
                            let start = Instant::now();
                            let reply = answer(&app, &session, text.as_str()).await;
                            if !send_within(&mut sink, Message::Text(reply), limit).await {
                                tracing::debug!("producer not reading its answers: dropped");
                                break;
                            }
                            app.metrics.latency_ws.observe(start.elapsed());
                        }
                        Ok(Message::Binary(_)) => {
                            let reply = error_frame(&app.metrics, &ApiError::UnsupportedFrame);
                            if !send_within(&mut sink, Message::Text(reply), limit).await {
                                break;
                            }
                        }
                        Ok(Message::Ping(_) | Message::Pong(_)) => {}
                        Ok(Message::Close(_)) => break,
                        Err(e) => {
                            tracing::debug!(error = %e, "producer read error");
                            close(&mut sink, close_code_for(&e), "unreadable frame").await;
                            break;
                        }
                    }
                }
                _ = keep.tick() => {
                    if keep.expired() {
                        close(&mut sink, CLOSE_AWAY, "keep-alive timeout").await;
                        break;
                    }
                    if !send_within(&mut sink, Message::Ping(Default::default()), limit).await {
                        break;
                    }
                }
            }
        }
        tracing::debug!("producer disconnected");
    }
    .instrument(span)
    .await
}

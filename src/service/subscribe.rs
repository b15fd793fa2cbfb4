//! `GET /v1/sessions/{id}/subscribe`: the consumer WebSocket. Every estimate
//! of the session, as produced, from a broadcast of pre-serialized JSON; a
//! subscriber that falls behind gets `{"lagged": n}` and never slows anyone.

use std::sync::Arc;
use std::sync::atomic::Ordering;

use axum::extract::State;
use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::http::{HeaderMap, Uri};
use axum::response::Response;
use futures_util::{SinkExt, StreamExt};
use tokio::sync::broadcast::Receiver;
use tokio::sync::broadcast::error::{RecvError, TryRecvError};
use tracing::Instrument;

use super::error::ApiError;
use super::http::{SessionId, authorize_read_of};
use super::metrics::Role;
use super::session::{EstimateJson, Session};
use super::state::App;
use super::ws::{
    CLOSE_AWAY, KeepAlive, READ_BUFFER, Sink, close, send_within, session_end, upgrade, write_limit,
};

/// Most estimates written before one flush.
const MAX_COALESCE: usize = 64;

/// A subscriber's place on its session (the count is the limit).
struct SubscriberSlot(Arc<Session>);

impl SubscriberSlot {
    fn take(s: &Arc<Session>, max: usize) -> Result<Self, ApiError> {
        s.subscribers
            .fetch_update(Ordering::AcqRel, Ordering::Acquire, |n| {
                (n < max).then_some(n + 1)
            })
            .map_err(|_| ApiError::TooManySubscribers(max))?;
        s.touch();
        Ok(Self(s.clone()))
    }
}

impl Drop for SubscriberSlot {
    fn drop(&mut self) {
        self.0.subscribers.fetch_sub(1, Ordering::AcqRel);
        self.0.touch();
    }
}

/// The upgrade handler. The subscription starts before the upgrade answer,
/// so a client that has its 101 misses nothing produced after it.
pub async fn subscribe(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let session = app.registry.get(&id)?;
    authorize_read_of(&app, &session, &headers, &uri)?;
    let ws = upgrade(ws)?;
    let slot = SubscriberSlot::take(&session, app.config.max_subscribers)?;
    let rx = session.subscribe();
    Ok(ws
        .read_buffer_size(READ_BUFFER)
        .max_message_size(64 << 10)
        .on_upgrade(move |socket| run(app, socket, rx, slot)))
}

fn lagged(app: &App, n: u64) -> Message {
    app.metrics.lagged(n);
    Message::Text(format!("{{\"lagged\":{n}}}").into())
}

/// Writes `first` and whatever else is already waiting, then flushes once.
async fn forward(
    app: &App,
    sink: &mut impl Sink,
    rx: &mut Receiver<EstimateJson>,
    first: Message,
) -> Result<(), axum::Error> {
    sink.feed(first).await?;
    for _ in 0..MAX_COALESCE {
        match rx.try_recv() {
            Ok(json) => sink.feed(Message::Text(json)).await?,
            Err(TryRecvError::Lagged(n)) => sink.feed(lagged(app, n)).await?,
            Err(TryRecvError::Empty | TryRecvError::Closed) => break,
        }
    }
    sink.flush().await
}

async fn run(app: App, socket: WebSocket, mut rx: Receiver<EstimateJson>, slot: SubscriberSlot) {
    let session = slot.0.clone();
    let span = tracing::info_span!("subscriber", session = %session.id);
    async move {
        let _slot = slot;
        let _task = app.task();
        let _conn = app.metrics.connection(Role::Subscriber);
        tracing::debug!("subscriber connected");
        let (mut sink, mut stream) = socket.split();
        // Made once, not per estimate: it registers with the session's end signal.
        let end = session_end(&app, &session);
        tokio::pin!(end);
        let mut keep = KeepAlive::new(app.config.ping_interval);
        let limit = write_limit(app.config.ping_interval);
        loop {
            tokio::select! {
                biased;
                why = &mut end => {
                    why.close(&mut sink).await;
                    break;
                }
                r = rx.recv() => {
                    let first = match r {
                        Ok(json) => Message::Text(json),
                        Err(RecvError::Lagged(n)) => lagged(&app, n),
                        Err(RecvError::Closed) => break,
                    };
                    let sent = tokio::time::timeout(limit, forward(&app, &mut sink, &mut rx, first));
                    if !matches!(sent.await, Ok(Ok(()))) {
                        tracing::debug!("subscriber not reading: dropped");
                        break;
                    }
                }
                msg = stream.next() => match msg {
                    None | Some(Err(_)) | Some(Ok(Message::Close(_))) => break,
                    Some(Ok(_)) => keep.seen(),
                },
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
        tracing::debug!("subscriber disconnected");
    }
    .instrument(span)
    .await
}

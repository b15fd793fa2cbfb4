//! `GET /v1/sessions/{id}/subscribe`: the consumer WebSocket. Every estimate
//! of the session, as produced, from a broadcast of pre-serialized JSON; a
//! subscriber that falls behind gets `{"lagged": n}` and never slows anyone.

use axum::extract::State;
use axum::http::{HeaderMap, Uri};
use axum::response::Response;
use tokio::sync::broadcast::Receiver;
use tokio::sync::broadcast::error::{RecvError, TryRecvError};
use tracing::Instrument;

use crate::service::app::App;
use crate::service::error::ApiError;
use crate::service::http::auth::authorize_read_of;
use crate::service::http::extract::SessionId;
use crate::service::ops::metrics::Role;
use crate::service::session::EstimateJson;
use crate::service::ws::slots::Slot;
use crate::service::ws::socket::{RecvError as SocketError, ServerSocket, Upgrade};
use crate::service::ws::{KeepAlive, limits, session_end};
use crate::wire::websocket::{CLOSE_AWAY, CLOSE_INVALID_DATA, Message};

/// Most estimates written before one flush.
const MAX_COALESCE: usize = 64;

/// The upgrade handler. The subscription starts before the upgrade answer,
/// so a client that has its 101 misses nothing produced after it.
pub async fn subscribe(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
    ws: Result<Upgrade, ApiError>,
) -> Result<Response, ApiError> {
    let session = app.registry.get(&id)?;
    authorize_read_of(&app, &session, &headers, &uri)?;
    let ws = ws?;
    let slot = Slot::subscriber(
        &session,
        app.config.max_subscribers,
        app.config.max_session_sockets,
    )?;
    let rx = session.subscribe();
    let limits = limits(&app, 64 << 10);
    Ok(ws.on_upgrade(limits, move |socket| run(app, socket, rx, slot)))
}

/// Queues `{"lagged": n}`, counted in the metrics.
fn lagged(app: &App, socket: &mut ServerSocket, n: u64) {
    app.metrics.lagged(n);
    socket.queue_text(&format!("{{\"lagged\":{n}}}"));
}

/// Writes what is queued and whatever else is already waiting, at most
/// [`MAX_COALESCE`] estimates, in one write.
async fn forward(app: &App, socket: &mut ServerSocket, rx: &mut Receiver<EstimateJson>) -> bool {
    for _ in 0..MAX_COALESCE {
        match rx.try_recv() {
            Ok(json) => socket.queue_text(json.as_str()),
            Err(TryRecvError::Lagged(n)) => lagged(app, socket, n),
            Err(TryRecvError::Empty | TryRecvError::Closed) => break,
        }
    }
    socket.flush().await
}

async fn run(app: App, mut socket: ServerSocket, mut rx: Receiver<EstimateJson>, slot: Slot) {
    let session = slot.session().clone();
    let span = tracing::info_span!("subscriber", session = %session.id);
    async move {
        let _slot = slot;
        let _task = app.task();
        let _conn = app.metrics.connection(Role::Subscriber);
        tracing::debug!("subscriber connected");
        // Made once, not per estimate: it registers with the session's end signal.
        let end = session_end(&app, &session);
        tokio::pin!(end);
        let mut keep = KeepAlive::new(app.config.ping_interval);
        let (code, reason) = loop {
            tokio::select! {
                biased;
                why = &mut end => break why.close_frame(),
                r = rx.recv() => {
                    match r {
                        Ok(json) => socket.queue_text(json.as_str()),
                        Err(RecvError::Lagged(n)) => lagged(&app, &mut socket, n),
                        Err(RecvError::Closed) => break (CLOSE_AWAY, "session ended"),
                    }
                    if !forward(&app, &mut socket, &mut rx).await {
                        tracing::debug!("subscriber not reading: dropped");
                        return;
                    }
                }
                msg = socket.recv() => match msg {
                    // The reader has queued the echo of the peer's close.
                    Ok(Some(Message::Close(_))) => break (CLOSE_AWAY, ""),
                    // What a consumer sends is not read, but a text message
                    // must be UTF-8 all the same (RFC 6455 section 8.1).
                    Ok(Some(Message::Text(text))) if std::str::from_utf8(text).is_err() => {
                        break (CLOSE_INVALID_DATA, "text frame is not UTF-8");
                    }
                    Ok(Some(_)) => {}
                    Ok(None) | Err(SocketError::Io(_)) => return,
                    Err(e) => break e.close_frame().unwrap_or((CLOSE_AWAY, "")),
                },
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
        tracing::debug!("subscriber disconnected");
    }
    .instrument(span)
    .await
}

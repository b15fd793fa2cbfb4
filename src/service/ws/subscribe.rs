//! `GET /v1/sessions/{id}/subscribe`: the consumer WebSocket. Every estimate
//! of the session, as produced, from a broadcast of pre-serialized JSON,
//! each once and in seq order: with `?since_seq=N`, first what the history
//! holds after N (a `{"gap": ...}` first if it no longer holds N + 1). A
//! subscriber that falls behind catches up from the history and never
//! slows anyone; what the history no longer holds is told as `{"lagged": n}`.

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
use crate::service::http::query::{parsed, query_param};
use crate::service::ops::metrics::Role;
use crate::service::session::Session;
use crate::service::session::shown::Held;
use crate::service::session::view::Since;
use crate::service::ws::render::Render;
use crate::service::ws::slots::Slot;
use crate::service::ws::socket::{RecvError as SocketError, ServerSocket, Upgrade};
use crate::service::ws::{KeepAlive, limits, session_end};
use crate::wire::websocket::{CLOSE_AWAY, CLOSE_INVALID_DATA, Message};

/// Most estimates written before one flush.
const MAX_COALESCE: usize = 64;

/// Where a subscription starts: `?since_seq=N` (and the `epoch` those
/// seqs are of), or the live stream.
#[derive(Clone, Debug, Default)]
struct Resume {
    since_seq: Option<u64>,
    epoch: Option<String>,
}

/// The upgrade handler. The subscription starts before the upgrade answer,
/// so a client that has its 101 misses nothing produced after it.
pub async fn subscribe(
    State(app): State<App>,
    SessionId(id): SessionId,
    headers: HeaderMap,
    uri: Uri,
    ws: Result<Upgrade, ApiError>,
) -> Result<Response, ApiError> {
    let session = app.session(&id).await?;
    authorize_read_of(&app, &session, &headers, &uri)?;
    let resume = Resume {
        since_seq: parsed(&uri, "since_seq")?,
        epoch: query_param(&uri, "epoch"),
    };
    let render = Render::of(&uri)?;
    let ws = ws?;
    let slot = Slot::subscriber(
        &session,
        app.config.max_subscribers,
        app.config.max_session_sockets,
    )?;
    let rx = session.subscribe();
    let limits = limits(&app, 64 << 10);
    let sub = Subscriber {
        app,
        render,
        last: 0,
    };
    Ok(ws.on_upgrade(limits, move |socket| run(sub, socket, rx, slot, resume)))
}

/// A subscriber's side of the stream: what it sends, and the seq of the
/// last estimate it sent (an estimate at or before it is not sent again).
struct Subscriber {
    app: App,
    render: Render,
    last: u64,
}

impl Subscriber {
    /// Queues `h` unless it was sent already.
    fn queue(&mut self, socket: &mut ServerSocket, h: &Held) {
        if h.seq == 0 {
            self.render.queue_notice(socket, h.json.as_str());
        } else if h.seq > self.last {
            self.last = h.seq;
            self.render.queue_estimate(socket, &h.json);
        }
    }

    /// Queues a notice: `{"lagged": n}` or a gap.
    fn notice(&self, socket: &mut ServerSocket, text: &str) {
        self.render.queue_notice(socket, text);
    }

    /// Sends what the history holds after `after` (the gap first, if it
    /// no longer holds the next one), `MAX_COALESCE` per write; false if
    /// the peer is gone.
    async fn backlog(&mut self, session: &Session, socket: &mut ServerSocket, after: u64) -> bool {
        // A seq beyond the session's latest: from its latest on.
        let after = after.min(session.seq().await);
        let held = match session.estimates(Since::Seq(after), usize::MAX).await {
            Ok(held) => held,
            Err(gap) => {
                self.app.metrics.lagged(gap.next - gap.after - 1);
                self.notice(socket, &gap.frame());
                let from = gap.next - 1;
                session
                    .estimates(Since::Seq(from), usize::MAX)
                    .await
                    .unwrap_or_default()
            }
        };
        self.last = self.last.max(after);
        self.send_all(socket, &held).await
    }

    /// Sends `held` (what was sent already skipped), [`MAX_COALESCE`] per
    /// write; false if the peer is gone.
    async fn send_all(&mut self, socket: &mut ServerSocket, held: &[Held]) -> bool {
        for chunk in held.chunks(MAX_COALESCE) {
            chunk.iter().for_each(|h| self.queue(socket, h));
            if !socket.flush().await {
                return false;
            }
        }
        true
    }

    /// Recovers from the broadcast's loss (the subscriber fell behind) from
    /// the history: only what it no longer holds is reported lost.
    async fn recover(&mut self, session: &Session, socket: &mut ServerSocket) -> bool {
        let after = self.last;
        match session.estimates(Since::Seq(after), usize::MAX).await {
            Ok(held) => self.send_all(socket, &held).await,
            Err(gap) => {
                let n = gap.next - gap.after - 1;
                self.app.metrics.lagged(n);
                self.notice(socket, &format!("{{\"lagged\":{n}}}"));
                self.backlog(session, socket, gap.next - 1).await
            }
        }
    }

    /// Writes what is queued and whatever else is already waiting, at most
    /// [`MAX_COALESCE`] estimates, in one write.
    async fn forward(
        &mut self,
        session: &Session,
        socket: &mut ServerSocket,
        rx: &mut Receiver<Held>,
    ) -> bool {
        for _ in 0..MAX_COALESCE {
            match rx.try_recv() {
                Ok(h) => self.queue(socket, &h),
                Err(TryRecvError::Lagged(_)) => {
                    if !self.recover(session, socket).await {
                        return false;
                    }
                }
                Err(TryRecvError::Empty | TryRecvError::Closed) => break,
            }
        }
        socket.flush().await
    }

    /// Where the stream starts: after `since_seq` of the same epoch, or,
    /// of another epoch, all that is held (the gap before it reported).
    async fn start(&mut self, session: &Session, socket: &mut ServerSocket, r: Resume) -> bool {
        let Some(after) = r.since_seq else {
            return true;
        };
        let after = match r.epoch {
            Some(e) if e != session.epoch() => 0,
            _ => after,
        };
        self.backlog(session, socket, after).await
    }
}

async fn run(
    mut sub: Subscriber,
    mut socket: ServerSocket,
    mut rx: Receiver<Held>,
    slot: Slot,
    resume: Resume,
) {
    let session = slot.session().clone();
    let span = tracing::info_span!("subscriber", session = %session.id);
    async move {
        let _slot = slot;
        let app = sub.app.clone();
        let _task = app.task();
        let _conn = app.metrics.connection(Role::Subscriber);
        tracing::debug!("subscriber connected");
        // Made once, not per estimate: it registers with the session's end signal.
        let end = session_end(&app, &session);
        tokio::pin!(end);
        let mut keep = KeepAlive::new(app.config.ping_interval);
        if !sub.start(&session, &mut socket, resume).await {
            return;
        }
        let (code, reason) = loop {
            tokio::select! {
                biased;
                why = &mut end => break why.close_frame(),
                r = rx.recv() => {
                    match r {
                        Ok(h) => sub.queue(&mut socket, &h),
                        Err(RecvError::Lagged(_)) => {
                            if !sub.recover(&session, &mut socket).await {
                                return;
                            }
                        }
                        Err(RecvError::Closed) => break (CLOSE_AWAY, "session ended"),
                    }
                    if !sub.forward(&session, &mut socket, &mut rx).await {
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
                _ = keep.tick() => match keep.beat(&mut socket).await {
                    Ok(()) => {}
                    Err(Some(close)) => break close,
                    Err(None) => return,
                },
            }
        };
        socket.close(code, reason).await;
        tracing::debug!("subscriber disconnected");
    }
    .instrument(span)
    .await
}

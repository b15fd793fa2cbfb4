//! One accepted connection, served by hyper's HTTP/1.1 server (upgrades
//! enabled: the WebSocket routes take the connection over through hyper's
//! `OnUpgrade`). Its I/O reports to an [`Activity`] that the
//! [`watchdog`](crate::service::net::watchdog) holds to the header, idle and stall
//! deadlines; each request's body gets its [`deadline`](crate::service::net::deadline).
//! On shutdown the connection finishes the request it is serving and closes
//! (at once if idle).

use std::convert::Infallible;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use axum::Router;
use axum::body::Body;
use axum::http::{HeaderValue, Request, Response, StatusCode, header};
use hyper::body::{Body as HttpBody, Bytes, Frame, Incoming, SizeHint};
use hyper::server::conn::http1;
use hyper_util::rt::TokioIo;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::sync::watch;
use tower::ServiceExt;

use crate::service::net::activity::{Activity, Watched};
use crate::service::net::deadline;
use crate::service::net::slots::{Serving, Slot, Slots};
use crate::service::net::watchdog::{self, Limits};

/// What every connection's task shares.
pub struct Shared {
    /// The service.
    pub router: Router,
    /// The deadlines.
    pub limits: Limits,
    /// Changes to `true` when the server shuts down.
    pub stop: watch::Receiver<bool>,
}

/// An answer's body, telling the connection's activity when it is done
/// (written, or dropped).
struct Answer {
    body: Body,
    activity: Arc<Activity>,
}

impl HttpBody for Answer {
    type Data = Bytes;
    type Error = axum::Error;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, axum::Error>>> {
        Pin::new(&mut self.body).poll_frame(cx)
    }

    fn is_end_stream(&self) -> bool {
        self.body.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.body.size_hint()
    }
}

impl Drop for Answer {
    fn drop(&mut self) {
        self.activity.answer_done();
    }
}

/// Serves `req` with `router`, recording its course in `activity`.
async fn answer(
    router: Router,
    activity: Arc<Activity>,
    req: Request<Body>,
) -> Result<Response<Answer>, Infallible> {
    let mut response = router.oneshot(req).await?;
    match response.status() {
        StatusCode::SWITCHING_PROTOCOLS => activity.upgraded(),
        // The body is left unread: the connection closes after this.
        StatusCode::REQUEST_TIMEOUT => {
            let close = HeaderValue::from_static("close");
            response.headers_mut().insert(header::CONNECTION, close);
        }
        _ => {}
    }
    Ok(response.map(|body| Answer { body, activity }))
}

/// A connection as the acceptor takes it: its slot, and its activity,
/// already an eviction candidate. Made in the acceptor, so that "idle the
/// longest" follows the order of acceptance, whatever order the
/// connections' tasks first run in.
pub struct Accepted {
    slot: Slot,
    activity: Arc<Activity>,
    serving: Serving,
}

impl Accepted {
    /// A connection just accepted into `slot`.
    pub fn new(slot: Slot, slots: &Arc<Slots>) -> Self {
        let activity = Arc::new(Activity::new());
        let serving = slots.serving(activity.clone());
        Self {
            slot,
            activity,
            serving,
        }
    }
}

/// Serves one connection until it ends, overstays or (shutdown) finishes
/// its request; `_open` tells the serve loop it is still open.
pub async fn serve<I>(io: I, accepted: Accepted, shared: Arc<Shared>, _open: watch::Receiver<()>)
where
    I: AsyncRead + AsyncWrite + Unpin + Send + 'static,
{
    let Accepted {
        slot,
        activity,
        serving: _serving,
    } = accepted;
    let io = TokioIo::new(Watched::new(io, activity.clone(), slot));
    let (router, body_limit, on_request) =
        (shared.router.clone(), shared.limits.body, activity.clone());
    let service = hyper::service::service_fn(move |req: Request<Incoming>| {
        on_request.request_started();
        answer(
            router.clone(),
            on_request.clone(),
            deadline::limit(req, body_limit),
        )
    });
    let conn = http1::Builder::new()
        .serve_connection(io, service)
        .with_upgrades();
    tokio::pin!(conn);
    let overstay = watchdog::overstayed(&activity, shared.limits);
    tokio::pin!(overstay);
    let mut stop = shared.stop.clone();
    let mut stopping = false;
    loop {
        if !stopping && *stop.borrow_and_update() {
            stopping = true;
            // hyper would wait for the first request of a new connection.
            if activity.untouched() {
                return;
            }
            conn.as_mut().graceful_shutdown();
        }
        tokio::select! {
            r = conn.as_mut() => {
                if let Err(e) = r {
                    tracing::debug!(error = %e, "connection ended");
                }
                return;
            }
            why = &mut overstay => {
                tracing::debug!(reason = why.as_str(), "connection closed");
                return;
            }
            r = stop.changed(), if !stopping => {
                if r.is_err() {
                    return;
                }
            }
        }
    }
}

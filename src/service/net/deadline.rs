//! The request body's deadline: the whole body must arrive within
//! `--body-read-timeout` of the end of the request's head, or reading it
//! fails with [`BodyTimeout`] (answered 408 `request_timeout`; the
//! connection is then closed, its body unread). Bodiless requests (every
//! GET, a WebSocket upgrade) arm no timer.

use std::pin::Pin;
use std::task::{Context, Poll};
use std::time::Duration;

use axum::body::Body;
use axum::http::Request;
use hyper::body::{Body as HttpBody, Bytes, Frame, Incoming, SizeHint};
use tokio::time::Sleep;

/// A request body that did not arrive in time.
#[derive(Debug, thiserror::Error)]
#[error("the request body did not arrive within {} s (the server's --body-read-timeout)", .0.as_secs_f64())]
pub struct BodyTimeout(pub Duration);

impl BodyTimeout {
    /// The timeout in `e`'s chain of sources, if that is what `e` is.
    pub fn find<'a>(e: &'a (dyn std::error::Error + 'static)) -> Option<&'a BodyTimeout> {
        let mut e = Some(e);
        while let Some(err) = e {
            if let Some(t) = err.downcast_ref::<BodyTimeout>() {
                return Some(t);
            }
            e = err.source();
        }
        None
    }
}

/// A body failing with [`BodyTimeout`] once its deadline has passed.
struct Deadline {
    inner: Incoming,
    sleep: Pin<Box<Sleep>>,
    limit: Duration,
}

impl HttpBody for Deadline {
    type Data = Bytes;
    type Error = Box<dyn std::error::Error + Send + Sync>;

    fn poll_frame(
        mut self: Pin<&mut Self>,
        cx: &mut Context<'_>,
    ) -> Poll<Option<Result<Frame<Bytes>, Self::Error>>> {
        if let Poll::Ready(frame) = Pin::new(&mut self.inner).poll_frame(cx) {
            return Poll::Ready(frame.map(|f| f.map_err(Into::into)));
        }
        match self.sleep.as_mut().poll(cx) {
            Poll::Ready(()) => Poll::Ready(Some(Err(Box::new(BodyTimeout(self.limit))))),
            Poll::Pending => Poll::Pending,
        }
    }

    fn is_end_stream(&self) -> bool {
        self.inner.is_end_stream()
    }

    fn size_hint(&self) -> SizeHint {
        self.inner.size_hint()
    }
}

/// `req` with its body under `limit` (none: as it is).
pub fn limit(req: Request<Incoming>, limit: Option<Duration>) -> Request<Body> {
    match limit {
        Some(limit) if !req.body().is_end_stream() => req.map(|inner| {
            Body::new(Deadline {
                inner,
                sleep: Box::pin(tokio::time::sleep(limit)),
                limit,
            })
        }),
        _ => req.map(Body::new),
    }
}

//! What one HTTP connection is doing, for its deadlines ([`super::watchdog`]):
//! waiting for a request's head, serving a request, idle between requests,
//! or upgraded (a WebSocket, which lives by its own keep-alive).
//!
//! The connection's I/O goes through [`Watched`], which tells a request's
//! first byte from silence and counts the reads and writes that move bytes;
//! the service marks each request's start and the end of its answer. All of
//! it runs on the connection's own task; the atomics only make it `Sync`.
//! On an upgraded socket each read or write costs one relaxed load.

use std::io;
use std::pin::Pin;
use std::sync::atomic::{AtomicBool, AtomicU8, AtomicU64, Ordering::Relaxed};
use std::task::{Context, Poll, ready};
use std::time::Duration;

use tokio::io::{AsyncRead, AsyncWrite, ReadBuf};
use tokio::sync::Notify;
// The runtime's clock: the watchdog's deadlines are on it (and so paused in tests).
use tokio::time::Instant;

use crate::service::net::malformed;

/// What a connection is doing.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Between requests: its previous answer has been written.
    Idle,
    /// A request's head is arriving (or, on a new connection, is awaited).
    Head,
    /// A request is being served: its body read, its answer made or written.
    Busy,
    /// Upgraded to a WebSocket: no HTTP deadline applies any more.
    Upgraded,
}

impl Phase {
    fn from_u8(v: u8) -> Self {
        match v {
            0 => Phase::Idle,
            1 => Phase::Head,
            2 => Phase::Busy,
            _ => Phase::Upgraded,
        }
    }
}

/// One connection's activity (shared by its I/O, its service and its watchdog).
pub struct Activity {
    phase: AtomicU8,
    /// When the phase began, ms after `epoch`.
    since_ms: AtomicU64,
    /// Reads and writes that moved bytes while not upgraded.
    progress: AtomicU64,
    /// Requests whose answer has not been written yet.
    in_flight: AtomicU64,
    epoch: Instant,
    evicted: AtomicBool,
    evict: Notify,
    /// Notified on each change of phase (the watchdog re-arms).
    changed: Notify,
}

impl Activity {
    /// A connection just accepted: its first request's head is awaited.
    pub fn new() -> Self {
        Self {
            phase: AtomicU8::new(Phase::Head as u8),
            since_ms: AtomicU64::new(0),
            progress: AtomicU64::new(0),
            in_flight: AtomicU64::new(0),
            epoch: Instant::now(),
            evicted: AtomicBool::new(false),
            evict: Notify::new(),
            changed: Notify::new(),
        }
    }

    /// The phase now.
    pub fn phase(&self) -> Phase {
        Phase::from_u8(self.phase.load(Relaxed))
    }

    /// When the phase now began.
    pub fn since(&self) -> Instant {
        self.epoch + Duration::from_millis(self.since_ms.load(Relaxed))
    }

    /// A count that changes whenever bytes move (not on an upgraded socket).
    pub fn progress(&self) -> u64 {
        self.progress.load(Relaxed)
    }

    fn enter(&self, phase: Phase) {
        let ms = u64::try_from(self.epoch.elapsed().as_millis()).unwrap_or(u64::MAX);
        self.since_ms.store(ms, Relaxed);
        self.phase.store(phase as u8, Relaxed);
        self.changed.notify_one();
    }

    /// Resolves at the next change of phase (at once if one happened since
    /// the last call).
    pub async fn changed(&self) {
        self.changed.notified().await;
    }

    /// `n` bytes read: the first after an answer starts the next head.
    fn read(&self, n: usize) {
        if n > 0 && self.phase() == Phase::Idle {
            self.enter(Phase::Head);
        }
        self.moved(n);
    }

    /// `n` bytes read or written: progress, unless upgraded.
    fn moved(&self, n: usize) {
        if n > 0 && self.phase() != Phase::Upgraded {
            self.progress.fetch_add(1, Relaxed);
        }
    }

    /// A request's head has been read: it is being served.
    pub fn request_started(&self) {
        self.in_flight.fetch_add(1, Relaxed);
        if self.phase() != Phase::Upgraded {
            self.enter(Phase::Busy);
        }
    }

    /// A request's answer has been written (or dropped).
    pub fn answer_done(&self) {
        let left = self.in_flight.fetch_sub(1, Relaxed).saturating_sub(1);
        if left == 0 && self.phase() == Phase::Busy {
            self.enter(Phase::Idle);
        }
    }

    /// The connection has been upgraded (a 101 answer).
    pub fn upgraded(&self) {
        self.phase.store(Phase::Upgraded as u8, Relaxed);
        self.changed.notify_one();
    }

    /// Whether nothing has been read or written yet (a new connection that
    /// has sent nothing): it may be closed at once at shutdown.
    pub fn untouched(&self) -> bool {
        self.phase() == Phase::Head && self.progress() == 0
    }

    /// Whether the connection may be closed to make room for a new one:
    /// it is between requests or has not sent a whole head.
    pub fn evictable(&self) -> bool {
        matches!(self.phase(), Phase::Idle | Phase::Head)
    }

    /// Asks the connection's watchdog to close it (if still evictable then).
    pub fn evict(&self) {
        self.evicted.store(true, Relaxed);
        self.evict.notify_one();
    }

    /// Resolves once [`Activity::evict`] has been called (and takes the
    /// request: a connection that could not be evicted then stays).
    pub async fn evicted(&self) {
        while !self.evicted.swap(false, Relaxed) {
            self.evict.notified().await;
        }
    }
}

impl Default for Activity {
    fn default() -> Self {
        Self::new()
    }
}

/// A connection's I/O, reporting to its [`Activity`]; `G` is held for as
/// long as the I/O lives (the connection's slot, upgraded or not).
pub struct Watched<I, G> {
    io: I,
    activity: std::sync::Arc<Activity>,
    /// hyper's bare answer to an unparsable request, replaced by the API's
    /// (see [`malformed`]): that answer and how much of it is written.
    replaced: Option<(Vec<u8>, usize)>,
    _guard: G,
}

impl<I, G> Watched<I, G> {
    /// `io`, reporting to `activity`, holding `guard`.
    pub fn new(io: I, activity: std::sync::Arc<Activity>, guard: G) -> Self {
        Self {
            io,
            activity,
            replaced: None,
            _guard: guard,
        }
    }
}

impl<I: AsyncWrite + Unpin, G> Watched<I, G> {
    /// Writes the API's answer instead of hyper's bare one to an unparsable
    /// request (and swallows what hyper writes after it); `None` when `bufs`
    /// is not, or does not follow, such an answer.
    fn poll_replaced(
        &mut self,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Option<Poll<io::Result<usize>>> {
        let len = bufs.iter().map(|b| b.len()).sum();
        if self.replaced.is_none() {
            let first = bufs.iter().find(|b| !b.is_empty())?;
            if self.activity.phase() != Phase::Head || !first.starts_with(b"HTTP/1.") {
                return None;
            }
            let whole: Vec<u8> = bufs.iter().flat_map(|b| b.iter().copied()).collect();
            self.replaced = Some((malformed::rewrite(&whole)?, 0));
        }
        let (ours, sent) = self.replaced.as_mut()?;
        while *sent < ours.len() {
            match Pin::new(&mut self.io).poll_write(cx, &ours[*sent..]) {
                Poll::Ready(Ok(0)) => {
                    return Some(Poll::Ready(Err(io::ErrorKind::WriteZero.into())));
                }
                Poll::Ready(Ok(n)) => {
                    *sent += n;
                    self.activity.moved(n);
                }
                Poll::Ready(Err(e)) => return Some(Poll::Ready(Err(e))),
                Poll::Pending => return Some(Poll::Pending),
            }
        }
        Some(Poll::Ready(Ok(len)))
    }
}

impl<I: AsyncRead + Unpin, G: Unpin> AsyncRead for Watched<I, G> {
    fn poll_read(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &mut ReadBuf<'_>,
    ) -> Poll<io::Result<()>> {
        let this = self.get_mut();
        let before = buf.filled().len();
        ready!(Pin::new(&mut this.io).poll_read(cx, buf))?;
        this.activity.read(buf.filled().len() - before);
        Poll::Ready(Ok(()))
    }
}

impl<I: AsyncWrite + Unpin, G: Unpin> AsyncWrite for Watched<I, G> {
    fn poll_write(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        buf: &[u8],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        if let Some(p) = this.poll_replaced(cx, &[io::IoSlice::new(buf)]) {
            return p;
        }
        let n = ready!(Pin::new(&mut this.io).poll_write(cx, buf))?;
        this.activity.moved(n);
        Poll::Ready(Ok(n))
    }

    fn poll_write_vectored(
        self: Pin<&mut Self>,
        cx: &mut Context<'_>,
        bufs: &[io::IoSlice<'_>],
    ) -> Poll<io::Result<usize>> {
        let this = self.get_mut();
        if let Some(p) = this.poll_replaced(cx, bufs) {
            return p;
        }
        let n = ready!(Pin::new(&mut this.io).poll_write_vectored(cx, bufs))?;
        this.activity.moved(n);
        Poll::Ready(Ok(n))
    }

    fn is_write_vectored(&self) -> bool {
        self.io.is_write_vectored()
    }

    fn poll_flush(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().io).poll_flush(cx)
    }

    fn poll_shutdown(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<io::Result<()>> {
        Pin::new(&mut self.get_mut().io).poll_shutdown(cx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_follow_requests_and_bytes() {
        let a = Activity::new();
        assert_eq!(a.phase(), Phase::Head, "a new connection owes a head");
        a.read(10);
        a.request_started();
        assert_eq!(a.phase(), Phase::Busy);
        let p = a.progress();
        a.moved(100);
        assert!(a.progress() > p, "bytes of a request are progress");
        a.answer_done();
        assert_eq!(a.phase(), Phase::Idle);
        assert!(a.evictable());
        a.moved(100);
        assert_eq!(
            a.phase(),
            Phase::Idle,
            "the answer written after its end: still idle"
        );
        a.read(0);
        assert_eq!(a.phase(), Phase::Idle, "no byte, no head");
        a.read(1);
        assert_eq!(a.phase(), Phase::Head, "a first byte starts a head");
        a.request_started();
        a.upgraded();
        a.answer_done();
        assert_eq!(a.phase(), Phase::Upgraded, "a 101's end leaves it upgraded");
        let p = a.progress();
        a.moved(5);
        assert_eq!(a.progress(), p, "an upgraded socket is not watched");
        assert!(!a.evictable());
    }
}

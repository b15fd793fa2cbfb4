//! The server's end of a WebSocket: the opening handshake (RFC 6455 section
//! 4.2) as an axum extractor, and the socket over the upgraded connection,
//! framed by [`crate::wire::websocket`]. A frame is read in place, answered
//! with one write of header and payload, and costs no allocation of its own:
//! at one small frame per message this is most of what the socket costs.
//!
//! A message once begun must be completed within the frame timeout (time
//! spent waiting for the peer; not time the server spends elsewhere), and
//! what the reader reserves for it must fit the server's budget for
//! unfinished messages ([`crate::service::limits::frames`]): keep-alive alone would let
//! a peer trickle one byte per ping period into a 2 MiB frame for ever.

use std::sync::Arc;
use std::time::Duration;

use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use axum::http::{HeaderMap, HeaderValue, Method, StatusCode, Version, header};
use axum::response::Response;
use futures_util::FutureExt;
use hyper::upgrade::{OnUpgrade, Upgraded};
use hyper_util::rt::TokioIo;
use tokio::io::{AsyncRead, AsyncReadExt, AsyncWrite, AsyncWriteExt};
use tokio::time::Instant;

use crate::service::error::ApiError;
use crate::service::limits::frames::{FrameBudget, Held, OverBudget};
use crate::wire::handshake::accept_key;
use crate::wire::websocket::{
    self, BINARY, CLOSE, CLOSE_POLICY, CLOSE_TOO_BIG, CLOSE_TRY_AGAIN, FrameError, Message, PING,
    Reader, Role, TEXT, close_payload,
};

/// Longest a close handshake may block on a peer that does not read.
pub const CLOSE_LIMIT: Duration = Duration::from_secs(5);

/// What a socket's reader may hold without drawing on the budget: the
/// buffers of small messages never touch the shared counter.
pub const UNCHARGED: usize = 64 << 10;

/// What one socket may read and how long it may wait.
#[derive(Clone, Debug)]
pub struct Limits {
    /// Largest message read at all.
    pub max_message: usize,
    /// A write blocked longer than this fails.
    pub write_limit: Duration,
    /// Longest wait for the rest of a message once its first byte is in;
    /// zero: no limit.
    pub frame_timeout: Duration,
    /// The bytes all sockets may hold for messages still arriving.
    pub budget: Arc<FrameBudget>,
}

#[cfg(test)]
impl Limits {
    /// Messages up to `max_message` bytes, writes up to `write_limit`, no
    /// frame timeout, an unlimited budget.
    pub fn new(max_message: usize, write_limit: Duration) -> Self {
        Self {
            max_message,
            write_limit,
            frame_timeout: Duration::ZERO,
            budget: FrameBudget::new(0),
        }
    }
}

/// A WebSocket upgrade request, checked: `GET` over HTTP/1.1 with
/// `Connection: upgrade`, `Upgrade: websocket`, version 13 and a key.
pub struct Upgrade {
    key: HeaderValue,
    on_upgrade: OnUpgrade,
}

/// Whether `name`'s comma-separated values include `token` (any case).
fn has_token(headers: &HeaderMap, name: header::HeaderName, token: &str) -> bool {
    headers
        .get_all(name)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|t| t.trim().eq_ignore_ascii_case(token))
}

fn required(what: &str) -> ApiError {
    ApiError::UpgradeRequired(format!(
        "this endpoint is a WebSocket; open it with a WebSocket client ({what})"
    ))
}

impl<S: Send + Sync> FromRequestParts<S> for Upgrade {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _: &S) -> Result<Self, ApiError> {
        if parts.version != Version::HTTP_11 {
            return Err(required("WebSocket upgrades need HTTP/1.1"));
        }
        if parts.method != Method::GET {
            return Err(required("the upgrade request must be a GET"));
        }
        if !has_token(&parts.headers, header::CONNECTION, "upgrade") {
            return Err(required("no `Connection: upgrade` header"));
        }
        if !has_token(&parts.headers, header::UPGRADE, "websocket") {
            return Err(required("no `Upgrade: websocket` header"));
        }
        let version = parts.headers.get(header::SEC_WEBSOCKET_VERSION);
        if version.is_none_or(|v| v.as_bytes().trim_ascii() != b"13") {
            return Err(required("`Sec-WebSocket-Version` must be 13"));
        }
        let key = parts
            .headers
            .get(header::SEC_WEBSOCKET_KEY)
            .cloned()
            .ok_or_else(|| required("no `Sec-WebSocket-Key` header"))?;
        let on_upgrade = parts
            .extensions
            .remove::<OnUpgrade>()
            .ok_or_else(|| required("this connection cannot be upgraded"))?;
        Ok(Self { key, on_upgrade })
    }
}

impl Upgrade {
    /// The 101 answer; once the client has it, `callback` runs with the
    /// socket, held to `limits`.
    pub fn on_upgrade<F, Fut>(self, limits: Limits, callback: F) -> Response
    where
        F: FnOnce(ServerSocket) -> Fut + Send + 'static,
        Fut: Future<Output = ()> + Send + 'static,
    {
        tokio::spawn(async move {
            match self.on_upgrade.await {
                Ok(io) => {
                    let socket = Socket::new(TokioIo::new(io), limits);
                    callback(socket).await;
                }
                Err(e) => tracing::debug!(error = %e, "WebSocket upgrade failed"),
            }
        });
        let accept = accept_key(self.key.as_bytes());
        let mut response = Response::new(axum::body::Body::empty());
        *response.status_mut() = StatusCode::SWITCHING_PROTOCOLS;
        let h = response.headers_mut();
        h.insert(header::CONNECTION, HeaderValue::from_static("upgrade"));
        h.insert(header::UPGRADE, HeaderValue::from_static("websocket"));
        if let Ok(v) = HeaderValue::from_str(&accept) {
            h.insert(header::SEC_WEBSOCKET_ACCEPT, v);
        }
        response
    }
}

/// Why a socket stopped reading.
#[derive(Debug, thiserror::Error)]
pub enum RecvError {
    /// The peer sent a frame it must not have.
    #[error("{0}")]
    Frame(#[from] FrameError),
    /// The peer did not complete a message within the frame timeout.
    #[error("the peer did not complete its message within {0:?}")]
    FrameTimeout(Duration),
    /// The message being received does not fit the budget.
    #[error(transparent)]
    OverBudget(#[from] OverBudget),
    /// The connection failed.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

impl RecvError {
    /// The close frame that ends the socket; `None` when the connection
    /// has failed (nothing can be sent).
    pub fn close_frame(&self) -> Option<(u16, &'static str)> {
        match self {
            RecvError::Frame(e) => Some((e.close_code(), "unreadable frame")),
            RecvError::FrameTimeout(_) => Some((
                CLOSE_POLICY,
                "message not completed in time (the server's --frame-timeout)",
            )),
            RecvError::OverBudget(e) if e.alone() => Some((
                CLOSE_TOO_BIG,
                "message larger than the server's room for unfinished messages",
            )),
            RecvError::OverBudget(_) => Some((
                CLOSE_TRY_AGAIN,
                "the server holds too many unfinished messages; try again later",
            )),
            RecvError::Io(_) => None,
        }
    }
}

/// How long the peer has been completing its message. Time the socket's
/// task spends away from [`Socket::recv`] (estimating, writing answers, a
/// full pipeline) does not count: the start moves on by it.
#[derive(Debug, Default)]
struct FrameClock {
    /// When the unfinished message began (moved on by the time away).
    started: Option<Instant>,
    /// When `recv` last stopped reading: it returned, or was dropped
    /// while it waited (a `select!` branch lost).
    left: Option<Instant>,
}

impl FrameClock {
    /// Back in `recv`: the time away does not count.
    fn resume(&mut self) {
        if let (Some(started), Some(left)) = (self.started, self.left.take()) {
            self.started = Some(started + left.elapsed());
        }
    }

    /// After parsing: `mid_frame`, whether bytes of a message are pending;
    /// `parse`, what the parse did (after a completed message, what follows
    /// it starts now).
    fn parsed(&mut self, mid_frame: bool, parse: Parse) {
        if !mid_frame {
            self.started = None;
        } else if parse == Parse::Completed || self.started.is_none() {
            self.started = Some(Instant::now());
        }
    }

    /// When the message must be complete, given the timeout (zero: never).
    fn deadline(&self, timeout: Duration) -> Option<Instant> {
        self.started
            .filter(|_| !timeout.is_zero())
            .map(|s| s + timeout)
    }
}

/// What one parse of the read buffer did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Parse {
    /// It completed a message.
    Completed,
    /// It needs more bytes.
    Wanting,
}

/// Notes, when dropped, that `recv` stopped reading.
struct Away<'a>(&'a mut FrameClock);

impl Drop for Away<'_> {
    fn drop(&mut self) {
        self.0.left = Some(Instant::now());
    }
}

/// A socket of an upgraded connection.
pub type ServerSocket = Socket<TokioIo<Upgraded>>;

/// The server's end of a WebSocket on `io`.
pub struct Socket<S> {
    io: S,
    reader: Reader,
    /// Frames queued or being written; `out[..sent]` are written.
    out: Vec<u8>,
    sent: usize,
    write_limit: Duration,
    frame_timeout: Duration,
    clock: FrameClock,
    /// This socket's share of the budget for unfinished messages.
    held: Held,
    heard: Instant,
}

impl<S: AsyncRead + AsyncWrite + Unpin> Socket<S> {
    /// A socket on `io` held to `limits`.
    pub fn new(io: S, limits: Limits) -> Self {
        Self {
            io,
            reader: Reader::new(Role::Server, limits.max_message, &[]),
            out: Vec::with_capacity(4096),
            sent: 0,
            write_limit: limits.write_limit,
            frame_timeout: limits.frame_timeout,
            clock: FrameClock::default(),
            held: Held::new(limits.budget),
            heard: Instant::now(),
        }
    }

    /// When the peer last sent anything (pongs included).
    pub fn heard(&self) -> Instant {
        self.heard
    }

    /// The next message; `None` once the peer has gone. Pings are answered
    /// before the next read. Cancel-safe.
    pub async fn recv(&mut self) -> Result<Option<Message<'_>>, RecvError> {
        self.clock.resume();
        loop {
            if self.reader.advance()? {
                self.clock.parsed(self.reader.mid_frame(), Parse::Completed);
                self.clock.left = Some(Instant::now());
                return Ok(Some(self.reader.message()));
            }
            self.clock.parsed(self.reader.mid_frame(), Parse::Wanting);
            self.hold()?;
            let pending = self.sent < self.out.len() || !self.reader.replies.is_empty();
            if pending && !self.reader.closing && !self.write().await {
                return Err(std::io::Error::from(std::io::ErrorKind::TimedOut).into());
            }
            let timeout = self.frame_timeout;
            let deadline = self.clock.deadline(timeout);
            let n = {
                let _away = Away(&mut self.clock);
                let read = self.io.read(self.reader.spare());
                match deadline {
                    None => read.await?,
                    Some(at) => tokio::time::timeout_at(at, read)
                        .await
                        .map_err(|_| RecvError::FrameTimeout(timeout))??,
                }
            };
            // Still reading: no time away.
            self.clock.left = None;
            if n == 0 {
                return Ok(None);
            }
            self.reader.filled(n);
            self.heard = Instant::now();
        }
    }

    /// Resizes this socket's share of the budget to what the reader will
    /// hold once it reads on (before it reserves the room).
    fn hold(&mut self) -> Result<(), OverBudget> {
        let holding = self.reader.holding();
        let share = if holding > UNCHARGED { holding } else { 0 };
        if share != self.held.bytes() {
            self.held.resize(share)?;
        }
        Ok(())
    }

    /// Queues a text message for the next [`Socket::flush`]: several
    /// messages then go out in one write.
    pub fn queue_text(&mut self, text: &str) {
        self.queue(TEXT, text.as_bytes());
    }

    /// Queues a binary message for the next [`Socket::flush`].
    pub fn queue_binary(&mut self, data: &[u8]) {
        self.queue(BINARY, data);
    }

    /// Writes what is queued; false if the peer is gone or not reading.
    pub async fn flush(&mut self) -> bool {
        self.write().await
    }

    /// Sends a ping.
    pub async fn ping(&mut self) -> bool {
        self.send(PING, &[]).await
    }

    async fn send(&mut self, opcode: u8, payload: &[u8]) -> bool {
        self.queue(opcode, payload);
        self.write().await
    }

    /// Queues a frame behind the control replies already due: a pong
    /// answers a ping read before the message this frame may answer, so it
    /// goes first (Autobahn cases 5.6-5.8, 5.19, 5.20: a ping between the
    /// fragments of a message is answered before the message is).
    fn queue(&mut self, opcode: u8, payload: &[u8]) {
        if !self.reader.closing {
            self.out.append(&mut self.reader.replies);
        }
        websocket::encode(opcode, payload, Role::Server, &mut self.out);
    }

    /// Writes the queued frames, then the control replies (held back once
    /// closing: the close echo goes last, in [`Socket::close`]); false if
    /// the peer is gone or has not read for the write limit.
    async fn write(&mut self) -> bool {
        if !self.reader.closing {
            self.out.append(&mut self.reader.replies);
        }
        let limit = self.write_limit;
        let mut write = std::pin::pin!(self.write_out());
        // Most writes complete at once: no timer is armed for them.
        match (&mut write).now_or_never() {
            Some(done) => done.is_ok(),
            None => matches!(tokio::time::timeout(limit, write).await, Ok(Ok(()))),
        }
    }

    /// Writes `out` from where the last write stopped. Cancel-safe: what
    /// was written is recorded after each write call, so a dropped call
    /// (its `select!` branch lost) leaves the rest for the next.
    async fn write_out(&mut self) -> std::io::Result<()> {
        while self.sent < self.out.len() {
            let n = self.io.write(&self.out[self.sent..]).await?;
            if n == 0 {
                return Err(std::io::ErrorKind::WriteZero.into());
            }
            self.sent += n;
        }
        self.out.clear();
        self.sent = 0;
        Ok(())
    }

    /// Sends a close frame (unless one was sent) and ends the connection;
    /// given up after [`CLOSE_LIMIT`] if the peer does not read or answer.
    /// A close the peer sent first was echoed by the reader: this sends that
    /// echo. Closing first, it then waits for the peer's close (RFC 6455
    /// section 7.1.1), dropping what else comes: closing the socket with
    /// bytes unread would reset the connection, and a reset destroys, at the
    /// peer, the answers and the close frame it has not read yet. A peer
    /// whose own close was malformed (the reader refused it) has closed
    /// already: nothing is awaited, the connection ends at once (section
    /// 7.1.1: the server closes the TCP connection first).
    pub async fn close(mut self, code: u16, reason: &str) {
        let _ = tokio::time::timeout(CLOSE_LIMIT, async {
            let echo = self.reader.closing;
            if echo {
                self.out.append(&mut self.reader.replies);
            } else {
                self.reader.closing = true;
                websocket::encode(
                    CLOSE,
                    &close_payload(code, reason),
                    Role::Server,
                    &mut self.out,
                );
            }
            if !self.write().await {
                return;
            }
            if !echo && !self.reader.peer_closed {
                self.peer_close().await;
            }
            let _ = self.io.shutdown().await;
        })
        .await;
    }

    /// Reads, and drops, what the peer sends until its close frame or the
    /// end of the stream.
    async fn peer_close(&mut self) {
        while let Ok(Some(m)) = self.recv().await {
            if matches!(m, Message::Close(_)) {
                return;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::websocket::{CLOSE_AWAY, PONG};
    use tokio::io::{DuplexStream, duplex};

    const KEY: [u8; 4] = [1, 2, 3, 4];

    fn client_frame(opcode: u8, payload: &[u8]) -> Vec<u8> {
        let mut f = Vec::new();
        websocket::encode(opcode, payload, Role::Client { key: KEY }, &mut f);
        f
    }

    fn pair(max: usize) -> (Socket<DuplexStream>, DuplexStream, Reader) {
        let (a, b) = duplex(1 << 16);
        let client = Reader::new(Role::Client { key: KEY }, 1 << 20, &[]);
        (
            Socket::new(a, Limits::new(max, Duration::from_secs(5))),
            b,
            client,
        )
    }

    /// Reads from `io` until `client` has a text message.
    async fn client_text(io: &mut DuplexStream, client: &mut Reader) -> String {
        loop {
            if let Some(m) = client.next_message().unwrap() {
                let Message::Text(t) = m else { panic!("{m:?}") };
                return String::from_utf8(t.to_vec()).unwrap();
            }
            let n = io.read(client.spare()).await.unwrap();
            assert!(n > 0, "server hung up");
            client.filled(n);
        }
    }

    #[tokio::test]
    async fn messages_are_read_pings_answered_and_answers_framed() {
        let (mut s, mut peer, mut client) = pair(1 << 20);
        let mut wire = client_frame(PING, b"p");
        wire.extend(client_frame(TEXT, b"{\"t\":1}"));
        peer.write_all(&wire).await.unwrap();
        assert_eq!(s.recv().await.unwrap(), Some(Message::Text(b"{\"t\":1}")));
        s.queue_text("{\"t\":1,\"rho\":2}");
        assert!(s.flush().await);
        // The pong, then the answer, in the same write: the ping came first.
        let answer = "{\"t\":1,\"rho\":2}";
        let mut raw = vec![0u8; 3 + 2 + answer.len()];
        peer.read_exact(&mut raw).await.unwrap();
        assert_eq!(&raw[..3], &[0x80 | PONG, 1, b'p']);
        client.push(&raw[3..]);
        assert_eq!(
            client.next_message().unwrap(),
            Some(Message::Text(answer.as_bytes()))
        );
        s.queue_text("second");
        assert!(s.flush().await);
        assert_eq!(client_text(&mut peer, &mut client).await, "second");
        assert!(s.ping().await);
        peer.write_all(&client_frame(websocket::PONG, b""))
            .await
            .unwrap();
        drop(peer);
        assert_eq!(s.recv().await.unwrap(), None, "the peer went away");
    }

    #[tokio::test]
    async fn a_bad_frame_is_an_error_with_its_close_code() {
        let (mut s, mut peer, _) = pair(8);
        peer.write_all(&client_frame(TEXT, b"123456789"))
            .await
            .unwrap();
        match s.recv().await {
            Err(RecvError::Frame(e)) => assert_eq!(e.close_code(), websocket::CLOSE_TOO_BIG),
            other => panic!("{other:?}"),
        }
        let (mut s, mut peer, _) = pair(8);
        let mut unmasked = Vec::new();
        websocket::encode(TEXT, b"x", Role::Server, &mut unmasked);
        peer.write_all(&unmasked).await.unwrap();
        assert!(matches!(
            s.recv().await,
            Err(RecvError::Frame(FrameError::Masking(_)))
        ));
    }

    #[tokio::test]
    async fn close_sends_code_and_reason_then_ends_the_stream() {
        let (s, mut peer, mut client) = pair(1 << 20);
        // The peer is still sending when the server closes, then answers.
        peer.write_all(&client_frame(TEXT, b"late")).await.unwrap();
        let closing = tokio::spawn(s.close(CLOSE_AWAY, "server shutting down"));
        let mut head = [0u8; 24];
        peer.read_exact(&mut head).await.unwrap();
        assert_eq!(&head[4..], b"server shutting down");
        client.push(&head);
        assert_eq!(
            client.next_message().unwrap(),
            Some(Message::Close(Some(CLOSE_AWAY)))
        );
        assert!(!closing.is_finished(), "waits for the peer's close");
        peer.write_all(&client_frame(TEXT, b"later")).await.unwrap();
        let reply = close_payload(CLOSE_AWAY, "");
        peer.write_all(&client_frame(CLOSE, &reply)).await.unwrap();
        tokio::time::timeout(Duration::from_secs(5), closing)
            .await
            .expect("closed once the peer answered")
            .unwrap();
        let mut rest = Vec::new();
        peer.read_to_end(&mut rest).await.unwrap();
        assert!(rest.is_empty(), "nothing after the close frame: {rest:?}");
    }

    #[tokio::test(start_paused = true)]
    async fn a_peer_that_never_answers_the_close_is_given_up_on() {
        let (s, _peer, _) = pair(1 << 20);
        let t0 = Instant::now();
        s.close(CLOSE_AWAY, "").await;
        assert!(t0.elapsed() >= CLOSE_LIMIT);
    }

    #[tokio::test]
    async fn a_close_from_the_peer_is_echoed_once() {
        let (mut s, mut peer, mut client) = pair(1 << 20);
        let payload = close_payload(1000, "done");
        peer.write_all(&client_frame(CLOSE, &payload))
            .await
            .unwrap();
        assert_eq!(s.recv().await.unwrap(), Some(Message::Close(Some(1000))));
        s.close(CLOSE_AWAY, "ignored: the echo is sent").await;
        let mut raw = Vec::new();
        peer.read_to_end(&mut raw).await.unwrap();
        client.push(&raw);
        assert_eq!(
            client.next_message().unwrap(),
            Some(Message::Close(Some(1000)))
        );
        assert_eq!(client.next_message().unwrap(), None, "one close frame only");
    }

    /// RFC 6455 section 7.1.1: a peer whose close frame was refused (a code
    /// no endpoint may send, a 1-byte payload, a reason not UTF-8) has sent
    /// its close already; the server's close then ends the connection at
    /// once, instead of awaiting a second close for up to CLOSE_LIMIT
    /// (Autobahn cases 7.3.2, 7.5.1 and 7.9.*: "It is preferred that the
    /// server close the TCP connection").
    #[tokio::test]
    async fn after_a_malformed_close_the_server_closes_without_waiting() {
        let mut bad_reason = close_payload(1000, "");
        bad_reason.extend([b'b', 0xff]);
        for (payload, code) in [
            (close_payload(999, "bye"), websocket::CLOSE_PROTOCOL),
            (vec![3], websocket::CLOSE_PROTOCOL),
            (bad_reason, websocket::CLOSE_INVALID_DATA),
        ] {
            let (mut s, mut peer, mut client) = pair(1 << 20);
            peer.write_all(&client_frame(CLOSE, &payload))
                .await
                .unwrap();
            let e = s.recv().await.unwrap_err();
            let (sent, reason) = e.close_frame().unwrap();
            assert_eq!(sent, code, "{e}");
            // The peer keeps its end open and sends nothing more.
            tokio::time::timeout(CLOSE_LIMIT / 5, s.close(sent, reason))
                .await
                .expect("closed at once, no second close awaited");
            let mut raw = Vec::new();
            peer.read_to_end(&mut raw).await.unwrap();
            client.push(&raw);
            assert_eq!(
                client.next_message().unwrap(),
                Some(Message::Close(Some(code)))
            );
            assert_eq!(client.next_message().unwrap(), None, "one close frame only");
        }
    }

    /// A ping between the fragments of a message is answered before the
    /// message is (RFC 6455 section 5.5.2: as soon as is practical; Autobahn
    /// cases 5.6-5.8, 5.19, 5.20 expect the pong first).
    #[tokio::test]
    async fn a_ping_inside_a_fragmented_message_is_answered_before_it() {
        let (mut s, mut peer, mut client) = pair(1 << 20);
        let mut wire = client_frame(TEXT, b"frag1");
        wire[0] &= 0x7F; // not the last fragment
        wire.extend(client_frame(PING, b"inside"));
        wire.extend(client_frame(websocket::CONTINUATION, b"frag2"));
        peer.write_all(&wire).await.unwrap();
        assert_eq!(s.recv().await.unwrap(), Some(Message::Text(b"frag1frag2")));
        s.queue_text("answer");
        assert!(s.flush().await);
        let mut raw = vec![0u8; 2 + 6 + 2 + 6];
        peer.read_exact(&mut raw).await.unwrap();
        assert_eq!(&raw[..8], b"\x8a\x06inside", "the pong first");
        client.push(&raw[8..]);
        assert_eq!(
            client.next_message().unwrap(),
            Some(Message::Text(b"answer"))
        );
    }

    /// The first `n` bytes of a masked binary frame of `len` bytes.
    fn frame_start(len: usize, n: usize) -> Vec<u8> {
        let mut f = client_frame(websocket::BINARY, &vec![7; len]);
        f.truncate(n);
        f
    }

    fn limited(
        frame_timeout: Duration,
        budget: &Arc<FrameBudget>,
    ) -> (Socket<DuplexStream>, DuplexStream) {
        let (a, b) = duplex(1 << 16);
        let limits = Limits {
            frame_timeout,
            budget: budget.clone(),
            ..Limits::new(1 << 20, Duration::from_secs(5))
        };
        (Socket::new(a, limits), b)
    }

    #[tokio::test]
    async fn a_message_not_completed_in_time_fails_but_time_away_does_not_count() {
        let limit = Duration::from_secs(1);
        let (mut s, mut peer) = limited(limit, &FrameBudget::new(0));
        // Whole messages, however slowly they come, are not timed.
        tokio::time::sleep(limit * 2).await;
        peer.write_all(&client_frame(TEXT, b"{}")).await.unwrap();
        assert_eq!(s.recv().await.unwrap(), Some(Message::Text(b"{}")));
        // Begun and never completed: closed with 1008 after the limit.
        let wire = client_frame(TEXT, &[b' '; 1000]);
        peer.write_all(&wire[..10]).await.unwrap();
        let started = Instant::now();
        let e = s.recv().await.unwrap_err();
        assert!(matches!(e, RecvError::FrameTimeout(d) if d == limit), "{e}");
        assert_eq!(e.close_frame().map(|c| c.0), Some(CLOSE_POLICY));
        let took = started.elapsed();
        // At the limit; a generous margin after it for a busy machine.
        assert!(took >= limit && took < limit * 10, "{took:?}");

        // Time the socket's task spends away from recv does not count.
        let (mut s, mut peer) = limited(limit, &FrameBudget::new(0));
        peer.write_all(&wire[..10]).await.unwrap();
        let waited = tokio::time::timeout(limit / 5, s.recv()).await;
        assert!(waited.is_err(), "still waiting for the rest");
        tokio::time::sleep(limit * 2).await;
        peer.write_all(&wire[10..500]).await.unwrap();
        let waited = tokio::time::timeout(limit / 5, s.recv()).await;
        assert!(waited.is_err(), "still waiting for the rest");
        peer.write_all(&wire[500..]).await.unwrap();
        assert!(matches!(s.recv().await.unwrap(), Some(Message::Text(t)) if t.len() == 1000));
    }

    #[tokio::test]
    async fn an_unfinished_message_must_fit_the_budget_shared_by_all_sockets() {
        let budget = FrameBudget::new(200 << 10);
        let (mut a, mut peer_a) = limited(Duration::ZERO, &budget);
        let (mut b, mut peer_b) = limited(Duration::ZERO, &budget);
        let (mut c, mut peer_c) = limited(Duration::ZERO, &budget);
        let (mut d, mut peer_d) = limited(Duration::ZERO, &budget);
        // Small frames never draw on it.
        peer_d.write_all(&frame_start(1000, 20)).await.unwrap();
        let _ = tokio::time::timeout(Duration::from_millis(50), d.recv()).await;
        assert_eq!(budget.used(), 0);
        // 120 KiB: held from the budget once its header is in.
        peer_a.write_all(&frame_start(120 << 10, 20)).await.unwrap();
        let _ = tokio::time::timeout(Duration::from_millis(50), a.recv()).await;
        let held = budget.used();
        assert!(held > 120 << 10, "{held}");
        // Another 120 KiB does not fit beside it: try again later (1013).
        peer_b.write_all(&frame_start(120 << 10, 20)).await.unwrap();
        let e = b.recv().await.unwrap_err();
        assert_eq!(e.close_frame().map(|c| c.0), Some(CLOSE_TRY_AGAIN), "{e}");
        assert_eq!(budget.used(), held, "a refusal holds nothing");
        // 300 KiB never fits: too big (1009).
        peer_c.write_all(&frame_start(300 << 10, 20)).await.unwrap();
        let e = c.recv().await.unwrap_err();
        assert_eq!(e.close_frame().map(|c| c.0), Some(CLOSE_TOO_BIG), "{e}");
        // The message completed and the next read given back its share.
        let rest = client_frame(websocket::BINARY, &vec![7; 120 << 10]);
        let (written, m) = tokio::join!(peer_a.write_all(&rest[20..]), a.recv());
        written.unwrap();
        assert!(matches!(m.unwrap(), Some(Message::Binary(m)) if m.len() == 120 << 10));
        peer_a.write_all(&client_frame(TEXT, b"{}")).await.unwrap();
        assert_eq!(a.recv().await.unwrap(), Some(Message::Text(b"{}")));
        let _ = tokio::time::timeout(Duration::from_millis(50), a.recv()).await;
        assert_eq!(budget.used(), 0);
        // A socket dropped mid-message gives its share back.
        let (mut b, mut peer_b) = limited(Duration::ZERO, &budget);
        peer_b.write_all(&frame_start(120 << 10, 20)).await.unwrap();
        let _ = tokio::time::timeout(Duration::from_millis(50), b.recv()).await;
        assert!(budget.used() > 0);
        drop(b);
        assert_eq!(budget.used(), 0);
    }

    #[tokio::test]
    async fn a_write_the_peer_never_reads_fails_after_the_limit() {
        let (a, _peer) = duplex(1024);
        let mut s = Socket::new(a, Limits::new(1 << 20, Duration::from_millis(50)));
        let big = "x".repeat(4096);
        s.queue_text(&big);
        assert!(!s.flush().await);
    }
}

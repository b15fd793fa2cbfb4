//! The server's end of a WebSocket: the opening handshake (RFC 6455 section
//! 4.2) as an axum extractor, and the socket over the upgraded connection,
//! framed by [`crate::wire::websocket`]. A frame is read in place, answered
//! with one write of header and payload, and costs no allocation of its own:
//! at one small frame per message this is most of what the socket costs.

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
use tokio_tungstenite::tungstenite::handshake::derive_accept_key;

use super::error::ApiError;
use crate::wire::websocket::{
    self, CLOSE, FrameError, Message, PING, Reader, Role, TEXT, close_payload,
};

/// Longest a close handshake may block on a peer that does not read.
pub const CLOSE_LIMIT: Duration = Duration::from_secs(5);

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
    /// socket (messages up to `max_message` bytes; a write blocked longer
    /// than `write_limit` fails).
    pub fn on_upgrade<F, Fut>(
        self,
        max_message: usize,
        write_limit: Duration,
        callback: F,
    ) -> Response
    where
        F: FnOnce(ServerSocket) -> Fut + Send + 'static,
        Fut: Future<Output = ()> + Send + 'static,
    {
        tokio::spawn(async move {
            match self.on_upgrade.await {
                Ok(io) => {
                    let socket = Socket::new(TokioIo::new(io), max_message, write_limit);
                    callback(socket).await;
                }
                Err(e) => tracing::debug!(error = %e, "WebSocket upgrade failed"),
            }
        });
        let accept = derive_accept_key(self.key.as_bytes());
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
    /// The connection failed.
    #[error("{0}")]
    Io(#[from] std::io::Error),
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
    heard: Instant,
}

impl<S: AsyncRead + AsyncWrite + Unpin> Socket<S> {
    /// A socket on `io` reading messages up to `max_message` bytes, whose
    /// writes fail when blocked longer than `write_limit`.
    pub fn new(io: S, max_message: usize, write_limit: Duration) -> Self {
        Self {
            io,
            reader: Reader::new(Role::Server, max_message, &[]),
            out: Vec::with_capacity(4096),
            sent: 0,
            write_limit,
            heard: Instant::now(),
        }
    }

    /// When the peer last sent anything (pongs included).
    pub fn heard(&self) -> Instant {
        self.heard
    }

    /// The next message; `None` once the peer has gone. Pings are answered
    /// before the next read.
    pub async fn recv(&mut self) -> Result<Option<Message<'_>>, RecvError> {
        loop {
            if self.reader.advance()? {
                return Ok(Some(self.reader.message()));
            }
            let pending = self.sent < self.out.len() || !self.reader.replies.is_empty();
            if pending && !self.reader.closing && !self.write().await {
                return Err(std::io::Error::from(std::io::ErrorKind::TimedOut).into());
            }
            let n = self.io.read(self.reader.spare()).await?;
            if n == 0 {
                return Ok(None);
            }
            self.reader.filled(n);
            self.heard = Instant::now();
        }
    }

    /// Sends a text message; false if the peer is gone or not reading.
    pub async fn send_text(&mut self, text: &str) -> bool {
        self.send(TEXT, text.as_bytes()).await
    }

    /// Queues a text message for the next [`Socket::flush`]: several
    /// messages then go out in one write.
    pub fn queue_text(&mut self, text: &str) {
        websocket::encode(TEXT, text.as_bytes(), Role::Server, &mut self.out);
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
        websocket::encode(opcode, payload, Role::Server, &mut self.out);
        self.write().await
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
    /// peer, the answers and the close frame it has not read yet.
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
            if !echo {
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
        (Socket::new(a, max, Duration::from_secs(5)), b, client)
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
        assert!(s.send_text("{\"t\":1,\"rho\":2}").await);
        // The answer, and the pong in the same write.
        let answer = "{\"t\":1,\"rho\":2}";
        let mut raw = vec![0u8; 2 + answer.len() + 3];
        peer.read_exact(&mut raw).await.unwrap();
        assert_eq!(&raw[2 + answer.len()..], &[0x80 | PONG, 1, b'p']);
        client.push(&raw);
        assert_eq!(
            client.next_message().unwrap(),
            Some(Message::Text(answer.as_bytes()))
        );
        assert!(s.send_text("second").await);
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

    #[tokio::test]
    async fn a_write_the_peer_never_reads_fails_after_the_limit() {
        let (a, _peer) = duplex(1024);
        let mut s = Socket::new(a, 1 << 20, Duration::from_millis(50));
        let big = "x".repeat(4096);
        assert!(!s.send_text(&big).await);
    }
}

//! What both WebSocket roles share: upgrade errors, error frames, close
//! frames and the ping/pong keep-alive.

use std::time::Duration;

use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocketUpgrade};
use axum::http::{HeaderMap, Uri, header};
use futures_util::{FutureExt, SinkExt};
use tokio::time::{Instant, Interval, MissedTickBehavior};

use super::end::End;
use super::error::ApiError;
use super::metrics::Metrics;
use super::session::Session;
use super::state::App;

/// What frames are sent on: a whole socket (the producer's: one task reads
/// and writes it, no lock between halves) or its sending half.
pub trait Sink: futures_util::Sink<Message, Error = axum::Error> + Unpin {}

impl<S: futures_util::Sink<Message, Error = axum::Error> + Unpin> Sink for S {}

/// Close code: normal closure (the session was deleted).
pub const CLOSE_NORMAL: u16 = 1000;
/// Close code: going away (server shutdown, keep-alive timeout).
pub const CLOSE_AWAY: u16 = 1001;
/// Close code: protocol error.
pub const CLOSE_PROTOCOL: u16 = 1002;
/// Close code: invalid frame payload data (a text frame that is not UTF-8).
pub const CLOSE_INVALID_DATA: u16 = 1007;
/// Close code: message too big.
pub const CLOSE_TOO_BIG: u16 = 1009;

/// The upgrade, or `upgrade_required` for a plain HTTP request.
pub fn upgrade(
    ws: Result<WebSocketUpgrade, WebSocketUpgradeRejection>,
) -> Result<WebSocketUpgrade, ApiError> {
    ws.map_err(|r| {
        ApiError::UpgradeRequired(format!(
            "this endpoint is a WebSocket; open it with a WebSocket client ({r})"
        ))
    })
}

/// Whether a request asks for a WebSocket upgrade (`Upgrade: websocket`).
pub fn is_upgrade(headers: &HeaderMap) -> bool {
    headers
        .get_all(header::UPGRADE)
        .iter()
        .filter_map(|v| v.to_str().ok())
        .flat_map(|v| v.split(','))
        .any(|p| p.trim().eq_ignore_ascii_case("websocket"))
}

/// `host[:port]` with the port made explicit (`default` when absent), lower case.
fn with_port(authority: &str, default: u16) -> String {
    let a = authority.trim().trim_end_matches('/').to_ascii_lowercase();
    // An IPv6 literal's port comes after its closing bracket.
    let after_host = a.rfind(']').map_or(a.as_str(), |i| &a[i..]);
    if after_host.contains(':') {
        a
    } else {
        format!("{a}:{default}")
    }
}

/// Guards against cross-site WebSocket hijacking: browsers send `Origin` on
/// a WebSocket upgrade and CORS does not apply to WebSockets, so a page of
/// any site could otherwise open one with the user's network position. An
/// upgrade whose `Origin` is present and is neither the server's own (the
/// same host:port as its `Host` header) nor one of `allowed` (the
/// `--cors-origin` list; `*` allows any) is refused with 403 `forbidden`. No
/// `Origin` (curl, Python, tungstenite: not a browser) is allowed.
pub fn check_origin(headers: &HeaderMap, uri: &Uri, allowed: &[String]) -> Result<(), ApiError> {
    let Some(origin) = headers.get(header::ORIGIN) else {
        return Ok(());
    };
    let origin = String::from_utf8_lossy(origin.as_bytes())
        .trim()
        .to_string();
    let normal = origin.trim_end_matches('/').to_ascii_lowercase();
    if allowed.iter().any(|a| {
        let a = a.trim();
        a == "*" || a.trim_end_matches('/').eq_ignore_ascii_case(&normal)
    }) {
        return Ok(());
    }
    let host = headers
        .get(header::HOST)
        .and_then(|h| h.to_str().ok())
        .map(str::to_string)
        .or_else(|| uri.authority().map(|a| a.to_string()));
    let own = normal
        .strip_prefix("http://")
        .map(|rest| (rest, 80))
        .or_else(|| normal.strip_prefix("https://").map(|rest| (rest, 443)));
    if let (Some(host), Some((rest, port))) = (&host, own)
        && !rest.is_empty()
        && with_port(rest, port) == with_port(host, port)
    {
        return Ok(());
    }
    Err(ApiError::Forbidden(format!(
        "WebSocket upgrade refused: origin {origin:?} is neither this server's own ({}) \
         nor allowed by --cors-origin",
        host.as_deref().unwrap_or("no Host header")
    )))
}

/// An error frame, counted in the metrics.
pub fn error_frame(metrics: &Metrics, e: &ApiError) -> Utf8Bytes {
    metrics.error(e.code());
    e.body().into()
}

/// Longest a close handshake may block on a peer that does not read.
pub const CLOSE_LIMIT: Duration = Duration::from_secs(5);

/// Sends a close frame and closes the sink (errors ignored: the peer may be
/// gone; given up after [`CLOSE_LIMIT`] if it does not read).
pub async fn close(sink: &mut impl Sink, code: u16, reason: &'static str) {
    let frame = CloseFrame {
        code,
        reason: Utf8Bytes::from_static(reason),
    };
    let _ = tokio::time::timeout(CLOSE_LIMIT, async {
        let _ = sink.send(Message::Close(Some(frame))).await;
        let _ = sink.close().await;
    })
    .await;
}

/// The close code for a read error: too big, not UTF-8, or a protocol error.
pub fn close_code_for(e: &axum::Error) -> u16 {
    let s = e.to_string().to_ascii_lowercase();
    if s.contains("too long") || s.contains("too big") || s.contains("size") {
        CLOSE_TOO_BIG
    } else if s.contains("utf-8") || s.contains("utf8") {
        CLOSE_INVALID_DATA
    } else {
        CLOSE_PROTOCOL
    }
}

/// How long one write may stay blocked (the peer's receive window is full)
/// before the peer is dropped as not reading: three keep-alive periods. Until
/// then a socket's task cannot see its session's deletion or the shutdown.
pub fn write_limit(ping_interval: Duration) -> Duration {
    ping_interval
        .clamp(Duration::from_millis(10), Duration::from_secs(86_400))
        .saturating_mul(3)
}

/// Sends `msg` unless the write blocks longer than `limit`; false if the
/// peer is gone or not reading.
pub async fn send_within(sink: &mut impl Sink, msg: Message, limit: Duration) -> bool {
    let mut send = std::pin::pin!(sink.send(msg));
    // Most writes complete at once: no timer is armed for them (a timer per
    // frame costs more than the rest of the write).
    if let Some(done) = (&mut send).now_or_never() {
        return done.is_ok();
    }
    matches!(tokio::time::timeout(limit, send).await, Ok(Ok(())))
}

/// Pings every period; a peer silent for three periods is dropped.
pub struct KeepAlive {
    interval: Interval,
    period: Duration,
    last_seen: Instant,
}

impl KeepAlive {
    /// Starts the clock now.
    pub fn new(period: Duration) -> Self {
        let period = period.clamp(Duration::from_millis(10), Duration::from_secs(86_400));
        let mut interval = tokio::time::interval_at(Instant::now() + period, period);
        interval.set_missed_tick_behavior(MissedTickBehavior::Delay);
        Self {
            interval,
            period,
            last_seen: Instant::now(),
        }
    }

    /// Waits for the next ping time.
    pub async fn tick(&mut self) {
        self.interval.tick().await;
    }

    /// The peer sent something.
    pub fn seen(&mut self) {
        self.last_seen = Instant::now();
    }

    /// Whether the peer has been silent too long.
    pub fn expired(&self) -> bool {
        self.last_seen.elapsed() > self.period.saturating_mul(3)
    }
}

impl End {
    /// Sends the close frame that says so.
    pub async fn close(self, sink: &mut impl Sink) {
        match self {
            End::Deleted => close(sink, CLOSE_NORMAL, "session deleted").await,
            End::Stopping => close(sink, CLOSE_AWAY, "server shutting down").await,
        }
    }
}

/// Resolves when the session is deleted or the server stops, at once if
/// either has happened already. Made once per socket and polled by its loop:
/// both sockets' roles end the same way. Shutdown reaches the socket through
/// its session ([`Session::stop`]); the flag covers a socket opened after.
pub async fn session_end(app: &App, session: &Session) -> End {
    // Waiting first, then the flag: a stop between the two reaches the waiter.
    let ended = session.ended();
    if app.shutting_down() {
        return End::Stopping;
    }
    ended.await
}

/// Bytes read from a socket at a time. tungstenite zero-fills its whole read
/// buffer before every read (128 KiB by default, most of a small frame's cost),
/// so it is kept small; large frames just take several reads.
pub const READ_BUFFER: usize = 8 << 10;

/// Largest frame read at all: frames between the configured limit and this
/// get an error frame; larger ones close the socket.
pub fn hard_frame_limit(max_frame_bytes: usize) -> usize {
    max_frame_bytes.saturating_mul(2).max(64 << 10)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(origin: Option<&str>, host: &str, allowed: &[&str]) -> bool {
        let mut h = HeaderMap::new();
        h.insert(header::HOST, host.parse().unwrap());
        if let Some(o) = origin {
            h.insert(header::ORIGIN, o.parse().unwrap());
        }
        let allowed: Vec<String> = allowed.iter().map(|s| s.to_string()).collect();
        check_origin(&h, &"/x".parse().unwrap(), &allowed).is_ok()
    }

    #[test]
    fn origin_check() {
        assert!(check(None, "127.0.0.1:8080", &[]));
        assert!(check(Some("http://127.0.0.1:8080"), "127.0.0.1:8080", &[]));
        assert!(check(Some("HTTP://Example.org"), "example.org:80", &[]));
        assert!(check(Some("https://example.org"), "example.org", &[]));
        assert!(check(Some("http://[::1]:9"), "[::1]:9", &[]));
        assert!(!check(Some("http://[::1]:8"), "[::1]:9", &[]));
        assert!(!check(Some("http://evil.example"), "127.0.0.1:8080", &[]));
        assert!(!check(Some("http://127.0.0.1:8081"), "127.0.0.1:8080", &[]));
        assert!(!check(Some("https://example.org"), "example.org:80", &[]));
        assert!(!check(Some("null"), "127.0.0.1:8080", &[]));
        assert!(!check(Some("http://"), "127.0.0.1:8080", &[]));
        let dash = ["http://dash.example:3000"];
        assert!(check(
            Some("http://dash.example:3000"),
            "127.0.0.1:8080",
            &dash
        ));
        assert!(check(
            Some("http://dash.example:3000/"),
            "127.0.0.1:8080",
            &dash
        ));
        assert!(!check(
            Some("http://dash.example:3001"),
            "127.0.0.1:8080",
            &dash
        ));
        assert!(check(Some("null"), "127.0.0.1:8080", &["*"]));
        let mut h = HeaderMap::new();
        h.insert(header::ORIGIN, "http://evil.example".parse().unwrap());
        h.insert(header::UPGRADE, "WebSocket".parse().unwrap());
        assert!(is_upgrade(&h));
        let e = check_origin(&h, &"/x".parse().unwrap(), &[]).unwrap_err();
        assert!(e.to_string().contains("http://evil.example"), "{e}");
    }
}

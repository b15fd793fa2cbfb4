//! What both WebSocket roles share: upgrade errors, error frames, close
//! frames and the ping/pong keep-alive.

use std::time::Duration;

use axum::extract::ws::rejection::WebSocketUpgradeRejection;
use axum::extract::ws::{CloseFrame, Message, Utf8Bytes, WebSocket, WebSocketUpgrade};
use futures_util::stream::SplitSink;
use futures_util::{FutureExt, SinkExt};
use tokio::time::{Instant, Interval, MissedTickBehavior};

use super::error::ApiError;
use super::metrics::Metrics;

/// The sending half of a socket.
pub type Sink = SplitSink<WebSocket, Message>;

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

/// An error frame, counted in the metrics.
pub fn error_frame(metrics: &Metrics, e: &ApiError) -> Utf8Bytes {
    metrics.error(e.code());
    e.body().into()
}

/// Longest a close handshake may block on a peer that does not read.
pub const CLOSE_LIMIT: Duration = Duration::from_secs(5);

/// Sends a close frame and closes the sink (errors ignored: the peer may be
/// gone; given up after [`CLOSE_LIMIT`] if it does not read).
pub async fn close(sink: &mut Sink, code: u16, reason: &'static str) {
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
pub async fn send_within(sink: &mut Sink, msg: Message, limit: Duration) -> bool {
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

/// Bytes read from a socket at a time. tungstenite zero-fills its whole read
/// buffer before every read (128 KiB by default, most of a small frame's cost),
/// so it is kept small; large frames just take several reads.
pub const READ_BUFFER: usize = 8 << 10;

/// Largest frame read at all: frames between the configured limit and this
/// get an error frame; larger ones close the socket.
pub fn hard_frame_limit(max_frame_bytes: usize) -> usize {
    max_frame_bytes.saturating_mul(2).max(64 << 10)
}

//! What both WebSocket roles share: the origin check, error frames, the
//! ping/pong keep-alive and the end of a session's sockets; the sockets'
//! [`limits`] and their places on a session ([`slots`]); what they send, in
//! which fields and encoding ([`render`]). [`socket`]: the
//! server's own WebSocket framing on a connection; [`stream`]: the producer
//! role; [`subscribe`]: the subscriber role.

pub mod render;
pub mod slots;
pub mod socket;
pub mod stream;
pub mod subscribe;

use std::time::Duration;

use axum::http::{HeaderMap, Uri, header};
use tokio::time::{Instant, Interval, MissedTickBehavior};

use crate::service::app::App;
use crate::service::error::ApiError;
use crate::service::net::hosts::AllowedHosts;
use crate::service::ops::metrics::Metrics;
use crate::service::session::end::End;
use crate::service::session::{EstimateJson, Session};
use crate::service::ws::socket::{Limits, ServerSocket};
use crate::wire::websocket::{CLOSE_AWAY, CLOSE_NORMAL};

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
/// upgrade whose `Origin` is present and is neither the server's own (an
/// allowed host, `hosts`, and the same host:port as the request's `Host`,
/// itself checked against `hosts` before this) nor one of `allowed` (the
/// `--cors-origin` list; `*` allows any) is refused with 403 `forbidden`. No
/// `Origin` (curl, Python, tungstenite: not a browser) is allowed.
pub fn check_origin(
    headers: &HeaderMap,
    uri: &Uri,
    allowed: &[String],
    hosts: &AllowedHosts,
) -> Result<(), ApiError> {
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
        && hosts.allows(rest)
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
pub fn error_frame(metrics: &Metrics, e: &ApiError) -> EstimateJson {
    metrics.error(e.code());
    e.body().into()
}

/// How long one write may stay blocked (the peer's receive window is full)
/// before the peer is dropped as not reading: three keep-alive periods. Until
/// then a socket's task cannot see its session's deletion or the shutdown.
pub fn write_limit(ping_interval: Duration) -> Duration {
    ping_interval
        .clamp(Duration::from_millis(10), Duration::from_secs(86_400))
        .saturating_mul(3)
}

/// Pings every period; a peer silent for three periods is dropped.
pub struct KeepAlive {
    interval: Interval,
    period: Duration,
}

impl KeepAlive {
    /// Starts the clock now.
    pub fn new(period: Duration) -> Self {
        let period = period.clamp(Duration::from_millis(10), Duration::from_secs(86_400));
        let mut interval = tokio::time::interval_at(Instant::now() + period, period);
        interval.set_missed_tick_behavior(MissedTickBehavior::Delay);
        Self { interval, period }
    }

    /// Waits for the next ping time.
    pub async fn tick(&mut self) {
        self.interval.tick().await;
    }

    /// Whether the peer, last heard at `heard`, has been silent too long.
    pub fn expired(&self, heard: Instant) -> bool {
        heard.elapsed() > self.period.saturating_mul(3)
    }

    /// At a tick: pings the peer of `socket`, unless it has been silent too
    /// long (`Err(Some(close))`) or is gone (`Err(None)`).
    pub async fn beat(&self, socket: &mut ServerSocket) -> Result<(), Option<(u16, &'static str)>> {
        if self.expired(socket.heard()) {
            return Err(Some((CLOSE_AWAY, "keep-alive timeout")));
        }
        match socket.ping().await {
            true => Ok(()),
            false => Err(None),
        }
    }
}

impl End {
    /// The close code and reason that say so.
    pub fn close_frame(self) -> (u16, &'static str) {
        match self {
            End::Deleted => (CLOSE_NORMAL, "session deleted"),
            End::Stopping => (CLOSE_AWAY, "server shutting down"),
            End::Moved => (CLOSE_AWAY, "session moved to another node"),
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

/// Largest frame read at all: frames between the configured limit and this
/// get an error frame; larger ones close the socket.
pub fn hard_frame_limit(max_frame_bytes: usize) -> usize {
    max_frame_bytes.saturating_mul(2).max(64 << 10)
}

/// The limits of a socket reading messages up to `max_message` bytes.
pub fn limits(app: &App, max_message: usize) -> Limits {
    Limits {
        max_message,
        write_limit: write_limit(app.config.ping_interval),
        frame_timeout: app.config.frame_timeout,
        budget: app.frame_budget.clone(),
    }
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
        let hosts = AllowedHosts::new(&["example.org".into()]).unwrap();
        check_origin(&h, &"/x".parse().unwrap(), &allowed, &hosts).is_ok()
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
        // A rebinding page's origin is its own host's: not an allowed host.
        assert!(!check(
            Some("http://evil.example:8080"),
            "evil.example:8080",
            &[]
        ));
        let mut h = HeaderMap::new();
        h.insert(header::ORIGIN, "http://evil.example".parse().unwrap());
        h.insert(header::UPGRADE, "WebSocket".parse().unwrap());
        assert!(is_upgrade(&h));
        let hosts = AllowedHosts::default();
        let e = check_origin(&h, &"/x".parse().unwrap(), &[], &hosts).unwrap_err();
        assert!(e.to_string().contains("http://evil.example"), "{e}");
    }
}

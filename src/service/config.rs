//! The server's limits and switches (set by `sved serve` flags or in tests).

use std::path::PathBuf;
use std::time::Duration;

/// Default of [`Config::lease`], ms.
pub const DEFAULT_LEASE_MS: u64 = 2_000;

/// Default of [`Config::commit_interval`], ms. Zero: the writer commits at
/// once what has queued up (what arrives during one fsync goes into the next
/// commit); on the measured disk (fsync about 5 ms) waiting longer only
/// added latency and lowered throughput.
pub const DEFAULT_COMMIT_INTERVAL_MS: u64 = 0;

/// Default of [`Config::frame_timeout`], s: a frame of the largest size
/// (twice `--max-frame-bytes`, 2 MiB) then needs 200 KiB/s from its sender.
pub const DEFAULT_FRAME_TIMEOUT_S: u64 = 10;

/// Who may read a session: its view, its estimates history and its
/// `/subscribe` WebSocket (`--read-access`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum ReadAccess {
    /// Anyone who can reach the server (and has the API key, if one is set)
    /// may read any session; the session list shows every session in full.
    #[default]
    Public,
    /// Reading a session needs its token, exactly like a write (401 without,
    /// 403 with a wrong one); the session list shows only each session's
    /// `id`, `kind`, `created_at`, `status` and `links`.
    Token,
}

impl ReadAccess {
    /// The flag value.
    pub fn as_str(self) -> &'static str {
        match self {
            ReadAccess::Public => "public",
            ReadAccess::Token => "token",
        }
    }
}

/// Everything the server is configured with. [`Config::default`] is what
/// `sved serve` uses without flags (except `demo`, which is off here).
#[derive(Clone, Debug)]
pub struct Config {
    /// Most sessions held at once (both kinds).
    pub max_sessions: usize,
    /// Largest HTTP request body, bytes.
    pub max_body_bytes: usize,
    /// Most samples in one batch (HTTP request or WebSocket frame).
    pub max_batch: usize,
    /// Largest WebSocket text frame, bytes. Frames up to twice this get an
    /// error frame; beyond that the socket is closed (1009).
    pub max_frame_bytes: usize,
    /// Most subscribers on one session.
    pub max_subscribers: usize,
    /// Estimates kept per session for `GET .../estimates`.
    pub history: usize,
    /// Estimates buffered per subscriber before it is told it lagged.
    pub subscriber_buffer: usize,
    /// Sessions with no sample and no open socket for this long are deleted;
    /// zero: never.
    pub idle_timeout: Duration,
    /// WebSocket ping period; a socket silent for three periods is closed.
    pub ping_interval: Duration,
    /// How long shutdown waits for open sockets to close.
    pub shutdown_grace: Duration,
    /// Start the demo simulator session.
    pub demo: bool,
    /// If set, every `/v1` and `/metrics` request needs it (`X-Api-Key` or `?api_key=`).
    pub api_key: Option<String>,
    /// Who may read a session (see [`ReadAccess`]); default public.
    pub read_access: ReadAccess,
    /// Origins other than the server's own whose pages may call the API
    /// (CORS) and open its WebSockets (a WebSocket upgrade whose `Origin` is
    /// neither the server's own nor one of these is refused). Empty (the
    /// default): none, only the dashboard the server serves itself (same
    /// origin, which needs no CORS). `*`: any origin.
    pub cors_origins: Vec<String>,
    /// Where durable sessions are stored (`DIR/sved.redb`); none: in memory
    /// only, unless [`Config::store_url`].
    pub data_dir: Option<PathBuf>,
    /// A PostgreSQL database durable sessions are stored in
    /// (`postgres://...`), instead of `data_dir`.
    pub store_url: Option<String>,
    /// This server's name as a node of a cluster on `store_url`: its
    /// sessions are held by leases, taken over when free, renewed, released.
    pub node: Option<String>,
    /// How long a node's lease on a session lasts unless renewed.
    pub lease: Duration,
    /// A node lets a session go (its lease released) after this long
    /// without a request or a socket on it, so that a change of the proxy's
    /// routing moves it.
    pub release_idle: Duration,
    /// How long the store's writer gathers batches into one commit.
    pub commit_interval: Duration,
    /// A durable session is snapshotted (and its log compacted) every this many samples.
    pub snapshot_every: u64,
    /// Longest a request's head (request line and headers) may take to
    /// arrive, from its first byte (or from the connection's opening);
    /// zero: no limit. Then the connection is closed (slowloris).
    pub header_read_timeout: Duration,
    /// Longest a request's body may take to arrive, from the end of its
    /// head; zero: no limit. Then the request is answered 408
    /// `request_timeout` and the connection closed.
    pub body_read_timeout: Duration,
    /// An HTTP connection silent this long between requests, or whose
    /// request or answer moves no byte this long, is closed; zero: never.
    /// Upgraded connections (WebSockets) live by their own keep-alive.
    pub connection_idle_timeout: Duration,
    /// Most connections open at once (WebSockets included). A connection
    /// beyond it closes the longest-idle HTTP connection to make room; if
    /// none is idle, it waits unserved (the next ones in the listen backlog)
    /// until one closes. Zero: derived from the descriptor limit
    /// (see `limits::descriptors`).
    pub max_connections: usize,
    /// Host names (`name` or `name:port`) requests may be addressed to
    /// besides IP addresses and `localhost` (any port); `*`: any host (behind
    /// a proxy that checks it). A request for another host is refused (421
    /// `misdirected_request`): the defence against DNS rebinding.
    pub allowed_hosts: Vec<String>,
    /// The most CPU time one request (a batch, a frame) may take, by the
    /// cost model of `core::cost` (`--max-request-ms`).
    pub max_request: Duration,
    /// The most bytes one request's answer may take (`--max-answer-bytes`).
    pub max_answer_bytes: usize,
    /// The most bytes a session's history may take (`--max-history-bytes`).
    pub max_history_bytes: usize,
    /// The memory budget of all sessions together, MiB (`--max-sessions-memory-mb`).
    pub max_sessions_memory_mb: u64,
    /// At start, a durable session whose records do not parse or do not
    /// restore is moved to the store's quarantine (kept, listed by `GET
    /// /v1/quarantine`) and the others are served; off: the server does
    /// not start.
    pub quarantine_damaged: bool,
    /// Longest a WebSocket peer may take to complete a message once its
    /// first byte has arrived (time the server spends waiting for it);
    /// then the socket is closed with 1008. Zero: no limit.
    pub frame_timeout: Duration,
    /// Most WebSockets open on one session, producers and subscribers
    /// together (subscribers alone are also held to `max_subscribers`).
    pub max_session_sockets: usize,
    /// Most bytes all WebSockets together may hold for messages still
    /// arriving (a socket's first 64 KiB are not counted); a socket whose
    /// unfinished message would go over is closed with 1013 (try again
    /// later), or 1009 if it alone is over. Zero: no limit.
    pub max_partial_frame_bytes: usize,
    /// Longest an HTTP request may take, from its head read to its answer's
    /// head (waiting for its turn, the session's lock, the store): then 503
    /// `timeout`. Zero: no limit. Not the WebSockets' lives, which begin
    /// once their upgrade is answered.
    pub request_timeout: Duration,
    /// Most HTTP requests handled at once; more wait their turn (within
    /// `request_timeout`). Zero: no limit.
    pub max_concurrent_requests: usize,
}

impl Default for Config {
    fn default() -> Self {
        Self {
            max_sessions: 10_000,
            max_body_bytes: 8 << 20,
            max_batch: 10_000,
            max_frame_bytes: 1 << 20,
            max_subscribers: 1_000,
            history: 256,
            subscriber_buffer: 1_024,
            idle_timeout: Duration::from_secs(3_600),
            ping_interval: Duration::from_secs(30),
            shutdown_grace: Duration::from_secs(5),
            demo: false,
            api_key: None,
            read_access: ReadAccess::Public,
            cors_origins: Vec::new(),
            data_dir: None,
            store_url: None,
            node: None,
            lease: Duration::from_millis(DEFAULT_LEASE_MS),
            release_idle: Duration::from_secs(30),
            commit_interval: Duration::from_millis(DEFAULT_COMMIT_INTERVAL_MS),
            snapshot_every: 10_000,
            header_read_timeout: Duration::from_secs(10),
            body_read_timeout: Duration::from_secs(30),
            connection_idle_timeout: Duration::from_secs(60),
            max_connections: 0,
            allowed_hosts: Vec::new(),
            max_request: crate::service::limits::cpu::DEFAULT_MAX_REQUEST,
            max_answer_bytes: crate::service::limits::memory::DEFAULT_MAX_ANSWER_BYTES,
            max_history_bytes: crate::service::limits::memory::DEFAULT_MAX_HISTORY_BYTES,
            max_sessions_memory_mb: crate::service::limits::memory::DEFAULT_MAX_SESSIONS_MEMORY_MB,
            quarantine_damaged: true,
            frame_timeout: Duration::from_secs(DEFAULT_FRAME_TIMEOUT_S),
            max_session_sockets: 1_024,
            max_partial_frame_bytes: 128 << 20,
            request_timeout: Duration::from_secs(30),
            max_concurrent_requests: 1_024,
        }
    }
}

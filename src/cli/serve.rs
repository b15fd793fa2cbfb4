//! `sved serve` (also bare `sved`): the HTTP and WebSocket service.

use std::sync::Arc;
use std::time::Duration;

use anyhow::{Context, Result};
use clap::builder::BoolishValueParser;
use clap::{ArgAction, Args, Parser};
use tracing_subscriber::EnvFilter;

use super::affinity::WorkerPins;
use crate::service::config::ReadAccess;
use crate::service::{self, Config, Listener};

/// Arguments of `sved serve`; every flag also reads an `SVED_...` variable.
#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    /// Address to listen on: HOST:PORT, or unix:PATH for a Unix socket
    /// (clients on the same machine; a stale socket file is replaced).
    #[arg(long, env = "SVED_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: String,
    /// Most sessions held at once (both kinds).
    #[arg(long, env = "SVED_MAX_SESSIONS", default_value_t = Config::default().max_sessions)]
    pub max_sessions: usize,
    /// Largest HTTP request body, bytes.
    #[arg(long, env = "SVED_MAX_BODY_BYTES", default_value_t = Config::default().max_body_bytes)]
    pub max_body_bytes: usize,
    /// Most samples in one batch (HTTP request or WebSocket frame).
    #[arg(long, env = "SVED_MAX_BATCH", default_value_t = Config::default().max_batch)]
    pub max_batch: usize,
    /// Largest WebSocket text frame, bytes.
    #[arg(long, env = "SVED_MAX_FRAME_BYTES", default_value_t = Config::default().max_frame_bytes)]
    pub max_frame_bytes: usize,
    /// Most subscribers on one session.
    #[arg(long, env = "SVED_MAX_SUBSCRIBERS", default_value_t = Config::default().max_subscribers)]
    pub max_subscribers: usize,
    /// Estimates kept per session for GET .../estimates.
    #[arg(long, env = "SVED_HISTORY", default_value_t = Config::default().history)]
    pub history: usize,
    /// Estimates buffered per subscriber before it is told it lagged.
    #[arg(long, env = "SVED_SUBSCRIBER_BUFFER", default_value_t = Config::default().subscriber_buffer)]
    pub subscriber_buffer: usize,
    /// Delete sessions idle (no sample, no open socket) this long, s; 0 = never.
    #[arg(long, env = "SVED_IDLE_TIMEOUT", default_value_t = 3600.0)]
    pub idle_timeout: f64,
    /// WebSocket ping period, s (a socket silent for 3 periods is closed).
    #[arg(long, env = "SVED_PING_INTERVAL", default_value_t = 30.0)]
    pub ping_interval: f64,
    /// Run the demo simulator session (HTS, 75 kg, identification, real time).
    #[arg(long, env = "SVED_DEMO", default_value_t = true, action = ArgAction::Set,
          num_args = 0..=1, default_missing_value = "true", value_name = "BOOL",
          value_parser = BoolishValueParser::new())]
    pub demo: bool,
    /// No demo session (same as --demo false).
    #[arg(long, overrides_with = "demo")]
    pub no_demo: bool,
    /// Require this API key (X-Api-Key header or ?api_key=) on /v1 and /metrics.
    #[arg(long, env = "SVED_API_KEY", hide_env_values = true)]
    pub api_key: Option<String>,
    /// Who may read a session (GET /v1/sessions/{id}, its estimates, its
    /// /subscribe WebSocket): `public` (anyone), or `token` (the session's
    /// token, as for writes; the session list then shows only id, kind,
    /// created_at, status and links).
    #[arg(long, env = "SVED_READ_ACCESS", value_enum, default_value_t = ReadAccess::Public)]
    pub read_access: ReadAccess,
    /// Allow pages from this origin (`scheme://host[:port]`) to call the API
    /// (CORS) and to open its WebSockets; repeat or comma-separate for
    /// several, `*` for any. Default: only the dashboard this server serves
    /// (same origin).
    #[arg(
        long = "cors-origin",
        env = "SVED_CORS_ORIGIN",
        value_delimiter = ',',
        value_name = "ORIGIN"
    )]
    pub cors_origin: Vec<String>,
    /// Keep sessions durable in DIR/sved.redb (restored on start); unset:
    /// sessions live in memory only.
    #[arg(long, env = "SVED_DATA_DIR", value_name = "DIR")]
    pub data_dir: Option<std::path::PathBuf>,
    /// Keep sessions durable in a PostgreSQL database instead
    /// (postgres://user:password@host:port/database); its schema is created
    /// or migrated at start.
    #[arg(
        long,
        env = "SVED_STORE",
        value_name = "URL",
        conflicts_with = "data_dir"
    )]
    pub store: Option<String>,
    /// With --store: serve as the node NAME of a cluster on that database
    /// (sessions held by leases: taken over when free or expired, renewed,
    /// released when idle); NAME must be unique in the cluster.
    #[arg(long, env = "SVED_NODE", value_name = "NAME", requires = "store")]
    pub node: Option<String>,
    /// With --node: how long a lease on a session lasts unless renewed, ms
    /// (renewed every third of it; a dead node's sessions move after it).
    #[arg(long, env = "SVED_LEASE_MS", default_value_t = crate::service::config::DEFAULT_LEASE_MS)]
    pub lease_ms: u64,
    /// With --node: let a session go after this long without a request or
    /// a socket on it, s (so that a change of the proxy's routing moves it).
    #[arg(long, env = "SVED_RELEASE_IDLE", default_value_t = 30.0)]
    pub release_idle: f64,
    /// With --data-dir or --store: how long the store gathers batches into one commit
    /// (one fsync), ms; 0 = commit what has queued up, at once.
    #[arg(long, env = "SVED_COMMIT_INTERVAL_MS",
          default_value_t = crate::service::config::DEFAULT_COMMIT_INTERVAL_MS)]
    pub commit_interval_ms: u64,
    /// With --data-dir or --store: snapshot a session (and compact its log) every this many samples.
    #[arg(long, env = "SVED_SNAPSHOT_EVERY", default_value_t = Config::default().snapshot_every)]
    pub snapshot_every: u64,
    /// Close a connection whose request head (request line and headers) has
    /// not arrived this long after its first byte (or after the connection
    /// opened), s; 0 = no limit.
    #[arg(
        long,
        env = "SVED_HEADER_READ_TIMEOUT",
        default_value_t = 10.0,
        value_name = "S"
    )]
    pub header_read_timeout: f64,
    /// Answer 408 and close when a request's body has not arrived this long
    /// after its head, s; 0 = no limit.
    #[arg(
        long,
        env = "SVED_BODY_READ_TIMEOUT",
        default_value_t = 30.0,
        value_name = "S"
    )]
    pub body_read_timeout: f64,
    /// Answer 503 `timeout` to an HTTP request not answered this long after
    /// its head was read (queued, waiting for a session or the store), s;
    /// 0 = no limit. WebSockets are not held to it once upgraded.
    #[arg(
        long,
        env = "SVED_REQUEST_TIMEOUT",
        default_value_t = 30.0,
        value_name = "S"
    )]
    pub request_timeout: f64,
    /// Most HTTP requests handled at once (more wait their turn within
    /// --request-timeout); 0 = no limit.
    #[arg(
        long,
        env = "SVED_MAX_CONCURRENT_REQUESTS",
        default_value_t = 1024,
        value_name = "N"
    )]
    pub max_concurrent_requests: usize,
    /// Close an HTTP connection silent this long between requests, or whose
    /// request or answer moves no byte this long, s; 0 = never. WebSockets
    /// live by their pings instead.
    #[arg(
        long,
        env = "SVED_CONNECTION_IDLE_TIMEOUT",
        default_value_t = 60.0,
        value_name = "S"
    )]
    pub connection_idle_timeout: f64,
    /// Most connections open at once, WebSockets included (at the limit the
    /// longest-idle one is closed, else new ones wait); 0 = from the
    /// descriptor limit (raised to its hard limit at start), less a reserve.
    #[arg(
        long,
        env = "SVED_MAX_CONNECTIONS",
        default_value_t = 0,
        value_name = "N"
    )]
    pub max_connections: usize,
    /// Also answer requests for this host name (NAME or NAME:PORT), besides
    /// IP addresses, localhost and the --listen name; repeat or
    /// comma-separate for several, `*` for any (behind a proxy that checks
    /// Host). Other hosts get 421 (DNS rebinding).
    #[arg(
        long = "allowed-host",
        env = "SVED_ALLOWED_HOST",
        value_delimiter = ',',
        value_name = "NAME"
    )]
    pub allowed_host: Vec<String>,
    /// The most CPU time one request (an HTTP batch, a WebSocket frame) may
    /// take, ms, by the estimator's cost model: longer batches are refused
    /// whole, every interval's integration is limited to it, and a model one
    /// sample of which could take longer is refused (1 to 60000).
    #[arg(long, env = "SVED_MAX_REQUEST_MS", default_value_t = 100,
          value_parser = clap::value_parser!(u64).range(1..=60_000))]
    pub max_request_ms: u64,
    /// The most bytes one request's answer may take: a batch whose estimates
    /// could take more is refused (413 batch_too_large, saying how many
    /// samples fit).
    #[arg(long, env = "SVED_MAX_ANSWER_BYTES", default_value_t = Config::default().max_answer_bytes)]
    pub max_answer_bytes: usize,
    /// The most bytes a session's history may take (its length is the lesser
    /// of --history and what fits).
    #[arg(long, env = "SVED_MAX_HISTORY_BYTES", default_value_t = Config::default().max_history_bytes)]
    pub max_history_bytes: usize,
    /// The memory budget of all sessions together, MiB: a session that would
    /// pass it is refused (503 too_many_sessions).
    #[arg(long, env = "SVED_MAX_SESSIONS_MEMORY_MB",
          default_value_t = Config::default().max_sessions_memory_mb)]
    pub max_sessions_memory_mb: u64,
    /// With --data-dir or --store: at start, move a session whose records do not parse
    /// or do not restore to the store's quarantine (kept, listed by GET
    /// /v1/quarantine, tried again at each start) and serve the others;
    /// false: such a session stops the server from starting.
    #[arg(long, env = "SVED_QUARANTINE_DAMAGED", default_value_t = true, action = ArgAction::Set,
          num_args = 0..=1, default_missing_value = "true", value_name = "BOOL",
          value_parser = BoolishValueParser::new())]
    pub quarantine_damaged: bool,
    /// Longest a WebSocket peer may take to complete a message once it has
    /// begun, s (time the server waits for it); then closed with 1008. 0 = no limit.
    #[arg(long, env = "SVED_FRAME_TIMEOUT",
          default_value_t = crate::service::config::DEFAULT_FRAME_TIMEOUT_S as f64)]
    pub frame_timeout: f64,
    /// Most WebSockets open on one session, producers and subscribers together.
    #[arg(long, env = "SVED_MAX_SESSION_SOCKETS",
          default_value_t = Config::default().max_session_sockets)]
    pub max_session_sockets: usize,
    /// Most bytes all WebSockets together may hold for messages still
    /// arriving; a socket that would go over is closed with 1013 (try again
    /// later). 0 = no limit.
    #[arg(long, env = "SVED_MAX_PARTIAL_FRAME_BYTES",
          default_value_t = Config::default().max_partial_frame_bytes)]
    pub max_partial_frame_bytes: usize,
    /// Log JSON lines instead of text (filter with RUST_LOG).
    #[arg(long, env = "SVED_LOG_JSON", value_parser = BoolishValueParser::new())]
    pub log_json: bool,
    /// Runtime worker threads (0: one per core). Fewer than the cores leaves
    /// room for another process on the machine, a load generator say.
    #[arg(long, env = "SVED_WORKERS", default_value_t = 0)]
    pub workers: usize,
    /// Bind each runtime worker thread to its own CPU (round-robin over the
    /// CPUs the process may use). Steadier latency when another busy process
    /// shares the machine: the kernel no longer stacks the workers on one CPU.
    #[arg(long, env = "SVED_PIN_WORKERS", value_parser = BoolishValueParser::new())]
    pub pin_workers: bool,
}

/// `sved` without a subcommand: `serve`, defaults and environment only.
#[derive(Parser)]
struct Bare {
    #[command(flatten)]
    serve: ServeArgs,
}

impl ServeArgs {
    /// The arguments of bare `sved`: defaults, overridden by `SVED_...` variables.
    pub fn from_env() -> Result<Self> {
        Ok(Bare::try_parse_from(["sved"])?.serve)
    }

    fn seconds(name: &str, v: f64) -> Result<Duration> {
        if !(0.0..=31_536_000.0).contains(&v) {
            anyhow::bail!("--{name}: {v} is not in [0, 31536000] s");
        }
        Duration::try_from_secs_f64(v).with_context(|| format!("--{name}: {v} is not a duration"))
    }

    /// The server configuration these arguments give.
    pub fn config(&self) -> Result<Config> {
        if self.subscriber_buffer > 1 << 20 {
            anyhow::bail!("--subscriber-buffer: at most {}", 1 << 20);
        }
        let cors_origins: Vec<String> = self
            .cors_origin
            .iter()
            .map(|o| o.trim().to_string())
            .filter(|o| !o.is_empty())
            .collect();
        service::routes::cors(&cors_origins).map_err(|e| anyhow::anyhow!("--cors-origin: {e}"))?;
        let mut allowed_hosts = self.allowed_host.clone();
        allowed_hosts.extend(listen_name(&self.listen));
        service::net::hosts::AllowedHosts::new(&allowed_hosts)?;
        Ok(Config {
            max_sessions: self.max_sessions,
            max_body_bytes: self.max_body_bytes,
            max_batch: self.max_batch,
            max_frame_bytes: self.max_frame_bytes,
            max_subscribers: self.max_subscribers,
            history: self.history,
            subscriber_buffer: self.subscriber_buffer.max(1),
            idle_timeout: Self::seconds("idle-timeout", self.idle_timeout)?,
            ping_interval: Self::seconds("ping-interval", self.ping_interval)?
                .clamp(Duration::from_millis(100), Duration::from_secs(86_400)),
            demo: self.demo && !self.no_demo,
            api_key: self.api_key.clone().filter(|k| !k.is_empty()),
            read_access: self.read_access,
            cors_origins,
            data_dir: self.data_dir.clone(),
            store_url: self.store.clone().filter(|s| !s.is_empty()),
            node: self.node.clone().filter(|s| !s.is_empty()),
            lease: Duration::from_millis(self.lease_ms.clamp(100, 600_000)),
            release_idle: Self::seconds("release-idle", self.release_idle)?,
            commit_interval: Duration::from_millis(self.commit_interval_ms.min(1_000)),
            snapshot_every: self.snapshot_every.max(1),
            header_read_timeout: Self::seconds("header-read-timeout", self.header_read_timeout)?,
            body_read_timeout: Self::seconds("body-read-timeout", self.body_read_timeout)?,
            request_timeout: Self::seconds("request-timeout", self.request_timeout)?,
            max_concurrent_requests: self.max_concurrent_requests,
            connection_idle_timeout: Self::seconds(
                "connection-idle-timeout",
                self.connection_idle_timeout,
            )?,
            max_connections: self.max_connections,
            allowed_hosts,
            max_request: Duration::from_millis(self.max_request_ms),
            max_answer_bytes: self.max_answer_bytes.max(4096),
            max_history_bytes: self.max_history_bytes,
            max_sessions_memory_mb: self.max_sessions_memory_mb,
            quarantine_damaged: self.quarantine_damaged,
            frame_timeout: Self::seconds("frame-timeout", self.frame_timeout)?,
            max_session_sockets: self.max_session_sockets,
            max_partial_frame_bytes: self.max_partial_frame_bytes,
            ..Config::default()
        })
    }
}

/// The host name of a `--listen HOST:PORT` (not an IP address, not a Unix
/// socket): requests naming it are answered.
fn listen_name(listen: &str) -> Option<String> {
    if listen.starts_with("unix:") || listen.starts_with('[') {
        return None;
    }
    let host = listen.rsplit_once(':').map_or(listen, |(h, _)| h);
    let is_ip = host.parse::<std::net::IpAddr>().is_ok();
    (!host.is_empty() && !is_ip).then(|| host.to_string())
}

/// Raises the soft descriptor limit to the hard one (each connection holds
/// a descriptor; the connection limit is derived from it).
fn raise_descriptor_limit() {
    match service::limits::descriptors::raise_limit() {
        Ok((before, after)) if after > before => {
            tracing::info!(before, after, "descriptor limit raised")
        }
        Ok(_) => {}
        Err(e) => tracing::warn!(error = %e, "descriptor limit not raised"),
    }
}

fn init_logs(json: bool) {
    let filter = EnvFilter::try_from_default_env().unwrap_or_else(|_| EnvFilter::new("info"));
    // Colour only on a terminal: a log file gets no escape codes.
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr);
    // Fails only if a subscriber is already set (then that one logs).
    let _ = if json {
        builder.json().try_init()
    } else {
        builder.try_init()
    };
}

/// Binds `HOST:PORT` or `unix:PATH`. A socket file left at PATH by an
/// earlier run is removed first (not one a live server listens on, nor any
/// other kind of file).
async fn bind(listen: &str) -> Result<Listener> {
    let Some(path) = listen.strip_prefix("unix:") else {
        return Ok(tokio::net::TcpListener::bind(listen).await?.into());
    };
    if let Ok(meta) = std::fs::symlink_metadata(path) {
        use std::os::unix::fs::FileTypeExt;
        if !meta.file_type().is_socket() {
            anyhow::bail!("{path} exists and is not a socket");
        }
        // Only a refused connection says nobody listens (not a permission
        // error, which may hide another user's live server).
        match std::os::unix::net::UnixStream::connect(path) {
            Ok(_) => anyhow::bail!("{path}: another server is listening there"),
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => {
                std::fs::remove_file(path)?
            }
            Err(e) => anyhow::bail!("{path}: cannot tell whether a server listens there: {e}"),
        }
    }
    Ok(tokio::net::UnixListener::bind(path)?.into())
}

/// Runs `sved serve`.
pub fn command(a: ServeArgs) -> Result<()> {
    init_logs(a.log_json);
    let config = a.config()?;
    raise_descriptor_limit();
    let mut builder = tokio::runtime::Builder::new_multi_thread();
    if a.workers > 0 {
        builder.worker_threads(a.workers.min(1024));
    }
    if a.pin_workers {
        // Tokio's own default: one worker per core.
        let workers = match a.workers {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n.min(1024),
        };
        let pins = Arc::new(WorkerPins::new(workers).context("--pin-workers")?);
        builder
            .worker_threads(workers)
            .on_thread_start(move || pins.on_thread_start());
    }
    let runtime = builder
        .enable_all()
        .build()
        .context("starting the runtime")?;
    let result = runtime.block_on(async move {
        let listener = bind(&a.listen)
            .await
            .with_context(|| format!("listening on {}", a.listen))?;
        let dashboard = match &listener {
            Listener::Tcp(l) => format!("http://{}/", l.local_addr()?),
            Listener::Unix(_) => format!("{} (curl --unix-socket)", a.listen),
        };
        // Said once the store is open and connections are accepted.
        let listening = move || {
            println!(
                "sved {} serving; dashboard: {dashboard}",
                env!("CARGO_PKG_VERSION")
            );
        };
        service::serve_announced(config, listener, service::shutdown_signal(), listening).await?;
        if let Some(path) = a.listen.strip_prefix("unix:") {
            let _ = std::fs::remove_file(path);
        }
        tracing::info!("stopped");
        Ok(())
    });
    // Everything has closed; do not wait for idle blocking threads.
    runtime.shutdown_timeout(Duration::from_millis(100));
    result
}

#[cfg(test)]
mod tests {
    use super::bind;

    #[tokio::test]
    async fn a_unix_socket_replaces_a_stale_file_but_not_a_live_server_or_a_file() {
        let dir = std::env::temp_dir().join(format!("sved-bind-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("s.sock");
        let listen = format!("unix:{}", path.display());
        // Left by a server that is gone: replaced.
        drop(std::os::unix::net::UnixListener::bind(&path).unwrap());
        let live = bind(&listen).await.expect("stale socket replaced");
        // A server listens there now: refused, and its socket is untouched.
        let e = bind(&listen).await.err().expect("live socket refused");
        assert!(e.to_string().contains("another server"), "{e}");
        assert!(path.exists());
        drop(live);
        // Not a socket: refused, and the file is kept.
        let file = dir.join("f");
        std::fs::write(&file, "keep").unwrap();
        let e = bind(&format!("unix:{}", file.display()))
            .await
            .err()
            .expect("file refused");
        assert!(e.to_string().contains("not a socket"), "{e}");
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "keep");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

//! The networked service (`sved serve`): sessions over HTTP and WebSocket,
//! simulator sessions, subscriptions (docs/api.md; openapi.yaml at the repo
//! root). Each folder is a room whose `mod.rs` says what lives there; the
//! imports between them go one way (docs/design.md, "The service's rooms"):
//!
//! - [`routes`] assembles the `http` and `ws` ends over the transport in
//!   `net` (the serve loop, connections and their deadlines).
//! - `session`: a session, its estimator behind its own lock, its history,
//!   store records and restore; `app`: the shared state, creating and
//!   deleting sessions, opening the store; [`store`]: the redb database;
//!   [`tasks`]: the simulator and the expiry of idle sessions.
//! - `limits`: CPU, memory, frame and descriptor budgets; `ops`: metrics
//!   and the process; [`config`]; [`error`]: the API's codes, mapped once.

pub(crate) mod app;
pub mod config;
pub mod error;
pub mod http;
pub(crate) mod limits;
pub(crate) mod net;
pub(crate) mod ops;
pub(crate) mod report;
pub mod routes;
pub(crate) mod session;
pub mod store;
pub mod tasks;
pub(crate) mod ws;

/// What the benchmarks (`benches/reorder.rs`) step a session's estimator
/// with, outside the crate; no API.
#[doc(hidden)]
pub mod bench_support {
    pub use super::limits::cpu::{Budget, DEFAULT_MAX_REQUEST};
    pub use super::ops::metrics::Metrics;
    pub use super::session::reorder::Reorder;
    pub use super::session::step::{Batch, Stepped, Track, run};
}

use std::future::Future;

use axum::serve::ListenerExt;
use tokio::net::{TcpListener, UnixListener};

pub use app::App;
pub use config::{Config, ReadAccess};
pub use error::{ApiError, ErrorCode};
pub use routes::router;

use net::{hosts, listen, uds};
use tasks::expiry;
use tasks::simulation::{self, SimulationRequest};

/// Where the service accepts connections: a TCP address, or a Unix socket
/// for clients on the same machine (no TCP stack between them and the
/// estimator: the cheapest transport for a co-located client or proxy).
pub enum Listener {
    Tcp(TcpListener),
    Unix(UnixListener),
}

impl From<TcpListener> for Listener {
    fn from(l: TcpListener) -> Self {
        Self::Tcp(l)
    }
}

impl From<UnixListener> for Listener {
    fn from(l: UnixListener) -> Self {
        Self::Unix(l)
    }
}

/// Serves on `listener` until SIGINT or SIGTERM.
pub async fn serve(config: Config, listener: impl Into<Listener>) -> std::io::Result<()> {
    serve_with_shutdown(config, listener, shutdown_signal()).await
}

/// Serves on `listener` until `signal` completes, then shuts down gracefully:
/// stops accepting, answers in-flight requests and frames, closes every
/// WebSocket with a close frame (1001) and waits up to `shutdown_grace`.
pub async fn serve_with_shutdown(
    config: Config,
    listener: impl Into<Listener>,
    signal: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    serve_announced(config, listener, signal, || {}).await
}

/// [`serve_with_shutdown`], calling `listening` once the state (the store,
/// with `--data-dir`) is open and connections are accepted.
pub async fn serve_announced(
    config: Config,
    listener: impl Into<Listener>,
    signal: impl Future<Output = ()> + Send + 'static,
    listening: impl FnOnce() + Send,
) -> std::io::Result<()> {
    let app = if config.data_dir.is_some() || config.store_url.is_some() {
        app::open(config).await.map_err(std::io::Error::other)?
    } else {
        App::new(config)
    };
    run_announced(app, listener.into(), signal, listening).await
}

/// [`serve_with_shutdown`] with a state made by the caller.
pub async fn run(
    app: App,
    listener: Listener,
    signal: impl Future<Output = ()> + Send + 'static,
) -> std::io::Result<()> {
    run_announced(app, listener, signal, || {}).await
}

fn allowed_hosts(app: &App) -> std::io::Result<hosts::AllowedHosts> {
    hosts::AllowedHosts::new(&app.config.allowed_hosts).map_err(std::io::Error::other)
}

/// Logs that the server listens (and calls `then`), once it accepts.
fn announce(app: &App, addr: String, then: impl FnOnce()) -> impl FnOnce(usize) {
    let (demo, data_dir) = (app.config.demo, app.config.data_dir.clone());
    let postgres = app.config.store_url.is_some();
    move |max_connections| {
        tracing::info!(%addr, max_connections, demo, ?data_dir, postgres, "listening");
        then();
    }
}

async fn run_announced(
    app: App,
    listener: Listener,
    signal: impl Future<Output = ()> + Send + 'static,
    listening: impl FnOnce() + Send,
) -> std::io::Result<()> {
    if app.config.demo {
        match start_demo(&app) {
            Ok(id) => tracing::info!(session = %id, "demo simulation running"),
            Err(e) => tracing::error!(error = %e, "demo simulation not started"),
        }
    }
    tokio::spawn(expiry::run(app.clone()));
    tokio::spawn(tasks::leases::run(app.clone()));
    let on_signal = app.clone();
    let stop = tokio::spawn(async move {
        signal.await;
        tracing::info!("shutting down");
        on_signal.begin_shutdown();
    });
    match listener {
        Listener::Tcp(listener) => {
            let addr = listener.local_addr()?;
            let routes = router(app.clone(), allowed_hosts(&app)?);
            // Nagle's algorithm would hold paced answers back by a frame interval.
            let listener = listener.tap_io(|tcp| {
                if let Err(e) = tcp.set_nodelay(true) {
                    tracing::warn!(error = %e, "TCP_NODELAY not set");
                }
            });
            let up = announce(&app, addr.to_string(), listening);
            listen::serve(listener, &app, routes, 1, up).await;
        }
        Listener::Unix(listener) => {
            let addr = listener.local_addr()?;
            let path = addr.as_pathname().map(|p| p.display().to_string());
            let routes = router(app.clone(), allowed_hosts(&app)?);
            let up = announce(
                &app,
                format!("unix:{}", path.unwrap_or_default()),
                listening,
            );
            // Writable interest only while a write waits (see `uds`); a
            // blocked write holds a second descriptor.
            listen::serve(uds::Accept(listener), &app, routes, 2, up).await;
        }
    }
    stop.abort();
    app.begin_shutdown();
    if !app.wait_for_tasks(app.config.shutdown_grace).await {
        tracing::warn!("some sockets were still open at the end of the grace period");
    }
    if let Some(store) = &app.store {
        // A node's sessions go to the others at once, not after their lease.
        tasks::leases::release_all(&app).await;
        app::snapshot_all(&app).await;
        store.close().await;
    }
    Ok(())
}

/// Starts the demo simulator session: HTS, 75 kg, identification, real time,
/// 24 h, the default forgetting rate (never in the store: each start has its own).
pub fn start_demo(app: &App) -> Result<String, simulation::SimulationError> {
    let req = SimulationRequest {
        mass: Some(75.0),
        duration: Some(simulation::MAX_DURATION),
        speed: Some(1.0),
        identification: Some(true),
        label: Some("demo".into()),
        ..SimulationRequest::default()
    };
    // In memory only: each start runs a demo of its own.
    simulation::start(app, req, app::Durability::InMemory).map(|(s, _)| s.id.clone())
}

/// Completes on SIGINT (Ctrl-C) or SIGTERM.
pub fn shutdown_signal() -> impl Future<Output = ()> + Send + 'static {
    // Installed now, not when first polled: a SIGTERM just after the
    // "serving" line would otherwise meet its default action and kill the
    // process without a drain.
    #[cfg(unix)]
    let (int, term) = {
        use tokio::signal::unix::{SignalKind, signal};
        (
            signal(SignalKind::interrupt()).ok(),
            signal(SignalKind::terminate()).ok(),
        )
    };
    async move {
        #[cfg(unix)]
        {
            async fn recv(s: Option<tokio::signal::unix::Signal>) {
                match s {
                    Some(mut s) => {
                        s.recv().await;
                    }
                    None => std::future::pending().await,
                }
            }
            tokio::select! {
                () = recv(int) => {}
                () = recv(term) => {}
            }
        }
        #[cfg(not(unix))]
        let _ = tokio::signal::ctrl_c().await;
    }
}

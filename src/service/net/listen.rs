//! The serve loop: accepts connections under the connection limit
//! ([`Slots`]) and serves each on a task of its own ([`connection`]), until
//! the server shuts down; then stops accepting and lets the connections
//! finish what they are serving (idle ones close at once) for at most the
//! shutdown grace. Upgraded connections (WebSockets) are the sockets' own
//! tasks by then, which the caller waits for.

use std::sync::Arc;

use axum::Router;
use axum::serve::Listener;
use tokio::io::{AsyncRead, AsyncWrite};
use tokio::sync::watch;

use crate::service::app::App;
use crate::service::limits::descriptors;
use crate::service::net::connection::{self, Accepted, Shared};
use crate::service::net::slots::Slots;
use crate::service::net::watchdog::Limits;

/// Resolves once the server is shutting down.
async fn stopped(stop: &mut watch::Receiver<bool>) {
    let _ = stop.wait_for(|s| *s).await;
}

/// Serves `router` on `listener` until `app` shuts down. Connections hold
/// `fds_per_connection` descriptors each (for the limit derived from the
/// descriptor limit); `listening` is called with the connection limit once
/// connections are accepted.
pub async fn serve<L>(
    mut listener: L,
    app: &App,
    router: Router,
    fds_per_connection: u64,
    listening: impl FnOnce(usize),
) where
    L: Listener,
    L::Io: AsyncRead + AsyncWrite + Unpin + Send + 'static,
{
    let max = descriptors::max_connections(
        app.config.max_connections,
        descriptors::soft_limit(),
        fds_per_connection,
    );
    let slots = Slots::new(max);
    let shared = Arc::new(Shared {
        router,
        limits: Limits::of(&app.config),
        stop: app.shutdown_signal(),
    });
    let (open_tx, open_rx) = watch::channel(());
    let mut stop = app.shutdown_signal();
    listening(slots.max());
    loop {
        // Accept first: a connection is evicted only to make room for one
        // that is here (the one accepted waits for its slot, the next ones
        // in the backlog; the descriptor reserve covers the one).
        let (io, _) = tokio::select! {
            c = listener.accept() => c,
            () = stopped(&mut stop) => break,
        };
        let slot = tokio::select! {
            s = slots.acquire() => s,
            () = stopped(&mut stop) => break,
        };
        let accepted = Accepted::new(slot, &slots);
        tokio::spawn(connection::serve(
            io,
            accepted,
            shared.clone(),
            open_rx.clone(),
        ));
    }
    // No new connection from here on.
    drop(listener);
    drop(open_rx);
    let grace = app.config.shutdown_grace;
    if tokio::time::timeout(grace, open_tx.closed()).await.is_err() {
        tracing::warn!(
            open = slots.open(),
            "some HTTP connections were still open at the end of the grace period"
        );
    }
}

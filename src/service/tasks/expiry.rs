//! The background task that deletes idle sessions.

use std::time::Duration;

use crate::service::app::App;

/// How often idle sessions are looked for, for a given timeout.
pub fn sweep_period(timeout: Duration) -> Duration {
    (timeout / 4).clamp(Duration::from_millis(100), Duration::from_secs(60))
}

/// Deletes sessions idle longer than the configured timeout, until shutdown.
pub async fn run(app: App) {
    let timeout = app.config.idle_timeout;
    if timeout.is_zero() {
        return;
    }
    let mut shutdown = app.shutdown_signal();
    let mut tick = tokio::time::interval(sweep_period(timeout));
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = shutdown.changed() => return,
        }
        for s in app.registry.list() {
            if s.idle_longer_than(timeout) && app.registry.remove(&s.id).is_some() {
                if let Some(store) = &app.store {
                    store.fenced(s.fence()).delete_later(&s.id);
                }
                tracing::info!(session = %s.id, "idle session expired");
            }
        }
    }
}

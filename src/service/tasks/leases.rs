//! A cluster node's leases kept: every third of the lease period, the
//! leases of the sessions it serves are renewed in one statement. A session
//! whose lease another node holds now is let go at once (its sockets told
//! so); one another node asked for, or idle past `--release-idle`, is let
//! go after its last snapshot, so that the proxy's routing moves it. One
//! whose batch failed to commit (the database went away) is let go without
//! a snapshot: the next request restores it from what the store holds.

use std::collections::HashSet;
use std::time::Instant;

use tokio::time::MissedTickBehavior;

use crate::service::app::App;

/// Renews, and lets go, until shutdown.
pub async fn run(app: App) {
    let Some(leases) = app.leases().cloned() else {
        return;
    };
    let period = leases.period();
    let mut shutdown = app.shutdown_signal();
    let mut tick = tokio::time::interval(period / 3);
    tick.set_missed_tick_behavior(MissedTickBehavior::Delay);
    loop {
        tokio::select! {
            _ = tick.tick() => {}
            _ = shutdown.changed() => return,
        }
        let sessions: Vec<_> = app
            .registry
            .list()
            .into_iter()
            .filter(|s| s.fence() > 0)
            .collect();
        let held: Vec<(String, u64)> = sessions.iter().map(|s| (s.id.clone(), s.fence())).collect();
        let from = Instant::now();
        let renewal = match tokio::time::timeout(period / 3, leases.renew(&held)).await {
            Ok(Ok(r)) => r,
            Ok(Err(e)) => {
                tracing::warn!(error = %e, sessions = held.len(), "lease renewal failed");
                continue;
            }
            Err(_) => {
                tracing::warn!(sessions = held.len(), "lease renewal timed out");
                continue;
            }
        };
        let mut go = HashSet::new();
        for s in &sessions {
            if renewal.lost.contains(&s.id) {
                s.lease_lost();
                app.registry.let_go(&s.id);
                tracing::warn!(session = %s.id, "lease lost: another node serves the session");
            } else if s.log_broken() {
                app.registry.let_go(&s.id);
                match leases.release(&s.id, s.fence()).await {
                    Ok(()) => tracing::warn!(session = %s.id,
                        "a batch failed to commit: let go, to be restored from the store"),
                    Err(e) => tracing::warn!(session = %s.id, error = %e, "lease release failed"),
                }
            } else if renewal.wanted.contains(&s.id) || s.idle_longer_than(app.config.release_idle)
            {
                s.renewed(from, period);
                go.insert(s.id.clone());
            } else {
                s.renewed(from, period);
            }
        }
        for s in sessions.iter().filter(|s| go.contains(&s.id)) {
            app.let_go(s).await;
        }
    }
}

/// Lets every session go (a node stopping): the others take them at once.
pub async fn release_all(app: &App) {
    if app.leases().is_none() {
        return;
    }
    for s in app.registry.list() {
        if s.fence() > 0 {
            app.let_go(&s).await;
        }
    }
}

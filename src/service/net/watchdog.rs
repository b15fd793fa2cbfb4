//! A connection's deadlines, from its [`Activity`]: a head must arrive
//! within the header timeout of its first byte (of the connection's opening,
//! for the first request); a connection may sit between requests for the
//! idle timeout; a request or answer that moves no byte for the idle timeout
//! has stalled (a peer that does not read what it asked for). An upgraded
//! connection has no deadline here. The request body's own deadline is
//! [`super::deadline`]'s.

use std::time::Duration;

use tokio::time::Instant;

use crate::service::config::Config;
use crate::service::net::activity::{Activity, Phase};

/// The deadlines (`None`: no limit).
#[derive(Clone, Copy, Debug)]
pub struct Limits {
    /// See [`Config::header_read_timeout`].
    pub header: Option<Duration>,
    /// See [`Config::connection_idle_timeout`].
    pub idle: Option<Duration>,
    /// See [`Config::body_read_timeout`].
    pub body: Option<Duration>,
}

fn nonzero(d: Duration) -> Option<Duration> {
    (!d.is_zero()).then_some(d)
}

impl Limits {
    /// The limits `config` sets.
    pub fn of(config: &Config) -> Self {
        Self {
            header: nonzero(config.header_read_timeout),
            idle: nonzero(config.connection_idle_timeout),
            body: nonzero(config.body_read_timeout),
        }
    }
}

/// Why a connection was closed under it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Overstay {
    /// Its request head did not arrive in time (slowloris).
    HeaderTimeout,
    /// Silent between requests for the idle timeout.
    IdleTimeout,
    /// Its request or answer moved no byte for the idle timeout.
    Stalled,
    /// Closed, idle, to make room for a new connection at the limit.
    Evicted,
}

impl Overstay {
    /// As logged and counted.
    pub fn as_str(self) -> &'static str {
        match self {
            Overstay::HeaderTimeout => "header_timeout",
            Overstay::IdleTimeout => "idle_timeout",
            Overstay::Stalled => "stalled",
            Overstay::Evicted => "evicted",
        }
    }
}

async fn sleep_until(t: Option<Instant>) {
    match t {
        Some(t) => tokio::time::sleep_until(t).await,
        None => std::future::pending().await,
    }
}

/// Resolves when the connection has overstayed (never once upgraded).
pub async fn overstayed(a: &Activity, limits: Limits) -> Overstay {
    loop {
        let (phase, since, progress) = (a.phase(), a.since(), a.progress());
        let (deadline, why) = match phase {
            Phase::Upgraded => std::future::pending().await,
            Phase::Head => (limits.header.map(|d| since + d), Overstay::HeaderTimeout),
            Phase::Idle => (limits.idle.map(|d| since + d), Overstay::IdleTimeout),
            Phase::Busy => (limits.idle.map(|d| Instant::now() + d), Overstay::Stalled),
        };
        tokio::select! {
            () = a.evicted() => {
                if a.evictable() {
                    return Overstay::Evicted;
                }
                continue;
            }
            // A new phase may have an earlier deadline.
            () = a.changed() => continue,
            () = sleep_until(deadline) => {}
        }
        // The deadline holds if nothing happened meanwhile.
        let unchanged = a.phase() == phase && a.since() == since;
        if unchanged && (phase != Phase::Busy || a.progress() == progress) {
            return why;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use futures_util::FutureExt;
    use std::sync::Arc;

    const LIMITS: Limits = Limits {
        header: Some(Duration::from_secs(10)),
        idle: Some(Duration::from_secs(60)),
        body: None,
    };

    #[tokio::test(start_paused = true)]
    async fn a_silent_new_connection_meets_the_header_timeout() {
        let a = Activity::new();
        let t0 = Instant::now();
        assert_eq!(overstayed(&a, LIMITS).await, Overstay::HeaderTimeout);
        let waited = t0.elapsed();
        assert!(waited >= Duration::from_secs(10) && waited < Duration::from_secs(11));
    }

    #[tokio::test(start_paused = true)]
    async fn between_requests_the_idle_timeout_applies_and_a_stall_is_seen() {
        let a = Arc::new(Activity::new());
        a.request_started();
        a.answer_done();
        let t0 = Instant::now();
        assert_eq!(overstayed(&a, LIMITS).await, Overstay::IdleTimeout);
        assert!(t0.elapsed() >= Duration::from_secs(60));
        // Busy, and moving no byte: stalled after one idle period.
        a.request_started();
        let t0 = Instant::now();
        assert_eq!(overstayed(&a, LIMITS).await, Overstay::Stalled);
        assert!(t0.elapsed() >= Duration::from_secs(60));
    }

    #[tokio::test(start_paused = true)]
    async fn a_change_of_phase_rearms_the_deadline() {
        let a = Arc::new(Activity::new());
        let limits = Limits {
            header: Some(Duration::from_secs(10)),
            idle: Some(Duration::from_secs(1)),
            body: None,
        };
        let t0 = Instant::now();
        let served = {
            let a = a.clone();
            async move {
                tokio::time::sleep(Duration::from_secs(2)).await;
                a.request_started();
                a.answer_done();
                std::future::pending::<()>().await
            }
        };
        tokio::select! {
            why = overstayed(&a, limits) => assert_eq!(why, Overstay::IdleTimeout),
            () = served => unreachable!(),
        }
        let waited = t0.elapsed();
        assert!(
            waited >= Duration::from_secs(3) && waited < Duration::from_secs(4),
            "{waited:?}"
        );
    }

    #[tokio::test(start_paused = true)]
    async fn eviction_closes_only_an_evictable_connection_and_upgrades_never_expire() {
        let a = Arc::new(Activity::new());
        a.request_started();
        a.evict();
        let mut w = Box::pin(overstayed(&a, LIMITS));
        assert!((&mut w).now_or_never().is_none(), "busy: not evicted");
        drop(w);
        a.answer_done();
        a.evict();
        assert_eq!(overstayed(&a, LIMITS).await, Overstay::Evicted);
        a.upgraded();
        let w = tokio::time::timeout(Duration::from_secs(3600), overstayed(&a, LIMITS));
        assert!(w.await.is_err(), "an upgraded connection has no deadline");
    }
}

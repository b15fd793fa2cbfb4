//! A session's lease, on a cluster's node (`--node`): the fence every write
//! of its log carries, and until when this node may serve it: from the
//! start of its last renewal (or takeover), by this node's monotonic clock,
//! a tenth short of the lease the database keeps. A node paused past that
//! (SIGSTOP, a long stall) serves the session again only once a renewal
//! says it still holds it. Fence 0: no lease (one server on its store).

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// A session's lease as this node holds it; times are on the session's
/// clock (`since`).
#[derive(Debug, Default)]
pub struct Lease {
    fence: u64,
    /// Until when it may be served: ms after the session's clock.
    until_ms: AtomicU64,
    /// Another node has it: a lost lease stays lost.
    lost: AtomicBool,
    /// A batch failed to commit: the estimator is ahead of its log.
    broken: AtomicBool,
}

/// What of a lease's period this node counts on (clock rates differ).
const SAFE: f64 = 0.9;

impl Lease {
    /// A lease at `fence` whose renewal (or takeover) started at `from`.
    pub fn new(fence: u64, since: Instant, from: Instant, period: Duration) -> Self {
        let lease = Self {
            fence,
            ..Self::default()
        };
        lease.renewed(since, from, period);
        lease
    }

    /// Its fence (0: none).
    pub fn fence(&self) -> u64 {
        self.fence
    }

    /// Renewed by a request that started at `from`.
    pub fn renewed(&self, since: Instant, from: Instant, period: Duration) {
        let until = from + period.mul_f64(SAFE);
        let ms = until.saturating_duration_since(since).as_millis() as u64;
        self.until_ms.fetch_max(ms, Ordering::Relaxed);
    }

    /// Another node has it (a write was fenced off, a renewal lost it).
    pub fn lost(&self) {
        self.lost.store(true, Ordering::Relaxed);
    }

    /// A batch of the session failed to commit (the store went away).
    pub fn broke(&self) {
        self.broken.store(true, Ordering::Relaxed);
    }

    /// Whether a batch failed to commit: what the store holds is behind
    /// the estimator, which serves no more samples.
    pub fn is_broken(&self) -> bool {
        self.broken.load(Ordering::Relaxed)
    }

    /// Whether it may be served now: no lease, or one not run out nor lost.
    pub fn valid(&self, since: Instant) -> bool {
        self.fence == 0
            || (!self.lost.load(Ordering::Relaxed)
                && (since.elapsed().as_millis() as u64) < self.until_ms.load(Ordering::Relaxed))
    }
}

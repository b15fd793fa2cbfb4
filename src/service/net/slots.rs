//! The connection limit: a slot per open connection (held by its I/O, so an
//! upgraded WebSocket keeps its slot for as long as it lives). A connection
//! accepted at the limit makes the acceptor close the longest-idle evictable
//! connection (between requests, or without a whole head yet); if there is
//! none it waits, the next connections queueing in the listen backlog.

use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use tokio::sync::{OwnedSemaphorePermit, Semaphore};

use crate::service::net::activity::Activity;

/// How long the acceptor waits for an evicted connection's slot before it
/// evicts another.
const EVICTION_WAIT: Duration = Duration::from_millis(50);

/// The slots, and the connections still serving HTTP (the candidates for eviction).
pub struct Slots {
    permits: Arc<Semaphore>,
    max: usize,
    serving: Mutex<HashMap<u64, Arc<Activity>>>,
    next: AtomicU64,
}

/// A connection's slot: free again when dropped.
pub struct Slot(#[allow(dead_code)] OwnedSemaphorePermit);

/// Keeps a connection among the eviction candidates until dropped (when it
/// stops serving HTTP: closed, or upgraded).
pub struct Serving {
    slots: Arc<Slots>,
    id: u64,
}

impl Drop for Serving {
    fn drop(&mut self) {
        self.slots.lock().remove(&self.id);
    }
}

impl Slots {
    /// `max` slots (at least one).
    pub fn new(max: usize) -> Arc<Self> {
        let max = max.clamp(1, Semaphore::MAX_PERMITS);
        Arc::new(Self {
            permits: Arc::new(Semaphore::new(max)),
            max,
            serving: Mutex::new(HashMap::new()),
            next: AtomicU64::new(0),
        })
    }

    /// The limit.
    pub fn max(&self) -> usize {
        self.max
    }

    /// Connections open now.
    pub fn open(&self) -> usize {
        self.max - self.permits.available_permits()
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<u64, Arc<Activity>>> {
        self.serving.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A free slot, evicting idle connections to make one if there is none.
    pub async fn acquire(&self) -> Slot {
        loop {
            if let Ok(p) = self.permits.clone().try_acquire_owned() {
                return Slot(p);
            }
            if !self.evict_one() {
                tracing::warn!(
                    max = self.max,
                    "connection limit reached, none idle: new connections wait"
                );
                let p = self.permits.clone().acquire_owned().await;
                return Slot(p.expect("the semaphore is never closed"));
            }
            let wait = tokio::time::timeout(EVICTION_WAIT, self.permits.clone().acquire_owned());
            if let Ok(p) = wait.await {
                return Slot(p.expect("the semaphore is never closed"));
            }
        }
    }

    /// Registers a connection's activity as an eviction candidate.
    pub fn serving(self: &Arc<Self>, activity: Arc<Activity>) -> Serving {
        let id = self.next.fetch_add(1, Ordering::Relaxed);
        self.lock().insert(id, activity);
        Serving {
            slots: self.clone(),
            id,
        }
    }

    /// Asks the evictable connection idle the longest to close; false if
    /// there is none.
    fn evict_one(&self) -> bool {
        let serving = self.lock();
        let oldest = serving
            .values()
            .filter(|a| a.evictable())
            .min_by_key(|a| a.since());
        match oldest {
            Some(a) => {
                a.evict();
                true
            }
            None => false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[tokio::test(start_paused = true)]
    async fn at_the_limit_the_longest_idle_connection_makes_room() {
        let slots = Slots::new(2);
        let (a, b) = (Arc::new(Activity::new()), Arc::new(Activity::new()));
        let (sa, sb) = (slots.acquire().await, slots.acquire().await);
        let (_ra, _rb) = (slots.serving(a.clone()), slots.serving(b.clone()));
        assert_eq!(slots.open(), 2);
        tokio::time::advance(Duration::from_secs(1)).await;
        b.request_started(); // b is busy; a has waited longest for a head
        let s2 = slots.clone();
        let third = tokio::spawn(async move { s2.acquire().await });
        tokio::time::timeout(Duration::from_secs(1), a.evicted())
            .await
            .expect("a was asked to close");
        assert!(!third.is_finished(), "no slot until a's is free");
        drop(sa);
        let _sc = third.await.unwrap();
        assert_eq!(slots.open(), 2);
        drop(sb);
        assert_eq!(slots.open(), 1);
    }
}

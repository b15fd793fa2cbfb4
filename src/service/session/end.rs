//! Why a session's sockets and simulation end, and the signal they wait on.
//!
//! Every socket's loop polls its session's end on every wake-up, that is on
//! every frame. A waiter here costs a lock-free waker registration and an
//! atomic load per poll (a `watch` receiver's `changed()` takes its
//! channel's waiter-list lock on every poll: 2 % of the server's CPU at
//! 1,000 sessions, profiled). The signal is set at most twice in a
//! session's life, so setting it may take a lock.

use std::future::Future;
use std::pin::Pin;
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, Mutex, Weak};
use std::task::{Context, Poll};

use futures_util::task::AtomicWaker;

/// Why a session's sockets end under them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// The session was deleted.
    Deleted,
    /// The server is shutting down.
    Stopping,
    /// Another node of the cluster serves the session now (or will).
    Moved,
}

const NONE: u8 = 0;
const DELETED: u8 = 1;
const STOPPING: u8 = 2;
const MOVED: u8 = 3;

/// A session's end: unset until the session is deleted or the server stops.
#[derive(Default)]
pub struct EndSignal {
    why: AtomicU8,
    /// The wakers of the [`Ended`] futures alive (dead ones pruned as new
    /// ones come).
    waiters: Mutex<Vec<Weak<AtomicWaker>>>,
}

impl EndSignal {
    /// Why the session ended, if it has.
    pub fn get(&self) -> Option<End> {
        match self.why.load(Ordering::SeqCst) {
            DELETED => Some(End::Deleted),
            STOPPING => Some(End::Stopping),
            MOVED => Some(End::Moved),
            _ => None,
        }
    }

    /// The session was deleted (a stop before is overridden: deleted it is).
    pub fn delete(&self) {
        self.why.store(DELETED, Ordering::SeqCst);
        self.wake_all();
    }

    /// The server is stopping; nothing changes for a session that ended.
    pub fn stop(&self) {
        self.end_unless_ended(STOPPING);
    }

    /// The session moved to another node; nothing changes for one that ended.
    pub fn moved(&self) {
        self.end_unless_ended(MOVED);
    }

    fn end_unless_ended(&self, why: u8) {
        if self
            .why
            .compare_exchange(NONE, why, Ordering::SeqCst, Ordering::SeqCst)
            .is_ok()
        {
            self.wake_all();
        }
    }

    /// A future that resolves to why the session ended, at once if it has.
    pub fn wait(self: &Arc<Self>) -> Ended {
        let waker = Arc::new(AtomicWaker::new());
        let mut waiters = self.waiters.lock().unwrap_or_else(|e| e.into_inner());
        waiters.retain(|w| w.strong_count() > 0);
        waiters.push(Arc::downgrade(&waker));
        Ended {
            signal: self.clone(),
            waker,
        }
    }

    fn wake_all(&self) {
        let waiters = self.waiters.lock().unwrap_or_else(|e| e.into_inner());
        for w in waiters.iter().filter_map(Weak::upgrade) {
            w.wake();
        }
    }
}

/// Resolves to why the session ended (see [`EndSignal::wait`]). Polling it
/// again after it is ready gives the same answer.
pub struct Ended {
    signal: Arc<EndSignal>,
    waker: Arc<AtomicWaker>,
}

impl Ended {
    /// Why the session ended, if it has (without waiting).
    pub fn get(&self) -> Option<End> {
        self.signal.get()
    }
}

impl Future for Ended {
    type Output = End;

    fn poll(self: Pin<&mut Self>, cx: &mut Context<'_>) -> Poll<End> {
        // Registered before the check: a signal set after the check wakes
        // this waker (the setter stores, then wakes).
        self.waker.register(cx.waker());
        match self.signal.get() {
            Some(why) => Poll::Ready(why),
            None => Poll::Pending,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use futures_util::FutureExt;
    use std::time::Duration;

    #[test]
    fn deletion_overrides_a_stop_and_a_stop_never_overrides_deletion() {
        let s = Arc::new(EndSignal::default());
        assert_eq!(s.get(), None);
        s.stop();
        assert_eq!(s.get(), Some(End::Stopping));
        s.delete();
        assert_eq!(s.get(), Some(End::Deleted));
        s.stop();
        assert_eq!(s.get(), Some(End::Deleted));
    }

    #[test]
    fn a_waiter_made_after_the_end_is_ready_at_once() {
        let s = Arc::new(EndSignal::default());
        s.delete();
        assert_eq!(s.wait().now_or_never(), Some(End::Deleted));
    }

    #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
    async fn every_waiter_is_woken_and_dead_ones_are_pruned() {
        let s = Arc::new(EndSignal::default());
        let tasks: Vec<_> = (0..64)
            .map(|_| {
                let w = s.wait();
                tokio::spawn(w)
            })
            .collect();
        // Waiters that went away leave no trace behind.
        for _ in 0..1000 {
            drop(s.wait());
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
        let mut pending = s.wait();
        assert_eq!((&mut pending).now_or_never(), None);
        assert!(s.waiters.lock().unwrap().len() <= 64 + 2, "pruned");
        s.stop();
        for t in tasks {
            let why = tokio::time::timeout(Duration::from_secs(5), t)
                .await
                .expect("woken")
                .unwrap();
            assert_eq!(why, End::Stopping);
        }
        assert_eq!(pending.await, End::Stopping);
    }
}

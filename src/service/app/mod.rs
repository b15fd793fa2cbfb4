//! The server's state, shared by every handler and task: configuration,
//! registry, metrics, store, the shutdown signal and the count of open
//! sockets and tasks. [`create`]: making and deleting sessions; [`open`]:
//! the state restored from the store, and its snapshots at shutdown;
//! [`cluster`]: sessions taken over and let go by a cluster's node;
//! [`list`]: the session list, a page at a time.

pub mod cluster;
pub mod create;
pub mod list;
pub mod open;

pub use create::{CreateError, Durability};
pub use open::{open, snapshot_all};

use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use tokio::sync::{Notify, watch};

use crate::service::config::Config;
use crate::service::limits::frames::FrameBudget;
use crate::service::ops::metrics::Metrics;
use crate::service::session::registry::Registry;
use crate::service::store::Store;

/// Shared server state (cheap to clone).
#[derive(Clone)]
pub struct App(Arc<Inner>);

/// What [`App`] holds.
pub struct Inner {
    /// The limits and switches.
    pub config: Config,
    /// The sessions.
    pub registry: Registry,
    /// The metrics.
    pub metrics: Arc<Metrics>,
    /// When the server started.
    pub started: Instant,
    /// The durable store (`--data-dir`).
    pub store: Option<Store>,
    /// What all WebSockets may hold for messages still arriving.
    pub frame_budget: Arc<FrameBudget>,
    shutdown: watch::Sender<bool>,
    /// A cluster's node takes one session over at a time.
    takeovers: tokio::sync::Mutex<()>,
    tasks: AtomicUsize,
    idle: Notify,
}

impl std::ops::Deref for App {
    type Target = Inner;
    fn deref(&self) -> &Inner {
        &self.0
    }
}

impl App {
    /// A server state with no session.
    pub fn new(config: Config) -> Self {
        Self::with_store(config, None)
    }

    /// A server state with no session, whose sessions go to `store`.
    pub fn with_store(config: Config, store: Option<Store>) -> Self {
        Self(Arc::new(Inner {
            store,
            frame_budget: FrameBudget::new(config.max_partial_frame_bytes),
            registry: Registry::new(config.max_sessions, config.max_sessions_memory_mb),
            config,
            metrics: Arc::new(Metrics::default()),
            started: Instant::now(),
            shutdown: watch::channel(false).0,
            takeovers: tokio::sync::Mutex::new(()),
            tasks: AtomicUsize::new(0),
            idle: Notify::new(),
        }))
    }

    /// A receiver that changes to `true` when the server shuts down.
    pub fn shutdown_signal(&self) -> watch::Receiver<bool> {
        self.shutdown.subscribe()
    }

    /// Whether the server is shutting down.
    pub fn shutting_down(&self) -> bool {
        *self.shutdown.borrow()
    }

    /// Tells every socket and simulation to finish: the flag first, then
    /// each session (a session added after the flag sees the flag).
    pub fn begin_shutdown(&self) {
        self.shutdown.send_replace(true);
        for s in self.registry.list() {
            s.stop();
        }
    }

    /// Counts a socket or simulation task as running until the guard drops.
    pub fn task(&self) -> TaskGuard {
        self.tasks.fetch_add(1, Ordering::SeqCst);
        TaskGuard(self.clone())
    }

    /// Sockets and simulations running now.
    pub fn tasks(&self) -> usize {
        self.tasks.load(Ordering::SeqCst)
    }

    /// Waits until every counted task has ended, or `limit` has passed.
    pub async fn wait_for_tasks(&self, limit: Duration) -> bool {
        let deadline = tokio::time::Instant::now() + limit;
        loop {
            let notified = self.idle.notified();
            if self.tasks.load(Ordering::SeqCst) == 0 {
                return true;
            }
            if tokio::time::timeout_at(deadline, notified).await.is_err() {
                return self.tasks.load(Ordering::SeqCst) == 0;
            }
        }
    }
}

/// Keeps a task counted (see [`App::task`]).
pub struct TaskGuard(App);

impl Drop for TaskGuard {
    fn drop(&mut self) {
        if self.0.tasks.fetch_sub(1, Ordering::SeqCst) == 1 {
            self.0.idle.notify_waiters();
        }
    }
}

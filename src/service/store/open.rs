//! Opening the store: its backend, every session in it (live and
//! quarantined), and what goes wrong, before the writer starts.

use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

use super::backend::{Backend, StoredSession};
use super::error::OpenError;
use super::postgres::Postgres;
use super::quarantine::Quarantined;
use super::redb::Redb;
use super::{Msg, Store, writer};

/// A store opened and read, its writer not started yet: sessions are
/// restored (with a [`Store`] handle whose commands wait for the writer),
/// damaged ones quarantined or released, then [`Opened::start`].
pub struct Opened {
    backend: Box<dyn Backend>,
    rx: mpsc::Receiver<Msg>,
    store: Store,
    /// The live sessions as stored.
    pub sessions: Vec<StoredSession>,
    /// The quarantined sessions as stored (each is tried again at a start).
    pub quarantined: Vec<StoredSession>,
    entries: Vec<Quarantined>,
}

impl Opened {
    /// Opens (or creates) the redb database at `path` and reads every session.
    pub fn new(path: &Path) -> Result<Self, OpenError> {
        Self::with(Box::new(Redb::open(path)?))
    }

    /// Connects to the PostgreSQL database at `url` (creating or migrating
    /// its schema) and reads every session. Called on a runtime's thread
    /// (the driver's connections run on that runtime).
    pub fn postgres(url: &str) -> Result<Self, OpenError> {
        Self::with(Box::new(Postgres::connect(url)?))
    }

    /// Reads every session of `backend`.
    pub fn with(mut backend: Box<dyn Backend>) -> Result<Self, OpenError> {
        let sessions = backend.load(false)?;
        let quarantined = backend.load(true)?;
        let entries = backend.quarantine_entries()?;
        let (tx, rx) = mpsc::channel();
        Ok(Self {
            backend,
            rx,
            store: Store::unstarted(tx),
            sessions,
            quarantined,
            entries,
        })
    }

    /// The handle sessions are restored with.
    pub fn store(&self) -> &Store {
        &self.store
    }

    /// Where the store is, for messages.
    pub fn place(&self) -> String {
        self.backend.place()
    }

    /// Why session `id` was quarantined, if it was.
    pub fn reason(&self, id: &str) -> Option<&Quarantined> {
        self.entries.iter().find(|q| q.id == id)
    }

    /// Sets live session `q.id` aside in the quarantine.
    pub fn quarantine(&mut self, q: Quarantined) -> Result<(), OpenError> {
        self.backend.quarantine(&q)?;
        self.entries.retain(|e| e.id != q.id);
        self.entries.push(q);
        Ok(())
    }

    /// Serves quarantined session `id` again.
    pub fn release(&mut self, id: &str) -> Result<(), OpenError> {
        self.backend.release(id)?;
        self.entries.retain(|e| e.id != id);
        Ok(())
    }

    /// Starts the writer with the given commit interval.
    pub fn start(mut self, commit_interval: Duration) -> Result<Store, OpenError> {
        let live = self.backend.live_ids()?;
        let (backend, rx, health) = (self.backend, self.rx, self.store.0.health.clone());
        let join = std::thread::Builder::new()
            .name("sved-store".into())
            .spawn(move || writer(backend, rx, commit_interval, live, health))
            .map_err(OpenError::Writer)?;
        self.store.started(join, self.entries);
        Ok(self.store)
    }
}

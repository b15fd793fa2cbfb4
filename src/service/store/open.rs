//! Opening the store: its backend, every session in it (live and
//! quarantined), and what goes wrong, before the writer starts.

use std::path::Path;
use std::sync::mpsc;
use std::time::Duration;

use super::backend::{Backend, StoredSession};
use super::error::OpenError;
use super::postgres::leases::Leases;
use super::postgres::{Node, Postgres};
use super::quarantine::Quarantined;
use super::redb::Redb;
use super::writer::writer;
use super::{Msg, Store};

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
    /// its schema) and reads every session; as a cluster's `node`, none:
    /// a node restores a session when it takes its lease. Called on a
    /// runtime's thread (the driver's connections run on that runtime).
    pub fn postgres(url: &str, node: Option<Node>) -> Result<Self, OpenError> {
        let pg = Postgres::connect(url, node)?;
        match pg.leases() {
            None => Self::with(Box::new(pg)),
            Some(leases) => {
                let mut opened = Self::unread(Box::new(pg), Some(leases));
                opened.entries = opened.backend.quarantine_entries()?;
                Ok(opened)
            }
        }
    }

    /// Reads every session of `backend`.
    pub fn with(backend: Box<dyn Backend>) -> Result<Self, OpenError> {
        let mut opened = Self::unread(backend, None);
        opened.sessions = opened.backend.load(false)?;
        opened.quarantined = opened.backend.load(true)?;
        opened.entries = opened.backend.quarantine_entries()?;
        Ok(opened)
    }

    fn unread(backend: Box<dyn Backend>, leases: Option<Leases>) -> Self {
        let (tx, rx) = mpsc::channel();
        Self {
            backend,
            rx,
            store: Store::unstarted(tx, leases),
            sessions: Vec::new(),
            quarantined: Vec::new(),
            entries: Vec::new(),
        }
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

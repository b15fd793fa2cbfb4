//! The session registry: id to session. Its lock is held only to look a
//! session up, add or remove one; samples go to the session's own lock.

use std::collections::HashMap;
use std::sync::{Arc, RwLock, RwLockReadGuard, RwLockWriteGuard};

use crate::service::limits::memory::MemoryBudget;
use crate::service::session::live::Session;
use crate::wire::session::Kind;

/// Why the registry refused a session, or found none.
#[derive(Debug, thiserror::Error)]
pub enum RegistryError {
    /// `--max-sessions` is reached.
    #[error("the server already holds {0} sessions (its --max-sessions); delete one first")]
    Full(usize),
    /// The sessions' memory budget would be passed.
    #[error(
        "the server's memory budget for sessions ({max_mb} MiB, --max-sessions-memory-mb) is \
         reached (this session would hold up to {needs_kib} KiB); delete a session first"
    )]
    MemoryBudget {
        /// The budget.
        max_mb: u64,
        /// What the new session would hold.
        needs_kib: u64,
    },
    /// A new random id met an existing one (2^-64 per pair).
    #[error("session id collision; try again")]
    Collision,
    /// No session has this id.
    #[error("no session with id {0:?}")]
    NotFound(String),
}

/// All sessions of the server, within a count and a memory budget.
pub struct Registry {
    map: RwLock<HashMap<String, Arc<Session>>>,
    max: usize,
    memory: MemoryBudget,
}

impl Registry {
    /// An empty registry holding at most `max` sessions and `memory_mb` MiB of them.
    pub fn new(max: usize, memory_mb: u64) -> Self {
        Self {
            map: RwLock::new(HashMap::new()),
            max,
            memory: MemoryBudget::new(memory_mb),
        }
    }

    /// The sessions' memory budget.
    pub fn memory(&self) -> &MemoryBudget {
        &self.memory
    }

    // A panic while holding the lock cannot leave the map half-changed.
    fn read(&self) -> RwLockReadGuard<'_, HashMap<String, Arc<Session>>> {
        self.map.read().unwrap_or_else(|e| e.into_inner())
    }

    fn write(&self) -> RwLockWriteGuard<'_, HashMap<String, Arc<Session>>> {
        self.map.write().unwrap_or_else(|e| e.into_inner())
    }

    /// Adds a session, unless the registry is full or its memory budget
    /// would be passed.
    pub fn insert(&self, s: Arc<Session>) -> Result<(), RegistryError> {
        let mut map = self.write();
        if map.len() >= self.max {
            return Err(RegistryError::Full(self.max));
        }
        if map.contains_key(&s.id) {
            return Err(RegistryError::Collision);
        }
        if !self.memory.reserve(s.bytes()) {
            return Err(RegistryError::MemoryBudget {
                max_mb: self.memory.max_mb(),
                needs_kib: s.bytes() >> 10,
            });
        }
        map.insert(s.id.clone(), s);
        Ok(())
    }

    /// Adds a session read back from the store (the limits do not apply).
    pub fn restore(&self, s: Arc<Session>) {
        self.memory.force(s.bytes());
        if let Some(old) = self.write().insert(s.id.clone(), s) {
            self.memory.release(old.bytes());
        }
    }

    /// Sets what `s` holds to `bytes` (its model changed): the difference
    /// reserved in (or given back to) the memory budget, unless that would
    /// pass it. A session no longer registered just takes the new figure.
    pub fn resize(&self, s: &Session, bytes: u64) -> Result<(), RegistryError> {
        let map = self.write();
        let old = s.bytes();
        let registered = map.get(&s.id).is_some_and(|r| std::ptr::eq(&**r, s));
        if registered && bytes > old && !self.memory.reserve(bytes - old) {
            return Err(RegistryError::MemoryBudget {
                max_mb: self.memory.max_mb(),
                needs_kib: bytes >> 10,
            });
        }
        if registered && bytes < old {
            self.memory.release(old - bytes);
        }
        s.set_bytes(bytes);
        Ok(())
    }

    /// The session with this id.
    pub fn get(&self, id: &str) -> Result<Arc<Session>, RegistryError> {
        self.read()
            .get(id)
            .cloned()
            .ok_or_else(|| RegistryError::NotFound(id.to_string()))
    }

    /// Removes the session and closes it (sockets, simulation).
    pub fn remove(&self, id: &str) -> Option<Arc<Session>> {
        let s = {
            // What it holds read under the lock, as `resize` changes it.
            let mut map = self.write();
            let s = map.remove(id);
            if let Some(s) = &s {
                self.memory.release(s.bytes());
            }
            s
        };
        if let Some(s) = &s {
            s.close();
        }
        s
    }

    /// Removes session `id` without deleting it (it moves to another node):
    /// its sockets are told so.
    pub fn let_go(&self, id: &str) -> Option<Arc<Session>> {
        let s = self.write().remove(id);
        if let Some(s) = &s {
            self.memory.release(s.bytes());
            s.moved();
        }
        s
    }

    /// Every session, oldest first.
    pub fn list(&self) -> Vec<Arc<Session>> {
        let mut v: Vec<_> = self.read().values().cloned().collect();
        v.sort_by(|a, b| a.created_at.cmp(&b.created_at).then(a.id.cmp(&b.id)));
        v
    }

    /// Number of sessions of each kind: (estimator, simulation).
    pub fn count_by_kind(&self) -> (usize, usize) {
        self.read().values().fold((0, 0), |(e, s), x| match x.kind {
            Kind::Estimator => (e + 1, s),
            Kind::Simulation => (e, s + 1),
        })
    }

    /// Number of sessions.
    pub fn len(&self) -> usize {
        self.read().len()
    }

    /// Whether there is no session.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

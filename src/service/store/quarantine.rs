//! Quarantine: a session whose records do not parse or do not restore is
//! set aside in the store, byte for byte, with the reason, at start, so that
//! the server serves the others. Nothing is deleted: each start tries the
//! quarantined sessions again and moves back any that restores now (a bug
//! fixed, a limit raised); `GET /v1/quarantine` and the log list the others.
//! Each backend keeps the records its own way; the entry is the same JSON.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::service::ops::time::rfc3339;

/// One quarantined session.
#[derive(Clone, Debug, PartialEq)]
pub struct Quarantined {
    /// Its id.
    pub id: String,
    /// Why its records could not be restored.
    pub reason: String,
    /// When it was quarantined.
    pub since: SystemTime,
}

/// The `quarantine` table's value.
#[derive(Serialize, Deserialize)]
struct EntryJson {
    reason: String,
    quarantined_at_ns: u64,
}

impl Quarantined {
    /// Session `id`, quarantined now for `reason`.
    pub fn now(id: &str, reason: String) -> Self {
        Self {
            id: id.to_string(),
            reason,
            since: SystemTime::now(),
        }
    }

    /// Its entry in `GET /v1/quarantine`.
    pub fn json(&self) -> Value {
        json!({"id": self.id, "reason": self.reason, "quarantined_at": rfc3339(self.since)})
    }

    /// Its entry as stored.
    pub(super) fn to_bytes(&self) -> Vec<u8> {
        let ns = self
            .since
            .duration_since(UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos() as u64);
        serde_json::to_vec(&EntryJson {
            reason: self.reason.clone(),
            quarantined_at_ns: ns,
        })
        .unwrap_or_default()
    }

    /// The entry of `id`; one that does not parse says so in its reason.
    pub(super) fn from_bytes(id: &str, bytes: &[u8]) -> Self {
        let (reason, since) = match serde_json::from_slice::<EntryJson>(bytes) {
            Ok(e) => (
                e.reason,
                UNIX_EPOCH + Duration::from_nanos(e.quarantined_at_ns),
            ),
            Err(e) => (
                format!("(its quarantine entry does not parse: {e})"),
                UNIX_EPOCH,
            ),
        };
        Self {
            id: id.to_string(),
            reason,
            since,
        }
    }
}

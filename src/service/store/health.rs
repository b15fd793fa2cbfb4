//! Whether the store can commit, as its writer last found: `/healthz` and
//! `/readyz` report it. redb refuses every transaction after an I/O error
//! ("Previous I/O error occurred") until the database is opened again, so
//! one failed commit (a full disk) leaves every later write failing: the
//! server then needs a restart, and says so.

use std::sync::Mutex;
use std::time::SystemTime;

use serde_json::{Value, json};

use crate::service::ops::time::rfc3339;

/// Why the store cannot commit.
#[derive(Clone, Debug, PartialEq)]
pub struct Failure {
    /// The latest commit's error.
    pub error: String,
    /// When the first of the failed commits in a row failed.
    pub since: SystemTime,
    /// Commits failed in a row.
    pub failed_commits: u64,
}

/// What the store can do now.
#[derive(Clone, Debug, PartialEq)]
pub enum StoreState {
    /// Its last commit succeeded (or none has been tried).
    Ok,
    /// Its last commit failed.
    Failed(Failure),
    /// Its writer has stopped (closed at shutdown, or ended by a bug).
    Stopped,
}

impl StoreState {
    /// Whether the store accepts writes.
    pub fn can_commit(&self) -> bool {
        matches!(self, StoreState::Ok)
    }

    /// The `store` fields of `/healthz` and `/readyz`.
    pub fn json(&self) -> Value {
        match self {
            StoreState::Ok => json!({"store": "ok"}),
            StoreState::Stopped => json!({
                "store": "failed",
                "store_error": "the store's writer has stopped",
            }),
            StoreState::Failed(f) => json!({
                "store": "failed",
                "store_error": f.error,
                "store_failed_since": rfc3339(f.since),
                "store_failed_commits": f.failed_commits,
            }),
        }
    }
}

/// The writer's record of its commits (shared with every store handle).
#[derive(Debug, Default)]
pub struct Health(Mutex<Option<Failure>>);

impl Health {
    fn lock(&self) -> std::sync::MutexGuard<'_, Option<Failure>> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A commit succeeded.
    pub fn committed(&self) {
        let mut f = self.lock();
        if f.is_some() {
            tracing::info!("the store commits again");
            *f = None;
        }
    }

    /// A commit failed with `error`.
    pub fn failed(&self, error: &str) {
        let mut f = self.lock();
        match f.as_mut() {
            Some(f) => {
                f.error = error.to_string();
                f.failed_commits += 1;
            }
            None => {
                *f = Some(Failure {
                    error: error.to_string(),
                    since: SystemTime::now(),
                    failed_commits: 1,
                })
            }
        }
    }

    /// The failure, while commits fail.
    pub fn failure(&self) -> Option<Failure> {
        self.lock().clone()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_commit_is_reported_until_one_succeeds() {
        let h = Health::default();
        assert_eq!(h.failure(), None);
        h.failed("disk full");
        h.failed("Previous I/O error occurred");
        let f = h.failure().unwrap();
        assert_eq!(
            (f.error.as_str(), f.failed_commits),
            ("Previous I/O error occurred", 2)
        );
        let v = StoreState::Failed(f).json();
        assert_eq!(v["store"], "failed");
        assert_eq!(v["store_failed_commits"], 2);
        assert!(v["store_failed_since"].as_str().unwrap().ends_with('Z'));
        h.committed();
        assert_eq!(h.failure(), None);
        assert!(StoreState::Ok.can_commit() && !StoreState::Stopped.can_commit());
    }
}

//! The store's contract, on both backends: the embedded redb file and
//! PostgreSQL (a server of the tests' own, `support::postgres`).
//!
//! - [`contract`]: the store's handle and its opening, in this process;
//! - [`postgres`]: the binary on PostgreSQL: bad configuration at start, a
//!   database that goes away while it runs;
//! - [`cluster`]: nodes on one database: a node's death, and a paused node
//!   fenced off.

mod cluster;
mod contract;
mod fencing;
mod postgres;

use std::path::PathBuf;

use crate::support::store::{Backend, OpenError, Opened, Postgres, StoreStats};

/// Where a test's sessions are kept.
pub(crate) enum Backing {
    /// A redb file in a temporary directory.
    Redb(tempfile::TempDir),
    /// A fresh database on the tests' PostgreSQL server (its URL), and a
    /// directory for the server's log.
    Postgres(String, tempfile::TempDir),
}

impl Backing {
    pub(crate) fn redb() -> Self {
        Backing::Redb(tempfile::tempdir().expect("tempdir"))
    }

    /// A fresh database (the server starts on first use: off the runtime).
    pub(crate) async fn postgres() -> Self {
        let url = crate::support::postgres::fresh_database().await;
        Backing::Postgres(url, tempfile::tempdir().expect("tempdir"))
    }

    /// A directory for the server's log (and, with redb, its store).
    pub(crate) fn dir(&self) -> PathBuf {
        match self {
            Backing::Redb(d) => d.path().to_path_buf(),
            Backing::Postgres(_, d) => d.path().to_path_buf(),
        }
    }

    /// `sved serve`'s arguments for this store.
    pub(crate) fn args(&self) -> Vec<String> {
        match self {
            Backing::Redb(d) => vec!["--data-dir".into(), d.path().display().to_string()],
            Backing::Postgres(url, _) => vec!["--store".into(), url.clone()],
        }
    }

    /// The store's file or URL, owned (for a blocking task).
    fn at(&self) -> At {
        match self {
            Backing::Redb(d) => At::File(d.path().join(crate::support::store::FILE_NAME)),
            Backing::Postgres(url, _) => At::Url(url.clone()),
        }
    }

    /// Opens the store (as a server would, off the runtime's workers).
    pub(crate) async fn open(&self) -> Result<Opened, OpenError> {
        let at = self.at();
        tokio::task::spawn_blocking(move || match at {
            At::File(file) => Opened::new(&file),
            At::Url(url) => Opened::postgres(&url, None),
        })
        .await
        .expect("open task")
    }

    /// The store's entries (no server may hold a redb file open).
    pub(crate) async fn stats(&self) -> StoreStats {
        let at = self.at();
        tokio::task::spawn_blocking(move || match at {
            At::File(file) => crate::support::store::stats(&file).expect("stats"),
            At::Url(url) => Postgres::connect(&url, None)
                .expect("connect")
                .stats()
                .expect("stats"),
        })
        .await
        .expect("stats task")
    }
}

/// Where a [`Backing`]'s store is.
enum At {
    File(PathBuf),
    Url(String),
}

/// A test of the store's contract run on both backends: `on_both!(name)`
/// makes the tests `name::redb` and `name::postgres` of `async fn
/// name(Backing)`.
macro_rules! on_both {
    ($($name:ident),* $(,)?) => {$(
        mod $name {
            use $crate::stores::Backing;

            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn redb() {
                super::$name(Backing::redb()).await
            }

            #[tokio::test(flavor = "multi_thread", worker_threads = 2)]
            async fn postgres() {
                super::$name(Backing::postgres().await).await
            }
        }
    )*};
}
pub(crate) use on_both;

//! The PostgreSQL backend (`--store postgres://...`): the same contract as
//! the redb file, in a database several nodes can share. Driven by
//! tokio-postgres through a deadpool connection pool; the writer thread
//! runs each transaction to completion on the server's runtime
//! ([`Handle::block_on`]), so the connections live there.
//!
//! - [`schema`]: the tables, created and migrated at start (versioned);
//!   [`leases`]: a cluster node's leases on its sessions; [`list`]: the
//!   cluster's session list; `write`: a group's writes, fenced; [`error`]:
//!   what goes wrong.
//!
//! A commit is one transaction (`synchronous_commit` as the database sets
//! it: on by default, the WAL flushed before COMMIT returns). The appends
//! of a group go in one statement (`unnest` of arrays). A connection that
//! breaks is dropped by the pool and a new one made for the next commit,
//! so the store commits again once the database is back.

pub mod error;
pub mod leases;
pub mod list;
pub mod schema;
mod write;

use std::collections::{HashMap, HashSet};
use std::time::Duration;

use deadpool_postgres::{Manager, ManagerConfig, Pool, RecyclingMethod, Runtime, Transaction};
use tokio::runtime::Handle;
use tokio_postgres::{Config, IsolationLevel, NoTls};

use super::backend::{Backend, Fenced, Op, StoreStats, StoredSession};
use super::error::{CommitError, OpenError};
use super::quarantine::Quarantined;
pub use error::{PgError, PostgresOpenError};
use schema::Migrated;

/// Longest wait for a connection, and for one transaction.
const TIMEOUT: Duration = Duration::from_secs(10);
/// Connections in the pool.
const POOL_SIZE: usize = 4;

/// A cluster's node: its name in the leases, and how long a lease lasts
/// unless renewed.
#[derive(Clone, Debug)]
pub struct Node {
    /// The node's name (`--node`), unique in the cluster.
    pub name: String,
    /// The lease period (`--lease-ms`).
    pub lease: Duration,
}

/// A PostgreSQL database as the store's backend.
pub struct Postgres {
    pool: Pool,
    runtime: Handle,
    target: String,
    node: Option<Node>,
}

impl Postgres {
    /// Connects to `url` and brings its schema to [`schema::VERSION`]; as a
    /// cluster's `node` if one is given (its writes fenced by its leases).
    /// Called from a thread of a tokio runtime, not from inside a task.
    pub fn connect(url: &str, node: Option<Node>) -> Result<Self, PostgresOpenError> {
        let mut config: Config = url.parse().map_err(PostgresOpenError::Url)?;
        if config.get_connect_timeout().is_none() {
            config.connect_timeout(TIMEOUT);
        }
        config.application_name("sved");
        let target = target(&config);
        let place = target.clone();
        let unreachable = move |source| PostgresOpenError::Unreachable {
            target: place.clone(),
            source,
        };
        let runtime = Handle::try_current().map_err(|_| unreachable(PgError::NoRuntime))?;
        let manager = Manager::from_config(
            config,
            NoTls,
            ManagerConfig {
                recycling_method: RecyclingMethod::Fast,
            },
        );
        let pool = Pool::builder(manager)
            .max_size(POOL_SIZE)
            .runtime(Runtime::Tokio1)
            .wait_timeout(Some(TIMEOUT))
            .create_timeout(Some(TIMEOUT))
            .recycle_timeout(Some(TIMEOUT))
            .build()
            .expect("a pool with a runtime and timeouts builds");
        let pg = Self {
            pool,
            runtime,
            target,
            node,
        };
        let migrated = pg
            .run(async |pool: &Pool| {
                let mut client = pool.get().await?;
                schema::migrate(&mut client).await
            })
            .map_err(unreachable)?;
        match migrated {
            Migrated::Unknown(found) => Err(PostgresOpenError::SchemaVersion {
                target: pg.target.clone(),
                found,
                known: schema::VERSION,
            }),
            Migrated::From(v) => {
                tracing::info!(target = %pg.target, from = v, to = schema::VERSION,
                    "PostgreSQL store schema migrated");
                Ok(pg)
            }
            Migrated::Current => Ok(pg),
        }
    }

    /// The node's leases, if this is a cluster's node.
    pub fn leases(&self) -> Option<leases::Leases> {
        let node = self.node.clone()?;
        Some(leases::Leases::new(self.pool.clone(), node))
    }

    /// Runs `f` on the runtime to completion, within [`TIMEOUT`].
    fn run<T>(&self, f: impl AsyncFnOnce(&Pool) -> Result<T, PgError>) -> Result<T, PgError> {
        let pool = &self.pool;
        self.runtime.block_on(async {
            tokio::time::timeout(TIMEOUT, f(pool))
                .await
                .unwrap_or(Err(PgError::Timeout(TIMEOUT)))
        })
    }

    fn read<T>(
        &self,
        what: &'static str,
        f: impl AsyncFnOnce(&Pool) -> Result<T, PgError>,
    ) -> Result<T, OpenError> {
        self.run(f).map_err(|source| {
            OpenError::Postgres(PostgresOpenError::Read {
                what,
                target: self.target.clone(),
                source,
            })
        })
    }
}

/// `host:port/database` of `config`, for messages (no user, no password).
fn target(config: &Config) -> String {
    use tokio_postgres::config::Host;
    let host = match config.get_hosts().first() {
        Some(Host::Tcp(h)) => h.clone(),
        Some(Host::Unix(p)) => p.display().to_string(),
        None => "localhost".into(),
    };
    let port = config.get_ports().first().copied().unwrap_or(5432);
    let db = config
        .get_dbname()
        .or(config.get_user())
        .unwrap_or("postgres");
    format!("{host}:{port}/{db}")
}

fn seq(seq: u64) -> Result<i64, PgError> {
    i64::try_from(seq).map_err(|_| PgError::SeqRange(seq))
}

impl Backend for Postgres {
    fn place(&self) -> String {
        self.target.clone()
    }

    fn commit(&mut self, ops: &[Op<'_>]) -> Result<Fenced, CommitError> {
        let node = self.node.as_ref();
        self.run(async |pool: &Pool| {
            let mut client = pool.get().await?;
            if write::appends_only(ops) {
                return write::write_appends(&client, node, ops).await;
            }
            let txn = client.transaction().await?;
            let fenced = write::write(&txn, node, ops).await?;
            txn.commit().await?;
            Ok(fenced)
        })
        .map_err(CommitError::Postgres)
    }

    fn load(&mut self, quarantined: bool) -> Result<Vec<StoredSession>, OpenError> {
        self.read("reading", async |pool: &Pool| {
            let mut client = pool.get().await?;
            let txn = client
                .build_transaction()
                .isolation_level(IsolationLevel::RepeatableRead)
                .read_only(true)
                .start()
                .await?;
            let out = load(&txn, quarantined).await?;
            txn.commit().await?;
            Ok(out)
        })
    }

    fn live_ids(&mut self) -> Result<HashSet<String>, OpenError> {
        self.read("reading", async |pool: &Pool| {
            let client = pool.get().await?;
            let rows = client
                .query("SELECT id FROM sved_sessions WHERE quarantine IS NULL", &[])
                .await?;
            Ok(rows.iter().map(|r| r.get(0)).collect())
        })
    }

    fn quarantine_entries(&mut self) -> Result<Vec<Quarantined>, OpenError> {
        self.read("reading", async |pool: &Pool| {
            let client = pool.get().await?;
            let rows = client
                .query(
                    "SELECT id, quarantine FROM sved_sessions WHERE quarantine IS NOT NULL \
                     ORDER BY id",
                    &[],
                )
                .await?;
            Ok(rows
                .iter()
                .map(|r| Quarantined::from_bytes(r.get(0), r.get(1)))
                .collect())
        })
    }

    fn quarantine(&mut self, q: &Quarantined) -> Result<(), OpenError> {
        let entry = q.to_bytes();
        self.read("quarantining a session in", async |pool: &Pool| {
            let client = pool.get().await?;
            client
                .execute(
                    "UPDATE sved_sessions SET quarantine = $2 WHERE id = $1",
                    &[&q.id, &entry],
                )
                .await?;
            Ok(())
        })
    }

    fn release(&mut self, id: &str) -> Result<(), OpenError> {
        self.read("releasing a session in", async |pool: &Pool| {
            let client = pool.get().await?;
            client
                .execute(
                    "UPDATE sved_sessions SET quarantine = NULL WHERE id = $1",
                    &[&id],
                )
                .await?;
            Ok(())
        })
    }

    fn stats(&mut self) -> Result<StoreStats, OpenError> {
        self.read("counting", async |pool: &Pool| {
            let client = pool.get().await?;
            let row = client
                .query_one(
                    "WITH live AS (SELECT id FROM sved_sessions WHERE quarantine IS NULL)
                     SELECT (SELECT count(*) FROM live),
                            (SELECT count(*) FROM sved_log JOIN live USING (id)),
                            (SELECT count(*) FROM sved_snapshots JOIN live USING (id))",
                    &[],
                )
                .await?;
            let n = |i: usize| row.get::<_, i64>(i) as u64;
            Ok(StoreStats {
                sessions: n(0),
                log: n(1),
                snapshots: n(2),
            })
        })
    }
}

/// Every live (or quarantined) session with its snapshot and log.
async fn load(txn: &Transaction<'_>, quarantined: bool) -> Result<Vec<StoredSession>, PgError> {
    let which = if quarantined { "NOT NULL" } else { "NULL" };
    let sessions = txn
        .query(
            &format!(
                "SELECT id, record FROM sved_sessions WHERE quarantine IS {which} ORDER BY id"
            ),
            &[],
        )
        .await?;
    let mut out: Vec<StoredSession> = sessions
        .iter()
        .map(|r| StoredSession {
            id: r.get(0),
            record: r.get(1),
            snapshot: None,
            log: Vec::new(),
        })
        .collect();
    let at: HashMap<String, usize> = out
        .iter()
        .enumerate()
        .map(|(i, s)| (s.id.clone(), i))
        .collect();
    for r in txn
        .query("SELECT id, snapshot FROM sved_snapshots", &[])
        .await?
    {
        if let Some(&i) = at.get(r.get::<_, &str>(0)) {
            out[i].snapshot = Some(r.get(1));
        }
    }
    for r in txn
        .query("SELECT id, seq, batch FROM sved_log ORDER BY id, seq", &[])
        .await?
    {
        if let Some(&i) = at.get(r.get::<_, &str>(0)) {
            out[i].log.push((r.get::<_, i64>(1) as u64, r.get(2)));
        }
    }
    Ok(out)
}

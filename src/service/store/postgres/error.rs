//! What goes wrong with PostgreSQL: an operation ([`PgError`]), and the
//! store at start ([`PostgresOpenError`]).

use std::time::Duration;

/// Why an operation on PostgreSQL failed.
#[derive(Debug, thiserror::Error)]
pub enum PgError {
    /// The database answered with an error, or the connection broke.
    #[error("PostgreSQL")]
    Db(#[from] tokio_postgres::Error),
    /// No connection could be had from the pool.
    #[error("no connection to PostgreSQL")]
    Pool(#[from] deadpool_postgres::PoolError),
    /// The database did not answer in time.
    #[error("PostgreSQL did not answer within {} s", .0.as_secs())]
    Timeout(Duration),
    /// A seq past PostgreSQL's `bigint`.
    #[error("seq {0} is past PostgreSQL's bigint")]
    SeqRange(u64),
    /// There is no runtime to run the driver on (a bug).
    #[error("the PostgreSQL store needs a tokio runtime")]
    NoRuntime,
}

/// Why the PostgreSQL store cannot be used at start.
#[derive(Debug, thiserror::Error)]
pub enum PostgresOpenError {
    /// `--store` is not a connection URL.
    #[error("--store: not a PostgreSQL connection URL (postgres://user@host:port/database)")]
    Url(#[source] tokio_postgres::Error),
    /// No connection could be made.
    #[error("cannot reach the PostgreSQL store at {target}")]
    Unreachable {
        /// Where (host, port, database; never the password).
        target: String,
        /// Why.
        #[source]
        source: PgError,
    },
    /// The schema is at a version this server does not know.
    #[error(
        "the PostgreSQL store at {target} has schema version {found}; this sved knows versions \
         up to {known}: a newer sved wrote it (run that one, or restore a backup)"
    )]
    SchemaVersion {
        /// Where.
        target: String,
        /// The version found.
        found: i32,
        /// The newest this server knows.
        known: i32,
    },
    /// Reading the sessions (or setting one aside) failed.
    #[error("{what} the PostgreSQL store at {target}")]
    Read {
        /// What was being done.
        what: &'static str,
        /// Where.
        target: String,
        /// Why.
        #[source]
        source: PgError,
    },
}

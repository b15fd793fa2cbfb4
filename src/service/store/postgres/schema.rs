//! The PostgreSQL store's schema, created and migrated by the server at
//! start. Each migration is one transaction, applied in order; the version
//! reached is kept in `sved_schema`. A database whose version is newer than
//! this server knows is refused: a newer sved wrote it.
//!
//! Values are the same bytes as the redb store's (JSON written by
//! `session::records`), kept as `bytea` so that they come back bit for bit.

use tokio_postgres::Client;

use super::error::PgError;

/// The migrations: version `i + 1` is `MIGRATIONS[i]`.
const MIGRATIONS: &[&str] = &[
    // 1: the sessions, their log and their snapshots; a quarantined session
    // keeps its rows, with its entry in `quarantine`.
    "CREATE TABLE sved_sessions (
         id text PRIMARY KEY,
         record bytea NOT NULL,
         quarantine bytea
     );
     CREATE TABLE sved_log (
         id text NOT NULL REFERENCES sved_sessions (id) ON DELETE CASCADE,
         seq bigint NOT NULL,
         batch bytea NOT NULL,
         PRIMARY KEY (id, seq)
     );
     CREATE TABLE sved_snapshots (
         id text PRIMARY KEY REFERENCES sved_sessions (id) ON DELETE CASCADE,
         snapshot bytea NOT NULL
     );",
    // 2: who serves each session (a cluster's nodes): its owner, the fence
    // that grows at every takeover (never reset: a row is kept, expired, on
    // release), when the lease expires unless renewed (the database's
    // clock), and the node that asked for it, if one did.
    "CREATE TABLE sved_leases (
         id text PRIMARY KEY REFERENCES sved_sessions (id) ON DELETE CASCADE,
         owner text NOT NULL,
         fence bigint NOT NULL,
         expires_at timestamptz NOT NULL,
         wanted_by text
     );
     CREATE INDEX sved_leases_owner ON sved_leases (owner);",
    // 3: the session list's order (creation time, then id), read off the
    // creation record's `created_at_ns` (the JSON `session::records`
    // writes), kept by the database at every insert; indexed for its pages.
    // Records stay opaque to the store: one that is not such JSON gets
    // none, and is not listed.
    "CREATE FUNCTION sved_created_ns(record bytea) RETURNS bigint
         IMMUTABLE STRICT LANGUAGE plpgsql
         AS $$ BEGIN
             RETURN (convert_from(record, 'UTF8')::jsonb ->> 'created_at_ns')::bigint;
         EXCEPTION WHEN others THEN
             RETURN NULL;
         END $$;
     ALTER TABLE sved_sessions
         ADD COLUMN created_ns bigint GENERATED ALWAYS AS (sved_created_ns(record)) STORED;
     CREATE INDEX sved_sessions_listed ON sved_sessions (created_ns, id COLLATE \"C\")
         WHERE quarantine IS NULL;",
];

/// The schema version this server writes.
pub const VERSION: i32 = MIGRATIONS.len() as i32;

/// An advisory lock's key ("sved" in ASCII): nodes starting together
/// migrate one at a time.
const LOCK: i64 = 0x7376_6564;

/// What [`migrate`] found and did.
#[derive(Debug, PartialEq, Eq)]
pub enum Migrated {
    /// The schema was at this version already.
    Current,
    /// Migrated from this version (0: an empty database).
    From(i32),
    /// The database is at a version this server does not know (newer than
    /// [`VERSION`], or not a version at all).
    Unknown(i32),
}

/// Brings the schema to [`VERSION`], in one transaction.
pub async fn migrate(client: &mut Client) -> Result<Migrated, PgError> {
    let txn = client.transaction().await?;
    txn.execute("SELECT pg_advisory_xact_lock($1)", &[&LOCK])
        .await?;
    txn.batch_execute(
        "CREATE TABLE IF NOT EXISTS sved_schema (
             one boolean PRIMARY KEY DEFAULT true CHECK (one),
             version integer NOT NULL
         )",
    )
    .await?;
    let found: i32 = txn
        .query_opt("SELECT version FROM sved_schema", &[])
        .await?
        .map_or(0, |row| row.get(0));
    if !(0..=VERSION).contains(&found) {
        return Ok(Migrated::Unknown(found));
    }
    if found == VERSION {
        return Ok(Migrated::Current);
    }
    for sql in &MIGRATIONS[found as usize..] {
        txn.batch_execute(sql).await?;
    }
    txn.execute(
        "INSERT INTO sved_schema (version) VALUES ($1)
         ON CONFLICT (one) DO UPDATE SET version = EXCLUDED.version",
        &[&VERSION],
    )
    .await?;
    txn.commit().await?;
    Ok(Migrated::From(found))
}

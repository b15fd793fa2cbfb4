//! What the service tests share: the one HTTP client ([`Api`]), the servers
//! under test (in this process and the real binary), the models and samples,
//! WebSocket clients; and, in one place, the service items the tests use.
#![allow(dead_code)]

#[path = "../../support/api.rs"]
pub mod api;
#[path = "../../support/data.rs"]
pub mod data;
#[path = "../../support/postgres.rs"]
pub mod postgres;
#[path = "../../support/server.rs"]
pub mod server;
pub mod ws;

pub use api::*;
pub use data::*;
pub use server::*;
pub use ws::*;

// The service's items the tests use, in one place (src/service may move them).
pub use sved::service::http::ops::OPENAPI_YAML;
pub use sved::service::tasks::simulation::DEFAULT_FORGETTING;
pub use sved::service::{Config, ErrorCode, ReadAccess, serve_with_shutdown};

/// The service's routes: the table of what it serves, and the CORS layer.
pub mod routes {
    pub use sved::service::routes::{cors, served};
}

/// The service's store: its file, statistics, quarantine and health; its
/// backends, opened by the tests of its contract.
pub mod store {
    pub use sved::service::store::health::{Failure, StoreState};
    pub use sved::service::store::postgres::{Node, Postgres};
    pub use sved::service::store::{
        Backend, FILE_NAME, OpenError, Opened, Quarantined, Store, StoreError, StoreStats,
        StoredSession, stats,
    };
}

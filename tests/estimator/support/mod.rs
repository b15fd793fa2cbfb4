//! What the estimator tests share: random matrices and the matrix
//! exponential, the models and samples of tests/support/data.rs, proptest's
//! configuration, and the few service items some of them check.
#![allow(dead_code)]

#[path = "../../support/data.rs"]
pub mod data;
pub mod matrices;

pub use data::*;
pub use matrices::*;

use proptest::test_runner::{Config as ProptestConfig, FileFailurePersistence};

/// `config`, with failures kept in (and replayed from)
/// `<source file>.proptest-regressions` beside the test's source file.
/// proptest's default would put them under tests/proptest-regressions/, as
/// tests/estimator/main.rs makes this directory a crate root.
pub fn beside_source(config: ProptestConfig) -> ProptestConfig {
    ProptestConfig {
        failure_persistence: Some(Box::new(FileFailurePersistence::WithSource(
            "proptest-regressions",
        ))),
        ..config
    }
}

// The service's paths these tests use, in one place.
pub use sved::service::Config as ServiceConfig;
pub use sved::service::tasks::simulation::{DEFAULT_FORGETTING, PlantConfig, SimulationRequest};
pub use sved::wire::batch::{parse_array, parse_frame, parse_ndjson};

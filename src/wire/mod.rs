//! Wire formats shared by the command line and the server (docs/estimator.md
//! section 6): [`model::ModelSpec`], [`sample::Sample`], [`estimate::Estimate`],
//! the simulator's [`Truth`], a simulated plant's input ([`simulation::InputSpec`])
//! and an estimator's exported state ([`state::StateExport`]); the selection
//! of an Estimate's fields from its JSON text ([`fields`]), an estimator's
//! output copied to be written later ([`output`]), and the binary
//! encoding, CBOR, of estimates and samples ([`cbor`]).

pub mod batch;
/// CBOR (RFC 8949): estimates transcoded from their JSON text, binary sample frames.
pub mod cbor;
pub mod error_code;
pub mod estimate;
pub mod estimate_json;
pub mod examples;
/// `?fields=`: an Estimate's chosen top-level members, copied from its JSON text.
pub mod fields;
pub mod handshake;
pub mod model;
pub mod output;
pub mod sample;
pub mod session;
pub mod simulation;
pub mod state;
pub mod websocket;

pub use error_code::ErrorCode;
pub use estimate::{
    DiagnosticsOut, Estimate, HtsIdentificationOut, IdentificationOut, ParametricIdentificationOut,
};
pub use estimate_json::{Stamp, write_estimate, write_stamped};
pub use model::{ModelError, ModelSpec};
pub use sample::{Control, Sample};

use serde::{Deserialize, Serialize};

/// The true state of a simulated sample: `{"t": 0.01, "x": [theta, theta_dot]}`
/// (as many entries as the model has states).
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Truth {
    /// Sample time.
    pub t: f64,
    /// True state.
    pub x: Vec<f64>,
}

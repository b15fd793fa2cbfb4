//! Wire formats shared by the command line and the server (ESTIMATOR.md
//! section 6): [`model::ModelSpec`], [`sample::Sample`], [`estimate::Estimate`],
//! and the simulator's [`Truth`].

pub mod estimate;
pub mod estimate_json;
pub mod model;
pub mod sample;
pub mod websocket;

pub use estimate::{
    Estimate, HtsIdentificationOut, IdentificationOut, ParametricIdentificationOut,
};
pub use estimate_json::write_estimate;
pub use model::{ModelError, ModelSpec};
pub use sample::{Control, Sample};

use serde::{Deserialize, Serialize};

/// The true state of a simulated sample: `{"t": 0.01, "x": [theta, theta_dot]}`.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
pub struct Truth {
    /// Sample time.
    pub t: f64,
    /// True state.
    pub x: Vec<f64>,
}

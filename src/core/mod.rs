//! The estimator core: pure computation, no I/O, no async, no serde.
//!
//! - [`sve`]: the set-valued state estimator (docs/estimator.md section 2);
//!   [`sve_fixed`]: small dynamic-size ones run on fixed-size matrices;
//!   [`inspection`]: a jump looked at first (diagnostics, the outlier gate).
//! - [`mmae`], [`discretize`]: the Kalman filter bank (section 3).
//! - [`identification`]: the MMAE feeding the SVE's bounds (section 4).
//! - [`hts`], [`simulation`]: the Human Transport System and its simulator (section 5).
//! - [`parametric`]: parametric models, their coefficients and channels (section 8).
//! - [`linear_simulation`]: the true system of a linear or parametric model, simulated.
//! - [`model`]: validated models; [`estimator`]: one sample through the pipeline.
//! - [`ellipsoid`]: derived outputs of the set (semi-axes, volume).
//! - [`cost`]: the work a sample did, and its CPU time by dimension.

pub mod cost;
pub mod discretize;
pub mod ellipsoid;
pub mod estimator;
pub mod hts;
pub mod identification;
pub mod inspection;
pub mod linear_simulation;
pub mod mmae;
pub mod model;
pub mod parametric;
pub mod simulation;
pub mod sve;
pub mod sve_fixed;

pub use estimator::{Estimator, EstimatorState, Measurement, RestoreError, StepError};
pub use model::{HtsModel, IdentificationConfig, LinearSystem, Model};

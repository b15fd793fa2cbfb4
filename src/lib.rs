//! sved: set-valued state estimation with online model identification.
//!
//! [`core`] is the estimator (pure computation); [`wire`] is the JSON format
//! shared by the command line and the server; [`service`] is the server.

pub mod cli;
pub mod core;
pub mod service;
pub mod wire;

//! sved: set-valued state estimation with online model identification.
//!
//! [`core`] is the estimator (pure computation); [`wire`] is the JSON format
//! shared by the command line and the server; [`service`] is the server.

pub mod cli;
// `Model`'s variants differ in size (clippy::large_enum_variant, newer clippy);
// models are built once per session, so boxing would buy nothing.
#[allow(clippy::large_enum_variant)]
pub mod core;
pub mod service;
pub mod wire;

//! sved: set-valued state estimation with online model identification.
//!
//! [`core`] is the estimator (pure computation); [`wire`] is the JSON format
//! shared by the command line and the server; [`service`] is the server.
//!
//! No unsafe code, but in one place: the Unix-socket listener
//! (`service::net::uds`), which registers a descriptor with the reactor and
//! reads into uninitialised memory, each with its reason written beside it.

#![deny(unsafe_code)]

#[cfg(feature = "cli")]
pub mod cli;
// `Model`'s variants differ in size (clippy::large_enum_variant, newer clippy);
// models are built once per session, so boxing would buy nothing.
#[allow(clippy::large_enum_variant)]
pub mod core;
#[cfg(feature = "service")]
pub mod service;
pub mod wire;

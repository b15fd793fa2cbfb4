//! What the command-line tests share: the binary under test and the server
//! process of tests/support/.
#![allow(dead_code)]

#[path = "../../support/api.rs"]
pub mod api;
#[path = "../../support/server.rs"]
pub mod server;

pub use server::*;

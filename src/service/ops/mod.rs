//! What operators read: Prometheus metrics ([`metrics`]), the process's CPU,
//! memory and scheduling ([`process`]), and RFC 3339 time stamps ([`time`]).

pub mod metrics;
pub mod process;
pub mod time;

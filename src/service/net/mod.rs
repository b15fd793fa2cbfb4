//! The transport under HTTP: the serve loop ([`listen`]) and one connection
//! ([`connection`]), the connection limit ([`slots`]), the header, body, idle
//! and stall deadlines ([`activity`], [`watchdog`], [`deadline`]), the allowed
//! `Host`s ([`hosts`]), the JSON body of hyper's own answers to unparsable
//! requests ([`malformed`]), and Unix-socket connections ([`uds`]).

pub mod activity;
pub mod connection;
pub mod deadline;
pub mod hosts;
pub mod listen;
pub mod malformed;
pub mod slots;
#[allow(unsafe_code)]
pub mod uds;
pub mod watchdog;

//! The HTTP end: the session resources ([`sessions`]), their samples and
//! estimates ([`samples`]), their control: reset, model, state, prediction
//! ([`control`]), the server's own resources ([`ops`]); the
//! request body, its deadline and the session id of a path ([`extract`]),
//! query strings ([`query`]), and credentials ([`auth`]).

pub mod auth;
pub mod control;
pub mod extract;
pub mod ops;
pub mod query;
pub mod samples;
pub mod sessions;

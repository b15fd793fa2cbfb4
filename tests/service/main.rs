//! The service's tests, one binary: the HTTP API and its error codes, the
//! control of a session (reset, model, state, prediction), the OpenAPI
//! document, WebSockets, security, abuse and hardening, durability and
//! storage failures, the store's contract on both backends, simulations, the load generator, Unix sockets, and a
//! soak. Servers run in this process or as the real binary (a child).

mod support;

mod abuse;
mod api;
mod control;
mod durability;
mod hardening;
mod load;
mod observation;
mod openapi;
mod request_limits;
mod security;
mod sim;
mod soak;
mod storage;
mod stores;
mod streams;
mod unix;
mod ws;

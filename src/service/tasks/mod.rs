//! The server's own tasks: the simulator that drives a simulation session
//! ([`simulation`]) and the expiry of idle sessions ([`expiry`]).

pub mod expiry;
pub mod simulation;

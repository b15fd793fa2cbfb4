//! The server's own tasks: the simulator that drives a simulation session
//! ([`simulation`]), the expiry of idle sessions ([`expiry`]), and a
//! cluster node's leases ([`leases`]).

pub mod expiry;
pub mod leases;
pub mod simulation;

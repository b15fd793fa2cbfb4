//! Abuse from anyone who can reach the port, by what is abused: WebSocket
//! frames (`frames`), frames that never finish (`partial`), the work budget
//! (`budget`) and memory (`memory`, measured on the real binary).

mod budget;
mod frames;
mod memory;
mod partial;

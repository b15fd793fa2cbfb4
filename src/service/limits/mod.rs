//! What one request, one session and the whole server may use: CPU time
//! ([`cpu`], with the blocking pool for heavy batches), memory ([`memory`]),
//! bytes of WebSocket messages still arriving ([`frames`]) and file
//! descriptors ([`descriptors`]). Pure bookkeeping: nothing here knows HTTP.

pub mod cpu;
pub mod descriptors;
pub mod frames;
pub mod memory;

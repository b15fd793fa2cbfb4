//! The command line: `replay`, `simulate`, `serve`, `load`.

pub mod replay;
pub mod simulate;

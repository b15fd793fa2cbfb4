//! The command line: `replay`, `simulate`, `serve`, `load`.

pub mod plots;
pub mod replay;
pub mod simulate;

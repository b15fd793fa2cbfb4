//! The command line: `replay`, `simulate`, `serve`, `load`.

pub mod load;
pub mod plots;
pub mod replay;
pub mod serve;
pub mod simulate;

//! The command line: `replay`, `simulate`, `serve`, `load`, `probe`.

pub mod affinity;
pub mod load;
pub mod plots;
pub mod probe;
pub mod replay;
pub mod serve;
pub mod simulate;
pub mod simulate_model;

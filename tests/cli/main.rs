//! The command-line tests, one binary: `sved replay`, `sved serve` (what
//! only the binary has: worker threads and their CPUs, flags from the
//! environment) and `sved simulate`, each run as a child process.

mod support;

mod replay;
mod serve;
mod simulate;

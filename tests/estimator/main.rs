//! The estimator's tests, one binary: its accuracy against independent
//! references (a tight integrator, batch least squares, a textbook Kalman
//! filter bank), containment of the truth, identification, validation of
//! models and samples, saved states, long runs, and short fuzzing runs.

mod support;

mod accuracy;
mod containment;
mod control;
mod diagnostics;
mod estimator_state;
mod fuzz_proptest;
mod fuzz_regressions;
mod identification;
mod long_run;
mod mmae;
mod oracle;
mod parametric;
mod validation;

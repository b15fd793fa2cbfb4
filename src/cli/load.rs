//! `sved load` (placeholder)

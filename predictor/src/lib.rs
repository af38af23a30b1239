//! The RLHPS-rs predictor: the preference database and the reward-model ensemble.
//!
//! # Layout
//! - [`db`]: the SQLite preference database (WAL, committed before acked, idempotent).
//! - [`service`]: the process: preferences in, acks out, training thread, weights out.

pub mod db;
pub mod service;

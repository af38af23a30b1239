//! The RLHPS-rs labeler: pairs segments and answers preferences.
//!
//! # Layout
//! - [`oracle`]: the synthetic oracle, z in {1, 0, 0.5} (RLHP).
//! - [`scaled`]: the scaled synthetic oracle, the paper's Algorithm 1 (RLHPS).
//! - [`schedule`]: how many labels are due by an agent timestep.
//! - [`pool`]: the bounded pool of recent segments and pair selection.
//! - [`human`]: a person in the browser: render thread, HTTP server, the page.
//! - [`error`]: misconfigurations, which stop the labeler for good.
//! - [`outbox`]: every label made and every label not yet acknowledged, on disk.
//! - [`service`]: the process loop.

pub mod error;
pub mod human;
pub mod oracle;
pub mod outbox;
pub mod pool;
pub mod scaled;
pub mod schedule;
pub mod service;

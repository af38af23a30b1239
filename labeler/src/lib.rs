//! The RLHPS-rs labeler: pairs segments and answers preferences.
//!
//! # Layout
//! - [`oracle`]: the synthetic oracle, z in {1, 0, 0.5} (RLHP).
//! - [`scaled`]: the scaled synthetic oracle, the paper's Algorithm 1 (RLHPS).
//! - [`estimator`]: RLHPS with Demo: a base teacher, then a regression on its labels.
//! - [`mse`]: the paper's table of the estimator's MSE, from the labels of real runs.
//! - [`regression`]: least squares and epsilon-SVR (RBF) with linfa, scikit-learn's defaults.
//! - [`simulated`]: synthetic teachers that err like people (B-Pref) for oracle and scaled.
//! - [`schedule`]: how many labels are due by an agent timestep (`rlhps_run::schedule`).
//! - [`pool`]: the bounded pool of recent segments and pair selection.
//! - [`human`]: a person in the browser: render thread, HTTP server, the page.
//! - [`error`]: misconfigurations, which stop the labeler for good.
//! - [`outbox`]: every label made and every label not yet acknowledged, on disk.
//! - [`teacher`]: the interface every labeler kind answers behind, and the pool's segment.
//! - [`kinds`]: which teacher answers for each labeler kind, built from the run config.
//! - [`status`]: what the labeler reports in its status file, and the figures a teacher adds.
//! - [`ports`]: the iceoryx2 ports (segments, acks, weights in; preferences out).
//! - [`service`]: the process loop.

pub mod error;
pub mod estimator;
pub mod human;
pub mod kinds;
pub mod mse;
pub mod oracle;
pub mod outbox;
pub mod pool;
pub mod ports;
pub mod regression;
pub mod scaled;
pub use rlhps_shared::schedule;
pub mod service;
pub mod simulated;
pub mod status;
pub mod teacher;

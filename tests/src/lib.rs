//! Support for the integration and conformance tests (and the benchmarks that compare against
//! Gymnasium).
//!
//! # Layout
//! - [`oracle`]: runs Gymnasium 1.4.0 (and TensorBoard's reader) from the setup's virtualenv.
//! - [`run`]: a run of the real binaries under `deploy/rlhps run`, for one test.
//! - [`util`]: the real binaries, per-test folders, metrics files.

pub mod oracle;
pub mod run;
pub mod util;

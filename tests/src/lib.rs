//! Support for the integration and conformance tests (and the benchmarks that compare against
//! Gymnasium).
//!
//! # Layout
//! - [`http`]: raw HTTP/1.1 to the labeling page (every header the test's own).
//! - [`page`]: the labeling page in headless Chromium over WebDriver, the page tests' run config.
//! - [`oracle`]: runs Gymnasium 1.4.0 (and TensorBoard's reader) from the setup's virtualenv.
//! - [`run`]: a run of the real binaries under `deploy/rlhps run`, for one test.
//! - [`util`]: the real binaries, per-test folders, metrics files.

pub mod http;
pub mod oracle;
pub mod page;
pub mod run;
pub mod util;

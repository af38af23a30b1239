//! Support for the integration and conformance tests (and the benchmarks that compare against
//! Gymnasium).
//!
//! # Layout
//! - [`oracle`]: runs Gymnasium 1.4.0 from the setup's virtualenv as a reference.

pub mod oracle;

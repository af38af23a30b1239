//! The RLHPS-rs predictor: the preference database and the reward-model ensemble.
//!
//! # Layout
//! - [`db`]: the SQLite preference database (WAL, committed before acked, idempotent), one
//!   module per job: `schema` (version, migration, opening), `error` (errors and their hints),
//!   `preference` (the stored label and its validation), `queries` (insert, counts, loads) and
//!   `rows` (a row's decoding and its `f32` blobs).
//! - [`malloc`]: glibc's allocator told to keep what candle frees (opt-in, first thing in `main`).
//! - [`ports`]: the iceoryx2 ports (preferences in; acks and weights out).
//! - [`trainer`]: the training thread (labels in over a channel, weights out over another).
//! - [`weights`]: the latest published weights on disk (safetensors), saved and loaded.
//! - [`service`]: the process loop: preferences stored and acked, rounds saved and published.

//!
//! # It cannot train on a true reward
//!
//! Preferences arrive with both clips' observations and actions and no reward
//! ([`rlhps_shared::wire::PreferenceHeader`]); the database row has no reward column
//! ([`db::StoredPreference`]); and training takes [`rlhps_shared::reward_net::LabeledPair`]s of
//! [`rlhps_shared::reward_net::Clip`]s, which have no field for one. A valid pair:
//!
//! ```
//! use rlhps_shared::reward_net::{Clip, LabeledPair};
//! let clip = Clip::new(vec![0.0; 11], vec![0.0; 3], 1, 11, 3).unwrap();
//! let pair = LabeledPair::new(clip.clone(), clip, 0.5).unwrap();
//! ```
//!
//! A clip with rewards does not compile:
//!
//! ```compile_fail
//! use rlhps_shared::reward_net::Clip;
//! let clip = Clip { obs: vec![0.0; 11], act: vec![0.0; 3], len: 1, rewards: vec![1.0] };
//! ```
//!
//! Nor does training on a segment (which carries the true per-step rewards) instead of a clip:
//!
//! ```compile_fail
//! use rlhps_shared::reward_net::{Clip, LabeledPair};
//! use rlhps_shared::wire::SegmentView;
//! fn pair_from(segment: SegmentView<'_>, other: Clip) -> LabeledPair {
//!     LabeledPair::new(segment, other, 1.0).unwrap()
//! }
//! ```

pub mod db;
pub mod malloc;
pub mod ports;
pub mod service;
pub mod trainer;
pub mod weights;

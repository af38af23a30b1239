//! What a run folder is, for every program that reads or writes one: the three processes, the
//! grid runner and the report. Light on purpose (serde, toml, serde_json, thiserror only), so the
//! experiment crate builds and checks configs without MuJoCo.
//!
//! # Layout
//! - [`config`]: the run config (TOML) all processes read, with its validation.
//! - [`agreement`]: how much two answers to the same pair agree (a person's repeated pairs).
//! - [`error`]: the error of a config that cannot be used, with what to change.
//! - [`teacher`]: `[labeler.teacher]`, synthetic teachers that err like people (B-Pref).
//! - [`robot`]: the five robots and their Gymnasium v5 constants.
//! - [`env_options`]: `[env_options]`, Gymnasium's v5 constructor arguments over those constants.
//! - [`objective`]: what an objective teacher prefers instead of the reward (backward, backflip, jump).
//! - [`sha256`]: the checksum of a user's MJCF model kept in the run folder.
//! - [`kind`]: the labeler kinds.
//! - [`schedule`]: how many labels should exist at each agent step (the labeler asks by it, the
//!   agent paces itself to a person by it).
//! - [`dir`]: the files a run folder holds ([`dir::RunDir`]), and the agent's completion record.
//! - [`status`]: the status files the labeler and the predictor write.
//! - [`metrics`]: the one reader of the agent's `metrics.csv`.
//! - `logging` (feature `logging`): the one log set-up of every binary.
#![deny(missing_docs)]

pub mod agreement;
pub mod config;
pub mod dir;
pub mod env_options;
pub mod error;
pub mod kind;
#[cfg(feature = "logging")]
pub mod logging;
pub mod metrics;
pub mod objective;
pub mod robot;
pub mod schedule;
pub mod sha256;
pub mod status;
pub mod teacher;

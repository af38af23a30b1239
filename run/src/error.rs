//! The one error of a config that cannot be used ([`ConfigError`]), with what to change: every
//! section (`config`, `teacher`, `env_options`) refuses by it.

/// A config that cannot be used, with what to change.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("cannot read config {path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML is malformed or names an unknown field.
    #[error(
        "config {path} is not valid: {message} (see deploy/configs/paper.toml for every field)"
    )]
    Parse {
        /// The file.
        path: String,
        /// What the parser said.
        message: String,
    },
    /// A value is out of its range.
    #[error("config field {field} = {value} is invalid: {fix}")]
    Invalid {
        /// The dotted field name.
        field: &'static str,
        /// The value given.
        value: String,
        /// What would be valid.
        fix: &'static str,
    },
    /// A value does not fit the rest of the config (the fix says what to change).
    #[error("config field {field} = {value} is invalid: {fix}")]
    Unfit {
        /// The dotted field name.
        field: &'static str,
        /// The value given.
        value: String,
        /// What would be valid.
        fix: String,
    },
    /// An `[env_options]` value is out of range, or the robot has no such option.
    #[error("config field env_options.{field} = {value} is invalid: {fix}")]
    EnvOption {
        /// The option's name.
        field: &'static str,
        /// The value given.
        value: String,
        /// What would be valid.
        fix: String,
    },
    /// `[labeler.teacher]` does not fit the labeler kind.
    #[error("config {role} = \"{kind}\" cannot take [labeler.teacher]: {fix}")]
    Teacher {
        /// `labeler.kind` or `labeler.estimator.base`.
        role: &'static str,
        /// The kind's name.
        kind: &'static str,
        /// What to change.
        fix: String,
    },
}

//! Errors that restarting cannot fix.

/// Exit status of a labeler stopped by a misconfiguration (`EX_CONFIG` of sysexits.h): the
/// supervisor stops the whole run with the reason (the run folder's fatal file) instead of
/// restarting the labeler.
pub const EXIT_MISCONFIGURED: u8 = rlhps_shared::dir::EXIT_CONFIG;

/// A misconfiguration (unknown kind, port in use, renderer that cannot start, ...): permanent,
/// so the process exits with [`EXIT_MISCONFIGURED`] and is not restarted.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct Misconfigured(pub String);

/// Wraps any error as [`Misconfigured`] (keeps its whole chain in the message).
pub fn misconfigured(e: impl std::fmt::Display) -> anyhow::Error {
    anyhow::Error::new(Misconfigured(e.to_string()))
}

/// Whether `e` (or anything in its chain) is a [`Misconfigured`].
pub fn is_misconfigured(e: &anyhow::Error) -> bool {
    e.chain().any(|c| c.is::<Misconfigured>())
}

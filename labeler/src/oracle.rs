//! The RLHP synthetic labeler (Christiano et al. 2017): the segment with the larger true
//! return wins outright.
//!
//! Label convention used by the whole labeler: `z` is the weight on the LEFT (first)
//! segment. `z = 1.0` means left is absolutely preferred, `z = 0.0` right, `z = 0.5` equal.
//!
//! Ties: two returns are "equal" when `|l - r| <= 1e-9 * max(1, |l|, |r|)`
//! ([`TIE_REL_TOL`]), i.e. an absolute tolerance of `1e-9` for returns of magnitude up to 1
//! and a relative tolerance of `1e-9` above that. Summed MuJoCo rewards are `f64` sums
//! of ~50 terms, so two segments whose returns differ only by rounding noise are
//! reported as equal rather than as a coin-flip strict preference. The same rule is used by
//! the scaled oracle (`scaled.rs`).
//!
//! Non-finite returns (NaN, ±inf) are rejected with [`LabelError`]: they mean the
//! environment or the agent produced garbage, and no label is better than a wrong one.

use std::fmt;

use rlhps_shared::wire::LabelerKind;

use crate::teacher::{Answer, Context, Pair, Teacher, Verdict};

/// Relative tolerance of the tie rule: `|l - r| <= TIE_REL_TOL * max(1, |l|, |r|)`.
pub const TIE_REL_TOL: f64 = 1e-9;

/// Why a pair of returns could not be labelled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LabelError {
    /// At least one of the two segment returns is NaN or infinite.
    NonFiniteReturn {
        /// Return of the left (first) segment, as received.
        left: f64,
        /// Return of the right (second) segment, as received.
        right: f64,
    },
    /// A return in a restored history (see `ScaledOracle::with_history`) is NaN or
    /// infinite.
    NonFiniteHistory {
        /// Position of the offending value in the supplied history.
        index: usize,
        /// The offending value.
        value: f64,
    },
}

impl fmt::Display for LabelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFiniteReturn { left, right } => write!(
                f,
                "segment returns must be finite, got left = {left}, right = {right}"
            ),
            Self::NonFiniteHistory { index, value } => write!(
                f,
                "restored return history must be finite, got {value} at index {index}"
            ),
        }
    }
}

impl std::error::Error for LabelError {}

/// Which segment of a pair has the larger return.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Winner {
    /// The left (first) segment has the strictly larger return.
    Left,
    /// The right (second) segment has the strictly larger return.
    Right,
    /// The returns are equal under the tie rule ([`TIE_REL_TOL`]).
    Equal,
}

/// Whether `a` and `b` are equal under the tie rule
/// `|a - b| <= TIE_REL_TOL * max(1, |a|, |b|)`. Both must be finite for a meaningful answer.
pub fn is_tie(a: f64, b: f64) -> bool {
    let scale = 1.0_f64.max(a.abs()).max(b.abs());
    (a - b).abs() <= TIE_REL_TOL * scale
}

/// Compare two segment returns: which one wins, or [`Winner::Equal`] under the tie rule.
///
/// Errors with [`LabelError::NonFiniteReturn`] when either return is NaN or infinite.
pub fn winner(left_return: f64, right_return: f64) -> Result<Winner, LabelError> {
    if !left_return.is_finite() || !right_return.is_finite() {
        return Err(LabelError::NonFiniteReturn {
            left: left_return,
            right: right_return,
        });
    }
    Ok(if is_tie(left_return, right_return) {
        Winner::Equal
    } else if left_return > right_return {
        Winner::Left
    } else {
        Winner::Right
    })
}

/// The hard RLHP label of a pair: `1.0` if left has the larger return, `0.0` if right does,
/// `0.5` if they are equal under the tie rule.
///
/// Errors with [`LabelError::NonFiniteReturn`] when either return is NaN or infinite.
pub fn oracle_label(left_return: f64, right_return: f64) -> Result<f64, LabelError> {
    Ok(match winner(left_return, right_return)? {
        Winner::Left => 1.0,
        Winner::Right => 0.0,
        Winner::Equal => 0.5,
    })
}

/// The RLHP teacher: the clip with the larger true return wins outright.
#[derive(Debug, Clone, Copy, Default)]
pub struct OracleTeacher;

impl Teacher for OracleTeacher {
    fn kind(&self) -> LabelerKind {
        LabelerKind::Oracle
    }

    fn answer(&mut self, pair: Pair<'_>, _ctx: &Context<'_>) -> anyhow::Result<Verdict> {
        Ok(Verdict::Label(Answer {
            z: oracle_label(pair.left.true_return, pair.right.true_return)?,
            kind: LabelerKind::Oracle,
            base_z: None,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strict_winner_gets_hard_label() {
        assert_eq!(oracle_label(3.0, 1.0), Ok(1.0));
        assert_eq!(oracle_label(-5.0, 2.0), Ok(0.0));
        assert_eq!(oracle_label(-1.0, -2.0), Ok(1.0));
    }

    #[test]
    fn exact_tie_is_half() {
        assert_eq!(oracle_label(7.25, 7.25), Ok(0.5));
        assert_eq!(oracle_label(0.0, -0.0), Ok(0.5));
    }

    #[test]
    fn tie_tolerance_is_absolute_below_one() {
        // |l|,|r| < 1 -> scale 1 -> tolerance 1e-9.
        assert_eq!(oracle_label(0.5 + 0.9e-9, 0.5), Ok(0.5));
        assert_eq!(oracle_label(0.5 + 1.1e-9, 0.5), Ok(1.0));
        assert_eq!(oracle_label(0.0, 2e-9), Ok(0.0));
    }

    #[test]
    fn tie_tolerance_is_relative_above_one() {
        // scale 1000 -> tolerance 1e-6: 5e-7 apart is a tie, 2e-6 apart is not.
        assert_eq!(oracle_label(1000.0 + 5e-7, 1000.0), Ok(0.5));
        assert_eq!(oracle_label(1000.0, 1000.0 + 2e-6), Ok(0.0));
        // The larger magnitude sets the scale: |-1000| -> tolerance 1e-6.
        assert!(is_tie(-1000.0, -1000.0 - 9e-7));
    }

    #[test]
    fn non_finite_is_an_error() {
        for (l, r) in [
            (f64::NAN, 1.0),
            (1.0, f64::NAN),
            (f64::INFINITY, 1.0),
            (1.0, f64::NEG_INFINITY),
        ] {
            assert!(matches!(
                oracle_label(l, r),
                Err(LabelError::NonFiniteReturn { .. })
            ));
        }
        let msg = oracle_label(f64::NAN, 2.0)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(msg.contains("finite") && msg.contains("right = 2"), "{msg}");
    }

    #[test]
    fn winner_matches_label() {
        assert_eq!(winner(2.0, 1.0), Ok(Winner::Left));
        assert_eq!(winner(1.0, 2.0), Ok(Winner::Right));
        assert_eq!(winner(1.0, 1.0), Ok(Winner::Equal));
    }
}

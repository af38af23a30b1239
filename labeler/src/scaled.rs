//! The RLHPS synthetic labeler: Algorithm 1 ("Synthetic Preference Scaling") of Cao, Wong,
//! Lin, *Weak Human Preference Supervision for Deep RL*.
//!
//! Label convention: `z` is the weight on the LEFT segment (`1` left absolutely preferred,
//! `0` right, `0.5` equal), as in `oracle.rs` and in the released code (`kaichiuwong/rlhps`).
//!
//! For each pair `(R_left, R_right)`:
//!
//! 1. Both returns are appended to `R`, the sorted list of every segment return labelled so
//!    far (both sides, ties included). **The current pair is appended before the percentiles
//!    are computed**, as in the released code (`synthetic_pref` appends, then takes the
//!    percentiles) and as Algorithm 1 reads (`R` runs up to `R_left_n, R_right_n`).
//! 2. `N = |R|`; `R_min` is the `ceil(0.1 N)`-th and `R_max` the `ceil(0.9 N)`-th smallest
//!    element (1-indexed; computed with integer arithmetic, `ceil(N/10)` and `ceil(9N/10)`).
//!    The released code uses `np.percentile` (linear interpolation) instead; we follow the
//!    paper's rank definition.
//! 3. The winner (tie rule of `oracle.rs`: equal when `|l - r| <= 1e-9 * max(1, |l|, |r|)`)
//!    has its return normalised, `n = (R_w - R_min) / (R_max - R_min)`, **clamped to
//!    `[0, 1]`**; `z = 0.5 + 0.5 n` if left wins, `z = 0.5 - 0.5 n` if right wins, `0.5` if
//!    equal.
//!
//! Decisions on the points Algorithm 1 leaves open:
//!
//! * **Lower clamp.** We clamp below at 0, as Algorithm 1 writes (`max(0, min(.., 1))`). The
//!   released code clips only above, so a winner below the 10th percentile gets `n < 0` and
//!   `z` lands on the *loser's* side of 0.5 (the winner flips). Here such a winner gets
//!   `z = 0.5` (no information on strength, but never a flipped preference).
//! * **Degenerate range** (`R_max` equal to `R_min` under the tie rule, e.g. most returns
//!   identical): the scale `R_max - R_min` carries no information and the division is
//!   `x / 0`, so a strict winner gets the hard oracle answer (`1` or `0`). The only thing
//!   we know is the direction of the preference; discarding it (`0.5`) would throw away a
//!   strict comparison, and `±inf`/NaN are not labels.
//! * **Small `N`** (fewer than 10 returns, i.e. fewer than 5 pairs): no special case. For
//!   `N <= 10`, `ceil(0.1 N) = 1`, so `R_min` is the minimum, and for `N <= 9`,
//!   `ceil(0.9 N) = N`, so `R_max` is the maximum: Algorithm 1 itself degrades to
//!   normalising over the full range of returns seen, which is well defined. Because both
//!   returns of the current pair are in `R`, a strict winner then always has `n > 0` (it
//!   is above the loser, hence above the minimum), so `z` is on the winner's side; the very
//!   first pair always gets a hard label (`n = 1`).
//! * **Non-finite returns** are rejected with [`LabelError`] and are **not** added to `R`.

use rlhps_shared::wire::LabelerKind;

use crate::oracle::{LabelError, Winner, is_tie, winner};
use crate::teacher::{Answer, Context, Pair, Teacher, Verdict};

/// Algorithm 1's scaled synthetic labeler, holding the sorted history `R` of every segment
/// return labelled so far.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScaledOracle {
    /// Every return labelled so far (both sides), sorted ascending; all finite.
    returns: Vec<f64>,
}

impl ScaledOracle {
    /// An oracle with an empty history.
    pub fn new() -> Self {
        Self::default()
    }

    /// An oracle whose history is `returns` (any order), e.g. to restore the state after a
    /// restart from the returns of all labelled pairs.
    ///
    /// Errors with [`LabelError::NonFiniteHistory`] if any value is NaN or infinite.
    pub fn with_history(returns: impl IntoIterator<Item = f64>) -> Result<Self, LabelError> {
        let mut returns: Vec<f64> = returns.into_iter().collect();
        if let Some((index, &value)) = returns.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(LabelError::NonFiniteHistory { index, value });
        }
        returns.sort_by(f64::total_cmp);
        Ok(Self { returns })
    }

    /// The history `R`, sorted ascending.
    pub fn returns(&self) -> &[f64] {
        &self.returns
    }

    /// `N = |R|`, the number of returns in the history.
    pub fn len(&self) -> usize {
        self.returns.len()
    }

    /// Whether the history is empty.
    pub fn is_empty(&self) -> bool {
        self.returns.is_empty()
    }

    /// `(R_min, R_max)` of the current history: the `ceil(0.1 N)`-th and `ceil(0.9 N)`-th
    /// smallest returns (1-indexed). `None` when the history is empty.
    pub fn bounds(&self) -> Option<(f64, f64)> {
        let n = self.returns.len();
        if n == 0 {
            return None;
        }
        // ceil(N/10) and ceil(9N/10), both >= 1 for N >= 1 and <= N.
        let k_min = n.div_ceil(10);
        let k_max = (9 * n).div_ceil(10);
        Some((self.returns[k_min - 1], self.returns[k_max - 1]))
    }

    /// Label the pair `(left, right)` with Algorithm 1: append both returns to `R`, then
    /// compute `z` from the updated percentiles (see the module docs for the edge cases).
    ///
    /// Errors with [`LabelError::NonFiniteReturn`] if either return is NaN or infinite; the
    /// history is then left unchanged.
    pub fn label(&mut self, left: f64, right: f64) -> Result<f64, LabelError> {
        // Validate first so a bad pair never enters the history.
        winner(left, right)?;
        self.insert(left);
        self.insert(right);
        match self.bounds() {
            Some((r_min, r_max)) => scaled_label(left, right, r_min, r_max),
            // Unreachable: two returns were just inserted. Answer as the hard oracle would.
            None => crate::oracle::oracle_label(left, right),
        }
    }

    /// Algorithm 1 with the winner given: append both returns to `R`, then `z` for `win` from
    /// the updated percentiles ([`scaled_z`]). `label(l, r)` is `label_winner(l, r, winner(l,
    /// r))`.
    ///
    /// Errors with [`LabelError::NonFiniteReturn`] if either return is NaN or infinite; the
    /// history is then left unchanged.
    pub fn label_winner(&mut self, left: f64, right: f64, win: Winner) -> Result<f64, LabelError> {
        winner(left, right)?;
        self.insert(left);
        self.insert(right);
        Ok(match self.bounds() {
            Some((r_min, r_max)) => scaled_z(win, left, right, r_min, r_max),
            None => 0.5,
        })
    }

    /// Appends both returns of a pair answered without Algorithm 1's scale (a simulated
    /// teacher's "equal"), so that `R` holds every labelled return as the outbox does.
    pub fn record(&mut self, left: f64, right: f64) -> Result<(), LabelError> {
        winner(left, right)?;
        self.insert(left);
        self.insert(right);
        Ok(())
    }

    /// Insert a finite value keeping `returns` sorted: binary search (O(log N)), then an
    /// O(N) shift.
    fn insert(&mut self, value: f64) {
        let at = self.returns.partition_point(|&x| x <= value);
        self.returns.insert(at, value);
    }
}

/// Algorithm 1's `z` for the pair `(left, right)` given the percentile bounds
/// `(r_min, r_max)`, without touching any history: `0.5 ± 0.5 n` with the winner's
/// normalised return `n` clamped to `[0, 1]`, `0.5` for a tie, and the hard answer (`1`/`0`)
/// for a strict winner when `r_min` and `r_max` are equal under the tie rule (or
/// `r_max < r_min`).
///
/// Errors with [`LabelError::NonFiniteReturn`] if either return is NaN or infinite. Non-
/// finite bounds are treated as a degenerate range (hard answer).
pub fn scaled_label(left: f64, right: f64, r_min: f64, r_max: f64) -> Result<f64, LabelError> {
    Ok(scaled_z(winner(left, right)?, left, right, r_min, r_max))
}

/// Algorithm 1's `z` when `win` is the winner of `(left, right)`, whoever has the larger return
/// (a simulated teacher may pick the lower one, `simulated.rs`): the winner's return normalised
/// into `[0, 1]` on `(r_min, r_max)`, `0.5 ± 0.5 n`; `0.5` for [`Winner::Equal`]. The returns
/// must be finite.
pub fn scaled_z(win: Winner, left: f64, right: f64, r_min: f64, r_max: f64) -> f64 {
    let (win, sign) = match win {
        Winner::Equal => return 0.5,
        Winner::Left => (left, 1.0),
        Winner::Right => (right, -1.0),
    };
    // Halve before subtracting so that `r_max - r_min` and `win - r_min` cannot overflow
    // for huge finite returns; the ratio is unchanged.
    let span = 0.5 * r_max - 0.5 * r_min;
    let degenerate = !r_min.is_finite()
        || !r_max.is_finite()
        || is_tie(r_min, r_max)
        || span.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater);
    let n = if degenerate {
        1.0
    } else {
        ((0.5 * win - 0.5 * r_min) / span).clamp(0.0, 1.0)
    };
    0.5 + sign * 0.5 * n
}

/// The RLHPS teacher: Algorithm 1 on the clips' true returns.
impl Teacher for ScaledOracle {
    fn kind(&self) -> LabelerKind {
        LabelerKind::Scaled
    }

    fn answer(&mut self, pair: Pair<'_>, _ctx: &Context<'_>) -> anyhow::Result<Verdict> {
        Ok(Verdict::Label(Answer {
            z: self.label(pair.left.true_return, pair.right.true_return)?,
            kind: LabelerKind::Scaled,
            base_z: None,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-12
    }

    #[test]
    fn first_pair_is_hard() {
        // R = [1, 3], N = 2: k_min = ceil(0.2) = 1 -> 1, k_max = ceil(1.8) = 2 -> 3.
        // Left wins: n = (3 - 1) / (3 - 1) = 1 -> z = 1.
        let mut o = ScaledOracle::new();
        assert_eq!(o.label(3.0, 1.0), Ok(1.0));
        assert_eq!(o.returns(), &[1.0, 3.0]);
        // Right wins on a fresh oracle: z = 0.
        assert_eq!(ScaledOracle::new().label(-2.0, 5.0), Ok(0.0));
    }

    #[test]
    fn second_pair_uses_full_range() {
        // After (0, 10): R = [0, 10]. Pair (4, 2) -> R = [0, 2, 4, 10], N = 4:
        // k_min = ceil(0.4) = 1 -> 0, k_max = ceil(3.6) = 4 -> 10.
        // Left wins: n = (4 - 0) / 10 = 0.4 -> z = 0.5 + 0.2 = 0.7.
        let mut o = ScaledOracle::new();
        assert_eq!(o.label(0.0, 10.0), Ok(0.0));
        let z = o.label(4.0, 2.0);
        assert!(z.is_ok_and(|z| close(z, 0.7)), "{z:?}");
        // Pair (1, 6) -> R = [0, 1, 2, 4, 6, 10], N = 6: k_min = 1 -> 0, k_max = ceil(5.4)
        // = 6 -> 10. Right wins: n = 6 / 10 = 0.6 -> z = 0.5 - 0.3 = 0.2.
        let z = o.label(1.0, 6.0);
        assert!(z.is_ok_and(|z| close(z, 0.2)), "{z:?}");
    }

    #[test]
    fn small_n_strict_winner_never_gets_half() {
        // With N <= 9 the bounds are min and max of R, which contains the loser, so the
        // winner has n > 0. Check every labelled pair of a 4-pair run.
        let mut o = ScaledOracle::new();
        for (l, r) in [(5.0, 4.0), (100.0, 99.0), (-3.0, -2.0), (0.0, 1.0)] {
            let z = o.label(l, r).unwrap_or(f64::NAN);
            if l > r {
                assert!(z > 0.5, "({l}, {r}) -> {z}");
            } else {
                assert!(z < 0.5, "({l}, {r}) -> {z}");
            }
        }
        assert_eq!(o.len(), 8);
    }

    #[test]
    fn percentile_ranks_trim_for_larger_n() {
        // History 1..=18 (N = 18 before the pair).
        let mut o = ScaledOracle::with_history((1..=18).map(f64::from)).unwrap_or_default();
        // Pair (19, 10): R = 1..=19 plus a second 10, N = 20 -> R_min = 2nd = 2,
        // R_max = 18th = 17. Left wins with 19: n = 17/15 clamped to 1 -> z = 1.
        assert_eq!(o.label(19.0, 10.0), Ok(1.0));
        // Next pair (6, 7) -> N = 22: k_min = ceil(2.2) = 3,
        // k_max = ceil(19.8) = 20. R sorted: 1,2,3,4,5,6,6,7,7,8,9,10,10,11,...,19 so the 3rd
        // is 3 and the 20th is 17. Right wins: n = (7 - 3) / (17 - 3) = 4/14 ->
        // z = 0.5 - 2/14 = 0.357142857...
        let z = o.label(6.0, 7.0);
        assert!(z.is_ok_and(|z| close(z, 0.5 - 2.0 / 14.0)), "{z:?}");
        assert_eq!(o.bounds(), Some((3.0, 17.0)));
    }

    #[test]
    fn bounds_rank_formula() {
        // N = 10: ceil(1) = 1, ceil(9) = 9. N = 11: ceil(1.1) = 2, ceil(9.9) = 10.
        let o = ScaledOracle::with_history((1..=10).map(f64::from)).unwrap_or_default();
        assert_eq!(o.bounds(), Some((1.0, 9.0)));
        let o = ScaledOracle::with_history((1..=11).map(f64::from)).unwrap_or_default();
        assert_eq!(o.bounds(), Some((2.0, 10.0)));
        // N = 1: both ranks are 1.
        let o = ScaledOracle::with_history([4.0]).unwrap_or_default();
        assert_eq!(o.bounds(), Some((4.0, 4.0)));
        assert_eq!(ScaledOracle::new().bounds(), None);
    }

    #[test]
    fn lower_clamp_gives_half_not_flip() {
        // History 10..=27 (18 values) plus pair (1, 0): R = [0, 1, 10, ..., 27], N = 20,
        // R_min = 2nd = 1, R_max = 18th = 25. Left wins with R_w = 1 = R_min -> n = 0 ->
        // z = 0.5 (the released code gives the same here).
        let mut o = ScaledOracle::with_history((10..=27).map(f64::from)).unwrap_or_default();
        assert_eq!(o.label(1.0, 0.0), Ok(0.5));
        // A winner strictly BELOW R_min: scaled_label directly with bounds (1, 25) and pair (0.5, 0.25): n = (0.5 - 1)/24 < 0 -> clamped to 0 ->
        // z = 0.5, where the released code would give 0.5 + 0.5 * (-0.5/24) < 0.5 (flip).
        assert_eq!(scaled_label(0.5, 0.25, 1.0, 25.0), Ok(0.5));
        assert_eq!(scaled_label(0.25, 0.5, 1.0, 25.0), Ok(0.5));
    }

    #[test]
    fn upper_clamp() {
        // Bounds (0, 10), left wins with 15: n = 1.5 -> 1 -> z = 1.
        assert_eq!(scaled_label(15.0, 3.0, 0.0, 10.0), Ok(1.0));
        assert_eq!(scaled_label(3.0, 15.0, 0.0, 10.0), Ok(0.0));
        // Interior: right wins with 2.5 on (0, 10): n = 0.25 -> z = 0.375.
        assert_eq!(scaled_label(1.0, 2.5, 0.0, 10.0), Ok(0.375));
    }

    #[test]
    fn degenerate_range_falls_back_to_hard() {
        // History: twenty 5s. Pair (6, 5) -> R = [5 x 21, 6], N = 22: k_min = 3 -> 5,
        // k_max = 20 -> 5. R_max == R_min -> hard answer 1.
        let mut o = ScaledOracle::with_history(vec![5.0; 20]).unwrap_or_default();
        assert_eq!(o.label(6.0, 5.0), Ok(1.0));
        assert_eq!(o.label(4.0, 5.0), Ok(0.0));
        // Winner below the degenerate range still gets its hard label (direction only).
        assert_eq!(scaled_label(4.0, 3.0, 5.0, 5.0), Ok(1.0));
        // Bounds within the tie tolerance count as degenerate.
        assert_eq!(scaled_label(2.0, 3.0, 1.0, 1.0 + 1e-12), Ok(0.0));
    }

    #[test]
    fn tie_is_half_and_still_recorded() {
        let mut o = ScaledOracle::new();
        assert_eq!(o.label(2.0, 2.0), Ok(0.5));
        assert_eq!(o.label(2.0, 2.0 + 1e-12), Ok(0.5));
        assert_eq!(o.len(), 4);
    }

    #[test]
    fn non_finite_rejected_and_not_recorded() {
        let mut o = ScaledOracle::new();
        assert!(o.label(1.0, 0.0).is_ok());
        assert!(matches!(
            o.label(f64::NAN, 0.0),
            Err(LabelError::NonFiniteReturn { .. })
        ));
        assert!(o.label(1.0, f64::INFINITY).is_err());
        assert_eq!(o.returns(), &[0.0, 1.0]);
        assert!(matches!(
            ScaledOracle::with_history([1.0, f64::NAN]),
            Err(LabelError::NonFiniteHistory { index: 1, value }) if value.is_nan()
        ));
    }

    #[test]
    fn with_history_sorts_and_matches_incremental() {
        let pairs = [(3.0, -1.0), (7.5, 2.0), (0.0, 0.0), (-4.0, 9.0), (1.0, 1.5)];
        let mut inc = ScaledOracle::new();
        let mut flat = Vec::new();
        for (l, r) in pairs {
            assert!(inc.label(l, r).is_ok());
            flat.push(l);
            flat.push(r);
        }
        let restored = ScaledOracle::with_history(flat).unwrap_or_default();
        assert_eq!(restored, inc);
        assert!(restored.returns().windows(2).all(|w| w[0] <= w[1]));
        // A restored oracle labels the next pair as the original would.
        let mut a = inc.clone();
        let mut b = restored;
        assert_eq!(a.label(2.0, 8.0), b.label(2.0, 8.0));
    }

    #[test]
    fn huge_returns_do_not_overflow() {
        // r_max - r_min would overflow to inf; the halved computation gives n = 0.75.
        let big = f64::MAX;
        let z = scaled_label(0.5 * big, 0.0, -big, big);
        assert!(z.is_ok_and(|z| close(z, 0.5 + 0.5 * 0.75)), "{z:?}");
    }
}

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
//!
//! # Rules beside Algorithm 1 (issue 17; `[labeler] scaled_rule`)
//!
//! Algorithm 1's `z` says how good the winner is among the returns seen, not by how much it
//! beats the loser. Two rules read `z` as the strength of the preference instead. Both keep
//! everything above: the same history `R` (the pair's returns appended first), the same bounds,
//! the same spread `s = R_max - R_min`, the same tie rule and non-finite handling; Algorithm 1
//! itself ([`scaled_z`]) is unchanged and stays the default.
//!
//! * **`margin`**: `z = 0.5 + 0.5 clamp((R_left - R_right) / s, -1, 1)`: a difference of the
//!   whole spread or more is a hard answer, half of it `0.75` / `0.25`.
//! * **`bradley-terry`**: `z = sigmoid((R_left - R_right) / tau)` with `tau = scaled_tau * s`
//!   (default `0.1`, `rlhps_shared::config::DEFAULT_SCALED_TAU`): the probability with which a
//!   Bradley-Terry teacher whose temperature is a tenth of the spread would prefer the left clip.
//!
//! Their edge cases, decided as Algorithm 1's:
//!
//! * **Equal returns** (the tie rule): `z = 0.5` exactly.
//! * **Spread zero** (`R_max` equal to `R_min` under the tie rule): the sign decides, as the
//!   hard oracle: `1` or `0` for a strict winner, `0.5` on a tie.
//! * **First label** (`N = 2`): `R_min` and `R_max` are the pair's own returns, so `s = |R_left -
//!   R_right|`: `margin` answers hard (`1` or `0`), `bradley-terry` `sigmoid(+-1 / scaled_tau)`
//!   (`0.99995` at the default); equal returns give `0.5`.
//! * **A winner below `R_min`** (or above `R_max`): its level does not matter, only the
//!   difference does; where Algorithm 1 answers `0.5`, these rules answer on the winner's side.
//! * **A simulated teacher's winner** (`simulated.rs`: Boltzmann or myopic, which may pick the
//!   clip with the smaller true return): the strength comes from the true returns'
//!   `|R_left - R_right|`, on the drawn winner's side (`0.5 +- 0.5 min(|d| / s, 1)`,
//!   `0.5 +- (sigmoid(|d| / tau) - 0.5)`), as Algorithm 1 scales the drawn winner's true return.
//!
//! Every label records the rule with its teacher ([`Rule::record`]): `perfect` under Algorithm
//! 1 (so labels from before the rules read as Algorithm 1's), `perfect;rule=margin`,
//! `mistake;rule=bradley-terry,tau=0.1`.

use rlhps_shared::config::{LabelerConfig, ScaledRule};
use rlhps_shared::reward_net::sigmoid;
use rlhps_shared::wire::LabelerKind;

use crate::oracle::{LabelError, Winner, is_tie, winner};
use crate::teacher::{Answer, Context, PERFECT, Pair, Teacher, Verdict};

/// A scaled rule with its parameter (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub enum Rule {
    /// The paper's Algorithm 1 ([`scaled_z`]).
    #[default]
    Algorithm1,
    /// `z = 0.5 + 0.5 clamp((R_left - R_right) / s, -1, 1)`.
    Margin,
    /// `z = sigmoid((R_left - R_right) / (tau s))`.
    BradleyTerry {
        /// The temperature as a multiple of the spread `s`, > 0.
        tau: f64,
    },
}

impl Rule {
    /// The config's (`[labeler] scaled_rule`, `scaled_tau`).
    pub fn of(config: &LabelerConfig) -> Rule {
        match config.scaled_rule {
            ScaledRule::Algorithm1 => Rule::Algorithm1,
            ScaledRule::Margin => Rule::Margin,
            ScaledRule::BradleyTerry => Rule::BradleyTerry {
                tau: config.scaled_tau,
            },
        }
    }

    /// What a scaled label of `teacher` records as its teacher under this rule
    /// (`ScaledRule::teacher_record`).
    pub fn record(self, teacher: &str) -> String {
        match self {
            Rule::Algorithm1 => ScaledRule::Algorithm1.teacher_record(teacher, 0.0),
            Rule::Margin => ScaledRule::Margin.teacher_record(teacher, 0.0),
            Rule::BradleyTerry { tau } => ScaledRule::BradleyTerry.teacher_record(teacher, tau),
        }
    }
}

/// The scaled synthetic labeler (Algorithm 1, or another [`Rule`]), holding the sorted history
/// `R` of every segment return labelled so far.
#[derive(Debug, Clone, PartialEq)]
pub struct ScaledOracle {
    /// Every return labelled so far (both sides), sorted ascending; all finite.
    returns: Vec<f64>,
    /// How `z` is computed from the pair and the bounds.
    rule: Rule,
    /// The teacher every label records (`perfect`, `perfect;rule=margin`, ...).
    name: String,
}

impl Default for ScaledOracle {
    fn default() -> Self {
        Self {
            returns: Vec::new(),
            rule: Rule::Algorithm1,
            name: PERFECT.to_string(),
        }
    }
}

impl ScaledOracle {
    /// An oracle with an empty history.
    pub fn new() -> Self {
        Self::default()
    }

    /// An oracle answering with `rule` whose history is `returns` (any order; see
    /// [`Self::with_history`]).
    pub fn with_rule(
        rule: Rule,
        returns: impl IntoIterator<Item = f64>,
    ) -> Result<Self, LabelError> {
        Ok(Self {
            rule,
            name: rule.record(PERFECT),
            ..Self::with_history(returns)?
        })
    }

    /// The rule it answers with.
    pub fn rule(&self) -> Rule {
        self.rule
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
        Ok(Self {
            returns,
            ..Self::default()
        })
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

    /// Label the pair `(left, right)` with Algorithm 1 (or the oracle's rule): append both
    /// returns to `R`, then compute `z` from the updated percentiles (see the module docs for
    /// the edge cases).
    ///
    /// Errors with [`LabelError::NonFiniteReturn`] if either return is NaN or infinite; the
    /// history is then left unchanged.
    pub fn label(&mut self, left: f64, right: f64) -> Result<f64, LabelError> {
        // Validate first so a bad pair never enters the history.
        let win = winner(left, right)?;
        if self.rule != Rule::Algorithm1 {
            return self.label_winner(left, right, win);
        }
        self.insert(left);
        self.insert(right);
        match self.bounds() {
            Some((r_min, r_max)) => scaled_label(left, right, r_min, r_max),
            // Unreachable: two returns were just inserted. Answer as the hard oracle would.
            None => crate::oracle::oracle_label(left, right),
        }
    }

    /// The oracle's rule with the winner given: append both returns to `R`, then `z` for `win`
    /// from the updated percentiles ([`scaled_z`] for Algorithm 1, else [`rule_z`]).
    /// `label(l, r)` is `label_winner(l, r, winner(l, r))`.
    ///
    /// Errors with [`LabelError::NonFiniteReturn`] if either return is NaN or infinite; the
    /// history is then left unchanged.
    pub fn label_winner(&mut self, left: f64, right: f64, win: Winner) -> Result<f64, LabelError> {
        winner(left, right)?;
        self.insert(left);
        self.insert(right);
        Ok(match self.bounds() {
            Some((r_min, r_max)) => rule_z(self.rule, win, left, right, r_min, r_max),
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

/// `z` under `rule` when `win` is the winner of `(left, right)` (whoever has the larger return),
/// given the bounds `(r_min, r_max)`: [`scaled_z`] for [`Rule::Algorithm1`], else the module
/// docs' formulas, on the winner's side, with the strength from `|left - right|` on the spread
/// `r_max - r_min`: `0.5` for [`Winner::Equal`], the hard answer for a degenerate spread. The
/// returns must be finite.
pub fn rule_z(rule: Rule, win: Winner, left: f64, right: f64, r_min: f64, r_max: f64) -> f64 {
    let sign = match win {
        _ if rule == Rule::Algorithm1 => return scaled_z(win, left, right, r_min, r_max),
        Winner::Equal => return 0.5,
        Winner::Left => 1.0,
        Winner::Right => -1.0,
    };
    // Halved, as in scaled_z, so that huge finite returns cannot overflow.
    let span = 0.5 * r_max - 0.5 * r_min;
    let degenerate = !r_min.is_finite()
        || !r_max.is_finite()
        || is_tie(r_min, r_max)
        || span.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater);
    if degenerate {
        return 0.5 + sign * 0.5;
    }
    let half_diff = (0.5 * left - 0.5 * right).abs();
    match rule {
        Rule::Algorithm1 | Rule::Margin => 0.5 + sign * 0.5 * (half_diff / span).min(1.0),
        // sigmoid(+-x) rather than 0.5 +- (sigmoid(x) - 0.5): the true winner's z is exactly
        // sigmoid((R_left - R_right) / tau).
        Rule::BradleyTerry { tau } => sigmoid(sign * half_diff / (tau * span)),
    }
}

/// The RLHPS teacher: Algorithm 1 (or another rule) on the clips' true returns.
impl Teacher for ScaledOracle {
    fn kind(&self) -> LabelerKind {
        LabelerKind::Scaled
    }

    fn teacher_name(&self) -> &str {
        &self.name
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

    const MARGIN: Rule = Rule::Margin;
    const BT: Rule = Rule::BradleyTerry { tau: 0.1 };

    fn rule_label(rule: Rule, left: f64, right: f64, r_min: f64, r_max: f64) -> f64 {
        rule_z(
            rule,
            winner(left, right).unwrap(),
            left,
            right,
            r_min,
            r_max,
        )
    }

    #[test]
    fn rules_first_label() {
        // R = [1, 3] after the pair (3, 1): R_min = 1, R_max = 3, s = 2 = |d|.
        // margin: 0.5 + 0.5 min(2 / 2, 1) = 1. bradley-terry: sigmoid(2 / (0.1 * 2)) =
        // sigmoid(10) = 0.9999546021312976.
        let mut m = ScaledOracle::with_rule(MARGIN, []).unwrap();
        assert_eq!(m.label(3.0, 1.0), Ok(1.0));
        assert_eq!(m.returns(), &[1.0, 3.0]);
        assert_eq!(
            ScaledOracle::with_rule(MARGIN, [])
                .unwrap()
                .label(-2.0, 5.0),
            Ok(0.0)
        );
        let z = ScaledOracle::with_rule(BT, []).unwrap().label(3.0, 1.0);
        assert!(z.is_ok_and(|z| close(z, 0.999_954_602_131_297_6)), "{z:?}");
        let z = ScaledOracle::with_rule(BT, []).unwrap().label(1.0, 3.0);
        assert!(
            z.is_ok_and(|z| close(z, 1.0 - 0.999_954_602_131_297_6)),
            "{z:?}"
        );
        // Equal returns on the first label: spread zero and a tie, 0.5.
        for rule in [MARGIN, BT] {
            let mut o = ScaledOracle::with_rule(rule, []).unwrap();
            assert_eq!(o.label(2.0, 2.0), Ok(0.5));
            assert_eq!(o.label(2.0, 2.0 + 1e-12), Ok(0.5), "tie tolerance");
            assert_eq!(o.len(), 4);
        }
    }

    #[test]
    fn rules_interior_and_clamped() {
        // History 1..=18, pair (19, 10) then (6, 7): bounds (3, 17), s = 14 (as in
        // percentile_ranks_trim_for_larger_n). The first pair: bounds (2, 17), s = 15, d = 9:
        // margin 0.5 + 0.5 * 9/15 = 0.8; bradley-terry sigmoid(9 / 1.5) = sigmoid(6).
        let history = || (1..=18).map(f64::from);
        let mut m = ScaledOracle::with_rule(MARGIN, history()).unwrap();
        let z = m.label(19.0, 10.0);
        assert!(z.is_ok_and(|z| close(z, 0.8)), "{z:?}");
        // (6, 7): d = -1, margin 0.5 - 0.5/14 = 0.4642857142857143.
        let z = m.label(6.0, 7.0);
        assert!(z.is_ok_and(|z| close(z, 0.5 - 0.5 / 14.0)), "{z:?}");
        assert_eq!(m.bounds(), Some((3.0, 17.0)));
        let mut b = ScaledOracle::with_rule(BT, history()).unwrap();
        let z = b.label(19.0, 10.0);
        assert!(z.is_ok_and(|z| close(z, sigmoid(6.0))), "{z:?}");
        // (6, 7): sigmoid(-1 / 1.4) = 0.32865254651727005.
        let z = b.label(6.0, 7.0);
        assert!(z.is_ok_and(|z| close(z, 0.328_652_546_517_270_05)), "{z:?}");
        // A difference beyond the spread is clamped (margin), near-hard (bradley-terry).
        assert_eq!(rule_label(MARGIN, 15.0, 3.0, 0.0, 10.0), 1.0);
        assert_eq!(rule_label(MARGIN, 3.0, 15.0, 0.0, 10.0), 0.0);
        assert_eq!(rule_label(MARGIN, 1.0, 6.0, 0.0, 10.0), 0.25);
        assert!(close(rule_label(BT, 15.0, 3.0, 0.0, 10.0), sigmoid(12.0)));
        // Algorithm 1 through rule_z is scaled_z itself.
        assert_eq!(rule_label(Rule::Algorithm1, 1.0, 2.5, 0.0, 10.0), 0.375);
    }

    #[test]
    fn rules_winner_below_p10_keeps_its_side() {
        // History 10..=27, pair (1, 0): R_min = 1, R_max = 25, s = 24. Algorithm 1 gives 0.5
        // (the winner is at R_min); margin 0.5 + 0.5 / 24 = 0.5208333333333334; bradley-terry
        // sigmoid(1 / 2.4) = 0.6026853379784917.
        let history = || (10..=27).map(f64::from);
        let mut a = ScaledOracle::with_history(history()).unwrap();
        assert_eq!(a.label(1.0, 0.0), Ok(0.5));
        let z = ScaledOracle::with_rule(MARGIN, history())
            .unwrap()
            .label(1.0, 0.0);
        assert!(z.is_ok_and(|z| close(z, 0.5 + 0.5 / 24.0)), "{z:?}");
        let z = ScaledOracle::with_rule(BT, history())
            .unwrap()
            .label(1.0, 0.0);
        assert!(z.is_ok_and(|z| close(z, 0.602_685_337_978_491_7)), "{z:?}");
        // Strictly below R_min (bounds (1, 25), pair (0.5, 0.25)): on the winner's side.
        assert!(close(
            rule_label(MARGIN, 0.5, 0.25, 1.0, 25.0),
            0.5 + 0.5 * 0.25 / 24.0
        ));
        assert!(rule_label(BT, 0.25, 0.5, 1.0, 25.0) < 0.5);
    }

    #[test]
    fn rules_spread_zero_answer_the_sign() {
        // Twenty 5s, pair (6, 5): R_min = R_max = 5, the hard answer; ties 0.5.
        for rule in [MARGIN, BT] {
            let mut o = ScaledOracle::with_rule(rule, vec![5.0; 20]).unwrap();
            assert_eq!(o.label(6.0, 5.0), Ok(1.0), "{rule:?}");
            assert_eq!(o.label(4.0, 5.0), Ok(0.0), "{rule:?}");
            assert_eq!(o.label(5.0, 5.0), Ok(0.5), "{rule:?}");
            assert_eq!(rule_label(rule, 2.0, 3.0, 1.0, 1.0 + 1e-12), 0.0);
        }
    }

    #[test]
    fn rules_scale_a_drawn_winner_on_its_side() {
        // A simulated teacher draws the right clip although left has the larger return: the
        // strength is |d| / s, on the right's side. Bounds (0, 10), pair (4, 2).
        assert!(close(
            rule_z(MARGIN, Winner::Right, 4.0, 2.0, 0.0, 10.0),
            0.5 - 0.5 * 0.2
        ));
        assert!(close(
            rule_z(BT, Winner::Right, 4.0, 2.0, 0.0, 10.0),
            sigmoid(-2.0)
        ));
        assert_eq!(rule_z(BT, Winner::Equal, 4.0, 2.0, 0.0, 10.0), 0.5);
        // Huge returns do not overflow.
        let big = f64::MAX;
        assert!(close(
            rule_z(MARGIN, Winner::Left, 0.5 * big, 0.0, -big, big),
            0.5 + 0.5 * 0.25
        ));
    }

    #[test]
    fn rules_record_with_the_teacher_and_keep_the_history() {
        assert_eq!(ScaledOracle::new().teacher_name(), PERFECT);
        assert_eq!(
            ScaledOracle::with_history([1.0]).unwrap().teacher_name(),
            PERFECT
        );
        assert_eq!(
            ScaledOracle::with_rule(MARGIN, []).unwrap().teacher_name(),
            "perfect;rule=margin"
        );
        assert_eq!(
            ScaledOracle::with_rule(BT, []).unwrap().teacher_name(),
            "perfect;rule=bradley-terry,tau=0.1"
        );
        assert_eq!(
            ScaledOracle::with_rule(Rule::Algorithm1, []).unwrap(),
            ScaledOracle::new()
        );
        // Each rule keeps the same history as Algorithm 1.
        let pairs = [(3.0, -1.0), (7.5, 2.0), (0.0, 0.0), (-4.0, 9.0), (1.0, 1.5)];
        let mut a = ScaledOracle::new();
        let mut m = ScaledOracle::with_rule(MARGIN, []).unwrap();
        for (l, r) in pairs {
            assert!(a.label(l, r).is_ok() && m.label(l, r).is_ok());
        }
        assert_eq!(a.returns(), m.returns());
        let mut c = rlhps_shared::config::LabelerConfig::default();
        assert_eq!(Rule::of(&c), Rule::Algorithm1);
        c.scaled_rule = ScaledRule::BradleyTerry;
        c.scaled_tau = 0.3;
        assert_eq!(Rule::of(&c), Rule::BradleyTerry { tau: 0.3 });
    }

    #[test]
    fn huge_returns_do_not_overflow() {
        // r_max - r_min would overflow to inf; the halved computation gives n = 0.75.
        let big = f64::MAX;
        let z = scaled_label(0.5 * big, 0.0, -big, big);
        assert!(z.is_ok_and(|z| close(z, 0.5 + 0.5 * 0.75)), "{z:?}");
    }
}

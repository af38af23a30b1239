//! How much two answers to the same pair agree: the first measure of how weak a person's
//! supervision is. The labeling page shows a share of answered pairs again (`[labeler.human]
//! repeat_share`), to another person where one labels; every pair answered more than once is
//! scored over each two of its answers.
//!
//! - `same_side`: the share of answer pairs on the same side of 0.5 (both left, both right, or
//!   both "no difference");
//! - `mean_abs_dz`: the mean |z_a - z_b|.
//!
//! A pair is the same pair whichever side each clip was shown on: an answer about (right, left)
//! counts as 1 - z about (left, right).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The agreement of repeated answers.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Agreement {
    /// Two-answer comparisons scored (a pair answered k times gives k (k - 1) / 2).
    pub comparisons: u64,
    /// Pairs answered more than once.
    pub pairs: u64,
    /// Share of comparisons on the same side of 0.5.
    pub same_side: f64,
    /// Mean |z_a - z_b| over the comparisons.
    pub mean_abs_dz: f64,
}

/// The agreement of `answers` (left segment id, right segment id, z); None when no pair was
/// answered twice.
pub fn of(answers: impl IntoIterator<Item = (u64, u64, f64)>) -> Option<Agreement> {
    let mut by_pair: BTreeMap<(u64, u64), Vec<f64>> = BTreeMap::new();
    for (l, r, z) in answers {
        let (key, z) = if l <= r {
            ((l, r), z)
        } else {
            ((r, l), 1.0 - z)
        };
        by_pair.entry(key).or_default().push(z);
    }
    let side = |z: f64| (z - 0.5).signum() * f64::from(u8::from(z != 0.5));
    let (mut n, mut same, mut dz, mut pairs) = (0u64, 0u64, 0.0f64, 0u64);
    for zs in by_pair.values().filter(|zs| zs.len() > 1) {
        pairs += 1;
        for (i, a) in zs.iter().enumerate() {
            for b in &zs[i + 1..] {
                n += 1;
                same += u64::from(side(*a) == side(*b));
                dz += (a - b).abs();
            }
        }
    }
    (n > 0).then(|| Agreement {
        comparisons: n,
        pairs,
        same_side: same as f64 / n as f64,
        mean_abs_dz: dz / n as f64,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_agreement() {
        assert_eq!(of([(1, 2, 0.8), (3, 4, 0.2)]), None);
        // Pair (1, 2): 0.8 and 0.6 agree (|dz| 0.2); pair (3, 4) asked the other way round:
        // 0.3 about (4, 3) is 0.7 about (3, 4), against 0.2: they disagree (|dz| 0.5).
        let a = of([(1, 2, 0.8), (3, 4, 0.2), (2, 1, 0.4), (4, 3, 0.3)]).unwrap();
        assert_eq!((a.comparisons, a.pairs), (2, 2));
        assert!((a.same_side - 0.5).abs() < 1e-12);
        assert!((a.mean_abs_dz - 0.35).abs() < 1e-12);
        // Three answers to one pair: three comparisons; 0.5 agrees only with 0.5.
        let a = of([(5, 6, 0.5), (5, 6, 0.5), (5, 6, 0.9)]).unwrap();
        assert_eq!((a.comparisons, a.pairs), (3, 1));
        assert!((a.same_side - 1.0 / 3.0).abs() < 1e-12);
        assert!((a.mean_abs_dz - 0.8 / 3.0).abs() < 1e-12);
    }
}

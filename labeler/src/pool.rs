//! The pool of recent trajectory segments from which the labeler draws pairs to compare.
//!
//! [`SegmentPool`] is a bounded FIFO: it keeps the most recent `capacity` segments (index 0
//! is the oldest) and evicts the oldest on overflow, as rl-teacher draws from its last 200
//! segments. Pairs are chosen either uniformly at random ([`SegmentPool::random_pair`], the
//! paper's and rl-teacher's choice) or by ensemble disagreement
//! ([`SegmentPool::disagreement_pair`], Christiano et al. 2017: among a few random
//! candidate pairs, the one whose predicted preference `P[left > right]` varies most
//! across the reward-ensemble members).
//!
//! The pool remembers which unordered pairs of segment ids have been asked
//! ([`SegmentPool::mark_asked`]) and never proposes one of them again; selection is
//! rejection sampling with at most [`MAX_PAIR_TRIES`] draws per pair, so a pool whose pairs
//! are (nearly) all asked answers `None` instead of looping. Selection takes `&self` and
//! does not mark: the caller marks the pair once it has actually been sent for labelling.
//! Segment ids ([`PoolItem::id`]) must be unique; a remembered pair is forgotten when one
//! of its segments is evicted (it can never be proposed again anyway).

use rand::Rng;
use std::collections::{HashMap, HashSet, VecDeque};
use std::fmt;

use rlhps_shared::reward_net::sigmoid;

/// Random draws tried per pair before giving up on finding a not-yet-asked pair.
pub const MAX_PAIR_TRIES: usize = 64;

/// A segment held by a [`SegmentPool`].
pub trait PoolItem {
    /// A unique, stable id for this segment (used to remember asked pairs).
    fn id(&self) -> u64;
}

/// Why a [`SegmentPool`] could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PoolError {
    /// The requested capacity is 0.
    ZeroCapacity,
}

impl fmt::Display for PoolError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::ZeroCapacity => write!(f, "segment pool capacity must be at least 1"),
        }
    }
}

impl std::error::Error for PoolError {}

/// A bounded FIFO of the most recent segments, with pair selection and a memory of the
/// pairs already asked.
#[derive(Debug, Clone)]
pub struct SegmentPool<T> {
    items: VecDeque<T>,
    capacity: usize,
    /// Unordered pairs of ids already asked, stored as `(min, max)`.
    asked: HashSet<(u64, u64)>,
}

/// The unordered key of a pair of ids.
fn key(a: u64, b: u64) -> (u64, u64) {
    (a.min(b), a.max(b))
}

/// Population variance across members of `P_m[left > right] = sigmoid(l_m - r_m)`, or
/// `None` if the member lists are empty, of different lengths, or give a non-finite value.
fn preference_variance(left: &[f64], right: &[f64]) -> Option<f64> {
    if left.is_empty() || left.len() != right.len() {
        return None;
    }
    let probs: Vec<f64> = left
        .iter()
        .zip(right)
        .map(|(l, r)| sigmoid(l - r))
        .collect();
    if probs.iter().any(|p| !p.is_finite()) {
        return None;
    }
    let n = probs.len() as f64;
    let mean = probs.iter().sum::<f64>() / n;
    Some(probs.iter().map(|p| (p - mean) * (p - mean)).sum::<f64>() / n)
}

impl<T> SegmentPool<T> {
    /// An empty pool holding at most `capacity` segments.
    ///
    /// Errors with [`PoolError::ZeroCapacity`] when `capacity == 0`.
    pub fn new(capacity: usize) -> Result<Self, PoolError> {
        if capacity == 0 {
            return Err(PoolError::ZeroCapacity);
        }
        Ok(Self {
            items: VecDeque::with_capacity(capacity),
            capacity,
            asked: HashSet::new(),
        })
    }

    /// The most segments the pool holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Number of segments held.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether the pool holds no segment.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The segment at `index` (0 = oldest), if any.
    pub fn get(&self, index: usize) -> Option<&T> {
        self.items.get(index)
    }

    /// The segments, oldest first.
    pub fn iter(&self) -> impl Iterator<Item = &T> {
        self.items.iter()
    }

    /// Number of remembered asked pairs.
    pub fn asked_len(&self) -> usize {
        self.asked.len()
    }

    /// Whether the unordered pair of ids `(a, b)` has been marked as asked.
    pub fn was_asked_ids(&self, a: u64, b: u64) -> bool {
        self.asked.contains(&key(a, b))
    }

    /// Remember the unordered pair of ids `(a, b)` as asked, e.g. to restore the set after
    /// a restart. Returns `false` if it was already remembered.
    pub fn mark_asked_ids(&mut self, a: u64, b: u64) -> bool {
        self.asked.insert(key(a, b))
    }
}

impl<T: PoolItem> SegmentPool<T> {
    /// Add a segment, evicting and returning the oldest one if the pool is full. Asked
    /// pairs involving the evicted segment are forgotten (cost O(asked pairs)).
    pub fn push(&mut self, item: T) -> Option<T> {
        let evicted = if self.items.len() >= self.capacity {
            self.items.pop_front()
        } else {
            None
        };
        if let Some(old) = &evicted {
            let id = old.id();
            self.asked.retain(|&(a, b)| a != id && b != id);
        }
        self.items.push_back(item);
        evicted
    }

    /// Remember the pair of segments at indices `i` and `j` as asked. Returns `false` (and
    /// remembers nothing) if an index is out of range, `i == j`, or the pair was already
    /// remembered.
    pub fn mark_asked(&mut self, i: usize, j: usize) -> bool {
        match (self.items.get(i), self.items.get(j)) {
            (Some(a), Some(b)) if i != j => {
                let (a, b) = (a.id(), b.id());
                self.mark_asked_ids(a, b)
            }
            _ => false,
        }
    }

    /// Whether the pair at indices `(i, j)` may be proposed: distinct ids, not yet asked.
    fn pair_open(&self, i: usize, j: usize) -> bool {
        match (self.items.get(i), self.items.get(j)) {
            (Some(a), Some(b)) => a.id() != b.id() && !self.was_asked_ids(a.id(), b.id()),
            _ => false,
        }
    }

    /// Two distinct indices `(left, right)` drawn uniformly among the ordered pairs of
    /// segments whose unordered pair has not been asked yet (rejection sampling, at most
    /// [`MAX_PAIR_TRIES`] draws). `None` with fewer than 2 segments, or when no open pair
    /// was found within the tries.
    pub fn random_pair(&self, rng: &mut impl Rng) -> Option<(usize, usize)> {
        let n = self.items.len();
        if n < 2 {
            return None;
        }
        for _ in 0..MAX_PAIR_TRIES {
            let i = rng.random_range(0..n);
            let mut j = rng.random_range(0..n - 1);
            if j >= i {
                j += 1;
            }
            if self.pair_open(i, j) {
                return Some((i, j));
            }
        }
        None
    }

    /// Christiano's ensemble-disagreement selection: draw `candidates` pairs with
    /// [`SegmentPool::random_pair`] (`0` counts as 1), compute for each member `m` of the
    /// reward ensemble `P_m[left > right] = sigmoid(R_left_m - R_right_m)` from
    /// `member_returns` (the predicted return of a segment under each member), and return
    /// the candidate with the largest population variance of `P_m` across members (the
    /// earliest drawn on ties, so ties break at random).
    ///
    /// Candidates whose member returns are unavailable (`None`, empty, lengths differing
    /// between the two segments, or non-finite) are skipped; if none is usable, the first
    /// candidate is returned, which is exactly what `random_pair` would have returned. Each
    /// segment's `member_returns` is evaluated at most once per call. `None` when
    /// `random_pair` finds no pair.
    pub fn disagreement_pair(
        &self,
        rng: &mut impl Rng,
        candidates: usize,
        member_returns: impl Fn(&T) -> Option<Vec<f64>>,
    ) -> Option<(usize, usize)> {
        let mut cache: HashMap<usize, Option<Vec<f64>>> = HashMap::new();
        let mut first = None;
        let mut best: Option<((usize, usize), f64)> = None;
        for _ in 0..candidates.max(1) {
            let Some((i, j)) = self.random_pair(rng) else {
                break;
            };
            first.get_or_insert((i, j));
            for k in [i, j] {
                cache
                    .entry(k)
                    .or_insert_with(|| self.items.get(k).and_then(&member_returns));
            }
            let var = match (cache.get(&i), cache.get(&j)) {
                (Some(Some(l)), Some(Some(r))) => preference_variance(l, r),
                _ => None,
            };
            if let Some(v) = var
                && best.is_none_or(|(_, b)| v > b)
            {
                best = Some(((i, j), v));
            }
        }
        best.map(|(p, _)| p).or(first)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[derive(Debug, Clone, PartialEq)]
    struct Seg {
        id: u64,
        members: Option<Vec<f64>>,
    }

    impl PoolItem for Seg {
        fn id(&self) -> u64 {
            self.id
        }
    }

    fn seg(id: u64) -> Seg {
        Seg { id, members: None }
    }

    fn seg_m(id: u64, members: &[f64]) -> Seg {
        Seg {
            id,
            members: Some(members.to_vec()),
        }
    }

    fn pool(cap: usize, ids: impl IntoIterator<Item = u64>) -> SegmentPool<Seg> {
        let mut p = SegmentPool::new(cap).unwrap_or_else(|_| panic!("capacity {cap}"));
        for id in ids {
            p.push(seg(id));
        }
        p
    }

    fn unordered(p: (usize, usize)) -> (usize, usize) {
        (p.0.min(p.1), p.0.max(p.1))
    }

    #[test]
    fn zero_capacity_rejected() {
        assert_eq!(
            SegmentPool::<Seg>::new(0).err(),
            Some(PoolError::ZeroCapacity)
        );
    }

    #[test]
    fn fifo_eviction() {
        let mut p = pool(3, 0..3);
        assert_eq!(p.len(), 3);
        assert_eq!(p.push(seg(3)), Some(seg(0)));
        assert_eq!(p.push(seg(4)), Some(seg(1)));
        let ids: Vec<u64> = p.iter().map(|s| s.id).collect();
        assert_eq!(ids, [2, 3, 4]);
        assert_eq!(p.get(0).map(|s| s.id), Some(2));
        assert_eq!(p.get(3), None);
        assert_eq!(p.capacity(), 3);
    }

    #[test]
    fn random_pair_needs_two() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        assert_eq!(pool(4, []).random_pair(&mut rng), None);
        assert_eq!(pool(4, [7]).random_pair(&mut rng), None);
        assert!(pool(4, [7, 8]).random_pair(&mut rng).is_some());
    }

    #[test]
    fn random_pair_is_distinct_and_uniform() {
        // 3 segments -> 6 ordered pairs, each expected 6000 / 6 = 1000 times; allow
        // +-15 % (a binomial sd is ~29, so this is a > 5 sd margin).
        let p = pool(3, 0..3);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut counts = HashMap::new();
        for _ in 0..6000 {
            let (i, j) = p.random_pair(&mut rng).unwrap_or((0, 0));
            assert_ne!(i, j);
            *counts.entry((i, j)).or_insert(0_u32) += 1;
        }
        assert_eq!(counts.len(), 6);
        for (pair, c) in counts {
            assert!((850..=1150).contains(&c), "{pair:?}: {c}");
        }
    }

    #[test]
    fn asked_pairs_are_not_repeated() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let mut p = pool(4, [10, 11]);
        assert!(p.mark_asked(1, 0));
        assert!(!p.mark_asked(0, 1), "already remembered, either order");
        assert!(p.was_asked_ids(10, 11) && p.was_asked_ids(11, 10));
        assert_eq!(p.random_pair(&mut rng), None);
        // Add a third: pairs {0,1} asked, {0,2} asked -> only {1,2} is left.
        p.push(seg(12));
        assert!(p.mark_asked_ids(10, 12));
        for _ in 0..200 {
            assert_eq!(p.random_pair(&mut rng).map(unordered), Some((1, 2)));
        }
        assert!(!p.mark_asked(0, 0) && !p.mark_asked(0, 9));
        assert_eq!(p.asked_len(), 2);
    }

    #[test]
    fn duplicate_ids_never_paired() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let p = pool(4, [5, 5]);
        assert_eq!(p.random_pair(&mut rng), None);
    }

    #[test]
    fn eviction_forgets_asked_pairs_of_evicted() {
        let mut p = pool(3, [1, 2, 3]);
        assert!(p.mark_asked_ids(1, 2));
        assert!(p.mark_asked_ids(2, 3));
        p.push(seg(4)); // evicts 1: forgets (1, 2), keeps (2, 3)
        assert_eq!(p.asked_len(), 1);
        assert!(p.was_asked_ids(2, 3) && !p.was_asked_ids(1, 2));
    }

    #[test]
    fn sigmoid_and_variance_values() {
        assert_eq!(sigmoid(0.0), 0.5);
        // sigmoid(5) = 1 / (1 + e^-5) = 0.9933071490757153.
        assert!((sigmoid(5.0) - 0.993_307_149_075_715_3).abs() < 1e-15);
        assert!((sigmoid(-5.0) + sigmoid(5.0) - 1.0).abs() < 1e-15);
        // Extreme inputs stay finite.
        assert_eq!(sigmoid(1e4), 1.0);
        assert_eq!(sigmoid(-1e4), 0.0);
        // Two members with diffs +5 / -5: p = {0.99331, 0.00669}, mean 0.5,
        // variance = (0.99331 - 0.5)^2 = 0.2433522.
        let v = preference_variance(&[5.0, 0.0], &[0.0, 5.0]).unwrap_or(-1.0);
        assert!((v - (sigmoid(5.0) - 0.5).powi(2)).abs() < 1e-15, "{v}");
        assert!((v - 0.243_352_2).abs() < 1e-6, "{v}");
        // Unanimous members -> 0.
        assert_eq!(preference_variance(&[1.0, 1.0], &[0.0, 0.0]), Some(0.0));
        assert_eq!(preference_variance(&[], &[]), None);
        assert_eq!(preference_variance(&[1.0], &[1.0, 2.0]), None);
        assert_eq!(preference_variance(&[f64::NAN], &[1.0]), None);
        assert_eq!(
            preference_variance(&[f64::INFINITY], &[f64::INFINITY]),
            None
        );
    }

    fn members(s: &Seg) -> Option<Vec<f64>> {
        s.members.clone()
    }

    #[test]
    fn disagreement_picks_max_variance_pair() {
        // Member returns: seg 0 [0, 0], seg 1 [0, 0], seg 2 [5, -5], seg 3 [-5, 5].
        // Variances: {0,1}: 0; {0,2},{0,3},{1,2},{1,3}: diffs +-5 -> 0.24335;
        // {2,3}: diffs +-10 -> (sigmoid(10) - 0.5)^2 = 0.249955. So {2,3} wins whenever it
        // is among the candidates; with 100 candidates over 12 ordered pairs it always is.
        let mut p = SegmentPool::new(8).unwrap_or_else(|_| panic!());
        for (id, m) in [
            (0, [0.0, 0.0]),
            (1, [0.0, 0.0]),
            (2, [5.0, -5.0]),
            (3, [-5.0, 5.0]),
        ] {
            p.push(seg_m(id, &m));
        }
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let got = p.disagreement_pair(&mut rng, 100, members).map(unordered);
            assert_eq!(got, Some((2, 3)), "seed {seed}");
        }
        // Once {2,3} is asked, the next best (0.24335) is any pair with one of 2/3.
        assert!(p.mark_asked(2, 3));
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let got = p.disagreement_pair(&mut rng, 100, members);
        assert!(got.is_some_and(|(i, j)| (i >= 2) != (j >= 2)), "{got:?}");
    }

    #[test]
    fn disagreement_falls_back_to_random_pair() {
        let p = pool(10, 0..10); // no member returns at all
        for seed in 0..10 {
            let mut a = ChaCha8Rng::seed_from_u64(seed);
            let mut b = a.clone();
            assert_eq!(
                p.disagreement_pair(&mut a, 8, members),
                p.random_pair(&mut b)
            );
        }
        // candidates = 0 behaves as 1, i.e. a plain random pair.
        let mut a = ChaCha8Rng::seed_from_u64(99);
        let mut b = a.clone();
        let p2 = {
            let mut q = SegmentPool::new(4).unwrap_or_else(|_| panic!());
            for id in 0..4 {
                q.push(seg_m(id, &[id as f64, -(id as f64)]));
            }
            q
        };
        assert_eq!(
            p2.disagreement_pair(&mut a, 0, members),
            p2.random_pair(&mut b)
        );
        assert_eq!(
            pool(4, [1]).disagreement_pair(&mut a, 5, members),
            None,
            "fewer than 2 segments"
        );
    }

    #[test]
    fn disagreement_uses_only_available_members() {
        // Only segs 1 and 3 have member returns: the only usable pair is {1,3}.
        let mut p = SegmentPool::new(4).unwrap_or_else(|_| panic!());
        p.push(seg(0));
        p.push(seg_m(1, &[1.0, 2.0]));
        p.push(seg(2));
        p.push(seg_m(3, &[2.0, 1.0]));
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        assert_eq!(
            p.disagreement_pair(&mut rng, 200, members).map(unordered),
            Some((1, 3))
        );
    }

    #[test]
    fn single_member_ensemble_is_random() {
        // One member -> every variance is 0 -> the first candidate wins.
        let mut p = SegmentPool::new(6).unwrap_or_else(|_| panic!());
        for id in 0..6 {
            p.push(seg_m(id, &[id as f64]));
        }
        let mut a = ChaCha8Rng::seed_from_u64(11);
        let mut b = a.clone();
        assert_eq!(
            p.disagreement_pair(&mut a, 10, members),
            p.random_pair(&mut b)
        );
    }

    #[test]
    fn member_returns_evaluated_once_per_segment() {
        use std::cell::Cell;
        let mut p = SegmentPool::new(3).unwrap_or_else(|_| panic!());
        for id in 0..3 {
            p.push(seg_m(id, &[id as f64, 0.0]));
        }
        let calls = Cell::new(0_u32);
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let got = p.disagreement_pair(&mut rng, 50, |s: &Seg| {
            calls.set(calls.get() + 1);
            s.members.clone()
        });
        assert!(got.is_some());
        assert!(calls.get() <= 3, "{} calls", calls.get());
    }
}

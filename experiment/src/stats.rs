//! The statistics of the rliable protocol (Agarwal et al., "Deep Reinforcement Learning at the
//! Edge of the Statistical Precipice", NeurIPS 2021): the interquartile mean, stratified-bootstrap
//! percentile confidence intervals, and the probability of improvement.
//!
//! Each follows rliable's definition (`rliable/metrics.py`, `rliable/library.py`):
//! - IQM = `scipy.stats.trim_mean(scores, 0.25)`: drop `floor(0.25 n)` scores at each end, average
//!   the rest (with n = 3 nothing is dropped: the IQM is the mean).
//! - Stratified bootstrap: resample runs with replacement *within each task* (here: robot), keep
//!   the number of runs per task; the CI is the 2.5th and 97.5th percentiles of the statistic over
//!   the resamples (`method='percentile'`).
//! - P(X > Y) per task = (1 / (n m)) sum_i sum_j S(x_i, y_j), S = 1 if x_i > y_j, 1/2 if equal,
//!   0 else (the Mann-Whitney U statistic over n m); across tasks, the mean of the per-task values.
//!   Its CI resamples X and Y independently within each task.

use rand::Rng;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// Bootstrap resamples for every interval (rliable's default is 50 000; 10 000 puts the
/// percentile's Monte-Carlo error well under the second decimal of the reported figures).
pub const REPS: usize = 10_000;

/// Seed of the report's bootstrap, so the same summaries give the same report.
pub const SEED: u64 = 20_211_206;

/// A point estimate with its 95 % confidence interval.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// The statistic on the data.
    pub value: f64,
    /// 2.5th percentile of the bootstrap distribution.
    pub lo: f64,
    /// 97.5th percentile.
    pub hi: f64,
}

/// Arithmetic mean (NaN for none).
pub fn mean(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    x.iter().sum::<f64>() / x.len() as f64
}

/// Interquartile mean: `trim_mean(x, 0.25)`.
pub fn iqm(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    let mut s = x.to_vec();
    s.sort_by(f64::total_cmp);
    let cut = s.len() / 4; // floor(0.25 n)
    mean(&s[cut..s.len() - cut])
}

/// P(X > Y) for one task, ties counting one half.
pub fn prob_greater(x: &[f64], y: &[f64]) -> f64 {
    if x.is_empty() || y.is_empty() {
        return f64::NAN;
    }
    let mut s = 0.0;
    for &a in x {
        for &b in y {
            s += if a > b {
                1.0
            } else if a == b {
                0.5
            } else {
                0.0
            };
        }
    }
    s / (x.len() * y.len()) as f64
}

/// The `q`-quantile (0..=1) of sorted data, linear between order statistics (numpy's default).
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let i = pos.floor() as usize;
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + (sorted[j] - sorted[i]) * (pos - i as f64)
}

fn interval(value: f64, mut boot: Vec<f64>) -> Estimate {
    boot.retain(|v| v.is_finite());
    boot.sort_by(f64::total_cmp);
    Estimate {
        value,
        lo: quantile(&boot, 0.025),
        hi: quantile(&boot, 0.975),
    }
}

fn resample(x: &[f64], rng: &mut ChaCha8Rng, out: &mut Vec<f64>) {
    for _ in 0..x.len() {
        out.push(x[rng.random_range(0..x.len())]);
    }
}

/// `stat` over all tasks' runs pooled, with its stratified-bootstrap 95 % CI: `tasks[k]` are the
/// runs (scores) of task k.
pub fn stratified(tasks: &[Vec<f64>], stat: fn(&[f64]) -> f64, reps: usize, seed: u64) -> Estimate {
    let pooled: Vec<f64> = tasks.iter().flatten().copied().collect();
    let value = stat(&pooled);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut buf = Vec::with_capacity(pooled.len());
    let boot = (0..reps)
        .map(|_| {
            buf.clear();
            for t in tasks.iter().filter(|t| !t.is_empty()) {
                resample(t, &mut rng, &mut buf);
            }
            stat(&buf)
        })
        .collect();
    interval(value, boot)
}

/// The mean over tasks of P(X_k > Y_k), with its stratified-bootstrap 95 % CI; `pairs[k]` are
/// the runs of X and of Y on task k (tasks where either is missing are left out).
pub fn probability_of_improvement(
    pairs: &[(Vec<f64>, Vec<f64>)],
    reps: usize,
    seed: u64,
) -> Estimate {
    let pairs: Vec<&(Vec<f64>, Vec<f64>)> = pairs
        .iter()
        .filter(|(x, y)| !x.is_empty() && !y.is_empty())
        .collect();
    if pairs.is_empty() {
        return Estimate {
            value: f64::NAN,
            lo: f64::NAN,
            hi: f64::NAN,
        };
    }
    let value = mean(
        &pairs
            .iter()
            .map(|(x, y)| prob_greater(x, y))
            .collect::<Vec<_>>(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut bx, mut by) = (Vec::new(), Vec::new());
    let boot = (0..reps)
        .map(|_| {
            let mut s = 0.0;
            for (x, y) in &pairs {
                bx.clear();
                by.clear();
                resample(x, &mut rng, &mut bx);
                resample(y, &mut rng, &mut by);
                s += prob_greater(&bx, &by);
            }
            s / pairs.len() as f64
        })
        .collect();
    interval(value, boot)
}

/// Pointwise mean over runs with a 95 % bootstrap band: `runs[r][i]` is run r at point i (NaN
/// where run r has no value); returns (mean, lo, hi) per point.
pub fn mean_band(runs: &[Vec<f64>], reps: usize, seed: u64) -> Vec<(f64, f64, f64)> {
    let n = runs.iter().map(Vec::len).max().unwrap_or(0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut buf = Vec::new();
    (0..n)
        .map(|i| {
            let col: Vec<f64> = runs
                .iter()
                .filter_map(|r| r.get(i).copied())
                .filter(|v| v.is_finite())
                .collect();
            if col.is_empty() {
                return (f64::NAN, f64::NAN, f64::NAN);
            }
            let boot = (0..reps)
                .map(|_| {
                    buf.clear();
                    resample(&col, &mut rng, &mut buf);
                    mean(&buf)
                })
                .collect();
            let e = interval(mean(&col), boot);
            (e.value, e.lo, e.hi)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, Normal};

    #[test]
    fn iqm_matches_scipy_trim_mean() {
        // scipy.stats.trim_mean(x, 0.25):
        //   [1..8]            -> mean(3, 4, 5, 6) = 4.5
        //   [1, 2, 3, 4, 100] -> cut 1 each end   -> mean(2, 3, 4) = 3.0
        //   [5, 1, 9]         -> cut 0            -> 5.0
        //   [1..10]           -> cut 2 each end   -> mean(3..8) = 5.5
        assert_eq!(iqm(&[8., 7., 6., 5., 4., 3., 2., 1.]), 4.5);
        assert_eq!(iqm(&[1., 2., 3., 4., 100.]), 3.0);
        assert_eq!(iqm(&[5., 1., 9.]), 5.0);
        assert_eq!(iqm(&(1..=10).map(f64::from).collect::<Vec<_>>()), 5.5);
        assert!(iqm(&[]).is_nan());
    }

    #[test]
    fn quantiles_interpolate_like_numpy() {
        // numpy.percentile([1, 2, 3, 4], [2.5, 50, 97.5]) = [1.075, 2.5, 3.925]
        let s = [1., 2., 3., 4.];
        assert!((quantile(&s, 0.025) - 1.075).abs() < 1e-12);
        assert!((quantile(&s, 0.5) - 2.5).abs() < 1e-12);
        assert!((quantile(&s, 0.975) - 3.925).abs() < 1e-12);
    }

    #[test]
    fn probability_of_improvement_of_known_samples() {
        assert_eq!(prob_greater(&[10., 11., 12.], &[1., 2.]), 1.0);
        assert_eq!(prob_greater(&[1., 2.], &[10., 11., 12.]), 0.0);
        assert_eq!(prob_greater(&[1., 2.], &[1., 2.]), 0.5);
        // 3 > 2, 3 > 1, 1 = 1 (half), 1 < 2: (1 + 1 + 0.5 + 0) / 4.
        assert_eq!(prob_greater(&[3., 1.], &[2., 1.]), 0.625);
        // Disjoint on every task: 1 and a CI of [1, 1], whatever the resampling.
        let p = probability_of_improvement(
            &[
                (vec![5., 6., 7.], vec![1., 2., 3.]),
                (vec![100., 200.], vec![0., 50.]),
            ],
            2000,
            1,
        );
        assert_eq!((p.value, p.lo, p.hi), (1.0, 1.0, 1.0));
        let p = probability_of_improvement(&[(vec![1., 2., 3.], vec![1., 2., 3.])], 2000, 1);
        assert_eq!(p.value, 0.5);
        assert!(p.lo < 0.5 && p.hi > 0.5);
    }

    #[test]
    fn bootstrap_interval_covers_the_truth_about_95_percent_of_the_time() {
        // 400 data sets of 10 draws from N(3, 2) over 2 strata: the CI of the mean should miss 3
        // about 5 % of the time (percentile bootstrap with n = 10 undercovers a little: ~91 %).
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let d = Normal::new(3.0, 2.0).unwrap();
        let mut covered = 0;
        let trials = 400;
        for t in 0..trials {
            let tasks: Vec<Vec<f64>> = (0..2)
                .map(|_| (0..5).map(|_| d.sample(&mut rng)).collect())
                .collect();
            let e = stratified(&tasks, mean, 1000, t);
            assert!(e.lo <= e.value && e.value <= e.hi);
            if e.lo <= 3.0 && 3.0 <= e.hi {
                covered += 1;
            }
        }
        let rate = covered as f64 / trials as f64;
        assert!((0.86..=0.99).contains(&rate), "coverage {rate}");
        // The IQM of a symmetric distribution is its centre: its CI covers it too.
        let big: Vec<f64> = (0..200).map(|_| d.sample(&mut rng)).collect();
        let e = stratified(&[big], iqm, 2000, 3);
        assert!(e.lo < 3.0 && 3.0 < e.hi, "{e:?}");
        assert!(e.hi - e.lo < 1.0);
    }

    #[test]
    fn stratified_resampling_keeps_tasks_apart() {
        // Two tasks of constant scores: any resample within tasks has the same pooled mean.
        let e = stratified(&[vec![1.0; 4], vec![3.0; 4]], mean, 500, 2);
        assert_eq!((e.value, e.lo, e.hi), (2.0, 2.0, 2.0));
    }

    #[test]
    fn band_of_identical_runs_is_tight() {
        let b = mean_band(&[vec![1.0, 2.0], vec![1.0, 2.0, 9.0]], 200, 1);
        assert_eq!(b.len(), 3);
        assert_eq!(b[0], (1.0, 1.0, 1.0));
        assert_eq!(b[2], (9.0, 9.0, 9.0));
    }
}

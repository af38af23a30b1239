//! Unsupervised pre-training (PEBBLE, Lee et al. 2021; B-Pref's PrefPPO): for the run's first
//! `agent.unsupervised_steps` environment steps PPO's reward is not the learned (or true) one but a
//! particle estimate of the entropy of the states the policy visits,
//!
//!   r_t = || o_t - o_t^(k) ||,   o_t^(k) the k-th nearest other observation of the same rollout
//!
//! (normalised observations, Euclidean distance; Singh et al. 2003's k-NN entropy estimator up to
//! constants), so the policy first learns to reach states unlike the ones it already reaches, and
//! the clips the labeler sees while labels are cheapest show behaviour that no random policy's do
//! (for Swimmer a body that moves at all; for Ant strides of every cost). The distances are
//! standardised by the rollout's own mean and standard deviation and then go through the learned
//! reward's transform, so PPO sees rewards on the learned reward's scale on both sides of the switch.

/// The neighbour whose distance is the reward: PEBBLE's k.
pub const K: usize = 5;

/// The distance of each of the `n = obs.len() / dim` observations to its k-th nearest other
/// observation (the last one when there are fewer than k others; 0 for a single observation).
pub fn knn_distances(obs: &[f32], dim: usize, k: usize) -> Vec<f64> {
    let n = obs.len().checked_div(dim).unwrap_or(0);
    let mut out = Vec::with_capacity(n);
    let mut d2 = vec![0.0f32; n.saturating_sub(1)];
    for i in 0..n {
        let a = &obs[i * dim..(i + 1) * dim];
        let mut m = 0;
        for j in (0..n).filter(|&j| j != i) {
            let b = &obs[j * dim..(j + 1) * dim];
            d2[m] = a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum();
            m += 1;
        }
        if m == 0 {
            out.push(0.0);
            continue;
        }
        let idx = k.clamp(1, m) - 1;
        let (_, kth, _) = d2[..m].select_nth_unstable_by(idx, f32::total_cmp);
        out.push(f64::from(*kth).sqrt());
    }
    out
}

/// The rollout's distances standardised by their own mean and standard deviation.
pub fn standardized(d: &[f64]) -> Vec<f64> {
    let k = d.len().max(1) as f64;
    let m = d.iter().sum::<f64>() / k;
    let sd = (d.iter().map(|x| (x - m).powi(2)).sum::<f64>() / k + 1e-8).sqrt();
    d.iter().map(|x| (x - m) / sd).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn distances_are_to_the_kth_nearest_other_observation() {
        // Points 0, 1, 3, 6 on a line (in the first of two dimensions; the second is constant).
        let obs = [0.0, 2.0, 1.0, 2.0, 3.0, 2.0, 6.0, 2.0];
        assert_eq!(knn_distances(&obs, 2, 1), vec![1.0, 1.0, 2.0, 3.0]);
        assert_eq!(knn_distances(&obs, 2, 2), vec![3.0, 2.0, 3.0, 5.0]);
        // Fewer than k others: the farthest.
        assert_eq!(knn_distances(&obs, 2, 5), vec![6.0, 5.0, 3.0, 6.0]);
        assert_eq!(knn_distances(&obs[..2], 2, 5), vec![0.0]);
        assert!(knn_distances(&[], 2, 5).is_empty());
        // In several dimensions: a 3-4-5 triangle.
        let tri = [0.0, 0.0, 3.0, 0.0, 0.0, 4.0];
        assert_eq!(knn_distances(&tri, 2, 2), vec![4.0, 5.0, 5.0]);
    }

    #[test]
    fn standardised_distances_have_zero_mean_and_unit_variance() {
        let z = standardized(&[1.0, 2.0, 3.0, 6.0]);
        let mean = z.iter().sum::<f64>() / 4.0;
        let var = z.iter().map(|x| x * x).sum::<f64>() / 4.0;
        assert!(mean.abs() < 1e-12 && (var - 1.0).abs() < 1e-6, "{z:?}");
        assert!(z[3] > z[2] && z[2] > z[1]);
        // A constant rollout: all zero, no NaN.
        assert_eq!(standardized(&[2.0, 2.0]), vec![0.0, 0.0]);
    }
}

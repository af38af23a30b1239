//! An exploration bonus from the reward ensemble's disagreement (RUNE, Liang et al. 2022,
//! "Reward Uncertainty for Exploration in Preference-based Reinforcement Learning"): the learner's
//! reward for step t is the ensemble mean plus beta_t times the members' standard deviation,
//!
//!   r_t = mean_m r_m(o_t, a_t) + beta_t std_m r_m(o_t, a_t),   beta_t = beta_0 0.5^(T / halflife)
//!
//! with T the agent's environment steps so far, so the policy is drawn towards the states and
//! actions the reward model knows least about while it is still being fitted, and the bonus fades
//! as the labels run out. The sum is standardised with the running statistics of the mean alone
//! (the bonus never shifts what "average" means), then transformed as without it.

/// beta_t: the bonus weight after `step` environment steps; `None` when the bonus is off.
pub fn weight(beta0: f64, halflife: f64, step: u64) -> Option<f64> {
    (beta0 > 0.0).then(|| beta0 * 0.5f64.powf(step as f64 / halflife))
}

/// Per step, the members' mean and their (population) standard deviation; `members[m][t]` is
/// member m's reward for step t, every member the same length.
pub fn mean_and_spread(members: &[Vec<f32>]) -> (Vec<f32>, Vec<f32>) {
    let n = members.first().map_or(0, Vec::len);
    let k = members.len().max(1) as f64;
    let mut mean = Vec::with_capacity(n);
    let mut spread = Vec::with_capacity(n);
    for t in 0..n {
        let m = members.iter().map(|r| f64::from(r[t])).sum::<f64>() / k;
        let var = members
            .iter()
            .map(|r| (f64::from(r[t]) - m).powi(2))
            .sum::<f64>()
            / k;
        mean.push(m as f32);
        spread.push(var.sqrt() as f32);
    }
    (mean, spread)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_weight_halves_every_halflife_and_is_off_at_zero() {
        assert_eq!(weight(0.0, 1e5, 0), None);
        assert_eq!(weight(2.0, 1e5, 0), Some(2.0));
        assert!((weight(2.0, 1e5, 100_000).unwrap() - 1.0).abs() < 1e-12);
        assert!((weight(2.0, 1e5, 300_000).unwrap() - 0.25).abs() < 1e-12);
    }

    #[test]
    fn the_spread_is_the_members_disagreement_per_step() {
        let members = vec![
            vec![1.0, 0.0, 2.0],
            vec![1.0, 2.0, 2.0],
            vec![1.0, 4.0, 2.0],
        ];
        let (mean, spread) = mean_and_spread(&members);
        assert_eq!(mean, vec![1.0, 2.0, 2.0]);
        assert_eq!(spread[0], 0.0);
        assert!((spread[1] - (8.0f32 / 3.0).sqrt()).abs() < 1e-6);
        assert_eq!(spread[2], 0.0);
    }
}

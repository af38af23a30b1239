//! The trainer's unit tests: the learned-reward transforms, the first policy std, explained
//! variance.

use super::*;

#[test]
fn learned_reward_transforms_use_running_or_rollout_statistics() {
    let early: Vec<f32> = (0..100).map(|i| (i as f32 * 0.37).sin()).collect();
    // A later rollout whose predictions all lie far above the early ones.
    let late: Vec<f32> = early.iter().map(|x| x + 5.0).collect();
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let spread = |v: &[f64]| {
        v.iter().copied().fold(f64::MIN, f64::max) - v.iter().copied().fold(f64::MAX, f64::min)
    };
    let mut running = RunningMeanStd::new(1);
    // A long history of early predictions (as a run's first rollouts), then the late ones.
    for _ in 0..30 {
        learned_rewards(&early, &[], &mut running, LearnedRewardTransform::Sigmoid);
    }
    let squashed = learned_rewards(&late, &[], &mut running, LearnedRewardTransform::Sigmoid);
    // Against the running statistics the late states all sit on the sigmoid's flat top.
    assert!(
        mean(&squashed) > 0.95 && spread(&squashed) < 0.1,
        "{squashed:?}"
    );
    let mut rollout = RunningMeanStd::new(1);
    for _ in 0..30 {
        learned_rewards(
            &early,
            &[],
            &mut rollout,
            LearnedRewardTransform::SigmoidRollout,
        );
    }
    let spread_out = learned_rewards(
        &late,
        &[],
        &mut rollout,
        LearnedRewardTransform::SigmoidRollout,
    );
    // Against their own rollout they spread over the steep part, around 0.5, in (0, 1).
    assert!((mean(&spread_out) - 0.5).abs() < 0.05, "{spread_out:?}");
    assert!(spread(&spread_out) > 0.5);
    assert!(spread_out.iter().all(|&x| x > 0.0 && x < 1.0));
    // ... and a constant shift of every prediction changes nothing.
    let again = learned_rewards(
        &early,
        &[],
        &mut rollout,
        LearnedRewardTransform::SigmoidRollout,
    );
    for (a, b) in again.iter().zip(&spread_out) {
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }
    // Both kept the running statistics up to date.
    assert!((rollout.count - running.count - 100.0).abs() < 1e-6);
    let z = learned_rewards(
        &late,
        &[],
        &mut running,
        LearnedRewardTransform::Standardize,
    );
    assert!(z.iter().any(|&x| x > 1.0), "standardize is not squashed");
    // Softplus: ln(1 + e^z) on the running statistics, hand-computed at z = -1 and 1, positive
    // everywhere, nearly 0 far below the mean and nearly z far above it (not flat like the sigmoid).
    let mut sp = RunningMeanStd::new(1);
    let pair = [-1.0f32, 1.0];
    let s = learned_rewards(&pair, &[], &mut sp, LearnedRewardTransform::Softplus);
    // After one update the running mean is 0 and the running variance ~1 (RunningMeanStd's
    // tiny prior count aside), so z = -1, 1: ln(1 + e^-1) = 0.31326, ln(1 + e) = 1.31326.
    assert!((s[0] - 0.313_261_7).abs() < 1e-3, "{s:?}");
    assert!((s[1] - 1.313_261_7).abs() < 1e-3, "{s:?}");
    let history: Vec<f32> = (0..100_000)
        .map(|i| if i % 2 == 0 { -1.0 } else { 1.0 })
        .collect();
    let mut sp = RunningMeanStd::new(1);
    learned_rewards(&history, &[], &mut sp, LearnedRewardTransform::Softplus);
    // Against that history (mean 0, std ~1) these are z ~ -40, 0, 40, 80.
    let far = learned_rewards(
        &[-40.0, 0.0, 40.0, 80.0],
        &[],
        &mut sp,
        LearnedRewardTransform::Softplus,
    );
    assert!(far.iter().all(|x| x.is_finite() && *x > 0.0), "{far:?}");
    assert!(far[0] < 1e-12, "{far:?}");
    assert!((far[1] - std::f64::consts::LN_2).abs() < 0.01, "{far:?}");
    assert!(
        (far[3] - 2.0 * far[2]).abs() < 0.1,
        "linear above the mean: {far:?}"
    );
    // Raw: the predictions plus the bonus as they are, whatever the history, while the running
    // statistics still follow them (the metrics report them).
    let before = sp.count;
    let raw = learned_rewards(
        &[-40.0, 0.0, 3.5],
        &[0.5, 0.0, -0.5],
        &mut sp,
        LearnedRewardTransform::Raw,
    );
    assert_eq!(raw, vec![-39.5, 0.0, 3.0]);
    assert!((sp.count - before - 3.0).abs() < 1e-9);
    let cfg = RunConfig::parse("[agent]\nlearned_reward = \"raw\"\n", "test").expect("raw parses");
    assert_eq!(cfg.agent.learned_reward, LearnedRewardTransform::Raw);
    let cfg = RunConfig::parse("[agent]\nlearned_reward = \"softplus\"\n", "test")
        .expect("softplus parses");
    assert_eq!(cfg.agent.learned_reward, LearnedRewardTransform::Softplus);
    let cfg = RunConfig::parse("[agent]\nlearned_reward = \"sigmoid-rollout\"\n", "test")
        .expect("sigmoid-rollout parses");
    assert_eq!(
        cfg.agent.learned_reward,
        LearnedRewardTransform::SigmoidRollout
    );
}

#[test]
fn init_logstd_sets_the_first_policy_std_and_bad_values_are_refused() {
    let std_of = |text: &str| {
        let cfg = RunConfig::parse(text, "test").expect("parses");
        let t = Trainer::new(cfg).expect("hopper trainer");
        let l: Vec<f32> = t
            .policy
            .logstd
            .flatten_all()
            .and_then(|l| l.to_vec1())
            .expect("logstd");
        l.iter().map(|x| x.exp()).collect::<Vec<f32>>()
    };
    assert!(std_of("").iter().all(|&s| s == 1.0));
    let std = std_of("[agent.ppo]\ninit_logstd = -1.0\n");
    assert_eq!(std.len(), 3);
    assert!(
        std.iter().all(|&s| (s - (-1f32).exp()).abs() < 1e-6),
        "{std:?}"
    );
    let e = RunConfig::parse("[agent.ppo]\ninit_logstd = -9.0\n", "test")
        .expect_err("out of range")
        .to_string();
    assert!(
        e.contains("agent.ppo.init_logstd") && e.contains("[-5, 2]"),
        "{e}"
    );
}

#[test]
fn explained_variance_of_perfect_and_useless_critics() {
    let r = [1.0f32, 2.0, 3.0, 4.0];
    assert!((explained_variance(&r, &r) - 1.0).abs() < 1e-12);
    assert!(explained_variance(&[0.0; 4], &r).abs() < 1e-12);
    assert!(explained_variance(&[0.0; 4], &[2.0; 4]).is_nan());
}

#[test]
fn the_exploration_bonus_raises_the_reward_of_disputed_steps_and_not_the_statistics() {
    // Two rollouts of the same predictions, one with a bonus on its second half only.
    let r: Vec<f32> = (0..100).map(|i| (i % 10) as f32 * 0.1).collect();
    let extra: Vec<f32> = (0..100).map(|i| if i < 50 { 0.0 } else { 0.5 }).collect();
    let (mut plain, mut with) = (RunningMeanStd::new(1), RunningMeanStd::new(1));
    for transform in [
        LearnedRewardTransform::Sigmoid,
        LearnedRewardTransform::Standardize,
    ] {
        let a = learned_rewards(&r, &[], &mut plain, transform);
        let b = learned_rewards(&r, &extra, &mut with, transform);
        assert_eq!(
            plain.mean, with.mean,
            "the bonus is not in the running statistics"
        );
        assert_eq!(plain.var, with.var);
        for t in 0..100 {
            if t < 50 {
                assert_eq!(a[t], b[t], "no bonus, the same reward");
            } else {
                assert!(b[t] > a[t], "step {t}: {} <= {}", b[t], a[t]);
            }
        }
        let s = learned_reward_stats(&r, &extra, &b, &[0.0; 100], &with);
        let sd = (with.var[0] + 1e-8).sqrt();
        assert!((s.bonus_mean - 0.25 / sd).abs() < 1e-6, "{s:?}");
    }
}

#[test]
fn learned_reward_stats_report_spread_saturation_and_correlation_with_the_truth() {
    // Predictions that follow the true reward (2x + 1), ten of them far out.
    let truth: Vec<f64> = (0..100).map(|i| f64::from(i) * 0.1).collect();
    let mut r: Vec<f32> = truth.iter().map(|&t| (2.0 * t + 1.0) as f32).collect();
    let mut rms = RunningMeanStd::new(1);
    rms.mean[0] = 1.0;
    rms.var[0] = 1.0;
    let given = learned_rewards(&r, &[], &mut rms.clone(), LearnedRewardTransform::Sigmoid);
    let s = learned_reward_stats(&r, &[], &given, &truth, &rms);
    assert!((s.true_corr - 1.0).abs() < 1e-6, "{s:?}");
    assert!((s.raw_mean - 10.9).abs() < 1e-4, "{s:?}");
    assert!((s.running_mean - 1.0).abs() < 1e-9 && (s.running_std - 1.0).abs() < 1e-6);
    // |r - 1| > 3 for every step with 2t > 3.0001 (the std's 1e-8), t >= 1.6: 84 of the 100.
    assert!((s.saturated_share - 0.84).abs() < 1e-9, "{s:?}");
    assert!(s.given_mean > 0.5 && s.given_mean < 1.0);
    // Reversed predictions correlate -1; constant ones have no correlation.
    r.reverse();
    let s = learned_reward_stats(&r, &[], &given, &truth, &rms);
    assert!((s.true_corr + 1.0).abs() < 1e-6, "{s:?}");
    let s = learned_reward_stats(&[3.0; 100], &[], &given, &truth, &rms);
    assert!(s.true_corr.is_nan() && s.raw_std == 0.0);
}

#[test]
fn the_benchmarks_true_reward_control_trains_as_ppo_does_and_still_evaluates_the_ensemble() {
    // `bench pipeline`'s same-workload row: a learned-reward trainer with an ensemble and
    // `train_on_true_reward` must update exactly as true-reward PPO from the same seed, while
    // still evaluating the ensemble and reporting its statistics; without the flag it must not.
    let ppo = "env = \"hopper\"\n[agent]\ntotal_timesteps = 4096\n[agent.ppo]\nnum_steps = 512\nnum_minibatches = 8\nupdate_epochs = 2\n";
    let learned = ppo.replace("[agent]\n", "[agent]\nreward = \"learned\"\n");
    let with_ensemble = |flag: bool| {
        let mut t = with_test_ensemble(&learned);
        t.train_on_true_reward = flag;
        t
    };
    let mut truth = Trainer::new(RunConfig::parse(ppo, "test").expect("config")).expect("trainer");
    let mut control = with_ensemble(true);
    let mut learner = with_ensemble(false);
    let flat = policy_values;
    for _ in 0..2 {
        truth.iterate().expect("iterate");
        let c = control.iterate().expect("iterate");
        assert!(c.updated, "the control updates from the first rollout");
        let stats = c.learned.expect("the ensemble was evaluated");
        assert!(
            stats.raw_std > 0.0 && stats.true_corr.is_finite(),
            "{stats:?}"
        );
        learner.iterate().expect("iterate");
    }
    assert_eq!(
        flat(&truth),
        flat(&control),
        "bit for bit PPO on the true reward"
    );
    assert_ne!(
        flat(&truth),
        flat(&learner),
        "the learned reward trains another policy"
    );
}

#[test]
fn a_trainer_with_the_exploration_bonus_pays_the_ensembles_disagreement_and_without_it_none() {
    // Two learned-reward trainers from the same seed and ensemble (two members that disagree,
    // random initialisations): with uncertainty_bonus the first rollout's rewards carry a positive
    // bonus, decayed by the half-life from the steps already taken; without it none, and the two
    // see the same predictions (the bonus never enters the running statistics' input).
    let base = "env = \"hopper\"\n[agent]\nreward = \"learned\"\ntotal_timesteps = 4096\n[agent.ppo]\nnum_steps = 512\nnum_minibatches = 8\nupdate_epochs = 2\n";
    let trainer =
        |extra: &str| with_test_ensemble(&base.replace("[agent]\n", &format!("[agent]\n{extra}")));
    let mut plain = trainer("");
    let mut bonus = trainer("uncertainty_bonus = 2.0\nuncertainty_halflife = 128.0\n");
    let (a, b) = (
        plain.iterate().expect("iterate"),
        bonus.iterate().expect("iterate"),
    );
    let (a, b) = (a.learned.expect("stats"), b.learned.expect("stats"));
    assert_eq!(a.bonus_mean, 0.0);
    assert!(b.bonus_mean > 0.0, "{b:?}");
    assert_eq!(
        (a.raw_mean, a.raw_std),
        (b.raw_mean, b.raw_std),
        "the same predictions"
    );
    assert!(
        b.given_mean > a.given_mean,
        "the bonus raises the rewards: {a:?} {b:?}"
    );
    // One rollout later (512 more steps, four half-lives) the disagreement is paid 16x less.
    let second = bonus.iterate().expect("iterate").learned.expect("stats");
    assert!(second.bonus_mean < b.bonus_mean, "{second:?} {b:?}");
}

/// A trainer of the config `text` holding a small random reward ensemble (two members of 16
/// hidden units, seed 7), as if the predictor had published one.
fn with_test_ensemble(text: &str) -> Trainer {
    let mut t = Trainer::new(RunConfig::parse(text, "test").expect("config")).expect("trainer");
    let spec = rlhps_shared::reward_net::RewardNetSpec {
        obs_dim: t.config.reward_obs_dim(),
        act_dim: t.env.act_dim(),
        hidden: 16,
        members: 2,
        activation: Default::default(),
        action_squares: false,
    };
    t.ensemble = Some(RewardEnsemble::new(spec, 7).expect("ensemble"));
    t
}

#[test]
fn unsupervised_pre_training_trains_on_the_state_entropy_without_a_reward_model_then_stops() {
    // A learned-reward trainer with no reward model: normally no rollout is trained on until the
    // first weights. With two rollouts of pre-training it trains on the state entropy (the rewards
    // the rollout's k-NN distances, standardised and through the sigmoid), then waits as before.
    let text = "env = \"hopper\"\n[agent]\nreward = \"learned\"\ntotal_timesteps = 4096\nunsupervised_steps = 1024\n[agent.ppo]\nnum_steps = 512\nnum_minibatches = 8\nupdate_epochs = 2\nnormalize_reward = false\n";
    let mut t = Trainer::new(RunConfig::parse(text, "test").expect("config")).expect("trainer");
    let before = policy_values(&t);
    for i in 0..2 {
        let r = t.iterate().expect("iterate");
        assert!(r.updated, "pre-training rollout {i} trains");
        assert!(r.learned.is_none());
        let d = r
            .state_entropy
            .expect("a pre-training rollout reports its entropy");
        assert!(d > 0.0 && d.is_finite(), "{d}");
        // The rewards PPO got are the rollout's own distances, standardised, through the sigmoid.
        let want: Vec<f64> = entropy::standardized(&entropy::knn_distances(
            &t.buffer.obs,
            t.env.obs_dim(),
            entropy::K,
        ))
        .into_iter()
        .map(|z| 1.0 / (1.0 + (-z).exp()))
        .collect();
        let got: Vec<f64> = t.buffer.rewards.iter().map(|&r| f64::from(r)).collect();
        assert_eq!(got.len(), want.len());
        // Truncated steps add gamma V(final); Hopper's early episodes end by falling, not by time.
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() < 1e-5, "{g} vs {w}");
        }
    }
    assert_ne!(
        policy_values(&t),
        before,
        "the pre-training moved the policy"
    );
    // Step 1024 reached: the learned reward again, and without weights no update.
    let r = t.iterate().expect("iterate");
    assert!(!r.updated && r.state_entropy.is_none(), "{:?}", r.updated);
    // The same config with the true reward trains on the true reward once pre-training is over.
    let mut truth = Trainer::new(
        RunConfig::parse(&text.replace("\"learned\"", "\"true\""), "test").expect("config"),
    )
    .expect("trainer");
    for _ in 0..2 {
        assert!(truth.iterate().expect("iterate").state_entropy.is_some());
    }
    let r = truth.iterate().expect("iterate");
    assert!(r.updated && r.state_entropy.is_none());
    let got: Vec<f64> = truth.buffer.rewards.iter().map(|&r| f64::from(r)).collect();
    assert_eq!(got.len(), truth.raw.true_rewards.len());
}

#[test]
fn with_reward_obs_after_or_mean_the_learned_reward_reads_the_state_each_step_led_to_or_the_midpoint()
 {
    // Three learned-reward trainers from the same seed and ensemble, reading o_t (the
    // default), o_{t+1}, and their mean. The first rollout is the same steps; each trainer's reward
    // statistics are those of the ensemble on its own observations, and next_obs is obs shifted
    // by one inside an episode and the final observation (not the reset one) where it ended.
    let text = "env = \"hopper\"\n[agent]\nreward = \"learned\"\ntotal_timesteps = 4096\n[agent.ppo]\nnum_steps = 512\nnum_minibatches = 8\nupdate_epochs = 2\n";
    let mut before = with_test_ensemble(text);
    let mut after =
        with_test_ensemble(&text.replace("[agent]\n", "[agent]\nreward_obs = \"after\"\n"));
    let mut midpoint =
        with_test_ensemble(&text.replace("[agent]\n", "[agent]\nreward_obs = \"mean\"\n"));
    let b = before.iterate().expect("iterate").learned.expect("stats");
    let a = after.iterate().expect("iterate").learned.expect("stats");
    let m = midpoint.iterate().expect("iterate").learned.expect("stats");
    let raw = after.raw();
    assert_eq!(raw.obs, before.raw().obs, "the same first rollout");
    let d = after.env.obs_dim();
    let n = raw.done.len();
    assert_eq!(raw.next_obs.len(), n * d);
    let ends: Vec<usize> = (0..n - 1).filter(|&t| raw.done[t]).collect();
    assert!(
        !ends.is_empty(),
        "a 512-step Hopper rollout of a random policy ends episodes"
    );
    for t in 0..n - 1 {
        let (next, following) = (
            &raw.next_obs[t * d..(t + 1) * d],
            &raw.obs[(t + 1) * d..(t + 2) * d],
        );
        assert_eq!(next == following, !raw.done[t], "step {t}");
    }
    let mean = |obs: &[f32]| {
        let e = after.ensemble.as_ref().expect("ensemble");
        let r = e.step_rewards(obs, &raw.act, n).expect("rewards");
        r.iter().map(|&x| f64::from(x)).sum::<f64>() / n as f64
    };
    assert!((a.raw_mean - mean(&raw.next_obs)).abs() < 1e-9, "{a:?}");
    assert!((b.raw_mean - mean(&raw.obs)).abs() < 1e-9, "{b:?}");
    assert!((a.raw_mean - b.raw_mean).abs() > 1e-6);
    assert_eq!(raw.reward_obs(), &raw.next_obs[..]);
    assert_eq!(before.raw().reward_obs(), &raw.obs[..]);
    // The midpoint: the same first rollout, each step's (o_t + o_{t+1}) / 2 by hand, the final
    // observation (not the reset one) where a step ended its episode, and the reward of that.
    let mid = midpoint.raw();
    assert_eq!(mid.obs, raw.obs, "the same first rollout");
    let by_hand: Vec<f32> = (0..n * d)
        .map(|i| 0.5 * (raw.obs[i] + raw.next_obs[i]))
        .collect();
    assert_eq!(mid.reward_obs(), &by_hand[..]);
    let t = ends[0];
    assert_ne!(
        mid.reward_rows[t * d..(t + 1) * d],
        (0..d)
            .map(|k| 0.5 * (raw.obs[t * d + k] + raw.obs[(t + 1) * d + k]))
            .collect::<Vec<f32>>()[..],
        "an episode's last step is not averaged with the reset observation"
    );
    assert!((m.raw_mean - mean(&by_hand)).abs() < 1e-9, "{m:?}");
    assert!((m.raw_mean - a.raw_mean).abs() > 1e-6 && (m.raw_mean - b.raw_mean).abs() > 1e-6);
}

#[test]
fn with_reward_displacement_each_row_carries_the_steps_mean_velocity_of_every_position() {
    // The same first rollout read at the midpoint with and without the displacement: each row is
    // the midpoint followed by (qpos_{t+1} - qpos_t) / dt, the state after an episode's last step
    // (not the reset one) where a step ended it, and its first column is Gymnasium's x_velocity,
    // the forward reward's term (Hopper: reward = x_velocity + 1 - 1e-3 |a|^2 while healthy).
    let text = "env = \"hopper\"\nseed = 3\n[agent]\nreward = \"learned\"\nreward_obs = \"mean\"\ntotal_timesteps = 4096\n[agent.ppo]\nnum_steps = 512\nnum_minibatches = 8\nupdate_epochs = 2\n";
    let mut mid = with_test_ensemble(text);
    let mut disp = with_test_ensemble(&text.replace(
        "reward_obs = \"mean\"\n",
        "reward_obs = \"mean\"\nreward_displacement = true\n",
    ));
    let (m, s) = (
        mid.iterate().expect("iterate").learned.expect("stats"),
        disp.iterate().expect("iterate").learned.expect("stats"),
    );
    let (raw, d, nq) = (disp.raw(), disp.env.obs_dim(), disp.env.qpos().len());
    assert_eq!(raw.obs, mid.raw().obs, "the same first rollout");
    assert_eq!(disp.config.reward_obs_dim(), d + nq);
    let n = raw.done.len();
    let rows = raw.reward_obs();
    assert_eq!(rows.len(), n * (d + nq));
    let dt = disp.env.dt() as f32;
    assert!((dt - 0.008).abs() < 1e-9, "Hopper's dt: 0.002 s x 4 frames");
    let mut ends = 0;
    for t in 0..n {
        let row = &rows[t * (d + nq)..][..d + nq];
        assert_eq!(&row[..d], &mid.raw().reward_obs()[t * d..][..d], "step {t}");
        for k in 0..nq {
            let by_hand = (raw.next_qpos[t * nq + k] - raw.qpos[t * nq + k]) / dt;
            assert!((row[d + k] - by_hand).abs() <= 1e-4 * by_hand.abs().max(1.0));
        }
        if t + 1 < n {
            let following = &raw.qpos[(t + 1) * nq..][..nq];
            assert_eq!(&raw.next_qpos[t * nq..][..nq] == following, !raw.done[t]);
        }
        ends += usize::from(raw.done[t]);
        // x_velocity = the forward reward; the rest of a living step's reward is 1 - ctrl cost.
        if !raw.terminated[t] {
            let ctrl: f32 = raw.act[t * 3..][..3].iter().map(|a| 1e-3 * a * a).sum();
            let reward = row[d] + 1.0 - ctrl;
            let truth = raw.true_rewards[t] as f32;
            assert!(
                (reward - truth).abs() < 1e-3,
                "step {t}: {reward} vs {truth}"
            );
        }
    }
    assert!(
        ends > 0,
        "a random Hopper policy ends episodes in 512 steps"
    );
    let e = disp.ensemble.as_ref().expect("ensemble");
    let r = e.step_rewards(rows, &raw.act, n).expect("rewards");
    let by_rows = r.iter().map(|&x| f64::from(x)).sum::<f64>() / n as f64;
    assert!((s.raw_mean - by_rows).abs() < 1e-9, "{s:?}");
    assert!((s.raw_mean - m.raw_mean).abs() > 1e-6);
}

#[test]
fn with_reward_obs_step_each_row_is_the_midpoints_positions_the_steps_velocities_and_the_rest() {
    // Swimmer and Ant, the step as a whole: the observed positions at the midpoint, every
    // position's mean velocity over the step in place of qvel, then (Ant) the contact forces at
    // the midpoint; Swimmer's true reward is the root's x entry less 1e-4 |a|^2, exactly.
    for (robot, ctrl_cost) in [("swimmer", 1e-4f32), ("ant", 0.5)] {
        let text = format!(
            "env = \"{robot}\"\n[agent]\nreward = \"learned\"\nreward_obs = \"step\"\ntotal_timesteps = 4096\n[agent.ppo]\nnum_steps = 512\nnum_minibatches = 8\nupdate_epochs = 2\n"
        );
        let mut t = with_test_ensemble(&text);
        let stats = t.iterate().expect("iterate").learned.expect("stats");
        let (raw, d) = (t.raw(), t.env.obs_dim());
        let (nq, nv, skip) = (
            t.env.qpos().len(),
            t.env.qvel().len(),
            t.env.obs_skip_qpos(),
        );
        let width = t.config.reward_obs_dim();
        assert_eq!(width, d + nq - nv, "{robot}");
        let n = raw.done.len();
        let rows = raw.reward_obs();
        assert_eq!(rows.len(), n * width, "{robot}");
        let dt = t.env.dt() as f32;
        let act_dim = t.env.act_dim();
        for s in 0..n {
            let row = &rows[s * width..][..width];
            let (q, q2) = (&raw.qpos[s * nq..][..nq], &raw.next_qpos[s * nq..][..nq]);
            let (o, o2) = (&raw.obs[s * d..][..d], &raw.next_obs[s * d..][..d]);
            for k in skip..nq {
                assert_eq!(row[k - skip], 0.5 * (q[k] + q2[k]), "{robot} step {s}");
                // The observation's positions are qpos[skip..].
                assert_eq!(o[k - skip], q[k], "{robot} step {s}");
            }
            for k in 0..nq {
                let by_hand = (q2[k] - q[k]) / dt;
                assert!((row[nq - skip + k] - by_hand).abs() <= 1e-4 * by_hand.abs().max(1.0));
            }
            let rest = nq - skip + nv;
            for k in rest..d {
                assert_eq!(row[2 * nq - skip + k - rest], 0.5 * (o[k] + o2[k]));
            }
            if robot == "swimmer" {
                let ctrl: f32 = raw.act[s * act_dim..][..act_dim]
                    .iter()
                    .map(|a| ctrl_cost * a * a)
                    .sum();
                let reward = row[nq - skip] - ctrl;
                let truth = raw.true_rewards[s] as f32;
                assert!(
                    (reward - truth).abs() < 1e-4,
                    "step {s}: {reward} vs {truth}"
                );
            }
        }
        let e = t.ensemble.as_ref().expect("ensemble");
        let r = e.step_rewards(rows, &raw.act, n).expect("rewards");
        let by_rows = r.iter().map(|&x| f64::from(x)).sum::<f64>() / n as f64;
        assert!(
            (stats.raw_mean - by_rows).abs() < 1e-9,
            "{robot}: {stats:?}"
        );
    }
}

//! The run config's parsing, defaults and checks.

use super::*;

#[test]
fn empty_file_is_the_paper_default() {
    let c = RunConfig::parse("", "test").unwrap();
    assert_eq!(c, RunConfig::default());
    assert_eq!(c.agent.ppo.minibatch_size(), 64);
    assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
}

#[test]
fn shipped_paper_preset_is_the_default() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/configs/paper.toml");
    assert_eq!(RunConfig::load(&path).unwrap(), RunConfig::default());
}

#[test]
fn errors_name_the_field_and_the_fix() {
    let e = RunConfig::parse("env = \"humanoid\"", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("x.toml") && e.contains("humanoid"), "{e}");
    let e = RunConfig::parse("[agent.ppo]\nlearnin_rate = 1.0", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("learnin_rate") && e.contains("paper.toml"),
        "{e}"
    );
    let e = RunConfig::parse("[agent.ppo]\nnum_minibatches = 3", "x.toml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("divide"), "{e}");
}

#[test]
fn schedule_curve_and_weight_decay_parse_round_trip_and_bad_values_are_refused() {
    let text = "[labeler]\nschedule = \"hyperbolic\"\nschedule_scale = 5e5\n[predictor]\nweight_decay = 0.5\n";
    let c = RunConfig::parse(text, "x").unwrap();
    let s = c.labeler.schedule(c.agent.total_timesteps).unwrap();
    assert_eq!(s.curve, crate::schedule::ScheduleCurve::Hyperbolic);
    assert_eq!((s.scale, c.predictor.weight_decay), (5e5, 0.5));
    assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    let d = RunConfig::default();
    assert_eq!(
        d.labeler.schedule(d.agent.total_timesteps).unwrap().curve,
        crate::schedule::ScheduleCurve::Exponential
    );
    assert_eq!(d.predictor.weight_decay, 0.0);
    let err = |text: &str| RunConfig::parse(text, "x").unwrap_err().to_string();
    let e = err("[labeler]\nschedule = \"linear\"\n");
    assert!(e.contains("exponential") && e.contains("hyperbolic"), "{e}");
    let e = err("[labeler]\nschedule = \"hyperbolic\"\nschedule_scale = 0\n");
    assert!(e.contains("schedule_scale") && e.contains("2e6"), "{e}");
    let e = err("[predictor]\nweight_decay = -1\n");
    assert!(
        e.contains("predictor.weight_decay") && e.contains(">= 0"),
        "{e}"
    );
}

#[test]
fn the_round_duty_parses_round_trips_and_shares_outside_zero_to_one_are_refused() {
    assert_eq!(RunConfig::default().predictor.round_duty, 1.0);
    let c = RunConfig::parse("[predictor]\nround_duty = 0.25\n", "x").unwrap();
    assert_eq!(c.predictor.round_duty, 0.25);
    assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    for bad in ["0", "-0.5", "1.01", "inf", "nan"] {
        let e = RunConfig::parse(&format!("[predictor]\nround_duty = {bad}\n"), "x")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("predictor.round_duty") && e.contains("(0, 1]"),
            "{bad}: {e}"
        );
    }
}

#[test]
fn the_round_cadence_in_labels_parses_round_trips_and_is_off_by_default() {
    assert_eq!(RunConfig::default().predictor.round_every_labels, 0);
    let c = RunConfig::parse("[predictor]\nround_every_labels = 32\n", "x").unwrap();
    assert_eq!(c.predictor.round_every_labels, 32);
    assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    let e = RunConfig::parse("[predictor]\nround_every_labels = -3\n", "x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("round_every_labels"), "{e}");
}

#[test]
fn the_round_interval_parses_round_trips_and_bad_values_are_refused() {
    assert_eq!(RunConfig::default().predictor.round_interval_secs, 0.0);
    let c = RunConfig::parse("[predictor]\nround_interval_secs = 4.5\n", "x").unwrap();
    assert_eq!(c.predictor.round_interval_secs, 4.5);
    assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    for bad in ["-1", "inf", "nan"] {
        let e = RunConfig::parse(&format!("[predictor]\nround_interval_secs = {bad}\n"), "x")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("predictor.round_interval_secs") && e.contains(">= 0"),
            "{bad}: {e}"
        );
    }
}

#[test]
fn keep_freed_memory_is_off_by_default_and_round_trips() {
    assert!(!RunConfig::default().predictor.keep_freed_memory);
    let c = RunConfig::parse("[predictor]\nkeep_freed_memory = true\n", "x").unwrap();
    assert!(c.predictor.keep_freed_memory);
    assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    let e = RunConfig::parse("[predictor]\nkeep_freed_memory = 1\n", "x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("keep_freed_memory"), "{e}");
}

#[test]
fn the_actions_squares_are_off_by_default_and_refused_with_input_normalisation() {
    assert!(!RunConfig::default().predictor.action_squares);
    let c = RunConfig::parse("[predictor]\naction_squares = true\n", "x").unwrap();
    assert!(c.predictor.action_squares);
    assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    let e = RunConfig::parse(
        "[predictor]\naction_squares = true\nnormalize_inputs = true\n",
        "x",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("predictor.action_squares") && e.contains("set one of them false"),
        "{e}"
    );
}

#[test]
fn the_training_engine_parses_round_trips_and_names_its_choices() {
    assert_eq!(
        RunConfig::default().predictor.engine,
        TrainingEngine::Candle
    );
    let c = RunConfig::parse("[predictor]\nengine = \"plain\"\n", "x").unwrap();
    assert_eq!(c.predictor.engine, TrainingEngine::Plain);
    assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    let e = RunConfig::parse("[predictor]\nengine = \"gpu\"\n", "x")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("gpu") && e.contains("candle") && e.contains("plain"),
        "{e}"
    );
}

#[test]
fn scaled_rules_and_losses_round_trip_and_bad_values_are_refused() {
    for rule in ScaledRule::ALL {
        for loss in LabelLossKind::ALL {
            let text = format!(
                "[labeler]\nscaled_rule = \"{}\"\nscaled_tau = 0.25\n[predictor]\nloss = \"{}\"\nmargin_scale = 2.0\nrobust_bound = 1.5\n",
                rule.name(),
                loss.name()
            );
            let c = RunConfig::parse(&text, "x").unwrap();
            assert_eq!((c.labeler.scaled_rule, c.predictor.loss), (rule, loss));
            assert_eq!(c.labeler.scaled_tau, 0.25);
            assert_eq!(
                (c.predictor.margin_scale, c.predictor.robust_bound),
                (2.0, 1.5)
            );
            assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
            assert_eq!(ScaledRule::from_name(rule.name()), Some(rule));
        }
    }
    let d = RunConfig::default();
    assert_eq!(d.labeler.scaled_rule, ScaledRule::Algorithm1);
    assert_eq!((d.labeler.scaled_tau, d.predictor.margin_scale), (0.1, 1.0));
    assert!((d.predictor.robust_bound - 10f64.ln()).abs() < 1e-15);
    let err = |text: &str| RunConfig::parse(text, "x").unwrap_err().to_string();
    let e = err("[labeler]\nscaled_rule = \"winner\"\n");
    assert!(
        e.contains("winner")
            && e.contains("algorithm1")
            && e.contains("margin")
            && e.contains("bradley-terry"),
        "{e}"
    );
    let e = err("[predictor]\nloss = \"hinge\"\n");
    assert!(e.contains("hinge") && e.contains("robust"), "{e}");
    for (text, field) in [
        ("[labeler]\nscaled_tau = 0.0\n", "labeler.scaled_tau"),
        ("[labeler]\nscaled_tau = -1.0\n", "labeler.scaled_tau"),
        ("[labeler]\nscaled_tau = inf\n", "labeler.scaled_tau"),
        (
            "[predictor]\nmargin_scale = -0.5\n",
            "predictor.margin_scale",
        ),
        (
            "[predictor]\nmargin_scale = nan\n",
            "predictor.margin_scale",
        ),
        (
            "[predictor]\nrobust_bound = 0.0\n",
            "predictor.robust_bound",
        ),
    ] {
        let e = err(text);
        assert!(e.contains(field), "{text}: {e}");
    }
    // The rule goes into the teacher's record; Algorithm 1 records the teacher alone.
    assert_eq!(
        ScaledRule::Algorithm1.teacher_record("perfect", 0.1),
        "perfect"
    );
    assert_eq!(
        ScaledRule::Margin.teacher_record("mistake", 0.1),
        "mistake;rule=margin"
    );
    assert_eq!(
        ScaledRule::BradleyTerry.teacher_record("perfect", 0.1),
        "perfect;rule=bradley-terry,tau=0.1"
    );
    let e = err(
        "[labeler]\nscaled_rule = \"bradley-terry\"\nscaled_tau = 0.1234567890123456\n[labeler.teacher]\nbeta = 0.1234567890123456\ngamma = 0.1234567890123456\nskip_threshold = 0.1234567890123456\n",
    );
    assert!(
        e.contains("labeler.scaled_rule") && e.contains("96 bytes"),
        "{e}"
    );
}

#[test]
fn env_options_parse_round_trip_and_are_checked() {
    let text = "env = \"hopper\"\n[env_options]\nterminate_when_unhealthy = false\nhealthy_z_range = [0.5, inf]\nframe_skip = 2\nexclude_current_positions_from_observation = false\n[labeler.teacher]\nobjective = \"backflip\"\n";
    let c = RunConfig::parse(text, "x").unwrap();
    assert_eq!(c.env_options.healthy_z_range, Some([0.5, f64::INFINITY]));
    assert_eq!(c.dims(), (12, 3, 6));
    assert_eq!(c.objective(), Some(crate::objective::Objective::Backflip));
    let spec = c.robot_spec().unwrap();
    assert!(!spec.terminate_when_unhealthy && spec.frame_skip == 2);
    assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    // The old layout (no section) writes no section.
    assert!(!RunConfig::default().to_toml().contains("env_options"));
    for body in ["1", "\"torso\""] {
        let c = RunConfig::parse(
            &format!("env = \"ant\"\n[env_options]\nmain_body = {body}\n"),
            "x",
        )
        .unwrap();
        assert_eq!(RunConfig::parse(&c.to_toml(), "round trip").unwrap(), c);
    }
    let err = |text: &str| RunConfig::parse(text, "x.toml").unwrap_err().to_string();
    let e = err("env = \"halfcheetah\"\n[env_options]\nterminate_when_unhealthy = false\n");
    assert!(
        e.contains("env_options.terminate_when_unhealthy") && e.contains("halfcheetah"),
        "{e}"
    );
    let e = err("[env_options]\nhealthy_z_range = [2.0, 1.0]\n");
    assert!(
        e.contains("env_options.healthy_z_range") && e.contains("low < high"),
        "{e}"
    );
    let e = err("[env_options]\nhealthy_zrange = [0.0, 1.0]\n");
    assert!(
        e.contains("healthy_zrange") && e.contains("paper.toml"),
        "{e}"
    );
    let e = err("env = \"swimmer\"\n[labeler.teacher]\nobjective = \"jump\"\n");
    assert!(
        e.contains("labeler.teacher.objective") && e.contains("swimmer"),
        "{e}"
    );
}

#[test]
fn teacher_options_are_checked_against_the_kind() {
    let c = RunConfig::parse(
        "[labeler]\nkind = \"oracle\"\n[labeler.teacher]\npreset = \"mistake\"\nbeta = 2.0\n",
        "x",
    )
    .unwrap();
    assert_eq!(
        c.labeler
            .teacher
            .resolve()
            .unwrap()
            .name(c.labeler.teacher.preset),
        "custom:beta=2,mistake=0.1"
    );
    let e = RunConfig::parse(
        "[labeler]\nkind = \"oracle\"\n[labeler.teacher]\npreset = \"noisy-slider\"\n",
        "x",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("labeler.kind") && e.contains("use kind scaled"),
        "{e}"
    );
    let e = RunConfig::parse("[labeler]\nkind = \"estimator\"\n[labeler.estimator]\nbase = \"human\"\nfeatures = \"clip\"\n[labeler.teacher]\nmistake = 0.1\n", "x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("labeler.estimator.base"), "{e}");
    let e = RunConfig::parse("[labeler.teacher]\nbeta = -1.0\n", "x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("labeler.teacher.beta"), "{e}");
    assert!(RunConfig::parse("[labeler.teacher]\npreset = \"noisy-slider\"\n", "x").is_ok());
    let e = RunConfig::parse("[labeler.teacher]\npreset = \"sloppy\"\n", "x")
        .unwrap_err()
        .to_string();
    assert!(e.contains("sloppy"), "{e}");
}

#[test]
fn the_exploration_bonus_is_off_by_default_and_checked() {
    let c = RunConfig::parse("", "t").unwrap();
    assert_eq!(c.agent.uncertainty_bonus, 0.0);
    let on = RunConfig::parse(
        "[agent]\nuncertainty_bonus = 1.0\nuncertainty_halflife = 1e5\n",
        "t",
    )
    .unwrap();
    assert_eq!(
        (on.agent.uncertainty_bonus, on.agent.uncertainty_halflife),
        (1.0, 1e5)
    );
    assert_eq!(RunConfig::parse(&on.to_toml(), "round trip").unwrap(), on);
    for bad in [
        "uncertainty_bonus = -1.0",
        "uncertainty_bonus = 11.0",
        "uncertainty_halflife = 0.0",
    ] {
        let e = RunConfig::parse(&format!("[agent]\n{bad}\n"), "t.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("agent.uncertainty_bonus") && e.contains("[0, 10]"),
            "{e}"
        );
    }
}

#[test]
fn unsupervised_pre_training_is_off_by_default_and_shorter_than_the_run() {
    let c = RunConfig::parse("", "t").unwrap();
    assert_eq!(c.agent.unsupervised_steps, 0);
    let on = RunConfig::parse("[agent]\nunsupervised_steps = 100000\n", "t").unwrap();
    assert_eq!(on.agent.unsupervised_steps, 100_000);
    assert_eq!(RunConfig::parse(&on.to_toml(), "round trip").unwrap(), on);
    for bad in [
        "unsupervised_steps = 1000000",
        "total_timesteps = 5000\nunsupervised_steps = 9000",
    ] {
        let e = RunConfig::parse(&format!("[agent]\n{bad}\n"), "t.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("agent.unsupervised_steps") && e.contains("total_timesteps"),
            "{e}"
        );
    }
}

#[test]
fn the_learned_rewards_rows_are_as_wide_as_what_they_read_and_step_refuses_the_displacement() {
    // (obs_dim, nq, nv): Swimmer 8, 5, 5; Ant 105, 15, 14.
    let width = |text: &str| RunConfig::parse(text, "x").unwrap().reward_obs_dim();
    assert_eq!(width("env = \"swimmer\"\n"), 8);
    assert_eq!(
        width("env = \"swimmer\"\n[agent]\nreward_obs = \"mean\"\n"),
        8
    );
    assert_eq!(
        width("env = \"swimmer\"\n[agent]\nreward_displacement = true\n"),
        13
    );
    assert_eq!(
        width("env = \"swimmer\"\n[agent]\nreward_obs = \"step\"\n"),
        8
    );
    assert_eq!(
        width("env = \"ant\"\n[agent]\nreward_obs = \"step\"\n"),
        106
    );
    assert_eq!(
        width("env = \"ant\"\n[agent]\nreward_displacement = true\n"),
        120
    );
    let e = RunConfig::parse(
        "[agent]\nreward_obs = \"step\"\nreward_displacement = true\n",
        "x.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(
        e.contains("agent.reward_displacement") && e.contains("remove"),
        "{e}"
    );
}

#[test]
fn the_first_round_is_measured_against_the_labels_asked_before_the_agent_waits_for_weights() {
    // The paper preset under a learned reward (what `rlhps-agent init` sets): 1400 labels over 1M steps, 350 up front; the agent waits after four
    // rollouts of 2048 steps, when 350 + floor(1050 (1 - 0.01^0.008192) / 0.99) = 389 are asked.
    let mut c = RunConfig::default();
    c.agent.reward = RewardSource::Learned;
    let first = c.first_round_labels(false);
    assert_eq!(
        first,
        FirstRound {
            labels: 16,
            asked: Some(389),
            agent_step: 8192
        }
    );
    assert!(!first.stalls());
    // 700 labels: 175 up front, 194 asked by step 8192. A first round of 350 never comes.
    c.labeler.total_labels = 700;
    c.predictor.min_labels = 350;
    let first = c.first_round_labels(false);
    assert_eq!((first.labels, first.asked), (350, Some(194)));
    assert!(first.stalls());
    // Pretraining waits for the up-front labels, or min_labels if more.
    assert_eq!(c.first_round_labels(true).labels, 350);
    c.predictor.min_labels = 16;
    let first = c.first_round_labels(true);
    assert_eq!((first.labels, first.stalls()), (175, false));
    // The first 194 labels exactly: the round comes.
    c.predictor.min_labels = 194;
    assert!(!c.first_round_labels(false).stalls());
    c.predictor.min_labels = 195;
    assert!(c.first_round_labels(false).stalls());
    // Unsupervised pre-training's rollouts (3000 steps: three of 1024) come first.
    c.agent.unsupervised_steps = 3000;
    c.agent.ppo.num_steps = 1024;
    let first = c.first_round_labels(false);
    assert_eq!((first.agent_step, first.asked), (7 * 1024, Some(192)));
    // The true reward: the agent never waits, so nothing stalls.
    c.agent.reward = RewardSource::True;
    c.predictor.min_labels = 1_000_000;
    assert_eq!(c.first_round_labels(false).asked, None);
    assert!(!c.first_round_labels(false).stalls());
}

//! The predictor's reward-model options through the real binaries, each test on its own run
//! folder: standardised inputs, a reward of observations only, a linear reward model, the plain
//! training engine, the actions' squares in its input, a round interval (and the last round on stop), pretraining on the up-front
//! labels.

use rlhps_tests::run::Run;
use rlhps_tests::util::read_metrics;
#[test]
fn standardised_inputs_train_and_publish_a_net_that_ranks_raw_clips_through_the_real_binaries() {
    let config = Run::config("oracle", 5000, 2_000_000, 0.03) + "normalize_inputs = true\n";
    let run = Run::start_with("input-norm", &config);
    run.wait("250 labels and an eighth round's weights", 180, |r| {
        r.predictor("labels") >= 250 && r.predictor("weights_version") >= 8
    });
    run.wait("the agent to train on them", 120, |r| {
        r.agent_metric("reward/weights_version") >= 8.0
    });
    let log = std::fs::read_to_string(run.dir.join("logs/predictor.log")).unwrap();
    assert!(
        log.contains("reward trainer ready") && log.contains("normalize_inputs=true"),
        "the predictor should say it standardises its inputs: {log}"
    );
    // The predictor scores the published net, the normalisation folded into its first layer, on
    // the raw held-out clips: a wrong fold would rank them at chance.
    let acc = run.status("predictor-status.json")["val_accuracy"].as_f64();
    assert!(
        acc.is_some_and(|a| a >= 0.7),
        "held-out accuracy of the published net {acc:?}"
    );
    // ... and the agent, computing that net on its own raw steps, gets a reward that follows
    // the true one: on average over the last three rollouts (a net of 150 labels and four
    // rounds followed it by 0.0-0.76 in one rollout of 1,024 steps and failed this 4 times in
    // 10 at 0.3 a rollout, hence 250 labels and eight rounds; a wrongly folded net, ranking at
    // chance, follows it by about 0).
    let corr: Vec<f64> = read_metrics(&run.dir.join("metrics.csv"))
        .into_iter()
        .filter(|r| r.key == "reward/true_corr")
        .map(|r| r.value)
        .collect();
    let last = &corr[corr.len().saturating_sub(3)..];
    let mean = last.iter().sum::<f64>() / last.len().max(1) as f64;
    assert!(
        last.len() == 3 && mean > 0.3,
        "the learned reward's correlation with the true reward, last rollouts: {last:?}"
    );
}

/// `predictor.reward_actions = false`: the saved and published members' first-layer weights on
/// the action inputs are zero (the agent computes r(obs) alone) and the rest is trained.
#[test]
fn a_reward_model_of_observations_only_publishes_members_blind_to_actions() {
    let config = Run::config("oracle", 5000, 2_000_000, 0.02) + "reward_actions = false\n";
    let run = Run::start_with("obs-only", &config);
    run.wait("the agent on a second round's weights", 120, |r| {
        r.agent_metric("reward/weights_version") >= 2.0
    });
    let bytes = std::fs::read(run.dir.join("reward_ensemble.safetensors")).unwrap();
    let saved = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    // Hopper: 11 observation and 3 action inputs; three members of 64 hidden units.
    let (obs, input) = (11, 14);
    for m in 0..3 {
        let t = saved.tensor(&format!("member.{m}.fc1.weight")).unwrap();
        assert_eq!(t.shape(), [64, input]);
        let w: Vec<f32> = t
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        for row in w.chunks(input) {
            assert!(row[obs..].iter().all(|&x| x == 0.0), "member {m}: {row:?}");
            assert!(row[..obs].iter().any(|&x| x != 0.0), "member {m}: {row:?}");
        }
    }
    let log = run.log("predictor");
    assert!(log.contains("published weights"), "{log}");
}

/// `predictor.activation = "identity"`: the predictor trains a linear reward model, and the weights
/// it saves, read with the run's spec as every process reads them, are affine in (obs, act); the
/// same weights under LeakyReLU are not, so the activation is what makes them so.
#[test]
fn an_identity_activation_trains_and_publishes_a_linear_reward_model() {
    use rlhps_shared::config::{RewardActivation, RunConfig};
    use rlhps_shared::reward_net::{RewardEnsemble, RewardNetSpec};
    let config = Run::config("oracle", 5000, 2_000_000, 0.02) + "activation = \"identity\"\n";
    let run = Run::start_with("linear-reward", &config);
    run.wait("the agent on a second round's weights", 120, |r| {
        r.agent_metric("reward/weights_version") >= 2.0
    });
    let log = run.log("predictor");
    assert!(log.contains("activation=Identity"), "{log}");
    let config = RunConfig::load(&run.dir.join("config.toml")).unwrap();
    let spec = RewardNetSpec::of_run(&config);
    assert_eq!(spec.activation, RewardActivation::Identity);
    let bytes = std::fs::read(run.dir.join("reward_ensemble.safetensors")).unwrap();
    let saved = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let mut flat = Vec::new();
    for (name, _) in spec.named_shapes().unwrap() {
        let t = saved.tensor(&name).unwrap();
        flat.extend(
            t.data()
                .chunks_exact(4)
                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        );
    }
    // Hopper's 11 observations and 3 actions; two sets of steps and their mix a x + (1 - a) y.
    let n = 32;
    let obs_x: Vec<f32> = (0..n * 11)
        .map(|i| ((i * 7919) % 97) as f32 / 20.0 - 2.4)
        .collect();
    let obs_y: Vec<f32> = (0..n * 11)
        .map(|i| ((i * 104_729) % 89) as f32 / 18.0 - 2.5)
        .collect();
    let act_x: Vec<f32> = (0..n * 3)
        .map(|i| ((i * 31) % 13) as f32 / 6.0 - 1.0)
        .collect();
    let act_y: Vec<f32> = (0..n * 3)
        .map(|i| ((i * 17) % 11) as f32 / 5.0 - 1.0)
        .collect();
    let a = 3.0f32;
    let mix = |x: &[f32], y: &[f32]| -> Vec<f32> {
        x.iter()
            .zip(y)
            .map(|(x, y)| a * x + (1.0 - a) * y)
            .collect()
    };
    let (obs_m, act_m) = (mix(&obs_x, &obs_y), mix(&act_x, &act_y));
    let off_affine = |spec: RewardNetSpec| {
        let net = RewardEnsemble::from_flat(spec, &flat).unwrap();
        let rx = net.step_rewards(&obs_x, &act_x, n).unwrap();
        let ry = net.step_rewards(&obs_y, &act_y, n).unwrap();
        let rm = net.step_rewards(&obs_m, &act_m, n).unwrap();
        (0..n)
            .map(|t| {
                let want = a * rx[t] + (1.0 - a) * ry[t];
                (rm[t] - want).abs() / (1e-3 + want.abs())
            })
            .fold(0f32, f32::max)
    };
    let linear = off_affine(spec.clone());
    assert!(linear < 1e-3, "the saved model is off affine by {linear}");
    let leaky = off_affine(RewardNetSpec {
        activation: RewardActivation::LeakyRelu,
        action_squares: false,
        ..spec
    });
    assert!(leaky > 1e-2, "under LeakyReLU the same weights: {leaky}");
}

/// `predictor.action_squares = true`: the saved members read obs, act and each action's square
/// (Hopper: 11 + 3 + 3 inputs), the agent builds the same spec from the run's config and trains
/// on the published weights (a reader with the narrower spec would refuse their length), and the
/// published net ranks held-out clips.
#[test]
fn the_actions_squares_widen_the_reward_models_input_through_the_real_binaries() {
    use rlhps_shared::config::RunConfig;
    use rlhps_shared::reward_net::RewardNetSpec;
    let config = Run::config("oracle", 5000, 2_000_000, 0.02)
        + "activation = \"identity\"\naction_squares = true\n";
    let run = Run::start_with("action-squares", &config);
    // The held-out accuracy is judged on a round trained on 250 labels or more (its validation
    // split some 50 pairs): at the third round, on a handful of held-out pairs, a clean-clone run
    // once read 0.57.
    run.wait("250 labels and an eighth round's weights", 180, |r| {
        r.predictor("labels_trained_on") >= 250 && r.predictor("weights_version") >= 8
    });
    run.wait("the agent on a third round's weights", 150, |r| {
        r.agent_metric("reward/weights_version") >= 3.0
    });
    let log = run.log("predictor");
    assert!(log.contains("action_squares=true"), "{log}");
    let spec = RewardNetSpec::of_run(&RunConfig::load(&run.dir.join("config.toml")).unwrap());
    assert!(spec.action_squares);
    assert_eq!(spec.input_dim(), 17);
    let bytes = std::fs::read(run.dir.join("reward_ensemble.safetensors")).unwrap();
    let saved = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    for m in 0..3 {
        let t = saved.tensor(&format!("member.{m}.fc1.weight")).unwrap();
        assert_eq!(t.shape(), [64, 17], "member {m}");
    }
    let acc = run.status("predictor-status.json")["val_accuracy"].as_f64();
    println!("held-out accuracy {acc:?}");
    assert!(acc.is_some_and(|a| a >= 0.8), "held-out accuracy {acc:?}");
}

#[test]
fn a_round_interval_spaces_the_predictors_rounds_and_every_label_is_still_trained_on() {
    // 120 labels (the schedule's rounding leaves one or two undue at the end), a quarter up
    // front and the rest over 300k steps: without the interval a round follows each small batch.
    let config = Run::config("oracle", 120, 300_000, 0.25)
        + "engine = \"plain\"\nround_interval_secs = 1.5\n";
    let run = Run::start_with("round-interval", &config);
    run.wait("the agent done and every label trained on", 240, |r| {
        let labels = r.predictor("labels");
        r.dir.join("agent-done.json").exists()
            && labels >= 100
            && labels >= r.labeler("labels_made")
            && r.predictor("labels_trained_on") >= labels
    });
    let log = std::fs::read_to_string(run.dir.join("logs/predictor.log")).unwrap();
    assert!(
        log.contains("round_interval_secs=1.5"),
        "the predictor should say its round interval: {log}"
    );
    let starts: Vec<f64> = round_starts_and_secs(&log).iter().map(|r| r.0).collect();
    assert!(starts.len() >= 3, "rounds: {starts:?}");
    for w in starts.windows(2) {
        // Log stamps are microseconds and secs two decimals: 1.5 s less 0.01 of rounding (and a
        // day more where the run crossed midnight).
        let gap = (w[1] - w[0]).rem_euclid(86_400.0);
        assert!(gap >= 1.49, "rounds started {gap:.3} s apart");
    }
}

#[test]
fn a_round_duty_rests_the_predictor_a_multiple_of_each_round_and_every_label_is_still_trained_on() {
    // Rounds of 10 epochs (tenths of a second to seconds at 50-120 labels) while labels keep coming:
    // back to back, the next round would start within a second of the last one's end; at a duty
    // of 0.1 it waits until ten times the last round's length has passed since that one began.
    let config = Run::config("oracle", 120, 300_000, 0.25)
        .replace("epochs_per_round = 2\n", "epochs_per_round = 10\n")
        + "round_duty = 0.1\n";
    let run = Run::start_with("round-duty", &config);
    run.wait("the agent done and every label trained on", 300, |r| {
        let labels = r.predictor("labels");
        r.dir.join("agent-done.json").exists()
            && labels >= 100
            && labels >= r.labeler("labels_made")
            && r.predictor("labels_trained_on") >= labels
    });
    let log = std::fs::read_to_string(run.dir.join("logs/predictor.log")).unwrap();
    assert!(
        log.contains("round_duty=0.1"),
        "the predictor should say its duty: {log}"
    );
    let rounds = round_starts_and_secs(&log);
    assert!(rounds.len() >= 3, "rounds: {rounds:?}");
    for w in rounds.windows(2) {
        let ((start, took), (next, _)) = (w[0], w[1]);
        // secs has two decimals (0.005 of rounding, ten times over), and a start is the log's
        // stamp less secs, so a thread descheduled between the two on a loaded machine reads
        // late: 0.9 of the wait still tells it from back-to-back rounds (about one round apart).
        let least = 0.9 * (took - 0.005) / 0.1;
        let gap = (next - start).rem_euclid(86_400.0);
        assert!(
            gap >= least,
            "a round of {took} s was followed by the next {gap:.3} s after it began (duty 0.1: >= {least:.3}, 0.9 of ten times the round); rounds: {rounds:?}"
        );
    }
    assert!(
        rounds.iter().any(|&(_, took)| took >= 0.05),
        "rounds too short for the duty to show: {rounds:?}"
    );
}

#[test]
fn a_round_cadence_in_labels_trains_once_per_thirty_new_labels_and_a_stop_trains_the_rest() {
    // 120 labels, 30 up front, the rest trickling in over 300k steps: back to back, the plain
    // engine would train a round after nearly every new label.
    let config =
        Run::config("oracle", 120, 300_000, 0.25) + "engine = \"plain\"\nround_every_labels = 30\n";
    let run = Run::start_with("round-every-labels", &config);
    run.wait("the agent done and 100 labels stored", 240, |r| {
        r.dir.join("agent-done.json").exists() && r.predictor("labels") >= 100
    });
    let out = run.deploy(&["stop", run.dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let log = run.log("predictor");
    assert!(log.contains("round_every_labels=30"), "{log}");
    // The label count of each round, in order.
    let rounds: Vec<u64> = log
        .lines()
        .filter(|l| l.contains("trained a round"))
        .filter_map(|l| l.split(" labels=").nth(1)?.split(' ').next()?.parse().ok())
        .collect();
    assert!(rounds.len() >= 3, "rounds at {rounds:?} labels: {log}");
    for w in rounds.windows(2) {
        assert!(
            w[1] >= w[0] + 30,
            "a round at {} labels after one at {}: {rounds:?}",
            w[1],
            w[0]
        );
    }
    let stored = run.db_counts()["labels"].as_u64().unwrap_or(0);
    assert_eq!(
        run.predictor("labels_trained_on"),
        stored,
        "every stored label trained on by the round at the stop: {log}"
    );
}

/// A stop while the interval holds labels back: the predictor trains a last round on them before
/// it exits, and saves and records it, so the run folder's reward model holds every stored label.
#[test]
fn a_stopped_predictor_trains_a_last_round_on_the_labels_its_interval_held_back() {
    // An hour between rounds: after the first round (at 8 labels) none comes in this test's time.
    let config = Run::config("oracle", 120, 2_000_000, 0.25)
        + "engine = \"plain\"\nround_interval_secs = 3600\n";
    let run = Run::start_with("last-round", &config);
    run.wait("a first round and 10 labels more since", 120, |r| {
        let trained = r.predictor("labels_trained_on");
        trained >= 8 && r.predictor("labels") >= trained + 10
    });
    let held_back = run.predictor("labels") - run.predictor("labels_trained_on");
    let out = run.deploy(&["stop", run.dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let stored = run.db_counts()["labels"].as_u64().unwrap_or(0);
    let log = run.log("predictor");
    assert!(
        run.predictor("labels_trained_on") == stored && stored >= 18,
        "{held_back} labels held back; {stored} stored, the status says {} trained on: {log}",
        run.predictor("labels_trained_on")
    );
    assert_eq!(
        log.matches("trained a last round before stopping").count(),
        1,
        "{log}"
    );
    // The saved weights are that round's: a restart goes on from every label.
    let saved = run.predictor("weights_version");
    assert!(saved >= 2, "weights version {saved}: {log}");
    assert!(
        log.contains(&format!(
            "published weights version={saved} labels={stored}"
        )),
        "{log}"
    );
}

/// `predictor.pretrain_epochs`: a fresh ensemble's first round waits for the schedule's up-front
/// labels and trains that many epochs on them before any weights go out; every later round, and
/// a restarted predictor's first (it goes on from its saved weights), trains `epochs_per_round`.
#[test]
fn the_first_round_pretrains_on_the_up_front_labels_then_rounds_go_back_to_their_epochs() {
    // 200 labels, a quarter (50) up front; min_labels stays 8.
    let config = Run::config("oracle", 200, 2_000_000, 0.25) + "pretrain_epochs = 25\n";
    let run = Run::start_with("pretrain-epochs", &config);
    run.wait(
        "a second round's weights and the agent training on them",
        180,
        |r| r.predictor("weights_version") >= 2 && r.agent_metric("reward/weights_version") >= 1.0,
    );
    // (labels, epochs) of each "trained a round" line of `log`.
    let rounds = |log: &str| -> Vec<(u64, u64)> {
        log.lines()
            .filter(|l| l.contains("trained a round"))
            .filter_map(|l| {
                let field = |name: &str| -> Option<u64> {
                    l.split(&format!(" {name}="))
                        .nth(1)?
                        .split_whitespace()
                        .next()?
                        .parse()
                        .ok()
                };
                Some((field("labels")?, field("epochs")?))
            })
            .collect()
    };
    let log = run.log("predictor");
    let first = rounds(&log);
    assert!(
        first.len() >= 2,
        "rounds (labels, epochs): {first:?}\n{log}"
    );
    assert!(
        first[0].0 >= 50 && first[0].1 == 25,
        "the first round waits for the 50 up-front labels and pretrains: {:?}\n{log}",
        first[0]
    );
    assert!(
        first[1..]
            .iter()
            .all(|&(labels, epochs)| epochs == 2 && labels > first[0].0),
        "later rounds: {first:?}"
    );
    assert!(
        log.contains(&format!(
            "published weights version=1 labels={}",
            first[0].0
        )),
        "the first weights are the pretrained round's: {log}"
    );
    // A restarted predictor goes on from its saved weights with ordinary rounds.
    let version = run.predictor("weights_version");
    let old = run.kill9("predictor");
    run.wait_restarted("predictor", old);
    run.wait("a round of the restarted predictor", 120, |r| {
        r.log("predictor").matches("reward trainer ready").count() >= 2
            && r.predictor("weights_version") > version
    });
    let log = run.log("predictor");
    let restarted = log
        .rsplit("reward trainer ready")
        .next()
        .unwrap_or_default();
    let after = rounds(restarted);
    assert!(
        !after.is_empty() && after.iter().all(|&(_, epochs)| epochs == 2),
        "the restarted predictor's rounds: {after:?}\n{log}"
    );
}

/// Each "trained a round" line of a predictor log: the round's start (the line's stamp less its
/// secs, in seconds of the day) and its secs.
fn round_starts_and_secs(log: &str) -> Vec<(f64, f64)> {
    log.lines()
        .filter(|l| l.contains("trained a round"))
        .filter_map(|l| {
            let stamp = chrono_secs(l.split_whitespace().next()?)?;
            let secs: f64 = l.split("secs=\"").nth(1)?.split('"').next()?.parse().ok()?;
            Some((stamp - secs, secs))
        })
        .collect()
}

/// Seconds since midnight of a tracing timestamp such as `2026-12-21T18:39:17.775238Z`.
fn chrono_secs(stamp: &str) -> Option<f64> {
    let time = stamp.split('T').nth(1)?.trim_end_matches('Z');
    let mut parts = time.split(':');
    let h: f64 = parts.next()?.parse().ok()?;
    let m: f64 = parts.next()?.parse().ok()?;
    let s: f64 = parts.next()?.parse().ok()?;
    Some(h * 3600.0 + m * 60.0 + s)
}

#[test]
fn the_plain_training_engine_trains_and_publishes_through_the_real_binaries() {
    let config = Run::config("oracle", 5000, 2_000_000, 0.02) + "engine = \"plain\"\n";
    let run = Run::start_with("plain-engine", &config);
    run.wait("30 labels and a second round's weights", 120, |r| {
        r.predictor("labels") >= 30 && r.predictor("weights_version") >= 2
    });
    run.wait("the agent to train on them", 120, |r| {
        r.agent_metric("reward/weights_version") >= 2.0
    });
    let log = std::fs::read_to_string(run.dir.join("logs/predictor.log")).unwrap();
    assert!(
        log.contains("reward trainer ready") && log.contains("engine=Plain"),
        "the predictor should say it trains on the plain engine: {log}"
    );
    let acc = run.status("predictor-status.json")["val_accuracy"].as_f64();
    assert!(
        acc.is_some_and(|a| (0.0..=1.0).contains(&a)),
        "validation accuracy {acc:?}"
    );
}

/// `agent.reward_displacement = true`: the clips the agent sends carry each step's displacement
/// (qpos_{t+1} - qpos_t) / dt after the observation (Hopper: 11 + 6 columns), the labeler and the
/// predictor size them from the run's config and store them, the published net reads 11 + 6 + 3
/// inputs and the agent trains on it; and the stored columns are what they say: the oracle's
/// answers (Gymnasium's return, x velocity + 1 - 1e-3 |a|^2 a living step) agree with the return
/// rebuilt from the clip's x-displacement column and its actions.
#[test]
fn the_steps_displacement_widens_the_clips_and_carries_the_forward_reward_through_the_real_binaries()
 {
    let config = Run::config("oracle", 5000, 2_000_000, 0.02)
        .replace("[agent]\n", "[agent]\nreward_displacement = true\n")
        + "activation = \"identity\"\n";
    let run = Run::start_with("displacement", &config);
    run.wait("200 labels and a sixth round's weights", 180, |r| {
        r.predictor("labels_trained_on") >= 200 && r.predictor("weights_version") >= 6
    });
    run.wait("the agent on a third round's weights", 150, |r| {
        r.agent_metric("reward/weights_version") >= 3.0
    });
    let bytes = std::fs::read(run.dir.join("reward_ensemble.safetensors")).unwrap();
    let saved = safetensors::SafeTensors::deserialize(&bytes).unwrap();
    let t = saved.tensor("member.0.fc1.weight").unwrap();
    assert_eq!(t.shape(), [64, 20]);
    let db = rusqlite::Connection::open_with_flags(
        run.dir.join("preferences.sqlite"),
        rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
    )
    .unwrap();
    let mut q = db
        .prepare("SELECT len, obs_dim, act_dim, left_obs, left_act, right_obs, right_act, z FROM preferences")
        .unwrap();
    let floats = |b: Vec<u8>| -> Vec<f32> {
        b.chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect()
    };
    let (mut agree, mut decisive) = (0, 0);
    let rows = q
        .query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)? as usize,
                r.get::<_, i64>(1)? as usize,
                r.get::<_, i64>(2)? as usize,
                r.get::<_, Vec<u8>>(3)?,
                r.get::<_, Vec<u8>>(4)?,
                r.get::<_, Vec<u8>>(5)?,
                r.get::<_, Vec<u8>>(6)?,
                r.get::<_, f64>(7)?,
            ))
        })
        .unwrap();
    for row in rows {
        let (len, od, ad, lo, la, ro, ra, z) = row.unwrap();
        assert_eq!(
            (od, ad),
            (17, 3),
            "Hopper's 11 observations, 6 displacements, 3 actions"
        );
        let ret = |obs: &[f32], act: &[f32]| -> f64 {
            (0..len)
                .map(|t| {
                    let ctrl: f32 = act[t * ad..][..ad].iter().map(|a| 1e-3 * a * a).sum();
                    f64::from(obs[t * od + 11] + 1.0 - ctrl)
                })
                .sum()
        };
        let d = ret(&floats(lo), &floats(la)) - ret(&floats(ro), &floats(ra));
        if (z - 0.5).abs() > 1e-9 && d.abs() > 1.0 {
            decisive += 1;
            agree += usize::from((d > 0.0) == (z > 0.5));
        }
    }
    println!("{agree} of {decisive} decisive answers agree with the rebuilt returns");
    assert!(decisive >= 100, "{decisive}");
    assert!(
        agree as f64 >= 0.95 * decisive as f64,
        "{agree} of {decisive}"
    );
}

//! The three real binaries under `deploy/rlhps run`, each test on its own run folder and so its
//! own iceoryx2 domain: labels reach the database and weights reach the agent; kill -9 of the
//! predictor, the labeler or the agent loses nothing and the run goes on; swap-labeler keeps the
//! agent's PID; malformed messages are rejected and counted while everything keeps running; an
//! agent with no weights yet keeps publishing new windows of its last rollout, taking no steps;
//! labelling-only segments reach the labeler and never PPO.

use std::time::Duration;

use rlhps_shared::services;
use rlhps_shared::wire::{self, LabelerKind, MAGIC, PreferenceHeader, SegmentHeader, WIRE_VERSION};
use rlhps_tests::run::{Run, alive, db_labels, made_labels, missing, pending_ids};
use rlhps_tests::util::read_metrics;
use serde_json::Value;

#[test]
fn pipeline_moves_labels_and_weights_and_survives_kills_and_a_swap() {
    let run = Run::start("pipeline", "oracle", 5000);

    // Labels reach the database, weights reach the agent.
    run.wait("15 labels and published weights", 120, |r| {
        r.predictor("labels") >= 15 && r.predictor("weights_version") >= 1
    });
    run.wait("the agent to train on learned rewards", 120, |r| {
        r.agent_metric("reward/weights_version") >= 1.0
    });

    // kill -9 of the predictor: every label stored before it is still there, with its z and
    // kind; training resumes from the database and the agent receives newer weights.
    let stored = db_labels(&run.dir).unwrap();
    let stored_before = stored.len() as u64;
    let version_before = run.predictor("weights_version");
    let old = run.kill9("predictor");
    run.wait_restarted("predictor", old);
    let lost = missing(&stored, &db_labels(&run.dir).unwrap());
    assert!(lost.is_empty(), "labels lost with the predictor: {lost:?}");
    // The restarted predictor first re-publishes its saved weights, then trains on the whole
    // database: wait for weights trained on at least everything stored before the kill.
    run.wait("newer weights trained on the whole database", 120, |r| {
        r.predictor("weights_version") > version_before
            && r.predictor("labels_trained_on") >= stored_before
    });
    run.wait("the agent to receive the newer weights", 120, |r| {
        r.agent_metric("reward/weights_version") > version_before as f64
    });

    // kill -9 of the labeler: every label it made (in its outbox when it died, sent or not)
    // reaches the database, by id, with its z and kind.
    run.wait("the labeler status", 30, |r| r.labeler("labels_made") > 0);
    let old = run.kill9("labeler");
    let made_at_kill = made_labels(&run.dir).unwrap();
    run.wait_restarted("labeler", old);
    run.wait(
        "every label the killed labeler made in the database",
        120,
        |r| db_labels(&r.dir).is_ok_and(|db| missing(&made_at_kill, &db).is_empty()),
    );

    // swap-labeler oracle -> scaled: the agent keeps its PID, both kinds end up in the database.
    let agent_pid = run.pid("agent").unwrap();
    run.swap_labeler("scaled");
    run.wait("scaled labels", 120, |r| {
        r.db_counts()["by_kind"]["scaled"].as_u64().unwrap_or(0) >= 3
    });
    assert_eq!(run.pid("agent"), Some(agent_pid));
    assert!(alive(agent_pid), "the agent must survive the swap");
    assert!(run.db_counts()["by_kind"]["oracle"].as_u64().unwrap_or(0) >= 15);

    // kill -9 of the agent: the supervisor restarts it from its checkpoint.
    let steps_before = run.agent_metric("charts/learning_rate").is_finite();
    assert!(steps_before);
    let lr_rows = |r: &Run| {
        read_metrics(&r.dir.join("metrics.csv"))
            .iter()
            .filter(|m| m.key == "charts/learning_rate")
            .count()
    };
    let old = run.kill9("agent");
    let rows_at_kill = lr_rows(&run);
    run.wait_restarted("agent", old);
    run.wait("the restarted agent to log new iterations", 120, |r| {
        lr_rows(r) > rows_at_kill + 1
    });
    let log = std::fs::read_to_string(run.dir.join("logs/agent.log")).unwrap();
    assert!(
        log.contains("resumed"),
        "the agent should resume from its checkpoint"
    );

    // status reports, stop reaps everything.
    let out = run.deploy(&["status", run.dir.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("agent      running") && text.contains("labeler kind: scaled"),
        "{text}"
    );

    // At the end, the label sets: with the agent frozen (SIGSTOP) no new segments and so, once
    // the schedule's due labels are made, no new labels come; the outbox drains and then the
    // labels made (by the oracle labeler, the one killed, its successor and the scaled one) are
    // exactly the database's, each once, with the same z and kind.
    let agent = run.pid("agent").unwrap().to_string();
    let signal = |sig: &str| {
        assert!(
            std::process::Command::new("kill")
                .args([sig, &agent])
                .status()
                .unwrap()
                .success()
        )
    };
    signal("-STOP");
    let drained = |r: &Run| {
        let (Ok(made), Ok(db), Ok(pending)) =
            (made_labels(&r.dir), db_labels(&r.dir), pending_ids(&r.dir))
        else {
            return false;
        };
        pending.is_empty() && made == db
    };
    let start = std::time::Instant::now();
    let mut ok = drained(&run);
    while !ok && start.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(500));
        ok = drained(&run);
    }
    let (made, db) = (made_labels(&run.dir).unwrap(), db_labels(&run.dir).unwrap());
    let pending = pending_ids(&run.dir).map(|p| p.len()).unwrap_or(0);
    // The predictor's status counts (from the database at its restart, then one per insert)
    // are the database's, per kind and per teacher. Checked exactly on the status the predictor
    // writes as it stops (below): while the run is live the file can trail the database by a
    // write (a clean-clone run once saw it trail for the whole 30 s frozen wait and catch up only
    // after the agent went on), so a lag here is reported, not failed on.
    let counted = |r: &Run| {
        let (s, db) = (r.status("predictor-status.json"), r.db_counts());
        ["labels", "by_kind", "by_teacher"]
            .iter()
            .all(|k| s[*k] == db[*k])
    };
    let start = std::time::Instant::now();
    while ok && !counted(&run) && start.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(500));
    }
    if !counted(&run) {
        println!(
            "while frozen the predictor status {} trailed the database {}",
            run.status("predictor-status.json"),
            run.db_counts()
        );
    }
    signal("-CONT");
    assert!(
        ok,
        "made but not in the database: {:?}; in the database but not made: {:?}; {pending} pending",
        missing(&made, &db),
        missing(&db, &made),
    );
    assert!(made.len() as u64 > stored_before, "{} labels", made.len());
    println!("label sets equal at the end: {} labels", made.len());

    let pids: Vec<u32> = ["supervisor", "predictor", "labeler", "agent"]
        .iter()
        .filter_map(|n| run.pid(n))
        .collect();
    let out = run.deploy(&["stop", run.dir.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for p in pids {
        assert!(!alive(p), "pid {p} still alive after stop");
    }
    assert!(
        counted(&run),
        "after the stop the predictor status {} against the database {}",
        run.status("predictor-status.json"),
        run.db_counts()
    );
}

#[test]
fn malformed_messages_are_rejected_and_counted_without_crashing() {
    let run = Run::start("malformed", "scaled", 5000);
    run.wait("the first labels", 120, |r| r.predictor("labels") >= 5);
    let (obs_dim, act_dim, nq) = rlhps_shared::envs::Robot::Hopper.dims();
    let node = services::node(&run.dir, "test-intruder").unwrap();

    // Preferences: a wrong version, NaN in a clip, wrong dimensions, z outside [0, 1], no teacher.
    let prefs = services::preferences(&node, &run.dir).unwrap();
    let pref_pub = prefs
        .publisher_builder()
        .initial_max_slice_len(4096)
        .create()
        .unwrap();
    let good = PreferenceHeader {
        magic: MAGIC,
        version: WIRE_VERSION,
        label_id: 1,
        left_segment_id: 1,
        right_segment_id: 2,
        created_unix_ms: 0,
        z: 0.5,
        kind: LabelerKind::Human.id(),
        robot: wire::robot_id(rlhps_shared::envs::Robot::Hopper),
        len: 2,
        obs_dim: obs_dim as u32,
        act_dim: act_dim as u32,
        teacher: wire::teacher_field("human").unwrap(),
    };
    let send_pref = |h: PreferenceHeader, payload: Vec<f32>| {
        let mut s = pref_pub.loan_slice_uninit(payload.len()).unwrap();
        *s.user_header_mut() = h;
        s.write_from_slice(&payload).send().unwrap();
    };
    let n = good.payload_len();
    send_pref(
        PreferenceHeader {
            version: WIRE_VERSION + 1,
            label_id: 11,
            ..good
        },
        vec![0.0; n],
    );
    let mut nan = vec![0.0; n];
    nan[3] = f32::NAN;
    send_pref(
        PreferenceHeader {
            label_id: 12,
            ..good
        },
        nan,
    );
    send_pref(
        PreferenceHeader {
            label_id: 13,
            obs_dim: obs_dim as u32 + 1,
            ..good
        },
        vec![0.0; n + 4],
    );
    send_pref(
        PreferenceHeader {
            label_id: 14,
            z: 1.5,
            ..good
        },
        vec![0.0; n],
    );
    send_pref(
        PreferenceHeader {
            label_id: 15,
            teacher: [0; wire::TEACHER_LEN],
            ..good
        },
        vec![0.0; n],
    );
    let _ = services::events(&node, &run.dir, "preferences")
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap()
        .notify();
    run.wait("5 rejected preferences", 60, |r| {
        r.predictor("rejected") >= 5
    });

    // A segment with NaN and one of another build go to the labeler.
    let seg_pub = services::segments(&node, &run.dir)
        .unwrap()
        .publisher_builder()
        .initial_max_slice_len(4096)
        .create()
        .unwrap();
    let seg = SegmentHeader {
        magic: MAGIC,
        version: WIRE_VERSION,
        segment_id: 99,
        agent_step: 1,
        true_return: 1.0,
        robot: 0,
        len: 2,
        obs_dim: obs_dim as u32,
        act_dim: act_dim as u32,
        nq: nq as u32,
        flags: 0,
        ..Default::default()
    };
    for (h, bad_at) in [
        (seg, Some(1usize)),
        (SegmentHeader { magic: 7, ..seg }, None),
    ] {
        let mut payload = vec![0.5; h.payload_len()];
        if let Some(i) = bad_at {
            payload[i] = f32::INFINITY;
        }
        let mut s = seg_pub.loan_slice_uninit(payload.len()).unwrap();
        *s.user_header_mut() = h;
        s.write_from_slice(&payload).send().unwrap();
    }
    run.wait("2 rejected segments", 60, |r| {
        r.labeler("rejected_segments") >= 2
    });

    // Weights of the wrong shape and of another build go to the agent and are refused.
    run.wait("the agent's first reward weights", 120, |r| {
        r.agent_metric("reward/weights_version") >= 1.0
    });
    let w_pub = services::reward_weights(&node, &run.dir)
        .unwrap()
        .publisher_builder()
        .initial_max_slice_len(64)
        .create()
        .unwrap();
    let w_notify = services::events(&node, &run.dir, "reward-weights")
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    let bad_weights = wire::WeightsHeader {
        magic: MAGIC,
        version: WIRE_VERSION,
        weights_version: u64::MAX / 2,
        obs_dim: obs_dim as u32 + 5,
        act_dim: act_dim as u32,
        hidden: 64,
        members: 3,
        param_count: 8,
        ..Default::default()
    };
    for h in [
        bad_weights,
        wire::WeightsHeader {
            version: 0,
            ..bad_weights
        },
    ] {
        let mut s = w_pub.loan_slice_uninit(8).unwrap();
        *s.user_header_mut() = h;
        s.write_from_slice(&[0.1; 8]).send().unwrap();
        let _ = w_notify.notify();
        std::thread::sleep(Duration::from_millis(300));
    }
    run.wait("the agent to count rejected weights", 120, |r| {
        r.agent_metric("reward/rejected_weights") >= 1.0
    });
    // Not an exact count: the weights service keeps one sample per subscriber (safe overflow)
    // and the agent reads it twice per iteration, so the second bad message, or the predictor's
    // next weights, may overwrite the first unread. At most the two sent.

    // Nothing crashed, no bad label was stored, and labels keep flowing.
    let before = run.predictor("labels");
    run.wait("more labels after the bad messages", 120, |r| {
        r.predictor("labels") > before
    });
    for name in ["predictor", "labeler", "agent"] {
        assert!(run.pid(name).is_some_and(alive), "{name} died");
    }
    let supervisor_log = std::fs::read_to_string(run.dir.join("logs/supervisor.log")).unwrap();
    assert!(
        !supervisor_log.contains("exited with status"),
        "a process crashed:\n{supervisor_log}"
    );
    assert_eq!(
        run.db_counts()["by_kind"]["human"],
        Value::Null,
        "a rejected label was stored"
    );
    // Preferences and segments are never overwritten (no safe overflow): each bad message is
    // counted, once; the agent's own segments and the labeler's labels never are.
    assert_eq!(run.predictor("rejected"), 5, "rejected preferences");
    assert_eq!(run.labeler("rejected_segments"), 2, "rejected segments");
    let weights = run.agent_metric("reward/rejected_weights");
    assert!((1.0..=2.0).contains(&weights), "rejected weights {weights}");
}

#[test]
fn before_its_first_weights_the_agent_keeps_publishing_new_windows_without_steps() {
    // A predictor that never trains (it waits for more labels than the run will make): no
    // weights ever. A pool large enough to keep every segment the labeler receives.
    let config = Run::config("scaled", 5000, 2_000_000, 0.02)
        .replace("min_labels = 8", "min_labels = 1000000")
        .replace("[labeler]\n", "[labeler]\npool_size = 1000\n");
    assert!(config.contains("min_labels = 1000000") && config.contains("pool_size = 1000"));
    let run = Run::start_with("first-weights", &config);
    // The agent takes 4 rollouts of 1024 steps without weights (rlhps_agent::train's
    // ROLLOUTS_BEFORE_FIRST_WEIGHTS), publishing their segments, then waits for the first weights.
    let last_rollout = 3 * 1024 + 1..=4 * 1024;
    run.wait("the fourth rollout's segments at the labeler", 180, |r| {
        r.labeler("agent_step") >= *last_rollout.start()
    });
    let node = services::node(&run.dir, "test-listener").unwrap();
    let segments = services::segments(&node, &run.dir)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let (pool_before, step_before) = (run.labeler("pool"), run.labeler("agent_step"));

    // 8 s of what the agent publishes meanwhile (it republishes about every 2 s).
    let start = std::time::Instant::now();
    let mut got: Vec<(Duration, u64, u64)> = Vec::new();
    while start.elapsed() < Duration::from_secs(8) {
        while let Some(s) = segments.receive().unwrap() {
            let h = *s.user_header();
            got.push((start.elapsed(), h.segment_id, h.agent_step));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let ids: std::collections::BTreeSet<u64> = got.iter().map(|g| g.1).collect();
    let ends: std::collections::BTreeSet<u64> = got.iter().map(|g| g.2).collect();
    let halves = [
        got.iter().filter(|g| g.0 < Duration::from_secs(4)).count(),
        got.iter().filter(|g| g.0 >= Duration::from_secs(4)).count(),
    ];
    // New segments keep coming, in both halves of the window, each once (new ids)...
    assert!(got.len() >= 12, "{} segments in 8 s: {got:?}", got.len());
    assert!(halves.iter().all(|&n| n >= 6), "{halves:?}: {got:?}");
    assert_eq!(ids.len(), got.len(), "a segment id twice: {got:?}");
    // ... all windows of the last rollout, no step taken since (a new rollout's segments end
    // past 4096), at new places in it: fresh draws, not the same windows again.
    assert!(
        got.iter().all(|g| last_rollout.contains(&g.2)),
        "a segment from outside the last rollout: {got:?}"
    );
    assert!(ends.len() * 2 >= got.len(), "few distinct windows: {got:?}");
    // The labeler received them too; the newest agent step it saw (the latest end of a window
    // so far, so it may still grow) stays inside the last rollout.
    run.wait("the labeler's pool to grow", 30, |r| {
        r.labeler("pool") >= pool_before + 12
    });
    let step_after = run.labeler("agent_step");
    assert!(
        last_rollout.contains(&step_before) && last_rollout.contains(&step_after),
        "agent step at the labeler {step_before}, then {step_after}"
    );
    // No weights and no PPO update.
    assert_eq!(run.predictor("weights_version"), 0);
    assert!(run.agent_metric("charts/learning_rate").is_nan());
    assert!(run.pid("agent").is_some_and(alive), "the agent died");
    // The predictor and the agent say why, and the fix: the first round waits for more labels
    // than the labeler asks for before the agent stops to wait for weights.
    for who in ["predictor", "agent"] {
        let log = std::fs::read_to_string(run.dir.join("logs").join(format!("{who}.log")))
            .unwrap_or_default();
        assert!(
            log.contains("WARN") && log.contains("lower predictor.min_labels"),
            "{who}.log: {log}"
        );
    }
}

#[test]
fn unsupervised_pre_training_updates_the_policy_before_any_weights_then_the_agent_waits_for_them() {
    // No weights ever (the predictor waits for more labels than the run makes); three rollouts of
    // 1024 steps of pre-training on the state entropy, then the usual four without weights.
    let config = Run::config("oracle", 5000, 2_000_000, 0.02)
        .replace("min_labels = 8", "min_labels = 1000000")
        .replace("[agent]\n", "[agent]\nunsupervised_steps = 3072\n");
    assert!(config.contains("unsupervised_steps = 3072"));
    let run = Run::start_with("unsupervised", &config);
    run.wait("the seventh rollout's segments at the labeler", 180, |r| {
        r.labeler("agent_step") > 6 * 1024
    });
    // Three PPO updates, at the end of each pre-training rollout, and none since.
    assert_eq!(run.update_steps(), vec![1024, 2048, 3072]);
    let entropy: Vec<u64> = std::fs::read_to_string(run.dir.join("metrics.csv"))
        .unwrap_or_default()
        .lines()
        .filter(|l| l.contains(",reward/state_entropy,"))
        .filter_map(|l| l.split(',').next()?.parse().ok())
        .collect();
    assert_eq!(entropy, vec![1024, 2048, 3072], "state entropy logged at");
    assert!(run.agent_metric("reward/state_entropy") > 0.0);
    assert_eq!(run.predictor("weights_version"), 0);
    assert!(run.pid("agent").is_some_and(alive), "the agent died");
}

#[test]
fn labelling_only_segments_reach_the_labeler_and_ppo_never_trains_on_them() {
    // 3 labelling-only segments after each rollout of 1024 steps, besides the 6 cut from it.
    let config = Run::config("oracle", 5000, 2_000_000, 0.02).replace(
        "segments_per_rollout = 6\n",
        "segments_per_rollout = 6\nexplore_segments = 3\n",
    );
    assert!(config.contains("explore_segments = 3"));
    let run = Run::start_with("explore", &config);
    run.wait("the agent to train on learned rewards", 120, |r| {
        r.agent_metric("reward/weights_version") >= 1.0
    });
    let node = services::node(&run.dir, "test-listener").unwrap();
    let segments = services::segments(&node, &run.dir)
        .unwrap()
        .subscriber_builder()
        .create()
        .unwrap();
    let mut got: Vec<SegmentHeader> = Vec::new();
    let start = std::time::Instant::now();
    while start.elapsed() < Duration::from_secs(60)
        && got
            .iter()
            .filter(|h| h.flags & wire::SEGMENT_EXPLORE != 0)
            .count()
            < 9
    {
        while let Some(s) = segments.receive().unwrap() {
            got.push(*s.user_header());
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let (explore, cut): (Vec<&SegmentHeader>, Vec<&SegmentHeader>) = got
        .iter()
        .partition(|h| h.flags & wire::SEGMENT_EXPLORE != 0);
    assert!(
        explore.len() >= 9,
        "{} labelling-only of {}",
        explore.len(),
        got.len()
    );
    // Played after a rollout: stamped with the learner's step then, a whole number of rollouts
    // (the learner's counter never counts them); the cut ones end inside their rollout.
    for h in &explore {
        assert_eq!(h.len, 25);
        assert_eq!(h.agent_step % 1024, 0, "{h:?}");
        assert!(h.true_return.is_finite());
    }
    assert!(cut.iter().any(|h| h.agent_step % 1024 != 0), "{cut:?}");
    // Three for every six cut from a rollout (the listener may have joined mid-rollout).
    assert!(
        explore.len() * 2 <= cut.len() + 6 && explore.len() * 2 + 6 >= cut.len(),
        "{} labelling-only, {} cut",
        explore.len(),
        cut.len()
    );
    // The labeler took them (none rejected) and the agent counted their steps apart: PPO's
    // updates stay one per 1024 of its own steps.
    run.wait("the explorer's steps in the metrics", 30, |r| {
        r.agent_metric("reward/explore_steps") >= 9.0 * 25.0
    });
    assert_eq!(run.labeler("rejected_segments"), 0);
    let updates = run.update_steps();
    assert!(!updates.is_empty());
    assert!(updates.iter().all(|s| s % 1024 == 0), "{updates:?}");
    // 3 x 25 steps after every rollout.
    let explore_steps = run.agent_metric("reward/explore_steps");
    assert_eq!(explore_steps % 75.0, 0.0, "{explore_steps}");
    assert!(run.pid("agent").is_some_and(alive), "the agent died");
}

/// `deploy/rlhps run` with no --config starts the main job's config (deploy/configs/default.toml,
/// binary answers, with the table of the run's robot), and with another labeler kind the paper's
/// preset; either way the run folder keeps the resolved config and no table.
#[test]
fn with_no_config_the_main_job_runs_the_default_config_and_other_kinds_the_paper_preset() {
    use rlhps_shared::config::{RewardSource, RunConfig};
    let root = rlhps_tests::util::test_dir("main-job-config");
    let start = |name: &str, args: &[&str]| {
        let dir = root.join(name);
        let run = Run { dir: dir.clone() };
        let mut all = vec!["run", "--run", dir.to_str().unwrap(), "--steps", "100000"];
        all.extend_from_slice(args);
        all.push("--detach");
        let out = run.deploy(&all);
        let err = String::from_utf8_lossy(&out.stderr).to_string();
        assert!(out.status.success(), "deploy/rlhps run {args:?}: {err}");
        let text = std::fs::read_to_string(dir.join("config.toml")).unwrap();
        assert!(!text.contains("[robot"), "{text}");
        let config = RunConfig::parse(&text, "run").unwrap();
        (run, config, err)
    };
    let (swimmer, c, err) = start("swimmer", &["--env", "swimmer"]);
    assert!(err.contains("deploy/configs/default.toml"), "{err}");
    assert_eq!(c.labeler.kind, LabelerKind::Oracle);
    assert_eq!(c.agent.ppo.ent_coef, 0.01, "Swimmer's table applied");
    assert_eq!(
        c.agent.reward_obs,
        rlhps_shared::config::RewardObs::Step,
        "Swimmer's learned reward reads the step"
    );
    assert!(
        !c.predictor.keep_freed_memory,
        "Swimmer's table over the file's setting"
    );
    assert_eq!(
        std::fs::read_to_string(swimmer.dir.join("labeler.kind"))
            .unwrap()
            .trim(),
        "oracle"
    );
    drop(swimmer);
    let (hopper, c, _) = start("hopper", &[]);
    assert_eq!(c.labeler.kind, LabelerKind::Oracle);
    assert!(c.predictor.keep_freed_memory);
    assert_eq!(c.agent.ppo, RunConfig::default().agent.ppo);
    drop(hopper);
    let (scaled, c, err) = start("scaled", &["--labeler", "scaled"]);
    assert!(err.contains("deploy/configs/paper.toml"), "{err}");
    let mut paper = RunConfig::default();
    paper.agent.reward = RewardSource::Learned;
    paper.agent.total_timesteps = 100_000;
    assert_eq!(c, paper, "the paper's preset for Algorithm 1's answers");
    drop(scaled);
}

//! The real `rlhps-agent` on a frozen learned reward (`--reward-weights`, `agent.reward_weights`):
//! it trains alone on the saved ensemble's reward (no predictor, no labeler), and refuses a file
//! of another net, a true-reward run with one, and `deploy/rlhps run`'s three-process set-up.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use rlhps_shared::config::RunConfig;
use rlhps_shared::reward_net::RewardNetSpec;
use rlhps_shared::reward_net::saved::{SavedWeights, save_weights};
use rlhps_tests::util::{bin, read_metrics, test_dir};

/// Hopper, 512-step rollouts, a one-member linear reward net of width 4.
const CONFIG: &str = "env = \"hopper\"\nseed = 3\n[agent]\ntotal_timesteps = 1536\n[agent.ppo]\nnum_steps = 512\nnum_minibatches = 4\nupdate_epochs = 2\n[predictor]\nhidden = 4\nmembers = 1\nactivation = \"identity\"\n";

/// Runs `rlhps-agent` with `args`, killed after two minutes: an agent that waited for a
/// predictor would hang there, and the test must fail instead.
fn agent(args: &[&str]) -> Output {
    let mut child = Command::new(bin("rlhps-agent"))
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("running rlhps-agent");
    let start = Instant::now();
    while child.try_wait().expect("polling rlhps-agent").is_none() {
        if start.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("rlhps-agent on a frozen reward did not finish in 2 minutes");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    child.wait_with_output().expect("rlhps-agent's output")
}

/// A saved ensemble whose reward is `sign` times observation 5 (Hopper's forward velocity of the
/// torso, qvel[0]): fc1 picks it, fc2 and out pass it on.
fn velocity_reward(path: &Path, spec: &RewardNetSpec, sign: f32) {
    assert!(spec.input_dim() > 5);
    let mut flat = Vec::new();
    for (name, shape) in spec.named_shapes().expect("shapes") {
        let n: usize = shape.iter().product();
        let mut v = vec![0.0f32; n];
        match name.rsplit_once('.').map(|(layer, _)| layer) {
            _ if name.ends_with("bias") => {}
            Some(l) if l.ends_with("fc1") => v[5] = 1.0, // row 0, column 5 of [hidden, input]
            Some(l) if l.ends_with("fc2") => v[0] = 1.0,
            Some(l) if l.ends_with("out") => v[0] = sign,
            _ => panic!("unexpected tensor {name}"),
        }
        flat.extend(v);
    }
    let w = SavedWeights {
        version: 9,
        labels_trained_on: 1400,
        val_accuracy: 0.9,
        flat,
    };
    save_weights(path, spec, &w).expect("saving the ensemble");
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn an_agent_on_a_frozen_reward_trains_alone_on_the_saved_ensembles_reward() {
    let dir = test_dir("frozen");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let spec = RewardNetSpec::of_run(&RunConfig::parse(CONFIG, "test").unwrap());
    // Two files: the forward velocity, and its negative.
    let mut corr = Vec::new();
    for (name, sign) in [("forward", 1.0f32), ("backward", -1.0)] {
        let weights = dir.join(format!("{name}.safetensors"));
        velocity_reward(&weights, &spec, sign);
        let run = dir.join(name);
        let out = agent(&[
            "train",
            "--run",
            run.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--reward-weights",
            weights.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let rows = read_metrics(&run.join("metrics.csv"));
        let of = |key: &str| -> Vec<f64> {
            rows.iter()
                .filter(|r| r.key == key)
                .map(|r| r.value)
                .collect()
        };
        // Every update of the budget (3 rollouts of 512) trained on the file's reward.
        assert_eq!(of("reward/weights_version"), vec![9.0; 3], "{name}");
        let c = of("reward/true_corr");
        assert_eq!(c.len(), 3, "{name}: {c:?}");
        corr.push(c);
        // The run folder's config names the file by its absolute path (a resume starts anywhere).
        let saved = RunConfig::load(&run.join("config.toml")).unwrap();
        assert_eq!(
            saved.agent.reward_weights.as_deref(),
            Some(weights.as_path())
        );
        // Nothing went out to a labeler: the agent ran alone.
        assert!(of("reward/segments_published").is_empty(), "{name}");
    }
    // The reward PPO was given is the file's: it follows the true reward (alive bonus plus
    // forward velocity) in one run and opposes it in the other.
    assert!(corr[0].iter().all(|c| *c > 0.5), "forward: {:?}", corr[0]);
    assert!(corr[1].iter().all(|c| *c < -0.5), "backward: {:?}", corr[1]);
    // Same seed: the first rollouts are the same steps, so their correlations are exact
    // opposites; after an update on opposite rewards the policies, and so the rollouts, differ.
    assert!((corr[0][0] + corr[1][0]).abs() < 1e-9, "{corr:?}");
    assert!((corr[0][2] + corr[1][2]).abs() > 1e-6, "{corr:?}");
}

#[test]
fn a_frozen_reward_of_another_net_or_without_a_learned_reward_is_refused_with_the_fix() {
    let dir = test_dir("frozen-bad");
    let cfg = dir.join("c.toml");
    std::fs::write(&cfg, CONFIG).unwrap();
    let spec = RewardNetSpec::of_run(&RunConfig::parse(CONFIG, "test").unwrap());
    let weights = dir.join("w.safetensors");
    velocity_reward(&weights, &spec, 1.0);
    let run = |config: &Path, extra: &[&str], name: &str| {
        let r = dir.join(name);
        let mut args = vec![
            "train",
            "--run",
            r.to_str().unwrap(),
            "--config",
            config.to_str().unwrap(),
            "--quiet",
        ];
        args.extend_from_slice(extra);
        let out = agent(&args);
        assert!(!out.status.success(), "{name} must be refused");
        stderr(&out)
    };
    let w = weights.to_str().unwrap();
    // The file holds a net of width 4; a run whose [predictor] says 8 cannot evaluate it.
    let wide = dir.join("wide.toml");
    std::fs::write(&wide, CONFIG.replace("hidden = 4", "hidden = 8")).unwrap();
    let err = run(&wide, &["--reward-weights", w], "wide");
    assert!(
        err.contains("[predictor]") && err.contains("hidden: 4"),
        "{err}"
    );
    let err = run(&cfg, &["--reward-weights", "nowhere.safetensors"], "none");
    assert!(err.contains("is not a file"), "{err}");
    let err = run(&cfg, &["--reward-weights", w, "--reward", "true"], "true");
    assert!(err.contains("agent.reward = \"learned\""), "{err}");
    // `deploy/rlhps run` prepares its folder with `init`: a frozen reward has no place there.
    let frozen = dir.join("frozen.toml");
    std::fs::write(
        &frozen,
        CONFIG.replace(
            "[agent]\n",
            &format!("[agent]\nreward = \"learned\"\nreward_weights = \"{w}\"\n"),
        ),
    )
    .unwrap();
    let out = agent(&[
        "init",
        "--run",
        dir.join("init").to_str().unwrap(),
        "--config",
        frozen.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("rlhps-agent train"),
        "{}",
        stderr(&out)
    );
}

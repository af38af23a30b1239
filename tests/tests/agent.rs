//! The real `rlhps-agent` binary: training improves a robot's return, resume continues exactly,
//! SIGTERM stops cleanly, metrics are readable by TensorBoard, eval reports returns, bad input
//! gets an error that names the fix.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant};

use rlhps_tests::util::{MetricRow, agent, bin, ok, read_metrics, test_dir};

/// A small config: 256-step rollouts, 4 minibatches, 2 epochs.
fn small_config(dir: &Path, env: &str) -> String {
    let path = dir.join("small.toml");
    std::fs::write(
        &path,
        format!("env = \"{env}\"\nseed = 7\n[agent]\ntotal_timesteps = 1536\ncheckpoint_every = 1\n[agent.ppo]\nnum_steps = 256\nnum_minibatches = 4\nupdate_epochs = 2\n"),
    )
    .unwrap();
    path.display().to_string()
}

fn deterministic_rows(rows: Vec<MetricRow>) -> Vec<MetricRow> {
    rows.into_iter()
        .filter(|r| !(r.key.starts_with("time/") || r.key == "charts/SPS"))
        .collect()
}

fn episode_returns(rows: &[MetricRow]) -> Vec<f64> {
    rows.iter()
        .filter(|r| r.key == "charts/episodic_return")
        .map(|r| r.value)
        .collect()
}

#[test]
fn training_improves_hopper_return_and_tensorboard_reads_it() {
    let dir = test_dir("improves");
    let run = dir.join("run");
    ok(agent(&[
        "train",
        "--run",
        run.to_str().unwrap(),
        "--env",
        "hopper",
        "--seed",
        "1",
        "--total-timesteps",
        "40960",
        "--quiet",
    ]));
    let rows = read_metrics(&run.join("metrics.csv"));
    let returns = episode_returns(&rows);
    assert!(returns.len() > 60, "{} episodes", returns.len());
    let first = returns[..20].iter().sum::<f64>() / 20.0;
    let last = returns[returns.len() - 20..].iter().sum::<f64>() / 20.0;
    assert!(
        last > 2.0 * first && last > 100.0,
        "first 20 episodes {first:.1}, last 20 {last:.1}"
    );

    // TensorBoard's own reader sees the same episodic returns (as f32).
    let tb = Command::new(rlhps_tests::oracle::python())
        .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("oracle/read_tensorboard.py"))
        .arg(run.join("tb"))
        .arg("charts/episodic_return")
        .output()
        .expect("running the TensorBoard reader");
    assert!(
        tb.status.success(),
        "{}",
        String::from_utf8_lossy(&tb.stderr)
    );
    let series: Vec<(u64, f64)> = serde_json::from_slice(&tb.stdout).unwrap();
    assert_eq!(series.len(), returns.len());
    for ((_, v), r) in series.iter().zip(&returns) {
        assert!((v - r).abs() <= 1e-4 * r.abs().max(1.0), "{v} vs {r}");
    }

    // eval runs the saved policy.
    let out = ok(agent(&[
        "eval",
        "--run",
        run.to_str().unwrap(),
        "--episodes",
        "3",
    ]));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.starts_with("3 episodes: mean true return"),
        "{stdout}"
    );
    let mean: f64 = stdout
        .split_whitespace()
        .nth(5)
        .unwrap()
        .trim_end_matches(',')
        .parse()
        .unwrap();
    assert!(mean > 50.0, "{stdout}");
}

#[test]
fn resume_continues_exactly_like_an_uninterrupted_run() {
    let dir = test_dir("resume");
    let config = small_config(&dir, "walker2d");
    let straight = dir.join("straight");
    let split = dir.join("split");
    ok(agent(&[
        "train",
        "--run",
        straight.to_str().unwrap(),
        "--config",
        &config,
        "--quiet",
    ]));
    ok(agent(&[
        "train",
        "--run",
        split.to_str().unwrap(),
        "--config",
        &config,
        "--quiet",
        "--max-iterations",
        "3",
    ]));
    let half = deterministic_rows(read_metrics(&split.join("metrics.csv")));
    assert_eq!(
        half.iter()
            .filter(|r| r.key == "charts/learning_rate")
            .count(),
        3
    );
    ok(agent(&[
        "train",
        "--run",
        split.to_str().unwrap(),
        "--resume",
        "--quiet",
    ]));
    let a = deterministic_rows(read_metrics(&straight.join("metrics.csv")));
    let b = deterministic_rows(read_metrics(&split.join("metrics.csv")));
    assert_eq!(
        a.iter().filter(|r| r.key == "charts/learning_rate").count(),
        6
    );
    assert_eq!(a, b, "resumed run diverged from the uninterrupted one");
    assert_same_checkpoint(
        &straight.join("checkpoint.safetensors"),
        &split.join("checkpoint.safetensors"),
    );
    // Starting over an existing run without --resume is refused.
    let out = agent(&[
        "train",
        "--run",
        split.to_str().unwrap(),
        "--config",
        &config,
        "--quiet",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--resume"));
}

#[test]
fn sigterm_stops_after_a_checkpoint_and_resume_finishes() {
    let dir = test_dir("sigterm");
    let run = dir.join("run");
    let mut child = Command::new(bin("rlhps-agent"))
        .args([
            "train",
            "--run",
            run.to_str().unwrap(),
            "--env",
            "halfcheetah",
            "--total-timesteps",
            "200000",
            "--quiet",
        ])
        .env("RAYON_NUM_THREADS", "1")
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let csv = run.join("metrics.csv");
    let start = Instant::now();
    while read_rows_if_any(&csv)
        .iter()
        .all(|r| r.key != "charts/learning_rate")
    {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "no iteration finished in 60 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-TERM", &pid])
            .status()
            .unwrap()
            .success()
    );
    let status = child.wait().unwrap();
    // Stopped before its budget, checkpoint written: exit 75 (resumable), never 0 ("finished").
    assert_eq!(
        status.code(),
        Some(75),
        "SIGTERM should stop cleanly with the resumable status, got {status}"
    );
    assert!(
        !run.join("agent-done.json").exists(),
        "a stopped run has no completion record"
    );
    let iterations = read_metrics(&csv)
        .iter()
        .filter(|r| r.key == "charts/learning_rate")
        .count();
    assert!(
        iterations < 97,
        "it should have stopped early, ran {iterations}"
    );
    // The checkpoint covers every logged iteration, so the resumed run logs the next one.
    let out = ok(agent(&[
        "train",
        "--run",
        run.to_str().unwrap(),
        "--resume",
        "--quiet",
        "--max-iterations",
        "1",
    ]));
    drop(out);
    let steps: Vec<u64> = read_metrics(&csv)
        .iter()
        .filter(|r| r.key == "charts/learning_rate")
        .map(|r| r.step)
        .collect();
    assert_eq!(steps.len(), iterations + 1);
    assert!(steps.windows(2).all(|w| w[1] == w[0] + 2048), "{steps:?}");
}

/// Every tensor bit-identical and the same scalar state (the header's map order may differ).
fn assert_same_checkpoint(a: &Path, b: &Path) {
    let (ba, bb) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    let (ta, tb) = (
        safetensors::SafeTensors::deserialize(&ba).unwrap(),
        safetensors::SafeTensors::deserialize(&bb).unwrap(),
    );
    let mut names = ta.names();
    names.sort();
    let mut names_b = tb.names();
    names_b.sort();
    assert_eq!(names, names_b);
    for name in names {
        let (x, y) = (ta.tensor(name).unwrap(), tb.tensor(name).unwrap());
        assert!(x.data() == y.data(), "checkpoint tensor {name} differs");
    }
    let meta = |bytes: &[u8]| {
        let (_, m) = safetensors::SafeTensors::read_metadata(bytes).unwrap();
        m.metadata().clone().unwrap()
    };
    let (ma, mb) = (meta(&ba), meta(&bb));
    let state = |m: &std::collections::HashMap<String, String>| -> serde_json::Value {
        serde_json::from_str(&m["rlhps.state"]).unwrap()
    };
    assert!(state(&ma) == state(&mb), "checkpoint scalar state differs");
    assert_eq!(ma["rlhps.config"], mb["rlhps.config"]);
}

fn read_rows_if_any(path: &Path) -> Vec<MetricRow> {
    if path.exists() {
        read_metrics(path)
    } else {
        Vec::new()
    }
}

#[test]
fn bad_input_gets_an_error_that_names_the_fix() {
    let dir = test_dir("bad");
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[agent.ppo]\nlearnin_rate = 0.1\n").unwrap();
    let out = agent(&[
        "train",
        "--run",
        dir.join("r").to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("learnin_rate") && err.contains("deploy/configs/paper.toml"),
        "{err}"
    );

    let out = agent(&["train", "--env", "humanoid"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("choose one of"));

    let out = agent(&["eval", "--run", dir.join("nothing").to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("config.toml"), "{err}");

    // --resume with a --config is refused (the run's own config.toml decides).
    let out = agent(&[
        "train",
        "--run",
        dir.join("r2").to_str().unwrap(),
        "--resume",
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("drop --config"));
}

#[test]
fn init_applies_the_robot_table_of_the_robot_it_is_given_and_writes_none() {
    let dir = test_dir("robot-table");
    let cfg = dir.join("per-robot.toml");
    std::fs::write(
        &cfg,
        "[agent.ppo]\nent_coef = 0.0\n[robot.swimmer]\nagent.ppo.ent_coef = 0.01\n[robot.ant]\nagent.ppo.init_logstd = -1.0\npredictor.keep_freed_memory = false\n",
    )
    .unwrap();
    let read = |run: &Path| {
        let text = std::fs::read_to_string(run.join("config.toml")).unwrap();
        assert!(!text.contains("[robot"), "{text}");
        rlhps_shared::config::RunConfig::parse(&text, "run").unwrap()
    };
    for (env, ent, logstd) in [
        ("swimmer", 0.01, 0.0),
        ("ant", 0.0, -1.0),
        ("hopper", 0.0, 0.0),
    ] {
        let run = dir.join(env);
        let out = agent(&[
            "init",
            "--run",
            run.to_str().unwrap(),
            "--config",
            cfg.to_str().unwrap(),
            "--env",
            env,
        ]);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let c = read(&run);
        assert_eq!(c.env.name(), env);
        assert_eq!(
            (c.agent.ppo.ent_coef, c.agent.ppo.init_logstd),
            (ent, logstd),
            "{env}"
        );
    }
    // A table that names no robot is refused before any run folder is made.
    std::fs::write(&cfg, "[robot.swimer]\nseed = 2\n").unwrap();
    let run = dir.join("bad");
    let out = agent(&[
        "init",
        "--run",
        run.to_str().unwrap(),
        "--config",
        cfg.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("[robot.swimmer]"), "{err}");
    assert!(!run.exists());
}

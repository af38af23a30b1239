//! The shipped smoke grid end to end on the real binaries through `deploy/rlhps experiment`:
//! stopped in the middle (SIGTERM to the runner) and carried on, nothing runs twice (a complete
//! run is not rerun, the interrupted one resumes from its checkpoint); a run that fails is
//! recorded with its reason and the grid goes on; `--status` and the report read the results.
//! And the report rebuilt from committed summaries alone (tests/fixtures/results).

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use serde_json::Value;

use common::{attempts, deploy, output, repo, test_dir, text, update_steps, wait_for};

fn last_step(run: &Path) -> u64 {
    update_steps(run).last().copied().unwrap_or(0)
}

#[test]
fn smoke_grid_stops_resumes_and_runs_nothing_twice() {
    let root = test_dir("smoke");
    let folder = root.join("runs");
    let results = root.join("results");
    let grid = repo().join("deploy/experiments/smoke.toml");
    let args = |extra: &[&str]| -> Vec<String> {
        let mut v: Vec<String> = vec![
            "experiment".into(),
            grid.to_str().unwrap().into(),
            "--folder".into(),
            folder.to_str().unwrap().into(),
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        v
    };
    let res = ["--results", results.to_str().unwrap()];
    let first = folder.join("hopper__ppo__s1");
    let second = folder.join("hopper__rlhps-48__s1");

    // Start the grid; stop it (SIGTERM) when the first run is done and the second (the pipeline)
    // is part way, past a checkpoint.
    let a = args(&res);
    let mut runner = deploy(&a.iter().map(String::as_str).collect::<Vec<_>>())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting deploy/rlhps experiment");
    wait_for(
        "the pipeline run to pass its fourth iteration",
        Duration::from_secs(240),
        &mut runner,
        || last_step(&second) >= 4 * 1024 && second.join("checkpoint.safetensors").is_file(),
    );
    let pid = runner.id() as i32;
    // SAFETY: kill(2) of the child we spawned.
    unsafe { libc::kill(pid, libc::SIGTERM) };
    let out = runner.wait_with_output().expect("waiting for the runner");
    let log = text(&out);
    assert_eq!(out.status.code(), Some(130), "{log}");
    let stopped_at = last_step(&second);
    assert!(
        stopped_at < 32 * 1024,
        "the run finished before the stop: {log}"
    );
    let first_metrics = std::fs::read(first.join("metrics.csv")).expect("first run metrics");
    // Nothing of the run is left running.
    assert!(!second.join("pids/supervisor.pid").exists(), "{log}");

    let st = output(deploy(
        &args(&["--status"])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    ));
    let s = text(&st);
    assert!(st.status.success(), "{s}");
    assert!(s.contains("1 done, 0 running, 0 failed, 3 left"), "{s}");
    assert!(s.contains("stopped  hopper__rlhps-48__s1"), "{s}");
    assert!(s.contains("ETA: "), "{s}");

    // Carry on with the same command: to the end.
    let out = output(deploy(&a.iter().map(String::as_str).collect::<Vec<_>>()));
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("4 done, 0 running, 0 failed, 0 left"), "{log}");

    // The complete run was not run again: same metrics, one attempt.
    assert_eq!(
        std::fs::read(first.join("metrics.csv")).unwrap(),
        first_metrics
    );
    assert_eq!(attempts(&folder, "hopper__ppo__s1").len(), 1);
    // The interrupted one resumed from its checkpoint: the iterations' steps only go up (a fresh
    // start would begin again at 1024), from where it stopped to the budget.
    let a2 = attempts(&folder, "hopper__rlhps-48__s1");
    assert_eq!(a2.len(), 2, "{a2:?}");
    assert_eq!(a2[0]["outcome"], "stopped");
    assert_eq!(a2[1]["outcome"], "done");
    let steps = update_steps(&second);
    assert!(steps.windows(2).all(|w| w[0] < w[1]), "{steps:?}");
    assert!(*steps.last().unwrap() >= 32 * 1024);
    let runner_log =
        std::fs::read_to_string(folder.join(".experiment/hopper__rlhps-48__s1.log")).unwrap();
    assert_eq!(
        runner_log.matches("=== new attempt").count(),
        1,
        "{runner_log}"
    );
    assert_eq!(
        runner_log.matches("=== resumed attempt").count(),
        1,
        "{runner_log}"
    );
    for run in ["hopper__ppo__s2", "hopper__rlhps-48__s2"] {
        assert_eq!(attempts(&folder, run).len(), 1, "{run}");
    }

    // Summaries: in each run folder and in results/smoke/, with curve, labels, commit, config.
    for run in [
        "hopper__ppo__s1",
        "hopper__rlhps-48__s1",
        "hopper__ppo__s2",
        "hopper__rlhps-48__s2",
    ] {
        let p = results.join("smoke").join(format!("{run}.json"));
        let s: Value = serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
        assert_eq!(s["name"], run);
        assert!(s["final_return"].as_f64().unwrap() > 0.0);
        let n = s["curve"]["steps"].as_array().unwrap().len();
        assert!((10..=200).contains(&n), "{run}: {n} curve points");
        assert!(
            s["config"]
                .as_str()
                .unwrap()
                .contains("total_timesteps = 32768")
        );
        assert!(s["commit"].as_str().is_some_and(|c| c.len() >= 40), "{s}");
        assert!(folder.join(run).join("summary.json").is_file());
        // The first and the last rollout's instant rewards, as percentiles.
        for which in ["initial", "final"] {
            let q = s["instant_rewards"][which]["q"].as_array();
            assert_eq!(q.map(Vec::len), Some(101), "{run}: instant_rewards.{which}");
        }
        if run.contains("rlhps") {
            assert_eq!(s["labels"]["scaled"], 48, "{run}");
        } else {
            assert!(s["labels"].as_object().unwrap().is_empty());
        }
    }
    // The logs of the agent and the predictor carry no colour codes.
    for log in ["agent", "predictor"] {
        let t = std::fs::read_to_string(second.join("logs").join(format!("{log}.log"))).unwrap();
        assert!(!t.contains('\u{1b}'), "colour codes in {log}.log");
    }
    // A third invocation starts nothing.
    let out = output(deploy(&a.iter().map(String::as_str).collect::<Vec<_>>()));
    assert!(out.status.success(), "{}", text(&out));
    assert_eq!(attempts(&folder, "hopper__rlhps-48__s2").len(), 1);

    // The report from those summaries.
    let report = root.join("report");
    let out = output(deploy(&[
        "report",
        results.to_str().unwrap(),
        "--out",
        report.to_str().unwrap(),
    ]));
    assert!(out.status.success(), "{}", text(&out));
    let md = std::fs::read_to_string(report.join("README.md")).unwrap();
    assert!(md.contains("| rlhps-48 | 2 |"), "{md}");
    assert!(md.contains("| ppo | 2 |"), "{md}");
    assert!(report.join("smoke-hopper.png").is_file());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_failing_run_is_recorded_and_the_grid_goes_on() {
    let root = test_dir("failing");
    let folder = root.join("runs");
    // A run folder whose config is broken (`deploy/rlhps run` refuses it), and PPO.
    let grid = common::broken_and_ppo_grid(&root, 2048);
    let results = root.join("results");
    let g = grid.to_str().unwrap();
    let out = output(deploy(&[
        "experiment",
        g,
        "--results",
        results.to_str().unwrap(),
    ]));
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    // The grid went on: PPO is done.
    assert!(results.join("bad/hopper__ppo__s1.json").is_file(), "{log}");
    let a = attempts(&folder, "hopper__rlhp-16__s1");
    assert_eq!(a.len(), 1);
    assert_eq!(a[0]["outcome"], "failed");
    let reason = a[0]["reason"].as_str().unwrap();
    assert!(reason.contains("exited"), "{reason}");
    assert!(reason.contains("config"), "{reason}");
    assert!(!reason.contains('\u{1b}'), "{reason}");
    let st = output(deploy(&["experiment", g, "--status"]));
    let s = text(&st);
    assert!(s.contains("1 done, 0 running, 1 failed, 0 left"), "{s}");
    assert!(s.contains("failed   hopper__rlhp-16__s1"), "{s}");
    let _ = std::fs::remove_dir_all(&root);
}

/// A grid's `base` through the real runner: two robots' runs of one condition started side by
/// side (`--jobs 2`) each train on the base with their own robot's table, the grid's `[config]`
/// over it, and not on the other robot's.
#[test]
fn each_run_starts_from_the_grids_base_with_its_own_robots_table() {
    let root = test_dir("base");
    std::fs::create_dir_all(&root).unwrap();
    let base = root.join("main.toml");
    std::fs::write(
        &base,
        "[agent.ppo]\nent_coef = 0.003\nnum_steps = 1024\nnum_minibatches = 16\nupdate_epochs = 2\n\
         [robot.swimmer]\nagent.ppo.ent_coef = 0.02\nagent.ppo.init_logstd = -0.7\n\
         [robot.hopper]\nagent.ppo.gamma = 0.98\n",
    )
    .unwrap();
    let grid = root.join("based.toml");
    std::fs::write(
        &grid,
        format!(
            "name = \"based\"\nfolder = \"{}\"\nsteps = 2048\nbase = \"{}\"\n\
             robots = [\"hopper\", \"swimmer\"]\nconditions = [\"ppo\"]\nseeds = [1]\n\
             [config]\nagent.ppo.update_epochs = 1\n",
            root.join("runs").display(),
            base.display()
        ),
    )
    .unwrap();
    let results = root.join("results");
    let out = output(deploy(&[
        "experiment",
        grid.to_str().unwrap(),
        "--jobs",
        "2",
        "--results",
        results.to_str().unwrap(),
    ]));
    assert!(out.status.success(), "{}", text(&out));
    let config = |robot: &str| -> toml::Table {
        let p = root.join(format!("runs/{robot}__ppo__s1/config.toml"));
        toml::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
    };
    let ppo = |t: &toml::Table, key: &str| t["agent"]["ppo"][key].clone();
    let (hopper, swimmer) = (config("hopper"), config("swimmer"));
    assert_eq!(hopper["env"].as_str(), Some("hopper"));
    assert_eq!(swimmer["env"].as_str(), Some("swimmer"));
    assert_eq!(
        ppo(&hopper, "ent_coef").as_float(),
        Some(0.003),
        "the base's"
    );
    assert_eq!(
        ppo(&hopper, "gamma").as_float(),
        Some(0.98),
        "Hopper's table"
    );
    assert_eq!(
        ppo(&hopper, "init_logstd").as_float(),
        Some(0.0),
        "not Swimmer's table"
    );
    assert_eq!(
        ppo(&swimmer, "ent_coef").as_float(),
        Some(0.02),
        "Swimmer's table"
    );
    assert_eq!(ppo(&swimmer, "init_logstd").as_float(), Some(-0.7));
    assert_eq!(
        ppo(&swimmer, "gamma").as_float(),
        Some(0.99),
        "not Hopper's table"
    );
    for t in [&hopper, &swimmer] {
        assert_eq!(
            ppo(t, "update_epochs").as_integer(),
            Some(1),
            "the grid's over the base's"
        );
        assert_eq!(ppo(t, "num_steps").as_integer(), Some(1024));
        assert_eq!(
            t["agent"]["reward"].as_str(),
            Some("true"),
            "PPO's true reward"
        );
    }
    for robot in ["hopper", "swimmer"] {
        assert!(
            results
                .join(format!("based/{robot}__ppo__s1.json"))
                .is_file()
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn the_report_is_rebuilt_from_committed_summaries_alone() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/results");
    let out = test_dir("report");
    let o = Command::new(env!("CARGO_BIN_EXE_rlhps-experiment"))
        .args([
            "report",
            fixtures.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .expect("running rlhps-experiment report");
    assert!(o.status.success(), "{}", text(&o));
    let md = std::fs::read_to_string(out.join("README.md")).unwrap();
    // Every fixture summary is a real run; recompute what the table must say from them.
    let mut finals: std::collections::BTreeMap<String, Vec<f64>> = Default::default();
    for e in std::fs::read_dir(fixtures.join("fixture")).unwrap() {
        let s: Value =
            serde_json::from_str(&std::fs::read_to_string(e.unwrap().path()).unwrap()).unwrap();
        finals
            .entry(format!(
                "{}/{}",
                s["robot"].as_str().unwrap(),
                s["condition"].as_str().unwrap()
            ))
            .or_default()
            .push(s["final_return"].as_f64().unwrap());
    }
    assert!(finals.len() >= 3, "{finals:?}");
    for (key, v) in &finals {
        let (_, cond) = key.split_once('/').unwrap();
        let mean = v.iter().sum::<f64>() / v.len() as f64;
        let row = format!("| {cond} | {} | ", v.len());
        let line = md
            .lines()
            .find(|l| l.starts_with(&row) && l.contains(&format!("| {mean:.1} |")))
            .unwrap_or_else(|| panic!("no row '{row}... {mean:.1}' in\n{md}"));
        if v.len() == 1 {
            // One seed: the IQM is the run and its interval has no width.
            assert!(
                line.contains(&format!("{mean:.1} [one seed: no CI]")),
                "{line}"
            );
        }
    }
    for e in std::fs::read_dir(&out).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "png") {
            let b = std::fs::read(&p).unwrap();
            assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{}", p.display());
            assert!(b.len() > 10_000, "{} is nearly empty", p.display());
        }
    }
    assert!(out.join("fixture-hopper.png").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_failed_start_leaves_no_folder_and_status_knows_a_run_folder() {
    let root = test_dir("hygiene");
    let run = root.join("never");
    let o = output(deploy(&[
        "run",
        "--run",
        run.to_str().unwrap(),
        "--env",
        "nosuchrobot",
    ]));
    assert!(!o.status.success(), "{}", text(&o));
    assert!(
        !run.exists(),
        "deploy/rlhps run left {} behind",
        run.display()
    );
    let o = output(deploy(&["status", root.to_str().unwrap()]));
    assert!(!o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("not a run folder"), "{}", text(&o));
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn every_command_answers_help() {
    for cmd in [
        "setup",
        "build",
        "test",
        "bench",
        "run",
        "stop",
        "status",
        "swap-labeler",
        "experiment",
        "render",
        "report",
    ] {
        for flag in ["--help", "-h"] {
            let o = output(deploy(&[cmd, flag]));
            let t = text(&o);
            assert!(o.status.success(), "{cmd} {flag}: {t}");
            assert!(
                t.lines()
                    .any(|l| l.trim_start().starts_with(&format!("deploy/rlhps {cmd}"))),
                "{cmd} {flag}: {t}"
            );
        }
    }
    // An unknown command with --help is still unknown.
    let o = output(deploy(&["nosuchcommand", "--help"]));
    assert!(!o.status.success());
    assert!(text(&o).contains("unknown command 'nosuchcommand'"));
}

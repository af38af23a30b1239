//! A grid interrupted at the points where its bookkeeping used to go wrong, on the real binaries
//! through `deploy/rlhps experiment`:
//!
//! - a learned-reward run of 8 updates whose agent gets a real SIGTERM after update 6 and after
//!   update 7, i.e. during the last two iterations of the 256-update run where it was seen (its
//!   steps reach the budget there already, since the rollouts before the first reward weights
//!   are not updates): the run is recorded `stopped`, never complete, and a resume does every
//!   remaining update (the summary says all 8). The agent freezes itself (SIGSTOP) at the exact
//!   update (`RLHPS_TEST_PAUSE_AFTER_ITERATION`), the test sends SIGTERM, then SIGCONT;
//! - a SIGKILL of the runner: the next runner closes the dead attempt, and the run's wall time is
//!   the sum of its attempts' real work; a SIGKILL of a run's supervisor: the runner reaps the
//!   processes that outlived it, records the attempt `stopped`, and the run resumes;
//! - a second runner on a busy grid is refused, naming the first; a run held by another process
//!   makes the runner exit with its own status (3), not 0;
//! - a misspelled `[config]` key and `steps` below one rollout are refused when the grid loads,
//!   before anything is written.

mod common;

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

use common::{attempts, bin_dir, grid_file, proc_state, test_dir, text, update_steps, wait_for};

/// The agent's test pause (`rlhps_agent::train::PAUSE_ENV`).
const PAUSE_ENV: &str = "RLHPS_TEST_PAUSE_AFTER_ITERATION";

fn experiment(grid: &Path, results: &Path, extra: &[&str]) -> Command {
    let results = results.to_str().expect("a UTF-8 path");
    let mut c = common::experiment(grid, &[&["--results", results][..], extra].concat());
    c.env_remove(PAUSE_ENV);
    c
}

fn pid_file(run: &Path, name: &str) -> Option<i32> {
    std::fs::read_to_string(run.join("pids").join(format!("{name}.pid")))
        .ok()?
        .trim()
        .parse()
        .ok()
}

fn signal(pid: i32, sig: i32) {
    // SAFETY: kill(2) of a process this test started (or one of its run's processes).
    unsafe {
        libc::kill(pid, sig);
    }
}

/// One learned-reward run of 8 updates whose agent is frozen right after update `pause_after`
/// and then sent a real SIGTERM: the run must stop, not finish, and resume to all 8 updates.
fn stop_after_update(pause_after: u64) {
    let root = test_dir(&format!("late-stop-{pause_after}"));
    let results = root.join("results");
    let folder = root.join("runs");
    let grid = grid_file(&root, "late", 8192, "\"rlhps-24\"", "");
    let run = folder.join("hopper__rlhps-24__s1");
    let mut runner = experiment(&grid, &results, &[])
        .env(PAUSE_ENV, pause_after.to_string())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting deploy/rlhps experiment");
    let mut agent = 0;
    wait_for(
        &format!("the agent to pause after update {pause_after}"),
        Duration::from_secs(300),
        &mut runner,
        || {
            agent = pid_file(&run, "agent").unwrap_or(0);
            agent > 0 && proc_state(agent) == Some('T')
        },
    );
    let updates = update_steps(&run);
    assert_eq!(updates.len() as u64, pause_after, "{updates:?}");
    // Rollouts before the first weights are not updates: the steps are past those of the
    // updates alone (the old completion test, steps >= budget, could pass here).
    let last = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let max_step = last
        .lines()
        .filter_map(|l| l.split(',').next()?.parse::<u64>().ok())
        .max()
        .unwrap_or(0);
    assert!(
        max_step > pause_after * 1024,
        "steps {max_step} after {pause_after} updates"
    );
    signal(agent, libc::SIGTERM);
    signal(agent, libc::SIGCONT);
    let out = runner.wait_with_output().expect("waiting for the runner");
    let log = text(&out);
    assert_eq!(out.status.code(), Some(130), "{log}");
    let agent_log = std::fs::read_to_string(run.join("logs/agent.log")).unwrap();
    assert!(agent_log.contains("stopped by signal"), "{agent_log}");
    let sup_log = std::fs::read_to_string(run.join("logs/supervisor.log")).unwrap();
    assert!(sup_log.contains("exit 75"), "{sup_log}");
    assert!(!sup_log.contains("finished its budget"), "{sup_log}");
    assert!(!run.join("agent-done.json").exists());
    assert!(!run.join("summary.json").exists(), "{log}");
    assert!(!results.join("late/hopper__rlhps-24__s1.json").exists());
    let a = attempts(&folder, "hopper__rlhps-24__s1");
    assert_eq!(a.len(), 1, "{a:?}");
    assert_eq!(a[0]["outcome"], "stopped", "{a:?}");

    // The same command resumes it to the end.
    let out = experiment(&grid, &results, &[])
        .output()
        .expect("running the grid again");
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    let a = attempts(&folder, "hopper__rlhps-24__s1");
    let outcomes: Vec<&str> = a.iter().filter_map(|x| x["outcome"].as_str()).collect();
    assert_eq!(outcomes, ["stopped", "done"], "{a:?}");
    let updates = update_steps(&run);
    assert_eq!(updates.len(), 8, "{updates:?}");
    assert!(updates.windows(2).all(|w| w[0] < w[1]), "{updates:?}");
    let done: Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("agent-done.json")).unwrap())
            .unwrap();
    assert_eq!(
        (done["updates"].as_u64(), done["of"].as_u64()),
        (Some(8), Some(8))
    );
    let s: Value = serde_json::from_str(
        &std::fs::read_to_string(results.join("late/hopper__rlhps-24__s1.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(s["updates"], 8, "{s}");
    assert_eq!(s["labels"]["scaled"], 24, "{s}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_sigterm_two_updates_before_the_end_leaves_the_run_resumable() {
    stop_after_update(6);
}

#[test]
fn a_sigterm_one_update_before_the_end_leaves_the_run_resumable() {
    stop_after_update(7);
}

#[test]
fn a_killed_supervisor_leaves_nothing_running_and_the_run_resumes() {
    let root = test_dir("killed-supervisor");
    let results = root.join("results");
    let folder = root.join("runs");
    let grid = grid_file(&root, "sup", 8192, "\"rlhps-24\"", "");
    let run = folder.join("hopper__rlhps-24__s1");
    let mut runner = experiment(&grid, &results, &[])
        .env(PAUSE_ENV, "3")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting deploy/rlhps experiment");
    let mut agent = 0;
    wait_for(
        "the agent to pause after update 3",
        Duration::from_secs(300),
        &mut runner,
        || {
            agent = pid_file(&run, "agent").unwrap_or(0);
            agent > 0 && proc_state(agent) == Some('T')
        },
    );
    let pids: Vec<i32> = ["supervisor", "labeler", "predictor"]
        .iter()
        .filter_map(|n| pid_file(&run, n))
        .chain([agent])
        .collect();
    assert_eq!(pids.len(), 4, "{pids:?}");
    // kill -9 of the supervisor: the agent, labeler and predictor outlive it (orphans) until the
    // runner reaps them (deploy/rlhps run sees the supervisor gone and exits).
    signal(pids[0], libc::SIGKILL);
    // The runner SIGTERMs the agent before the labeler; once the labeler is gone the frozen
    // agent has its SIGTERM pending: let it run to take it (it stops at update 3).
    let labeler = pids[1];
    wait_for(
        "the runner to reap the labeler",
        Duration::from_secs(60),
        &mut runner,
        || matches!(proc_state(labeler), None | Some('Z')),
    );
    signal(agent, libc::SIGCONT);
    let out = runner.wait_with_output().expect("waiting for the runner");
    let log = text(&out);
    assert_eq!(out.status.code(), Some(130), "{log}");
    assert!(log.contains("outlived its run"), "{log}");
    for p in &pids {
        let s = proc_state(*p);
        assert!(
            s.is_none() || s == Some('Z'),
            "pid {p} still runs ({s:?}) after its run stopped: {log}"
        );
    }
    let a = attempts(&folder, "hopper__rlhps-24__s1");
    assert_eq!(a.len(), 1, "{a:?}");
    assert_eq!(a[0]["outcome"], "stopped", "{a:?}");
    assert!(!run.join("agent-done.json").exists());

    // The killed supervisor's pid file and its labeler's status are still in the run folder: the
    // resumed run must wait for its new supervisor (slowed here, as under load) and labeler, not
    // read the dead ones and stop at once (CI failed so when the new one was a few ms late).
    let out = experiment(&grid, &results, &[])
        .env("RLHPS_TEST_SUPERVISOR_DELAY", "0.5")
        .output()
        .unwrap();
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    let s: Value = serde_json::from_str(
        &std::fs::read_to_string(results.join("sup/hopper__rlhps-24__s1.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(s["updates"], 8, "{s}");
    assert_eq!(s["labels"]["scaled"], 24, "{s}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_killed_runner_is_closed_by_the_next_and_a_second_runner_is_refused() {
    let root = test_dir("killed-runner");
    let results = root.join("results");
    let folder = root.join("runs");
    // PPO alone, about 20 s of work on this machine.
    let grid = grid_file(&root, "kill", 65536 * 3, "\"ppo\"", "");
    let run = folder.join("hopper__ppo__s1");
    let mut runner = experiment(&grid, &results, &[])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("starting deploy/rlhps experiment");
    let started = Instant::now();
    wait_for(
        "the run to pass a few updates and its runner to record its time",
        Duration::from_secs(120),
        &mut runner,
        || {
            update_steps(&run).len() >= 20
                && attempts(&folder, "hopper__ppo__s1")
                    .first()
                    .and_then(|a| a["secs"].as_f64())
                    .is_some_and(|s| s > 0.0)
        },
    );

    // A second runner on the same grid is refused, naming the first; --status shows the holder.
    let out = experiment(&grid, &results, &[]).output().unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(1), "{log}");
    let pid = runner.id();
    assert!(
        log.contains(&format!("runner pid {pid} already runs this grid")),
        "{log}"
    );
    let st = common::output(common::experiment(&grid, &["--status"]));
    assert!(
        text(&st).contains(&format!("runner: pid {pid} holds the grid")),
        "{}",
        text(&st)
    );
    assert_eq!(attempts(&folder, "hopper__ppo__s1").len(), 1);

    // SIGKILL: the runner says nothing; its child is told to stop (parent-death signal).
    signal(pid as i32, libc::SIGKILL);
    let _ = runner.wait();
    let killed_after = started.elapsed().as_secs_f64();
    let t = Instant::now();
    while Command::new("pgrep")
        .args(["-f", "--", &format!("--run {}", run.display())])
        .output()
        .is_ok_and(|o| o.status.success())
    {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "the agent outlived its runner"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let a = attempts(&folder, "hopper__ppo__s1");
    assert_eq!(a[0]["outcome"], "running", "nobody closed it yet: {a:?}");
    assert!(!run.join("agent-done.json").exists());

    let out = experiment(&grid, &results, &[]).output().unwrap();
    let log = text(&out);
    assert!(out.status.success(), "{log}");
    let a = attempts(&folder, "hopper__ppo__s1");
    let outcomes: Vec<&str> = a.iter().filter_map(|x| x["outcome"].as_str()).collect();
    assert_eq!(outcomes, ["stopped", "done"], "{a:?}");
    let first = a[0]["secs"].as_f64().unwrap();
    let second = a[1]["secs"].as_f64().unwrap();
    // The dead attempt keeps the time it worked: at least what its runner last recorded (every
    // 5 s), at most the time until the kill plus the agent's stop.
    assert!(
        first >= (killed_after - 6.0).max(1.0) && first <= killed_after + 30.0,
        "first attempt {first} s, killed after {killed_after:.1} s"
    );
    let s: Value = serde_json::from_str(
        &std::fs::read_to_string(results.join("kill/hopper__ppo__s1.json")).unwrap(),
    )
    .unwrap();
    let wall = s["wall_secs"].as_f64().unwrap();
    assert!(
        (wall - (first + second)).abs() < 0.11,
        "wall {wall} != {first} + {second}"
    );
    assert_eq!(s["updates"], 192, "{s}");
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_run_held_by_another_process_leaves_the_grid_incomplete() {
    let root = test_dir("busy");
    let results = root.join("results");
    let folder = root.join("runs");
    let grid = grid_file(&root, "busy", 8192, "\"ppo\"", "");
    let run = folder.join("hopper__ppo__s1");
    std::fs::create_dir_all(&folder).unwrap();
    // Another process trains the grid's run folder, frozen after its first update.
    let mut agent = Command::new(bin_dir().join("rlhps-agent"))
        .args(["train", "--quiet", "--env", "hopper", "--run"])
        .arg(&run)
        .env(PAUSE_ENV, "1")
        .env("RAYON_NUM_THREADS", "1")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t = Instant::now();
    while proc_state(agent.id() as i32) != Some('T') {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "the agent never paused"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = experiment(&grid, &results, &[]).output().unwrap();
    let log = text(&out);
    assert_eq!(out.status.code(), Some(3), "{log}");
    assert!(log.contains("left to the other process"), "{log}");
    // SIGTERM then SIGCONT: the frozen agent stops with its own status, 75, not 0.
    signal(agent.id() as i32, libc::SIGTERM);
    signal(agent.id() as i32, libc::SIGCONT);
    let st = agent.wait().unwrap();
    assert_eq!(
        st.code(),
        Some(75),
        "the agent stopped by a signal exits 75"
    );
    assert!(!run.join("agent-done.json").exists());
    let _ = std::fs::remove_dir_all(&root);
}

#[test]
fn a_bad_config_key_or_steps_below_one_rollout_are_refused_at_load() {
    let root = test_dir("bad-config");
    let results = root.join("results");
    for (name, steps, extra, want) in [
        (
            "typo",
            8192,
            "agent.ppo.learnin_rate = 0.001\n",
            "learnin_rate",
        ),
        ("short", 512, "", "agent.total_timesteps"),
        (
            "range",
            8192,
            "labeler.initial_fraction = 1.5\n",
            "initial_fraction",
        ),
    ] {
        let grid = grid_file(&root, name, steps, "\"ppo\", \"rlhps-24\"", extra);
        let out = experiment(&grid, &results, &[]).output().unwrap();
        let log = text(&out);
        assert_eq!(out.status.code(), Some(1), "{name}: {log}");
        assert!(log.contains(want), "{name}: {log}");
        assert!(log.contains("[config]"), "{name}: {log}");
        assert!(
            !root.join("runs").exists(),
            "{name}: the grid wrote its folder before refusing: {log}"
        );
    }
    let _ = std::fs::remove_dir_all(&root);
}

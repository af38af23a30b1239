//! What the experiment crate's integration tests (`grid.rs`, `interrupt.rs`, `slurm.rs`) share:
//! the repository and the release binaries, a folder per test, `deploy/rlhps` commands, and
//! reading a grid's attempts and a run's updates. Each test binary uses part of it.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// The release binaries beside rlhps-experiment (`deploy/rlhps test` builds them all first).
pub fn bin_dir() -> PathBuf {
    let dir = Path::new(env!("CARGO_BIN_EXE_rlhps-experiment"))
        .parent()
        .expect("the binary's folder")
        .to_path_buf();
    for b in ["rlhps-agent", "rlhps-labeler", "rlhps-predictor"] {
        assert!(
            dir.join(b).is_file(),
            "{} is missing: build the binaries first (`cargo build --release --workspace --bins`, as `deploy/rlhps test` does)",
            dir.join(b).display()
        );
    }
    dir
}

/// A fresh, empty folder for test `name` of this process.
pub fn test_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rlhps-exp-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("creating the test folder");
    d
}

/// `deploy/rlhps ARGS` with the test's binaries, no stdin.
pub fn deploy(args: &[&str]) -> Command {
    let mut c = Command::new(repo().join("deploy/rlhps"));
    c.args(args)
        .env("RLHPS_BIN_DIR", bin_dir())
        .stdin(Stdio::null());
    c
}

/// `deploy/rlhps experiment GRID ARGS`.
pub fn experiment(grid: &Path, args: &[&str]) -> Command {
    let mut c = deploy(&["experiment"]);
    c.arg(grid).args(args);
    c
}

/// Runs `c` to its end.
pub fn output(mut c: Command) -> Output {
    c.output().expect("running deploy/rlhps")
}

/// stdout then stderr.
pub fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

/// A grid file in `root` for its folder `root/runs`: Hopper, one seed, the smoke grid's small
/// rollouts (1024 steps an update), `steps` a run.
pub fn grid_file(root: &Path, name: &str, steps: u64, conditions: &str, extra: &str) -> PathBuf {
    let p = root.join(format!("{name}.toml"));
    std::fs::write(
        &p,
        format!(
            "name = \"{name}\"\nfolder = \"{}\"\nsteps = {steps}\nrobots = [\"hopper\"]\nconditions = [{conditions}]\nseeds = [1]\nstall_minutes = 5\n\
             [config]\nagent.checkpoint_every = 1\nagent.segment_len = 25\nagent.segments_per_rollout = 6\n\
             agent.ppo.num_steps = 1024\nagent.ppo.num_minibatches = 16\nagent.ppo.update_epochs = 2\n\
             labeler.initial_fraction = 0.25\nlabeler.resend_after_ms = 300\npredictor.min_labels = 8\npredictor.epochs_per_round = 2\n{extra}",
            root.join("runs").display()
        ),
    )
    .expect("writing the grid file");
    p
}

/// The attempts of run `run` of the grid in `folder` (`.experiment/<run>.json`).
pub fn attempts(folder: &Path, run: &str) -> Vec<Value> {
    let p = folder.join(".experiment").join(format!("{run}.json"));
    let t = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    let v: Value = serde_json::from_str(&t).expect("attempts json");
    v["attempts"].as_array().cloned().unwrap_or_default()
}

/// The steps of the PPO updates in a run's `metrics.csv` (one `charts/learning_rate` row each).
pub fn update_steps(run: &Path) -> Vec<u64> {
    let t = std::fs::read_to_string(run.join("metrics.csv")).unwrap_or_default();
    t.lines()
        .filter(|l| l.contains(",charts/learning_rate,"))
        .filter_map(|l| l.split(',').next()?.parse().ok())
        .collect()
}

/// Waits until `ok`, at most `timeout`; panics if `child` (the runner) exits first.
pub fn wait_for(what: &str, timeout: Duration, child: &mut Child, mut ok: impl FnMut() -> bool) {
    let t = Instant::now();
    while !ok() {
        if let Ok(Some(st)) = child.try_wait() {
            panic!("the runner exited ({st}) before {what}");
        }
        assert!(t.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The process state letter of `pid` (`T` stopped, `Z` zombie), None when it is gone.
pub fn proc_state(pid: i32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit_once(") ")?.1.chars().next()
}

/// A grid `bad` in `root` (runs in `root/runs`) of two runs, `steps` each: task 0,
/// `hopper__rlhp-16__s1`, whose run folder holds a broken config that `deploy/rlhps run`
/// refuses, so it fails at once with a reason naming the config; task 1, `hopper__ppo__s1`.
pub fn broken_and_ppo_grid(root: &Path, steps: u64) -> PathBuf {
    let grid = grid_file(root, "bad", steps, "\"rlhp-16\", \"ppo\"", "");
    let broken = root.join("runs/hopper__rlhp-16__s1");
    std::fs::create_dir_all(&broken).expect("creating the broken run's folder");
    std::fs::write(broken.join("config.toml"), "this is = not [valid")
        .expect("writing the broken config");
    grid
}

//! A run of the real binaries started with `deploy/rlhps run --detach` for one test, in its own
//! folder and so its own iceoryx2 domain, stopped when dropped; helpers to wait on and inspect it.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use serde_json::Value;

use crate::util::{bin, read_metrics, test_dir};

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A run started with `deploy/rlhps run --detach`, stopped when dropped.
pub struct Run {
    /// The run folder.
    pub dir: PathBuf,
}

impl Run {
    /// A short Hopper run with labeler `kind` and a budget of `labels`.
    pub fn start(name: &str, kind: &str, labels: u64) -> Run {
        Self::start_with(name, &Self::config(kind, labels, 2_000_000, 0.02))
    }

    /// The test config: Hopper, small PPO rollouts, `steps` in all, labeler `kind` with a
    /// budget of `labels`, `initial` of it up front.
    pub fn config(kind: &str, labels: u64, steps: u64, initial: f64) -> String {
        format!(
            "env = \"hopper\"\nseed = 11\n[agent]\ntotal_timesteps = {steps}\ncheckpoint_every = 1\nsegment_len = 25\nsegments_per_rollout = 6\n\
             [agent.ppo]\nnum_steps = 1024\nnum_minibatches = 16\nupdate_epochs = 4\n\
             [labeler]\nkind = \"{kind}\"\ntotal_labels = {labels}\ninitial_fraction = {initial}\nresend_after_ms = 300\n\
             [predictor]\nmin_labels = 8\nepochs_per_round = 2\n"
        )
    }

    /// A run of the config text `config`.
    pub fn start_with(name: &str, config_text: &str) -> Run {
        let root = test_dir(name);
        let config = root.join("test.toml");
        std::fs::write(&config, config_text).unwrap();
        let dir = root.join("run");
        let bin_dir = bin("rlhps-agent").parent().unwrap().to_path_buf();
        let out = Command::new(repo().join("deploy/rlhps"))
            .args([
                "run",
                "--run",
                dir.to_str().unwrap(),
                "--config",
                config.to_str().unwrap(),
                "--detach",
            ])
            .env("RLHPS_BIN_DIR", &bin_dir)
            .output()
            .expect("running deploy/rlhps run");
        assert!(
            out.status.success(),
            "deploy/rlhps run failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        Run { dir }
    }

    /// Runs `deploy/rlhps ARGS` with the test binaries.
    pub fn deploy(&self, args: &[&str]) -> std::process::Output {
        Command::new(repo().join("deploy/rlhps"))
            .args(args)
            .env("RLHPS_BIN_DIR", bin("rlhps-agent").parent().unwrap())
            .output()
            .expect("running deploy/rlhps")
    }

    /// `deploy/rlhps swap-labeler` of this run to `kind`; panics with its error if it fails.
    pub fn swap_labeler(&self, kind: &str) {
        let out = self.deploy(&["swap-labeler", self.dir.to_str().unwrap(), "--kind", kind]);
        assert!(
            out.status.success(),
            "swap-labeler --kind {kind}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }

    /// The pid file of process `name`.
    pub fn pid(&self, name: &str) -> Option<u32> {
        std::fs::read_to_string(self.dir.join("pids").join(format!("{name}.pid")))
            .ok()?
            .trim()
            .parse()
            .ok()
    }

    /// A JSON status file of the run.
    pub fn status(&self, file: &str) -> Value {
        std::fs::read_to_string(self.dir.join(file))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or(Value::Null)
    }

    /// A number from predictor-status.json.
    pub fn predictor(&self, key: &str) -> u64 {
        self.status("predictor-status.json")[key]
            .as_u64()
            .unwrap_or(0)
    }

    /// A number from labeler-status.json.
    pub fn labeler(&self, key: &str) -> u64 {
        self.status("labeler-status.json")[key]
            .as_u64()
            .unwrap_or(0)
    }

    /// `rlhps-predictor status` of the run.
    pub fn db_counts(&self) -> Value {
        let out = Command::new(bin("rlhps-predictor"))
            .args(["status", "--run", self.dir.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    }

    /// Highest value of `key` in the agent's metrics.
    pub fn agent_metric(&self, key: &str) -> f64 {
        let path = self.dir.join("metrics.csv");
        if !path.exists() {
            return f64::NAN;
        }
        read_metrics(&path)
            .iter()
            .filter(|r| r.key == key)
            .map(|r| r.value)
            .fold(f64::NAN, f64::max)
    }

    /// The steps of the agent's PPO updates (one `charts/learning_rate` row each in
    /// `metrics.csv`; none before the first).
    pub fn update_steps(&self) -> Vec<u64> {
        std::fs::read_to_string(self.dir.join("metrics.csv"))
            .unwrap_or_default()
            .lines()
            .filter(|l| l.contains(",charts/learning_rate,"))
            .filter_map(|l| l.split(',').next()?.parse().ok())
            .collect()
    }

    /// The log of process `name` (`logs/<name>.log`; empty before it exists).
    pub fn log(&self, name: &str) -> String {
        std::fs::read_to_string(self.dir.join("logs").join(format!("{name}.log")))
            .unwrap_or_default()
    }

    /// Waits until `cond` holds, at most `secs`; panics with the logs' tails.
    pub fn wait(&self, what: &str, secs: u64, mut cond: impl FnMut(&Run) -> bool) {
        let start = Instant::now();
        while !cond(self) {
            if start.elapsed() > Duration::from_secs(secs) {
                let log = |n: &str| self.log(n);
                let tail = |s: String| {
                    s.lines()
                        .rev()
                        .take(15)
                        .collect::<Vec<_>>()
                        .into_iter()
                        .rev()
                        .collect::<Vec<_>>()
                        .join("\n")
                };
                panic!(
                    "timed out after {secs} s waiting for {what}\nsupervisor:\n{}\npredictor:\n{}\nlabeler:\n{}\nagent:\n{}",
                    tail(log("supervisor")),
                    tail(log("predictor")),
                    tail(log("labeler")),
                    tail(log("agent"))
                );
            }
            std::thread::sleep(Duration::from_millis(100));
        }
    }

    /// kill -9 of process `name`; its old pid.
    pub fn kill9(&self, name: &str) -> u32 {
        let pid = self
            .pid(name)
            .unwrap_or_else(|| panic!("{name} has no pid file"));
        assert!(
            Command::new("kill")
                .args(["-KILL", &pid.to_string()])
                .status()
                .unwrap()
                .success()
        );
        pid
    }

    /// Waits for a new process `name` after `old`.
    pub fn wait_restarted(&self, name: &str, old: u32) {
        self.wait(&format!("a new {name}"), 60, |r| {
            r.pid(name).is_some_and(|p| p != old && alive(p))
        });
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        let _ = self.deploy(&["stop", self.dir.to_str().unwrap_or("")]);
    }
}

/// Whether `pid` is a live (not zombie) process.
pub fn alive(pid: u32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .map(|s| {
            s.rsplit(") ")
                .next()
                .is_some_and(|rest| !rest.starts_with('Z'))
        })
        .unwrap_or(false)
}

/// Labels as a store keeps them: `(z, kind)` by label id (the u64 as its i64 bit pattern).
pub type Labels = std::collections::BTreeMap<i64, (f64, String)>;

/// Rows `(label_id, z, kind)` of `sql` in the SQLite file `path`, each id once (a second row
/// of an id panics). Errs while the file cannot be read (not there yet, busy).
fn read_labels(path: &Path, sql: &str) -> rusqlite::Result<Labels> {
    let conn =
        rusqlite::Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_WRITE)?;
    conn.busy_timeout(Duration::from_secs(5))?;
    let mut stmt = conn.prepare(sql)?;
    let rows = stmt.query_map([], |r| {
        Ok((
            r.get::<_, i64>(0)?,
            r.get::<_, f64>(1)?,
            r.get::<_, String>(2)?,
        ))
    })?;
    let mut out = Labels::new();
    for row in rows {
        let (id, z, kind) = row?;
        if let Some(old) = out.insert(id, (z, kind.clone())) {
            panic!(
                "label {id} twice in {}: {old:?} and {:?}",
                path.display(),
                (z, kind)
            );
        }
    }
    Ok(out)
}

/// Every label in the predictor's database of run folder `dir`.
pub fn db_labels(dir: &Path) -> rusqlite::Result<Labels> {
    read_labels(
        &dir.join("preferences.sqlite"),
        "SELECT label_id, z, labeler_kind FROM preferences",
    )
}

/// Every label the labelers of run folder `dir` made (their outbox's `made`).
pub fn made_labels(dir: &Path) -> rusqlite::Result<Labels> {
    read_labels(
        &dir.join("labeler-outbox.sqlite"),
        "SELECT label_id, z, kind FROM made",
    )
}

/// Label ids in the outbox of run folder `dir` not yet acknowledged by the predictor.
pub fn pending_ids(dir: &Path) -> rusqlite::Result<std::collections::BTreeSet<i64>> {
    let conn = rusqlite::Connection::open(dir.join("labeler-outbox.sqlite"))?;
    conn.busy_timeout(Duration::from_secs(5))?;
    let mut stmt = conn.prepare("SELECT label_id FROM pending")?;
    let ids = stmt.query_map([], |r| r.get(0))?;
    ids.collect()
}

/// What of `want` is not in `have` with the same z and kind (empty: all of it is).
pub fn missing(want: &Labels, have: &Labels) -> Vec<String> {
    want.iter()
        .filter_map(|(id, w)| match have.get(id) {
            Some(h) if h == w => None,
            Some(h) => Some(format!("label {id}: {w:?} became {h:?}")),
            None => Some(format!("label {id} {w:?} missing")),
        })
        .collect()
}

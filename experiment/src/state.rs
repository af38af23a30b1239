//! The grid's own bookkeeping, beside the run folders in `<folder>/.experiment/`:
//!
//! - `<run>.json`: every attempt at the run (commit, start, seconds, outcome, reason);
//! - `<run>.lock`: held (flock) by the runner working on the run, so two runners never share one;
//! - `<run>.log`: what `deploy/rlhps run` / `rlhps-agent train` printed, appended per attempt;
//! - `runner.lock`: held (flock) by the one runner of the grid (`run`), its pid written in it;
//! - `runner.json`: the pid and `--jobs` of the runner that last started (for the ETA);
//! - `slurm.json`: the Slurm job arrays submitted for the grid (`--slurm`), which run each task
//!   ran; `slurm/` holds each submission's batch script, frozen grid file and task outputs.

use std::collections::BTreeMap;
use std::fs::File;
use std::path::{Path, PathBuf};

use anyhow::Context;
use serde::{Deserialize, Serialize};

/// How an attempt ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// Still running (its runner alive: a later runner closes it as `stopped` when its runner
    /// died without a word).
    Running,
    /// The agent did every update of its budget.
    Done,
    /// Stopped before its budget (Ctrl-C / SIGTERM, or its runner died); a later runner resumes
    /// it. (`interrupted` in files from before.)
    #[serde(alias = "interrupted")]
    Stopped,
    /// Failed: exited without finishing, or made no progress for too long.
    Failed,
}

/// One attempt at a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attempt {
    /// `git rev-parse HEAD` of the repository when the runner started (`-dirty` if modified).
    pub commit: Option<String>,
    /// Unix seconds at the start.
    pub started: u64,
    /// Seconds it ran (0 while running).
    pub secs: f64,
    /// How it ended.
    pub outcome: Outcome,
    /// Why it failed: the exit status and the tail of the logs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// The Slurm array task that made the attempt (`<array job id>_<task id>`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub slurm: Option<String>,
}

/// Every attempt at one run.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Attempts {
    /// Oldest first.
    pub attempts: Vec<Attempt>,
}

impl Attempts {
    /// Seconds of real work over every attempt: those that ended, and what a running one's
    /// runner recorded so far (it writes its attempt's seconds every few seconds).
    pub fn work_secs(&self) -> f64 {
        self.attempts.iter().map(|a| a.secs).sum()
    }

    /// Closes the attempts left `running` by a runner that died (call it holding the run's lock,
    /// so no live runner has one open): each becomes `done` when the run is complete now, else
    /// `stopped`; its seconds are the most it is known to have worked (what its runner last
    /// recorded, or until `last_activity`, the run folder's last write, whichever is more).
    /// Returns how many it closed.
    pub fn close_dead(&mut self, complete: bool, last_activity: Option<u64>) -> usize {
        let n = self.attempts.len();
        let mut closed = 0;
        for (i, a) in self.attempts.iter_mut().enumerate() {
            if a.outcome != Outcome::Running {
                continue;
            }
            let until_activity = last_activity
                .filter(|t| *t >= a.started)
                .map_or(0.0, |t| (t - a.started) as f64);
            a.secs = a.secs.max(until_activity);
            // Only the latest attempt can have finished the run.
            a.outcome = if complete && i + 1 == n {
                Outcome::Done
            } else {
                Outcome::Stopped
            };
            a.reason = Some("its runner died without closing it (closed by a later runner)".into());
            closed += 1;
        }
        closed
    }

    /// The commit of the latest attempt that knew it.
    pub fn last_commit(&self) -> Option<String> {
        self.attempts.iter().rev().find_map(|a| a.commit.clone())
    }

    /// The latest attempt.
    pub fn last(&self) -> Option<&Attempt> {
        self.attempts.last()
    }
}

/// One Slurm job array submitted for the grid (`--slurm`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SlurmJob {
    /// The array's job id (`sbatch --parsable`).
    pub id: String,
    /// Unix seconds at submission.
    pub submitted: u64,
    /// `--partition`, when given.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub partition: Option<String>,
    /// Array task id -> run name (the task id is the run's index in the grid).
    pub tasks: BTreeMap<usize, String>,
}

impl SlurmJob {
    /// The array task of `run` in this job (`<id>_<task>`), if it has one.
    pub fn task_of(&self, run: &str) -> Option<String> {
        self.tasks
            .iter()
            .find(|(_, r)| r.as_str() == run)
            .map(|(t, _)| format!("{}_{t}", self.id))
    }
}

/// Every Slurm job array submitted for the grid, oldest first.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct SlurmJobs {
    /// Oldest first.
    pub jobs: Vec<SlurmJob>,
}

impl SlurmJobs {
    /// The newest job that had a task for `run`, and that task's id (`<id>_<task>`).
    pub fn latest_for(&self, run: &str) -> Option<(&SlurmJob, String)> {
        self.jobs
            .iter()
            .rev()
            .find_map(|j| j.task_of(run).map(|t| (j, t)))
    }
}

/// The `.experiment/` folder of a grid.
#[derive(Debug, Clone)]
pub struct StateDir {
    dir: PathBuf,
}

impl StateDir {
    /// The state folder `dir` (created on first write).
    pub fn new(dir: PathBuf) -> StateDir {
        StateDir { dir }
    }

    /// The state folder that belongs to a run folder: `<run>/../.experiment`.
    pub fn of_run(run: &Path) -> Option<StateDir> {
        Some(StateDir::new(run.parent()?.join(".experiment")))
    }

    fn path(&self, run: &str, ext: &str) -> PathBuf {
        self.dir.join(format!("{run}.{ext}"))
    }

    /// The runner's log of a run.
    pub fn log_path(&self, run: &str) -> PathBuf {
        self.path(run, "log")
    }

    /// The attempts at a run (none recorded: empty).
    pub fn attempts(&self, run: &str) -> Attempts {
        std::fs::read_to_string(self.path(run, "json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default()
    }

    /// Writes the attempts at a run (atomically: temp file, then rename).
    pub fn save_attempts(&self, run: &str, a: &Attempts) -> anyhow::Result<()> {
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("creating {}", self.dir.display()))?;
        let p = self.path(run, "json");
        let tmp = self.path(run, "json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(a)? + "\n")
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &p).with_context(|| format!("writing {}", p.display()))?;
        Ok(())
    }

    /// Takes the run's lock; None when another runner holds it.
    pub fn try_lock(&self, run: &str) -> anyhow::Result<Option<File>> {
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("creating {}", self.dir.display()))?;
        let p = self.path(run, "lock");
        let f = File::options()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&p)
            .with_context(|| format!("opening {}", p.display()))?;
        match f.try_lock() {
            Ok(()) => Ok(Some(f)),
            Err(std::fs::TryLockError::WouldBlock) => Ok(None),
            Err(std::fs::TryLockError::Error(e)) => {
                Err(e).with_context(|| format!("locking {}", p.display()))
            }
        }
    }

    /// Some runner holds the run's lock now.
    pub fn locked(&self, run: &str) -> bool {
        let p = self.path(run, "lock");
        let Ok(f) = File::options().write(true).open(&p) else {
            return false;
        };
        match f.try_lock() {
            Ok(()) => false,
            Err(std::fs::TryLockError::WouldBlock) => true,
            Err(std::fs::TryLockError::Error(_)) => false,
        }
    }

    /// The folder of Slurm submissions (batch scripts, frozen grid files, task outputs).
    pub fn slurm_dir(&self) -> PathBuf {
        self.dir.join("slurm")
    }

    /// The Slurm jobs submitted for the grid (none recorded: empty).
    pub fn slurm_jobs(&self) -> SlurmJobs {
        std::fs::read_to_string(self.dir.join("slurm.json"))
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default()
    }

    /// Writes the Slurm jobs of the grid (atomically).
    pub fn save_slurm_jobs(&self, jobs: &SlurmJobs) -> anyhow::Result<()> {
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("creating {}", self.dir.display()))?;
        let p = self.dir.join("slurm.json");
        let tmp = self.dir.join("slurm.json.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(jobs)? + "\n")
            .with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, &p).with_context(|| format!("writing {}", p.display()))?;
        Ok(())
    }

    /// Takes the grid's runner lock (`runner.lock`, flock, the holder's pid written in it): one
    /// runner per grid folder. Err names the live holder.
    pub fn lock_grid(&self) -> anyhow::Result<File> {
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("creating {}", self.dir.display()))?;
        let p = self.dir.join("runner.lock");
        let mut f = File::options()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true)
            .open(&p)
            .with_context(|| format!("opening {}", p.display()))?;
        match f.try_lock() {
            Ok(()) => {
                use std::io::{Seek, Write};
                f.set_len(0)?;
                f.rewind()?;
                writeln!(f, "{}", std::process::id())?;
                Ok(f)
            }
            Err(std::fs::TryLockError::WouldBlock) => {
                let holder = self
                    .grid_holder()
                    .map_or("another process".to_string(), |p| format!("runner pid {p}"));
                anyhow::bail!(
                    "{holder} already runs this grid ({}): wait for it, stop it (kill -INT of that pid; it checkpoints and the same command carries on), or see it with --status",
                    p.display()
                )
            }
            Err(std::fs::TryLockError::Error(e)) => {
                Err(e).with_context(|| format!("locking {}", p.display()))
            }
        }
    }

    /// The pid of the live runner holding the grid's lock, if one holds it.
    pub fn grid_holder(&self) -> Option<u32> {
        let p = self.dir.join("runner.lock");
        let f = File::options().write(true).open(&p).ok()?;
        match f.try_lock() {
            Ok(()) => None,
            Err(std::fs::TryLockError::WouldBlock) => std::fs::read_to_string(&p)
                .ok()
                .and_then(|t| t.trim().parse().ok()),
            Err(std::fs::TryLockError::Error(_)) => None,
        }
    }

    /// Records the runner that works on the grid now.
    pub fn save_runner(&self, jobs: usize) -> anyhow::Result<()> {
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("creating {}", self.dir.display()))?;
        let p = self.dir.join("runner.json");
        let v = serde_json::json!({ "pid": std::process::id(), "jobs": jobs });
        std::fs::write(&p, v.to_string()).with_context(|| format!("writing {}", p.display()))?;
        Ok(())
    }

    /// `--jobs` of a live runner of this grid, if one is alive.
    pub fn live_runner_jobs(&self) -> Option<usize> {
        let t = std::fs::read_to_string(self.dir.join("runner.json")).ok()?;
        let v: serde_json::Value = serde_json::from_str(&t).ok()?;
        let pid = u32::try_from(v.get("pid")?.as_u64()?).ok()?;
        if !crate::progress::alive(pid) {
            return None;
        }
        usize::try_from(v.get("jobs")?.as_u64()?).ok()
    }
}

/// Unix seconds now.
pub fn now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_lock_is_exclusive_and_released_on_drop() {
        let dir = std::env::temp_dir().join(format!("rlhps-exp-state-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let s = StateDir::new(dir.clone());
        assert!(!s.locked("a"));
        let held = s.try_lock("a").unwrap();
        assert!(held.is_some());
        assert!(s.locked("a"));
        assert!(s.try_lock("a").unwrap().is_none());
        drop(held);
        assert!(!s.locked("a"));
        let mut a = Attempts::default();
        a.attempts.push(Attempt {
            commit: Some("abc".into()),
            started: 1,
            secs: 2.5,
            outcome: Outcome::Stopped,
            reason: None,
            slurm: Some("12_0".into()),
        });
        a.attempts.push(Attempt {
            commit: None,
            started: 9,
            secs: 0.0,
            outcome: Outcome::Running,
            reason: None,
            slurm: None,
        });
        s.save_attempts("a", &a).unwrap();
        assert_eq!(s.attempts("a"), a);
        assert_eq!(a.work_secs(), 2.5);
        assert_eq!(a.last_commit().as_deref(), Some("abc"));
        // Attempts written before the Slurm field existed still read.
        std::fs::write(
            dir.join("b.json"),
            r#"{"attempts":[{"commit":null,"started":1,"secs":1.0,"outcome":"done"}]}"#,
        )
        .unwrap();
        assert_eq!(s.attempts("b").attempts[0].slurm, None);
        let mut jobs = SlurmJobs::default();
        jobs.jobs.push(SlurmJob {
            id: "7".into(),
            submitted: 1,
            partition: None,
            tasks: [(0, "a".to_string()), (3, "b".to_string())].into(),
        });
        jobs.jobs.push(SlurmJob {
            id: "9".into(),
            submitted: 2,
            partition: Some("debug".into()),
            tasks: [(3, "b".to_string())].into(),
        });
        s.save_slurm_jobs(&jobs).unwrap();
        assert_eq!(s.slurm_jobs(), jobs);
        assert_eq!(jobs.latest_for("a").map(|(_, t)| t), Some("7_0".into()));
        assert_eq!(jobs.latest_for("b").map(|(_, t)| t), Some("9_3".into()));
        assert!(jobs.latest_for("c").is_none());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn dead_attempts_close_with_the_time_they_worked() {
        let at = |started, secs, outcome| Attempt {
            commit: None,
            started,
            secs,
            outcome,
            reason: None,
            slurm: None,
        };
        let mut a = Attempts {
            attempts: vec![
                at(100, 5.0, Outcome::Stopped),
                at(200, 10.0, Outcome::Running),
                at(300, 2.0, Outcome::Running),
            ],
        };
        // Last written to at 340: the latest attempt worked 40 s (more than its last heartbeat).
        assert_eq!(a.close_dead(false, Some(340)), 2);
        let o: Vec<Outcome> = a.attempts.iter().map(|x| x.outcome).collect();
        assert_eq!(o, [Outcome::Stopped, Outcome::Stopped, Outcome::Stopped]);
        assert_eq!(a.attempts[0].secs, 5.0, "an ended attempt is left alone");
        assert_eq!(a.attempts[0].reason, None);
        assert_eq!(a.attempts[1].secs, 140.0);
        assert_eq!(a.attempts[2].secs, 40.0);
        assert!(
            a.attempts[2]
                .reason
                .as_deref()
                .unwrap()
                .contains("runner died")
        );
        assert_eq!(a.work_secs(), 185.0);
        assert_eq!(a.close_dead(false, Some(999)), 0, "nothing left open");
        // The run is complete: its latest open attempt finished it; no activity known: the
        // heartbeat's seconds stand.
        let mut b = Attempts {
            attempts: vec![at(10, 3.0, Outcome::Running), at(20, 7.0, Outcome::Running)],
        };
        assert_eq!(b.close_dead(true, None), 2);
        assert_eq!(b.attempts[0].outcome, Outcome::Stopped);
        assert_eq!(b.attempts[1].outcome, Outcome::Done);
        assert_eq!(b.work_secs(), 10.0);
        // Files from before name a stop "interrupted".
        let old: Attempt = serde_json::from_str(
            r#"{"commit":null,"started":1,"secs":1.0,"outcome":"interrupted"}"#,
        )
        .unwrap();
        assert_eq!(old.outcome, Outcome::Stopped);
    }

    #[test]
    fn one_runner_holds_a_grid() {
        let dir = std::env::temp_dir().join(format!("rlhps-exp-gridlock-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let s = StateDir::new(dir.clone());
        assert_eq!(s.grid_holder(), None);
        let held = s.lock_grid().unwrap();
        assert_eq!(s.grid_holder(), Some(std::process::id()));
        let e = s.lock_grid().unwrap_err().to_string();
        assert!(
            e.contains(&format!(
                "runner pid {} already runs this grid",
                std::process::id()
            )),
            "{e}"
        );
        drop(held);
        assert_eq!(s.grid_holder(), None);
        assert!(s.lock_grid().is_ok());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

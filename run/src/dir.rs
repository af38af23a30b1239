//! The files a run folder holds, by name, and the agent's completion record.
//!
//! A run is complete when its agent says so: after its last PPO update and the checkpoint that
//! follows it, `rlhps-agent train` writes [`AGENT_DONE`] (an [`AgentDone`]), atomically. Nothing
//! else (steps in `metrics.csv`, an exit status, a summary) makes a run complete: a learned-reward
//! run takes rollouts that are not updates (before its first reward weights), so its step count
//! reaches the budget before its last updates are done.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The run config (`config.toml`).
pub const CONFIG: &str = "config.toml";
/// The agent's checkpoint (policy, value, normalisers, optimiser).
pub const CHECKPOINT: &str = "checkpoint.safetensors";
/// The agent's metrics (`global_step,wall_time,key,value` rows).
pub const METRICS: &str = "metrics.csv";
/// The agent's completion record ([`AgentDone`]).
pub const AGENT_DONE: &str = "agent-done.json";

/// The agent's per-step view of the learned reward beside the true one (learned runs).
pub const INSTANT_REWARDS: &str = "instant-rewards.json";
/// The labeler's status (`rlhps-labeler` writes it every 200 ms; [`crate::status::LabelerStatus`]).
pub const LABELER_STATUS: &str = "labeler-status.json";
/// Every label the labelers made and every label not yet acknowledged (SQLite).
pub const LABELER_OUTBOX: &str = "labeler-outbox.sqlite";
/// The labeler kind the supervisor starts (one word; `swap-labeler` rewrites it).
pub const LABELER_KIND: &str = "labeler.kind";
/// Options of the kind given to `swap-labeler` (one argument a line).
pub const LABELER_ARGS: &str = "labeler.args";
/// Present while a labeler swap waits for the supervisor.
pub const SWAP_REQUESTED: &str = "swap-requested";
/// Present while an agent restart waits for the supervisor.
pub const AGENT_RESTART_REQUESTED: &str = "agent-restart-requested";
/// The predictor's status ([`crate::status::PredictorStatus`]).
pub const PREDICTOR_STATUS: &str = "predictor-status.json";
/// The preference database (SQLite), the predictor's.
pub const PREFERENCES_DB: &str = "preferences.sqlite";
/// The latest reward-model ensemble (safetensors), the predictor's.
pub const REWARD_WEIGHTS: &str = "reward_ensemble.safetensors";
/// The agent's pacing to its person ([`AgentPace`]).
pub const AGENT_PACE: &str = "agent-pace.json";
/// The folder of each process's pid file (`<process>.pid`).
pub const PIDS: &str = "pids";
/// The folder of each process's log (`<process>.log`).
pub const LOGS: &str = "logs";

/// A run folder: every file it holds by one name, and the records in them. The free functions
/// of this module take the folder's path; this type is the same knowledge with the path kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunDir(PathBuf);

impl RunDir {
    /// The run folder at `path` (nothing is read or created).
    pub fn new(path: impl Into<PathBuf>) -> Self {
        Self(path.into())
    }
    /// The folder itself.
    pub fn path(&self) -> &Path {
        &self.0
    }
    /// `file` in the folder (one of this module's names).
    pub fn file(&self, file: &str) -> PathBuf {
        self.0.join(file)
    }
    /// The run config ([`CONFIG`]).
    pub fn config(&self) -> PathBuf {
        self.file(CONFIG)
    }
    /// The agent's checkpoint ([`CHECKPOINT`]).
    pub fn checkpoint(&self) -> PathBuf {
        self.file(CHECKPOINT)
    }
    /// The agent's metrics ([`METRICS`], read with [`crate::metrics`]).
    pub fn metrics(&self) -> PathBuf {
        self.file(METRICS)
    }
    /// The labeler's status file ([`LABELER_STATUS`]).
    pub fn labeler_status(&self) -> PathBuf {
        self.file(LABELER_STATUS)
    }
    /// The labeler's outbox ([`LABELER_OUTBOX`]).
    pub fn labeler_outbox(&self) -> PathBuf {
        self.file(LABELER_OUTBOX)
    }
    /// The predictor's status file ([`PREDICTOR_STATUS`]).
    pub fn predictor_status(&self) -> PathBuf {
        self.file(PREDICTOR_STATUS)
    }
    /// The preference database ([`PREFERENCES_DB`]).
    pub fn preferences_db(&self) -> PathBuf {
        self.file(PREFERENCES_DB)
    }
    /// The reward ensemble's file ([`REWARD_WEIGHTS`]).
    pub fn reward_weights(&self) -> PathBuf {
        self.file(REWARD_WEIGHTS)
    }
    /// The pid file of `process` (`pids/<process>.pid`).
    pub fn pid_file(&self, process: &str) -> PathBuf {
        self.0.join(PIDS).join(format!("{process}.pid"))
    }
    /// The log of `process` (`logs/<process>.log`).
    pub fn log(&self, process: &str) -> PathBuf {
        self.0.join(LOGS).join(format!("{process}.log"))
    }
    /// The pid `process` wrote (None: none, or not a number).
    pub fn pid_of(&self, process: &str) -> Option<u32> {
        std::fs::read_to_string(self.pid_file(process))
            .ok()?
            .trim()
            .parse()
            .ok()
    }
    /// The labeler kind the supervisor starts ([`LABELER_KIND`]; None: not prepared).
    pub fn labeler_kind(&self) -> Option<String> {
        let k = std::fs::read_to_string(self.file(LABELER_KIND)).ok()?;
        Some(k.trim().to_owned()).filter(|k| !k.is_empty())
    }
    /// Why the run stopped for good ([`FATAL`]; None: it did not).
    pub fn fatal(&self) -> Option<String> {
        Some(
            std::fs::read_to_string(self.file(FATAL))
                .ok()?
                .trim()
                .to_owned(),
        )
    }
    /// The labeler's status (None: no labeler reported yet, or unreadable).
    pub fn read_labeler_status(&self) -> Option<crate::status::LabelerStatus> {
        crate::status::read(&self.labeler_status())
    }
    /// The predictor's status (None: not yet, or unreadable).
    pub fn read_predictor_status(&self) -> Option<crate::status::PredictorStatus> {
        crate::status::read(&self.predictor_status())
    }
    /// The agent's pacing ([`read_agent_pace`]).
    pub fn read_agent_pace(&self) -> Option<AgentPace> {
        read_agent_pace(&self.0)
    }
    /// The agent's completion record ([`read_done`]).
    pub fn read_done(&self) -> Option<AgentDone> {
        read_done(&self.0)
    }
}

/// What the agent reads of [`LABELER_STATUS`] to pace itself (the labeler writes more).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct LabelerPace {
    /// Labels made in the run, every kind and labeler generation.
    pub labels_made: u64,
    /// A person answers now (kind human, or the estimator while its human base answers).
    #[serde(default)]
    pub person: bool,
    /// The labeler's pool has no pair left to ask (see `LabelerStatus::out_of_pairs`).
    #[serde(default)]
    pub out_of_pairs: bool,
}

/// Reads the labeler's status for pacing (None: no labeler has reported yet, or unreadable).
pub fn read_labeler_pace(run: &Path) -> Option<LabelerPace> {
    let text = std::fs::read_to_string(run.join(LABELER_STATUS)).ok()?;
    serde_json::from_str(&text).ok()
}

/// The agent's pacing, written to [`AGENT_PACE`] whenever it starts or stops waiting (and every
/// few seconds while it waits), for `deploy/rlhps status` and the person's page.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentPace {
    /// The agent takes no environment step until more labels arrive.
    pub waiting: bool,
    /// Labels made when last looked at.
    pub labels_made: u64,
    /// Labels the schedule has due by the end of the agent's next rollout.
    pub due: u64,
    /// The agent's step.
    pub step: u64,
    /// Seconds the agent waited for labels in this run, every attempt.
    pub waited_secs: f64,
    /// Times it started waiting.
    pub waits: u64,
}

/// Writes the agent's pacing (atomically).
pub fn write_agent_pace(run: &Path, pace: &AgentPace) -> std::io::Result<()> {
    let tmp = run.join(format!("{AGENT_PACE}.tmp"));
    std::fs::write(
        &tmp,
        serde_json::to_string_pretty(pace).map_err(std::io::Error::other)?,
    )?;
    std::fs::rename(&tmp, run.join(AGENT_PACE))
}

/// Reads the agent's pacing (None: never paced).
pub fn read_agent_pace(run: &Path) -> Option<AgentPace> {
    let text = std::fs::read_to_string(run.join(AGENT_PACE)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Why the run stopped for good: `<process>: <reason>`, written by the process that exits with
/// [`EXIT_CONFIG`] (the supervisor reads it, `deploy/rlhps` shows it; a new run start removes it).
pub const FATAL: &str = "fatal";

/// Exit status of a process stopped by a signal before it finished its work, its state saved so
/// that it resumes (`EX_TEMPFAIL`): never read as "finished". The agent, the supervisor and
/// `deploy/rlhps run` exit with it.
pub const EXIT_STOPPED: u8 = 75;

/// Exit status of a misconfigured process (`EX_CONFIG`): never restarted.
pub const EXIT_CONFIG: u8 = 78;

/// What the agent states when it has done every PPO update of its budget.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct AgentDone {
    /// PPO updates done (iterations).
    pub updates: u64,
    /// Updates the budget asks for (`total_timesteps / num_steps`).
    pub of: u64,
    /// Environment steps taken, rollouts without an update included.
    pub global_step: u64,
    /// `agent.total_timesteps` of the run when it finished.
    pub total_timesteps: u64,
    /// Unix seconds when it finished.
    pub finished_unix: u64,
}

impl AgentDone {
    /// Every update asked for is done.
    pub fn all_done(&self) -> bool {
        self.updates >= self.of
    }
}

/// The updates a budget asks for: `total_timesteps / num_steps` whole iterations (CleanRL's
/// floor), as the agent counts them.
pub fn updates_for(total_timesteps: u64, num_steps: u64) -> u64 {
    total_timesteps / num_steps.max(1)
}

/// The path of `file` in the run folder `run`.
pub fn path(run: &Path, file: &str) -> PathBuf {
    run.join(file)
}

/// Writes the run's fatal-error file ([`FATAL`]) for `process` (one line; atomically).
pub fn write_fatal(run: &Path, process: &str, reason: &str) -> std::io::Result<()> {
    let one_line = reason.split_whitespace().collect::<Vec<_>>().join(" ");
    let tmp = run.join(format!("{FATAL}.tmp"));
    std::fs::write(&tmp, format!("{process}: {one_line}\n"))?;
    std::fs::rename(&tmp, run.join(FATAL))
}

/// Reads the run's completion record (None: not finished, or unreadable).
pub fn read_done(run: &Path) -> Option<AgentDone> {
    let text = std::fs::read_to_string(run.join(AGENT_DONE)).ok()?;
    serde_json::from_str(&text).ok()
}

/// Writes the run's completion record through a temporary file and a rename.
pub fn write_done(run: &Path, done: &AgentDone) -> std::io::Result<()> {
    let p = run.join(AGENT_DONE);
    let tmp = run.join(format!("{AGENT_DONE}.tmp"));
    let text = serde_json::to_string_pretty(done).map_err(std::io::Error::other)? + "\n";
    std::fs::write(&tmp, text)?;
    std::fs::rename(&tmp, &p)
}

/// Removes a completion record that no longer holds (a run extended past it). Missing: fine.
pub fn clear_done(run: &Path) -> std::io::Result<()> {
    match std::fs::remove_file(run.join(AGENT_DONE)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
        _ => Ok(()),
    }
}

/// The run is complete for a budget of `updates` updates: its agent stated that it did at least
/// that many.
pub fn is_complete(run: &Path, updates: u64) -> bool {
    read_done(run).is_some_and(|d| d.all_done() && d.updates >= updates)
}

/// The SHA-256 of a run's own MJCF model (`[env_options] xml_file`), `sha256sum`'s format
/// (`<hex>  <absolute path>`), written when the run is prepared; every later start checks it.
pub const MODEL_CHECKSUM: &str = "env-model.sha256";

/// Why a run's model cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum ModelCheckError {
    /// The model file cannot be read.
    #[error(
        "cannot read env_options.xml_file {path}: {source} (give the path of an MJCF file of the robot)"
    )]
    Read {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The model changed since the run was prepared.
    #[error(
        "env_options.xml_file {path} changed since the run started (sha256 {recorded} in {MODEL_CHECKSUM}, now {now}): restore the file, or start a new run folder"
    )]
    Changed {
        /// The file.
        path: PathBuf,
        /// The recorded digest.
        recorded: String,
        /// The digest now.
        now: String,
    },
}

/// Checks `model` against the run's [`MODEL_CHECKSUM`], writing it first when the run has none.
/// Returns the digest.
pub fn check_model(run: &Path, model: &Path) -> Result<String, ModelCheckError> {
    let bytes = std::fs::read(model).map_err(|source| ModelCheckError::Read {
        path: model.to_path_buf(),
        source,
    })?;
    let now = crate::sha256::hex(&bytes);
    let record = run.join(MODEL_CHECKSUM);
    match std::fs::read_to_string(&record) {
        Ok(text) => {
            let recorded = text.split_whitespace().next().unwrap_or("").to_string();
            if recorded != now {
                return Err(ModelCheckError::Changed {
                    path: model.to_path_buf(),
                    recorded,
                    now,
                });
            }
        }
        Err(_) => {
            std::fs::write(&record, format!("{now}  {}\n", model.display())).map_err(|source| {
                ModelCheckError::Read {
                    path: record.clone(),
                    source,
                }
            })?;
        }
    }
    Ok(now)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_run_dir_names_every_file_and_reads_what_the_processes_wrote() {
        let p = std::env::temp_dir().join(format!("rlhps-run-rundir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(p.join(PIDS)).unwrap();
        let run = RunDir::new(&p);
        assert_eq!(run.config(), p.join("config.toml"));
        assert_eq!(run.pid_file("agent"), p.join("pids/agent.pid"));
        assert_eq!(run.log("labeler"), p.join("logs/labeler.log"));
        // Nothing written yet: every reader says so, none fails.
        assert_eq!(run.pid_of("agent"), None);
        assert_eq!(run.labeler_kind(), None);
        assert_eq!(run.fatal(), None);
        assert!(run.read_labeler_status().is_none() && run.read_predictor_status().is_none());
        std::fs::write(run.pid_file("agent"), "1234\n").unwrap();
        std::fs::write(run.pid_file("labeler"), "not a pid").unwrap();
        std::fs::write(run.file(LABELER_KIND), "scaled\n").unwrap();
        write_fatal(&p, "labeler", "unknown kind\n 'x'").unwrap();
        std::fs::write(
            run.labeler_status(),
            r#"{"pid": 9, "kind": "human", "labels_made": 2,
            "pending": 0, "pool": 4, "agent_step": 10, "rejected_segments": 0,
            "rejected_labels": 0, "url": "http://127.0.0.1:1/?token=t"}"#,
        )
        .unwrap();
        assert_eq!(run.pid_of("agent"), Some(1234));
        assert_eq!(run.pid_of("labeler"), None);
        assert_eq!(run.labeler_kind().as_deref(), Some("scaled"));
        assert_eq!(run.fatal().as_deref(), Some("labeler: unknown kind 'x'"));
        let s = run.read_labeler_status().unwrap();
        assert_eq!(
            (s.pid, s.url.as_deref()),
            (9, Some("http://127.0.0.1:1/?token=t"))
        );
        std::fs::remove_dir_all(&p).unwrap();
    }

    #[test]
    fn completion_is_the_agents_record() {
        let dir = std::env::temp_dir().join(format!("rlhps-run-dir-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        assert!(!is_complete(&dir, 1));
        assert_eq!(read_done(&dir), None);
        clear_done(&dir).unwrap();
        let d = AgentDone {
            updates: 256,
            of: 256,
            global_step: 528_384,
            total_timesteps: 524_288,
            finished_unix: 1,
        };
        write_done(&dir, &d).unwrap();
        assert_eq!(read_done(&dir), Some(d.clone()));
        assert!(is_complete(&dir, 256));
        // A budget extended past what was done is not complete.
        assert!(!is_complete(&dir, 257));
        let short = AgentDone { updates: 255, ..d };
        write_done(&dir, &short).unwrap();
        assert!(!is_complete(&dir, 255), "255 of 256 is not done");
        // Half a file (a crash mid-write cannot leave one, but a hand edit can) is not done.
        std::fs::write(dir.join(AGENT_DONE), "{\"updates\": 2").unwrap();
        assert!(!is_complete(&dir, 1));
        clear_done(&dir).unwrap();
        assert!(!dir.join(AGENT_DONE).exists());
        assert_eq!(updates_for(1_000_000, 2048), 488);
        write_fatal(&dir, "labeler", "port in use:\n  try another").unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.join(FATAL)).unwrap(),
            "labeler: port in use: try another\n"
        );
        assert_eq!(updates_for(100, 0), 100);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_model_is_checksummed_once_and_checked_after() {
        let run = std::env::temp_dir().join(format!("rlhps-model-check-{}", std::process::id()));
        std::fs::create_dir_all(&run).unwrap();
        let model = run.join("robot.xml");
        std::fs::write(&model, "<mujoco/>").unwrap();
        let first = check_model(&run, &model).unwrap();
        assert_eq!(first, crate::sha256::hex(b"<mujoco/>"));
        let text = std::fs::read_to_string(run.join(MODEL_CHECKSUM)).unwrap();
        assert!(
            text.starts_with(&first) && text.contains("robot.xml"),
            "{text}"
        );
        assert_eq!(check_model(&run, &model).unwrap(), first);
        std::fs::write(&model, "<mujoco model=\"x\"/>").unwrap();
        let e = check_model(&run, &model).unwrap_err().to_string();
        assert!(
            e.contains("changed since the run started") && e.contains("new run"),
            "{e}"
        );
        std::fs::remove_dir_all(&run).unwrap();
    }
}

//! A grid as one Slurm job array (`deploy/rlhps experiment GRID.toml --slurm`): one run per array
//! task, [`CPUS_PER_RUN`] CPUs each. The task id is the run's index in the grid, and each task runs
//! `rlhps-experiment run-one GRID --index $SLURM_ARRAY_TASK_ID`, the very code path of the local
//! runner ([`crate::runner::run_one`]), so run folders, attempts, summaries and results/ copies are
//! the same. The same skip / resume rules: complete runs and runs queued or running in an earlier
//! array are not submitted; interrupted ones resume from their checkpoints; a task that ends
//! without its run recording why (cancelled, killed, out of memory, never started) is recorded as
//! failed with Slurm's state and the tail of its output.
//!
//! State comes from `squeue` (live tasks) and, once a task has ended, the job-completion log
//! (`JobCompType=jobcomp/filetxt`: `JobCompLoc` from `scontrol show config`), else `sacct`.
//! `squeue`'s `--wait` polls every 32 s; we poll ourselves (`reference/slurm-local.md`).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, bail};
use tracing::{info, warn};

use crate::grid::Grid;
use crate::progress;
use crate::runner::{self, Setup};
use crate::state::{Outcome, SlurmJob, StateDir, now};

/// CPUs of each array task: the three processes of a pipeline run share two cores well (the
/// agent's rollouts and updates on one, the predictor's training and the labeler on the other).
pub const CPUS_PER_RUN: u32 = 2;
/// How often the submitter looks at `squeue` while it waits.
const POLL: Duration = Duration::from_secs(2);
/// `squeue` failures in a row (slurmctld down) before waiting gives up.
const SQUEUE_TRIES: u32 = 15;
/// Lines of a task's output kept in a failure's reason.
const OUTPUT_LINES: usize = 8;
/// States `squeue` lists for tasks still to end.
const LIVE: [&str; 7] = [
    "PENDING",
    "RUNNING",
    "CONFIGURING",
    "COMPLETING",
    "SUSPENDED",
    "REQUEUED",
    "RESIZING",
];

/// A task in this `squeue` state has not ended yet.
pub fn is_live(state: &str) -> bool {
    LIVE.contains(&state)
}

/// How to submit.
#[derive(Debug, Clone, Default)]
pub struct Options {
    /// `sbatch --partition`.
    pub partition: Option<String>,
    /// At most this many tasks at once (`--array=...%N`).
    pub throttle: Option<usize>,
    /// Wait for the array to end, then record what Slurm says of tasks that left no word.
    pub wait: bool,
}

/// What a `--slurm` invocation did.
#[derive(Debug, Default, Clone)]
pub struct Submission {
    /// The job array submitted (None: nothing to submit).
    pub job: Option<SlurmJob>,
    /// Complete before the submission.
    pub already_done: usize,
    /// Left out because an earlier array still has them queued or running (`<job>_<task>`).
    pub queued: Vec<String>,
    /// Left out because a process outside Slurm works on them.
    pub busy: Vec<String>,
    /// Runs of the array that failed (names), when waited for.
    pub failed: Vec<String>,
    /// Waiting stopped by a signal (the tasks go on).
    pub detached: bool,
}

/// A task that has ended, as Slurm recorded it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Ended {
    /// `COMPLETED`, `FAILED`, `CANCELLED`, `TIMEOUT`, `OUT_OF_MEMORY`, `NODE_FAIL`, ...
    pub state: String,
    /// `exit:signal`, as Slurm writes it.
    pub exit_code: String,
}

/// The job name of a grid's arrays (`squeue -n`).
pub fn job_name(grid: &Grid) -> String {
    format!("rlhps-{}", grid.name)
}

fn slurm_command(name: &str) -> Command {
    Command::new(name)
}

fn run_tool(mut cmd: Command, what: &str) -> anyhow::Result<String> {
    let out = cmd.output().with_context(|| {
        format!("running {what}: is Slurm installed? (deploy/rlhps setup installs Debian's slurmctld slurmd munge; the client commands must reach your cluster's slurmctld)")
    })?;
    if !out.status.success() {
        bail!(
            "{what} failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// Live tasks of the grid's arrays: `<job>_<task>` -> state (`squeue`).
pub fn squeue(grid: &Grid) -> anyhow::Result<BTreeMap<String, String>> {
    let mut cmd = slurm_command("squeue");
    cmd.args(["-h", "-r", "-o", "%i|%T", "-n", &job_name(grid)]);
    let text = run_tool(cmd, "squeue")?;
    Ok(parse_squeue(&text))
}

/// Parses `squeue -h -r -o '%i|%T'`.
fn parse_squeue(text: &str) -> BTreeMap<String, String> {
    text.lines()
        .filter_map(|l| {
            let (id, state) = l.trim().split_once('|')?;
            Some((id.trim().to_string(), state.trim().to_string()))
        })
        .collect()
}

/// The job-completion log, if Slurm keeps one as a text file we can read.
fn jobcomp_file() -> Option<PathBuf> {
    let mut cmd = slurm_command("scontrol");
    cmd.args(["show", "config"]);
    let text = run_tool(cmd, "scontrol show config").ok()?;
    let field = |key: &str| {
        text.lines().find_map(|l| {
            let (k, v) = l.split_once('=')?;
            (k.trim() == key).then(|| v.trim().to_string())
        })
    };
    if field("JobCompType")? != "jobcomp/filetxt" {
        return None;
    }
    Some(PathBuf::from(field("JobCompLoc")?)).filter(|p| p.is_file())
}

/// Parses the job-completion log (`jobcomp/filetxt`, one `Key=Value ...` line per ended task):
/// `<ArrayJobId>_<ArrayTaskId>` -> how it ended, for the array jobs in `jobs`.
fn parse_jobcomp(text: &str, jobs: &[&str]) -> BTreeMap<String, Ended> {
    let mut out = BTreeMap::new();
    for line in text.lines() {
        let fields: BTreeMap<&str, &str> = line
            .split_whitespace()
            .filter_map(|kv| kv.split_once('='))
            .collect();
        let (Some(job), Some(task), Some(state)) = (
            fields.get("ArrayJobId"),
            fields.get("ArrayTaskId"),
            fields.get("JobState"),
        ) else {
            continue;
        };
        if !jobs.contains(job) {
            continue;
        }
        // A requeued task ends more than once: the last line wins.
        out.insert(
            format!("{job}_{task}"),
            Ended {
                state: state.to_string(),
                exit_code: fields.get("ExitCode").unwrap_or(&"?").to_string(),
            },
        );
    }
    out
}

/// Parses `sacct -n -P -X -o JobID,State,ExitCode`.
fn parse_sacct(text: &str) -> BTreeMap<String, Ended> {
    text.lines()
        .filter_map(|l| {
            let mut f = l.split('|');
            let id = f.next()?.trim();
            let state = f.next()?.split_whitespace().next()?.to_string();
            let exit_code = f.next().unwrap_or("?").trim().to_string();
            id.contains('_')
                .then(|| (id.to_string(), Ended { state, exit_code }))
        })
        .collect()
}

/// How the ended tasks of `jobs` ended: the job-completion log, else `sacct` (empty when
/// neither knows).
pub fn ended(jobs: &[&str]) -> BTreeMap<String, Ended> {
    if jobs.is_empty() {
        return BTreeMap::new();
    }
    if let Some(p) = jobcomp_file()
        && let Ok(text) = std::fs::read_to_string(&p)
    {
        return parse_jobcomp(&text, jobs);
    }
    let mut cmd = slurm_command("sacct");
    cmd.args(["-n", "-P", "-X", "-o", "JobID,State,ExitCode", "-j"])
        .arg(jobs.join(","));
    run_tool(cmd, "sacct")
        .map(|t| parse_sacct(&t))
        .unwrap_or_default()
}

/// Single quotes for a POSIX shell.
fn sh_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn path_str(p: &Path) -> anyhow::Result<&str> {
    p.to_str()
        .with_context(|| format!("{} is not UTF-8: use a plain path", p.display()))
}

/// The batch script of one submission: every task runs its run through `run-one`.
fn batch_script(
    grid: &Grid,
    frozen_grid: &Path,
    setup: &Setup,
    results: Option<&Path>,
) -> anyhow::Result<String> {
    let exe = setup.bin_dir.join("rlhps-experiment");
    let mut s = String::from("#!/bin/bash\n");
    let _ = writeln!(
        s,
        "# Written by rlhps-experiment for grid {}: one run per array task; the task id is the\n\
         # run's index in the grid (its frozen copy beside this script).",
        grid.name
    );
    let _ = writeln!(
        s,
        "export RLHPS_BIN_DIR={}",
        sh_quote(path_str(&setup.bin_dir)?)
    );
    let mut cmd = format!(
        "exec {} --root {} run-one {} --folder {} --index \"$SLURM_ARRAY_TASK_ID\"",
        sh_quote(path_str(&exe)?),
        sh_quote(path_str(&setup.root)?),
        sh_quote(path_str(frozen_grid)?),
        sh_quote(path_str(&grid.folder)?)
    );
    if let Some(r) = results {
        let _ = write!(cmd, " --results {}", sh_quote(path_str(r)?));
    }
    s.push_str(&cmd);
    s.push('\n');
    Ok(s)
}

/// `sbatch --array` of task ids: `0,2,5` (and `%N` with a throttle).
fn array_spec(tasks: &[usize], throttle: Option<usize>) -> String {
    let mut a = tasks
        .iter()
        .map(usize::to_string)
        .collect::<Vec<_>>()
        .join(",");
    if let Some(n) = throttle {
        let _ = write!(a, "%{}", n.max(1));
    }
    a
}

/// Submits the runs of `grid` that are not complete and not queued already as one job array;
/// with `opts.wait`, waits for it to end and records the tasks that ended without a word.
pub fn submit(
    grid: &Grid,
    grid_file: &Path,
    setup: &Setup,
    opts: &Options,
    stop: &AtomicBool,
) -> anyhow::Result<Submission> {
    let state = StateDir::new(grid.state_dir());
    std::fs::create_dir_all(&grid.folder)
        .with_context(|| format!("creating the grid folder {}", grid.folder.display()))?;
    let mut jobs = state.slurm_jobs();
    let live = if jobs.jobs.is_empty() {
        BTreeMap::new()
    } else {
        squeue(grid)?
    };
    let mut sub = Submission::default();
    let mut tasks: BTreeMap<usize, String> = BTreeMap::new();
    for (i, spec) in grid.runs.iter().enumerate() {
        let name = spec.name();
        let dir = grid.run_dir(spec);
        if progress::is_complete(&dir) {
            sub.already_done += 1;
            runner::ensure_summary(grid, spec, setup, false);
            continue;
        }
        if grid.kept_summary(spec).is_some() {
            sub.already_done += 1;
            continue;
        }
        if let Some((_, task)) = jobs.latest_for(&name)
            && live.get(&task).is_some_and(|st| is_live(st))
        {
            info!(
                "{name}: already {} in Slurm task {task}; not submitted again",
                live[&task].to_lowercase()
            );
            sub.queued.push(task);
            continue;
        }
        if state.locked(&name) || progress::running_elsewhere(&dir) {
            info!("{name}: another process works on it; not submitted");
            sub.busy.push(name);
            continue;
        }
        tasks.insert(i, name);
    }
    if tasks.is_empty() {
        info!(
            "grid {}: nothing to submit ({} complete, {} queued or running in Slurm, {} busy)",
            grid.name,
            sub.already_done,
            sub.queued.len(),
            sub.busy.len()
        );
        return Ok(sub);
    }
    // The task ids are indices into the grid: freeze the grid file the tasks read, so that an
    // edit of it while they wait in the queue cannot shift a task onto another run.
    let dir = state
        .slurm_dir()
        .join(format!("{}-{}", now(), std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let frozen = dir.join(grid_file.file_name().unwrap_or("grid.toml".as_ref()));
    std::fs::copy(grid_file, &frozen)
        .with_context(|| format!("copying {} to {}", grid_file.display(), frozen.display()))?;
    let script = dir.join("job.sh");
    std::fs::write(
        &script,
        batch_script(grid, &frozen, setup, setup.results.as_deref())?,
    )
    .with_context(|| format!("writing {}", script.display()))?;
    let ids: Vec<usize> = tasks.keys().copied().collect();
    let mut cmd = slurm_command("sbatch");
    cmd.args(["--parsable", "--job-name", &job_name(grid)])
        .arg(format!("--array={}", array_spec(&ids, opts.throttle)))
        .args(["--ntasks=1", &format!("--cpus-per-task={CPUS_PER_RUN}")])
        .arg(format!("--output={}/%A_%a.out", path_str(&dir)?))
        .arg(format!("--chdir={}", path_str(&setup.root)?));
    if let Some(p) = &opts.partition {
        cmd.arg(format!("--partition={p}"));
    }
    cmd.arg(&script);
    let out = run_tool(cmd, "sbatch").context(
        "submitting the grid (is there a partition? `sinfo` lists them; choose one with --partition P)",
    )?;
    // `--parsable` prints `<job id>` or `<job id>;<cluster>`.
    let id = out
        .trim()
        .split(';')
        .next()
        .filter(|s| !s.is_empty() && s.chars().all(|c| c.is_ascii_digit()))
        .with_context(|| format!("sbatch printed no job id: '{}'", out.trim()))?
        .to_string();
    let job = SlurmJob {
        id: id.clone(),
        submitted: now(),
        partition: opts.partition.clone(),
        tasks,
    };
    jobs.jobs.push(job.clone());
    state.save_slurm_jobs(&jobs)?;
    info!(
        "grid {}: submitted Slurm job array {id} ({} runs, {CPUS_PER_RUN} CPUs each; {} complete, {} already queued); outputs in {}",
        grid.name,
        job.tasks.len(),
        sub.already_done,
        sub.queued.len(),
        dir.display()
    );
    sub.job = Some(job.clone());
    if opts.wait {
        sub.detached = !wait(grid, &job, stop)?;
        if !sub.detached {
            sub.failed = reconcile(grid, &job, &dir);
        }
    }
    Ok(sub)
}

/// Waits until no task of `job` is left in `squeue`; false when `stop` was set first.
fn wait(grid: &Grid, job: &SlurmJob, stop: &AtomicBool) -> anyhow::Result<bool> {
    let mut last = String::new();
    let mut failures = 0;
    loop {
        if stop.load(Ordering::SeqCst) {
            return Ok(false);
        }
        let live = match squeue(grid) {
            Ok(l) => {
                failures = 0;
                l
            }
            Err(e) => {
                failures += 1;
                if failures >= SQUEUE_TRIES {
                    return Err(e.context(format!(
                        "squeue failed {SQUEUE_TRIES} times in a row; the array {} may still run: deploy/rlhps experiment GRID.toml --status",
                        job.id
                    )));
                }
                warn!("{e:#}; trying again");
                std::thread::sleep(POLL);
                continue;
            }
        };
        let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
        for t in job.tasks.keys() {
            if let Some(st) = live.get(&format!("{}_{t}", job.id)) {
                *counts.entry(st.as_str()).or_default() += 1;
            }
        }
        if counts.is_empty() {
            return Ok(true);
        }
        let now: String = counts
            .iter()
            .map(|(s, n)| format!("{n} {}", s.to_lowercase()))
            .collect::<Vec<_>>()
            .join(", ");
        if now != last {
            info!(
                "Slurm job {}: {now}; {} of {} tasks ended",
                job.id,
                job.tasks.len() - counts.values().sum::<usize>(),
                job.tasks.len()
            );
            last = now;
        }
        std::thread::sleep(POLL);
    }
}

/// After the array ended: each task whose run is not complete and whose last attempt was not made
/// and closed by that task is recorded as failed, with Slurm's state and the task's output.
/// Returns the runs of the array that failed.
fn reconcile(grid: &Grid, job: &SlurmJob, dir: &Path) -> Vec<String> {
    let state = StateDir::new(grid.state_dir());
    let mut ended = ended(&[job.id.as_str()]);
    // The completion log is written as a task ends; give a line that is not there yet a moment.
    for _ in 0..10 {
        if job
            .tasks
            .keys()
            .all(|t| ended.contains_key(&format!("{}_{t}", job.id)))
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(500));
        ended = self::ended(&[job.id.as_str()]);
    }
    let mut failed = Vec::new();
    for (t, name) in &job.tasks {
        let task = format!("{}_{t}", job.id);
        let Some(spec) = grid.runs.iter().find(|s| &s.name() == name) else {
            continue;
        };
        if progress::is_complete(&grid.run_dir(spec)) {
            continue;
        }
        let attempts = state.attempts(name);
        let ours = attempts
            .attempts
            .iter()
            .rposition(|a| a.slurm.as_deref() == Some(task.as_str()));
        let end = ended.get(&task);
        let how = end
            .map(|e| format!("{} (exit code {})", e.state, e.exit_code))
            .unwrap_or_else(|| "with no record in squeue, the job-completion log or sacct".into());
        match ours.map(|i| (i, attempts.attempts[i].outcome)) {
            Some((_, Outcome::Failed)) => failed.push(name.clone()),
            Some((_, Outcome::Stopped | Outcome::Done)) => {}
            // Cancelled while it waited in the queue: not started, so left, not failed.
            None if end.is_some_and(|e| e.state.starts_with("CANCELLED")) => {}
            open => {
                let tail = output_tail(&dir.join(format!("{task}.out")));
                let reason = format!(
                    "Slurm task {task} ended {how} {} at step {}\n{tail}",
                    if open.is_some() {
                        "while its run was going"
                    } else {
                        "before its run started"
                    },
                    progress::last_step(&grid.run_dir(spec))
                );
                warn!("{name}: failed: {reason}");
                let secs = open
                    .map(|(i, _)| now().saturating_sub(attempts.attempts[i].started) as f64)
                    .unwrap_or(0.0);
                runner::record_end_for(
                    &state,
                    spec,
                    open.map(|(i, _)| i),
                    secs,
                    Some(task.clone()),
                    Some(reason),
                );
                failed.push(name.clone());
            }
        }
    }
    failed
}

fn output_tail(p: &Path) -> String {
    let text = std::fs::read_to_string(p).unwrap_or_default();
    let lines: Vec<String> = text
        .lines()
        .map(runner::strip_ansi)
        .filter(|l| !l.trim().is_empty())
        .collect();
    let skip = lines.len().saturating_sub(OUTPUT_LINES);
    lines[skip..]
        .iter()
        .map(|l| l.chars().take(300).collect::<String>())
        .collect::<Vec<_>>()
        .join("\n")
}

/// What Slurm says of each run of the grid that was ever submitted: run name -> (task id, state),
/// the state from `squeue` for live tasks, else from the job-completion log or `sacct`, else
/// `unknown` (no Slurm commands here, or the task is forgotten).
pub fn view(grid: &Grid) -> BTreeMap<String, (String, String)> {
    let state = StateDir::new(grid.state_dir());
    let jobs = state.slurm_jobs();
    if jobs.jobs.is_empty() {
        return BTreeMap::new();
    }
    let live = squeue(grid).unwrap_or_default();
    let latest: BTreeMap<String, String> = grid
        .runs
        .iter()
        .filter_map(|s| {
            let name = s.name();
            jobs.latest_for(&name).map(|(_, t)| (name, t))
        })
        .collect();
    let need: Vec<&str> = jobs
        .jobs
        .iter()
        .filter(|j| {
            j.tasks
                .keys()
                .any(|t| !live.contains_key(&format!("{}_{t}", j.id)))
        })
        .map(|j| j.id.as_str())
        .collect();
    let ended = ended(&need);
    latest
        .into_iter()
        .map(|(name, task)| {
            let st = live
                .get(&task)
                .cloned()
                .or_else(|| ended.get(&task).map(|e| e.state.clone()))
                .unwrap_or_else(|| "unknown".into());
            (name, (task, st))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_squeue_jobcomp_and_sacct() {
        let q = parse_squeue("1_0|RUNNING\n1_2|PENDING\n\n");
        assert_eq!(q.len(), 2);
        assert_eq!(q["1_2"], "PENDING");
        // Two lines as slurmctld 22.05 writes them (jobcomp/filetxt), and one of another job.
        let log = "JobId=2 UserId=root(0) GroupId=root(0) Name=rlhps-t JobState=COMPLETED Partition=debug TimeLimit=UNLIMITED NodeList=n1 ReservationName= Account= ArrayJobId=1 ArrayTaskId=0 DerivedExitCode=0:0 ExitCode=0:0 \n\
                   JobId=1 UserId=root(0) GroupId=root(0) Name=rlhps-t JobState=FAILED Partition=debug ArrayJobId=1 ArrayTaskId=2 DerivedExitCode=0:0 ExitCode=3:0 \n\
                   JobId=9 Name=x JobState=COMPLETED ArrayJobId=8 ArrayTaskId=0 ExitCode=0:0\n\
                   JobId=10 Name=y JobState=COMPLETED ExitCode=0:0\n";
        let e = parse_jobcomp(log, &["1"]);
        assert_eq!(e.len(), 2);
        assert_eq!(
            e["1_2"],
            Ended {
                state: "FAILED".into(),
                exit_code: "3:0".into()
            }
        );
        assert_eq!(e["1_0"].state, "COMPLETED");
        let s = parse_sacct("5_0|COMPLETED|0:0\n5_1|CANCELLED by 0|0:15\n5|PENDING|0:0\n");
        assert_eq!(s.len(), 2);
        assert_eq!(s["5_1"].state, "CANCELLED");
        assert_eq!(s["5_1"].exit_code, "0:15");
    }

    #[test]
    fn arrays_and_quotes() {
        assert_eq!(array_spec(&[0, 2, 5], None), "0,2,5");
        assert_eq!(array_spec(&[1], Some(3)), "1%3");
        assert_eq!(sh_quote("/a b/it's"), r"'/a b/it'\''s'");
    }
}

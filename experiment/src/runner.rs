//! Running a grid: up to `jobs` runs at once, each the real pipeline (`deploy/rlhps run`, in the
//! foreground) or, for PPO, the agent alone (`rlhps-agent train`). Runs already complete are
//! skipped (their summaries made if missing); interrupted ones resume from their checkpoints; a run
//! that fails or stalls is recorded with its reason and the grid goes on; SIGINT / SIGTERM stops
//! every child cleanly (each finishes its iteration and checkpoints) and leaves the grid resumable.
//!
//! A run is complete only when its agent says so (`rlhps_run::dir::AGENT_DONE`); every attempt
//! ends `done`, `stopped` or `failed` (one a dead runner left `running` is closed by the next);
//! one runner holds a grid folder at a time (`runner.lock`).

use std::fs::File;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime};

use anyhow::Context;
use tracing::{error, info, warn};

use rlhps_run::dir;

use crate::grid::{Condition, Grid, RunSpec};
use crate::progress;
use crate::state::{Attempt, Outcome, StateDir, now};
use crate::summary;

/// How often the runner looks at its children.
const POLL: Duration = Duration::from_millis(200);
/// How often it checks a run's progress for the stall watchdog.
const WATCH_EVERY: Duration = Duration::from_secs(5);
/// After SIGTERM, how long a child has to stop before SIGKILL (deploy/rlhps stop waits 40 s).
const STOP_GRACE: Duration = Duration::from_secs(90);
/// Lines of logs kept in a failure's reason.
const REASON_LINES: usize = 8;

/// Where the runner finds things.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The repository (for `deploy/rlhps` and `git rev-parse`).
    pub root: PathBuf,
    /// The binaries the runs use (`RLHPS_BIN_DIR`).
    pub bin_dir: PathBuf,
    /// Where summaries are copied (`results/`); None: only into the run folders.
    pub results: Option<PathBuf>,
}

/// What a grid invocation did.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
pub struct Tally {
    /// Complete before this invocation.
    pub already_done: usize,
    /// Finished by this invocation.
    pub finished: usize,
    /// Failed in this invocation (names).
    pub failed: Vec<String>,
    /// Stopped by a signal.
    pub interrupted: usize,
    /// Left alone because another process works on them.
    pub busy: Vec<String>,
    /// Not started (the runner was stopped first).
    pub not_started: usize,
}

/// One run in progress.
struct Active {
    spec: RunSpec,
    dir: PathBuf,
    child: Child,
    _lock: File,
    started: Instant,
    /// Index of this attempt in the run's attempts.
    attempt: usize,
    last_activity: Option<SystemTime>,
    last_change: Instant,
    last_watch: Instant,
    stalled: bool,
    term_sent: Option<Instant>,
}

/// The commit of the repository (`-dirty` when tracked files differ from it), if it is a git
/// checkout.
pub fn git_commit(root: &Path) -> Option<String> {
    let out = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(["rev-parse", "HEAD"])
        .stderr(Stdio::null())
        .output()
        .ok()?;
    if !out.status.success() {
        return None;
    }
    let mut c = String::from_utf8_lossy(&out.stdout).trim().to_string();
    let dirty = Command::new("git")
        .arg("-C")
        .arg(root)
        .args(["status", "--porcelain", "--untracked-files=no"])
        .stderr(Stdio::null())
        .output()
        .ok()
        .is_some_and(|o| o.status.success() && !o.stdout.is_empty());
    if dirty {
        c.push_str("-dirty");
    }
    Some(c)
}

/// The run-config file of a condition, written into the grid's state folder (None: nothing to set).
fn condition_config(grid: &Grid, spec: &RunSpec) -> anyhow::Result<Option<PathBuf>> {
    let t = grid.run_config(spec);
    if t.is_empty() {
        return Ok(None);
    }
    let dir = grid.state_dir().join("configs");
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    // Per robot: a grid's [robot_config.<robot>] and base differ by robot, and two runs of one
    // condition on two robots start side by side.
    let p = dir.join(format!("{}__{}.toml", spec.robot, spec.condition));
    let text = format!(
        "# Written by rlhps-experiment for grid {} condition {} on {}: merged over the defaults.\n{}",
        grid.name,
        spec.condition,
        spec.robot,
        toml::to_string(&t)?
    );
    std::fs::write(&p, text).with_context(|| format!("writing {}", p.display()))?;
    Ok(Some(p))
}

/// The command of one attempt at a run.
fn command(grid: &Grid, spec: &RunSpec, setup: &Setup) -> anyhow::Result<Command> {
    let dir = grid.run_dir(spec);
    let config = condition_config(grid, spec)?;
    let steps = grid.steps.to_string();
    let seed = spec.seed.to_string();
    let mut cmd;
    match spec.parsed() {
        Condition::Ppo | Condition::Frozen => {
            cmd = Command::new(setup.bin_dir.join("rlhps-agent"));
            cmd.arg("train").arg("--run").arg(&dir).arg("--quiet");
            if dir.join(rlhps_run::dir::CHECKPOINT).is_file()
                && dir.join(rlhps_run::dir::CONFIG).is_file()
            {
                // The checkpoint carries the config; --env/--seed/--config would be refused.
                cmd.args(["--resume", "--total-timesteps", &steps]);
            } else {
                cmd.args([
                    "--env",
                    &spec.robot,
                    "--seed",
                    &seed,
                    "--total-timesteps",
                    &steps,
                ]);
                if let Some(c) = &config {
                    cmd.arg("--config").arg(c);
                }
            }
        }
        Condition::Pipeline { kind, labels, .. } => {
            cmd = Command::new(setup.root.join("deploy/rlhps"));
            cmd.arg("run").arg("--run").arg(&dir);
            cmd.args(["--env", &spec.robot, "--seed", &seed, "--steps", &steps]);
            cmd.args(["--labels", &labels.to_string()]);
            // The estimator's settings travel in the config file (labeler.kind and
            // [labeler.estimator]); oracle and scaled by name.
            if kind != rlhps_run::kind::LabelerKind::Estimator {
                cmd.args(["--labeler", kind.name()]);
            }
            if let Some(c) = &config {
                cmd.arg("--config").arg(c);
            }
        }
    }
    cmd.env("RLHPS_BIN_DIR", &setup.bin_dir)
        .env("RAYON_NUM_THREADS", "1")
        .stdin(Stdio::null());
    // Its own process group: a Ctrl-C at the terminal reaches only the runner, which stops the
    // children in order. If the runner dies (even by SIGKILL) the child gets SIGTERM and stops
    // its run cleanly (deploy/rlhps run traps it and stops the supervisor).
    cmd.process_group(0);
    // SAFETY: prctl(PR_SET_PDEATHSIG) is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    Ok(cmd)
}

/// The last lines worth reading: the runner's log of the run, then the errors (or last lines) of
/// each process log of the run folder. ANSI colour codes removed.
pub fn failure_tail(state: &StateDir, spec: &RunSpec, dir: &Path) -> String {
    let mut out: Vec<String> = Vec::new();
    let read_tail = |p: &Path, n: usize, errors_only: bool| -> Vec<String> {
        let Ok(text) = std::fs::read_to_string(p) else {
            return Vec::new();
        };
        let lines: Vec<String> = text
            .lines()
            .map(strip_ansi)
            .filter(|l| !l.trim().is_empty())
            .collect();
        let picked: Vec<String> = if errors_only {
            let errs: Vec<String> = lines
                .iter()
                .filter(|l| {
                    let l = l.to_lowercase();
                    l.contains("error") || l.contains("panick")
                })
                .cloned()
                .collect();
            if errs.is_empty() { lines } else { errs }
        } else {
            lines
        };
        let skip = picked.len().saturating_sub(n);
        picked.into_iter().skip(skip).collect()
    };
    for l in read_tail(&state.log_path(&spec.name()), REASON_LINES, false) {
        // The pipeline's periodic status line and the attempt's header say nothing of a failure.
        if !l.starts_with("[rlhps] step ") && !l.starts_with("=== ") {
            out.push(l);
        }
    }
    for name in ["agent", "labeler", "predictor"] {
        for l in read_tail(&dir.join("logs").join(format!("{name}.log")), 2, true) {
            out.push(format!("{name}.log: {l}"));
        }
    }
    let mut s: Vec<String> = out
        .into_iter()
        .map(|l| l.chars().take(300).collect())
        .collect();
    let skip = s.len().saturating_sub(2 * REASON_LINES);
    s.drain(..skip);
    s.join("\n")
}

/// Removes ANSI escape sequences (CSI ... letter).
pub fn strip_ansi(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            if chars.peek() == Some(&'[') {
                chars.next();
                for d in chars.by_ref() {
                    if d.is_ascii_alphabetic() {
                        break;
                    }
                }
            }
            continue;
        }
        out.push(c);
    }
    out
}

/// Makes the summary of a complete run (and its copy in the results) unless both exist.
pub fn ensure_summary(grid: &Grid, spec: &RunSpec, setup: &Setup, force: bool) {
    let dir = grid.run_dir(spec);
    let copy = setup
        .results
        .as_ref()
        .map(|r| r.join(&grid.name).join(format!("{}.json", spec.name())));
    let have = dir.join("summary.json").is_file() && copy.as_ref().is_none_or(|c| c.is_file());
    if have && !force {
        return;
    }
    let state = StateDir::new(grid.state_dir());
    let attempts = state.attempts(&spec.name());
    let attempts = (!attempts.attempts.is_empty()).then_some(&attempts);
    match summary::build(&dir, &grid.name, attempts)
        .and_then(|s| summary::write(&s, &dir, setup.results.as_deref()).map(|()| s))
    {
        Ok(s) => info!(
            "{}: final return {:.1} (summary in {})",
            spec.name(),
            s.final_return,
            dir.join("summary.json").display()
        ),
        Err(e) => error!("{}: no summary: {e:#}", spec.name()),
    }
}

fn send(pid: u32, sig: i32) {
    if let Ok(p) = i32::try_from(pid) {
        // SAFETY: kill(2) on a pid we spawned and have not reaped.
        unsafe {
            libc::kill(p, sig);
        }
    }
}

/// Runs the grid until every run is complete or failed, or `stop` is set.
pub fn run_grid(
    grid: &Grid,
    setup: &Setup,
    jobs: usize,
    stop: &AtomicBool,
) -> anyhow::Result<Tally> {
    let jobs = jobs.max(1);
    let state = StateDir::new(grid.state_dir());
    std::fs::create_dir_all(&grid.folder)
        .with_context(|| format!("creating the grid folder {}", grid.folder.display()))?;
    // One runner per grid folder, held until this function returns.
    let _grid_lock = state
        .lock_grid()
        .with_context(|| format!("grid {}", grid.name))?;
    state.save_runner(jobs)?;
    let mut tally = Tally::default();
    let queue = to_run(grid, &grid.runs, setup, &mut tally);
    info!(
        "grid {}: {} runs, {} complete, {} to run, {jobs} at a time (runs in {})",
        grid.name,
        grid.runs.len(),
        tally.already_done,
        queue.len(),
        grid.folder.display()
    );
    run_queue(grid, setup, queue, jobs, stop, tally)
}

/// Runs the grid's run number `index` (0-based, in the grid's order) the way [`run_grid`] runs
/// each of its runs: skipped when complete, resumed when interrupted, recorded when it fails. One
/// Slurm array task runs this (`rlhps-experiment run-one GRID --index $SLURM_ARRAY_TASK_ID`).
pub fn run_one(
    grid: &Grid,
    setup: &Setup,
    index: usize,
    stop: &AtomicBool,
) -> anyhow::Result<Tally> {
    let spec = grid.runs.get(index).with_context(|| {
        format!(
            "grid {} has {} runs (indices 0..={}): no run {index}",
            grid.name,
            grid.runs.len(),
            grid.runs.len().saturating_sub(1)
        )
    })?;
    std::fs::create_dir_all(&grid.folder)
        .with_context(|| format!("creating the grid folder {}", grid.folder.display()))?;
    let mut tally = Tally::default();
    let queue = to_run(grid, std::slice::from_ref(spec), setup, &mut tally);
    info!(
        "grid {}: run {index} {}{}",
        grid.name,
        spec.name(),
        if queue.is_empty() { " is complete" } else { "" }
    );
    run_queue(grid, setup, queue, 1, stop, tally)
}

/// The runs of `specs` still to run (first first), counting and summarising the complete ones.
fn to_run(grid: &Grid, specs: &[RunSpec], setup: &Setup, tally: &mut Tally) -> Vec<RunSpec> {
    let mut queue: Vec<RunSpec> = Vec::new();
    let state = StateDir::new(grid.state_dir());
    for spec in specs {
        close_dead_attempts(&state, spec, &grid.run_dir(spec));
        if progress::is_complete(&grid.run_dir(spec)) {
            tally.already_done += 1;
            ensure_summary(grid, spec, setup, false);
        } else if grid.kept_summary(spec).is_some() {
            tally.already_done += 1;
        } else {
            queue.push(spec.clone());
        }
    }
    queue
}

/// Closes the attempts at a run that a dead runner left `running` (when no live runner holds the
/// run: its lock is free), so every attempt ends as done, stopped or failed and the run's wall
/// time adds up.
fn close_dead_attempts(state: &StateDir, spec: &RunSpec, dir: &Path) {
    let name = spec.name();
    let mut attempts = state.attempts(&name);
    if !attempts
        .attempts
        .iter()
        .any(|a| a.outcome == Outcome::Running)
    {
        return;
    }
    let Ok(Some(_lock)) = state.try_lock(&name) else {
        return;
    };
    let activity = progress::last_activity(dir)
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_secs());
    let n = attempts.close_dead(progress::is_complete(dir), activity);
    match state.save_attempts(&name, &attempts) {
        Ok(()) => info!("{name}: closed {n} attempt(s) left open by a runner that died"),
        Err(e) => error!("{name}: cannot record the attempts: {e:#}"),
    }
}

/// The Slurm array task this process runs in (`<array job id>_<task id>`), if any.
pub fn slurm_task() -> Option<String> {
    let job = std::env::var("SLURM_ARRAY_JOB_ID").ok()?;
    let task = std::env::var("SLURM_ARRAY_TASK_ID").ok()?;
    Some(format!("{job}_{task}"))
}

/// Runs `queue` (first first), `jobs` at a time, until each is complete or failed, or `stop`.
fn run_queue(
    grid: &Grid,
    setup: &Setup,
    mut queue: Vec<RunSpec>,
    jobs: usize,
    stop: &AtomicBool,
    mut tally: Tally,
) -> anyhow::Result<Tally> {
    let state = StateDir::new(grid.state_dir());
    let commit = git_commit(&setup.root);
    let stall = Duration::from_secs(grid.stall_minutes * 60);
    queue.reverse(); // pop() takes the first
    let mut active: Vec<Active> = Vec::new();
    let mut stopping = false;
    loop {
        if stop.load(Ordering::SeqCst) && !stopping {
            stopping = true;
            info!(
                "stopping: {} run(s) finish their iteration and checkpoint; the same command carries on",
                active.len()
            );
            for a in &mut active {
                send(a.child.id(), libc::SIGTERM);
                a.term_sent = Some(Instant::now());
            }
        }
        while !stopping && active.len() < jobs {
            let Some(spec) = queue.pop() else { break };
            match start(grid, &spec, setup, &state, commit.clone()) {
                Ok(Some(a)) => active.push(a),
                Ok(None) => tally.busy.push(spec.name()),
                Err(e) => {
                    error!("{}: could not start: {e:#}", spec.name());
                    record_end(
                        &state,
                        &spec,
                        None,
                        0.0,
                        Outcome::Failed,
                        Some(format!("{e:#}")),
                    );
                    tally.failed.push(spec.name());
                }
            }
        }
        let mut i = 0;
        while i < active.len() {
            let exited = match active[i].child.try_wait() {
                Ok(Some(st)) => Some((st.to_string(), st.code())),
                Ok(None) => None,
                Err(e) => Some((format!("wait failed: {e}"), None)),
            };
            if let Some((status, code)) = exited {
                let a = active.swap_remove(i);
                // Stopped before its budget, resumable (a signal to the run from outside this
                // runner: deploy/rlhps stop, a preemption): the agent, the supervisor and
                // deploy/rlhps run exit with EXIT_STOPPED.
                let stopped = stopping || code == Some(i32::from(dir::EXIT_STOPPED));
                finish(grid, setup, &state, a, &status, stopped, &mut tally);
                continue;
            }
            let a = &mut active[i];
            if a.last_watch.elapsed() >= WATCH_EVERY {
                a.last_watch = Instant::now();
                // The attempt's seconds so far: what a later runner keeps if this one dies.
                heartbeat(
                    &state,
                    &a.spec,
                    a.attempt,
                    a.started.elapsed().as_secs_f64(),
                );
                let act = progress::last_activity(&a.dir);
                if act != a.last_activity {
                    a.last_activity = act;
                    a.last_change = Instant::now();
                } else if !a.stalled && a.last_change.elapsed() >= stall {
                    warn!(
                        "{}: no progress for {} minutes: stopping it",
                        a.spec.name(),
                        grid.stall_minutes
                    );
                    a.stalled = true;
                    send(a.child.id(), libc::SIGTERM);
                    a.term_sent = Some(Instant::now());
                }
            }
            if let Some(t) = a.term_sent
                && t.elapsed() >= STOP_GRACE
            {
                warn!(
                    "{}: did not stop in {:?}: SIGKILL",
                    a.spec.name(),
                    STOP_GRACE
                );
                // The whole process group (the child leads it).
                send(a.child.id(), libc::SIGKILL);
                if let Ok(pg) = i32::try_from(a.child.id()) {
                    // SAFETY: kill(2) of our child's own process group.
                    unsafe {
                        libc::kill(-pg, libc::SIGKILL);
                    }
                }
                a.term_sent = None;
            }
            i += 1;
        }
        if active.is_empty() && (queue.is_empty() || stopping) {
            break;
        }
        std::thread::sleep(POLL);
    }
    tally.not_started = queue.len();
    Ok(tally)
}

/// Starts one attempt; None when another runner or process works on the run.
fn start(
    grid: &Grid,
    spec: &RunSpec,
    setup: &Setup,
    state: &StateDir,
    commit: Option<String>,
) -> anyhow::Result<Option<Active>> {
    let name = spec.name();
    let Some(lock) = state.try_lock(&name)? else {
        info!("{name}: another runner holds it; leaving it alone");
        return Ok(None);
    };
    let dir = grid.run_dir(spec);
    if progress::running_elsewhere(&dir) {
        info!("{name}: a process outside this runner is training it; leaving it alone");
        return Ok(None);
    }
    let mut cmd = command(grid, spec, setup)?;
    let log_path = state.log_path(&name);
    let mut log = File::options()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("opening {}", log_path.display()))?;
    let resuming = dir.join("checkpoint.safetensors").is_file();
    writeln!(
        log,
        "=== {} attempt at unix time {}: {:?}",
        if resuming { "resumed" } else { "new" },
        now(),
        cmd
    )?;
    cmd.stdout(log.try_clone()?).stderr(log);
    let mut attempts = state.attempts(&name);
    attempts.attempts.push(Attempt {
        commit,
        started: now(),
        secs: 0.0,
        outcome: Outcome::Running,
        reason: None,
        slurm: slurm_task(),
    });
    state.save_attempts(&name, &attempts)?;
    let child = cmd
        .spawn()
        .with_context(|| format!("starting {cmd:?} (build the binaries: deploy/rlhps build)"))?;
    info!(
        "{name}: {} (pid {}; log {})",
        if resuming {
            format!("resuming at step {}", progress::last_step(&dir))
        } else {
            "started".to_string()
        },
        child.id(),
        log_path.display()
    );
    Ok(Some(Active {
        spec: spec.clone(),
        last_activity: progress::last_activity(&dir),
        dir,
        child,
        _lock: lock,
        started: Instant::now(),
        attempt: attempts.attempts.len() - 1,
        last_change: Instant::now(),
        last_watch: Instant::now(),
        stalled: false,
        term_sent: None,
    }))
}

/// Writes the seconds a running attempt has worked so far (its outcome stays `running`).
fn heartbeat(state: &StateDir, spec: &RunSpec, index: usize, secs: f64) {
    let name = spec.name();
    let mut a = state.attempts(&name);
    if let Some(at) = a.attempts.get_mut(index)
        && at.outcome == Outcome::Running
    {
        at.secs = (secs * 10.0).round() / 10.0;
        if let Err(e) = state.save_attempts(&name, &a) {
            warn!("{name}: cannot record the attempt's time: {e:#}");
        }
    }
}

/// Records how an attempt ended (attempt `index`, or a new one when `index` is None).
pub fn record_end(
    state: &StateDir,
    spec: &RunSpec,
    index: Option<usize>,
    secs: f64,
    outcome: Outcome,
    reason: Option<String>,
) {
    record(state, spec, index, secs, outcome, reason, slurm_task());
}

/// Records attempt `index` (or a new one, made by Slurm task `slurm`) as failed for `reason`:
/// the submitter's word on a Slurm task that ended without its run saying why.
pub fn record_end_for(
    state: &StateDir,
    spec: &RunSpec,
    index: Option<usize>,
    secs: f64,
    slurm: Option<String>,
    reason: Option<String>,
) {
    record(state, spec, index, secs, Outcome::Failed, reason, slurm);
}

fn record(
    state: &StateDir,
    spec: &RunSpec,
    index: Option<usize>,
    secs: f64,
    outcome: Outcome,
    reason: Option<String>,
    slurm: Option<String>,
) {
    let name = spec.name();
    let mut a = state.attempts(&name);
    let slot = match index {
        Some(i) if i < a.attempts.len() => i,
        _ => {
            a.attempts.push(Attempt {
                commit: None,
                started: now(),
                secs: 0.0,
                outcome,
                reason: None,
                slurm,
            });
            a.attempts.len() - 1
        }
    };
    let at = &mut a.attempts[slot];
    at.secs = (secs * 10.0).round() / 10.0;
    at.outcome = outcome;
    at.reason = reason;
    if let Err(e) = state.save_attempts(&name, &a) {
        error!("{name}: cannot record the attempt: {e:#}");
    }
}

/// Stops what a pipeline run left behind when its supervisor died without stopping it (a process
/// whose pid file is in the run folder and whose command line names the folder).
fn reap_leftovers(dir: &Path) {
    let Some(dir_s) = dir.to_str() else { return };
    let mut left = Vec::new();
    for name in ["agent", "labeler", "predictor", "supervisor"] {
        let Ok(t) = std::fs::read_to_string(dir.join("pids").join(format!("{name}.pid"))) else {
            continue;
        };
        let Ok(pid) = t.trim().parse::<u32>() else {
            continue;
        };
        let ours = std::fs::read(format!("/proc/{pid}/cmdline"))
            .map(|c| String::from_utf8_lossy(&c).contains(dir_s))
            .unwrap_or(false);
        if ours && progress::alive(pid) {
            warn!(
                "{}: {name} (pid {pid}) outlived its run: SIGTERM",
                dir.display()
            );
            send(pid, libc::SIGTERM);
            left.push(pid);
        }
    }
    let t = Instant::now();
    while left.iter().any(|p| progress::alive(*p)) && t.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(POLL);
    }
    for p in left {
        if progress::alive(p) {
            send(p, libc::SIGKILL);
        }
    }
}

fn finish(
    grid: &Grid,
    setup: &Setup,
    state: &StateDir,
    a: Active,
    status: &str,
    stopped: bool,
    tally: &mut Tally,
) {
    let name = a.spec.name();
    let secs = a.started.elapsed().as_secs_f64();
    reap_leftovers(&a.dir);
    if progress::is_complete(&a.dir) {
        record_end(state, &a.spec, Some(a.attempt), secs, Outcome::Done, None);
        info!("{name}: done in {secs:.0} s");
        ensure_summary(grid, &a.spec, setup, true);
        tally.finished += 1;
    } else if stopped && !a.stalled {
        record_end(
            state,
            &a.spec,
            Some(a.attempt),
            secs,
            Outcome::Stopped,
            None,
        );
        info!(
            "{name}: stopped at step {} ({status}); it resumes from its checkpoint next time",
            progress::last_step(&a.dir)
        );
        tally.interrupted += 1;
    } else {
        let why = if a.stalled {
            format!(
                "stalled: no progress for {} minutes at step {} ({status})",
                grid.stall_minutes,
                progress::last_step(&a.dir)
            )
        } else {
            format!(
                "exited ({status}) at step {} of {}",
                progress::last_step(&a.dir),
                progress::target_steps(&a.dir).unwrap_or(grid.steps)
            )
        };
        let reason = format!("{why}\n{}", failure_tail(state, &a.spec, &a.dir));
        error!("{name}: failed: {reason}");
        record_end(
            state,
            &a.spec,
            Some(a.attempt),
            secs,
            Outcome::Failed,
            Some(reason),
        );
        tally.failed.push(name);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strips_colour_codes() {
        assert_eq!(
            strip_ansi("\u{1b}[2m2026\u{1b}[0m \u{1b}[32m INFO\u{1b}[0m hi"),
            "2026  INFO hi"
        );
    }
}

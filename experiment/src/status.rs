//! `--status`: what of a grid is done, running, failed and left, and when it should be done.

use std::collections::BTreeMap;
use std::fmt::Write;

use crate::grid::{Grid, RunSpec};
use crate::progress;
use crate::state::{Outcome, StateDir};

/// Where one run stands.
#[derive(Debug, Clone, PartialEq)]
pub enum RunState {
    /// The agent reached its budget.
    Done {
        /// Seconds it took, when known.
        secs: Option<f64>,
    },
    /// Some process works on it now; the fraction of its budget done.
    Running(f64),
    /// The last attempt failed, with its reason.
    Failed(String),
    /// Not started, or stopped part way (the fraction done).
    Left(f64),
}

/// The state of one run.
pub fn run_state(grid: &Grid, spec: &RunSpec) -> RunState {
    run_state_with(grid, spec, None)
}

/// The state of one run, knowing the `squeue` state of its live Slurm task (if it has one).
fn run_state_with(grid: &Grid, spec: &RunSpec, slurm: Option<&str>) -> RunState {
    let dir = grid.run_dir(spec);
    let state = StateDir::new(grid.state_dir());
    let name = spec.name();
    if let Some(kept) = grid.kept_summary(spec) {
        return RunState::Done {
            secs: summary_secs_of(&kept),
        };
    }
    if progress::is_complete(&dir) {
        let secs = summary_secs(&dir)
            .or_else(|| {
                let a = state.attempts(&name);
                (a.work_secs() > 0.0).then(|| a.work_secs())
            })
            .or_else(|| crate::summary::active_secs(&dir));
        return RunState::Done { secs };
    }
    // A run on a Slurm node holds its lock there, which this host may not see.
    if state.locked(&name) || progress::running_elsewhere(&dir) || slurm == Some("RUNNING") {
        return RunState::Running(progress::fraction(&dir));
    }
    // Queued again in Slurm after a failure: left, not failed.
    if slurm.is_some() {
        return RunState::Left(progress::fraction(&dir));
    }
    let attempts = state.attempts(&name);
    if let Some(last) = attempts.last()
        && last.outcome == Outcome::Failed
    {
        return RunState::Failed(last.reason.clone().unwrap_or_default());
    }
    RunState::Left(progress::fraction(&dir))
}

fn summary_secs(dir: &std::path::Path) -> Option<f64> {
    summary_secs_of(&dir.join("summary.json"))
}

fn summary_secs_of(file: &std::path::Path) -> Option<f64> {
    let t = std::fs::read_to_string(file).ok()?;
    let v: serde_json::Value = serde_json::from_str(&t).ok()?;
    v.get("wall_secs")?.as_f64().filter(|s| *s > 0.0)
}

/// The key runs are timed by: the robot and whether it is the pipeline.
fn kind_key(spec: &RunSpec) -> (String, bool) {
    (spec.robot.clone(), !spec.parsed().agent_alone())
}

/// The status report of a grid, as printed by `--status`; runs submitted to Slurm (`--slurm`)
/// show their array task and its state.
pub fn report(grid: &Grid) -> (String, Counts) {
    let slurm = crate::slurm::view(grid);
    let states: Vec<(RunSpec, RunState)> = grid
        .runs
        .iter()
        .map(|s| {
            let live = slurm
                .get(&s.name())
                .map(|(_, st)| st.as_str())
                .filter(|st| crate::slurm::is_live(st));
            (s.clone(), run_state_with(grid, s, live))
        })
        .collect();
    let tag = |s: &RunSpec| {
        slurm
            .get(&s.name())
            .map(|(t, st)| format!("  (Slurm {t} {st})"))
            .unwrap_or_default()
    };
    // Seconds per run from the finished ones: same robot and kind, else same kind, else any.
    let mut by_key: BTreeMap<(String, bool), Vec<f64>> = BTreeMap::new();
    let mut by_pipe: BTreeMap<bool, Vec<f64>> = BTreeMap::new();
    for (s, st) in &states {
        if let RunState::Done { secs: Some(t) } = st {
            by_key.entry(kind_key(s)).or_default().push(*t);
            by_pipe.entry(kind_key(s).1).or_default().push(*t);
        }
    }
    let all: Vec<f64> = by_pipe.values().flatten().copied().collect();
    let mean = |v: &Vec<f64>| v.iter().sum::<f64>() / v.len() as f64;
    let estimate = |s: &RunSpec| -> Option<f64> {
        let k = kind_key(s);
        by_key
            .get(&k)
            .or_else(|| by_pipe.get(&k.1))
            .or_else(|| (!all.is_empty()).then_some(&all))
            .map(mean)
    };
    let mut c = Counts::default();
    let mut remaining = 0.0;
    let mut unknown = false;
    let mut lines = String::new();
    for (s, st) in &states {
        let left_of = |f: f64| estimate(s).map(|e| e * (1.0 - f));
        match st {
            RunState::Done { .. } => c.done += 1,
            RunState::Running(f) => {
                c.running += 1;
                let _ = writeln!(
                    lines,
                    "  running  {:<32} {:>5.1} %{}",
                    s.name(),
                    f * 100.0,
                    tag(s)
                );
                match left_of(*f) {
                    Some(t) => remaining += t,
                    None => unknown = true,
                }
            }
            RunState::Failed(why) => {
                c.failed += 1;
                let first = why.lines().next().unwrap_or("");
                let _ = writeln!(lines, "  failed   {:<32} {first}{}", s.name(), tag(s));
                for l in why.lines().skip(1).take(4) {
                    let _ = writeln!(lines, "           {l}");
                }
                match left_of(0.0) {
                    Some(t) => remaining += t,
                    None => unknown = true,
                }
            }
            RunState::Left(f) => {
                c.left += 1;
                let queued = slurm
                    .get(&s.name())
                    .is_some_and(|(_, st)| crate::slurm::is_live(st));
                if queued {
                    let _ = writeln!(
                        lines,
                        "  queued   {:<32} {:>5.1} %{}",
                        s.name(),
                        f * 100.0,
                        tag(s)
                    );
                } else if *f > 0.0 {
                    let _ = writeln!(
                        lines,
                        "  stopped  {:<32} {:>5.1} % (resumes from its checkpoint)",
                        s.name(),
                        f * 100.0
                    );
                }
                match left_of(*f) {
                    Some(t) => remaining += t,
                    None => unknown = true,
                }
            }
        }
    }
    let state = StateDir::new(grid.state_dir());
    let parallel = state.live_runner_jobs().unwrap_or(0).max(c.running).max(1);
    let mut out = format!(
        "grid {} ({} runs in {}): {} done, {} running, {} failed, {} left\n",
        grid.name,
        grid.runs.len(),
        grid.folder.display(),
        c.done,
        c.running,
        c.failed,
        c.left
    );
    match (state.grid_holder(), state.live_runner_jobs()) {
        (Some(pid), jobs) => {
            let _ = writeln!(
                out,
                "runner: pid {pid} holds the grid ({}a second runner is refused)",
                jobs.map(|j| format!("{j} at a time; ")).unwrap_or_default()
            );
        }
        (None, _) => out.push_str("runner: none\n"),
    }
    out.push_str(&lines);
    if !slurm.is_empty() {
        // Per job array: its tasks (the latest of each run) by state.
        let mut by_job: BTreeMap<&str, BTreeMap<&str, usize>> = BTreeMap::new();
        for (task, st) in slurm.values() {
            let job = task.split('_').next().unwrap_or(task);
            *by_job
                .entry(job)
                .or_default()
                .entry(st.as_str())
                .or_default() += 1;
        }
        for (job, states) in by_job {
            let s: Vec<String> = states.iter().map(|(st, n)| format!("{n} {st}")).collect();
            let _ = writeln!(out, "Slurm job {job}: {}", s.join(", "));
        }
    }
    let todo = c.running + c.failed + c.left;
    if todo == 0 {
        out.push_str("ETA: complete\n");
    } else if unknown && remaining == 0.0 {
        out.push_str("ETA: unknown until a run of the grid has finished\n");
    } else {
        let secs = remaining / parallel as f64;
        let _ = writeln!(
            out,
            "ETA: {} at {parallel} at a time{} (from the wall time of the finished runs)",
            duration(secs),
            if unknown {
                " plus runs of kinds not timed yet"
            } else {
                ""
            }
        );
    }
    (out, c)
}

/// Counts of runs by state.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Counts {
    /// Complete.
    pub done: usize,
    /// Being worked on.
    pub running: usize,
    /// Last attempt failed.
    pub failed: usize,
    /// Not started or stopped part way.
    pub left: usize,
}

/// `3 h 05 min`, `12 min`, `40 s`.
pub fn duration(secs: f64) -> String {
    let s = secs.max(0.0).round() as u64;
    if s >= 3600 {
        format!("{} h {:02} min", s / 3600, (s % 3600) / 60)
    } else if s >= 60 {
        format!("{} min", s / 60)
    } else {
        format!("{s} s")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_read_well() {
        assert_eq!(duration(40.2), "40 s");
        assert_eq!(duration(125.0), "2 min");
        assert_eq!(duration(3.0 * 3600.0 + 300.0), "3 h 05 min");
    }
}

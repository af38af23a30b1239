//! Pacing the agent to its person: with `agent.pace = "labels"` (or `"auto"` while the labeler
//! says a person answers), the agent takes no environment step while the labels made are more
//! than `agent.pace_slack` behind what the label schedule has due by the end of its next rollout,
//! and goes on when they arrive. The labels made and who answers come from the labeler's status
//! file (`rlhps_run::dir::LabelerPace`), so a live swap of the labeler switches the pacing with the
//! kind. Each wait is recorded (`agent-pace.json`, the metrics' `pace/*`).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use rlhps_shared::config::{Pace, RunConfig};
use rlhps_shared::dir::{self, AgentPace};
use rlhps_shared::schedule::LabelSchedule;
use tracing::{info, warn};

/// How often the labeler's status is read while the agent runs (it writes it every 200 ms).
const READ_EVERY: Duration = Duration::from_millis(100);
/// How often a waiting agent rewrites its pace file.
const REPORT_EVERY: Duration = Duration::from_secs(2);

/// Decides, before each rollout, whether the agent must wait for labels.
pub struct Pacer {
    run: PathBuf,
    mode: Pace,
    slack: u64,
    num_steps: u64,
    schedule: Option<LabelSchedule>,
    state: AgentPace,
    wait_started: Option<Instant>,
    last_read: Option<Instant>,
    last_report: Instant,
    cached: Option<dir::LabelerPace>,
}

impl Pacer {
    /// The pacer of the run folder `run`; what earlier attempts waited is kept.
    pub fn new(run: &Path, config: &RunConfig) -> Pacer {
        let l = &config.labeler;
        let schedule = l.schedule(config.agent.total_timesteps).ok();
        let earlier = dir::read_agent_pace(run);
        Pacer {
            run: run.to_path_buf(),
            mode: config.agent.pace,
            slack: config.agent.pace_slack,
            num_steps: config.agent.ppo.num_steps as u64,
            schedule,
            state: AgentPace {
                waiting: false,
                labels_made: 0,
                due: 0,
                step: 0,
                waited_secs: earlier.as_ref().map_or(0.0, |p| p.waited_secs),
                waits: earlier.as_ref().map_or(0, |p| p.waits),
            },
            wait_started: None,
            last_read: None,
            last_report: Instant::now(),
            cached: None,
        }
    }

    fn labeler(&mut self) -> Option<dir::LabelerPace> {
        if self.last_read.is_none_or(|t| t.elapsed() >= READ_EVERY) {
            self.cached = dir::read_labeler_pace(&self.run);
            self.last_read = Some(Instant::now());
        }
        self.cached
    }

    /// Whether the agent at `step` must wait before its next rollout: pacing is on (by mode, or
    /// a person answers under `auto`) and the labels made are more than the slack behind what is
    /// due by the end of that rollout. Records the start and end of each wait.
    pub fn must_wait(&mut self, step: u64) -> bool {
        let wait = self.behind(step);
        let now_waiting = wait.is_some();
        if let Some((made, due)) = wait {
            self.state.labels_made = made;
            self.state.due = due;
        }
        self.state.step = step;
        match (self.wait_started, now_waiting) {
            (None, true) => {
                self.wait_started = Some(Instant::now());
                self.state.waits += 1;
                self.state.waiting = true;
                info!(
                    step,
                    made = self.state.labels_made,
                    due = self.state.due,
                    "waiting for labels: {} of {} due",
                    self.state.labels_made,
                    self.state.due
                );
                self.report();
            }
            (Some(t), false) => {
                let secs = t.elapsed().as_secs_f64();
                self.state.waited_secs += secs;
                self.state.waiting = false;
                self.wait_started = None;
                info!(
                    step,
                    waited = format!("{secs:.1} s"),
                    "labels arrived; going on"
                );
                self.report();
            }
            (Some(_), true) if self.last_report.elapsed() >= REPORT_EVERY => self.report(),
            _ => {}
        }
        now_waiting
    }

    fn behind(&mut self, step: u64) -> Option<(u64, u64)> {
        if self.mode == Pace::Free {
            return None;
        }
        let schedule = self.schedule?;
        let l = self.labeler()?;
        if self.mode == Pace::Auto && !l.person {
            return None;
        }
        // The labeler has asked every pair of its pool: only a rollout brings new clips (early
        // Hopper episodes are shorter than a clip, so few windows a person may see exist).
        if l.out_of_pairs {
            return None;
        }
        let due = schedule.wanted_by(step.saturating_add(self.num_steps));
        (l.labels_made.saturating_add(self.slack) < due).then_some((l.labels_made, due))
    }

    /// Seconds waited for labels in this run so far (the current wait included).
    pub fn waited_secs(&self) -> f64 {
        self.state.waited_secs + self.wait_started.map_or(0.0, |t| t.elapsed().as_secs_f64())
    }

    /// Times the agent started waiting.
    pub fn waits(&self) -> u64 {
        self.state.waits
    }

    /// Ends a wait in progress (the agent stops), keeping its seconds.
    pub fn close(&mut self) {
        if let Some(t) = self.wait_started.take() {
            self.state.waited_secs += t.elapsed().as_secs_f64();
            self.state.waiting = false;
            self.report();
        }
    }

    fn report(&mut self) {
        self.last_report = Instant::now();
        let mut s = self.state.clone();
        s.waited_secs = self.waited_secs();
        if let Err(e) = dir::write_agent_pace(&self.run, &s) {
            warn!("cannot write {}: {e}", dir::AGENT_PACE);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn labeler_says(run: &Path, made: u64, out_of_pairs: bool) {
        let status = serde_json::json!({
            "kind": "human", "labels_made": made, "person": true, "out_of_pairs": out_of_pairs,
        });
        std::fs::write(run.join(dir::LABELER_STATUS), status.to_string()).unwrap();
    }

    #[test]
    fn a_paced_agent_goes_on_when_its_labeler_has_no_pair_left_to_ask() {
        let run = std::env::temp_dir().join(format!("rlhps-pace-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&run);
        std::fs::create_dir_all(&run).unwrap();
        let mut config = RunConfig::default();
        config.agent.pace_slack = 0;
        let mut pacer = Pacer::new(&run, &config);
        // A person has made no label; the schedule has some due before the next rollout.
        labeler_says(&run, 0, false);
        assert!(pacer.must_wait(0), "behind the schedule: the agent waits");
        // The pool has no pair left: only a rollout brings new clips, so the agent goes on.
        labeler_says(&run, 0, true);
        std::thread::sleep(READ_EVERY + Duration::from_millis(20));
        assert!(!pacer.must_wait(0), "out of pairs: the agent must not wait");
        assert_eq!(pacer.waits(), 1);
        // New clips, still behind: it waits again.
        labeler_says(&run, 0, false);
        std::thread::sleep(READ_EVERY + Duration::from_millis(20));
        assert!(pacer.must_wait(0));
        assert_eq!(pacer.waits(), 2);
        let _ = std::fs::remove_dir_all(&run);
    }
}

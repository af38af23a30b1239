//! The instant (per-step) true rewards of the run's first rollout and of its last one
//! (`instant-rewards.json` in the run folder), for the paper's figure of instant-reward
//! distributions at the start and the end of training. Written once each: the first rollout's
//! before any preference exists, the last one's when the step budget is spent; a resumed run keeps
//! the first rollout's from its earlier attempt.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// File in the run folder.
pub const FILE: &str = rlhps_shared::dir::INSTANT_REWARDS;

/// One rollout's per-step true rewards.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Sample {
    /// The agent's timestep at the end of the rollout.
    pub step: u64,
    /// True reward of every step of the rollout.
    pub rewards: Vec<f32>,
}

/// What the file holds.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct InstantRewards {
    /// The run's first rollout (random initial policy, no preference yet).
    pub initial: Option<Sample>,
    /// The run's last rollout.
    #[serde(rename = "final")]
    pub last: Option<Sample>,
}

/// Records the two samples of a run.
pub struct Recorder {
    path: PathBuf,
    data: InstantRewards,
}

impl Recorder {
    /// The recorder of the run in `run`, keeping what an earlier attempt wrote.
    pub fn open(run: &Path) -> Self {
        let path = run.join(FILE);
        let data = std::fs::read_to_string(&path)
            .ok()
            .and_then(|t| serde_json::from_str(&t).ok())
            .unwrap_or_default();
        Self { path, data }
    }

    /// After a rollout that ended at `step` with these per-step true rewards; `first` when it is
    /// the run's first rollout (not the first of a resumed attempt), `last` when the step budget
    /// is spent.
    pub fn rollout(
        &mut self,
        step: u64,
        rewards: &[f64],
        first: bool,
        last: bool,
    ) -> anyhow::Result<()> {
        let sample = || Sample {
            step,
            rewards: rewards.iter().map(|&r| r as f32).collect(),
        };
        let mut changed = false;
        if first && self.data.initial.is_none() {
            self.data.initial = Some(sample());
            changed = true;
        }
        if last {
            self.data.last = Some(sample());
            changed = true;
        }
        if changed {
            rlhps_shared::files::write_json_atomic(&self.path, &self.data)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_the_first_rollout_across_attempts_and_the_last_at_the_end() {
        let dir = std::env::temp_dir().join(format!("rlhps-instant-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut r = Recorder::open(&dir);
        r.rollout(2048, &[1.0, -2.0], true, false).unwrap();
        r.rollout(4096, &[5.0], false, false).unwrap();
        // A resumed attempt.
        let mut r = Recorder::open(&dir);
        r.rollout(6144, &[3.0, 4.0], false, true).unwrap();
        let back: InstantRewards =
            serde_json::from_str(&std::fs::read_to_string(dir.join(FILE)).unwrap()).unwrap();
        assert_eq!(
            back.initial,
            Some(Sample {
                step: 2048,
                rewards: vec![1.0, -2.0]
            })
        );
        assert_eq!(back.last.unwrap().rewards, vec![3.0, 4.0]);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn a_resumed_run_never_takes_its_first_rollout_for_the_start() {
        let dir = std::env::temp_dir().join(format!("rlhps-instant-r-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut r = Recorder::open(&dir);
        r.rollout(454_656, &[4.0], false, false).unwrap();
        r.rollout(1_000_000, &[5.0], false, true).unwrap();
        let back: InstantRewards =
            serde_json::from_str(&std::fs::read_to_string(dir.join(FILE)).unwrap()).unwrap();
        assert_eq!(back.initial, None);
        assert!(back.last.is_some());
        let _ = std::fs::remove_dir_all(&dir);
    }
}

//! The status files the processes write into a run folder (atomically, every few hundred ms), as
//! the structs they serialise: the labeler's [`LabelerStatus`] (`labeler-status.json`) and the
//! predictor's [`PredictorStatus`] (`predictor-status.json`). The processes write them; the agent,
//! the person's page, `rlhps-run status` and the experiment's summaries read them.
//! (The agent's own records, its pacing and its completion, are in [`crate::dir`].)

use std::collections::HashMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

/// What the labeler reports in `labeler-status.json`.
/// Every field defaults, so that a reader takes a file of an older build (or a partial one).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct LabelerStatus {
    /// Process id.
    pub pid: u32,
    /// Kind answering now.
    pub kind: String,
    /// The teacher its labels record (`perfect`, `stoc`, `custom:...`, `human`).
    #[serde(default)]
    pub teacher: String,
    /// Labels made in this run (all kinds, all labeler generations).
    pub labels_made: u64,
    /// A person answers now (kind human, or the estimator while its human base answers): the
    /// agent paces itself to the labels (`agent.pace = "auto"`).
    #[serde(default)]
    pub person: bool,
    /// Labels the schedule has due at the newest agent step.
    #[serde(default)]
    pub due: u64,
    /// The teacher wanted a pair and the pool had none left that was never asked (a paced agent
    /// then takes a rollout, which brings new clips: a person never waits on an agent that waits
    /// on them).
    #[serde(default)]
    pub out_of_pairs: bool,
    /// Labels sent but not yet acknowledged.
    pub pending: u64,
    /// Segments in the pool.
    pub pool: usize,
    /// Newest agent timestep seen.
    pub agent_step: u64,
    /// Segments refused since start (bad version, dimensions, NaN).
    pub rejected_segments: u64,
    /// Labels the predictor refused.
    pub rejected_labels: u64,
    /// Segments the teacher does not take (kind human: clips across an episode reset).
    #[serde(default)]
    pub skipped_across_reset: u64,
    /// Pairs a simulated teacher declined since start (its skip threshold; they use no budget).
    #[serde(default)]
    pub teacher_skipped: u64,
    /// The labeling page (kind human).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub url: Option<String>,
    /// Pairs rendered and waiting for the person (kind human).
    #[serde(default)]
    pub ready_pairs: usize,
    /// Pairs rendered since start (kind human).
    #[serde(default)]
    pub rendered_pairs: usize,
    /// Median and p99 ms from a pair's newer segment arriving to both clips ready (kind human).
    #[serde(default)]
    pub arrival_to_ready_ms: [f64; 2],
    /// Median and p99 ms from a pair's hand-over to the renderer to both clips ready.
    #[serde(default)]
    pub render_ms: [f64; 2],
    /// How much a person's answers to pairs shown again agree (kind human; none before a pair
    /// is answered twice).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agreement: Option<crate::agreement::Agreement>,
}

/// What the predictor reports in `predictor-status.json`.
/// Every field defaults, as [`LabelerStatus`]'s.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct PredictorStatus {
    /// Process id.
    pub pid: u32,
    /// Labels in the database.
    pub labels: u64,
    /// Labels per labeler kind.
    pub by_kind: HashMap<String, u64>,
    /// Labels per teacher (`perfect`, `stoc`, `human`...).
    #[serde(default)]
    pub by_teacher: HashMap<String, u64>,
    /// Messages refused since start (bad version, dimensions, NaN, z out of range...).
    pub rejected: u64,
    /// Resends recognised since start.
    pub duplicates: u64,
    /// Version of the latest published weights (0: none yet).
    pub weights_version: u64,
    /// Labels the latest weights were trained on.
    pub labels_trained_on: u64,
    /// Held-out accuracy of the latest weights.
    pub val_accuracy: Option<f64>,
}

/// Reads a status file (None: missing, being replaced, or not this struct).
pub fn read<T: serde::de::DeserializeOwned>(path: &Path) -> Option<T> {
    serde_json::from_str(&std::fs::read_to_string(path).ok()?).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn older_status_files_without_the_newer_fields_still_read() {
        // A labeler status of before teacher/person/due/page fields existed.
        let old = r#"{"pid": 7, "kind": "oracle", "labels_made": 3, "pending": 1, "pool": 9,
            "agent_step": 4096, "rejected_segments": 0, "rejected_labels": 0}"#;
        let s: LabelerStatus = serde_json::from_str(old).unwrap();
        assert_eq!((s.pid, s.labels_made, s.agent_step), (7, 3, 4096));
        assert!(!s.person && s.url.is_none() && s.teacher.is_empty());
        let old = r#"{"pid": 8, "labels": 40, "by_kind": {"oracle": 40}, "rejected": 0,
            "duplicates": 2, "weights_version": 5, "labels_trained_on": 38, "val_accuracy": 0.9}"#;
        let p: PredictorStatus = serde_json::from_str(old).unwrap();
        assert_eq!((p.labels, p.weights_version), (40, 5));
        assert!(p.by_teacher.is_empty());
    }
}

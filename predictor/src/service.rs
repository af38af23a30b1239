//! The predictor process: preferences in, each committed to SQLite before it is acked; the reward
//! ensemble trained on a thread of its own; weights out with history, re-published at start-up.
//! [`run`] is the loop; each turn is a few named steps of [`Predictor`].
//!
//! Run folder files: `preferences.sqlite` (the database), `reward_ensemble.safetensors` (the
//! latest published weights, see [`crate::weights`]) and `predictor-status.json` (counts for
//! `deploy/rlhps status` and the tests).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;

use anyhow::Context;
use tracing::{info, warn};

use rlhps_shared::config::RunConfig;
use rlhps_shared::reward_net::{LabeledPair, RewardNetSpec};
use rlhps_shared::wire::{self, AckStatus, WeightsHeader};

use crate::db::{DbError, InsertOutcome, PreferenceDb, StoredPreference};
use crate::ports::{Incoming, Ports};
use crate::trainer::{Trained, Training, to_pair};
pub use crate::weights::{SavedWeights, WEIGHTS_FILE, load_weights, save_weights, spec};

/// Database file in the run folder.
pub const DB_FILE: &str = rlhps_shared::dir::PREFERENCES_DB;
/// Status file in the run folder.
pub const STATUS_FILE: &str = rlhps_shared::dir::PREDICTOR_STATUS;

/// What the predictor reports in `predictor-status.json` (the struct its readers share).
pub use rlhps_shared::status::PredictorStatus as Status;

/// Runs the predictor of `run_dir` until `stop`.
pub fn run(run_dir: &Path, config: RunConfig, stop: &AtomicBool) -> anyhow::Result<()> {
    let (mut predictor, training) = Predictor::open(run_dir, config)?;
    std::thread::scope(|scope| -> anyhow::Result<()> {
        // Training runs beside the IPC loop; every stored label is handed to it.
        let trainer = scope.spawn(move || training.run(stop));
        let served = (|| -> anyhow::Result<()> {
            while !stop.load(Ordering::Relaxed) {
                predictor.ports.wait();
                let acked = predictor.receive_preferences()?;
                let published = predictor.poll_trainer()?;
                if acked || published {
                    predictor.write_status();
                }
                predictor.ports.refresh();
            }
            Ok(())
        })();
        predictor.close_training();
        let trained = trainer
            .join()
            .map_err(|_| anyhow::anyhow!("the training thread panicked"))?;
        served?;
        trained
    })?;
    // The training thread's last round (on the labels no round had trained on when the stop
    // came) is saved and published like every other, so the run folder's reward model and status
    // account for every stored label.
    predictor.poll_trainer()?;
    predictor.write_status();
    info!(
        labels = predictor.status.labels,
        rejected = predictor.status.rejected,
        "predictor stopped"
    );
    Ok(())
}

/// The predictor's state between loop turns.
pub struct Predictor {
    config: RunConfig,
    spec: RewardNetSpec,
    db: PreferenceDb,
    ports: Ports,
    /// Stored labels to the training thread (none once it is told to stop).
    labels: Option<mpsc::Sender<(u64, LabeledPair)>>,
    /// Weights back from the training thread.
    trained: mpsc::Receiver<Trained>,
    /// Version of the latest published weights.
    version: u64,
    weights_path: PathBuf,
    status: Status,
    status_path: PathBuf,
}

impl Predictor {
    /// Opens the database and the ports, re-publishes the latest saved weights and hands every
    /// stored label to the training thread's channel; returns what that thread starts from.
    pub fn open(run_dir: &Path, config: RunConfig) -> anyhow::Result<(Self, Training)> {
        let spec = spec(&config);
        let db = PreferenceDb::open(&run_dir.join(DB_FILE))?;
        let weights_path = run_dir.join(WEIGHTS_FILE);
        let saved = load_weights(&weights_path, &spec)?;
        let ports = Ports::open(run_dir, spec.param_count())?;
        let (labels_tx, labels_rx) = mpsc::channel();
        let (weights_tx, weights_rx) = mpsc::channel();
        let mut predictor = Self {
            config,
            spec,
            db,
            ports,
            labels: Some(labels_tx),
            trained: weights_rx,
            version: saved.as_ref().map_or(0, |w| w.version),
            weights_path,
            status: Status {
                pid: std::process::id(),
                ..Default::default()
            },
            status_path: run_dir.join(STATUS_FILE),
        };
        if let Some(w) = &saved {
            predictor.publish_weights(w)?;
            info!(
                version = w.version,
                labels = w.labels_trained_on,
                "re-published the latest weights"
            );
        }
        let existing = predictor.db.load_all()?;
        info!(labels = existing.len(), db = %run_dir.join(DB_FILE).display(), "predictor started");
        for p in &existing {
            match to_pair(p, predictor.config.predictor.reward_actions) {
                Ok(pair) => predictor.train_on(p.label_id, pair),
                Err(e) => warn!(
                    label = p.label_id,
                    "stored label unusable for training: {e:#}"
                ),
            }
        }
        predictor.count_labels()?;
        predictor.write_status();
        let training = Training {
            config: predictor.config.clone(),
            start: saved.map(|w| w.flat),
            labels: labels_rx,
            weights: weights_tx,
        };
        Ok((predictor, training))
    }

    /// Stores, acks or refuses every preference that arrived; true when any did.
    pub fn receive_preferences(&mut self) -> anyhow::Result<bool> {
        let (obs_dim, act_dim) = (self.config.reward_obs_dim(), self.config.dims().1);
        let mut changed = false;
        while let Some(incoming) = self.ports.next_preference() {
            changed = true;
            let stored = match incoming {
                Incoming::Decoded(p)
                    if p.obs_dim as usize == obs_dim && p.act_dim as usize == act_dim =>
                {
                    p
                }
                Incoming::Decoded(p) => {
                    let why = format!(
                        "clip dims {}x{} do not fit {} ({obs_dim}x{act_dim})",
                        p.obs_dim, p.act_dim, self.config.env
                    );
                    self.reject(p.label_id, &why);
                    continue;
                }
                Incoming::Malformed { label_id, why } => {
                    self.reject(label_id, &why);
                    continue;
                }
            };
            self.store_and_ack(&stored)?;
        }
        if changed {
            self.ports.notify_acks();
        }
        Ok(changed)
    }

    /// Commits a preference, then acks it (stored or duplicate): an acked label is always on
    /// disk. One the database refuses is rejected.
    fn store_and_ack(&mut self, stored: &StoredPreference) -> anyhow::Result<()> {
        let outcome = match self.db.insert(stored) {
            Ok(o) => o,
            Err(DbError::Invalid(msg)) => {
                self.reject(stored.label_id, &msg);
                return Ok(());
            }
            Err(e) => return Err(e).context("storing a preference"),
        };
        let ack = match outcome {
            InsertOutcome::Inserted => {
                self.count_inserted(stored);
                if let Ok(pair) = to_pair(stored, self.config.predictor.reward_actions) {
                    self.train_on(stored.label_id, pair);
                }
                AckStatus::Stored
            }
            InsertOutcome::Duplicate => {
                self.status.duplicates += 1;
                AckStatus::Duplicate
            }
        };
        if let Err(e) = self.ports.ack(stored.label_id, ack) {
            warn!("sending an ack: {e:?} (the labeler will resend; the label is stored)");
        }
        Ok(())
    }

    /// Counts and logs a refused label and acks it as rejected.
    fn reject(&mut self, label_id: u64, why: &str) {
        self.status.rejected += 1;
        warn!(label = label_id, "rejected: {why}");
        let _ = self.ports.ack(label_id, AckStatus::Rejected);
    }

    /// Hands a stored label to the training thread.
    fn train_on(&self, label_id: u64, pair: LabeledPair) {
        if let Some(tx) = &self.labels {
            let _ = tx.send((label_id, pair));
        }
    }

    /// Saves and publishes every round the training thread finished; true when any did.
    pub fn poll_trainer(&mut self) -> anyhow::Result<bool> {
        let mut changed = false;
        while let Ok(t) = self.trained.try_recv() {
            self.version += 1;
            let w = SavedWeights {
                version: self.version,
                labels_trained_on: t.labels,
                val_accuracy: t.val_accuracy,
                flat: t.flat,
            };
            save_weights(&self.weights_path, &self.spec, &w)?;
            self.publish_weights(&w)?;
            info!(
                version = self.version,
                labels = t.labels,
                "published weights"
            );
            changed = true;
        }
        Ok(changed)
    }

    /// Publishes `w` to the agent and the labeler and records it in the status.
    fn publish_weights(&mut self, w: &SavedWeights) -> anyhow::Result<()> {
        let header = WeightsHeader {
            magic: wire::MAGIC,
            version: wire::WIRE_VERSION,
            weights_version: w.version,
            labels_trained_on: w.labels_trained_on,
            val_accuracy: w.val_accuracy,
            robot: wire::robot_id(self.config.env),
            obs_dim: self.spec.obs_dim as u32,
            act_dim: self.spec.act_dim as u32,
            hidden: self.spec.hidden as u32,
            members: self.spec.members as u32,
            param_count: w.flat.len() as u32,
            reserved: 0,
        };
        self.ports.publish_weights(header, &w.flat)?;
        self.status.weights_version = w.version;
        self.status.labels_trained_on = w.labels_trained_on;
        self.status.val_accuracy = w
            .val_accuracy
            .is_finite()
            .then_some(f64::from(w.val_accuracy));
        Ok(())
    }

    /// The database's counts into the status: once at start; afterwards each insert adds itself
    /// ([`Self::count_inserted`]). Counting the table after every batch cost a scan of every row's
    /// overflow pages (the teacher column lies after the clips' blobs): at 1400 labels about 50k
    /// page reads a second, a third of a core.
    fn count_labels(&mut self) -> anyhow::Result<()> {
        self.status.labels = self.db.count()?;
        self.status.by_kind = self.db.counts_by_kind()?.into_iter().collect();
        self.status.by_teacher = self.db.counts_by_teacher()?.into_iter().collect();
        Ok(())
    }

    /// One newly stored label into the status's counts.
    fn count_inserted(&mut self, stored: &StoredPreference) {
        self.status.labels += 1;
        *self
            .status
            .by_kind
            .entry(stored.labeler_kind.clone())
            .or_default() += 1;
        *self
            .status
            .by_teacher
            .entry(stored.teacher.clone())
            .or_default() += 1;
    }

    /// Rewrites `predictor-status.json` (a failure is logged).
    pub fn write_status(&self) {
        if let Err(e) = rlhps_shared::files::write_json_atomic(&self.status_path, &self.status) {
            warn!("writing {}: {e}", self.status_path.display());
        }
    }

    /// Closes the label channel: the training thread's loop ends.
    fn close_training(&mut self) {
        self.labels = None;
    }
}

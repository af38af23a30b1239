//! The predictor process: preferences in, each committed to SQLite before it is acked; the reward
//! ensemble trained on a thread of its own; weights out with history, re-published at start-up.
//!
//! Run folder files: `preferences.sqlite` (the database), `reward_ensemble.safetensors` (the
//! latest published weights, a tensor per member and layer named `member.0.fc1.weight` ..., with
//! version and spec in its metadata; files of the older single `flat` tensor still load) and
//! `predictor-status.json` (counts for `deploy/rlhps status` and the tests).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::Context;
use candle_core::{Device, Tensor};
use iceoryx2::port::update_connections::UpdateConnections;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use tracing::{info, warn};

use rlhps_shared::config::RunConfig;
use rlhps_shared::reward_net::{
    Clip, EnsembleTrainer, LabelLoss, LabeledPair, RewardEnsemble, RewardNetSpec,
};
use rlhps_shared::services::{self, CONNECTION_REFRESH};
use rlhps_shared::wire::{self, Ack, AckStatus, PreferenceView, WeightsHeader};

use crate::db::{InsertOutcome, PreferenceDb, StoredPreference};

/// Database file in the run folder.
pub const DB_FILE: &str = "preferences.sqlite";
/// Latest weights in the run folder.
pub const WEIGHTS_FILE: &str = "reward_ensemble.safetensors";
/// Status file in the run folder.
pub const STATUS_FILE: &str = "predictor-status.json";

/// What the predictor reports in `predictor-status.json`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Status {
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

/// The reward-net sizes for the run's robot.
pub fn spec(config: &RunConfig) -> RewardNetSpec {
    let (obs_dim, act_dim, _) = config.dims();
    RewardNetSpec {
        obs_dim,
        act_dim,
        hidden: config.predictor.hidden,
        members: config.predictor.members,
    }
}

/// Published weights as saved beside the database.
pub struct SavedWeights {
    /// Version.
    pub version: u64,
    /// Labels trained on.
    pub labels_trained_on: u64,
    /// Validation accuracy (NaN if none).
    pub val_accuracy: f32,
    /// Flat parameters (as the wire carries them).
    pub flat: Vec<f32>,
}

/// Writes the latest weights atomically: one tensor per member and layer, named as
/// [`RewardNetSpec::named_shapes`] names them (`member.0.fc1.weight` ...), with version, labels,
/// accuracy and spec in the metadata.
pub fn save_weights(path: &Path, spec: &RewardNetSpec, w: &SavedWeights) -> anyhow::Result<()> {
    let mut tensors = Vec::new();
    let mut offset = 0;
    for (name, shape) in spec.named_shapes()? {
        let n: usize = shape.iter().product();
        let chunk = w
            .flat
            .get(offset..offset + n)
            .with_context(|| format!("{} weights for {spec:?}", w.flat.len()))?;
        tensors.push((name, Tensor::from_slice(chunk, shape, &Device::Cpu)?));
        offset += n;
    }
    anyhow::ensure!(
        offset == w.flat.len(),
        "{} weights for {spec:?}, which has {offset}",
        w.flat.len()
    );
    let meta = HashMap::from([
        ("version".to_string(), w.version.to_string()),
        (
            "labels_trained_on".to_string(),
            w.labels_trained_on.to_string(),
        ),
        ("val_accuracy".to_string(), w.val_accuracy.to_string()),
        ("spec".to_string(), serde_json::to_string(spec)?),
    ]);
    let tmp = path.with_extension("safetensors.tmp");
    safetensors::serialize_to_file(
        tensors.iter().map(|(n, t)| (n.as_str(), t)),
        Some(meta),
        &tmp,
    )
    .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, path).with_context(|| format!("renaming {}", tmp.display()))?;
    Ok(())
}

/// Reads the latest weights if they exist and fit `spec`: named tensors as [`save_weights`] writes
/// them, or a file of the older format with one unnamed `flat` tensor.
pub fn load_weights(path: &Path, spec: &RewardNetSpec) -> anyhow::Result<Option<SavedWeights>> {
    if !path.exists() {
        return Ok(None);
    }
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)?;
    let meta = header.metadata().clone().unwrap_or_default();
    let saved_spec: RewardNetSpec =
        serde_json::from_str(meta.get("spec").map(String::as_str).unwrap_or("null"))
            .with_context(|| format!("{} has no reward-net spec", path.display()))?;
    if &saved_spec != spec {
        warn!(path = %path.display(), "saved weights are for another net ({saved_spec:?}); ignoring them");
        return Ok(None);
    }
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
    let flat: Vec<f32> = match tensors.get("flat") {
        // Written before the tensors were named: one vector in flat order.
        Some(flat) => flat.to_vec1()?,
        None => {
            let mut flat = Vec::with_capacity(spec.param_count());
            for (name, shape) in spec.named_shapes()? {
                let t = tensors
                    .get(&name)
                    .with_context(|| format!("{} lacks tensor {name}", path.display()))?;
                anyhow::ensure!(
                    t.dims() == shape.as_slice(),
                    "{}: tensor {name} has shape {:?}, the spec's is {shape:?}",
                    path.display(),
                    t.dims()
                );
                flat.extend(t.flatten_all()?.to_vec1::<f32>()?);
            }
            flat
        }
    };
    let num = |k: &str| {
        meta.get(k)
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(0.0)
    };
    Ok(Some(SavedWeights {
        version: num("version") as u64,
        labels_trained_on: num("labels_trained_on") as u64,
        val_accuracy: num("val_accuracy") as f32,
        flat,
    }))
}

fn to_pair(p: &StoredPreference) -> anyhow::Result<LabeledPair> {
    let (len, o, a) = (p.len as usize, p.obs_dim as usize, p.act_dim as usize);
    let left = Clip::new(p.left_obs.clone(), p.left_act.clone(), len, o, a)?;
    let right = Clip::new(p.right_obs.clone(), p.right_act.clone(), len, o, a)?;
    Ok(LabeledPair::new(left, right, p.z)?)
}

fn is_validation(label_id: u64, val_fraction: f64) -> bool {
    // SplitMix64 of the id: a fixed, uniform split that survives restarts.
    let mut z = label_id.wrapping_add(0x9e37_79b9_7f4a_7c15);
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^= z >> 31;
    (z % 10_000) < (val_fraction * 10_000.0) as u64
}

/// Weights ready to publish.
struct Trained {
    flat: Vec<f32>,
    labels: u64,
    val_accuracy: f32,
}

/// The training thread: gathers labels, trains a round whenever new ones came, sends weights.
fn trainer_thread(
    config: RunConfig,
    start: Option<Vec<f32>>,
    labels_rx: mpsc::Receiver<(u64, LabeledPair)>,
    weights_tx: mpsc::Sender<Trained>,
    stop: &AtomicBool,
) -> anyhow::Result<()> {
    let p = &config.predictor;
    let spec = spec(&config);
    let loss = LabelLoss::from(p);
    let mut trainer = match start {
        Some(flat) => EnsembleTrainer::with_ensemble(
            RewardEnsemble::from_flat(spec.clone(), &flat)?,
            p.learning_rate,
            loss,
        )?,
        None => EnsembleTrainer::new(spec.clone(), config.seed, p.learning_rate, loss)?,
    };
    trainer.set_weight_decay(p.weight_decay)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0x7072_6564);
    let (mut train, mut val): (Vec<LabeledPair>, Vec<LabeledPair>) = (Vec::new(), Vec::new());
    while !stop.load(Ordering::Relaxed) {
        let mut new = 0u64;
        match labels_rx.recv_timeout(Duration::from_millis(100)) {
            Ok((id, pair)) => {
                new += 1;
                if is_validation(id, p.val_fraction) {
                    val.push(pair)
                } else {
                    train.push(pair)
                }
            }
            Err(mpsc::RecvTimeoutError::Timeout) => continue,
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        }
        while let Ok((id, pair)) = labels_rx.try_recv() {
            new += 1;
            if is_validation(id, p.val_fraction) {
                val.push(pair)
            } else {
                train.push(pair)
            }
        }
        let total = (train.len() + val.len()) as u64;
        if total < p.min_labels || train.is_empty() || new == 0 {
            continue;
        }
        let started = Instant::now();
        let refs: Vec<&LabeledPair> = train.iter().collect();
        let mut loss_value = f64::NAN;
        for _ in 0..p.epochs_per_round {
            loss_value = trainer.train_epoch(&refs, p.batch_size, &mut rng)?;
        }
        let val_refs: Vec<&LabeledPair> = val.iter().collect();
        let acc = if val_refs.is_empty() {
            f64::NAN
        } else {
            trainer.accuracy(&val_refs)?
        };
        info!(
            labels = total,
            train = train.len(),
            val = val.len(),
            loss = format!("{loss_value:.4}"),
            val_accuracy = format!("{acc:.3}"),
            trusted = trainer
                .trusted_share()
                .map_or_else(|| "all".to_string(), |t| format!("{t:.3}")),
            secs = format!("{:.2}", started.elapsed().as_secs_f64()),
            "trained a round"
        );
        if weights_tx
            .send(Trained {
                flat: trainer.to_flat()?,
                labels: total,
                val_accuracy: acc as f32,
            })
            .is_err()
        {
            break;
        }
    }
    Ok(())
}

fn stored_from(view: &PreferenceView<'_>) -> StoredPreference {
    let h = &view.header;
    StoredPreference {
        label_id: h.label_id,
        z: h.z,
        labeler_kind: view.kind.name().to_string(),
        teacher: view.teacher().to_string(),
        left_segment_id: h.left_segment_id,
        right_segment_id: h.right_segment_id,
        created_unix_ms: h.created_unix_ms,
        len: h.len,
        obs_dim: h.obs_dim,
        act_dim: h.act_dim,
        left_obs: view.left_obs.to_vec(),
        left_act: view.left_act.to_vec(),
        right_obs: view.right_obs.to_vec(),
        right_act: view.right_act.to_vec(),
    }
}

fn write_status(path: &Path, status: &Status) {
    if let Err(e) = rlhps_shared::files::write_json_atomic(path, status) {
        warn!("writing {}: {e}", path.display());
    }
}

/// Runs the predictor of `run_dir` until `stop`.
pub fn run(run_dir: &Path, config: RunConfig, stop: &AtomicBool) -> anyhow::Result<()> {
    let spec = spec(&config);
    let (obs_dim, act_dim, _) = config.dims();
    let mut db = PreferenceDb::open(&run_dir.join(DB_FILE))?;
    let weights_path: PathBuf = run_dir.join(WEIGHTS_FILE);
    let saved = load_weights(&weights_path, &spec)?;

    let node = services::node(run_dir, "predictor")?;
    let prefs = services::preferences(&node, run_dir)?;
    let sub = prefs
        .subscriber_builder()
        .buffer_size(services::PREFERENCE_BUFFER)
        .create()
        .map_err(|e| services::port_err("subscriber", "preferences", e))?;
    let pref_listener = services::events(&node, run_dir, "preferences")?
        .listener_builder()
        .create()
        .map_err(|e| services::port_err("listener", "preferences", e))?;
    let acks = services::acks(&node, run_dir)?;
    let ack_pub = acks
        .publisher_builder()
        .create()
        .map_err(|e| services::port_err("publisher", "acks", e))?;
    let ack_notifier = services::events(&node, run_dir, "acks")?
        .notifier_builder()
        .create()
        .map_err(|e| services::port_err("notifier", "acks", e))?;
    let weights = services::reward_weights(&node, run_dir)?;
    let weights_pub = weights
        .publisher_builder()
        .initial_max_slice_len(spec.param_count())
        .create()
        .map_err(|e| services::port_err("publisher", "reward-weights", e))?;
    let weights_notifier = services::events(&node, run_dir, "reward-weights")?
        .notifier_builder()
        .create()
        .map_err(|e| services::port_err("notifier", "reward-weights", e))?;

    let mut status = Status {
        pid: std::process::id(),
        ..Default::default()
    };
    let publish = |w: &SavedWeights| -> anyhow::Result<()> {
        let header = WeightsHeader {
            magic: wire::MAGIC,
            version: wire::WIRE_VERSION,
            weights_version: w.version,
            labels_trained_on: w.labels_trained_on,
            val_accuracy: w.val_accuracy,
            robot: wire::robot_id(config.env),
            obs_dim: obs_dim as u32,
            act_dim: act_dim as u32,
            hidden: spec.hidden as u32,
            members: spec.members as u32,
            param_count: w.flat.len() as u32,
            reserved: 0,
        };
        let mut sample = weights_pub
            .loan_slice_uninit(w.flat.len())
            .map_err(|e| services::send_err("reward-weights", e))?;
        *sample.user_header_mut() = header;
        sample
            .write_from_slice(&w.flat)
            .send()
            .map_err(|e| services::send_err("reward-weights", e))?;
        let _ = weights_notifier.notify();
        Ok(())
    };
    if let Some(w) = &saved {
        publish(w)?;
        status.weights_version = w.version;
        status.labels_trained_on = w.labels_trained_on;
        status.val_accuracy = w
            .val_accuracy
            .is_finite()
            .then_some(f64::from(w.val_accuracy));
        info!(
            version = w.version,
            labels = w.labels_trained_on,
            "re-published the latest weights"
        );
    }
    let mut version = saved.as_ref().map_or(0, |w| w.version);

    // Training runs beside the IPC loop; every stored label is handed to it.
    let (labels_tx, labels_rx) = mpsc::channel();
    let (weights_tx, weights_rx) = mpsc::channel();
    let existing = db.load_all()?;
    info!(labels = existing.len(), db = %run_dir.join(DB_FILE).display(), "predictor started");
    for p in &existing {
        match to_pair(p) {
            Ok(pair) => {
                let _ = labels_tx.send((p.label_id, pair));
            }
            Err(e) => warn!(
                label = p.label_id,
                "stored label unusable for training: {e:#}"
            ),
        }
    }
    status.labels = db.count()?;
    status.by_kind = db.counts_by_kind()?.into_iter().collect();
    status.by_teacher = db.counts_by_teacher()?.into_iter().collect();
    let status_path = run_dir.join(STATUS_FILE);
    write_status(&status_path, &status);

    std::thread::scope(|scope| -> anyhow::Result<()> {
        let start = saved.map(|w| w.flat);
        let cfg = config.clone();
        let trainer = scope.spawn(move || trainer_thread(cfg, start, labels_rx, weights_tx, stop));
        let mut last_refresh = Instant::now();
        let result = (|| -> anyhow::Result<()> {
            while !stop.load(Ordering::Relaxed) {
                let _ = pref_listener.timed_wait(|_| {}, CONNECTION_REFRESH);
                let mut changed = false;
                loop {
                    let sample = match sub.receive() {
                        Ok(Some(s)) => s,
                        Ok(None) => break,
                        Err(e) => {
                            warn!("receiving a preference: {e:?}");
                            break;
                        }
                    };
                    let header = *sample.user_header();
                    let view = match header.decode(sample.payload()) {
                        Ok(v)
                            if v.header.obs_dim as usize == obs_dim
                                && v.header.act_dim as usize == act_dim =>
                        {
                            v
                        }
                        Ok(v) => {
                            status.rejected += 1;
                            warn!(
                                label = header.label_id,
                                "rejected: clip dims {}x{} do not fit {} ({obs_dim}x{act_dim})",
                                v.header.obs_dim,
                                v.header.act_dim,
                                config.env
                            );
                            let _ =
                                ack_pub.send_copy(Ack::new(header.label_id, AckStatus::Rejected));
                            changed = true;
                            continue;
                        }
                        Err(e) => {
                            status.rejected += 1;
                            warn!(label = header.label_id, "rejected: {e}");
                            let _ =
                                ack_pub.send_copy(Ack::new(header.label_id, AckStatus::Rejected));
                            changed = true;
                            continue;
                        }
                    };
                    let stored = stored_from(&view);
                    drop(sample);
                    // Commit first, ack after: an acked label is always on disk.
                    let outcome = match db.insert(&stored) {
                        Ok(o) => o,
                        Err(crate::db::DbError::Invalid(msg)) => {
                            status.rejected += 1;
                            warn!(label = stored.label_id, "rejected: {msg}");
                            let _ =
                                ack_pub.send_copy(Ack::new(stored.label_id, AckStatus::Rejected));
                            changed = true;
                            continue;
                        }
                        Err(e) => return Err(e).context("storing a preference"),
                    };
                    let ack = match outcome {
                        InsertOutcome::Inserted => {
                            if let Ok(pair) = to_pair(&stored) {
                                let _ = labels_tx.send((stored.label_id, pair));
                            }
                            AckStatus::Stored
                        }
                        InsertOutcome::Duplicate => {
                            status.duplicates += 1;
                            AckStatus::Duplicate
                        }
                    };
                    if let Err(e) = ack_pub.send_copy(Ack::new(stored.label_id, ack)) {
                        warn!(
                            "sending an ack: {e:?} (the labeler will resend; the label is stored)"
                        );
                    }
                    changed = true;
                }
                if changed {
                    let _ = ack_notifier.notify();
                    status.labels = db.count()?;
                    status.by_kind = db.counts_by_kind()?.into_iter().collect();
                    status.by_teacher = db.counts_by_teacher()?.into_iter().collect();
                }
                while let Ok(t) = weights_rx.try_recv() {
                    version += 1;
                    let w = SavedWeights {
                        version,
                        labels_trained_on: t.labels,
                        val_accuracy: t.val_accuracy,
                        flat: t.flat,
                    };
                    save_weights(&weights_path, &spec, &w)?;
                    publish(&w)?;
                    status.weights_version = version;
                    status.labels_trained_on = t.labels;
                    status.val_accuracy = t
                        .val_accuracy
                        .is_finite()
                        .then_some(f64::from(t.val_accuracy));
                    info!(version, labels = t.labels, "published weights");
                    changed = true;
                }
                if changed {
                    write_status(&status_path, &status);
                }
                if last_refresh.elapsed() >= CONNECTION_REFRESH {
                    // History reaches late subscribers only on update_connections().
                    let _ = weights_pub.update_connections();
                    last_refresh = Instant::now();
                }
            }
            Ok(())
        })();
        drop(labels_tx);
        let trained = trainer
            .join()
            .map_err(|_| anyhow::anyhow!("the training thread panicked"))?;
        result?;
        trained
    })?;
    write_status(&status_path, &status);
    info!(
        labels = status.labels,
        rejected = status.rejected,
        "predictor stopped"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch folder, removed on drop.
    struct TempDir(PathBuf);

    impl TempDir {
        fn new(name: &str) -> Self {
            let dir = std::env::temp_dir().join(format!(
                "rlhps-weights-test-{name}-{}-{}",
                std::process::id(),
                std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .unwrap()
                    .as_nanos()
            ));
            std::fs::create_dir_all(&dir).unwrap();
            Self(dir)
        }
    }

    impl Drop for TempDir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }

    fn weights(spec: &RewardNetSpec) -> SavedWeights {
        SavedWeights {
            version: 7,
            labels_trained_on: 120,
            val_accuracy: 0.75,
            flat: RewardEnsemble::new(spec.clone(), 3)
                .unwrap()
                .to_flat()
                .unwrap(),
        }
    }

    fn spec(members: usize) -> RewardNetSpec {
        RewardNetSpec {
            obs_dim: 3,
            act_dim: 2,
            hidden: 4,
            members,
        }
    }

    #[test]
    fn weights_are_saved_as_named_tensors_and_load_back() {
        let tmp = TempDir::new("named");
        let path = tmp.0.join(WEIGHTS_FILE);
        let s = spec(2);
        let w = weights(&s);
        save_weights(&path, &s, &w).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let file = safetensors::SafeTensors::deserialize(&bytes).unwrap();
        let mut names = file.names();
        names.sort();
        let mut expected: Vec<String> = s
            .named_shapes()
            .unwrap()
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        expected.sort();
        assert_eq!(names, expected.iter().collect::<Vec<_>>());
        let fc1 = file.tensor("member.1.fc1.weight").unwrap();
        assert_eq!(fc1.shape(), [4, 5]);
        // Member 1's fc1 weight is the flat vector's slice after member 0.
        let start = s.member_param_count();
        let values: Vec<f32> = fc1
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        assert_eq!(values, w.flat[start..start + 20]);

        let back = load_weights(&path, &s).unwrap().unwrap();
        assert_eq!(back.flat, w.flat);
        assert_eq!(
            (back.version, back.labels_trained_on, back.val_accuracy),
            (7, 120, 0.75)
        );
        // Another net's file is ignored; a missing file is none.
        assert!(load_weights(&path, &spec(3)).unwrap().is_none());
        assert!(load_weights(&tmp.0.join("none"), &s).unwrap().is_none());
        // Weights of the wrong length are refused before anything is written.
        let mut short = weights(&s);
        short.flat.pop();
        assert!(save_weights(&tmp.0.join("short"), &s, &short).is_err());
        assert!(!tmp.0.join("short").exists());
    }

    #[test]
    fn weights_of_the_older_flat_format_still_load() {
        let tmp = TempDir::new("flat");
        let path = tmp.0.join(WEIGHTS_FILE);
        let s = spec(2);
        let w = weights(&s);
        // As the predictor wrote them before the tensors were named.
        let t = Tensor::from_slice(&w.flat, w.flat.len(), &Device::Cpu).unwrap();
        let meta = HashMap::from([
            ("version".to_string(), "4".to_string()),
            ("labels_trained_on".to_string(), "60".to_string()),
            ("val_accuracy".to_string(), "0.5".to_string()),
            ("spec".to_string(), serde_json::to_string(&s).unwrap()),
        ]);
        safetensors::serialize_to_file([("flat", &t)], Some(meta), &path).unwrap();
        let back = load_weights(&path, &s).unwrap().unwrap();
        assert_eq!(back.flat, w.flat);
        assert_eq!(
            (back.version, back.labels_trained_on, back.val_accuracy),
            (4, 60, 0.5)
        );
        // And a named file with a tensor of the wrong shape is an error, not a silent misread.
        let named = tmp.0.join("named.safetensors");
        save_weights(&named, &s, &w).unwrap();
        let bytes = std::fs::read(&named).unwrap();
        let file = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu).unwrap();
        let mut tensors: Vec<(String, Tensor)> = file.into_iter().collect();
        for (name, t) in &mut tensors {
            if name == "member.0.fc2.weight" {
                *t = t.flatten_all().unwrap();
            }
        }
        let (_, header) = safetensors::SafeTensors::read_metadata(&bytes).unwrap();
        safetensors::serialize_to_file(
            tensors.iter().map(|(n, t)| (n.as_str(), t)),
            header.metadata().clone(),
            &named,
        )
        .unwrap();
        let err = load_weights(&named, &s).err().unwrap().to_string();
        assert!(err.contains("member.0.fc2.weight"), "{err}");
    }
}

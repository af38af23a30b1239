//! A reward ensemble on disk (`reward_ensemble.safetensors` in the run folder): the predictor
//! saves its latest published weights atomically after every round and loads them at start-up to
//! publish them again; an agent trained on a frozen reward (`agent.reward_weights`) loads one
//! at start ([`load_frozen`]).
//!
//! The file holds a tensor per member and layer named `member.0.fc1.weight` ..., with version,
//! labels, accuracy and spec in its metadata; files of the older single `flat` tensor still load.

use std::collections::HashMap;
use std::path::Path;

use anyhow::Context;
use candle_core::{Device, Tensor};
use tracing::warn;

use super::RewardNetSpec;

/// Latest weights in the run folder.
pub const WEIGHTS_FILE: &str = crate::dir::REWARD_WEIGHTS;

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
/// them, or a file of the older format with one unnamed `flat` tensor. Weights of another net are
/// ignored with a warning (the predictor then starts afresh).
pub fn load_weights(path: &Path, spec: &RewardNetSpec) -> anyhow::Result<Option<SavedWeights>> {
    if !path.exists() {
        return Ok(None);
    }
    let raw = read(path)?;
    if &raw.spec != spec {
        warn!(path = %path.display(), "saved weights are for another net ({:?}); ignoring them", raw.spec);
        return Ok(None);
    }
    weights_of(path, &raw).map(Some)
}

/// Reads the weights an agent trains on as a frozen reward (`agent.reward_weights`): the file
/// must exist and hold the net `spec` describes, else an error that names the fix.
pub fn load_frozen(path: &Path, spec: &RewardNetSpec) -> anyhow::Result<SavedWeights> {
    anyhow::ensure!(
        path.is_file(),
        "agent.reward_weights: {} is not a file; point it at a run folder's {WEIGHTS_FILE}",
        path.display()
    );
    let raw = read(path)?;
    anyhow::ensure!(
        &raw.spec == spec,
        "agent.reward_weights: {} holds a reward net {:?}, this run's config describes {spec:?}; \
         give this run the [predictor] settings (hidden, members, activation, \
         action_squares) and the robot of the run that saved the file",
        path.display(),
        raw.spec
    );
    weights_of(path, &raw)
}

/// A file's bytes, its metadata and the spec it was saved for.
struct Raw {
    bytes: Vec<u8>,
    meta: HashMap<String, String>,
    spec: RewardNetSpec,
}

fn read(path: &Path) -> anyhow::Result<Raw> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
        .with_context(|| format!("{} is not a safetensors file", path.display()))?;
    let meta = header.metadata().clone().unwrap_or_default();
    let spec: RewardNetSpec =
        serde_json::from_str(meta.get("spec").map(String::as_str).unwrap_or("null"))
            .with_context(|| format!("{} has no reward-net spec", path.display()))?;
    Ok(Raw { bytes, meta, spec })
}

/// The weights of a file read by [`read`] (its spec checked by the caller).
fn weights_of(path: &Path, raw: &Raw) -> anyhow::Result<SavedWeights> {
    let (spec, meta) = (&raw.spec, &raw.meta);
    let tensors = candle_core::safetensors::load_buffer(&raw.bytes, &Device::Cpu)?;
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
    Ok(SavedWeights {
        version: num("version") as u64,
        labels_trained_on: num("labels_trained_on") as u64,
        val_accuracy: num("val_accuracy") as f32,
        flat,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    use crate::reward_net::RewardEnsemble;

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
            activation: Default::default(),
            action_squares: false,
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
    fn a_frozen_reward_loads_only_from_a_file_of_the_runs_net() {
        let tmp = TempDir::new("frozen");
        let path = tmp.0.join(WEIGHTS_FILE);
        let s = spec(2);
        let missing = load_frozen(&path, &s).err().unwrap().to_string();
        assert!(
            missing.contains("agent.reward_weights") && missing.contains(WEIGHTS_FILE),
            "{missing}"
        );
        let w = weights(&s);
        save_weights(&path, &s, &w).unwrap();
        let back = load_frozen(&path, &s).unwrap();
        assert_eq!((back.flat, back.version), (w.flat, 7));
        // Another net's file is an error naming the settings to match, not a silent fresh start.
        let other = load_frozen(&path, &spec(3)).err().unwrap().to_string();
        assert!(
            other.contains("members: 2") && other.contains("[predictor]"),
            "{other}"
        );
        std::fs::write(tmp.0.join("junk"), b"not a tensor file").unwrap();
        let junk = load_frozen(&tmp.0.join("junk"), &s)
            .err()
            .unwrap()
            .to_string();
        assert!(junk.contains("not a safetensors file"), "{junk}");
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

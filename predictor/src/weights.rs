//! The latest published weights on disk (`reward_ensemble.safetensors` in the run folder): saved
//! atomically after every round, loaded at start-up so the predictor re-publishes them.
//!
//! The file holds a tensor per member and layer named `member.0.fc1.weight` ..., with version,
//! labels, accuracy and spec in its metadata; files of the older single `flat` tensor still load.

use std::collections::HashMap;
use std::path::Path;

use anyhow::Context;
use candle_core::{Device, Tensor};
use tracing::warn;

use rlhps_shared::config::RunConfig;
use rlhps_shared::reward_net::RewardNetSpec;

/// The reward-net sizes for the run's robot.
pub fn spec(config: &RunConfig) -> RewardNetSpec {
    RewardNetSpec::of_run(config)
}

/// Latest weights in the run folder.
pub const WEIGHTS_FILE: &str = rlhps_shared::dir::REWARD_WEIGHTS;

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

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    use rlhps_shared::reward_net::RewardEnsemble;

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

//! Checkpoints: one safetensors file per run holding the policy and value nets
//! (`actor.*`, `critic.*`), Adam's moments (`optim.m.*`, `optim.v.*`), the normalisers
//! (`obs_norm.mean|var`, `reward_norm.mean|var`, f64), and, as JSON in the header metadata
//! (`rlhps.state`), the scalar state: counters, the env mid-episode, the generators. Resuming
//! from it continues the run exactly as if it had not stopped.
//!
//! Written to a temporary file and renamed, so a kill at any moment leaves the previous
//! checkpoint or the new one, never half of one.

use std::collections::HashMap;
use std::path::Path;

use anyhow::{Context, bail};
use candle_core::{DType, Device, Tensor};

use crate::ppo::{ScalarState, Trainer};

/// The format tag; a checkpoint with another tag is refused.
pub const FORMAT: &str = "rlhps-agent-checkpoint/1";

/// File name inside a run folder.
pub const FILE: &str = rlhps_shared::dir::CHECKPOINT;

/// Writes `trainer`'s whole state to `path` atomically.
pub fn save(trainer: &Trainer, path: &Path) -> anyhow::Result<()> {
    let mut tensors: Vec<(String, Tensor)> = Vec::new();
    for (i, (name, var)) in trainer.policy.named_vars().into_iter().enumerate() {
        let shape = var.shape().clone();
        tensors.push((
            format!("optim.m.{name}"),
            Tensor::from_slice(&trainer.adam.m[i], &shape, &Device::Cpu)?,
        ));
        tensors.push((
            format!("optim.v.{name}"),
            Tensor::from_slice(&trainer.adam.v[i], &shape, &Device::Cpu)?,
        ));
        tensors.push((name, var.as_tensor().clone()));
    }
    let f64s = |v: &[f64]| Tensor::from_slice(v, v.len(), &Device::Cpu);
    tensors.push(("obs_norm.mean".into(), f64s(&trainer.obs_norm.rms.mean)?));
    tensors.push(("obs_norm.var".into(), f64s(&trainer.obs_norm.rms.var)?));
    tensors.push((
        "reward_norm.mean".into(),
        f64s(&trainer.reward_norm.rms.mean)?,
    ));
    tensors.push((
        "reward_norm.var".into(),
        f64s(&trainer.reward_norm.rms.var)?,
    ));
    let metadata = HashMap::from([
        ("format".to_string(), FORMAT.to_string()),
        (
            "rlhps.state".to_string(),
            serde_json::to_string(&trainer.scalar_state())?,
        ),
        ("rlhps.config".to_string(), trainer.config.to_toml()),
    ]);
    let tmp = path.with_extension("safetensors.tmp");
    safetensors::serialize_to_file(
        tensors.iter().map(|(k, t)| (k.as_str(), t)),
        Some(metadata),
        &tmp,
    )
    .with_context(|| format!("writing checkpoint {}", tmp.display()))?;
    std::fs::rename(&tmp, path)
        .with_context(|| format!("renaming {} to {}", tmp.display(), path.display()))?;
    Ok(())
}

/// The metadata and tensors of a checkpoint file.
pub struct Loaded {
    /// Header metadata.
    pub metadata: HashMap<String, String>,
    /// Every tensor by name.
    pub tensors: HashMap<String, Tensor>,
}

/// Reads a checkpoint file, checking its format tag.
pub fn read(path: &Path) -> anyhow::Result<Loaded> {
    let bytes = std::fs::read(path).with_context(|| {
        format!(
            "reading checkpoint {}: train the run first, or check --run",
            path.display()
        )
    })?;
    let (_, header) = safetensors::SafeTensors::read_metadata(&bytes)
        .with_context(|| format!("{} is not a safetensors file", path.display()))?;
    let metadata = header.metadata().clone().unwrap_or_default();
    match metadata.get("format") {
        Some(f) if f == FORMAT => {}
        other => bail!(
            "{} has checkpoint format {:?}, this build reads {FORMAT:?}: resume it with the build that wrote it",
            path.display(),
            other
        ),
    }
    let tensors = candle_core::safetensors::load_buffer(&bytes, &Device::Cpu)?;
    Ok(Loaded { metadata, tensors })
}

fn take(
    tensors: &HashMap<String, Tensor>,
    name: &str,
    like: Option<&Tensor>,
) -> anyhow::Result<Tensor> {
    let t = tensors
        .get(name)
        .with_context(|| format!("checkpoint lacks tensor {name}"))?;
    if let Some(like) = like
        && t.shape() != like.shape()
    {
        bail!(
            "checkpoint tensor {name} has shape {:?}, the network needs {:?}: resume with the run's own config",
            t.dims(),
            like.dims()
        );
    }
    Ok(t.clone())
}

/// Loads the policy and value nets only (evaluation).
pub fn load_policy(trainer: &mut Trainer, loaded: &Loaded) -> anyhow::Result<()> {
    for (name, var) in trainer.policy.named_vars() {
        var.set(&take(&loaded.tensors, &name, Some(var.as_tensor()))?.to_dtype(DType::F32)?)?;
    }
    let f64s = |name: &str| -> anyhow::Result<Vec<f64>> {
        Ok(take(&loaded.tensors, name, None)?.to_vec1::<f64>()?)
    };
    trainer.obs_norm.rms.mean = f64s("obs_norm.mean")?;
    trainer.obs_norm.rms.var = f64s("obs_norm.var")?;
    anyhow::ensure!(
        trainer.obs_norm.rms.mean.len() == trainer.env.obs_dim(),
        "checkpoint normaliser has {} coordinates, the env observes {}: evaluate with the run's own config",
        trainer.obs_norm.rms.mean.len(),
        trainer.env.obs_dim()
    );
    trainer.reward_norm.rms.mean = f64s("reward_norm.mean")?;
    trainer.reward_norm.rms.var = f64s("reward_norm.var")?;
    Ok(())
}

/// Loads everything: the run continues exactly where the checkpoint was written.
pub fn load(trainer: &mut Trainer, loaded: &Loaded) -> anyhow::Result<()> {
    load_policy(trainer, loaded)?;
    for (i, (name, var)) in trainer.policy.named_vars().into_iter().enumerate() {
        let m = take(
            &loaded.tensors,
            &format!("optim.m.{name}"),
            Some(var.as_tensor()),
        )?;
        let v = take(
            &loaded.tensors,
            &format!("optim.v.{name}"),
            Some(var.as_tensor()),
        )?;
        trainer.adam.m[i] = m.flatten_all()?.to_vec1()?;
        trainer.adam.v[i] = v.flatten_all()?.to_vec1()?;
    }
    let vars: Vec<_> = trainer
        .policy
        .named_vars()
        .into_iter()
        .map(|(_, v)| v)
        .collect();
    trainer.adam.resync(&vars)?;
    let state = loaded
        .metadata
        .get("rlhps.state")
        .context("checkpoint lacks its scalar state (rlhps.state)")?;
    let state: ScalarState =
        serde_json::from_str(state).context("checkpoint scalar state is malformed")?;
    trainer.restore_scalars(state)
}

//! A three-process run under `deploy/rlhps run --detach`, as the benchmarks that time a real run
//! start and stop it.

use std::path::Path;
use std::process::Command;

use anyhow::bail;

/// Starts the run folder `run` of config `config` with the binaries of `bin_dir`, detached.
pub fn start(repo: &Path, bin_dir: &Path, run: &Path, config: &Path) -> anyhow::Result<()> {
    start_with(repo, bin_dir, run, config, &[])
}

/// [`start`] with extra environment variables for the run's processes.
pub fn start_with(
    repo: &Path,
    bin_dir: &Path,
    run: &Path,
    config: &Path,
    envs: &[(&str, &str)],
) -> anyhow::Result<()> {
    let out = Command::new(repo.join("deploy/rlhps"))
        .envs(envs.iter().copied())
        .args(["run", "--run"])
        .arg(run)
        .arg("--config")
        .arg(config)
        .arg("--detach")
        .env("RLHPS_BIN_DIR", bin_dir)
        .output()?;
    if !out.status.success() {
        bail!(
            "deploy/rlhps run failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    Ok(())
}

/// Stops it (`deploy/rlhps stop`); a run already gone is no error.
pub fn stop(repo: &Path, bin_dir: &Path, run: &Path) {
    let _ = Command::new(repo.join("deploy/rlhps"))
        .arg("stop")
        .arg(run)
        .env("RLHPS_BIN_DIR", bin_dir)
        .output();
}

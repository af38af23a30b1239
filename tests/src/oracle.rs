//! Gymnasium 1.4.0, run from `.deps/venv` by `oracle/gymnasium_oracle.py`, as the reference the
//! Rust environments are checked against. One JSON request in, one JSON answer out.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use anyhow::{Context, bail};
use serde_json::Value;

/// The oracle virtualenv's Python (`RLHPS_VENV_PYTHON` overrides).
pub fn python() -> PathBuf {
    if let Some(p) = std::env::var_os("RLHPS_VENV_PYTHON") {
        return PathBuf::from(p);
    }
    let deps = option_env!("RLHPS_DEPS_DIR").unwrap_or(".deps");
    PathBuf::from(deps).join("venv").join("bin").join("python")
}

/// The oracle script shipped beside this crate.
pub fn script() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("oracle")
        .join("gymnasium_oracle.py")
}

/// Sends `request` to the Gymnasium oracle and returns its answer.
pub fn ask(request: &Value) -> anyhow::Result<Value> {
    ask_script(&script(), request)
}

/// Sends `request` to the oracle script `oracle/<name>` (run in the oracle virtualenv).
pub fn ask_named(name: &str, request: &Value) -> anyhow::Result<Value> {
    ask_script(
        &PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("oracle")
            .join(name),
        request,
    )
}

fn ask_script(script: &std::path::Path, request: &Value) -> anyhow::Result<Value> {
    // Absolute: the oracle runs in another working directory.
    let python = std::path::absolute(python())?;
    if !python.is_file() {
        bail!(
            "the Gymnasium oracle {} is missing: run `deploy/rlhps setup`",
            python.display()
        );
    }
    let mut child = Command::new(&python)
        .arg(script)
        // MuJoCo's Python bindings write warnings to MUJOCO_LOG.TXT in the working directory.
        .current_dir(std::env::temp_dir())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {}", python.display()))?;
    let body = serde_json::to_vec(request)?;
    child
        .stdin
        .take()
        .context("oracle stdin")?
        .write_all(&body)
        .context("writing the oracle request")?;
    let out = child.wait_with_output().context("waiting for the oracle")?;
    if !out.status.success() {
        bail!(
            "the oracle {} failed ({}): {}",
            script.display(),
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
    }
    serde_json::from_slice(&out.stdout).context("parsing the oracle answer")
}

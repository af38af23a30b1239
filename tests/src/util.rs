//! Finding the real binaries and giving each test its own folder.

use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// A release or debug binary of the workspace, beside the test executable's profile folder
/// (`target/<profile>/deps/<test>` -> `target/<profile>/<name>`). `deploy/rlhps test` builds the
/// binaries before it runs the tests.
pub fn bin(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("target/<profile>/deps");
    let path = profile_dir.join(name);
    assert!(
        path.is_file(),
        "{} is missing: build the binaries first (`cargo build --release --workspace --bins`, as `deploy/rlhps test` does)",
        path.display()
    );
    path
}

/// A fresh, empty folder for one test: unique per process and call.
pub fn test_dir(name: &str) -> PathBuf {
    let n = COUNTER.fetch_add(1, Ordering::SeqCst);
    let dir = std::env::temp_dir().join(format!("rlhps-test-{}-{name}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("creating the test folder");
    dir
}

/// One row of an agent's `metrics.csv`.
#[derive(Debug, Clone, PartialEq)]
pub struct MetricRow {
    /// Environment step.
    pub step: u64,
    /// Metric key.
    pub key: String,
    /// Value.
    pub value: f64,
}

/// Reads `metrics.csv` (columns global_step, wall_time, key, value) through the product's own
/// reader (`rlhps_run::metrics`): whole lines only.
pub fn read_metrics(path: &std::path::Path) -> Vec<MetricRow> {
    let text =
        std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    rlhps_shared::metrics::rows(&text)
        .map(|r| MetricRow {
            step: r.step,
            key: r.key.to_string(),
            value: r.value,
        })
        .collect()
}

/// Runs the real `rlhps-agent` with `args` (one candle thread), waiting for it.
pub fn agent(args: &[&str]) -> std::process::Output {
    std::process::Command::new(bin("rlhps-agent"))
        .args(args)
        .env("RAYON_NUM_THREADS", "1")
        .output()
        .expect("running rlhps-agent")
}

/// `out`, after asserting that its process succeeded (its stderr in the failure).
pub fn ok(out: std::process::Output) -> std::process::Output {
    assert!(
        out.status.success(),
        "rlhps-agent failed: {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

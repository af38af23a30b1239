//! The one log set-up of every RLHPS-rs binary: `tracing` to stderr, filtered by `RUST_LOG`
//! (default the level the binary names), colours only on a terminal so that a run's log files
//! (`logs/<process>.log`) hold no escape codes.

use std::io::IsTerminal;

/// Installs the global subscriber; `default_level` applies when `RUST_LOG` is unset or invalid
/// (`"info"` for the processes, `"warn"` for tools whose output is their stdout).
pub fn init(default_level: &str) {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| default_level.into()),
        )
        .with_ansi(std::io::stderr().is_terminal())
        .with_writer(std::io::stderr)
        .init();
}

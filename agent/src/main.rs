//! `rlhps-agent`: PPO on a MuJoCo robot (`train`), and evaluation of a saved policy (`eval`).
use clap::Parser;

use rlhps_agent::train::{Cli, Exit, run_cli};

fn main() -> std::process::ExitCode {
    rlhps_agent::pin_candle_threads();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        // No colour codes in the run's log files (logs/<name>.log); colours on a terminal.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_writer(std::io::stderr)
        .init();
    match run_cli(Cli::parse()) {
        Ok(Exit::Done) => std::process::ExitCode::SUCCESS,
        Ok(Exit::Stopped) => std::process::ExitCode::from(rlhps_shared::dir::EXIT_STOPPED),
        Err(e) => {
            tracing::error!("{e:#}");
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

//! `rlhps-agent`: PPO on a MuJoCo robot (`train`), and evaluation of a saved policy (`eval`).
use clap::Parser;

use rlhps_agent::train::{Cli, Exit, run_cli};

fn main() -> std::process::ExitCode {
    rlhps_agent::pin_candle_threads();
    rlhps_shared::logging::init("info");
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

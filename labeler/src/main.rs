//! `rlhps-labeler`: answers preferences between pairs of the agent's segments. Part of the
//! three-process pipeline started by `deploy/rlhps run`; `deploy/rlhps swap-labeler` replaces it.
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::Parser;

use rlhps_shared::config::RunConfig;
use rlhps_shared::wire::LabelerKind;

/// rlhps-labeler: pairs segments and answers preferences (oracle, scaled).
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// Run folder (holds config.toml).
    #[arg(long)]
    run: PathBuf,
    /// Labeler kind, overriding the config: oracle (RLHP) or scaled (RLHPS).
    #[arg(long)]
    kind: Option<String>,
}

fn parse_kind(s: &str) -> anyhow::Result<LabelerKind> {
    LabelerKind::ALL
        .into_iter()
        .find(|k| k.name() == s)
        .with_context(|| format!("unknown labeler kind '{s}': choose oracle or scaled"))
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let result = (|| {
        let config = RunConfig::load(&args.run.join("config.toml"))
            .context("the run folder needs its config.toml (deploy/rlhps run writes it)")?;
        let kind = match &args.kind {
            Some(k) => parse_kind(k)?,
            None => config.labeler.kind,
        };
        let stop = Arc::new(AtomicBool::new(false));
        for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
            signal_hook::flag::register(sig, Arc::clone(&stop))?;
        }
        rlhps_labeler::service::run(&args.run, config, kind, &stop)
    })();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

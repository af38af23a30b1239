//! `rlhps-labeler`: answers preferences between pairs of the agent's segments. Part of the
//! three-process pipeline started by `deploy/rlhps run`; `deploy/rlhps swap-labeler` replaces it.
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use rlhps_labeler::error::{EXIT_MISCONFIGURED, is_misconfigured, misconfigured};
use clap::Parser;

use rlhps_shared::config::RunConfig;
use rlhps_shared::wire::LabelerKind;

/// rlhps-labeler: pairs segments and answers preferences (oracle, scaled, or a person in the
/// browser: human). A misconfiguration exits with status 78, which the supervisor does not restart.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// Run folder (holds config.toml).
    #[arg(long)]
    run: PathBuf,
    /// Labeler kind, overriding the config: oracle (RLHP), scaled (RLHPS) or human (a page).
    #[arg(long)]
    kind: Option<String>,
    /// Token the labeling page requires (kind human), overriding labeler.human.token.
    #[arg(long)]
    token: Option<String>,
}

fn parse_kind(s: &str) -> anyhow::Result<LabelerKind> {
    LabelerKind::ALL
        .into_iter()
        .find(|k| k.name() == s)
        .ok_or_else(|| {
            misconfigured(format!(
                "unknown labeler kind '{s}': choose oracle, scaled or human"
            ))
        })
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
        let mut config = RunConfig::load(&args.run.join("config.toml")).map_err(|e| {
            misconfigured(format!(
                "{e} (the run folder needs its config.toml: deploy/rlhps run writes it)"
            ))
        })?;
        if let Some(t) = &args.token {
            config.labeler.human.token = t.clone();
        }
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
        Err(e) if is_misconfigured(&e) => {
            tracing::error!("misconfigured, not restarting: {e:#}");
            ExitCode::from(EXIT_MISCONFIGURED)
        }
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

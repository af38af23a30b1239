//! `rlhps-labeler`: answers preferences between pairs of the agent's segments. Part of the
//! three-process pipeline started by `deploy/rlhps run`; `deploy/rlhps swap-labeler` replaces it.
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::{Parser, ValueEnum};
use rlhps_labeler::error::{EXIT_MISCONFIGURED, is_misconfigured, misconfigured};

use rlhps_shared::config::{EstimatorBase, EstimatorFeatures, EstimatorModel, RunConfig};
use rlhps_shared::wire::LabelerKind;

/// rlhps-labeler: pairs segments and answers preferences (oracle, scaled, estimator, or a person
/// in the browser: human). A misconfiguration exits with status 78, which the supervisor does not
/// restart.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// Run folder (holds config.toml).
    #[arg(long)]
    run: PathBuf,
    /// Labeler kind, overriding the config: oracle (RLHP), scaled (RLHPS), human (a page)
    /// or estimator (RLHPS with Demo).
    #[arg(long)]
    kind: Option<String>,
    /// Estimator: who answers first (labeler.estimator.base).
    #[arg(long, value_enum)]
    base: Option<BaseArg>,
    /// Estimator: share of the budget it answers, in [0, 1) (labeler.estimator.predict_share).
    #[arg(long)]
    predict_share: Option<f64>,
    /// Estimator: regression model (labeler.estimator.model).
    #[arg(long, value_enum)]
    model: Option<ModelArg>,
    /// Estimator: regression features (labeler.estimator.features).
    #[arg(long, value_enum)]
    features: Option<FeaturesArg>,
    /// Token the labeling page requires (kind human), overriding labeler.human.token.
    #[arg(long)]
    token: Option<String>,
}

#[derive(Clone, Copy, ValueEnum)]
enum BaseArg {
    Scaled,
    Oracle,
    Human,
}

#[derive(Clone, Copy, ValueEnum)]
enum ModelArg {
    Linear,
    SvrRbf,
}

#[derive(Clone, Copy, ValueEnum)]
enum FeaturesArg {
    Returns,
    Clip,
}

/// The command line's estimator options over the config's.
fn apply_estimator_flags(args: &Args, config: &mut RunConfig) -> anyhow::Result<()> {
    let e = &mut config.labeler.estimator;
    if let Some(b) = args.base {
        e.base = match b {
            BaseArg::Scaled => EstimatorBase::Scaled,
            BaseArg::Oracle => EstimatorBase::Oracle,
            BaseArg::Human => EstimatorBase::Human,
        };
    }
    if let Some(s) = args.predict_share {
        e.predict_share = s;
    }
    if let Some(m) = args.model {
        e.model = match m {
            ModelArg::Linear => EstimatorModel::Linear,
            ModelArg::SvrRbf => EstimatorModel::SvrRbf,
        };
    }
    if let Some(f) = args.features {
        e.features = match f {
            FeaturesArg::Returns => EstimatorFeatures::Returns,
            FeaturesArg::Clip => EstimatorFeatures::Clip,
        };
    }
    config
        .validate()
        .context("the estimator options on the command line")?;
    Ok(())
}

fn parse_kind(s: &str) -> anyhow::Result<LabelerKind> {
    LabelerKind::ALL
        .into_iter()
        .find(|k| k.name() == s)
        .ok_or_else(|| {
            misconfigured(format!(
                "unknown labeler kind '{s}': choose oracle, scaled, human or estimator"
            ))
        })
}

fn main() -> ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        // No colour codes in the run's log files (logs/labeler.log); colours on a terminal.
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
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
        apply_estimator_flags(&args, &mut config).map_err(|e| misconfigured(format!("{e:#}")))?;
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

//! `rlhps-labeler`: answers preferences between pairs of the agent's segments. Part of the
//! three-process pipeline started by `deploy/rlhps run`; `deploy/rlhps swap-labeler` replaces it.
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::{Parser, ValueEnum};

use rlhps_shared::config::{EstimatorBase, EstimatorFeatures, EstimatorModel, RunConfig};
use rlhps_shared::wire::LabelerKind;

/// rlhps-labeler: pairs segments and answers preferences (oracle, scaled, estimator).
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// Run folder (holds config.toml).
    #[arg(long)]
    run: PathBuf,
    /// Labeler kind, overriding the config: oracle (RLHP), scaled (RLHPS) or estimator
    /// (RLHPS with Demo).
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
        .with_context(|| {
            format!("unknown labeler kind '{s}': choose oracle, scaled, human or estimator")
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
        let mut config = RunConfig::load(&args.run.join("config.toml"))
            .context("the run folder needs its config.toml (deploy/rlhps run writes it)")?;
        apply_estimator_flags(&args, &mut config)?;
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

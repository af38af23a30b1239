//! `rlhps-labeler`: answers preferences between pairs of the agent's segments. Part of the
//! three-process pipeline started by `deploy/rlhps run`; `deploy/rlhps swap-labeler` replaces it.
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::{Parser, ValueEnum};
use rlhps_labeler::error::{EXIT_MISCONFIGURED, is_misconfigured, misconfigured};

use rlhps_shared::config::{
    EstimatorBase, EstimatorFeatures, EstimatorModel, RunConfig, ScaledRule,
};
use rlhps_shared::teacher::TeacherPreset;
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
    /// A synthetic teacher that errs like a person (B-Pref): stoc, mistake, skip, equal, myopic
    /// or noisy-slider (scaled only) (labeler.teacher.preset); the --teacher-* options override
    /// its values.
    #[arg(long, value_name = "PRESET")]
    teacher: Option<String>,
    /// Boltzmann rationality beta > 0: P(left) = sigmoid(beta (R_left - R_right))
    /// (labeler.teacher.beta; inf: perfectly rational).
    #[arg(long)]
    teacher_beta: Option<f64>,
    /// Myopia gamma in (0, 1]: a clip's return as sum_t gamma^(H - t) r_t (labeler.teacher.gamma).
    #[arg(long)]
    teacher_gamma: Option<f64>,
    /// Probability in [0, 1] that an answer is flipped, z -> 1 - z (labeler.teacher.mistake).
    #[arg(long)]
    teacher_mistake: Option<f64>,
    /// Skip pairs whose true returns are both below this return (labeler.teacher.skip_threshold).
    #[arg(long, allow_hyphen_values = true)]
    teacher_skip_threshold: Option<f64>,
    /// The skip threshold as a fraction of the pool's mean clip return
    /// (labeler.teacher.skip_fraction).
    #[arg(long)]
    teacher_skip_fraction: Option<f64>,
    /// Answer 0.5 when the true returns differ by less than this
    /// (labeler.teacher.equal_threshold).
    #[arg(long)]
    teacher_equal_threshold: Option<f64>,
    /// The equal threshold as a fraction of the pool's mean clip return
    /// (labeler.teacher.equal_fraction).
    #[arg(long)]
    teacher_equal_fraction: Option<f64>,
    /// Scaled only: Gaussian SD added to z, then clamped to [0, 1] (labeler.teacher.z_noise).
    #[arg(long)]
    teacher_z_noise: Option<f64>,
    /// Scaled only: z rounded to this slider resolution, dividing 1 (labeler.teacher.z_step).
    #[arg(long)]
    teacher_z_step: Option<f64>,
    /// How kind scaled (and the estimator's scaled base) computes z: algorithm1 (the paper's),
    /// margin or bradley-terry (labeler.scaled_rule).
    #[arg(long, value_name = "RULE")]
    scaled_rule: Option<String>,
    /// bradley-terry: tau as a multiple of the spread of the returns seen, > 0
    /// (labeler.scaled_tau).
    #[arg(long)]
    scaled_tau: Option<f64>,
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

/// The command line's teacher options over the config's (`[labeler.teacher]`), checked against
/// `kind`, the kind that answers. An explicit skip (or equal) option on the command line replaces
/// the config's other form of it. A person (kind human) takes no teacher option from the command
/// line, and ignores the config's (a run of a noisy synthetic teacher may be swapped to a person).
fn apply_teacher_flags(
    args: &Args,
    config: &mut RunConfig,
    kind: LabelerKind,
) -> anyhow::Result<()> {
    let given = args.teacher.is_some()
        || [
            args.teacher_beta,
            args.teacher_gamma,
            args.teacher_mistake,
            args.teacher_skip_threshold,
            args.teacher_skip_fraction,
            args.teacher_equal_threshold,
            args.teacher_equal_fraction,
            args.teacher_z_noise,
            args.teacher_z_step,
        ]
        .iter()
        .any(Option::is_some);
    if kind == LabelerKind::Human {
        anyhow::ensure!(
            !given,
            "the --teacher options simulate a person's errors for kind oracle and scaled: a person \
             (kind human) errs by themselves; drop them"
        );
        return Ok(());
    }
    let t = &mut config.labeler.teacher;
    if let Some(name) = &args.teacher {
        t.preset = Some(TeacherPreset::from_name(name).ok_or_else(|| {
            let names: Vec<&str> = TeacherPreset::ALL.iter().map(|p| p.name()).collect();
            anyhow::anyhow!(
                "unknown teacher preset '{name}': choose {}",
                names.join(", ")
            )
        })?);
    }
    for (flag, slot) in [
        (args.teacher_beta, &mut t.beta),
        (args.teacher_gamma, &mut t.gamma),
        (args.teacher_mistake, &mut t.mistake),
        (args.teacher_z_noise, &mut t.z_noise),
        (args.teacher_z_step, &mut t.z_step),
    ] {
        if flag.is_some() {
            *slot = flag;
        }
    }
    for (abs, frac, abs_slot, frac_slot) in [
        (
            args.teacher_skip_threshold,
            args.teacher_skip_fraction,
            &mut t.skip_threshold,
            &mut t.skip_fraction,
        ),
        (
            args.teacher_equal_threshold,
            args.teacher_equal_fraction,
            &mut t.equal_threshold,
            &mut t.equal_fraction,
        ),
    ] {
        if abs.is_some() || frac.is_some() {
            *abs_slot = abs;
            *frac_slot = frac;
        }
    }
    // Checked for the kind that answers, which --kind may have changed.
    let mut answering = config.clone();
    answering.labeler.kind = kind;
    answering
        .validate()
        .context("the teacher options for this labeler")?;
    Ok(())
}

/// The command line's scaled rule over the config's (`[labeler] scaled_rule`, `scaled_tau`), for
/// the kind that answers: only a scaled answer has a rule (kind scaled, or the estimator with a
/// scaled base).
fn apply_rule_flags(args: &Args, config: &mut RunConfig, kind: LabelerKind) -> anyhow::Result<()> {
    if args.scaled_rule.is_none() && args.scaled_tau.is_none() {
        return Ok(());
    }
    let scaled = kind == LabelerKind::Scaled
        || (kind == LabelerKind::Estimator
            && config.labeler.estimator.base == EstimatorBase::Scaled);
    anyhow::ensure!(
        scaled,
        "--scaled-rule and --scaled-tau choose how the synthetic scaled teacher computes z, and kind {} \
         does not answer with it: use kind scaled (or estimator with base scaled), or drop them",
        kind.name()
    );
    let l = &mut config.labeler;
    if let Some(name) = &args.scaled_rule {
        l.scaled_rule = ScaledRule::from_name(name).ok_or_else(|| {
            anyhow::anyhow!(
                "unknown scaled rule '{name}': choose {}",
                ScaledRule::names()
            )
        })?;
    }
    if let Some(tau) = args.scaled_tau {
        l.scaled_tau = tau;
    }
    config
        .validate()
        .context("the scaled rule options on the command line")?;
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
    rlhps_shared::logging::init("info");
    let args = Args::parse();
    let result = (|| {
        let mut config =
            RunConfig::load(&args.run.join(rlhps_shared::dir::CONFIG)).map_err(|e| {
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
        apply_teacher_flags(&args, &mut config, kind)
            .map_err(|e| misconfigured(format!("{e:#}")))?;
        apply_rule_flags(&args, &mut config, kind).map_err(|e| misconfigured(format!("{e:#}")))?;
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
            if let Err(w) = rlhps_shared::dir::write_fatal(&args.run, "labeler", &format!("{e:#}"))
            {
                tracing::error!("cannot write the reason into the run folder: {w}");
            }
            ExitCode::from(EXIT_MISCONFIGURED)
        }
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

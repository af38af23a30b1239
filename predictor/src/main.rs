//! `rlhps-predictor`: keeps the preference database, trains the reward ensemble, publishes its
//! weights. Part of the three-process pipeline started by `deploy/rlhps run`.
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::{Parser, Subcommand};

use rlhps_predictor::{db::PreferenceDb, service};
use rlhps_shared::config::RunConfig;

/// rlhps-predictor: preference database and reward-model ensemble.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Serve a run: store preferences, train, publish weights (until SIGTERM).
    Run {
        /// Run folder (holds config.toml; the database is created there).
        #[arg(long)]
        run: PathBuf,
    },
    /// Print the run's label counts per labeler kind as JSON.
    Status {
        /// Run folder.
        #[arg(long)]
        run: PathBuf,
    },
}

fn main() -> ExitCode {
    std::env::var_os("RAYON_NUM_THREADS").is_none().then(|| {
        // SAFETY: first thing in main, single-threaded.
        unsafe { std::env::set_var("RAYON_NUM_THREADS", "1") }
    });
    // Before any thread or tensor exists (opt-in: a 2.6x faster round, docs/RESULTS.md).
    let malloc = rlhps_predictor::malloc::from_env();
    rlhps_shared::logging::init("info");
    tracing::info!(
        ?malloc,
        "glibc allocator thresholds (RLHPS_PREDICTOR_MALLOC=keep sets them)"
    );
    let result = match Cli::parse().command {
        Command::Run { run } => (|| {
            let config = RunConfig::load(&run.join(rlhps_shared::dir::CONFIG))
                .context("the run folder needs its config.toml (deploy/rlhps run writes it)")?;
            let tuned =
                rlhps_predictor::malloc::for_config(config.predictor.keep_freed_memory, malloc);
            if tuned != malloc {
                tracing::info!(
                    malloc = ?tuned,
                    "glibc allocator thresholds (predictor.keep_freed_memory = true)"
                );
            }
            let stop = Arc::new(AtomicBool::new(false));
            for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
                signal_hook::flag::register(sig, Arc::clone(&stop))?;
            }
            service::run(&run, config, &stop)
        })(),
        Command::Status { run } => (|| {
            let db = PreferenceDb::open(&run.join(service::DB_FILE))?;
            let counts: std::collections::BTreeMap<String, u64> =
                db.counts_by_kind()?.into_iter().collect();
            let teachers: std::collections::BTreeMap<String, u64> =
                db.counts_by_teacher()?.into_iter().collect();
            println!(
                "{}",
                serde_json::json!({"labels": db.count()?, "by_kind": counts, "by_teacher": teachers})
            );
            Ok(())
        })(),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tracing::error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

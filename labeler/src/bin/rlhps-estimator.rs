//! `rlhps-estimator mse RUN...`: the paper's table "MSEs of Preference Estimations" from the
//! labels of real runs (`deploy/rlhps report mse` calls it).
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::{Parser, Subcommand};

use rlhps_labeler::mse;

/// rlhps-estimator: how well the human-demonstration estimator predicts labels of real runs.
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// MSE of linear regression and SVR-RBF, both feature modes, splits 50/50 and 70/30.
    Mse {
        /// Run folders with synthetic labels (scaled or oracle).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Seed of the random splits and the clip features' ensembles.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Print JSON instead of the markdown table.
        #[arg(long)]
        json: bool,
        /// Also write the markdown table into this file, between the markers
        /// `<!-- estimator-mse:begin -->` and `<!-- estimator-mse:end -->` (appended when absent).
        #[arg(long)]
        write_into: Option<PathBuf>,
        /// Also write the cells as JSON into this file (the grid's report reads it).
        #[arg(long)]
        json_out: Option<PathBuf>,
    },
}

const BEGIN: &str = "<!-- estimator-mse:begin -->";
const END: &str = "<!-- estimator-mse:end -->";

fn write_into(path: &PathBuf, table: &str) -> anyhow::Result<()> {
    let old = std::fs::read_to_string(path).unwrap_or_default();
    let block = format!("{BEGIN}\n{table}{END}");
    let new = match (old.find(BEGIN), old.find(END)) {
        (Some(a), Some(b)) if b > a => format!("{}{block}{}", &old[..a], &old[b + END.len()..]),
        _ => format!("{old}\n{block}\n"),
    };
    std::fs::write(path, new).with_context(|| format!("writing {}", path.display()))
}

fn main() -> ExitCode {
    rlhps_shared::logging::init("warn");
    let result = (|| -> anyhow::Result<()> {
        match Cli::parse().command {
            Command::Mse {
                runs,
                seed,
                json,
                write_into: into,
                json_out,
            } => {
                let loaded = runs
                    .iter()
                    .map(|r| mse::load_run(r).with_context(|| format!("reading {}", r.display())))
                    .collect::<anyhow::Result<Vec<_>>>()?;
                let cells = mse::table(&loaded, seed)?;
                let md = mse::markdown(&cells);
                if json {
                    println!("{}", serde_json::to_string_pretty(&cells)?);
                } else {
                    print!("{md}");
                }
                if let Some(p) = into {
                    write_into(&p, &md)?;
                }
                if let Some(p) = json_out {
                    rlhps_shared::files::write_json_atomic(&p, &cells)
                        .with_context(|| format!("writing {}", p.display()))?;
                }
                Ok(())
            }
        }
    })();
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

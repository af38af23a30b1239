//! `rlhps-experiment`: run a grid, show its status, summarise runs, build the report.
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::Context;
use clap::{Parser, Subcommand};
use tracing::{error, info, warn};

use rlhps_experiment::grid::Grid;
use rlhps_experiment::runner::{self, Setup};
use rlhps_experiment::state::StateDir;
use rlhps_experiment::{report, slurm, status, summary};

/// rlhps-experiment: experiment grids, run summaries and the report (`deploy/rlhps experiment`,
/// `deploy/rlhps report`).
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    /// The repository (deploy/rlhps, git commit, default results/ and docs/report/); default: the
    /// checkout this binary was built in, else the current folder (or RLHPS_ROOT).
    #[arg(long, global = true)]
    root: Option<PathBuf>,
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run (or carry on) a grid: complete runs are skipped, stopped ones resume. One runner per
    /// grid folder. Exit status: 0 every run done, 1 some failed (recorded; the same command
    /// retries them), 130 stopped (the same command carries on), 3 runs left to another process.
    Run {
        /// The grid file (deploy/experiments/*.toml).
        grid: PathBuf,
        /// Runs at once (default 1; with --slurm: array tasks at once, default no limit).
        #[arg(long)]
        jobs: Option<usize>,
        /// Put the run folders here instead of the grid's `folder`.
        #[arg(long)]
        folder: Option<PathBuf>,
        /// Copy summaries to DIR/<grid>/ (default: <root>/results).
        #[arg(long)]
        results: Option<PathBuf>,
        /// Submit the runs as one Slurm job array (one run per task, 2 CPUs each) and wait for
        /// it; the run folders must be on a filesystem the nodes share.
        #[arg(long)]
        slurm: bool,
        /// With --slurm: the partition (default: the cluster's default partition).
        #[arg(long, requires = "slurm")]
        partition: Option<String>,
        /// With --slurm: return once submitted (`--status` shows the tasks).
        #[arg(long, requires = "slurm")]
        no_wait: bool,
    },
    /// One run of a grid, by its index (0-based, in the grid's order), as `run` runs each: what a
    /// Slurm array task runs (`--index $SLURM_ARRAY_TASK_ID`).
    #[command(hide = true)]
    RunOne {
        /// The grid file.
        grid: PathBuf,
        /// The run's index in the grid.
        #[arg(long)]
        index: usize,
        /// The run folders are here instead of the grid's `folder`.
        #[arg(long)]
        folder: Option<PathBuf>,
        /// Copy the summary to DIR/<grid>/ (default: <root>/results).
        #[arg(long)]
        results: Option<PathBuf>,
    },
    /// Done, running, failed and left runs of a grid, and an ETA.
    Status {
        /// The grid file.
        grid: PathBuf,
        /// The run folders are here instead of the grid's `folder`.
        #[arg(long)]
        folder: Option<PathBuf>,
    },
    /// (Re)build summary.json of finished run folders and copy them to the results.
    Summarize {
        /// Run folders (`<robot>__<condition>__s<seed>`).
        #[arg(required = true)]
        runs: Vec<PathBuf>,
        /// Grid name (default: the name of the folder holding the run).
        #[arg(long)]
        grid: Option<String>,
        /// Copy to DIR/<grid>/ (default: <root>/results).
        #[arg(long)]
        results: Option<PathBuf>,
        /// The commit the runs ran, when the runner did not record it.
        #[arg(long)]
        commit: Option<String>,
        /// Write only the copies in the results, not summary.json into the run folders.
        #[arg(long)]
        results_only: bool,
    },
    /// Tables and plots from summaries alone: README.md and PNGs.
    Report {
        /// Folder of summaries (any depth; default: <root>/results).
        dir: Option<PathBuf>,
        /// Output folder (default: <root>/docs/report).
        #[arg(long)]
        out: Option<PathBuf>,
    },
}

/// Exit status of `run`: stopped by a signal (Ctrl-C, SIGTERM) or a run stopped from outside;
/// the same command carries on.
const EXIT_STOPPED: u8 = 130;
/// Exit status of `run`: runs were left to another process that works on them (a Slurm task, a
/// `deploy/rlhps run` of the same folder), so the grid is not complete.
const EXIT_BUSY: u8 = 3;

/// The checkout this binary was built in (target/<profile>/rlhps-experiment -> ../..), if it has
/// deploy/rlhps; else the current folder.
fn default_root() -> PathBuf {
    let from_exe = std::env::current_exe()
        .ok()
        .and_then(|e| Some(e.parent()?.parent()?.parent()?.to_path_buf()))
        .filter(|r| r.join("deploy/rlhps").is_file());
    from_exe.unwrap_or_else(|| PathBuf::from("."))
}

fn bin_dir() -> anyhow::Result<PathBuf> {
    if let Some(d) = std::env::var_os("RLHPS_BIN_DIR") {
        return Ok(PathBuf::from(d));
    }
    let exe = std::env::current_exe().context("finding this executable")?;
    Ok(exe
        .parent()
        .context("this executable has no folder")?
        .to_path_buf())
}

fn load_grid(path: &Path, root: &Path, folder: Option<PathBuf>) -> anyhow::Result<Grid> {
    let mut g = Grid::load(path, root)?;
    if let Some(f) = folder {
        g.folder = if f.is_absolute() {
            f
        } else {
            std::env::current_dir()?.join(f)
        };
    }
    Ok(g)
}

fn absolute(p: PathBuf) -> anyhow::Result<PathBuf> {
    Ok(if p.is_absolute() {
        p
    } else {
        std::env::current_dir()?.join(p)
    })
}

/// Where runs find their binaries and put their summaries; the binaries must be there.
fn setup_for(root: &Path, results: Option<PathBuf>) -> anyhow::Result<Setup> {
    let bin_dir = bin_dir()?;
    for b in ["rlhps-agent", "rlhps-labeler", "rlhps-predictor"] {
        anyhow::ensure!(
            bin_dir.join(b).is_file(),
            "{} is missing: build the binaries (deploy/rlhps build) or set RLHPS_BIN_DIR",
            bin_dir.join(b).display()
        );
    }
    Ok(Setup {
        root: root.to_path_buf(),
        bin_dir,
        results: Some(absolute(results.unwrap_or_else(|| root.join("results")))?),
    })
}

/// Set on SIGTERM / SIGINT.
fn stop_flag() -> anyhow::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGTERM, signal_hook::consts::SIGINT] {
        signal_hook::flag::register(sig, Arc::clone(&stop))
            .context("installing signal handlers")?;
    }
    Ok(stop)
}

/// `run --slurm`: submit the grid as one job array (and wait for it).
fn submit(
    g: &Grid,
    grid_file: &Path,
    setup: &Setup,
    partition: Option<String>,
    throttle: Option<usize>,
    wait: bool,
    stop: &AtomicBool,
) -> anyhow::Result<ExitCode> {
    let exe = setup.bin_dir.join("rlhps-experiment");
    if !exe.is_file() {
        // RLHPS_BIN_DIR points elsewhere: the tasks run this very binary.
        let me = std::env::current_exe().context("finding this executable")?;
        anyhow::ensure!(
            me == exe,
            "{} is missing (the Slurm tasks run it): build the binaries (deploy/rlhps build)",
            exe.display()
        );
    }
    let opts = slurm::Options {
        partition,
        throttle,
        wait,
    };
    let s = slurm::submit(g, &absolute(grid_file.to_path_buf())?, setup, &opts, stop)?;
    let (text, c) = status::report(g);
    eprint!("{text}");
    let Some(job) = &s.job else {
        return Ok(ExitCode::SUCCESS);
    };
    if !wait {
        info!(
            "submitted Slurm job array {}; see it with deploy/rlhps experiment {} --status",
            job.id,
            grid_file.display()
        );
        return Ok(ExitCode::SUCCESS);
    }
    if s.detached {
        info!(
            "stopped waiting; the array {} goes on (scancel {} stops it; --status shows it)",
            job.id, job.id
        );
        return Ok(ExitCode::from(130));
    }
    if !s.failed.is_empty() {
        error!(
            "{} run(s) failed: {} (reasons: deploy/rlhps experiment {} --status)",
            s.failed.len(),
            s.failed.join(", "),
            grid_file.display()
        );
        return Ok(ExitCode::FAILURE);
    }
    if c.left > 0 {
        info!(
            "{} run(s) left (interrupted: submit again to resume them)",
            c.left
        );
        return Ok(ExitCode::from(130));
    }
    info!("grid {}: {} done", g.name, c.done);
    Ok(ExitCode::SUCCESS)
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    let root = match cli
        .root
        .or_else(|| std::env::var_os("RLHPS_ROOT").map(PathBuf::from))
    {
        Some(r) => absolute(r)?,
        None => default_root(),
    };
    match cli.command {
        Cmd::Run {
            grid,
            jobs,
            folder,
            results,
            slurm,
            partition,
            no_wait,
        } => {
            let g = load_grid(&grid, &root, folder)?;
            let setup = setup_for(&root, results)?;
            let stop = stop_flag()?;
            if slurm {
                return submit(&g, &grid, &setup, partition, jobs, !no_wait, &stop);
            }
            let t = runner::run_grid(&g, &setup, jobs.unwrap_or(1), &stop)?;
            let (text, c) = status::report(&g);
            eprint!("{text}");
            if t.interrupted > 0
                || t.not_started > 0 && stop.load(std::sync::atomic::Ordering::SeqCst)
            {
                info!("stopped; carry on with the same command");
                return Ok(ExitCode::from(EXIT_STOPPED));
            }
            if !t.failed.is_empty() {
                error!(
                    "{} run(s) failed: {} (reasons: deploy/rlhps experiment {} --status)",
                    t.failed.len(),
                    t.failed.join(", "),
                    grid.display()
                );
                return Ok(ExitCode::FAILURE);
            }
            if !t.busy.is_empty() {
                warn!(
                    "not complete: left to the other process that works on them: {} (exit {EXIT_BUSY}; run the same command once they are done)",
                    t.busy.join(", ")
                );
                return Ok(ExitCode::from(EXIT_BUSY));
            }
            info!(
                "grid {}: {} done ({} now), {} left",
                g.name,
                c.done,
                t.finished,
                c.left + c.running
            );
            Ok(ExitCode::SUCCESS)
        }
        Cmd::RunOne {
            grid,
            index,
            folder,
            results,
        } => {
            let g = load_grid(&grid, &root, folder)?;
            let setup = setup_for(&root, results)?;
            let stop = stop_flag()?;
            let t = runner::run_one(&g, &setup, index, &stop)?;
            Ok(if !t.failed.is_empty() {
                ExitCode::FAILURE
            } else if t.interrupted > 0 || t.not_started > 0 {
                ExitCode::from(EXIT_STOPPED)
            } else if !t.busy.is_empty() {
                error!("another process works on run {index}: left alone");
                ExitCode::from(EXIT_BUSY)
            } else {
                ExitCode::SUCCESS
            })
        }
        Cmd::Status { grid, folder } => {
            let g = load_grid(&grid, &root, folder)?;
            let (text, _) = status::report(&g);
            print!("{text}");
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Summarize {
            runs,
            grid,
            results,
            commit,
            results_only,
        } => {
            let results = absolute(results.unwrap_or_else(|| root.join("results")))?;
            let mut failed = 0;
            for r in runs {
                let r = absolute(r)?;
                let name = grid.clone().or_else(|| {
                    r.parent()
                        .and_then(|p| p.file_name())
                        .and_then(|n| n.to_str())
                        .map(str::to_string)
                });
                let Some(name) = name else {
                    error!("{}: give --grid NAME", r.display());
                    failed += 1;
                    continue;
                };
                let attempts = StateDir::of_run(&r).map(|s| {
                    s.attempts(r.file_name().and_then(|n| n.to_str()).unwrap_or_default())
                });
                let attempts = attempts.filter(|a| !a.attempts.is_empty());
                let built = summary::build(&r, &name, attempts.as_ref()).map(|mut s| {
                    if s.commit.is_none() {
                        s.commit = commit.clone();
                    }
                    s
                });
                let res = built.and_then(|s| {
                    if results_only {
                        let tmp = std::env::temp_dir()
                            .join(format!("rlhps-summary-{}", std::process::id()));
                        std::fs::create_dir_all(&tmp)?;
                        summary::write(&s, &tmp, Some(&results))?;
                        let _ = std::fs::remove_dir_all(&tmp);
                    } else {
                        summary::write(&s, &r, Some(&results))?;
                    }
                    Ok(s)
                });
                match res {
                    Ok(s) => println!(
                        "{}: final return {:.1} over {} episodes -> {}",
                        s.name,
                        s.final_return,
                        s.final_episodes,
                        results
                            .join(&s.grid)
                            .join(format!("{}.json", s.name))
                            .display()
                    ),
                    Err(e) => {
                        error!("{}: {e:#}", r.display());
                        failed += 1;
                    }
                }
            }
            Ok(if failed == 0 {
                ExitCode::SUCCESS
            } else {
                ExitCode::FAILURE
            })
        }
        Cmd::Report { dir, out } => {
            let dir = absolute(dir.unwrap_or_else(|| root.join("results")))?;
            let out = absolute(out.unwrap_or_else(|| root.join("docs/report")))?;
            let all = summary::load_all(&dir)?;
            let source = dir
                .strip_prefix(&root)
                .map(|p| p.display().to_string())
                .unwrap_or_else(|_| dir.display().to_string());
            let md = report::write_from(&all, &dir, &out, &source)?;
            println!("{}", md.display());
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn main() -> ExitCode {
    rlhps_run::logging::init("info");
    match run(Cli::parse()) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

//! `rlhps-experiment`: the paper's comparison, by the product. A grid of robots x conditions x
//! seeds runs as one folder per run (the real three-process pipeline, or PPO alone), resumable and
//! supervised; each finished run leaves a small summary; the report rebuilds every table and plot
//! from the summaries alone.
//!
//! # Layout
//!
//! - [`grid`]: the grid file, the conditions (`ppo`, `rlhp-N`, `rlhps-N`, `demoP-N`), run names;
//! - [`progress`]: what a run folder says about its progress (budget, last step, who runs it);
//! - [`state`]: the grid's bookkeeping (`.experiment/`: attempts, locks, runner logs);
//! - [`runner`]: running a grid (children, signals, stall watchdog, failures);
//! - [`slurm`]: the grid as one Slurm job array (submit, wait, record what Slurm says);
//! - [`status`]: done / running / failed / left and the ETA;
//! - [`summary`]: `summary.json` of a finished run;
//! - [`stats`]: IQM, stratified bootstrap, probability of improvement (rliable);
//! - [`report`]: the report's markdown tables and sections;
//! - `plot`: its PNGs (learning curves, instant rewards; [`plot_lines`] for other figures);
//!   `cells`: how a table writes a figure;
//! - [`teachers`]: the report's weak-teacher table (RLHP vs RLHPS under each teacher preset).
//! - [`levers`]: the report's lever table (a `lever-*` grid against the paper grid's defaults and PPO).
#![deny(missing_docs)]

mod cells;
pub mod grid;
pub mod levers;
pub mod parity;
mod plot;
pub mod progress;
pub mod report;
pub mod runner;
pub mod slurm;
pub mod state;
pub mod stats;
pub mod status;
pub mod summary;
pub mod teachers;

pub use plot::plot_lines;

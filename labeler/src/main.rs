//! `rlhps-labeler`: part of the three-process pipeline (issue 4), not built yet.
use clap::Parser;

/// RLHPS-rs labeler (the three-process pipeline is not built yet; see issue 4).
#[derive(Parser)]
#[command(version)]
struct Args {}

fn main() -> anyhow::Result<()> {
    Args::parse();
    anyhow::bail!(
        "rlhps-labeler is not built yet: the three-process pipeline is issue 4; use `deploy/rlhps train` for true-reward PPO"
    )
}

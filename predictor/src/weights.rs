//! The latest published weights on disk (`reward_ensemble.safetensors` in the run folder): saved
//! atomically after every round, loaded at start-up so the predictor re-publishes them. The file
//! format lives in [`rlhps_shared::reward_net::saved`], which an agent on a frozen reward reads too.

use rlhps_shared::config::RunConfig;
use rlhps_shared::reward_net::RewardNetSpec;

pub use rlhps_shared::reward_net::saved::{SavedWeights, WEIGHTS_FILE, load_weights, save_weights};

/// The reward-net sizes for the run's robot.
pub fn spec(config: &RunConfig) -> RewardNetSpec {
    RewardNetSpec::of_run(config)
}

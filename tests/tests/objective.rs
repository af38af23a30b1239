//! An objective teacher teaches what the environment does not reward (issue 19): two short
//! HalfCheetah runs of the real binaries, the same in everything but `[labeler.teacher]
//! objective`. With `backward` the oracle answers from the clips' backward objective (minus the
//! forward velocity), without it from the environment's reward (forward velocity less the
//! control cost); the agent sees neither, only the reward the predictor learns from the labels.
//! The test asks for a sign, not a speed: the mean forward velocity of the last quarter of the
//! training episodes is lower under `backward` labels than under the reward's.
//!
//! The size, measured on dev-2c (2 cores shared with four running grids) on 2026-12-15 with
//! this config (final forward velocity of the backward run vs the reward run, m/s):
//!
//! | steps | seed 1 | seed 2 | seed 3 | seed 4 | seed 5 |
//! |---|---|---|---|---|---|
//! | 40,960 | -0.08 vs -0.05 | | | | |
//! | 102,400 | -0.10 vs 0.19 | -0.34 vs -0.14 | 0.11 vs 0.08 (wrong sign) | | |
//! | 204,800 | -1.09 vs -0.47 | -1.44 vs 0.83 | -1.86 vs -0.02 | -1.19 vs 0.25 | -1.27 vs -0.05 |
//!
//! At 204,800 steps every seed tried has the sign with a margin of 0.62 m/s or more, the pair of
//! runs in 38-58 s. `RLHPS_OBJECTIVE_SEED` picks another seed (default 1).

use rlhps_tests::run::Run;
use rlhps_tests::util::read_metrics;

/// Environment steps per run: the smallest budget tried at which the sign held at every seed.
const STEPS: u64 = 204_800;

fn config(seed: u64, objective: Option<&str>) -> String {
    let teacher = objective.map_or(String::new(), |o| {
        format!("[labeler.teacher]\nobjective = \"{o}\"\n")
    });
    format!(
        "env = \"halfcheetah\"\nseed = {seed}\n\
         [agent]\ntotal_timesteps = {STEPS}\ncheckpoint_every = 10\nsegment_len = 25\nsegments_per_rollout = 8\n\
         [agent.ppo]\nnum_steps = 1024\nnum_minibatches = 16\nupdate_epochs = 4\n\
         [labeler]\nkind = \"oracle\"\ntotal_labels = 400\ninitial_fraction = 0.1\nresend_after_ms = 300\n\
         [predictor]\nmin_labels = 8\nepochs_per_round = 2\n{teacher}"
    )
}

/// (mean forward velocity, mean objective return) of the last quarter of the run's episodes;
/// the objective's NaN when it logs none.
fn final_means(run: &Run) -> (f64, f64, usize) {
    let rows = read_metrics(&run.dir.join("metrics.csv"));
    let of = |key: &str| -> Vec<f64> {
        rows.iter()
            .filter(|r| r.key == key)
            .map(|r| r.value)
            .collect()
    };
    let tail_mean = |v: &[f64]| {
        let n = v.len().div_ceil(4);
        if n == 0 {
            return f64::NAN;
        }
        v[v.len() - n..].iter().sum::<f64>() / n as f64
    };
    let velocity = of("charts/forward_velocity");
    (
        tail_mean(&velocity),
        tail_mean(&of("charts/objective_return")),
        velocity.len(),
    )
}

#[test]
fn backward_labels_make_halfcheetah_slower_than_reward_labels() {
    let seed = std::env::var("RLHPS_OBJECTIVE_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1);
    let backward = Run::start_with("objective-backward", &config(seed, Some("backward")));
    let reward = Run::start_with("objective-reward", &config(seed, None));
    let done = |r: &Run| r.dir.join(rlhps_shared::dir::AGENT_DONE).is_file();
    backward.wait("the backward run to finish", 600, done);
    reward.wait("the reward run to finish", 600, done);

    let (v_back, o_back, n_back) = final_means(&backward);
    let (v_rew, o_rew, n_rew) = final_means(&reward);
    println!(
        "seed {seed}, {STEPS} steps: final forward velocity backward {v_back:.3} m/s ({n_back} episodes, objective return {o_back:.1}), reward {v_rew:.3} m/s ({n_rew} episodes); margin {:.3} m/s",
        v_rew - v_back
    );
    assert!(n_back >= 100 && n_rew >= 100, "{n_back} / {n_rew} episodes");
    // The objective is logged only where a teacher answers from it, and it is minus the
    // episode's summed forward velocity (1000 steps of HalfCheetah).
    assert!(o_rew.is_nan(), "the reward run logged an objective");
    assert!(
        (o_back + 1000.0 * v_back).abs() < 1e-6 * o_back.abs().max(1.0),
        "objective return {o_back} vs -1000 x velocity {v_back}"
    );
    // Every label of the backward run says what it answered from.
    let teachers = backward.db_counts()["by_teacher"].clone();
    assert!(
        teachers["perfect;objective=backward"].as_u64().unwrap_or(0) >= 8
            && teachers.as_object().is_some_and(|t| t.len() == 1),
        "{teachers}"
    );
    assert!(
        v_back < v_rew,
        "backward labels should leave HalfCheetah slower than reward labels: {v_back:.3} vs {v_rew:.3} m/s"
    );
}

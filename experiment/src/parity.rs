//! The parity table of the report (issue 16): for a grid named `parity` or `parity-<name>` (a
//! candidate configuration for the learned reward at PPO's level, `deploy/experiments/parity.toml`),
//! each label condition per robot against PPO and pooled over robots, with the goal's check.
//!
//! - **PPO under the same settings**: the grid's own PPO runs on a robot where it has them (a
//!   robot whose settings differ from the paper's, e.g. `[robot_config.ant]`), else the `paper`
//!   grid's (the same settings). **The paper's PPO**: always the `paper` grid's.
//! - **ratio to PPO**: a run's final return over that PPO IQM; per robot the IQM of the ratios,
//!   pooled over robots the IQM of all ratios, each with a bootstrap CI stratified by robot (the
//!   PPO IQM held fixed, as in the lever table).
//! - **P(> default)**: the probability that a run of the grid ends above the `paper` grid's run of
//!   the same condition, robot and seed set (today's defaults), averaged over robots; on the seeds
//!   both grids ran (a robot with seeds the paper grid lacks keeps the ones it has).
//! - **Goal** (issue 16): pooled ratio at least [`POOLED_GOAL`] and every robot's at least
//!   [`ROBOT_GOAL`], both against PPO under the same settings.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;

use crate::levers::BASELINE_GRID;
use crate::stats::{self, Estimate, REPS, SEED};
use crate::summary::Summary;

/// The pooled ratio to PPO the goal asks for.
pub const POOLED_GOAL: f64 = 0.9;
/// The ratio to PPO the goal asks for on every robot.
pub const ROBOT_GOAL: f64 = 0.7;

/// One robot of a condition: the grid's final returns by seed order, the two PPO IQMs, and the
/// paper grid's runs of the same condition and seeds (`default`) with the grid's runs of those
/// seeds (`paired`): a seed the paper grid lacks is left out of P(> default), not the robot.
struct Cell {
    returns: Vec<f64>,
    ppo_same: f64,
    ppo_same_from: &'static str,
    ppo_paper: f64,
    paired: Vec<f64>,
    default: Vec<f64>,
}

fn is_parity(grid: &str) -> bool {
    grid == "parity" || grid.starts_with("parity-")
}

fn ppo_iqm(all: &[Summary], grid: &str, robot: &str, steps: u64) -> Option<f64> {
    let r: Vec<f64> = all
        .iter()
        .filter(|s| {
            s.grid == grid && s.robot == robot && s.condition == "ppo" && s.total_timesteps == steps
        })
        .map(|s| s.final_return)
        .collect();
    let v = stats::iqm(&r);
    (!r.is_empty() && v.abs() > 0.0).then_some(v)
}

fn cells(runs: &[&Summary], all: &[Summary], condition: &str) -> BTreeMap<String, Cell> {
    let mut out = BTreeMap::new();
    let robots: BTreeSet<&str> = runs
        .iter()
        .filter(|s| s.condition == condition)
        .map(|s| s.robot.as_str())
        .collect();
    for robot in robots {
        let mut mine: Vec<&&Summary> = runs
            .iter()
            .filter(|s| s.condition == condition && s.robot == robot)
            .collect();
        mine.sort_by_key(|s| s.seed);
        let steps = mine[0].total_timesteps;
        let Some(ppo_paper) = ppo_iqm(all, BASELINE_GRID, robot, steps) else {
            continue;
        };
        let grid = mine[0].grid.as_str();
        let (ppo_same, ppo_same_from) = match ppo_iqm(all, grid, robot, steps) {
            Some(v) => (v, "this grid"),
            None => (ppo_paper, BASELINE_GRID),
        };
        let (paired, default) = mine
            .iter()
            .filter_map(|s| {
                all.iter()
                    .find(|b| b.grid == BASELINE_GRID && crate::levers::same_run(s, b))
                    .map(|b| (s.final_return, b.final_return))
            })
            .unzip();
        out.insert(
            robot.to_string(),
            Cell {
                returns: mine.iter().map(|s| s.final_return).collect(),
                ppo_same,
                ppo_same_from,
                ppo_paper,
                paired,
                default,
            },
        );
    }
    out
}

fn ratio_estimate(groups: &[Vec<f64>]) -> Estimate {
    stats::stratified(groups, stats::iqm, REPS, SEED)
}

fn show(e: &Estimate, n: usize) -> String {
    if n < 2 {
        format!("{:.2} (one seed: no CI)", e.value)
    } else {
        crate::cells::fmt_est(e, 2)
    }
}

/// The markdown section for a parity grid (its runs `runs`; `all`: every summary, for PPO's and
/// the defaults' runs), or `None` for any other grid or when no robot has PPO to compare with.
pub fn section(grid: &str, runs: &[&Summary], all: &[Summary]) -> Option<String> {
    if !is_parity(grid) {
        return None;
    }
    let conditions: BTreeSet<&str> = runs
        .iter()
        .map(|s| s.condition.as_str())
        .filter(|c| *c != "ppo")
        .collect();
    let mut md = String::new();
    let _ = writeln!(md, "### Parity with PPO (grid `{grid}`)\n");
    let _ = writeln!(
        md,
        "Each label condition's final returns against PPO under the same settings (the grid's own PPO runs \
         where it has them for a robot, else the `{BASELINE_GRID}` grid's, whose settings are the same) and against \
         the `{BASELINE_GRID}` grid's PPO. Ratio: final return over the PPO IQM; per robot and pooled the IQM of the \
         ratios, 95 % bootstrap CI stratified by robot (PPO's IQM held fixed). P(> default): probability that a \
         run ends above the `{BASELINE_GRID}` grid's run of the same condition on the same seeds, averaged over \
         robots. Goal (issue 16): pooled at least {POOLED_GOAL} and every robot at least {ROBOT_GOAL} of PPO under \
         the same settings.\n"
    );
    let _ = writeln!(
        md,
        "| condition | robot | final returns | PPO IQM (same settings, from) | ratio [95 % CI] | paper's PPO IQM | ratio to the paper's PPO | P(> default) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    let mut goals = String::new();
    let mut any = false;
    for condition in &conditions {
        let cells = cells(runs, all, condition);
        if cells.is_empty() {
            continue;
        }
        any = true;
        let same: Vec<Vec<f64>> = cells
            .values()
            .map(|c| c.returns.iter().map(|r| r / c.ppo_same).collect())
            .collect();
        let paper: Vec<Vec<f64>> = cells
            .values()
            .map(|c| c.returns.iter().map(|r| r / c.ppo_paper).collect())
            .collect();
        let mut short = Vec::new();
        for ((robot, c), (s, p)) in cells.iter().zip(same.iter().zip(&paper)) {
            let e = ratio_estimate(std::slice::from_ref(s));
            if e.value < ROBOT_GOAL {
                short.push(format!(
                    "{} {:.2}",
                    crate::cells::robot_title(robot),
                    e.value
                ));
            }
            let p_default = match c.default.len() {
                0 => "-".to_string(),
                n => {
                    let pi = stats::prob_greater(&c.paired, &c.default);
                    if n == c.returns.len() {
                        format!("{pi:.2}")
                    } else {
                        format!("{pi:.2} ({n} of {} seeds)", c.returns.len())
                    }
                }
            };
            let _ = writeln!(
                md,
                "| {condition} | {} | {} | {:.0} ({}) | {} | {:.0} | {:.2} | {p_default} |",
                crate::cells::robot_title(robot),
                c.returns
                    .iter()
                    .map(|r| format!("{r:.0}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                c.ppo_same,
                c.ppo_same_from,
                show(&e, s.len()),
                c.ppo_paper,
                stats::iqm(p),
            );
        }
        let n: usize = same.iter().map(Vec::len).sum();
        let one_seed = same.iter().all(|s| s.len() < 2);
        let pooled = ratio_estimate(&same);
        let pooled_paper = ratio_estimate(&paper);
        let pairs: Vec<(Vec<f64>, Vec<f64>)> = cells
            .values()
            .filter(|c| !c.default.is_empty())
            .map(|c| (c.paired.clone(), c.default.clone()))
            .collect();
        let p = if pairs.is_empty() {
            "-".to_string()
        } else {
            show(
                &stats::probability_of_improvement(&pairs, REPS, SEED),
                if one_seed { 1 } else { 2 },
            )
        };
        let _ = writeln!(
            md,
            "| **{condition}** | **pooled, {} robots ({n} runs)** | | | **{}** | | {} | {p} |",
            cells.len(),
            show(&pooled, if one_seed { 1 } else { n }),
            show(&pooled_paper, if one_seed { 1 } else { n }),
        );
        let all_robots = cells.len() == crate::grid::ROBOTS.len();
        let met = pooled.value >= POOLED_GOAL && short.is_empty();
        let _ = writeln!(
            goals,
            "- {condition} on {} robots: pooled {:.2} against PPO under the same settings (goal {POOLED_GOAL}); {}; goal {}.",
            cells.len(),
            pooled.value,
            if short.is_empty() {
                format!("every robot at least {ROBOT_GOAL}")
            } else {
                format!("below {ROBOT_GOAL}: {}", short.join(", "))
            },
            match (met, all_robots) {
                (true, true) => "**met**".to_string(),
                (false, _) => "**not met**".to_string(),
                (true, false) => format!(
                    "not decided (the goal asks for all {} robots)",
                    crate::grid::ROBOTS.len()
                ),
            }
        );
    }
    if !any {
        return None;
    }
    let _ = writeln!(md);
    md.push_str(&goals);
    let _ = writeln!(md);
    Some(md)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(grid: &str, robot: &str, condition: &str, seed: u64, final_return: f64) -> Summary {
        crate::summary::test_run(grid, robot, condition, seed, final_return)
    }

    #[test]
    fn other_grids_and_grids_without_ppo_get_no_section() {
        let all = vec![
            run("paper", "hopper", "ppo", 1, 2.0),
            run("lever-x", "hopper", "rlhp-1400", 1, 2.0),
            run("parity", "ant", "rlhp-1400", 1, 2.0),
        ];
        let of = |g: &str| -> Vec<&Summary> { all.iter().filter(|s| s.grid == g).collect() };
        assert!(section("lever-x", &of("lever-x"), &all).is_none());
        assert!(section("paper", &of("paper"), &all).is_none());
        // Ant has PPO in neither grid.
        assert!(section("parity", &of("parity"), &all).is_none());
    }

    #[test]
    fn ratios_take_the_grids_own_ppo_where_it_has_one_and_check_the_goal() {
        let mut all = Vec::new();
        for seed in 1..=3u64 {
            let s = seed as f64;
            // Hopper: PPO only in the paper grid; the candidate at PPO's level, the default at half.
            all.push(run("paper", "hopper", "ppo", seed, 1000.0));
            all.push(run("paper", "hopper", "rlhp-1400", seed, 500.0 + s));
            all.push(run("parity", "hopper", "rlhp-1400", seed, 1000.0 + s));
            // Ant: the paper's PPO at 500, PPO under the grid's settings at 1000; the candidate at
            // 600: 1.2 of the paper's PPO, 0.6 of its own.
            all.push(run("paper", "ant", "ppo", seed, 500.0));
            all.push(run("parity", "ant", "ppo", seed, 1000.0));
            all.push(run("paper", "ant", "rlhp-1400", seed, -500.0));
            all.push(run("parity", "ant", "rlhp-1400", seed, 600.0));
        }
        let runs: Vec<&Summary> = all.iter().filter(|s| s.grid == "parity").collect();
        let md = section("parity", &runs, &all).unwrap();
        assert!(md.contains("### Parity with PPO (grid `parity`)"), "{md}");
        assert!(
            md.contains("| rlhp-1400 | Hopper | 1001, 1002, 1003 | 1000 (paper) | 1.00 ["),
            "{md}"
        );
        assert!(
            md.contains("| rlhp-1400 | Ant | 600, 600, 600 | 1000 (this grid) | 0.60 [0.60, 0.60] | 500 | 1.20 | 1.00 |"),
            "{md}"
        );
        // Pooled over both robots (the six ratios 0.6, 0.6, 0.6, 1.001-1.003).
        assert!(md.contains("| **pooled, 2 robots (6 runs)** |"), "{md}");
        assert!(md.contains("goal **not met**"), "{md}");
        assert!(md.contains("below 0.7: Ant 0.60"), "{md}");
        // PPO's own rows are not a condition of the table.
        assert!(!md.contains("| ppo |"), "{md}");
        // With Ant at PPO's level too, the goal is met.
        for s in all.iter_mut() {
            if s.grid == "parity" && s.robot == "ant" && s.condition == "rlhp-1400" {
                s.final_return = 950.0;
            }
        }
        let runs: Vec<&Summary> = all.iter().filter(|s| s.grid == "parity").collect();
        let md = section("parity", &runs, &all).unwrap();
        // Two robots at PPO's level: not the five the goal asks for.
        assert!(
            md.contains(
                "every robot at least 0.7; goal not decided (the goal asks for all 5 robots)"
            ),
            "{md}"
        );
        for robot in ["walker2d", "halfcheetah", "swimmer"] {
            for seed in 1..=2u64 {
                all.push(run("paper", robot, "ppo", seed, 100.0));
                all.push(run("parity", robot, "rlhp-1400", seed, 100.0));
            }
        }
        let runs: Vec<&Summary> = all.iter().filter(|s| s.grid == "parity").collect();
        let md = section("parity", &runs, &all).unwrap();
        assert!(
            md.contains("every robot at least 0.7; goal **met**"),
            "{md}"
        );
    }

    #[test]
    fn seeds_the_paper_grid_lacks_leave_p_to_the_seeds_both_grids_ran() {
        let mut all = Vec::new();
        for seed in 1..=3u64 {
            all.push(run("paper", "hopper", "ppo", seed, 1000.0));
            all.push(run("paper", "hopper", "rlhp-1400", seed, 500.0));
        }
        // Seeds 1-3 above their defaults; seeds 4-5 (none in the paper grid) below everything.
        for seed in 1..=5u64 {
            let r = if seed <= 3 { 900.0 } else { 100.0 };
            all.push(run("parity", "hopper", "rlhp-1400", seed, r));
        }
        let runs: Vec<&Summary> = all.iter().filter(|s| s.grid == "parity").collect();
        let md = section("parity", &runs, &all).unwrap();
        assert!(md.contains("| 1.00 (3 of 5 seeds) |"), "{md}");
        // The pooled P is over the same three pairs, not left out.
        let pooled = md
            .lines()
            .find(|l| l.contains("**pooled, 1 robots (5 runs)**"))
            .unwrap_or_default();
        assert!(pooled.ends_with("| 1.00 [1.00, 1.00] |"), "{md}");
    }
}

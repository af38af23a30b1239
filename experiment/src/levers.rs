//! The lever table of the report (issue 16): for a grid named `lever-<name>` (one setting changed
//! against a baseline, `deploy/experiments/lever-*.toml`), each of its conditions against the same
//! condition, robot, seed and step budget in its baseline grid, and both against PPO with the true
//! reward.
//!
//! - **baseline**, chosen per robot (a lever grid on the main job's settings has parity's runs as
//!   Hopper's control and a linear reward model's as Walker2d's): the `paper` grid, unless another
//!   grid that is not a lever is strictly nearer: its runs of the robot's conditions, seeds and steps differ from the lever's runs in
//!   fewer settings (the summaries' configs, resolved with the built-in defaults; counted on the
//!   matched run that differs most, so a grid equal on one robot and far on another does not stand
//!   in; a grid of the lever's very settings is a replicate, not a baseline; ties: more matched
//!   runs): `parity` for a lever on the parity candidate. A lever grid that became a default
//!   ([`DEFAULT_LEVERS`]) is a candidate too, its PPO runs those of the grid it was measured on.
//! - **ratio to PPO**: a run's final return divided by the IQM of the baseline grid's PPO runs on
//!   its robot (the `paper` grid's where the baseline has none: the same settings); pooled over
//!   robots as the IQM of those ratios with a bootstrap CI stratified by robot.
//!   The baseline's ratio is taken over the lever's seeds only, so both rows compare like with
//!   like.
//! - **P(lever > default)**: the probability that a run with the lever ends above a run without
//!   it, averaged over robots, with its stratified-bootstrap CI (`stats`).

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;

use crate::stats::{self, Estimate, REPS, SEED};
use crate::summary::Summary;

/// The grid of today's defaults: the levers' baseline unless another grid's settings are nearer.
pub const BASELINE_GRID: &str = "paper";

/// Lever grids whose settings became the main job's on some robots (`deploy/configs/default.toml`),
/// each with the grid it was measured on: a baseline candidate like a grid that is not a lever, so
/// a lever measured on top of one (Swimmer's entropy bonus on its linear reward model) is compared
/// with it, and PPO's runs are that grid's (a lever grid runs none).
pub const DEFAULT_LEVERS: [(&str, &str); 2] = [
    ("lever-linear-reward", "parity"),
    ("lever-action-squares", "parity"),
];

/// The grid a default lever was measured on ([`DEFAULT_LEVERS`]).
fn measured_on(grid: &str) -> Option<&'static str> {
    DEFAULT_LEVERS
        .iter()
        .find(|(lever, _)| *lever == grid)
        .map(|(_, on)| *on)
}

/// Whether `a` and `b` are runs of the same robot, condition, seed and step budget.
pub(crate) fn same_run(a: &Summary, b: &Summary) -> bool {
    a.robot == b.robot
        && a.condition == b.condition
        && a.seed == b.seed
        && a.total_timesteps == b.total_timesteps
}

/// The grid the lever grid `grid` (its runs `runs`) is measured against; see the module's notes.
fn baseline_grid<'a>(grid: &str, runs: &[&Summary], all: &'a [Summary]) -> Option<&'a str> {
    // The lever's runs' settings, resolved once for every candidate grid.
    let mine: Vec<(&Summary, _)> = runs
        .iter()
        .filter_map(|r| Some((*r, crate::teachers::resolved(&r.config)?)))
        .collect();
    // Per grid: the settings its runs differ in from the lever's on the run that differs most,
    // and how many of the lever's runs it has.
    let distance = |g: &str| -> Option<(usize, usize)> {
        let diffs: Vec<usize> = mine
            .iter()
            .filter_map(|(r, settings)| {
                let b = all.iter().find(|b| b.grid == g && same_run(r, b))?;
                Some(crate::teachers::differing(
                    settings,
                    &crate::teachers::resolved(&b.config)?,
                ))
            })
            .collect();
        Some((*diffs.iter().max()?, diffs.len()))
    };
    let paper = distance(BASELINE_GRID);
    let grids: BTreeSet<&str> = all
        .iter()
        .map(|s| s.grid.as_str())
        .filter(|g| {
            *g != grid
                && *g != BASELINE_GRID
                && (!g.starts_with("lever-") || measured_on(g).is_some())
        })
        .collect();
    // Another grid only where it is strictly nearer than the paper grid, and not the lever's own
    // settings (a replicate; a lever switched outside the config, as an environment variable,
    // looks like one of the paper grid, which then stays the baseline).
    let nearest = grids
        .into_iter()
        .filter_map(|g| Some((distance(g)?, g)))
        .filter(|((worst, _), _)| *worst > 0)
        .min_by(|((w1, n1), _), ((w2, n2), _)| w1.cmp(w2).then(n2.cmp(n1)));
    match (paper, nearest) {
        (Some((p, _)), Some(((w, _), g))) if w < p => Some(g),
        (None, Some((_, g))) => Some(g),
        (Some(_), _) => Some(BASELINE_GRID),
        (None, None) => None,
    }
}

/// Per robot: the lever's and the baseline's final returns (same seeds) and PPO's IQM.
struct Cell {
    lever: Vec<f64>,
    baseline: Vec<f64>,
    ppo: f64,
}

fn fmt(e: &Estimate, digits: usize) -> String {
    crate::cells::fmt_est(e, digits)
}

/// The markdown section for a `lever-*` grid (its runs `runs`; `all`: every summary, for the
/// baseline's and PPO's runs), or `None` for any other grid or when no baseline run matches.
pub fn section(grid: &str, runs: &[&Summary], all: &[Summary]) -> Option<String> {
    if !grid.starts_with("lever-") {
        return None;
    }
    let conditions: BTreeSet<&str> = runs.iter().map(|s| s.condition.as_str()).collect();
    // Each robot's own baseline: a lever grid may span robots whose nearest control differs (the
    // main job's settings are parity's on Hopper, a linear reward model's on Walker2d).
    let robots: BTreeSet<&str> = runs.iter().map(|s| s.robot.as_str()).collect();
    let bases: BTreeMap<String, &str> = robots
        .into_iter()
        .filter_map(|robot| {
            let mine: Vec<&Summary> = runs.iter().copied().filter(|s| s.robot == robot).collect();
            Some((robot.to_string(), baseline_grid(grid, &mine, all)?))
        })
        .collect();
    let distinct: BTreeSet<&str> = bases.values().copied().collect();
    let mut md = String::new();
    let base_name = match distinct.iter().next() {
        Some(only) if distinct.len() == 1 => {
            let _ = writeln!(
                md,
                "### The lever against its baseline, grid `{only}` (grid `{grid}`)\n"
            );
            format!("grid `{only}`")
        }
        Some(_) => {
            let each: Vec<String> = bases
                .iter()
                .map(|(robot, g)| format!("{} `{g}`", crate::cells::robot_title(robot)))
                .collect();
            let _ = writeln!(
                md,
                "### The lever against each robot's baseline (grid `{grid}`)\n\nBaselines: {}.\n",
                each.join(", ")
            );
            "each robot's baseline grid".to_string()
        }
        None => return None,
    };
    let _ = writeln!(
        md,
        "Each condition with the lever against the same condition, robot, seed and step budget in {base_name} \
         (the `{BASELINE_GRID}` grid unless a grid that is not a lever runs settings nearer the \
         lever's on that robot: fewer differ on the run that differs most). Ratio to PPO: final return over the IQM of the baseline grid's PPO runs on the robot \
         (the `{BASELINE_GRID}` grid's where it has none); pooled: IQM of the ratios over robots and seeds, 95 % \
         bootstrap CI stratified by robot; the default's ratio over the lever's seeds only. P(lever > \
         default): probability of improvement averaged over robots, 95 % CI.\n"
    );
    let _ = writeln!(
        md,
        "| condition | robots (runs) | ratio to PPO, lever | ratio to PPO, default | P(lever > default) |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|");
    let mut per_robot = String::new();
    let mut any = false;
    for condition in &conditions {
        let cells = cells(runs, all, condition, &bases);
        if cells.is_empty() {
            continue;
        }
        any = true;
        let ratios = |pick: fn(&Cell) -> &Vec<f64>| -> Vec<Vec<f64>> {
            cells
                .values()
                .map(|c| pick(c).iter().map(|r| r / c.ppo).collect())
                .collect()
        };
        let lever = stats::stratified(&ratios(|c| &c.lever), stats::iqm, REPS, SEED);
        let base = stats::stratified(&ratios(|c| &c.baseline), stats::iqm, REPS, SEED);
        let pairs: Vec<(Vec<f64>, Vec<f64>)> = cells
            .values()
            .map(|c| (c.lever.clone(), c.baseline.clone()))
            .collect();
        let p = stats::probability_of_improvement(&pairs, REPS, SEED);
        let n: usize = cells.values().map(|c| c.lever.len()).sum();
        // One seed a robot: the stratified bootstrap has nothing to resample, so no interval.
        let one_seed = cells.values().all(|c| c.lever.len() < 2);
        let show = |e: &Estimate| {
            if one_seed {
                format!("{:.2} (one seed: no CI)", e.value)
            } else {
                fmt(e, 2)
            }
        };
        let _ = writeln!(
            md,
            "| {condition} | {} ({n}) | {} | {} | {} |",
            cells.len(),
            show(&lever),
            show(&base),
            show(&p)
        );
        for (robot, c) in &cells {
            let _ = writeln!(
                per_robot,
                "| {condition} | {} | {} | {} | {:.0} |",
                crate::cells::robot_title(robot),
                returns(&c.lever),
                returns(&c.baseline),
                c.ppo
            );
        }
    }
    if !any {
        return None;
    }
    let _ = writeln!(
        md,
        "\nPer robot, final return of each seed (lever; default on the same seeds) and PPO's IQM:\n"
    );
    let _ = writeln!(md, "| condition | robot | lever | default | PPO |");
    let _ = writeln!(md, "|---|---|---|---|---|");
    md.push_str(&per_robot);
    let _ = writeln!(md);
    Some(md)
}

fn returns(v: &[f64]) -> String {
    v.iter()
        .map(|r| format!("{r:.0}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// robot -> the lever's runs of `condition`, the baseline's (`bases`: each robot's baseline grid)
/// on the same seeds and steps, PPO's IQM; robots without a baseline run or PPO are left out.
fn cells(
    runs: &[&Summary],
    all: &[Summary],
    condition: &str,
    bases: &BTreeMap<String, &str>,
) -> BTreeMap<String, Cell> {
    let mut out = BTreeMap::new();
    let robots: BTreeSet<&str> = runs
        .iter()
        .filter(|s| s.condition == condition)
        .map(|s| s.robot.as_str())
        .collect();
    for robot in robots {
        let Some(&base_grid) = bases.get(robot) else {
            continue;
        };
        let ppo_of = |g: &str| -> Vec<f64> {
            all.iter()
                .filter(|s| s.grid == g && s.robot == robot && s.condition == "ppo")
                .map(|s| s.final_return)
                .collect()
        };
        let mut ppo = ppo_of(base_grid);
        if let (true, Some(on)) = (ppo.is_empty(), measured_on(base_grid)) {
            ppo = ppo_of(on);
        }
        if ppo.is_empty() {
            ppo = ppo_of(BASELINE_GRID);
        }
        if ppo.is_empty() {
            continue;
        }
        let ppo = stats::iqm(&ppo);
        let (mut lever, mut baseline) = (Vec::new(), Vec::new());
        let mut mine: Vec<&&Summary> = runs
            .iter()
            .filter(|s| s.condition == condition && s.robot == robot)
            .collect();
        mine.sort_by_key(|s| s.seed);
        for s in mine {
            if let Some(b) = all.iter().find(|b| b.grid == base_grid && same_run(s, b)) {
                lever.push(s.final_return);
                baseline.push(b.final_return);
            }
        }
        if !lever.is_empty() && ppo.abs() > 0.0 {
            out.insert(
                robot.to_string(),
                Cell {
                    lever,
                    baseline,
                    ppo,
                },
            );
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A summary; a lever grid's runs change one setting (a baseline of the very same settings
    /// would be a replicate).
    fn run(grid: &str, robot: &str, condition: &str, seed: u64, final_return: f64) -> Summary {
        let mut s = crate::summary::test_run(grid, robot, condition, seed, final_return);
        if grid.starts_with("lever-") {
            s.config = "[agent]\nuncertainty_bonus = 1.0\n".into();
        }
        s
    }

    #[test]
    fn only_lever_grids_with_a_baseline_get_a_section() {
        let all = vec![
            run("paper", "hopper", "rlhp-1400", 1, 1.0),
            run("paper", "hopper", "ppo", 1, 2.0),
            run("lever-x", "ant", "rlhp-1400", 1, 2.0),
        ];
        let paper: Vec<&Summary> = all.iter().filter(|s| s.grid == "paper").collect();
        assert!(section("paper", &paper, &all).is_none());
        // Ant has no baseline run in the paper grid.
        let lever: Vec<&Summary> = all.iter().filter(|s| s.grid == "lever-x").collect();
        assert!(section("lever-x", &lever, &all).is_none());
        // One seed a robot: the values without an interval.
        let mut all = all;
        all.push(run("paper", "ant", "rlhp-1400", 1, 1.0));
        all.push(run("paper", "ant", "ppo", 1, 4.0));
        let lever: Vec<&Summary> = all.iter().filter(|s| s.grid == "lever-x").collect();
        let md = section("lever-x", &lever, &all).unwrap();
        assert!(
            md.contains("| rlhp-1400 | 1 (1) | 0.50 (one seed: no CI) | 0.25 (one seed: no CI) | 1.00 (one seed: no CI) |"),
            "{md}"
        );
    }

    #[test]
    fn ratios_to_ppo_on_the_levers_seeds_and_the_probability_of_improvement() {
        let mut all = Vec::new();
        for (robot, ppo) in [("hopper", 1000.0), ("ant", 500.0)] {
            for seed in 1..=3 {
                let s = seed as f64;
                all.push(run("paper", robot, "ppo", seed, ppo));
                // Default at half of PPO, the lever at PPO's level.
                all.push(run("paper", robot, "rlhp-1400", seed, ppo * 0.5 + s));
                all.push(run("lever-x", robot, "rlhp-1400", seed, ppo + s));
            }
            // A baseline seed the lever did not run, far off: never taken.
            all.push(run("paper", robot, "rlhp-1400", 4, 1e6));
        }
        // A lever run with no baseline seed is left out.
        all.push(run("lever-x", "hopper", "rlhp-1400", 9, -1e6));
        let lever: Vec<&Summary> = all.iter().filter(|s| s.grid == "lever-x").collect();
        let md = section("lever-x", &lever, &all).unwrap();
        assert!(md.contains("(grid `lever-x`)"), "{md}");
        assert!(!md.contains("no CI"), "{md}");
        // Ratios: lever 1.000-1.006 on both robots, default 0.500-0.506.
        assert!(md.contains("| rlhp-1400 | 2 (6) | 1.00 ["), "{md}");
        assert!(md.contains("| 0.50 ["), "{md}");
        // The lever beats the default on every pair.
        assert!(md.contains("| 1.00 [1.00, 1.00] |"), "{md}");
        assert!(
            md.contains("| rlhp-1400 | Hopper | 1001, 1002, 1003 | 501, 502, 503 | 1000 |"),
            "{md}"
        );
        assert!(
            md.contains("| rlhp-1400 | Ant | 501, 502, 503 | 251, 252, 253 | 500 |"),
            "{md}"
        );
        assert!(!md.contains("1000000"), "{md}");
    }

    #[test]
    fn a_lever_on_the_parity_settings_is_measured_against_the_parity_grid() {
        let config = |bonus: f64, keep: bool| {
            format!(
                "[agent]\nuncertainty_bonus = {bonus}\n[predictor]\nkeep_freed_memory = {keep}\n"
            )
        };
        let with = |grid: &str, robot: &str, condition: &str, seed: u64, r: f64, c: &str| {
            let mut s = run(grid, robot, condition, seed, r);
            s.config = c.to_string();
            s
        };
        let (paper, parity, lever) = (config(0.0, false), config(0.0, true), config(1.0, true));
        let mut all = Vec::new();
        for seed in 1..=2 {
            for robot in ["hopper", "ant"] {
                all.push(with("paper", robot, "ppo", seed, 1000.0, &paper));
                all.push(with("paper", robot, "rlhp-1400", seed, 100.0, &paper));
                all.push(with("parity", robot, "rlhp-1400", seed, 900.0, &parity));
                all.push(with("lever-b", robot, "rlhp-1400", seed, 500.0, &lever));
            }
            // A grid on the lever's settings on one robot and far from them on the other: the
            // nearest on its worst robot is what counts (here parity, one setting off on both).
            let far = "[agent]\nuncertainty_bonus = 1.0\n[agent.ppo]\nent_coef = 0.5\n[predictor]\nkeep_freed_memory = false\nepochs_per_round = 3\n";
            all.push(with("mixed", "hopper", "rlhp-1400", seed, 1e4, &lever));
            // The lever's very settings in another grid: a replicate, never the baseline.
            for robot in ["hopper", "ant"] {
                all.push(with("rerun", robot, "rlhp-1400", seed, 1e4, &lever));
            }
            all.push(with("mixed", "ant", "rlhp-1400", seed, 1e4, far));
            // PPO under the parity settings on Ant only.
            all.push(with("parity", "ant", "ppo", seed, 2000.0, &parity));
        }
        let lever_runs: Vec<&Summary> = all.iter().filter(|s| s.grid == "lever-b").collect();
        let md = section("lever-b", &lever_runs, &all).unwrap();
        assert!(md.contains("against its baseline, grid `parity`"), "{md}");
        // Against parity's 900s the lever loses every pair (against paper's 100s it would win).
        assert!(md.contains("| 0.00 [0.00, 0.00] |"), "{md}");
        // Ant's PPO is the parity grid's own, Hopper's the paper grid's.
        assert!(
            md.contains("| rlhp-1400 | Ant | 500, 500 | 900, 900 | 2000 |"),
            "{md}"
        );
        assert!(
            md.contains("| rlhp-1400 | Hopper | 500, 500 | 900, 900 | 1000 |"),
            "{md}"
        );
        // A lever on the paper's settings is nearer the paper grid and measured against it.
        for s in all.iter_mut().filter(|s| s.grid == "lever-b") {
            s.config = config(1.0, false);
        }
        let lever_runs: Vec<&Summary> = all.iter().filter(|s| s.grid == "lever-b").collect();
        let md = section("lever-b", &lever_runs, &all).unwrap();
        assert!(md.contains("against its baseline, grid `paper`"), "{md}");
        assert!(md.contains("| 1.00 [1.00, 1.00] |"), "{md}");
    }

    /// A lever on top of a lever that became a default (`DEFAULT_LEVERS`) is measured against that
    /// lever's grid, with the PPO of the grid it was measured on; any other lever grid, however
    /// near, is never a baseline.
    #[test]
    fn a_lever_on_a_default_levers_settings_is_measured_against_that_lever() {
        let (default_lever, on) = DEFAULT_LEVERS[0];
        let config = |bonus: f64, keep: bool, ent: f64| {
            format!(
                "[agent]\nuncertainty_bonus = {bonus}\n[agent.ppo]\nent_coef = {ent}\n[predictor]\nkeep_freed_memory = {keep}\n"
            )
        };
        let with = |grid: &str, condition: &str, seed: u64, r: f64, c: &str| {
            let mut s = run(grid, "swimmer", condition, seed, r);
            s.config = c.to_string();
            s
        };
        let mut all = Vec::new();
        for seed in 1..=3 {
            let paper = config(0.0, false, 0.0);
            all.push(with("paper", "ppo", seed, 80.0, &paper));
            all.push(with("paper", "rlhp-1400", seed, 10.0, &paper));
            all.push(with(on, "ppo", seed, 100.0, &config(0.0, true, 0.0)));
            all.push(with(on, "rlhp-1400", seed, 20.0, &config(0.0, true, 0.0)));
            all.push(with(
                default_lever,
                "rlhp-1400",
                seed,
                50.0,
                &config(1.0, true, 0.0),
            ));
            all.push(with(
                "lever-a-other",
                "rlhp-1400",
                seed,
                1e4,
                &config(1.0, true, 0.5),
            ));
            all.push(with(
                "lever-b",
                "rlhp-1400",
                seed,
                60.0,
                &config(1.0, true, 0.3),
            ));
        }
        let md = |all: &[Summary]| {
            let lever_runs: Vec<&Summary> = all.iter().filter(|s| s.grid == "lever-b").collect();
            section("lever-b", &lever_runs, all).unwrap()
        };
        let text = md(&all);
        assert!(
            text.contains(&format!("against its baseline, grid `{default_lever}`")),
            "{text}"
        );
        // 60s against the default lever's 50s (not parity's 20s, nor the 1e4 of a lever grid as
        // near that sorts first), over the PPO of the grid it was measured on (100, not the
        // paper's 80).
        assert!(
            text.contains("| rlhp-1400 | Swimmer | 60, 60, 60 | 50, 50, 50 | 100 |"),
            "{text}"
        );
        // Without that PPO, the paper grid's.
        all.retain(|s| !(s.grid == on && s.condition == "ppo"));
        assert!(md(&all).contains("| 50, 50, 50 | 80 |"), "{}", md(&all));
    }
    /// A lever grid over robots whose controls live in different grids: each robot is measured
    /// against its own nearest grid, and the header names each robot's.
    #[test]
    fn each_robot_is_measured_against_its_own_nearest_baseline() {
        let (default_lever, on) = DEFAULT_LEVERS[0];
        let config = |linear: bool, plain: bool| {
            let activation = if linear { "identity" } else { "leaky-relu" };
            let engine = if plain { "plain" } else { "candle" };
            format!("[predictor]\nactivation = \"{activation}\"\nengine = \"{engine}\"\n")
        };
        let with = |grid: &str, robot: &str, condition: &str, seed: u64, r: f64, c: &str| {
            let mut s = run(grid, robot, condition, seed, r);
            s.config = c.to_string();
            s
        };
        let mut all = Vec::new();
        for seed in 1..=2 {
            for robot in ["hopper", "walker2d"] {
                all.push(with(on, robot, "ppo", seed, 1000.0, &config(false, false)));
                all.push(with(
                    on,
                    robot,
                    "rlhp-1400",
                    seed,
                    400.0,
                    &config(false, false),
                ));
                all.push(with(
                    default_lever,
                    robot,
                    "rlhp-1400",
                    seed,
                    600.0,
                    &config(true, false),
                ));
            }
            // The lever: the plain engine on the MLP for Hopper, on the linear model for Walker2d
            // (each robot's main-job settings).
            all.push(with(
                "lever-c",
                "hopper",
                "rlhp-1400",
                seed,
                500.0,
                &config(false, true),
            ));
            all.push(with(
                "lever-c",
                "walker2d",
                "rlhp-1400",
                seed,
                500.0,
                &config(true, true),
            ));
        }
        let lever_runs: Vec<&Summary> = all.iter().filter(|s| s.grid == "lever-c").collect();
        let md = section("lever-c", &lever_runs, &all).unwrap();
        assert!(
            md.contains("against each robot's baseline (grid `lever-c`)"),
            "{md}"
        );
        assert!(
            md.contains(&format!(
                "Baselines: Hopper `{on}`, Walker2d `{default_lever}`."
            )),
            "{md}"
        );
        // Hopper against parity's 400s (wins), Walker2d against the linear model's 600s (loses),
        // both over the PPO of the grid the default lever was measured on.
        assert!(
            md.contains("| rlhp-1400 | Hopper | 500, 500 | 400, 400 | 1000 |"),
            "{md}"
        );
        assert!(
            md.contains("| rlhp-1400 | Walker2d | 500, 500 | 600, 600 | 1000 |"),
            "{md}"
        );
        // P averaged over the two robots: 1 on Hopper, 0 on Walker2d.
        assert!(md.contains("| rlhp-1400 | 2 (4) | 0.50 ["), "{md}");
        assert!(md.contains("| 0.50 [0.50, 0.50] |"), "{md}");
    }
}

//! The weak-teacher table of the report: for a grid whose label conditions name teacher presets
//! (`rlhps-1400-stoc`, see `deploy/experiments/teachers.toml`), RLHP (oracle) and RLHPS (scaled) at
//! the same label budget under each teacher, per robot and pooled over robots, with the
//! probability that RLHPS beats RLHP under that teacher: where scaled preferences keep their
//! advantage and where they lose it.
//!
//! A cell the grid did not run (the perfect teacher's, or every RLHP cell of a grid that runs
//! scaled answers only, as `scaled-bt-robust` against its control `rlhp-robust`) comes from another
//! grid's runs of the same condition, robot, seeds and step budget **and the same config apart
//! from what the condition sets** ([`comparable`]): the paper grid runs the perfect teacher on the
//! defaults already, so the teachers grid does not run it twice; a grid of another objective, query
//! selection or loss never stands in.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;

use rlhps_run::kind::LabelerKind;
use rlhps_run::teacher::PERFECT;

use crate::grid::{Condition, TEACHER_PRESETS};
use crate::stats::{self, Estimate, REPS, SEED};
use crate::summary::Summary;

/// (labeler kind, label budget, teacher) of a label condition; `None` for PPO and the estimator.
fn parts(condition: &str) -> Option<(&'static str, u64, &'static str)> {
    match Condition::parse(condition).ok()? {
        Condition::Pipeline {
            kind,
            labels,
            predict_share: None,
            teacher,
        } if matches!(kind, LabelerKind::Oracle | LabelerKind::Scaled) => {
            Some((kind.name(), labels, teacher.unwrap_or(PERFECT)))
        }
        _ => None,
    }
}

/// Config keys a run's condition, robot and seed set (or that only another labeler kind reads:
/// the scaled rule, the person's page), left out when two runs' configs are compared: everything
/// else must agree.
const CONDITION_KEYS: [&str; 10] = [
    "env",
    "seed",
    "agent.total_timesteps",
    "agent.reward",
    "labeler.kind",
    "labeler.total_labels",
    "labeler.teacher",
    "labeler.scaled_rule",
    "labeler.scaled_tau",
    "labeler.human",
];

/// A run config's settings by dotted key, resolved first (every field with its value, the
/// built-in default where the text names none: a field a later commit added counts as its default
/// in a run from before it); `None` where the text is not a config.
pub(crate) fn resolved(config: &str) -> Option<BTreeMap<String, toml::Value>> {
    let text = rlhps_run::config::RunConfig::parse(config, "summary")
        .ok()?
        .to_toml();
    let mut out = BTreeMap::new();
    flatten("", &text.parse().ok()?, &mut out);
    Some(out)
}

/// How many of [`resolved`] settings `a` has that `b` lacks or holds another value of.
pub(crate) fn differing(
    a: &BTreeMap<String, toml::Value>,
    b: &BTreeMap<String, toml::Value>,
) -> usize {
    a.iter()
        .filter(|(k, v)| b.get(*k).is_none_or(|w| w != *v))
        .count()
}

/// `t`'s values by dotted key under `prefix`, tables flattened.
fn flatten(prefix: &str, t: &toml::Table, out: &mut BTreeMap<String, toml::Value>) {
    for (k, v) in t {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(inner) => flatten(&key, inner, out),
            other => {
                out.insert(key, other.clone());
            }
        }
    }
}

/// Whether runs of configs `a` and `b` may stand in for each other in one table: every setting,
/// apart from what the condition sets, is equal once both are [`resolved`] (a setting a config
/// does not name, e.g. one a later commit added, counts as its built-in default: a run from before
/// `predictor.activation` existed ran the LeakyReLU net, and is no control for a linear one).
pub(crate) fn comparable(a: &str, b: &str) -> bool {
    match (resolved(a), resolved(b)) {
        (Some(a), Some(b)) => without_condition(a) == without_condition(b),
        _ => false,
    }
}

/// `settings` without [`CONDITION_KEYS`] and what lies under them.
fn without_condition(settings: BTreeMap<String, toml::Value>) -> BTreeMap<String, toml::Value> {
    settings
        .into_iter()
        .filter(|(k, _)| {
            !CONDITION_KEYS
                .iter()
                .any(|c| k == c || k.strip_prefix(c).is_some_and(|rest| rest.starts_with('.')))
        })
        .collect()
}

/// robot -> (kind, teacher) -> final returns, for one label budget.
type Cells = BTreeMap<String, BTreeMap<(&'static str, &'static str), Vec<f64>>>;

/// The estimate with its interval (the report's format), only the value for a single run.
fn fmt(e: &Estimate, digits: usize, n: usize) -> String {
    if !e.value.is_finite() {
        return "-".into();
    }
    if n < 2 {
        return format!("{:.d$}", e.value, d = digits);
    }
    crate::cells::fmt_est(e, digits)
}

/// The markdown section for `grid` (its runs `runs`; `all` are every summary, for the perfect
/// teacher's runs of another grid), or `None` when no condition of the grid names a teacher and
/// every budget of scaled answers has binary ones beside it, in the grid or a comparable control.
pub fn section(grid: &str, runs: &[&Summary], all: &[Summary]) -> Option<String> {
    // A budget with a weak teacher, or one where the grid ran scaled answers only (so that its
    // comparison with binary answers comes from a comparable control grid, e.g. `scaled-bt-soft`
    // against the grids that ran the main job's RLHP; a scaled-only budget that finds no such
    // control has nothing to compare: no table).
    let label_runs: Vec<_> = runs.iter().filter_map(|s| parts(&s.condition)).collect();
    let weak = |l: u64| label_runs.iter().any(|(_, m, t)| *m == l && *t != PERFECT);
    let budgets: BTreeSet<u64> = label_runs
        .iter()
        .filter(|(kind, l, _)| {
            weak(*l)
                || (*kind == "scaled"
                    && !label_runs.iter().any(|(k, m, _)| *k == "oracle" && m == l))
        })
        .map(|(_, l, _)| *l)
        .collect();
    let mut md = String::new();
    for budget in budgets {
        let (cells, borrowed) = cells(grid, runs, all, budget);
        let binary = cells
            .values()
            .any(|by| by.keys().any(|(k, _)| *k == "oracle"));
        if weak(budget) || binary {
            write_budget(&mut md, grid, budget, &cells, &borrowed);
        }
    }
    (!md.is_empty()).then_some(md)
}

/// The final returns by robot, kind and teacher at `budget`, and the grids the perfect teacher's
/// runs were taken from (when not this one).
fn cells(grid: &str, runs: &[&Summary], all: &[Summary], budget: u64) -> (Cells, BTreeSet<String>) {
    let mut cells: Cells = BTreeMap::new();
    // The seeds and step budget of this grid's runs at this budget, per robot, and its seeds per
    // robot and teacher: a borrowed cell must match the seeds its row ran here (a row this grid
    // did not run at all, e.g. the perfect row of a grid that ran only other teachers: the seeds
    // of its other rows), so every row compares like with like. A robot this grid ran only under
    // the perfect teacher borrows too (its RLHP row from the comparable control).
    let mut seeds: BTreeMap<&str, BTreeSet<u64>> = BTreeMap::new();
    let mut row_seeds: BTreeMap<(&str, &str), BTreeSet<u64>> = BTreeMap::new();
    let mut steps: BTreeMap<&str, BTreeSet<u64>> = BTreeMap::new();
    for s in runs {
        if let Some((kind, labels, teacher)) = parts(&s.condition)
            && labels == budget
        {
            cells
                .entry(s.robot.clone())
                .or_default()
                .entry((kind, teacher))
                .or_default()
                .push(s.final_return);
            row_seeds
                .entry((&s.robot, teacher))
                .or_default()
                .insert(s.seed);
            seeds.entry(&s.robot).or_default().insert(s.seed);
            steps.entry(&s.robot).or_default().insert(s.total_timesteps);
        }
    }
    // One config of this grid's runs per robot: a borrowed run must be comparable to it.
    let mut reference: BTreeMap<&str, &str> = BTreeMap::new();
    for s in runs {
        if parts(&s.condition).is_some_and(|(_, l, _)| l == budget) {
            reference.entry(&s.robot).or_insert(&s.config);
        }
    }
    let mut borrowed = BTreeSet::new();
    for (robot, by) in cells.iter_mut() {
        let (Some(seeds), Some(steps), Some(config)) = (
            seeds.get(robot.as_str()),
            steps.get(robot.as_str()),
            reference.get(robot.as_str()),
        ) else {
            continue;
        };
        let wanted: BTreeSet<&'static str> = std::iter::once(PERFECT)
            .chain(by.keys().map(|(_, t)| *t))
            .collect();
        for kind in ["oracle", "scaled"] {
            for &teacher in &wanted {
                if by.contains_key(&(kind, teacher)) {
                    continue;
                }
                let seeds = row_seeds.get(&(robot.as_str(), teacher)).unwrap_or(seeds);
                let mut found: BTreeMap<u64, (&str, f64)> = BTreeMap::new();
                for s in all.iter().filter(|s| {
                    s.grid != grid
                        && s.robot == *robot
                        && seeds.contains(&s.seed)
                        && steps.contains(&s.total_timesteps)
                        && parts(&s.condition) == Some((kind, budget, teacher))
                        && comparable(&s.config, config)
                }) {
                    // One run per seed (the first grid by name when several ran it).
                    found
                        .entry(s.seed)
                        .or_insert((s.grid.as_str(), s.final_return));
                }
                if !found.is_empty() {
                    borrowed.extend(found.values().map(|(g, _)| g.to_string()));
                    by.insert((kind, teacher), found.values().map(|(_, v)| *v).collect());
                }
            }
        }
    }
    (cells, borrowed)
}

/// The teachers in the table's order: perfect, then the presets.
fn teachers(cells: &Cells) -> Vec<&'static str> {
    let present: BTreeSet<&str> = cells
        .values()
        .flat_map(|by| by.keys().map(|(_, t)| *t))
        .collect();
    std::iter::once(PERFECT)
        .chain(TEACHER_PRESETS)
        .filter(|t| present.contains(t))
        .collect()
}

/// P(RLHPS > RLHP) under `teacher` on the given robots; RLHP's perfect runs stand in for a
/// teacher that shapes scaled answers only (`noisy-slider`). Returns the estimate and whether
/// the perfect RLHP stood in.
fn improvement(
    robots: &[&BTreeMap<(&'static str, &'static str), Vec<f64>>],
    teacher: &str,
) -> (Estimate, bool, usize) {
    let mut stand_in = false;
    let pairs: Vec<(Vec<f64>, Vec<f64>)> = robots
        .iter()
        .filter_map(|by| {
            let x = by.get(&("scaled", teacher))?;
            let y = match by.get(&("oracle", teacher)) {
                Some(y) => y,
                None => {
                    stand_in = true;
                    by.get(&("oracle", PERFECT))?
                }
            };
            Some((x.clone(), y.clone()))
        })
        .collect();
    let n = pairs.len();
    (
        stats::probability_of_improvement(&pairs, REPS, SEED),
        stand_in,
        n,
    )
}

/// One table row: the teacher, the two cells and P(RLHPS > RLHP) (marked * where the perfect RLHP
/// stood in).
fn row(
    md: &mut String,
    teacher: &str,
    rlhp: &str,
    rlhps: &str,
    (p, stand_in, n): (Estimate, bool, usize),
) {
    let _ = writeln!(
        md,
        "| {teacher} | {rlhp} | {rlhps} | {}{} |",
        if n == 0 { "-".into() } else { fmt(&p, 2, 2) },
        if stand_in && n > 0 { " *" } else { "" }
    );
}

fn write_budget(
    md: &mut String,
    grid: &str,
    budget: u64,
    cells: &Cells,
    borrowed: &BTreeSet<String>,
) {
    let rows = teachers(cells);
    let _ = writeln!(md, "### Teachers at {budget} labels (grid `{grid}`)\n");
    let _ = writeln!(
        md,
        "RLHP (binary answers, `oracle`) and RLHPS (scaled answers, `scaled`) at {budget} labels under each \
         simulated teacher (`[labeler.teacher]` presets: `stoc` Boltzmann beta = 1, `mistake` 10 % flipped, \
         `skip` and `equal` thresholds at 10 % of the mean clip return, `myopic` gamma = 0.9, `noisy-slider` \
         z + N(0, 0.1) rounded to 0.1, scaled only). IQM of the final return over seeds, 95 % bootstrap CI; \
         P(RLHPS > RLHP) under the same teacher (for `noisy-slider`: against the perfect RLHP, marked *).{}\n",
        if borrowed.is_empty() {
            String::new()
        } else {
            format!(
                " The cells this grid did not run are those of grid {} (same conditions, seeds, step budget and config apart from the condition).",
                borrowed
                    .iter()
                    .map(|g| format!("`{g}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        }
    );
    for (robot, by) in cells {
        let _ = writeln!(
            md,
            "**{}**\n\n| teacher | RLHP IQM [95 % CI] | RLHPS IQM [95 % CI] | P(RLHPS > RLHP) [95 % CI] |\n|---|---|---|---|",
            crate::cells::robot_title(robot)
        );
        for t in &rows {
            let cell = |kind| {
                by.get(&(kind, *t)).map_or("-".to_string(), |v| {
                    fmt(
                        &stats::stratified(std::slice::from_ref(v), stats::iqm, REPS, SEED),
                        0,
                        v.len(),
                    ) + &format!(" (n={})", v.len())
                })
            };
            row(
                md,
                t,
                &cell("oracle"),
                &cell("scaled"),
                improvement(&[by], t),
            );
        }
        let _ = writeln!(md);
    }
    if cells.len() < 2 {
        return;
    }
    // Pooled over robots: each run divided by its robot's perfect-teacher RLHP IQM.
    let norm: Vec<BTreeMap<(&str, &str), Vec<f64>>> = cells
        .values()
        .filter_map(|by| {
            let base = stats::iqm(by.get(&("oracle", PERFECT))?);
            (base.is_finite() && base.abs() > 1e-9).then(|| {
                by.iter()
                    .map(|(k, v)| (*k, v.iter().map(|x| x / base).collect()))
                    .collect()
            })
        })
        .collect();
    let _ = writeln!(
        md,
        "**Pooled over {} robots** (final return divided by the robot's perfect-teacher RLHP IQM, so perfect RLHP = 1; \
         the CI resamples seeds within each robot; P averages the robots)\n\n\
         | teacher | RLHP normalised IQM [95 % CI] | RLHPS normalised IQM [95 % CI] | P(RLHPS > RLHP) [95 % CI] |\n|---|---|---|---|",
        cells.len()
    );
    let all: Vec<&BTreeMap<(&str, &str), Vec<f64>>> = cells.values().collect();
    for t in &rows {
        let pooled = |kind| {
            let tasks: Vec<Vec<f64>> = norm
                .iter()
                .filter_map(|by| by.get(&(kind, *t)).cloned())
                .collect();
            if tasks.is_empty() {
                return "-".to_string();
            }
            let n = tasks.iter().map(Vec::len).sum();
            fmt(&stats::stratified(&tasks, stats::iqm, REPS, SEED), 2, n) + &format!(" (n={n})")
        };
        row(
            md,
            t,
            &pooled("oracle"),
            &pooled("scaled"),
            improvement(&all, t),
        );
    }
    let _ = writeln!(md);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(grid: &str, robot: &str, condition: &str, seed: u64, final_return: f64) -> Summary {
        crate::summary::test_run(grid, robot, condition, seed, final_return)
    }

    #[test]
    fn a_grid_without_teachers_has_no_section() {
        let all = vec![
            run("paper", "hopper", "rlhp-1400", 1, 1.0),
            run("paper", "hopper", "rlhps-1400", 1, 2.0),
            run("paper", "hopper", "demo30-1400", 1, 2.0),
        ];
        let refs: Vec<&Summary> = all.iter().collect();
        assert!(section("paper", &refs, &all).is_none());
    }

    #[test]
    fn borrows_the_perfect_teacher_from_another_grid_on_the_same_seeds_only() {
        let mut all = Vec::new();
        for robot in ["hopper", "halfcheetah"] {
            for seed in 1..=3 {
                let s = seed as f64;
                all.push(run("teachers", robot, "rlhp-1400-mistake", seed, 100.0 + s));
                all.push(run("teachers", robot, "rlhps-1400-mistake", seed, 50.0 + s));
                all.push(run(
                    "teachers",
                    robot,
                    "rlhps-1400-noisy-slider",
                    seed,
                    300.0 + s,
                ));
                all.push(run("paper", robot, "rlhp-1400", seed, 200.0 + s));
                all.push(run("paper", robot, "rlhps-1400", seed, 400.0 + s));
            }
            // A seed the teachers grid did not run, far off: it must not be taken.
            all.push(run("paper", robot, "rlhp-1400", 4, 1e6));
            // The same seeds of a grid of another config (sorts before `paper`): never taken.
            for seed in 1..=3 {
                let mut s = run("other-objective", robot, "rlhp-1400", seed, -1e6);
                s.config = "[agent]\nobjective = \"backflip\"\n".into();
                all.push(s);
            }
            all.push(run("paper", robot, "ppo", 1, 5.0));
        }
        let refs: Vec<&Summary> = all.iter().filter(|s| s.grid == "teachers").collect();
        let md = section("teachers", &refs, &all).unwrap();
        assert!(
            md.contains("### Teachers at 1400 labels (grid `teachers`)"),
            "{md}"
        );
        assert!(md.contains("are those of grid `paper`"), "{md}");
        assert!(!md.contains("`other-objective`"), "{md}");
        // Perfect: RLHP 201..203, RLHPS 401..403 -> IQM (mean of 3) 202 and 402; RLHPS always wins.
        assert!(
            md.contains(
                "| perfect | 202 [201, 203] (n=3) | 402 [401, 403] (n=3) | 1.00 [1.00, 1.00] |"
            ),
            "{md}"
        );
        // Mistake: RLHPS below RLHP on every seed.
        assert!(
            md.contains(
                "| mistake | 102 [101, 103] (n=3) | 52 [51, 53] (n=3) | 0.00 [0.00, 0.00] |"
            ),
            "{md}"
        );
        // Noisy slider: scaled only, compared with the perfect RLHP (201..203 < 301..303).
        assert!(
            md.contains("| noisy-slider | - | 302 [301, 303] (n=3) | 1.00 [1.00, 1.00] * |"),
            "{md}"
        );
        // Pooled: perfect RLHP normalises to 1 on both robots.
        assert!(md.contains("**Pooled over 2 robots**"), "{md}");
        assert!(md.contains("| perfect | 1.00 ["), "{md}");
        // The rows come in the presets' order after perfect.
        let p = md.find("| perfect |").unwrap();
        let m = md.find("| mistake |").unwrap();
        let n = md.find("| noisy-slider |").unwrap();
        assert!(p < m && m < n);
    }

    #[test]
    fn configs_compare_apart_from_what_the_condition_sets() {
        let a = "env = \"hopper\"\nseed = 1\n[labeler]\nkind = \"scaled\"\ntotal_labels = 700\nscaled_rule = \"bradley-terry\"\n[labeler.teacher]\npreset = \"mistake\"\n[predictor]\nloss = \"robust\"\n";
        let b = "env = \"hopper\"\nseed = 2\n[labeler]\nkind = \"oracle\"\ntotal_labels = 1400\n[predictor]\nloss = \"robust\"\n";
        assert!(comparable(a, b) && comparable(b, a));
        // Another loss, or a setting a condition does not set: not comparable.
        let c = b.replace("robust", "soft");
        assert!(!comparable(a, &c));
        let d = format!("{b}[agent]\nsegment_len = 25\n");
        let e = format!("{b}[agent]\nsegment_len = 50\n");
        assert!(!comparable(&d, &e));
        // A setting one side does not name counts as its default: no objection where the other
        // names the default, an objection where it names another value.
        assert!(comparable(&e, b));
        assert!(!comparable(&d, b));
        assert!(!comparable("not toml [", b));
    }

    #[test]
    fn a_scaled_only_grid_takes_every_rlhp_cell_from_its_comparable_control() {
        let robust = "[labeler]\nscaled_rule = \"bradley-terry\"\n[predictor]\nloss = \"robust\"\n";
        let control = "[predictor]\nloss = \"robust\"\n";
        let mut all = Vec::new();
        for seed in 1..=2 {
            let s = seed as f64;
            for (grid, cond, v, config) in [
                ("scaled-bt-robust", "rlhps-700", 300.0, robust),
                ("scaled-bt-robust", "rlhps-700-mistake", 250.0, robust),
                ("rlhp-robust", "rlhp-700", 200.0, control),
                ("rlhp-robust", "rlhp-700-mistake", 100.0, control),
                // The paper grid's RLHP (soft loss, the defaults): not this grid's control.
                ("paper", "rlhp-700", 1e6, ""),
            ] {
                // The mistake teacher on seed 1 only: the perfect row keeps both seeds.
                if cond.ends_with("-mistake") && seed == 2 {
                    continue;
                }
                let mut r = run(grid, "hopper", cond, seed, v + s);
                r.config = config.into();
                all.push(r);
            }
        }
        let refs: Vec<&Summary> = all
            .iter()
            .filter(|s| s.grid == "scaled-bt-robust")
            .collect();
        let md = section("scaled-bt-robust", &refs, &all).unwrap();
        assert!(md.contains("are those of grid `rlhp-robust`"), "{md}");
        assert!(!md.contains("`paper`"), "{md}");
        // Perfect: RLHP 201, 202 (the control's), RLHPS 301, 302; RLHPS wins on every pair.
        let perfect = md.lines().find(|l| l.starts_with("| perfect |")).unwrap();
        assert!(perfect.starts_with("| perfect | 20"), "{perfect}");
        assert!(perfect.contains("| 30"), "{perfect}");
        assert_eq!(perfect.matches("(n=2)").count(), 2, "{perfect}");
        assert!(perfect.ends_with("| 1.00 [1.00, 1.00] |"), "{perfect}");
        // The mistake row has its own RLHP now (not the perfect one standing in).
        let mistake = md.lines().find(|l| l.starts_with("| mistake |")).unwrap();
        assert!(mistake.starts_with("| mistake | 101 (n=1)"), "{mistake}");
        assert!(
            !mistake.ends_with('*') && !mistake.ends_with("* |"),
            "{mistake}"
        );
    }

    #[test]
    fn a_perfect_teacher_scaled_grid_is_compared_with_each_robots_comparable_rlhp() {
        // As `scaled-bt-soft`: scaled answers only, perfect teacher, each robot on the settings
        // of another control grid (Hopper: parity's; Swimmer: a linear reward model's).
        let linear = "[predictor]\nactivation = \"identity\"\n";
        let mut all = Vec::new();
        for seed in 1..=3 {
            let s = seed as f64;
            for (grid, robot, cond, v, config) in [
                ("scaled-soft", "hopper", "rlhps-1400", 100.0, ""),
                ("scaled-soft", "swimmer", "rlhps-1400", 10.0, linear),
                ("parity", "hopper", "rlhp-1400", 200.0, ""),
                // Parity's Swimmer ran the MLP: not the control of a linear Swimmer.
                ("parity", "swimmer", "rlhp-1400", -1e6, ""),
                ("lever-linear", "swimmer", "rlhp-1400", 20.0, linear),
                // A grid of another loss on the same seeds: never the control.
                (
                    "a-robust",
                    "hopper",
                    "rlhp-1400",
                    1e6,
                    "[predictor]\nloss = \"robust\"\n",
                ),
            ] {
                let mut r = run(grid, robot, cond, seed, v + s);
                r.config = config.into();
                all.push(r);
            }
        }
        let refs: Vec<&Summary> = all.iter().filter(|s| s.grid == "scaled-soft").collect();
        let md = section("scaled-soft", &refs, &all).unwrap();
        assert!(
            md.contains("### Teachers at 1400 labels (grid `scaled-soft`)"),
            "{md}"
        );
        assert!(
            md.contains("are those of grid `lever-linear`, `parity`"),
            "{md}"
        );
        assert!(!md.contains("a-robust"), "{md}");
        // Each robot's scaled runs lose every pair to its control's binary ones.
        for robot in ["**Hopper**", "**Swimmer**"] {
            let perfect = md
                .split(robot)
                .nth(1)
                .and_then(|t| t.lines().find(|l| l.starts_with("| perfect |")))
                .unwrap();
            assert!(perfect.ends_with("| 0.00 [0.00, 0.00] |"), "{perfect}");
        }
        let hopper = md.split("**Hopper**").nth(1).unwrap();
        assert!(
            hopper.contains("| perfect | 202 [201, 203] (n=3) | 102 [101, 103] (n=3) |"),
            "{hopper}"
        );
        assert!(md.contains("**Pooled over 2 robots**"), "{md}");
        // Without a comparable control (another loss), nothing to compare: no section.
        let lone: Vec<&Summary> = all.iter().filter(|s| s.grid == "scaled-soft").collect();
        assert!(section("scaled-soft", &lone, &[]).is_none());
        // A grid that runs binary answers at the same budget keeps its comparisons elsewhere.
        let paper: Vec<&Summary> = all.iter().filter(|s| s.grid == "parity").collect();
        assert!(section("parity", &paper, &all).is_none());
    }

    #[test]
    fn a_robot_run_only_under_the_perfect_teacher_borrows_its_rlhp_row_too() {
        let robust = "[labeler]\nscaled_rule = \"bradley-terry\"\n[predictor]\nloss = \"robust\"\n";
        let control = "[predictor]\nloss = \"robust\"\n";
        let mut all = Vec::new();
        for seed in 1..=2 {
            let s = seed as f64;
            for (grid, robot, cond, v, config) in [
                ("scaled-bt-robust", "hopper", "rlhps-700", 300.0, robust),
                (
                    "scaled-bt-robust",
                    "hopper",
                    "rlhps-700-mistake",
                    250.0,
                    robust,
                ),
                // Swimmer: only the perfect teacher in this grid.
                ("scaled-bt-robust", "swimmer", "rlhps-700", 30.0, robust),
                ("rlhp-robust", "hopper", "rlhp-700", 200.0, control),
                ("rlhp-robust", "swimmer", "rlhp-700", 20.0, control),
            ] {
                let mut r = run(grid, robot, cond, seed, v + s);
                r.config = config.into();
                all.push(r);
            }
        }
        let refs: Vec<&Summary> = all
            .iter()
            .filter(|s| s.grid == "scaled-bt-robust")
            .collect();
        let md = section("scaled-bt-robust", &refs, &all).unwrap();
        let swimmer = md.split("**Swimmer**").nth(1).unwrap();
        let perfect = swimmer
            .lines()
            .find(|l| l.starts_with("| perfect |"))
            .unwrap();
        // RLHP 21, 22 (the control's), RLHPS 31, 32.
        assert!(perfect.starts_with("| perfect | 2"), "{perfect}");
        assert!(perfect.contains("| 3"), "{perfect}");
        assert!(perfect.ends_with("| 1.00 [1.00, 1.00] |"), "{perfect}");
    }
}

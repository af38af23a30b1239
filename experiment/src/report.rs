//! `rlhps-experiment report`: every table and plot from run summaries alone. Per grid and robot a
//! PNG of learning curves (mean over seeds, 95 % bootstrap band, one line per condition) and the
//! final-return table (IQM with 95 % stratified-bootstrap CIs); per grid the probability that one
//! condition beats another (RLHPS vs RLHP at the same labels, Demo vs RLHPS) and an aggregate over
//! robots. Written as `README.md` plus PNGs into the output folder.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};

use crate::cells::{fmt_est, order_key, robot_key, robot_title};
use crate::plot::{InstantPanel, Panel, instant_points, plot_instant, plot_panels, plot_robot};
use crate::stats::{self, REPS, SEED};
use crate::summary::Summary;

/// The comparisons of the paper (X, Y): P(X > Y).
const COMPARISONS: [(&str, &str); 6] = [
    ("rlhps-700", "rlhp-700"),
    ("rlhps-1400", "rlhp-1400"),
    ("demo30-1400", "rlhps-1400"),
    ("demo50-1400", "rlhps-1400"),
    ("rlhps-1400", "ppo"),
    ("rlhp-1400", "ppo"),
];

/// Condition (sort key) -> the final returns of its runs.
type Finals = BTreeMap<(usize, String), Vec<f64>>;

/// One grid's runs: robot -> condition -> runs.
type Table<'a> = BTreeMap<(usize, String), BTreeMap<(usize, String), Vec<&'a Summary>>>;

fn table<'a>(runs: &[&'a Summary]) -> Table<'a> {
    let mut t: Table = BTreeMap::new();
    for s in runs {
        t.entry(robot_key(&s.robot))
            .or_default()
            .entry(order_key(&s.condition))
            .or_default()
            .push(s);
    }
    for conds in t.values_mut() {
        for v in conds.values_mut() {
            v.sort_by_key(|s| s.seed);
        }
    }
    t
}

fn labels_cell(runs: &[&Summary]) -> String {
    let mut total: BTreeMap<&str, u64> = BTreeMap::new();
    for s in runs {
        for (k, n) in &s.labels {
            *total.entry(k.as_str()).or_default() += n;
        }
    }
    if total.is_empty() {
        return "-".into();
    }
    total
        .iter()
        .map(|(k, n)| format!("{k} {:.0}", *n as f64 / runs.len() as f64))
        .collect::<Vec<_>>()
        .join(", ")
}

fn finals(runs: &[&Summary]) -> Vec<f64> {
    runs.iter().map(|s| s.final_return).collect()
}

/// The condition whose instant-reward distributions the report draws (the paper's figure is of
/// RLHPS at 1400 labels).
const INSTANT_CONDITION: &str = "rlhps-1400";

/// The estimator's MSE table from `estimator-mse.json` beside the summaries, if present.
fn mse_section(dir: &Path) -> Option<String> {
    let cells: Vec<serde_json::Value> =
        serde_json::from_str(&std::fs::read_to_string(dir.join(crate::summary::MSE_FILE)).ok()?)
            .ok()?;
    let mut md = String::from(
        "## The estimator's MSE (RLHPS with Demo)\n\n\
         From `deploy/rlhps report mse` (labels of the grid's RLHPS runs at 1400 labels; squared error \
         of the estimated z against Algorithm 1's z on held-out pairs).\n\n\
         | robot | features | held out | runs | test pairs | model | MSE mean | SD |\n|---|---|---|---|---|---|---|---|\n",
    );
    for c in &cells {
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} % | {} | {} | {} | {:.4} | {:.4} |",
            c["robot"].as_str().unwrap_or("?"),
            c["features"].as_str().unwrap_or("?"),
            c["test_share"].as_f64().unwrap_or(f64::NAN) * 100.0,
            c["runs"],
            c["pairs"],
            c["model"].as_str().unwrap_or("?"),
            c["mean"].as_f64().unwrap_or(f64::NAN),
            c["std"].as_f64().unwrap_or(f64::NAN),
        );
    }
    Some(md)
}

/// Writes the report of `summaries` (read from `dir`) into `out`: README.md and PNGs.
pub fn write_from(
    summaries: &[Summary],
    dir: &Path,
    out: &Path,
    source: &str,
) -> anyhow::Result<PathBuf> {
    let p = write(summaries, out, source)?;
    if let Some(mse) = mse_section(dir) {
        let mut md = std::fs::read_to_string(&p)?;
        md.push('\n');
        md.push_str(&mse);
        std::fs::write(&p, md).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(p)
}

/// Writes the report of `summaries` into `out` (README.md and PNGs); returns the markdown path.
pub fn write(summaries: &[Summary], out: &Path, source: &str) -> anyhow::Result<PathBuf> {
    if summaries.is_empty() {
        bail!("no run summaries in {source}: run a grid first (deploy/rlhps experiment GRID.toml)");
    }
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let mut grids: BTreeMap<&str, Vec<&Summary>> = BTreeMap::new();
    for s in summaries {
        grids.entry(s.grid.as_str()).or_default().push(s);
    }
    let mut md = String::new();
    let _ = writeln!(md, "# Experiment report\n");
    let _ = writeln!(
        md,
        "Rebuilt by `deploy/rlhps report {source}` from {} run summaries alone (`results/<grid>/<run>.json`).\n",
        summaries.len()
    );
    let _ = writeln!(
        md,
        "- **final return** of a run: the mean true episodic return of its last 10 % of training episodes.\n\
         - **IQM**: interquartile mean over seeds (drop the lowest and highest 25 %; with fewer than 4 seeds this is the mean).\n\
         - **95 % CI**: percentile bootstrap with {REPS} resamples, stratified by robot where runs of several robots are pooled \
         (rliable protocol, Agarwal et al. 2021). With 3 seeds an interval is wide: read it, not only the point.\n\
         - **P(X > Y)**: probability of improvement, the chance that a run of X ends above a run of Y \
         (ties count one half), averaged over robots, with a stratified-bootstrap 95 % CI.\n\
         - Curves: mean over seeds of the true episodic return (runs binned to at most 200 points, then interpolated), \
         shaded: 95 % bootstrap band of that mean.\n"
    );
    for (grid, runs) in &grids {
        write_grid(&mut md, out, grid, runs)?;
        if let Some(t) = crate::teachers::section(grid, runs, summaries) {
            md.push_str(&t);
        }
        if let Some(t) = crate::levers::section(grid, runs, summaries) {
            md.push_str(&t);
        }
        if let Some(t) = crate::parity::section(grid, runs, summaries) {
            md.push_str(&t);
        }
    }
    let p = out.join("README.md");
    std::fs::write(&p, md).with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
}

/// Runs whose teacher answered from an objective (`[labeler.teacher] objective`): the
/// objective's final return beside the environment's, and the forward velocity, per condition.
/// The people's agreement on pairs shown again, per run a person labelled (none: no table).
fn agreement_table(md: &mut String, conds: &BTreeMap<(usize, String), Vec<&Summary>>) {
    let runs: Vec<&Summary> = conds
        .values()
        .flatten()
        .copied()
        .filter(|s| s.agreement.is_some())
        .collect();
    if runs.is_empty() {
        return;
    }
    let _ = writeln!(
        md,
        "People's agreement on pairs shown again (`[labeler.human] repeat_share`): the share of two answers on the same side of 0.5, and their mean |dz|.\n\n| run | pairs answered twice or more | comparisons | same side | mean abs dz |\n|---|---|---|---|---|"
    );
    for s in runs {
        if let Some(a) = s.agreement {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.2} | {:.3} |",
                s.name, a.pairs, a.comparisons, a.same_side, a.mean_abs_dz
            );
        }
    }
    let _ = writeln!(md);
}

fn objective_table(md: &mut String, conds: &BTreeMap<(usize, String), Vec<&Summary>>) {
    if !conds.values().flatten().any(|s| s.objective.is_some()) {
        return;
    }
    let _ = writeln!(
        md,
        "| condition | objective | final objective return (mean; per seed) | final true return (mean) | final forward velocity m/s (mean) |\n|---|---|---|---|---|"
    );
    let mean_of = |rs: &[&Summary], f: &dyn Fn(&Summary) -> Option<f64>| {
        let v: Vec<f64> = rs.iter().filter_map(|s| f(s)).collect();
        if v.is_empty() {
            "-".to_string()
        } else {
            format!("{:.2}", stats::mean(&v))
        }
    };
    for ((_, c), rs) in conds {
        let names: BTreeSet<&str> = rs.iter().filter_map(|s| s.objective.as_deref()).collect();
        let per_seed = rs
            .iter()
            .filter_map(|s| {
                s.final_objective_return
                    .map(|o| format!("s{} {o:.1}", s.seed))
            })
            .collect::<Vec<_>>()
            .join(", ");
        let _ = writeln!(
            md,
            "| {c} | {} | {}; {} | {:.1} | {} |",
            if names.is_empty() {
                "none (the reward)".to_string()
            } else {
                names.into_iter().collect::<Vec<_>>().join(", ")
            },
            mean_of(rs, &|s| s.final_objective_return),
            if per_seed.is_empty() { "-" } else { &per_seed },
            stats::mean(&finals(rs)),
            mean_of(rs, &|s| s.final_forward_velocity),
        );
    }
    let _ = writeln!(md);
}

fn write_grid(md: &mut String, out: &Path, grid: &str, runs: &[&Summary]) -> anyhow::Result<()> {
    let t = table(runs);
    let commits: BTreeSet<&str> = runs.iter().filter_map(|s| s.commit.as_deref()).collect();
    let budgets: BTreeSet<u64> = runs.iter().map(|s| s.total_timesteps).collect();
    let _ = writeln!(md, "## Grid `{grid}`\n");
    let _ = writeln!(
        md,
        "{} runs; step budget {}; commits: {}.\n",
        runs.len(),
        budgets
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        if commits.is_empty() {
            "not recorded".to_string()
        } else {
            commits
                .iter()
                .map(|c| format!("`{}`", &c[..c.len().min(12)]))
                .collect::<Vec<_>>()
                .join(", ")
        }
    );
    for (ri, ((_, robot), conds)) in t.iter().enumerate() {
        let png = format!("{grid}-{robot}.png");
        let title = format!("{} ({grid})", robot_title(robot));
        plot_robot(&out.join(&png), &title, conds, SEED + ri as u64 * 1000)?;
        let _ = writeln!(md, "### {}\n\n![{}]({png})\n", robot_title(robot), title);
        let panels = comparison_panels(conds);
        if !panels.is_empty() {
            let png = format!("{grid}-{robot}-comparisons.png");
            plot_panels(&out.join(&png), &panels, SEED + ri as u64 * 1000)?;
            let _ = writeln!(
                md,
                "Each comparison on its own ({}):\n\n![{} comparisons]({png})\n",
                panels
                    .iter()
                    .map(|(t, _)| t.as_str())
                    .collect::<Vec<_>>()
                    .join("; "),
                robot_title(robot)
            );
        }
        let _ = writeln!(
            md,
            "| condition | seeds | IQM final return [95 % CI] | mean | per seed | labels (per run) | wall (min, mean) |\n|---|---|---|---|---|---|---|"
        );
        for ((_, c), rs) in conds {
            let f = finals(rs);
            let e = stats::stratified(std::slice::from_ref(&f), stats::iqm, REPS, SEED);
            let per_seed = rs
                .iter()
                .map(|s| format!("s{} {:.0}", s.seed, s.final_return))
                .collect::<Vec<_>>()
                .join(", ");
            let wall = stats::mean(&rs.iter().map(|s| s.wall_secs).collect::<Vec<_>>()) / 60.0;
            let _ = writeln!(
                md,
                "| {c} | {} | {} | {:.1} | {per_seed} | {} | {wall:.1} |",
                rs.len(),
                if rs.len() < 2 {
                    format!("{:.1} [one seed: no CI]", e.value)
                } else {
                    fmt_est(&e, 1)
                },
                stats::mean(&f),
                labels_cell(rs)
            );
        }
        let _ = writeln!(md);
        objective_table(md, conds);
        agreement_table(md, conds);
        let comp = comparisons(&[conds]);
        if !comp.is_empty() {
            let _ = writeln!(md, "| X | Y | P(X > Y) [95 % CI] |\n|---|---|---|\n{comp}");
        }
    }
    // The instant-reward distributions at the start and the end of training.
    let panels: Vec<InstantPanel> = t
        .iter()
        .filter_map(|((_, robot), conds)| {
            let (n, a, b) = instant_points(conds.get(&order_key(INSTANT_CONDITION))?);
            (n > 0).then(|| (robot_title(robot), n, a, b))
        })
        .collect();
    if !panels.is_empty() {
        let png = format!("{grid}-instant-rewards.png");
        let title =
            format!("Instant true rewards, {INSTANT_CONDITION}: first vs last rollout ({grid})");
        plot_instant(&out.join(&png), &title, &panels)?;
        let _ = writeln!(
            md,
            "### Instant rewards at the start and the end of training\n\n\
             Per-step true rewards of the first rollout (the initial policy, before any preference) \
             and of the last one, {INSTANT_CONDITION} runs, percentiles of each run pooled over seeds \
             (the paper's figure of instant-reward distributions).\n\n![{title}]({png})\n"
        );
    }
    // Across robots: scores divided by the robot's PPO IQM, so robots weigh alike.
    let norm: Vec<(&String, Finals)> = t
        .iter()
        .filter_map(|((_, robot), conds)| {
            let ppo = conds.get(&order_key("ppo"))?;
            let base = stats::iqm(&finals(ppo));
            if !(base.is_finite() && base.abs() > 1e-9) {
                return None;
            }
            Some((
                robot,
                conds
                    .iter()
                    .map(|(k, rs)| (k.clone(), finals(rs).iter().map(|v| v / base).collect()))
                    .collect(),
            ))
        })
        .collect();
    if t.len() > 1 {
        let _ = writeln!(md, "### All robots\n");
        if norm.len() > 1 {
            let mut conds: BTreeSet<(usize, String)> = BTreeSet::new();
            for (_, c) in &norm {
                conds.extend(c.keys().cloned());
            }
            let _ = writeln!(
                md,
                "Final return divided by the robot's PPO IQM (PPO = 1), pooled over {} robots with PPO runs; \
                 the CI resamples seeds within each robot.\n\n\
                 | condition | robots | runs | IQM normalised final return [95 % CI] |\n|---|---|---|---|",
                norm.len()
            );
            for k in &conds {
                let tasks: Vec<Vec<f64>> =
                    norm.iter().filter_map(|(_, c)| c.get(k).cloned()).collect();
                let e = stats::stratified(&tasks, stats::iqm, REPS, SEED);
                let _ = writeln!(
                    md,
                    "| {} | {} | {} | {} |",
                    k.1,
                    tasks.len(),
                    tasks.iter().map(Vec::len).sum::<usize>(),
                    fmt_est(&e, 2)
                );
            }
            let _ = writeln!(md);
        }
        let all: Vec<&BTreeMap<(usize, String), Vec<&Summary>>> = t.values().collect();
        let comp = comparisons(&all);
        if !comp.is_empty() {
            let _ = writeln!(
                md,
                "Probability of improvement over the robots where both conditions ran (robots weigh alike):\n\n\
                 | X | Y | robots | P(X > Y) [95 % CI] |\n|---|---|---|---|\n{}",
                comparisons_with_robots(&all)
            );
        }
    }
    Ok(())
}

/// The comparisons the report states for one robot's conditions, as panels of two conditions
/// each: the fixed ones ([`COMPARISONS`]) and RLHPS against RLHP at each label budget and teacher
/// (`rlhps-N[-T]` against `rlhp-N[-T]`). None where the robot has two conditions or fewer (its
/// plot is already that comparison).
fn comparison_panels<'a>(conds: &BTreeMap<(usize, String), Vec<&'a Summary>>) -> Vec<Panel<'a>> {
    if conds.len() <= 2 {
        return Vec::new();
    }
    let names: BTreeSet<&str> = conds.keys().map(|(_, c)| c.as_str()).collect();
    let mut pairs: Vec<(String, String)> = COMPARISONS
        .iter()
        .map(|(x, y)| (x.to_string(), y.to_string()))
        .collect();
    for c in &names {
        if let Some(rest) = c.strip_prefix("rlhps-") {
            let pair = (c.to_string(), format!("rlhp-{rest}"));
            if !pairs.contains(&pair) {
                pairs.push(pair);
            }
        }
    }
    pairs
        .into_iter()
        .filter_map(|(x, y)| {
            let kx = conds.get_key_value(&order_key(&x))?;
            let ky = conds.get_key_value(&order_key(&y))?;
            let sub = BTreeMap::from([(kx.0.clone(), kx.1.clone()), (ky.0.clone(), ky.1.clone())]);
            Some((format!("{x} vs {y}"), sub))
        })
        .collect()
}

fn pairs_for(
    robots: &[&BTreeMap<(usize, String), Vec<&Summary>>],
    x: &str,
    y: &str,
) -> Vec<(Vec<f64>, Vec<f64>)> {
    robots
        .iter()
        .filter_map(|c| Some((finals(c.get(&order_key(x))?), finals(c.get(&order_key(y))?))))
        .collect()
}

fn comparisons(robots: &[&BTreeMap<(usize, String), Vec<&Summary>>]) -> String {
    let mut s = String::new();
    for (x, y) in COMPARISONS {
        let p = pairs_for(robots, x, y);
        if p.is_empty() {
            continue;
        }
        let e = stats::probability_of_improvement(&p, REPS, SEED);
        let _ = writeln!(s, "| {x} | {y} | {} |", fmt_est(&e, 2));
    }
    s
}

fn comparisons_with_robots(robots: &[&BTreeMap<(usize, String), Vec<&Summary>>]) -> String {
    let mut s = String::new();
    for (x, y) in COMPARISONS {
        let p = pairs_for(robots, x, y);
        if p.is_empty() {
            continue;
        }
        let e = stats::probability_of_improvement(&p, REPS, SEED);
        let _ = writeln!(s, "| {x} | {y} | {} | {} |", p.len(), fmt_est(&e, 2));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::plot::interpolate;
    use crate::summary::Curve;

    fn summary(robot: &str, condition: &str, seed: u64, final_return: f64) -> Summary {
        let steps: Vec<u64> = (1..=50).map(|i| i * 200).collect();
        let returns: Vec<f64> = steps
            .iter()
            .map(|s| final_return * *s as f64 / 10_000.0)
            .collect();
        // A 10,000-step run of 50 curve points (the plots' tests), over the tables' builder.
        Summary {
            total_timesteps: 10_000,
            steps: 10_240,
            updates: Some(5),
            episodes: 50,
            final_episodes: 5,
            commit: Some("0123456789abcdef".into()),
            curve: Curve { steps, returns },
            ..crate::summary::test_run("t", robot, condition, seed, final_return)
        }
    }

    fn quantiles(step: u64, lo: f64, hi: f64) -> crate::summary::RewardQuantiles {
        crate::summary::RewardQuantiles {
            step,
            n: 2048,
            mean: (lo + hi) / 2.0,
            q: (0..=100)
                .map(|i| lo + (hi - lo) * i as f64 / 100.0)
                .collect(),
        }
    }

    #[test]
    fn draws_the_instant_reward_distributions_and_the_mse_table() {
        let out = std::env::temp_dir().join(format!("rlhps-exp-instant-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        std::fs::create_dir_all(&out).unwrap();
        let mut all = Vec::new();
        for seed in 1..=2 {
            let mut s = summary("hopper", "rlhps-1400", seed, 2000.0);
            s.instant_rewards = Some(crate::summary::InstantRewards {
                initial: Some(quantiles(2048, -1.0, 1.0)),
                last: Some(quantiles(1_000_000, 2.0, 4.0)),
            });
            all.push(s);
        }
        std::fs::write(
            out.join(crate::summary::MSE_FILE),
            r#"[{"robot":"hopper","features":"returns","model":"svr-rbf","test_share":0.3,"runs":1,"pairs":420,"mean":0.0328,"std":0.0588}]"#,
        )
        .unwrap();
        let md = write_from(&all, &out, &out, "fixture").unwrap();
        let text = std::fs::read_to_string(md).unwrap();
        assert!(text.contains("![Instant true rewards"), "{text}");
        assert!(
            text.contains("| hopper | returns | 30 % | 1 | 420 | svr-rbf | 0.0328 | 0.0588 |"),
            "{text}"
        );
        let bytes = std::fs::read(out.join("t-instant-rewards.png")).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        let (n, a, b) = instant_points(&all.iter().collect::<Vec<_>>());
        assert_eq!((n, a.len(), b.len()), (2, 2 * 99, 2 * 99));
        assert!(
            a.iter().all(|x| (-1.0..=1.0).contains(x)) && b.iter().all(|x| (2.0..=4.0).contains(x))
        );
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn the_peoples_agreement_is_a_table_of_the_runs_a_person_labelled() {
        let out = std::env::temp_dir().join(format!("rlhps-exp-agree-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        std::fs::create_dir_all(&out).unwrap();
        let mut labelled = summary("hopper", "rlhps-1400", 1, 2000.0);
        labelled.agreement =
            rlhps_run::agreement::of([(1, 2, 0.8), (1, 2, 0.7), (3, 4, 0.9), (4, 3, 0.6)]);
        let md = write_from(
            &[labelled, summary("hopper", "rlhps-1400", 2, 1900.0)],
            &out,
            &out,
            "fixture",
        )
        .unwrap();
        let text = std::fs::read_to_string(md).unwrap();
        // Pair (1, 2): 0.8 and 0.7 agree, |dz| 0.1; pair (3, 4): 0.9 and 1 - 0.6 = 0.4 do not, |dz| 0.5.
        assert!(
            text.contains("| hopper__rlhps-1400__s1 | 2 | 2 | 0.50 | 0.300 |"),
            "{text}"
        );
        assert!(!text.contains("hopper__rlhps-1400__s2 |"), "{text}");
        let _ = std::fs::remove_dir_all(&out);
    }

    #[test]
    fn interpolates_between_points_and_not_beyond_the_run() {
        let s = summary("hopper", "ppo", 1, 1000.0);
        let v = interpolate(&s, &[100.0, 200.0, 300.0, 10_000.0, 10_500.0]);
        assert!(v[0].is_nan());
        assert!((v[1] - 20.0).abs() < 1e-9);
        assert!((v[2] - 30.0).abs() < 1e-9);
        assert!((v[3] - 1000.0).abs() < 1e-9);
        // Past the last logged step (10 240): nothing.
        assert!(v[4].is_nan());
    }

    #[test]
    fn every_rlhps_condition_is_a_panel_against_its_rlhp_twin() {
        let mut all = Vec::new();
        for c in [
            "ppo",
            "rlhp-1400",
            "rlhps-1400",
            "rlhp-700-mistake",
            "rlhps-700-mistake",
            "rlhps-700-stoc",
        ] {
            all.push(summary("hopper", c, 1, 100.0));
        }
        let runs: Vec<&Summary> = all.iter().collect();
        let t = table(&runs);
        let panels = comparison_panels(&t[&robot_key("hopper")]);
        let got: Vec<&str> = panels.iter().map(|(t, _)| t.as_str()).collect();
        // rlhps-700-stoc has no RLHP twin in the grid: no panel.
        assert_eq!(
            got,
            [
                "rlhps-1400 vs rlhp-1400",
                "rlhps-1400 vs ppo",
                "rlhp-1400 vs ppo",
                "rlhps-700-mistake vs rlhp-700-mistake"
            ]
        );
        for (_, p) in &panels {
            assert_eq!(p.len(), 2);
        }
    }

    #[test]
    fn writes_tables_and_plots() {
        let out = std::env::temp_dir().join(format!("rlhps-exp-report-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&out);
        let mut all = Vec::new();
        for (robot, k) in [("hopper", 1.0), ("swimmer", 0.1)] {
            for seed in 1..=3 {
                all.push(summary(robot, "ppo", seed, k * (900.0 + seed as f64)));
                all.push(summary(robot, "rlhp-700", seed, k * (500.0 + seed as f64)));
                all.push(summary(
                    robot,
                    "rlhps-700",
                    seed,
                    k * (2000.0 + seed as f64),
                ));
            }
        }
        let md = write(&all, &out, "fixture").unwrap();
        let text = std::fs::read_to_string(md).unwrap();
        assert!(
            text.contains("| rlhps-700 | rlhp-700 | 1.00 [1.00, 1.00] |"),
            "{text}"
        );
        assert!(
            text.contains("| ppo | 3 | 902.0 [901.0, 903.0] | 902.0 |"),
            "{text}"
        );
        assert!(text.contains("### All robots"));
        // Three conditions a robot: each stated comparison gets its own panel too.
        assert!(
            text.contains("Each comparison on its own (rlhps-700 vs rlhp-700):"),
            "{text}"
        );
        let panels =
            comparison_panels(&table(&all.iter().collect::<Vec<_>>())[&robot_key("hopper")]);
        assert_eq!(
            panels
                .iter()
                .map(|(t, p)| (t.as_str(), p.len()))
                .collect::<Vec<_>>(),
            [("rlhps-700 vs rlhp-700", 2)]
        );
        for png in [
            "t-hopper.png",
            "t-swimmer.png",
            "t-hopper-comparisons.png",
            "t-swimmer-comparisons.png",
        ] {
            let bytes = std::fs::read(out.join(png)).unwrap();
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        }
        let _ = std::fs::remove_dir_all(&out);
    }
}

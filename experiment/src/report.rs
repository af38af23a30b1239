//! `rlhps-experiment report`: every table and plot from run summaries alone. Per grid and robot a
//! PNG of learning curves (mean over seeds, 95 % bootstrap band, one line per condition) and the
//! final-return table (IQM with 95 % stratified-bootstrap CIs); per grid the probability that one
//! condition beats another (RLHPS vs RLHP at the same labels, Demo vs RLHPS) and an aggregate over
//! robots. Written as `README.md` plus PNGs into the output folder.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt::Write;
use std::path::{Path, PathBuf};
use std::sync::Once;

use anyhow::{Context, bail};
use plotters::prelude::*;

use crate::grid::ROBOTS;
use crate::stats::{self, Estimate, REPS, SEED};
use crate::summary::Summary;

/// Points of the aggregated learning curves.
const CURVE_POINTS: usize = 100;

/// The conditions in the paper's order; any other sorts after them by name.
const ORDER: [&str; 7] = [
    "ppo",
    "rlhp-700",
    "rlhp-1400",
    "rlhps-700",
    "rlhps-1400",
    "demo30-1400",
    "demo50-1400",
];

/// The comparisons of the paper (X, Y): P(X > Y).
const COMPARISONS: [(&str, &str); 6] = [
    ("rlhps-700", "rlhp-700"),
    ("rlhps-1400", "rlhp-1400"),
    ("demo30-1400", "rlhps-1400"),
    ("demo50-1400", "rlhps-1400"),
    ("rlhps-1400", "ppo"),
    ("rlhp-1400", "ppo"),
];

fn order_key(c: &str) -> (usize, String) {
    (
        ORDER.iter().position(|o| *o == c).unwrap_or(ORDER.len()),
        c.to_string(),
    )
}

fn robot_key(r: &str) -> (usize, String) {
    (
        ROBOTS.iter().position(|o| *o == r).unwrap_or(ROBOTS.len()),
        r.to_string(),
    )
}

/// The robot's name as the paper writes it (`halfcheetah` -> `HalfCheetah`).
pub(crate) fn robot_title(r: &str) -> String {
    match r {
        "hopper" => "Hopper".into(),
        "walker2d" => "Walker2d".into(),
        "halfcheetah" => "HalfCheetah".into(),
        "swimmer" => "Swimmer".into(),
        "ant" => "Ant".into(),
        o => o.to_string(),
    }
}

fn color(condition: &str, i: usize) -> RGBColor {
    match condition {
        "ppo" => RGBColor(40, 40, 40),
        "rlhp-700" => RGBColor(120, 170, 230),
        "rlhp-1400" => RGBColor(20, 80, 190),
        "rlhps-700" => RGBColor(245, 150, 90),
        "rlhps-1400" => RGBColor(210, 40, 30),
        "demo30-1400" => RGBColor(40, 160, 60),
        "demo50-1400" => RGBColor(150, 60, 170),
        _ => {
            let (r, g, b) = Palette99::pick(i).to_rgba().rgb();
            RGBColor(r, g, b)
        }
    }
}

/// A condition's aggregated curve: (step, mean, lo, hi) per point.
type Band = Vec<(f64, f64, f64, f64)>;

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

/// A run's curve linearly interpolated at `xs` (NaN before its first point and past its budget;
/// the last point carries to the budget).
fn interpolate(s: &Summary, xs: &[f64]) -> Vec<f64> {
    let (st, rs) = (&s.curve.steps, &s.curve.returns);
    xs.iter()
        .map(|&x| {
            if st.is_empty() || x < st[0] as f64 || x > s.total_timesteps.max(s.steps) as f64 {
                return f64::NAN;
            }
            match st.iter().position(|&v| v as f64 >= x) {
                None => *rs.last().unwrap_or(&f64::NAN),
                Some(0) => rs[0],
                Some(j) => {
                    let (x0, x1) = (st[j - 1] as f64, st[j] as f64);
                    let w = if x1 > x0 { (x - x0) / (x1 - x0) } else { 1.0 };
                    rs[j - 1] + w * (rs[j] - rs[j - 1])
                }
            }
        })
        .collect()
}

/// Mean curve with band of a condition: (x, mean, lo, hi) for the points some run covers.
fn aggregate_curve(runs: &[&Summary], seed: u64) -> Band {
    let total = runs.iter().map(|s| s.total_timesteps).max().unwrap_or(0) as f64;
    if total <= 0.0 {
        return Vec::new();
    }
    let xs: Vec<f64> = (1..=CURVE_POINTS)
        .map(|i| total * i as f64 / CURVE_POINTS as f64)
        .collect();
    let per_run: Vec<Vec<f64>> = runs.iter().map(|s| interpolate(s, &xs)).collect();
    stats::mean_band(&per_run, 1000, seed)
        .into_iter()
        .zip(xs)
        .filter(|((m, _, _), _)| m.is_finite())
        .map(|((m, lo, hi), x)| (x, m, lo, hi))
        .collect()
}

fn register_font() -> anyhow::Result<()> {
    static ONCE: Once = Once::new();
    let mut res = Ok(());
    ONCE.call_once(|| {
        // Hack (from epaint_default_fonts) embedded in the binary: no system font is needed.
        for style in [FontStyle::Normal, FontStyle::Bold] {
            if plotters::style::register_font(
                "sans-serif",
                style,
                epaint_default_fonts::HACK_REGULAR,
            )
            .is_err()
            {
                res = Err(anyhow::anyhow!("the embedded font does not load"));
            }
        }
    });
    res
}

/// Draws one robot's learning curves into a PNG.
fn plot_robot(
    path: &Path,
    title: &str,
    conds: &BTreeMap<(usize, String), Vec<&Summary>>,
    seed: u64,
) -> anyhow::Result<()> {
    register_font()?;
    let curves: Vec<(String, usize, Band)> = conds
        .iter()
        .enumerate()
        .map(|(i, ((_, c), runs))| {
            (
                c.clone(),
                runs.len(),
                aggregate_curve(runs, seed.wrapping_add(i as u64)),
            )
        })
        .collect();
    let pts = curves.iter().flat_map(|(_, _, v)| v.iter());
    let (mut xmax, mut ymin, mut ymax) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, _, lo, hi) in pts {
        xmax = xmax.max(x);
        ymin = ymin.min(lo);
        ymax = ymax.max(hi);
    }
    if !ymin.is_finite() || !ymax.is_finite() {
        bail!("no curve to plot for {title}");
    }
    let pad = ((ymax - ymin) * 0.05).max(1.0);
    let (ymin, ymax) = (ymin - pad, ymax + pad);
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(path, (960, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 26))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(0.0..xmax, ymin..ymax)?;
        chart
            .configure_mesh()
            .x_desc("environment steps")
            .y_desc("true episodic return")
            .x_label_formatter(&|x| {
                if xmax >= 1e5 {
                    format!("{:.1}M", x / 1e6)
                } else {
                    format!("{x:.0}")
                }
            })
            .y_label_formatter(&|y| format!("{y:.0}"))
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()?;
        for (i, (c, n, pts)) in curves.iter().enumerate() {
            let col = color(c, i);
            if pts.len() > 1 {
                let mut band: Vec<(f64, f64)> = pts.iter().map(|p| (p.0, p.3)).collect();
                band.extend(pts.iter().rev().map(|p| (p.0, p.2)));
                chart.draw_series(std::iter::once(Polygon::new(band, col.mix(0.18).filled())))?;
            }
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|p| (p.0, p.1)),
                    col.stroke_width(3),
                ))?
                .label(format!("{c} (n={n})"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(3))
                });
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .background_style(WHITE.mix(0.85))
            .border_style(RGBColor(180, 180, 180))
            .label_font(("sans-serif", 16))
            .draw()?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("drawing {}: {e}", path.display()))
}

/// `value [lo, hi]` with `digits` decimals (`n/a` when not finite).
pub(crate) fn fmt_est(e: &Estimate, digits: usize) -> String {
    if !e.value.is_finite() {
        return "n/a".into();
    }
    format!("{:.d$} [{:.d$}, {:.d$}]", e.value, e.lo, e.hi, d = digits)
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

/// One robot's pooled instant rewards: (title, runs, initial points, final points).
type InstantPanel = (String, usize, Vec<f64>, Vec<f64>);

/// The condition whose instant-reward distributions the report draws (the paper's figure is of
/// RLHPS at 1400 labels).
const INSTANT_CONDITION: &str = "rlhps-1400";

/// Pooled quantile points of `runs`' first and last rollouts (the 1st to the 99th percentile of
/// each run, so every seed weighs alike).
fn instant_points(runs: &[&Summary]) -> (usize, Vec<f64>, Vec<f64>) {
    let (mut n, mut a, mut b) = (0, Vec::new(), Vec::new());
    for s in runs {
        let Some(ir) = &s.instant_rewards else {
            continue;
        };
        let (Some(i), Some(f)) = (&ir.initial, &ir.last) else {
            continue;
        };
        n += 1;
        let inner = |q: &[f64]| q[1..q.len().saturating_sub(1)].to_vec();
        a.extend(inner(&i.q));
        b.extend(inner(&f.q));
    }
    (n, a, b)
}

/// Histograms of the instant rewards at the start (blue) and the end (grey) of training, one
/// panel per robot, as the paper's figure.
fn plot_instant(path: &Path, title: &str, panels: &[InstantPanel]) -> anyhow::Result<()> {
    register_font()?;
    const BINS: usize = 30;
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let cols = panels.len().min(3);
        let rows = panels.len().div_ceil(cols);
        let root = BitMapBackend::new(path, (420 * cols as u32, 340 * rows as u32 + 50))
            .into_drawing_area();
        root.fill(&WHITE)?;
        let (top, body) = root.split_vertically(50);
        top.titled(title, ("sans-serif", 24))?;
        let areas = body.split_evenly((rows, cols));
        for ((name, n, init, last), area) in panels.iter().zip(areas) {
            let lo = init
                .iter()
                .chain(last)
                .copied()
                .fold(f64::INFINITY, f64::min);
            let hi = init
                .iter()
                .chain(last)
                .copied()
                .fold(f64::NEG_INFINITY, f64::max);
            let hi = if hi > lo { hi } else { lo + 1.0 };
            let w = (hi - lo) / BINS as f64;
            let hist = |v: &[f64]| {
                let mut c = vec![0.0f64; BINS];
                for &x in v {
                    c[(((x - lo) / w) as usize).min(BINS - 1)] += 1.0;
                }
                let total = v.len().max(1) as f64;
                c.iter().map(|k| k / total).collect::<Vec<_>>()
            };
            let (hi_, hl) = (hist(init), hist(last));
            let ymax = hi_.iter().chain(&hl).copied().fold(0.0, f64::max) * 1.1 + 1e-9;
            let mut chart = ChartBuilder::on(&area)
                .caption(format!("{name} (n={n})"), ("sans-serif", 18))
                .margin(10)
                .x_label_area_size(36)
                .y_label_area_size(50)
                .build_cartesian_2d(lo..hi, 0.0..ymax)?;
            chart
                .configure_mesh()
                .x_desc("instant true reward")
                .y_desc("share of steps")
                .label_style(("sans-serif", 12))
                .axis_desc_style(("sans-serif", 13))
                .light_line_style(RGBColor(246, 246, 246))
                .draw()?;
            for (h, col, label) in [
                (&hi_, RGBColor(40, 100, 220), "start (first rollout)"),
                (&hl, RGBColor(110, 110, 110), "end (last rollout)"),
            ] {
                chart
                    .draw_series(h.iter().enumerate().map(|(i, &y)| {
                        let x0 = lo + i as f64 * w;
                        Rectangle::new([(x0, 0.0), (x0 + w, y)], col.mix(0.45).filled())
                    }))?
                    .label(label)
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 14, y + 5)], col.mix(0.45).filled())
                    });
            }
            chart
                .configure_series_labels()
                .position(SeriesLabelPosition::UpperRight)
                .background_style(WHITE.mix(0.85))
                .border_style(RGBColor(180, 180, 180))
                .label_font(("sans-serif", 12))
                .draw()?;
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("drawing {}: {e}", path.display()))
}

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
    }
    let p = out.join("README.md");
    std::fs::write(&p, md).with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
}

/// Runs whose teacher answered from an objective (`[labeler.teacher] objective`): the
/// objective's final return beside the environment's, and the forward velocity, per condition.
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
    use crate::summary::Curve;

    fn summary(robot: &str, condition: &str, seed: u64, final_return: f64) -> Summary {
        let steps: Vec<u64> = (1..=50).map(|i| i * 200).collect();
        let returns: Vec<f64> = steps
            .iter()
            .map(|s| final_return * *s as f64 / 10_000.0)
            .collect();
        Summary {
            format: 1,
            grid: "t".into(),
            name: format!("{robot}__{condition}__s{seed}"),
            robot: robot.into(),
            condition: condition.into(),
            seed,
            total_timesteps: 10_000,
            steps: 10_240,
            updates: Some(5),
            episodes: 50,
            final_return,
            final_episodes: 5,
            recent_return: Some(final_return),
            objective: None,
            final_objective_return: None,
            final_forward_velocity: None,
            labels: BTreeMap::new(),
            labels_by_teacher: BTreeMap::new(),
            wall_secs: 60.0,
            commit: Some("0123456789abcdef".into()),
            curve: Curve { steps, returns },
            config: String::new(),
            instant_rewards: None,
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
        for png in ["t-hopper.png", "t-swimmer.png"] {
            let bytes = std::fs::read(out.join(png)).unwrap();
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        }
        let _ = std::fs::remove_dir_all(&out);
    }
}

//! The report's PNGs: one robot's learning curves (mean over seeds with a 95 % bootstrap band, a
//! line per condition), the same as one panel per comparison the report states, and the instant-reward histograms at the start and the end of training.
//! The font is embedded, so no system font is needed.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::Once;

use anyhow::bail;
use plotters::prelude::*;

use crate::stats;
use crate::summary::Summary;

/// Points of the aggregated learning curves.
const CURVE_POINTS: usize = 100;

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
pub(crate) type Band = Vec<(f64, f64, f64, f64)>;

/// A run's curve linearly interpolated at `xs` (NaN before its first point and past its budget;
/// the last point carries to the budget).
pub(crate) fn interpolate(s: &Summary, xs: &[f64]) -> Vec<f64> {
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
pub(crate) fn aggregate_curve(runs: &[&Summary], seed: u64) -> Band {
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

/// A panel of [`plot_panels`]: its title and its conditions' runs.
pub(crate) type Panel<'a> = (String, BTreeMap<(usize, String), Vec<&'a Summary>>);

/// Conditions' aggregated curves: (condition, runs, band).
type Curves = Vec<(String, usize, Band)>;

fn curves_of(conds: &BTreeMap<(usize, String), Vec<&Summary>>, seed: u64) -> Curves {
    conds
        .iter()
        .enumerate()
        .map(|(i, ((_, c), runs))| {
            (
                c.clone(),
                runs.len(),
                aggregate_curve(runs, seed.wrapping_add(i as u64)),
            )
        })
        .collect()
}

/// Draws `curves` (mean lines and their bands) on `area` with `title`, sizes scaled by `scale`
/// (1 for a full chart).
fn draw_curves<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    curves: &Curves,
    scale: f64,
) -> Result<(), Box<dyn std::error::Error>>
where
    DB::ErrorType: 'static,
{
    let pts = curves.iter().flat_map(|(_, _, v)| v.iter());
    let (mut xmax, mut ymin, mut ymax) = (1.0f64, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, _, lo, hi) in pts {
        xmax = xmax.max(x);
        ymin = ymin.min(lo);
        ymax = ymax.max(hi);
    }
    if !ymin.is_finite() || !ymax.is_finite() {
        return Err(format!("no curve to plot for {title}").into());
    }
    let pad = ((ymax - ymin) * 0.05).max(1.0);
    let (ymin, ymax) = (ymin - pad, ymax + pad);
    let px = |v: f64| (v * scale).round().max(8.0) as i32;
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", px(26.0)))
        .margin(px(16.0))
        .x_label_area_size(px(50.0))
        .y_label_area_size(px(80.0))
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
        .label_style(("sans-serif", px(16.0)))
        .axis_desc_style(("sans-serif", px(18.0)))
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
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], col.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(180, 180, 180))
        .label_font(("sans-serif", px(16.0)))
        .draw()?;
    Ok(())
}

/// Draws one robot's learning curves into a PNG.
pub(crate) fn plot_robot(
    path: &Path,
    title: &str,
    conds: &BTreeMap<(usize, String), Vec<&Summary>>,
    seed: u64,
) -> anyhow::Result<()> {
    register_font()?;
    let curves = curves_of(conds, seed);
    if curves.iter().all(|(_, _, b)| b.is_empty()) {
        bail!("no curve to plot for {title}");
    }
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(path, (960, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        draw_curves(&root, title, &curves, 1.0)?;
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("drawing {}: {e}", path.display()))
}

/// Panels of one robot, each a comparison the report states (its title and its conditions' runs),
/// drawn side by side into one PNG, three to a row: two curves a panel, so no band hides another.
pub(crate) fn plot_panels(path: &Path, panels: &[Panel<'_>], seed: u64) -> anyhow::Result<()> {
    register_font()?;
    if panels.is_empty() {
        bail!("no panel to draw into {}", path.display());
    }
    let cols = panels.len().min(3);
    let rows = panels.len().div_ceil(cols);
    let (w, h) = (560u32, 380u32);
    let curves: Vec<(String, Curves)> = panels
        .iter()
        .enumerate()
        .map(|(i, (t, c))| (t.clone(), curves_of(c, seed.wrapping_add(100 * i as u64))))
        .collect();
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(path, (w * cols as u32, h * rows as u32)).into_drawing_area();
        root.fill(&WHITE)?;
        let areas = root.split_evenly((rows, cols));
        for ((title, c), area) in curves.iter().zip(&areas) {
            draw_curves(area, title, c, 0.62)?;
        }
        root.present()?;
        Ok(())
    };
    draw().map_err(|e| anyhow::anyhow!("drawing {}: {e}", path.display()))
}

/// One robot's pooled instant rewards: (title, runs, initial points, final points).
pub(crate) type InstantPanel = (String, usize, Vec<f64>, Vec<f64>);

/// Pooled quantile points of `runs`' first and last rollouts (the 1st to the 99th percentile of
/// each run, so every seed weighs alike).
pub(crate) fn instant_points(runs: &[&Summary]) -> (usize, Vec<f64>, Vec<f64>) {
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
pub(crate) fn plot_instant(
    path: &Path,
    title: &str,
    panels: &[InstantPanel],
) -> anyhow::Result<()> {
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

/// Lines `series` (name, points) on one chart into a PNG: a plot for figures other than learning
/// curves (`rlhps-bench person`'s timeline).
pub fn plot_lines(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[(String, Vec<(f64, f64)>)],
) -> anyhow::Result<()> {
    register_font()?;
    let pts = series.iter().flat_map(|(_, p)| p.iter());
    let (mut xmax, mut ymin, mut ymax) = (1e-9f64, f64::INFINITY, f64::NEG_INFINITY);
    for &(x, y) in pts {
        xmax = xmax.max(x);
        ymin = ymin.min(y);
        ymax = ymax.max(y);
    }
    if !ymin.is_finite() || !ymax.is_finite() {
        bail!("no point to plot for {title}");
    }
    let pad = ((ymax - ymin) * 0.05).max(1e-3);
    let (ymin, ymax) = (ymin - pad, ymax + pad);
    let draw = || -> Result<(), Box<dyn std::error::Error>> {
        let root = BitMapBackend::new(path, (960, 600)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 24))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..xmax, ymin..ymax)?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .light_line_style(RGBColor(246, 246, 246))
            .draw()?;
        for (i, (name, pts)) in series.iter().enumerate() {
            let col = color(name, i);
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(3)))?
                .label(name.as_str())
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

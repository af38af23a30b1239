//! The summary of a finished run (`summary.json` in its folder, copied to
//! `results/<grid>/<run>.json`): small enough to commit, enough to rebuild every table and plot.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, bail};
use serde::{Deserialize, Serialize};

use rlhps_run::dir;
use rlhps_run::status::PredictorStatus;

use crate::grid::RunSpec;
use crate::state::Attempts;

/// Version of the summary layout.
pub const FORMAT: u32 = 1;

/// Most points of the stored learning curve.
pub const CURVE_POINTS: usize = 200;

/// Most points of each stored training series ([`Training`]).
pub const SERIES_POINTS: usize = 20;

/// Share of the last training episodes averaged into `final_return`.
pub const FINAL_SHARE: f64 = 0.1;

/// Gaps between metrics rows longer than this are pauses (a stopped run), not work.
const PAUSE_SECS: f64 = 600.0;

/// The summary of one run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    /// Layout version ([`FORMAT`]).
    pub format: u32,
    /// Grid the run belongs to (the results subfolder).
    pub grid: String,
    /// Run folder name, `<robot>__<condition>__s<seed>`.
    pub name: String,
    /// Robot.
    pub robot: String,
    /// Condition (`ppo`, `rlhp-700`, `rlhps-1400`, `demo30-1400`, ...).
    pub condition: String,
    /// Seed.
    pub seed: u64,
    /// The agent's step budget (`agent.total_timesteps`).
    pub total_timesteps: u64,
    /// The last step the agent logged.
    pub steps: u64,
    /// PPO updates the agent did, from its completion record: every one of the budget's
    /// (`total_timesteps / num_steps`). None in summaries from before the record existed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub updates: Option<u64>,
    /// Training episodes finished.
    pub episodes: u64,
    /// Mean true return of the last 10 % of training episodes.
    pub final_return: f64,
    /// Episodes averaged into `final_return`.
    pub final_episodes: u64,
    /// The agent's last `charts/recent_return` (mean true return of its recent episodes).
    pub recent_return: Option<f64>,
    /// The objective the run's teacher answered from (`[labeler.teacher] objective`), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub objective: Option<String>,
    /// Mean objective return (`charts/objective_return`) of the same final episodes as
    /// `final_return`, beside it (None without an objective).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_objective_return: Option<f64>,
    /// Mean forward velocity (`charts/forward_velocity`, m/s) of the same final episodes (None
    /// in runs from before it was logged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub final_forward_velocity: Option<f64>,
    /// Labels in the preference database, by labeler kind (empty for PPO).
    pub labels: BTreeMap<String, u64>,
    /// Labels by the teacher they came from (`perfect`, `stoc`, `human`...; `unrecorded` before
    /// teachers were recorded; empty for PPO and for runs from before).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub labels_by_teacher: BTreeMap<String, u64>,
    /// Reward models the predictor published over the run (its training rounds that ended in
    /// new weights: the cadence `predictor.engine` and `round_interval_secs` set); None for PPO
    /// and for runs without a predictor status.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward_models_published: Option<u64>,
    /// Seconds the run took (the runner's attempts; else the metrics' span without pauses).
    pub wall_secs: f64,
    /// The commit the run ran (`git rev-parse HEAD` when the runner started it), if known.
    pub commit: Option<String>,
    /// True episodic return against timesteps, binned to at most [`CURVE_POINTS`] points.
    pub curve: Curve,
    /// The run's `config.toml`, verbatim.
    pub config: String,
    /// How training went besides the return: the policy's entropy, and how the learned reward
    /// followed the true one on the policy's own steps (None in summaries from before).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub training: Option<Training>,
    /// Per-step true rewards of the first and the last rollout, as quantiles (runs that
    /// predate `instant-rewards.json`, or whose first attempt predates it, lack one or both).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub instant_rewards: Option<InstantRewards>,
    /// How much people's answers to pairs shown again agree (runs a person labelled; none when
    /// no pair was answered twice).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub agreement: Option<rlhps_run::agreement::Agreement>,
}

/// Quantiles (0 %, 1 %, ..., 100 %) of the per-step true rewards of a rollout.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RewardQuantiles {
    /// The agent's timestep at the end of the rollout.
    pub step: u64,
    /// Steps in the rollout.
    pub n: u64,
    /// Mean reward.
    pub mean: f64,
    /// [`QUANTILES`] + 1 quantiles, from the minimum to the maximum.
    pub q: Vec<f64>,
}

/// The instant-reward distributions at the start and the end of training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InstantRewards {
    /// The first rollout (the initial random policy, before any preference).
    pub initial: Option<RewardQuantiles>,
    /// The last rollout.
    #[serde(rename = "final")]
    pub last: Option<RewardQuantiles>,
}

/// The estimator's MSE table beside the summaries (`deploy/rlhps report mse` writes it); not a
/// run summary.
pub const MSE_FILE: &str = "estimator-mse.json";

/// Quantile steps stored per distribution (percentiles).
pub const QUANTILES: usize = 100;

/// Quantiles of `rewards` (linear interpolation between order statistics).
fn quantiles(step: u64, rewards: &[f32]) -> Option<RewardQuantiles> {
    let mut v: Vec<f64> = rewards
        .iter()
        .map(|&r| f64::from(r))
        .filter(|r| r.is_finite())
        .collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    let q = (0..=QUANTILES)
        .map(|i| {
            let pos = i as f64 / QUANTILES as f64 * (n - 1) as f64;
            let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
            round3(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
        })
        .collect();
    Some(RewardQuantiles {
        step,
        n: n as u64,
        mean: round3(v.iter().sum::<f64>() / n as f64),
        q,
    })
}

/// `instant-rewards.json` of a run (written by the agent), as quantiles.
fn instant_rewards(run: &Path) -> Option<InstantRewards> {
    #[derive(Deserialize)]
    struct Sample {
        step: u64,
        rewards: Vec<f32>,
    }
    #[derive(Deserialize)]
    struct File {
        initial: Option<Sample>,
        #[serde(rename = "final")]
        last: Option<Sample>,
    }
    let f: File =
        serde_json::from_str(&std::fs::read_to_string(run.join("instant-rewards.json")).ok()?)
            .ok()?;
    let q = |s: Option<Sample>| s.and_then(|s| quantiles(s.step, &s.rewards));
    Some(InstantRewards {
        initial: q(f.initial),
        last: q(f.last),
    })
}

/// A learning curve: `returns[i]` is the mean true return of the episodes that ended in bin `i`,
/// at the mean step `steps[i]` of those episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    /// Environment steps.
    pub steps: Vec<u64>,
    /// Mean true episodic return.
    pub returns: Vec<f64>,
}

/// A metric the agent logs once per PPO update, against timesteps, binned to at most
/// [`SERIES_POINTS`] bins of equal width (the mean of the updates in each).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Series {
    /// Environment steps (the mean step of each bin's updates).
    pub steps: Vec<u64>,
    /// The metric's mean over each bin's updates.
    pub values: Vec<f64>,
}

impl Series {
    fn binned(rows: &[(u64, f64)], total: u64) -> Option<Series> {
        if rows.is_empty() {
            return None;
        }
        let c = bin_curve(rows, total, SERIES_POINTS);
        Some(Series {
            steps: c.steps,
            values: c.returns,
        })
    }
}

/// Training series of a summary, from `metrics.csv`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Training {
    /// `losses/entropy`: the policy's entropy (nats, summed over action dimensions).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub entropy: Option<Series>,
    /// `reward/true_corr`: Pearson correlation of the learned reward with the true per-step
    /// reward over each rollout (learned-reward runs only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reward_true_corr: Option<Series>,
}

impl Training {
    fn of(m: &Metrics, total: u64) -> Option<Training> {
        let t = Training {
            entropy: Series::binned(&m.entropy, total),
            reward_true_corr: Series::binned(&m.true_corr, total),
        };
        (t.entropy.is_some() || t.reward_true_corr.is_some()).then_some(t)
    }
}

/// What `metrics.csv` holds for a summary.
struct Metrics {
    /// (step, true episodic return).
    episodes: Vec<(u64, f64)>,
    /// (step, objective return) of the same episodes (empty without an objective).
    objective: Vec<(u64, f64)>,
    /// (step, mean forward velocity) of the same episodes.
    forward_velocity: Vec<(u64, f64)>,
    /// (step, policy entropy) per update.
    entropy: Vec<(u64, f64)>,
    /// (step, on-policy correlation of the learned with the true reward) per update.
    true_corr: Vec<(u64, f64)>,
    last_recent: Option<f64>,
    last_step: u64,
    active_secs: f64,
}

fn read_metrics(path: &Path) -> anyhow::Result<Metrics> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading {} (is this a run folder?)", path.display()))?;
    let mut m = Metrics {
        episodes: Vec::new(),
        objective: Vec::new(),
        forward_velocity: Vec::new(),
        entropy: Vec::new(),
        true_corr: Vec::new(),
        last_recent: None,
        last_step: 0,
        active_secs: 0.0,
    };
    let mut prev_wall: Option<f64> = None;
    for row in rlhps_run::metrics::rows(&text) {
        let (step, wall, key, value) = (row.step, row.wall, row.key, row.value);
        m.last_step = m.last_step.max(step);
        if let Some(p) = prev_wall {
            let d = wall - p;
            if d > 0.0 && d < PAUSE_SECS {
                m.active_secs += d;
            }
        }
        prev_wall = Some(wall);
        match key {
            "charts/episodic_return" if value.is_finite() => m.episodes.push((step, value)),
            "charts/objective_return" if value.is_finite() => m.objective.push((step, value)),
            "charts/forward_velocity" if value.is_finite() => {
                m.forward_velocity.push((step, value))
            }
            "charts/recent_return" if value.is_finite() => m.last_recent = Some(value),
            "losses/entropy" if value.is_finite() => m.entropy.push((step, value)),
            "reward/true_corr" if value.is_finite() => m.true_corr.push((step, value)),
            _ => {}
        }
    }
    Ok(m)
}

/// Bins `(step, return)` pairs into at most `points` bins of equal width over `[0, total]`.
pub fn bin_curve(episodes: &[(u64, f64)], total: u64, points: usize) -> Curve {
    let points = points.max(1);
    let width = (total.max(1) as f64 / points as f64).max(1.0);
    let mut sums = vec![(0.0f64, 0.0f64, 0u64); points];
    for &(s, r) in episodes {
        let i = ((s as f64 / width) as usize).min(points - 1);
        sums[i].0 += s as f64;
        sums[i].1 += r;
        sums[i].2 += 1;
    }
    let mut c = Curve {
        steps: Vec::new(),
        returns: Vec::new(),
    };
    for (ss, rs, n) in sums {
        if n > 0 {
            c.steps.push((ss / n as f64).round() as u64);
            c.returns.push(round3(rs / n as f64));
        }
    }
    c
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

/// Seconds of work in a run's `metrics.csv` (its span without pauses), for runs no runner timed.
pub fn active_secs(run: &Path) -> Option<f64> {
    read_metrics(&run.join(dir::METRICS))
        .ok()
        .map(|m| m.active_secs)
        .filter(|s| *s > 0.0)
}

/// Labels by kind: the predictor's status file, else its database.
fn labels_by_kind(run: &Path) -> BTreeMap<String, u64> {
    label_counts(run, |s| &s.by_kind, "labeler_kind")
}

/// Labels by teacher: the predictor's status file, else its database (empty when neither has
/// teachers: a run from before they were recorded).
fn labels_by_teacher(run: &Path) -> BTreeMap<String, u64> {
    label_counts(run, |s| &s.by_teacher, "teacher")
}

/// The predictor's last published weights version (the rounds that published), if it ever did.
fn reward_models_published(run: &Path) -> Option<u64> {
    rlhps_run::status::read::<PredictorStatus>(&run.join(dir::PREDICTOR_STATUS))
        .map(|s| s.weights_version)
        .filter(|&v| v > 0)
}

/// Label counts grouped by `column` of the preferences table: the predictor status file's
/// counts (`of`), else the database (a status file from before a count existed has it empty).
fn label_counts(
    run: &Path,
    of: impl Fn(&PredictorStatus) -> &std::collections::HashMap<String, u64>,
    column: &str,
) -> BTreeMap<String, u64> {
    let from_status = rlhps_run::status::read::<PredictorStatus>(&run.join(dir::PREDICTOR_STATUS))
        .map(|s| {
            of(&s)
                .iter()
                .map(|(k, n)| (k.clone(), *n))
                .collect::<BTreeMap<_, _>>()
        })
        .filter(|m| !m.is_empty());
    if let Some(m) = from_status {
        return m;
    }
    let db = run.join(dir::PREFERENCES_DB);
    if !db.is_file() {
        return BTreeMap::new();
    }
    let read = || -> rusqlite::Result<BTreeMap<String, u64>> {
        let c =
            rusqlite::Connection::open_with_flags(&db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)?;
        let has_column = c
            .prepare("SELECT 1 FROM pragma_table_info('preferences') WHERE name = ?1")?
            .exists([column])?;
        if !has_column {
            return Ok(BTreeMap::new());
        }
        let mut st = c.prepare(&format!(
            "SELECT {column}, COUNT(*) FROM preferences GROUP BY {column}"
        ))?;
        let rows = st.query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, i64>(1)?)))?;
        rows.map(|r| r.map(|(k, n)| (k, n.max(0) as u64))).collect()
    };
    match read() {
        Ok(m) => m,
        Err(e) => {
            tracing::warn!("cannot count the labels in {}: {e}", db.display());
            BTreeMap::new()
        }
    }
}

/// The agreement of the human labels of the run's preference database (pairs answered more
/// than once: `rlhps_run::agreement`); None without such pairs or a database.
fn human_agreement(run: &Path) -> Option<rlhps_run::agreement::Agreement> {
    let db = run.join(dir::PREFERENCES_DB);
    let c = rusqlite::Connection::open_with_flags(&db, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .ok()?;
    let mut st = c
        .prepare(
            "SELECT left_segment_id, right_segment_id, z FROM preferences \
             WHERE labeler_kind = 'human'",
        )
        .ok()?;
    let rows: Vec<(u64, u64, f64)> = st
        .query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)? as u64,
                r.get::<_, i64>(1)? as u64,
                r.get(2)?,
            ))
        })
        .ok()?
        .filter_map(Result::ok)
        .collect();
    rlhps_run::agreement::of(rows)
}

/// Builds the summary of a finished run folder. `grid` names the results subfolder; `attempts`
/// (the runner's record, if any) gives the commit and the wall time.
pub fn build(run: &Path, grid: &str, attempts: Option<&Attempts>) -> anyhow::Result<Summary> {
    let name = run
        .file_name()
        .and_then(|n| n.to_str())
        .with_context(|| format!("{} has no folder name", run.display()))?
        .to_string();
    let spec = RunSpec::from_name(&name).with_context(|| {
        format!("{name} is not named <robot>__<condition>__s<seed> as grid runs are")
    })?;
    let config_path = run.join(dir::CONFIG);
    let config = std::fs::read_to_string(&config_path).with_context(|| {
        format!(
            "reading {} (a run folder has one once it started)",
            config_path.display()
        )
    })?;
    let total = crate::progress::budget(run).map_or(0, |b| b.0);
    let target = crate::progress::target_steps(run).unwrap_or(0);
    let m = read_metrics(&run.join(dir::METRICS))?;
    let want = crate::progress::target_updates(run).unwrap_or(0);
    let done = rlhps_run::dir::read_done(run);
    let updates = match &done {
        Some(d) if want > 0 && d.all_done() && d.updates >= want => d.updates,
        _ => bail!(
            "{} is not finished: {} of {want} updates done (step {} of {target}; the agent writes {} after its last); carry it on with deploy/rlhps experiment",
            run.display(),
            done.as_ref().map_or(0, |d| d.updates),
            m.last_step,
            rlhps_run::dir::AGENT_DONE
        ),
    };
    if m.episodes.is_empty() {
        bail!(
            "{} finished no episode: nothing to summarise",
            run.display()
        );
    }
    let n_final =
        ((m.episodes.len() as f64 * FINAL_SHARE).ceil() as usize).clamp(1, m.episodes.len());
    let tail = &m.episodes[m.episodes.len() - n_final..];
    let final_return = tail.iter().map(|e| e.1).sum::<f64>() / n_final as f64;
    // The objective and the velocity are logged with every episode's return (the last n_final
    // of each are the same episodes).
    let final_mean = |rows: &[(u64, f64)]| {
        (rows.len() >= n_final).then(|| {
            round3(
                rows[rows.len() - n_final..]
                    .iter()
                    .map(|e| e.1)
                    .sum::<f64>()
                    / n_final as f64,
            )
        })
    };
    let objective =
        rlhps_run::config::RunConfig::parse(&config, &config_path.display().to_string())
            .ok()
            .and_then(|c| c.objective())
            .map(|o| o.name().to_string());
    let (wall_secs, commit) = match attempts {
        Some(a) if a.work_secs() > 0.0 => (a.work_secs(), a.last_commit()),
        Some(a) => (m.active_secs, a.last_commit()),
        None => (m.active_secs, None),
    };
    Ok(Summary {
        format: FORMAT,
        grid: grid.to_string(),
        name,
        robot: spec.robot,
        condition: spec.condition,
        seed: spec.seed,
        total_timesteps: total,
        steps: m.last_step,
        updates: Some(updates),
        episodes: m.episodes.len() as u64,
        final_return: round3(final_return),
        final_episodes: n_final as u64,
        recent_return: m.last_recent.map(round3),
        final_objective_return: objective.as_ref().and_then(|_| final_mean(&m.objective)),
        objective,
        final_forward_velocity: final_mean(&m.forward_velocity),
        labels: labels_by_kind(run),
        labels_by_teacher: labels_by_teacher(run),
        reward_models_published: reward_models_published(run),
        agreement: human_agreement(run),
        wall_secs: (wall_secs * 10.0).round() / 10.0,
        commit,
        curve: bin_curve(&m.episodes, total, CURVE_POINTS),
        training: Training::of(&m, total),
        config,
        instant_rewards: instant_rewards(run),
    })
}

/// Writes `summary.json` into the run folder and a copy to `results/<grid>/<name>.json`.
pub fn write(s: &Summary, run: &Path, results: Option<&Path>) -> anyhow::Result<()> {
    let text = serde_json::to_string_pretty(s)? + "\n";
    let p = run.join("summary.json");
    std::fs::write(&p, &text).with_context(|| format!("writing {}", p.display()))?;
    if let Some(dir) = results {
        let dir = dir.join(&s.grid);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let p = dir.join(format!("{}.json", s.name));
        std::fs::write(&p, &text).with_context(|| format!("writing {}", p.display()))?;
    }
    Ok(())
}

/// Reads every `*.json` summary under `dir` (any depth), sorted by grid and name.
pub fn load_all(dir: &Path) -> anyhow::Result<Vec<Summary>> {
    fn walk(dir: &Path, out: &mut Vec<Summary>) -> anyhow::Result<()> {
        let rd = std::fs::read_dir(dir).with_context(|| format!("reading {}", dir.display()))?;
        for e in rd {
            let p = e?.path();
            if p.is_dir() {
                walk(&p, out)?;
            } else if p.extension().is_some_and(|x| x == "json")
                && p.file_name().is_none_or(|n| n != MSE_FILE)
            {
                let text = std::fs::read_to_string(&p)
                    .with_context(|| format!("reading {}", p.display()))?;
                let s: Summary = serde_json::from_str(&text).with_context(|| {
                    format!(
                        "{} is not a run summary: rebuild it with rlhps-experiment summarize RUN_DIR",
                        p.display()
                    )
                })?;
                out.push(s);
            }
        }
        Ok(())
    }
    let mut out = Vec::new();
    walk(dir, &mut out)?;
    out.sort_by(|a, b| (&a.grid, &a.name).cmp(&(&b.grid, &b.name)));
    Ok(out)
}

/// A 1M-step summary of `final_return` for the tables' tests (one curve point, no labels).
#[cfg(test)]
pub(crate) fn test_run(
    grid: &str,
    robot: &str,
    condition: &str,
    seed: u64,
    final_return: f64,
) -> Summary {
    Summary {
        format: 1,
        grid: grid.into(),
        name: format!("{robot}__{condition}__s{seed}"),
        robot: robot.into(),
        condition: condition.into(),
        seed,
        total_timesteps: 1_000_000,
        steps: 1_001_472,
        updates: Some(488),
        episodes: 100,
        final_return,
        final_episodes: 10,
        recent_return: Some(final_return),
        objective: None,
        final_objective_return: None,
        final_forward_velocity: None,
        labels: BTreeMap::new(),
        labels_by_teacher: BTreeMap::new(),
        reward_models_published: None,
        wall_secs: 60.0,
        commit: None,
        curve: Curve {
            steps: vec![1_000_000],
            returns: vec![final_return],
        },
        training: None,
        config: String::new(),
        instant_rewards: None,
        agreement: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bins_to_at_most_the_given_points_at_mean_steps() {
        let eps: Vec<(u64, f64)> = (1..=1000).map(|i| (i * 10, i as f64)).collect();
        let c = bin_curve(&eps, 10_000, 200);
        assert_eq!(c.steps.len(), 200);
        // First bin [0, 50): episodes at 10..40 with returns 1..4.
        assert_eq!(c.steps[0], 25);
        assert!((c.returns[0] - 2.5).abs() < 1e-9);
        // The last episode (step 10 000 = total) falls into the last bin.
        assert_eq!(*c.steps.last().unwrap(), 9975);
        let few = bin_curve(&[(5, 1.0), (9000, 3.0)], 10_000, 200);
        assert_eq!(few.steps, vec![5, 9000]);
    }

    #[test]
    fn the_agreement_is_read_from_the_human_labels_of_the_database() {
        let run = std::env::temp_dir().join(format!("rlhps-exp-agreement-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&run);
        std::fs::create_dir_all(&run).unwrap();
        assert_eq!(human_agreement(&run), None);
        let c = rusqlite::Connection::open(run.join(dir::PREFERENCES_DB)).unwrap();
        c.execute_batch(
            "CREATE TABLE preferences (label_id INTEGER PRIMARY KEY, z REAL, labeler_kind TEXT,
                 left_segment_id INTEGER, right_segment_id INTEGER);
             INSERT INTO preferences VALUES (1, 0.8, 'human', 10, 11), (2, 0.6, 'human', 10, 11),
                 (3, 0.2, 'scaled', 10, 11), (4, 0.9, 'human', 12, 13);",
        )
        .unwrap();
        // Only the person's two answers to (10, 11) compare: same side, |dz| 0.2.
        let a = human_agreement(&run).unwrap();
        assert_eq!((a.pairs, a.comparisons), (1, 1));
        assert_eq!(a.same_side, 1.0);
        assert!((a.mean_abs_dz - 0.2).abs() < 1e-12);
        let _ = std::fs::remove_dir_all(&run);
    }

    #[test]
    fn summarises_a_finished_folder_and_refuses_an_unfinished_one() {
        let root = std::env::temp_dir().join(format!("rlhps-exp-summary-{}", std::process::id()));
        let run = root.join("hopper__rlhps-64__s2");
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&run).unwrap();
        let config =
            "[agent]\ntotal_timesteps = 1000\n[agent.ppo]\nnum_steps = 100\nnum_minibatches = 2\n";
        std::fs::write(run.join("config.toml"), config).unwrap();
        let mut csv = String::from("global_step,wall_time,key,value\n");
        for i in 1..=20u64 {
            csv.push_str(&format!(
                "{},{}.0,charts/episodic_return,{}\n",
                i * 50,
                100 + i,
                i
            ));
        }
        csv.push_str("1000,2000.0,charts/recent_return,19.5\n");
        // Ten updates' entropy (one of them NaN: left out) and no correlation (a PPO-like run
        // has none).
        for i in 1..=10u64 {
            let v = if i == 4 {
                f64::NAN
            } else {
                3.0 - 0.1 * i as f64
            };
            csv.push_str(&format!("{},2000.0,losses/entropy,{v}\n", i * 100));
        }
        std::fs::write(run.join(dir::METRICS), &csv).unwrap();
        std::fs::write(
            run.join("predictor-status.json"),
            r#"{"labels": 64, "by_kind": {"scaled": 60, "oracle": 4}, "by_teacher": {"stoc": 64}, "weights_version": 17}"#,
        )
        .unwrap();
        // Every step logged, no completion record: not finished.
        let e = build(&run, "smoke", None).unwrap_err().to_string();
        assert!(e.contains("0 of 10 updates"), "{e}");
        let mut done = rlhps_run::dir::AgentDone {
            updates: 9,
            of: 10,
            global_step: 1000,
            total_timesteps: 1000,
            finished_unix: 1,
        };
        rlhps_run::dir::write_done(&run, &done).unwrap();
        let e = build(&run, "smoke", None).unwrap_err().to_string();
        assert!(e.contains("9 of 10 updates"), "{e}");
        done.updates = 10;
        rlhps_run::dir::write_done(&run, &done).unwrap();
        let s = build(&run, "smoke", None).unwrap();
        assert_eq!(s.updates, Some(10));
        assert_eq!(
            (s.robot.as_str(), s.condition.as_str(), s.seed),
            ("hopper", "rlhps-64", 2)
        );
        assert_eq!(s.episodes, 20);
        // The last 10 % of 20 episodes: returns 19 and 20.
        assert_eq!(s.final_episodes, 2);
        assert!((s.final_return - 19.5).abs() < 1e-9);
        assert_eq!(s.recent_return, Some(19.5));
        assert_eq!(s.labels["scaled"], 60);
        assert_eq!(s.labels_by_teacher["stoc"], 64);
        assert_eq!(s.reward_models_published, Some(17));
        let training = s.training.as_ref().expect("the entropy was logged");
        assert!(training.reward_true_corr.is_none(), "no correlation logged");
        let e = training.entropy.as_ref().unwrap();
        // 1000 steps in 20 bins of 50: one update a bin from step 100 on, step 400's NaN left out.
        assert_eq!(e.steps, vec![100, 200, 300, 500, 600, 700, 800, 900, 1000]);
        assert!((e.values[0] - 2.9).abs() < 1e-9 && (e.values[8] - 2.0).abs() < 1e-9);
        // 19 one-second gaps, the 1879 s pause excluded.
        assert!((s.wall_secs - 19.0).abs() < 1e-9);
        write(&s, &run, Some(&root.join("results"))).unwrap();
        let back = load_all(&root.join("results")).unwrap();
        assert_eq!(back, vec![s]);
        std::fs::write(run.join("config.toml"), config.replace("1000", "2000")).unwrap();
        assert!(build(&run, "smoke", None).is_err());
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn counts_labels_by_teacher_from_the_database_when_it_has_them() {
        let root = std::env::temp_dir().join(format!("rlhps-exp-teachers-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let c = rusqlite::Connection::open(root.join("preferences.sqlite")).unwrap();
        c.execute_batch("CREATE TABLE preferences (labeler_kind TEXT); INSERT INTO preferences VALUES ('oracle');")
            .unwrap();
        // A database from before the teachers: kinds, no teachers.
        assert_eq!(labels_by_kind(&root)["oracle"], 1);
        assert!(labels_by_teacher(&root).is_empty());
        c.execute_batch(
            "ALTER TABLE preferences ADD COLUMN teacher TEXT NOT NULL DEFAULT 'unrecorded';
             INSERT INTO preferences VALUES ('oracle', 'mistake'), ('oracle', 'mistake');",
        )
        .unwrap();
        let t = labels_by_teacher(&root);
        assert_eq!((t["mistake"], t["unrecorded"]), (2, 1));
        drop(c);
        let _ = std::fs::remove_dir_all(&root);
    }
}

//! The grid file (TOML): which robots, conditions and seeds at which step budget, and where the
//! run folders go. Every run is one folder `<folder>/<robot>__<condition>__s<seed>`.
//!
//! ```toml
//! name = "paper"                  # optional: default the file's stem
//! folder = "runs/paper"           # run folders (relative paths: to the repository root)
//! steps = 1000000                 # agent.total_timesteps of every run
//! robots = ["hopper", "walker2d"]
//! conditions = ["ppo", "rlhp-700", "rlhps-1400", "demo30-1400", "rlhps-1400-stoc"]
//! seeds = [1, 2, 3]
//!
//! [[extra]]                       # more runs: another block of robots x conditions x seeds
//! robots = ["hopper"]
//! conditions = ["rlhps-1400"]
//! seeds = [4, 5]
//!
//! base = "deploy/configs/default.toml"  # optional: the run config the runs start from, its
//!                                 # [robot.<robot>] tables included (default: the paper preset)
//!
//! [config]                        # optional: run-config fields for every run (deploy/configs/paper.toml)
//! agent.ppo.num_steps = 1024
//!
//! [robot_config.ant]              # optional: fields for one robot's runs, over [config]
//! agent.ppo.init_logstd = -1.0
//! ```

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use rlhps_run::config::RunConfig;
use rlhps_run::kind::LabelerKind;
use rlhps_run::robot::Robot;
use rlhps_run::teacher::TeacherPreset;
use serde::Deserialize;

/// The robots a run can use, by name (`rlhps_run::robot::Robot::ALL`).
pub const ROBOTS: [&str; 5] = {
    let mut names = [""; Robot::ALL.len()];
    let mut i = 0;
    while i < names.len() {
        names[i] = Robot::ALL[i].name();
        i += 1;
    }
    names
};

/// The teacher presets a label condition may name after its budget (`rlhps-1400-stoc`), as
/// `labeler.teacher.preset` takes them (`rlhps_run::teacher::TeacherPreset::ALL`).
pub const TEACHER_PRESETS: [&str; 6] = {
    let mut names = [""; TeacherPreset::ALL.len()];
    let mut i = 0;
    while i < names.len() {
        names[i] = TeacherPreset::ALL[i].name();
        i += 1;
    }
    names
};

/// Minutes without progress after which a run is stopped and recorded as failed (stalled).
pub const DEFAULT_STALL_MINUTES: u64 = 20;

/// The grid file as written.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct GridFile {
    name: Option<String>,
    folder: PathBuf,
    steps: u64,
    #[serde(default)]
    robots: Vec<String>,
    #[serde(default)]
    conditions: Vec<String>,
    #[serde(default)]
    seeds: Vec<u64>,
    #[serde(default)]
    extra: Vec<Block>,
    stall_minutes: Option<u64>,
    base: Option<PathBuf>,
    #[serde(default)]
    config: toml::Table,
    #[serde(default)]
    robot_config: BTreeMap<String, toml::Table>,
}

/// One block of robots x conditions x seeds.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Block {
    robots: Vec<String>,
    conditions: Vec<String>,
    seeds: Vec<u64>,
}

/// A loaded grid.
#[derive(Debug, Clone)]
pub struct Grid {
    /// Name (results go to `results/<name>/`).
    pub name: String,
    /// Folder of the run folders (absolute).
    pub folder: PathBuf,
    /// Step budget of every run.
    pub steps: u64,
    /// Every run, in the order they are started (seed-major: all seed 1 first).
    pub runs: Vec<RunSpec>,
    /// Minutes without progress before a run counts as stalled.
    pub stall_minutes: u64,
    /// The committed summaries (`<root>/results`): a run whose folder is gone (another machine,
    /// a fresh clone) but whose summary is committed counts as done.
    pub results: PathBuf,
    /// The run config the runs start from (`base`, absolute), where the grid names one: the main
    /// job's `deploy/configs/default.toml` rather than the paper preset.
    pub base: Option<PathBuf>,
    /// Per robot of the grid, the base config with its `[robot.<robot>]` table applied, as TOML
    /// (empty without a base: the built-in defaults are the paper preset).
    base_config: BTreeMap<String, toml::Table>,
    /// Run-config fields for every run.
    pub config: toml::Table,
    /// Run-config fields for one robot's runs (`[robot_config.<robot>]`), over `config`.
    pub robot_config: BTreeMap<String, toml::Table>,
}

/// What is being compared: the paper's conditions.
#[derive(Debug, Clone, PartialEq)]
pub enum Condition {
    /// PPO with the environment's true reward, the agent alone.
    Ppo,
    /// PPO on a frozen learned reward, the agent alone: the saved ensemble the run config's
    /// `agent.reward_weights` names (set in the grid's `[config]` or `[robot_config.<robot>]`).
    Frozen,
    /// The three-process pipeline with a labeler kind and a label budget.
    Pipeline {
        /// `oracle` (RLHP), `scaled` (RLHPS) or `estimator` (RLHPS with Demo).
        kind: LabelerKind,
        /// Label budget.
        labels: u64,
        /// With `estimator`: the share of the budget the estimator answers (0.3 for demo30).
        predict_share: Option<f64>,
        /// A teacher preset (`labeler.teacher.preset`) after the budget: `rlhps-1400-stoc`.
        teacher: Option<&'static str>,
    },
}

impl Condition {
    /// Parses a condition name: `ppo`, `rlhp-N`, `rlhps-N`, `demoP-N` (P % of N labels
    /// estimated), each label condition optionally followed by `-<teacher preset>`
    /// (`rlhps-1400-stoc`, `rlhp-1400-mistake`; `noisy-slider` only after rlhps and demo).
    pub fn parse(name: &str) -> anyhow::Result<Condition> {
        let bad = || {
            anyhow::anyhow!(
                "unknown condition '{name}': use ppo, frozen, rlhp-<labels>, rlhps-<labels> or demo<percent>-<labels> (e.g. demo30-1400), optionally followed by -<teacher> with teacher one of {} (noisy-slider not after rlhp)",
                TEACHER_PRESETS.join(", ")
            )
        };
        if name == "ppo" {
            return Ok(Condition::Ppo);
        }
        if name == "frozen" {
            return Ok(Condition::Frozen);
        }
        let (head, rest) = name.split_once('-').ok_or_else(bad)?;
        let (labels, teacher) = match rest.split_once('-') {
            Some((labels, preset)) => (
                labels,
                Some(
                    TEACHER_PRESETS
                        .into_iter()
                        .find(|p| *p == preset)
                        .ok_or_else(bad)?,
                ),
            ),
            None => (rest, None),
        };
        let labels: u64 = labels.parse().map_err(|_| bad())?;
        if labels == 0 {
            return Err(bad());
        }
        match head {
            // A preset that shapes a scaled answer (noisy-slider) has nothing to shape in a hard one.
            "rlhp"
                if teacher
                    .and_then(TeacherPreset::from_name)
                    .is_some_and(|p| p.model().check_kind(LabelerKind::Oracle).is_err()) =>
            {
                Err(bad())
            }
            "rlhp" => Ok(Condition::Pipeline {
                kind: LabelerKind::Oracle,
                labels,
                predict_share: None,
                teacher,
            }),
            "rlhps" => Ok(Condition::Pipeline {
                kind: LabelerKind::Scaled,
                labels,
                predict_share: None,
                teacher,
            }),
            _ => {
                let pct: u32 = head
                    .strip_prefix("demo")
                    .and_then(|p| p.parse().ok())
                    .ok_or_else(bad)?;
                if pct == 0 || pct >= 100 {
                    return Err(bad());
                }
                Ok(Condition::Pipeline {
                    kind: LabelerKind::Estimator,
                    labels,
                    predict_share: Some(f64::from(pct) / 100.0),
                    teacher,
                })
            }
        }
    }

    /// Whether the agent runs alone (no labeler, no predictor): PPO and a frozen reward.
    pub fn agent_alone(&self) -> bool {
        matches!(self, Condition::Ppo | Condition::Frozen)
    }

    /// The run-config fields this condition sets (merged over the grid's `[config]`).
    pub fn config_fields(&self) -> toml::Table {
        let mut t = toml::Table::new();
        match self {
            Condition::Ppo => set(&mut t, &["agent", "reward"], "true".into()),
            Condition::Frozen => set(&mut t, &["agent", "reward"], "learned".into()),
            Condition::Pipeline {
                kind,
                predict_share,
                teacher,
                ..
            } => {
                if let Some(preset) = teacher {
                    set(&mut t, &["labeler", "teacher", "preset"], (*preset).into());
                }
                if let Some(share) = predict_share {
                    set(&mut t, &["labeler", "kind"], kind.name().into());
                    set(&mut t, &["labeler", "estimator", "base"], "scaled".into());
                    set(
                        &mut t,
                        &["labeler", "estimator", "predict_share"],
                        (*share).into(),
                    );
                }
            }
        }
        t
    }
}

/// Sets a dotted path in a TOML table, creating the tables on the way.
fn set(t: &mut toml::Table, path: &[&str], value: toml::Value) {
    let (last, parents) = path.split_last().expect("a non-empty path");
    let mut cur = t;
    for p in parents {
        let entry = cur
            .entry((*p).to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        if !entry.is_table() {
            *entry = toml::Value::Table(toml::Table::new());
        }
        cur = entry.as_table_mut().expect("just made a table");
    }
    cur.insert((*last).to_string(), value);
}

/// A relative `agent.reward_weights` of a grid file, taken from `root` (the runs start elsewhere).
fn absolute_weights(t: &mut toml::Table, root: &Path) {
    if let Some(toml::Value::String(w)) =
        t.get_mut("agent").and_then(|a| a.get_mut("reward_weights"))
        && Path::new(w.as_str()).is_relative()
    {
        *w = root.join(w.as_str()).display().to_string();
    }
}

/// Merges `over` into `base`, table by table (values of `over` win).
pub fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// One run of the grid.
#[derive(Debug, Clone, PartialEq)]
pub struct RunSpec {
    /// Robot name.
    pub robot: String,
    /// Condition name as in the grid (`rlhps-1400`).
    pub condition: String,
    /// Seed.
    pub seed: u64,
}

impl RunSpec {
    /// The folder name: `<robot>__<condition>__s<seed>`.
    pub fn name(&self) -> String {
        format!("{}__{}__s{}", self.robot, self.condition, self.seed)
    }

    /// Parses a folder name made by [`RunSpec::name`].
    pub fn from_name(name: &str) -> Option<RunSpec> {
        let mut parts = name.split("__");
        let robot = parts.next()?.to_string();
        let condition = parts.next()?.to_string();
        let seed = parts.next()?.strip_prefix('s')?.parse().ok()?;
        if parts.next().is_some() || robot.is_empty() || condition.is_empty() {
            return None;
        }
        Some(RunSpec {
            robot,
            condition,
            seed,
        })
    }

    /// The parsed condition (the grid checked it on load).
    pub fn parsed(&self) -> Condition {
        Condition::parse(&self.condition).unwrap_or(Condition::Ppo)
    }
}

impl Grid {
    /// Loads and checks a grid file; relative folders are taken from `root`.
    pub fn load(path: &Path, root: &Path) -> anyhow::Result<Grid> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("reading the grid file {}", path.display()))?;
        let file: GridFile = toml::from_str(&text).with_context(|| {
            format!(
                "grid file {} is not valid (fields: name, folder, steps, robots, conditions, seeds, [[extra]], stall_minutes, base, [config], [robot_config.<robot>]; see deploy/experiments/paper.toml)",
                path.display()
            )
        })?;
        let name = match file.name {
            Some(n) => n,
            None => path
                .file_stem()
                .and_then(|s| s.to_str())
                .map(str::to_string)
                .context("the grid file has no name: add name = \"...\"")?,
        };
        if name.is_empty() || name.contains(['/', '\\']) || name.starts_with('.') {
            bail!("grid name '{name}' must be a plain folder name");
        }
        if file.steps == 0 {
            bail!("grid {}: steps must be at least 1", path.display());
        }
        if let Some(r) = file
            .robot_config
            .keys()
            .find(|r| !ROBOTS.contains(&r.as_str()))
        {
            bail!(
                "grid {}: [robot_config.{r}] names no robot: choose from {}",
                path.display(),
                ROBOTS.join(", ")
            );
        }
        let mut blocks = vec![Block {
            robots: file.robots,
            conditions: file.conditions,
            seeds: file.seeds,
        }];
        blocks.extend(file.extra);
        let mut runs: Vec<(usize, usize, usize, RunSpec)> = Vec::new();
        let mut robot_order: Vec<String> = Vec::new();
        let mut cond_order: Vec<String> = Vec::new();
        for b in &blocks {
            for r in &b.robots {
                if !ROBOTS.contains(&r.as_str()) {
                    bail!(
                        "grid {}: unknown robot '{r}': choose from {}",
                        path.display(),
                        ROBOTS.join(", ")
                    );
                }
                if !robot_order.contains(r) {
                    robot_order.push(r.clone());
                }
            }
            for c in &b.conditions {
                Condition::parse(c).with_context(|| format!("grid {}", path.display()))?;
                if !cond_order.contains(c) {
                    cond_order.push(c.clone());
                }
            }
        }
        for b in &blocks {
            for &seed in &b.seeds {
                for r in &b.robots {
                    for c in &b.conditions {
                        let spec = RunSpec {
                            robot: r.clone(),
                            condition: c.clone(),
                            seed,
                        };
                        if runs.iter().any(|(_, _, _, s)| *s == spec) {
                            continue;
                        }
                        let ri = robot_order.iter().position(|x| x == r).unwrap_or(0);
                        let ci = cond_order.iter().position(|x| x == c).unwrap_or(0);
                        runs.push((seed as usize, ri, ci, spec));
                    }
                }
            }
        }
        if runs.is_empty() {
            bail!(
                "grid {} has no runs: give robots, conditions and seeds",
                path.display()
            );
        }
        // Seed-major: a grid stopped half way has every robot and condition at the first seeds.
        runs.sort_by_key(|(s, r, c, _)| (*s, *r, *c));
        let folder = if file.folder.is_absolute() {
            file.folder
        } else {
            root.join(file.folder)
        };
        let (mut config, mut robot_config) = (file.config, file.robot_config);
        for t in std::iter::once(&mut config).chain(robot_config.values_mut()) {
            absolute_weights(t, root);
        }
        let base = file.base.map(|b| match b.is_absolute() {
            true => b,
            false => root.join(b),
        });
        let mut base_config = BTreeMap::new();
        if let Some(b) = &base {
            for robot in &robot_order {
                let r = Robot::ALL
                    .into_iter()
                    .find(|r| r.name() == robot.as_str())
                    .context("a checked robot name")?;
                let c = RunConfig::load_for(b, Some(r)).with_context(|| {
                    format!(
                        "grid {}: base = \"{}\" must be a run-config file (e.g. deploy/configs/default.toml, every key as in deploy/configs/paper.toml)",
                        path.display(),
                        b.display()
                    )
                })?;
                let t = toml::Table::try_from(&c).context("the base run config as TOML")?;
                base_config.insert(robot.clone(), t);
            }
        }
        let grid = Grid {
            results: root.join("results"),
            name,
            folder,
            steps: file.steps,
            runs: runs.into_iter().map(|(_, _, _, s)| s).collect(),
            stall_minutes: file.stall_minutes.unwrap_or(DEFAULT_STALL_MINUTES).max(1),
            base,
            base_config,
            config,
            robot_config,
        };
        grid.check_configs()
            .with_context(|| format!("grid {}", path.display()))?;
        Ok(grid)
    }

    /// The run config `spec` gets, checked as the agent checks it: the defaults (or the grid's
    /// `base`), the grid's `[config]` and the condition's fields over them, then what the command line sets (robot,
    /// seed, steps, label budget and kind).
    pub fn resolved_config(&self, spec: &RunSpec) -> anyhow::Result<RunConfig> {
        let mut t = toml::Table::try_from(RunConfig::default())
            .context("the default run config as TOML")?;
        merge(&mut t, &self.run_config(spec));
        set(&mut t, &["env"], spec.robot.clone().into());
        let seed = i64::try_from(spec.seed).context("the seed is too large")?;
        set(&mut t, &["seed"], seed.into());
        let steps = i64::try_from(self.steps).context("steps is too large")?;
        set(&mut t, &["agent", "total_timesteps"], steps.into());
        if let Condition::Pipeline { kind, labels, .. } = spec.parsed() {
            set(&mut t, &["agent", "reward"], "learned".into());
            set(&mut t, &["labeler", "kind"], kind.name().into());
            let labels = i64::try_from(labels).context("the label budget is too large")?;
            set(&mut t, &["labeler", "total_labels"], labels.into());
        }
        if spec.parsed() == Condition::Frozen
            && t.get("agent")
                .and_then(|a| a.get("reward_weights"))
                .is_none()
        {
            bail!(
                "{}: condition frozen trains on a saved reward: set agent.reward_weights in the grid's [config] or [robot_config.<robot>] to a reward_ensemble.safetensors",
                spec.name()
            );
        }
        let text = toml::to_string(&t).context("the run config as TOML")?;
        Ok(RunConfig::parse(
            &text,
            &format!("[config] for {}", spec.name()),
        )?)
    }

    /// Every condition's run config is one the agent takes (unknown keys, values out of range,
    /// `steps` below one rollout): checked when the grid loads, before anything is written.
    fn check_configs(&self) -> anyhow::Result<()> {
        let mut seen: Vec<(&str, &str)> = Vec::new();
        for spec in &self.runs {
            if seen.contains(&(spec.robot.as_str(), spec.condition.as_str())) {
                continue;
            }
            seen.push((spec.robot.as_str(), spec.condition.as_str()));
            self.resolved_config(spec).with_context(|| {
                format!(
                    "condition {} on {}: fix the grid's [config] or steps (every key and range as in deploy/configs/paper.toml)",
                    spec.condition, spec.robot
                )
            })?;
        }
        Ok(())
    }

    /// The run folder of `spec`.
    pub fn run_dir(&self, spec: &RunSpec) -> PathBuf {
        self.folder.join(spec.name())
    }

    /// The committed summary of `spec` (`results/<grid>/<run>.json`) when its run folder is gone:
    /// the run finished elsewhere (another machine, an earlier clone) and is not run again.
    pub fn kept_summary(&self, spec: &RunSpec) -> Option<PathBuf> {
        let p = self
            .results
            .join(&self.name)
            .join(format!("{}.json", spec.name()));
        (!self.run_dir(spec).exists() && p.is_file()).then_some(p)
    }

    /// The grid's own bookkeeping folder (locks, runner logs, failures, attempts).
    pub fn state_dir(&self) -> PathBuf {
        self.folder.join(".experiment")
    }

    /// The run config fields of a condition: the grid's `base` for its robot (every field, where
    /// the grid names one), the grid's `[config]` over it, its robot's `[robot_config.<robot>]`
    /// over that, and the condition's over all.
    pub fn run_config(&self, spec: &RunSpec) -> toml::Table {
        let mut t = self
            .base_config
            .get(&spec.robot)
            .cloned()
            .unwrap_or_default();
        merge(&mut t, &self.config);
        if let Some(r) = self.robot_config.get(&spec.robot) {
            merge(&mut t, r);
        }
        let condition = spec.parsed();
        merge(&mut t, &condition.config_fields());
        // The grid's frozen reward is its frozen runs' only: PPO beside them trains on the true
        // reward with the same settings otherwise.
        if condition != Condition::Frozen
            && let Some(toml::Value::Table(agent)) = t.get_mut("agent")
        {
            agent.remove("reward_weights");
        }
        t
    }
}

#[cfg(test)]
mod tests;

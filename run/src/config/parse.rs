//! Reading a config's text: toml's errors with the line they point at, and the `[robot.<name>]`
//! tables (fields for one robot's runs, as rl-zoo keeps hyperparameters per environment) applied
//! once the run's robot is known.

use std::path::Path;
use std::str::FromStr;

use super::{ConfigError, RunConfig};
use crate::robot::Robot;

/// toml's message with the line it points at (a wrong type names no key by itself: "invalid
/// type: integer `1`, expected a boolean (line 2: `keep_freed_memory = 1`)").
pub(super) fn with_line(text: &str, e: &toml::de::Error) -> String {
    let Some(before) = e.span().and_then(|s| text.get(..s.start)) else {
        return e.message().to_string();
    };
    let n = before.matches('\n').count();
    match text.lines().nth(n).map(str::trim).filter(|l| !l.is_empty()) {
        Some(line) => format!("{} (line {}: `{line}`)", e.message(), n + 1),
        None => e.message().to_string(),
    }
}

/// `over`'s keys into `base`, tables merged key by key.
fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

impl RunConfig {
    /// Parses and checks TOML text for a run of `env` (None: the robot the text names, else the
    /// default): its `[robot.<env>]` table goes over the rest, every `[robot.*]` table is checked
    /// and then dropped, so the config a run folder holds has none. `origin` names the text in
    /// errors.
    pub fn parse_for(text: &str, origin: &str, env: Option<Robot>) -> Result<Self, ConfigError> {
        let mut config: Self = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_string(),
            message: with_line(text, &e),
        })?;
        if let Some(e) = env {
            config.env = e;
        }
        let tables = std::mem::take(&mut config.robot);
        for (name, table) in &tables {
            if Robot::from_str(name).map(Robot::name) != Ok(name.as_str()) {
                return Err(ConfigError::Unfit {
                    field: "robot",
                    value: format!("[robot.{name}]"),
                    fix: "name a robot as env does: [robot.hopper], [robot.walker2d], \
                          [robot.halfcheetah], [robot.swimmer] or [robot.ant]"
                        .into(),
                });
            }
            if let Some(key) = ["env", "robot"]
                .into_iter()
                .find(|k| table.contains_key(*k))
            {
                return Err(ConfigError::Unfit {
                    field: "robot",
                    value: format!("{key} in [robot.{name}]"),
                    fix:
                        "a robot's table sets the fields of that robot's runs; set env at the top \
                          of the file or with --env"
                            .into(),
                });
            }
        }
        let config = match tables.get(config.env.name()) {
            None => config,
            Some(over) => {
                let mut t = toml::Table::try_from(&config).map_err(|e| ConfigError::Parse {
                    path: origin.to_string(),
                    message: e.to_string(),
                })?;
                merge(&mut t, over);
                let merged = toml::to_string(&t).map_err(|e| ConfigError::Parse {
                    path: origin.to_string(),
                    message: e.to_string(),
                })?;
                let within = format!("[robot.{}] of {origin}", config.env.name());
                toml::from_str(&merged).map_err(|e| ConfigError::Parse {
                    path: within,
                    message: e.message().to_string(),
                })?
            }
        };
        config.validate()?;
        Ok(config)
    }

    /// Reads and checks a TOML config for a run of `env` ([`RunConfig::parse_for`]).
    pub fn load_for(path: &Path, env: Option<Robot>) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::parse_for(&text, &path.display().to_string(), env)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "env = \"swimmer\"\n\
        [agent.ppo]\nent_coef = 0.0\ninit_logstd = -0.5\n\
        [robot.swimmer]\nagent.ppo.ent_coef = 0.01\npredictor.keep_freed_memory = true\n\
        [robot.ant.agent.ppo]\ninit_logstd = -1.0\n";

    #[test]
    fn a_robots_table_applies_to_its_robot_only_and_is_dropped() {
        let sw = RunConfig::parse(FILE, "f.toml").unwrap();
        assert_eq!(sw.env, Robot::Swimmer);
        assert_eq!(sw.agent.ppo.ent_coef, 0.01);
        assert!(sw.predictor.keep_freed_memory);
        assert_eq!(
            sw.agent.ppo.init_logstd, -0.5,
            "Ant's table is not Swimmer's"
        );
        assert!(sw.robot.is_empty(), "applied, then dropped");
        // What a run folder gets back reads the same, with no table left.
        let text = sw.to_toml();
        assert!(!text.contains("[robot"), "{text}");
        assert_eq!(RunConfig::parse(&text, "run").unwrap(), sw);
        // The robot given on the command line picks the table.
        let ant = RunConfig::parse_for(FILE, "f.toml", Some(Robot::Ant)).unwrap();
        assert_eq!(ant.env, Robot::Ant);
        assert_eq!(ant.agent.ppo.init_logstd, -1.0);
        assert_eq!(ant.agent.ppo.ent_coef, 0.0);
        assert!(!ant.predictor.keep_freed_memory);
        let hopper = RunConfig::parse_for(FILE, "f.toml", Some(Robot::Hopper)).unwrap();
        assert_eq!(
            (hopper.agent.ppo.ent_coef, hopper.agent.ppo.init_logstd),
            (0.0, -0.5)
        );
        // Without a table for its robot a file reads as it always did.
        assert_eq!(
            RunConfig::parse("seed = 3", "g.toml").unwrap(),
            RunConfig {
                seed: 3,
                ..RunConfig::default()
            }
        );
    }

    #[test]
    fn a_bad_robot_table_is_refused_with_the_fix() {
        let e = RunConfig::parse("[robot.swimer]\nseed = 2\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("[robot.swimer]") && e.contains("[robot.swimmer]"),
            "{e}"
        );
        // Aliases the command line takes are not table names: one spelling per robot.
        assert!(RunConfig::parse("[robot.cheetah]\nseed = 2\n", "f.toml").is_err());
        let e = RunConfig::parse("[robot.ant]\nenv = \"hopper\"\n", "f.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("env in [robot.ant]") && e.contains("--env"),
            "{e}"
        );
        // A wrong field inside the applied table names the table and the field.
        let e = RunConfig::parse_for(
            "[robot.ant.agent.ppo]\ninit_logstd = \"gentle\"\n",
            "f.toml",
            Some(Robot::Ant),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("[robot.ant] of f.toml"), "{e}");
        assert!(e.contains("init_logstd") || e.contains("gentle"), "{e}");
        // A value out of range in it is caught by the same checks as anywhere.
        assert!(
            RunConfig::parse_for(
                "[robot.ant.agent.ppo]\nnum_minibatches = 3\n",
                "f.toml",
                Some(Robot::Ant)
            )
            .is_err()
        );
        // The tables are checked even when the run's robot has none.
        assert!(RunConfig::parse("[robot.swimer]\nseed = 2\n[robot.hopper]\n", "f.toml").is_err());
    }
}

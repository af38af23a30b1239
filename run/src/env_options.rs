//! `[env_options]`: the constructor arguments of Gymnasium 1.4.0's v5 robots (`*_v5.py`), so a
//! run can change what `gymnasium.make("<Robot>-v5", **kwargs)` would change. Every option is
//! absent by default, and an absent option is Gymnasium's default ([`Robot::spec`]), so a config
//! without the section runs exactly as before. `env = "hopper"` stays the robot's name; the
//! section only adjusts it.
//!
//! | option | robots | range |
//! |---|---|---|
//! | `xml_file` | all | an MJCF file of the same robot layout (nq, nv, nu, observation size) |
//! | `frame_skip` | all | >= 1 MuJoCo steps per environment step (dt = timestep x frame_skip) |
//! | `forward_reward_weight` | all | finite (negative pays for moving backwards) |
//! | `ctrl_cost_weight` | all | finite, >= 0 |
//! | `reset_noise_scale` | all | finite, >= 0 |
//! | `exclude_current_positions_from_observation` | all | bool (false puts x, and y for Swimmer and Ant, into obs) |
//! | `healthy_reward` | hopper, walker2d, ant | finite |
//! | `terminate_when_unhealthy` | hopper, walker2d, ant | bool (false: the episode runs to the time limit; the healthy reward is still paid only while healthy) |
//! | `healthy_z_range` | hopper, walker2d, ant | `[low, high]`, low < high, inf allowed |
//! | `healthy_angle_range` | hopper, walker2d | `[low, high]` |
//! | `healthy_state_range` | hopper | `[low, high]` |
//! | `contact_cost_weight` | ant | finite, >= 0 |
//! | `contact_force_range` | ant | `[low, high]` |
//! | `main_body` | ant | a body index (>= 1) or name: whose x position the forward velocity is measured on |
//! | `include_cfrc_ext_in_observation` | ant | bool (false: the 78 contact-force entries leave obs; the contact cost stays) |
//!
//! Gymnasium's `default_camera_config` is the render's only and is not an option here (the
//! renderer uses Gymnasium's default cameras). A relative `xml_file` is taken from the working
//! directory of the program that prepares the run (`rlhps-agent init` / `train`), which writes
//! it absolute into the run folder's `config.toml` with its SHA-256 beside it
//! ([`crate::dir::MODEL_CHECKSUM`]).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::error::ConfigError;
pub use crate::robot::MainBody;
use crate::robot::{Noise, Robot, RobotSpec};

/// `[env_options]`: Gymnasium v5 constructor arguments; absent ones keep Gymnasium's defaults.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EnvOptions {
    /// MJCF model of the same robot layout (default: Gymnasium's own, from `.deps`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub xml_file: Option<PathBuf>,
    /// MuJoCo steps per environment step.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub frame_skip: Option<usize>,
    /// Weight of the forward velocity in the reward.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub forward_reward_weight: Option<f64>,
    /// Weight of the control cost `sum(action^2)`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ctrl_cost_weight: Option<f64>,
    /// Ant: weight of the contact cost.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contact_cost_weight: Option<f64>,
    /// Reward per step while healthy.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub healthy_reward: Option<f64>,
    /// Ant: the body whose x position gives the forward velocity.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub main_body: Option<MainBody>,
    /// End the episode when the robot becomes unhealthy.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub terminate_when_unhealthy: Option<bool>,
    /// Hopper: every `state_vector()[2:]` entry strictly inside it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub healthy_state_range: Option<[f64; 2]>,
    /// Torso height range of a healthy robot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub healthy_z_range: Option<[f64; 2]>,
    /// Hopper, Walker2d: torso pitch range of a healthy robot.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub healthy_angle_range: Option<[f64; 2]>,
    /// Ant: `cfrc_ext` is clipped to it (observation and contact cost).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub contact_force_range: Option<[f64; 2]>,
    /// Scale of the reset noise (uniform +-scale, or scale x N(0, 1) where Gymnasium draws normal).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reset_noise_scale: Option<f64>,
    /// Leave the forward position (x; x and y for Swimmer and Ant) out of the observation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub exclude_current_positions_from_observation: Option<bool>,
    /// Ant: contact forces in the observation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub include_cfrc_ext_in_observation: Option<bool>,
}

const ALL: &[Robot] = &Robot::ALL;
const HEALTH: &[Robot] = &[Robot::Hopper, Robot::Walker2d, Robot::Ant];

/// Which robots take each option (their `*_v5.py` constructor's arguments).
pub const OPTIONS: [(&str, &[Robot]); 15] = [
    ("xml_file", ALL),
    ("frame_skip", ALL),
    ("forward_reward_weight", ALL),
    ("ctrl_cost_weight", ALL),
    ("contact_cost_weight", &[Robot::Ant]),
    ("healthy_reward", HEALTH),
    ("main_body", &[Robot::Ant]),
    ("terminate_when_unhealthy", HEALTH),
    ("healthy_state_range", &[Robot::Hopper]),
    ("healthy_z_range", HEALTH),
    ("healthy_angle_range", &[Robot::Hopper, Robot::Walker2d]),
    ("contact_force_range", &[Robot::Ant]),
    ("reset_noise_scale", ALL),
    ("exclude_current_positions_from_observation", ALL),
    ("include_cfrc_ext_in_observation", &[Robot::Ant]),
];

/// Ant's contact forces in the observation: `cfrc_ext[1:]`, 13 bodies x 6.
const ANT_CFRC_OBS: usize = 78;

fn invalid(field: &'static str, value: impl std::fmt::Display, fix: String) -> ConfigError {
    ConfigError::EnvOption {
        field,
        value: value.to_string(),
        fix,
    }
}

fn range(field: &'static str, r: [f64; 2]) -> Result<(f64, f64), ConfigError> {
    let [lo, hi] = r;
    if lo.is_nan() || hi.is_nan() || lo >= hi {
        return Err(invalid(
            field,
            format!("[{lo}, {hi}]"),
            "must be [low, high] with low < high (either may be -inf / inf)".into(),
        ));
    }
    Ok((lo, hi))
}

fn finite(field: &'static str, x: f64, at_least_zero: bool) -> Result<f64, ConfigError> {
    if !x.is_finite() || (at_least_zero && x < 0.0) {
        let fix = if at_least_zero {
            "must be a finite number >= 0 (a cost weight; make forward_reward_weight negative to reward the opposite)"
        } else {
            "must be a finite number"
        };
        return Err(invalid(field, x, fix.into()));
    }
    Ok(x)
}

impl EnvOptions {
    /// Whether every option is absent (Gymnasium's defaults).
    pub fn is_empty(&self) -> bool {
        *self == EnvOptions::default()
    }

    /// The names of the options given, in [`OPTIONS`] order.
    pub fn given(&self) -> Vec<&'static str> {
        let set = [
            self.xml_file.is_some(),
            self.frame_skip.is_some(),
            self.forward_reward_weight.is_some(),
            self.ctrl_cost_weight.is_some(),
            self.contact_cost_weight.is_some(),
            self.healthy_reward.is_some(),
            self.main_body.is_some(),
            self.terminate_when_unhealthy.is_some(),
            self.healthy_state_range.is_some(),
            self.healthy_z_range.is_some(),
            self.healthy_angle_range.is_some(),
            self.contact_force_range.is_some(),
            self.reset_noise_scale.is_some(),
            self.exclude_current_positions_from_observation.is_some(),
            self.include_cfrc_ext_in_observation.is_some(),
        ];
        OPTIONS
            .iter()
            .zip(set)
            .filter(|(_, on)| *on)
            .map(|((name, _), _)| *name)
            .collect()
    }

    /// `robot`'s v5 constants with these options over Gymnasium's defaults, checked: an option
    /// the robot does not have, or a value out of its range, is an error naming the field.
    pub fn spec(&self, robot: Robot) -> Result<RobotSpec, ConfigError> {
        for name in self.given() {
            let (_, robots) = OPTIONS
                .iter()
                .find(|(n, _)| *n == name)
                .copied()
                .unwrap_or((name, ALL));
            if !robots.contains(&robot) {
                let takes: Vec<&str> = OPTIONS
                    .iter()
                    .filter(|(_, rs)| rs.contains(&robot))
                    .map(|(n, _)| *n)
                    .collect();
                let have: Vec<&str> = robots.iter().map(|r| r.name()).collect();
                return Err(ConfigError::EnvOption {
                    field: name,
                    value: format!("(given for env = \"{robot}\")"),
                    fix: format!(
                        "{} has no such option ({} takes {}): remove it, or use a robot that has it ({})",
                        robot.spec().gym_id,
                        robot,
                        takes.join(", "),
                        have.join(", ")
                    ),
                });
            }
        }
        let mut s = robot.spec();
        if let Some(path) = &self.xml_file {
            if path.as_os_str().is_empty() {
                return Err(invalid(
                    "xml_file",
                    "\"\"",
                    "must name an MJCF file of the same robot (or be left out for Gymnasium's)"
                        .into(),
                ));
            }
            s.custom_xml = Some(path.clone());
        }
        if let Some(k) = self.frame_skip {
            if k == 0 {
                return Err(invalid(
                    "frame_skip",
                    k,
                    format!(
                        "must be at least 1 MuJoCo step per environment step ({}'s default: {})",
                        robot, s.frame_skip
                    ),
                ));
            }
            s.frame_skip = k;
        }
        if let Some(w) = self.forward_reward_weight {
            s.forward_reward_weight = finite("forward_reward_weight", w, false)?;
        }
        if let Some(w) = self.ctrl_cost_weight {
            s.ctrl_cost_weight = finite("ctrl_cost_weight", w, true)?;
        }
        if let Some(w) = self.contact_cost_weight {
            s.contact_cost_weight = finite("contact_cost_weight", w, true)?;
        }
        if let Some(w) = self.healthy_reward {
            s.healthy_reward = finite("healthy_reward", w, false)?;
        }
        if let Some(b) = &self.main_body {
            match b {
                MainBody::Index(0) => {
                    return Err(invalid(
                        "main_body",
                        b,
                        "body 0 is the world, which never moves: give 1 (the torso, the default) or a body's name".into(),
                    ));
                }
                MainBody::Name(n) if n.is_empty() || n.contains('\0') => {
                    return Err(invalid(
                        "main_body",
                        b,
                        "give a body's name or index".into(),
                    ));
                }
                _ => {}
            }
            s.main_body = b.clone();
        }
        if let Some(t) = self.terminate_when_unhealthy {
            s.terminate_when_unhealthy = t;
        }
        if let Some(r) = self.healthy_state_range {
            s.healthy_state_range = range("healthy_state_range", r)?;
        }
        if let Some(r) = self.healthy_z_range {
            s.healthy_z_range = range("healthy_z_range", r)?;
        }
        if let Some(r) = self.healthy_angle_range {
            s.healthy_angle_range = range("healthy_angle_range", r)?;
        }
        if let Some(r) = self.contact_force_range {
            s.contact_force_range = range("contact_force_range", r)?;
        }
        if let Some(x) = self.reset_noise_scale {
            let x = finite("reset_noise_scale", x, true)?;
            let scale = |n: Noise| match n {
                Noise::Uniform(_) => Noise::Uniform(x),
                Noise::Normal(_) => Noise::Normal(x),
            };
            s.qpos_noise = scale(s.qpos_noise);
            s.qvel_noise = scale(s.qvel_noise);
        }
        if self.exclude_current_positions_from_observation == Some(false) {
            s.obs_skip_qpos = 0;
        }
        if let Some(c) = self.include_cfrc_ext_in_observation {
            s.contact_forces_in_obs = c;
        }
        Ok(s)
    }

    /// `(obs_dim, act_dim, nq)` of `robot` under these options, without MuJoCo (the labeler and
    /// the predictor size their networks by it; the agent's env checks it against the model).
    pub fn dims(&self, robot: Robot) -> (usize, usize, usize) {
        let (obs, act, nq) = robot.dims();
        let d = robot.spec();
        let mut obs = obs;
        if self.exclude_current_positions_from_observation == Some(false) {
            obs += d.obs_skip_qpos;
        }
        if robot == Robot::Ant && self.include_cfrc_ext_in_observation == Some(false) {
            obs -= ANT_CFRC_OBS;
        }
        (obs, act, nq)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absent_options_are_gymnasiums_defaults() {
        for robot in Robot::ALL {
            assert_eq!(EnvOptions::default().spec(robot).unwrap(), robot.spec());
            assert_eq!(EnvOptions::default().dims(robot), robot.dims());
        }
    }

    #[test]
    fn options_change_the_spec_and_the_dims() {
        let o = EnvOptions {
            terminate_when_unhealthy: Some(false),
            healthy_angle_range: Some([-1.0, f64::INFINITY]),
            reset_noise_scale: Some(0.0),
            exclude_current_positions_from_observation: Some(false),
            frame_skip: Some(2),
            ..Default::default()
        };
        let s = o.spec(Robot::Hopper).unwrap();
        assert!(!s.terminate_when_unhealthy);
        assert_eq!(s.healthy_angle_range, (-1.0, f64::INFINITY));
        assert_eq!(
            (s.qpos_noise, s.obs_skip_qpos, s.frame_skip),
            (Noise::Uniform(0.0), 0, 2)
        );
        assert_eq!(o.dims(Robot::Hopper), (12, 3, 6));
        let ant = EnvOptions {
            include_cfrc_ext_in_observation: Some(false),
            exclude_current_positions_from_observation: Some(false),
            ..Default::default()
        };
        assert_eq!(ant.dims(Robot::Ant), (29, 8, 15));
        assert_eq!(ant.dims(Robot::Swimmer), (10, 2, 5));
    }

    #[test]
    fn an_option_the_robot_lacks_names_the_robot() {
        let o = EnvOptions {
            healthy_angle_range: Some([-1.0, 1.0]),
            ..Default::default()
        };
        let e = o.spec(Robot::HalfCheetah).unwrap_err().to_string();
        assert!(
            e.contains("env_options.healthy_angle_range")
                && e.contains("HalfCheetah-v5 has no such option")
                && e.contains("hopper, walker2d"),
            "{e}"
        );
        let o = EnvOptions {
            main_body: Some(MainBody::Name("torso".into())),
            ..Default::default()
        };
        assert!(o.spec(Robot::Ant).is_ok());
        assert!(
            o.spec(Robot::Swimmer)
                .unwrap_err()
                .to_string()
                .contains("swimmer")
        );
    }

    #[test]
    fn out_of_range_values_are_refused_by_name() {
        let cases = [
            (
                EnvOptions {
                    frame_skip: Some(0),
                    ..Default::default()
                },
                "env_options.frame_skip",
            ),
            (
                EnvOptions {
                    healthy_z_range: Some([1.0, 0.5]),
                    ..Default::default()
                },
                "env_options.healthy_z_range",
            ),
            (
                EnvOptions {
                    healthy_state_range: Some([f64::NAN, 1.0]),
                    ..Default::default()
                },
                "env_options.healthy_state_range",
            ),
            (
                EnvOptions {
                    reset_noise_scale: Some(-0.1),
                    ..Default::default()
                },
                "env_options.reset_noise_scale",
            ),
            (
                EnvOptions {
                    ctrl_cost_weight: Some(-1.0),
                    ..Default::default()
                },
                "env_options.ctrl_cost_weight",
            ),
            (
                EnvOptions {
                    forward_reward_weight: Some(f64::INFINITY),
                    ..Default::default()
                },
                "env_options.forward_reward_weight",
            ),
            (
                EnvOptions {
                    xml_file: Some(PathBuf::new()),
                    ..Default::default()
                },
                "env_options.xml_file",
            ),
        ];
        for (o, field) in cases {
            let e = o.spec(Robot::Hopper).unwrap_err().to_string();
            assert!(e.contains(field) && e.contains("must"), "{e}");
        }
        let e = EnvOptions {
            main_body: Some(MainBody::Index(0)),
            ..Default::default()
        }
        .spec(Robot::Ant)
        .unwrap_err()
        .to_string();
        assert!(
            e.contains("env_options.main_body") && e.contains("world"),
            "{e}"
        );
    }
}

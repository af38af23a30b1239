//! The five locomotion robots and their Gymnasium v5 constants.
//!
//! Every number here is read from Gymnasium 1.4.0's `*_v5.py` (defaults of the constructor) and
//! its registration (`max_episode_steps=1000`).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// Ant's `main_body`: a body by index in the model or by name.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum MainBody {
    /// `model.body(index)` (Gymnasium's default: 1, the torso).
    Index(u32),
    /// `model.body(name)`.
    Name(String),
}

impl std::fmt::Display for MainBody {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MainBody::Index(i) => write!(f, "{i}"),
            MainBody::Name(n) => write!(f, "\"{n}\""),
        }
    }
}

/// One of the five MuJoCo locomotion robots of the paper's comparison.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Robot {
    /// `Hopper-v5`: one-legged hopper, obs 11, act 3.
    Hopper,
    /// `Walker2d-v5`: planar biped, obs 17, act 6.
    Walker2d,
    /// `HalfCheetah-v5`: planar cheetah, obs 17, act 6, never terminates.
    #[serde(rename = "halfcheetah")]
    HalfCheetah,
    /// `Swimmer-v5`: three-link swimmer, obs 8, act 2, never terminates.
    Swimmer,
    /// `Ant-v5`: quadruped, obs 105 (with contact forces), act 8.
    Ant,
}

/// How the reset noise of a coordinate vector is drawn (Gymnasium's `reset_model`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Noise {
    /// `init + U(-scale, scale)` per coordinate.
    Uniform(f64),
    /// `init + scale * N(0, 1)` per coordinate.
    Normal(f64),
}

/// The healthy rule that ends an episode (`terminate_when_unhealthy=True`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Health {
    /// Never terminates (HalfCheetah, Swimmer).
    Always,
    /// Hopper: `state_vector()[2:]` inside `healthy_state_range`, `qpos[1]` inside `healthy_z_range`,
    /// `qpos[2]` inside `healthy_angle_range`, strict (defaults: (-100, 100), (0.7, inf), (-0.2, 0.2)).
    Hopper,
    /// Walker2d: `qpos[1]` inside `healthy_z_range`, `qpos[2]` inside `healthy_angle_range`, strict
    /// (defaults (0.8, 2.0), (-1, 1)); finiteness is not checked.
    Walker2d,
    /// Ant: the state vector is finite and `low <= qpos[2] <= high` of `healthy_z_range` (0.2, 1.0).
    Ant,
}

/// Constants of one robot's Gymnasium v5 task.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotSpec {
    /// Gymnasium's id, e.g. `Hopper-v5`.
    pub gym_id: &'static str,
    /// The default `xml_file` of v5 (Walker2d uses `walker2d_v5.xml`).
    pub xml_file: &'static str,
    /// MuJoCo steps per environment step.
    pub frame_skip: usize,
    /// Leading qpos entries left out of the observation (`exclude_current_positions_from_observation`).
    pub obs_skip_qpos: usize,
    /// Velocities clipped to +-10 in the observation (Hopper, Walker2d).
    pub clip_qvel_in_obs: bool,
    /// Contact forces `clip(cfrc_ext[1:], -1, 1)` appended to the observation (Ant).
    pub contact_forces_in_obs: bool,
    /// `forward_reward_weight`.
    pub forward_reward_weight: f64,
    /// `ctrl_cost_weight`.
    pub ctrl_cost_weight: f64,
    /// `contact_cost_weight` (0 where the task has no contact cost).
    pub contact_cost_weight: f64,
    /// `healthy_reward` (0 where the task has none), paid only while healthy (v5).
    pub healthy_reward: f64,
    /// Termination rule.
    pub health: Health,
    /// Reset noise of qpos.
    pub qpos_noise: Noise,
    /// Reset noise of qvel.
    pub qvel_noise: Noise,
    /// The forward position is the torso body's `xpos[0]` (Ant), not `qpos[0]`.
    pub forward_from_body_xpos: bool,
    /// TimeLimit of the registration.
    pub max_episode_steps: usize,
    /// `terminate_when_unhealthy` (a robot that never terminates: true, and always healthy).
    pub terminate_when_unhealthy: bool,
    /// Hopper's `healthy_state_range`: every `state_vector()[2:]` entry strictly inside.
    pub healthy_state_range: (f64, f64),
    /// `healthy_z_range` (Hopper, Walker2d: strict; Ant: inclusive, as Gymnasium compares).
    pub healthy_z_range: (f64, f64),
    /// `healthy_angle_range` (Hopper, Walker2d; strict).
    pub healthy_angle_range: (f64, f64),
    /// Ant's `contact_force_range`: `cfrc_ext` clipped to it.
    pub contact_force_range: (f64, f64),
    /// Ant's `main_body`, whose `xpos[0]` is the forward position.
    pub main_body: MainBody,
    /// A user's MJCF file in place of [`RobotSpec::xml_file`] (`[env_options] xml_file`).
    pub custom_xml: Option<std::path::PathBuf>,
}

impl Robot {
    /// All five, in the order of the paper's tables.
    pub const ALL: [Robot; 5] = [
        Robot::Hopper,
        Robot::Walker2d,
        Robot::HalfCheetah,
        Robot::Swimmer,
        Robot::Ant,
    ];

    /// The lower-case name used in configs and on the command line.
    pub const fn name(self) -> &'static str {
        match self {
            Robot::Hopper => "hopper",
            Robot::Walker2d => "walker2d",
            Robot::HalfCheetah => "halfcheetah",
            Robot::Swimmer => "swimmer",
            Robot::Ant => "ant",
        }
    }

    /// `(obs_dim, act_dim, nq)` of the v5 task, known without loading MuJoCo (the predictor and
    /// the labeler need the sizes only); `envs::tests` checks them against the loaded models.
    pub fn dims(self) -> (usize, usize, usize) {
        match self {
            Robot::Hopper => (11, 3, 6),
            Robot::Walker2d => (17, 6, 9),
            Robot::HalfCheetah => (17, 6, 9),
            Robot::Swimmer => (8, 2, 5),
            Robot::Ant => (105, 8, 15),
        }
    }

    /// nv, the number of generalised velocities (qvel's length; Ant's free joint has one fewer
    /// than its qpos, the quaternion's), known without loading MuJoCo; `envs::tests` checks it.
    pub fn nv(self) -> usize {
        match self {
            Robot::Hopper => 6,
            Robot::Walker2d | Robot::HalfCheetah => 9,
            Robot::Swimmer => 5,
            Robot::Ant => 14,
        }
    }

    /// Gymnasium v5 constants of this robot.
    pub fn spec(self) -> RobotSpec {
        match self {
            Robot::Hopper => RobotSpec {
                gym_id: "Hopper-v5",
                xml_file: "hopper.xml",
                frame_skip: 4,
                obs_skip_qpos: 1,
                clip_qvel_in_obs: true,
                contact_forces_in_obs: false,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 1e-3,
                contact_cost_weight: 0.0,
                healthy_reward: 1.0,
                health: Health::Hopper,
                qpos_noise: Noise::Uniform(5e-3),
                qvel_noise: Noise::Uniform(5e-3),
                forward_from_body_xpos: false,
                max_episode_steps: 1000,
                terminate_when_unhealthy: true,
                healthy_state_range: (-100.0, 100.0),
                healthy_z_range: (0.7, f64::INFINITY),
                healthy_angle_range: (-0.2, 0.2),
                contact_force_range: (-1.0, 1.0),
                main_body: MainBody::Index(1),
                custom_xml: None,
            },
            Robot::Walker2d => RobotSpec {
                gym_id: "Walker2d-v5",
                xml_file: "walker2d_v5.xml",
                frame_skip: 4,
                obs_skip_qpos: 1,
                clip_qvel_in_obs: true,
                contact_forces_in_obs: false,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 1e-3,
                contact_cost_weight: 0.0,
                healthy_reward: 1.0,
                health: Health::Walker2d,
                qpos_noise: Noise::Uniform(5e-3),
                qvel_noise: Noise::Uniform(5e-3),
                forward_from_body_xpos: false,
                max_episode_steps: 1000,
                terminate_when_unhealthy: true,
                healthy_state_range: (-100.0, 100.0),
                healthy_z_range: (0.8, 2.0),
                healthy_angle_range: (-1.0, 1.0),
                contact_force_range: (-1.0, 1.0),
                main_body: MainBody::Index(1),
                custom_xml: None,
            },
            Robot::HalfCheetah => RobotSpec {
                gym_id: "HalfCheetah-v5",
                xml_file: "half_cheetah.xml",
                frame_skip: 5,
                obs_skip_qpos: 1,
                clip_qvel_in_obs: false,
                contact_forces_in_obs: false,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 0.1,
                contact_cost_weight: 0.0,
                healthy_reward: 0.0,
                health: Health::Always,
                qpos_noise: Noise::Uniform(0.1),
                qvel_noise: Noise::Normal(0.1),
                forward_from_body_xpos: false,
                max_episode_steps: 1000,
                terminate_when_unhealthy: true,
                healthy_state_range: (-100.0, 100.0),
                healthy_z_range: (f64::NEG_INFINITY, f64::INFINITY),
                healthy_angle_range: (f64::NEG_INFINITY, f64::INFINITY),
                contact_force_range: (-1.0, 1.0),
                main_body: MainBody::Index(1),
                custom_xml: None,
            },
            Robot::Swimmer => RobotSpec {
                gym_id: "Swimmer-v5",
                xml_file: "swimmer.xml",
                frame_skip: 4,
                obs_skip_qpos: 2,
                clip_qvel_in_obs: false,
                contact_forces_in_obs: false,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 1e-4,
                contact_cost_weight: 0.0,
                healthy_reward: 0.0,
                health: Health::Always,
                qpos_noise: Noise::Uniform(0.1),
                qvel_noise: Noise::Uniform(0.1),
                forward_from_body_xpos: false,
                max_episode_steps: 1000,
                terminate_when_unhealthy: true,
                healthy_state_range: (-100.0, 100.0),
                healthy_z_range: (f64::NEG_INFINITY, f64::INFINITY),
                healthy_angle_range: (f64::NEG_INFINITY, f64::INFINITY),
                contact_force_range: (-1.0, 1.0),
                main_body: MainBody::Index(1),
                custom_xml: None,
            },
            Robot::Ant => RobotSpec {
                gym_id: "Ant-v5",
                xml_file: "ant.xml",
                frame_skip: 5,
                obs_skip_qpos: 2,
                clip_qvel_in_obs: false,
                contact_forces_in_obs: true,
                forward_reward_weight: 1.0,
                ctrl_cost_weight: 0.5,
                contact_cost_weight: 5e-4,
                healthy_reward: 1.0,
                health: Health::Ant,
                qpos_noise: Noise::Uniform(0.1),
                qvel_noise: Noise::Normal(0.1),
                forward_from_body_xpos: true,
                max_episode_steps: 1000,
                terminate_when_unhealthy: true,
                healthy_state_range: (-100.0, 100.0),
                healthy_z_range: (0.2, 1.0),
                healthy_angle_range: (f64::NEG_INFINITY, f64::INFINITY),
                contact_force_range: (-1.0, 1.0),
                main_body: MainBody::Index(1),
                custom_xml: None,
            },
        }
    }
}

impl fmt::Display for Robot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A robot name that is not one of the five.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown robot '{0}': choose one of hopper, walker2d, halfcheetah, swimmer, ant")]
pub struct UnknownRobot(pub String);

impl FromStr for Robot {
    type Err = UnknownRobot;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key: String = s
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect::<String>()
            .to_ascii_lowercase();
        let key = key.strip_suffix("v5").unwrap_or(&key);
        match key {
            "hopper" => Ok(Robot::Hopper),
            "walker2d" | "walker" => Ok(Robot::Walker2d),
            "halfcheetah" | "cheetah" => Ok(Robot::HalfCheetah),
            "swimmer" => Ok(Robot::Swimmer),
            "ant" => Ok(Robot::Ant),
            _ => Err(UnknownRobot(s.to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_accept_gym_ids() {
        for robot in Robot::ALL {
            assert_eq!(robot.name().parse::<Robot>(), Ok(robot));
            assert_eq!(robot.spec().gym_id.parse::<Robot>(), Ok(robot));
        }
        assert_eq!("Half_Cheetah".parse::<Robot>(), Ok(Robot::HalfCheetah));
        let err = "humanoid".parse::<Robot>().unwrap_err();
        assert!(err.to_string().contains("choose one of"));
    }
}

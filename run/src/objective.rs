//! Objectives: what a synthetic teacher can be asked to prefer instead of the environment's
//! reward (`[labeler.teacher] objective`), for teaching behaviour no reward function of the
//! robot states (Christiano et al.'s backflip). Each is a per-step value over the MuJoCo state
//! just before (`q-`) and just after (`q+`) an environment step; a clip's objective return is
//! the sum of its steps' values, and the oracle and scaled rules and the weak teachers answer from
//! it in place of the true return.
//!
//! | objective | robots | per-step value | a clip's return |
//! |---|---|---|---|
//! | `backward` | all five | `-v_x = -(x+ - x-) / dt`, Gymnasium's `x_velocity` negated (x: `qpos[0]`; Ant: its `main_body`'s `xpos[0]`) | minus the distance covered forwards, over dt |
//! | `backflip` | hopper, walker2d, halfcheetah | `-(q+[2] - q-[2])`: the torso's rotation about the pitch axis (the `rooty` hinge, axis +y, unwrapped, so every turn counts), positive when the top of the torso moves backwards (towards -x) | the net backwards rotation in radians: 2 pi per backflip |
//! | `jump` | hopper, walker2d, halfcheetah, ant | `q+[z] - z0`: the torso's height above its standing height (`rootz` = `qpos[1]`, Ant's `qpos[2]`; `z0` the default model's `qpos0`: 1.25, 1.25, 0 (the cheetah's `rootz` is measured from its 0.7 m start), 0.75) | the summed height in metres above standing |
//!
//! The agent computes the values from its own f64 state at every step (so a step right after a
//! reset is measured from the reset pose, never across the teleport), logs each episode's sum as
//! `charts/objective_return`, and sends them with each segment (`wire::SegmentHeader::objective`,
//! payload `objective [len]`); the labeler refuses segments that carry another objective than its
//! teacher's.

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::robot::Robot;

/// A named objective a synthetic teacher answers from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Objective {
    /// Run backwards: minus the forward velocity.
    Backward,
    /// Turn backwards about the pitch axis (a backflip is a return of 2 pi).
    Backflip,
    /// Keep the torso high: its height above the standing height.
    Jump,
}

impl Objective {
    /// Every objective.
    pub const ALL: [Objective; 3] = [Objective::Backward, Objective::Backflip, Objective::Jump];

    /// The name in the config, the label records and the logs.
    pub const fn name(self) -> &'static str {
        match self {
            Objective::Backward => "backward",
            Objective::Backflip => "backflip",
            Objective::Jump => "jump",
        }
    }

    /// The id on the wire (0 is "no objective").
    pub const fn id(self) -> u32 {
        match self {
            Objective::Backward => 1,
            Objective::Backflip => 2,
            Objective::Jump => 3,
        }
    }

    /// The objective of a wire id (None for 0 or an unknown id).
    pub fn from_id(id: u32) -> Option<Objective> {
        Self::ALL.into_iter().find(|o| o.id() == id)
    }

    /// The robots the objective is defined for.
    pub fn robots(self) -> &'static [Robot] {
        match self {
            Objective::Backward => &Robot::ALL,
            Objective::Backflip => &[Robot::Hopper, Robot::Walker2d, Robot::HalfCheetah],
            Objective::Jump => &[
                Robot::Hopper,
                Robot::Walker2d,
                Robot::HalfCheetah,
                Robot::Ant,
            ],
        }
    }

    /// Whether `robot` has what the objective measures; the error says what to change.
    pub fn check_robot(self, robot: Robot) -> Result<(), String> {
        if self.robots().contains(&robot) {
            return Ok(());
        }
        let why = match self {
            Objective::Backflip => {
                "it has no pitch hinge (Swimmer turns in the plane; Ant's free joint has no unwrapped pitch)"
            }
            _ => "it has no torso height (Swimmer swims in the plane)",
        };
        let names: Vec<&str> = self.robots().iter().map(|r| r.name()).collect();
        Err(format!(
            "objective {} is not defined for {robot}: {why}; use it with {}",
            self.name(),
            names.join(", ")
        ))
    }

    /// One step's value: `before` / `after` are qpos just before and after the step,
    /// `x_velocity` the step's forward velocity as the environment measured it (module docs).
    pub fn step_value(self, robot: Robot, before: &[f64], after: &[f64], x_velocity: f64) -> f64 {
        match self {
            Objective::Backward => -x_velocity,
            Objective::Backflip => -(after[PITCH] - before[PITCH]),
            Objective::Jump => {
                let (z, z0) = standing(robot);
                after[z] - z0
            }
        }
    }
}

/// qpos index of the `rooty` hinge of the planar robots.
const PITCH: usize = 2;

/// (qpos index of the torso height, its value in the default model's `qpos0`).
fn standing(robot: Robot) -> (usize, f64) {
    match robot {
        Robot::Hopper | Robot::Walker2d => (1, 1.25),
        Robot::HalfCheetah => (1, 0.0),
        Robot::Ant => (2, 0.75),
        // `check_robot` refuses jump for Swimmer; its y is no height.
        Robot::Swimmer => (1, 0.0),
    }
}

impl fmt::Display for Objective {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formulas() {
        let before = [0.0, 1.25, 0.3, 0.0, 0.0, 0.0];
        let after = [0.1, 1.5, 0.1, 0.0, 0.0, 0.0];
        let o = |x: Objective| x.step_value(Robot::Hopper, &before, &after, 12.5);
        assert_eq!(o(Objective::Backward), -12.5);
        assert!((o(Objective::Backflip) - 0.2).abs() < 1e-15);
        assert!((o(Objective::Jump) - 0.25).abs() < 1e-15);
        // A full backwards turn over many steps sums to 2 pi, whatever the wrap of the angle.
        let steps = 40;
        let angle = |t: usize| 0.3 - std::f64::consts::TAU * t as f64 / steps as f64;
        let total: f64 = (0..steps)
            .map(|t| {
                let b = [0.0, 1.25, angle(t)];
                let a = [0.0, 1.25, angle(t + 1)];
                Objective::Backflip.step_value(Robot::Walker2d, &b, &a, 0.0)
            })
            .sum();
        assert!((total - std::f64::consts::TAU).abs() < 1e-12, "{total}");
        let ant_after = [0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0];
        assert_eq!(
            Objective::Jump.step_value(Robot::Ant, &ant_after, &ant_after, 0.0),
            0.25
        );
    }

    #[test]
    fn ids_and_robots() {
        for o in Objective::ALL {
            assert_eq!(Objective::from_id(o.id()), Some(o));
            assert!(o.check_robot(Robot::Hopper).is_ok());
        }
        assert_eq!(Objective::from_id(0), None);
        let e = Objective::Backflip.check_robot(Robot::Ant).unwrap_err();
        assert!(
            e.contains("backflip") && e.contains("hopper, walker2d, halfcheetah"),
            "{e}"
        );
        assert!(Objective::Jump.check_robot(Robot::Swimmer).is_err());
        assert!(Objective::Backward.check_robot(Robot::Swimmer).is_ok());
    }
}

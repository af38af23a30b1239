//! Gymnasium-v5-exact MuJoCo locomotion environments on mujoco-rs.
//!
//! # Layout
//! - [`robot`]: the five robots and their v5 constants ([`Robot`], [`RobotSpec`]).
//! - this module: [`Env`], one robot's simulation with Gymnasium's step, reward terms,
//!   termination, reset noise and 1000-step truncation.
//!
//! The calls to MuJoCo are Gymnasium's, in Gymnasium's order (`MujocoEnv.do_simulation`:
//! `ctrl = action`, `mj_step` x frame_skip, `mj_rnePostConstraint`; `reset`: `mj_resetData`,
//! noise, `mj_forward`), so that the same qpos/qvel and actions give the same floats.

pub use rlhps_run::robot;

use std::path::{Path, PathBuf};
use std::sync::Arc;

use mujoco_rs::prelude::{MjData, MjModel, MjtState};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

pub use rlhps_run::env_options::EnvOptions;
pub use robot::{Health, MainBody, Noise, Robot, RobotSpec, UnknownRobot};

/// Where the MJCF models are looked for when `RLHPS_MODELS_DIR` is not set: the `.deps` folder
/// that `deploy/rlhps setup` fills, as seen by the build.
const BUILD_DEPS_DIR: Option<&str> = option_env!("RLHPS_DEPS_DIR");

/// `mjSTATE_INTEGRATION`: every part of mjData that the next `mj_step` reads.
const INTEGRATION_STATE: u32 = MjtState::mjSTATE_INTEGRATION as u32;

/// An error of the environment layer.
#[derive(Debug, thiserror::Error)]
pub enum EnvError {
    /// The MJCF file is not where setup puts it.
    #[error(
        "MuJoCo model {path} not found: run `deploy/rlhps setup` (or set RLHPS_MODELS_DIR to a folder with Gymnasium 1.4.0's MJCF files)"
    )]
    ModelMissing {
        /// The path looked at.
        path: PathBuf,
    },
    /// MuJoCo refused to compile the MJCF file.
    #[error("MuJoCo could not load {path}: {message}")]
    ModelLoad {
        /// The file.
        path: PathBuf,
        /// MuJoCo's message.
        message: String,
    },
    /// The action has the wrong number of entries.
    #[error("action has {got} entries, {robot} takes {want}")]
    ActionLength {
        /// The robot.
        robot: Robot,
        /// Entries given.
        got: usize,
        /// Entries wanted (the number of actuators).
        want: usize,
    },
    /// The action holds NaN or an infinity, which MuJoCo would turn into a diverged state.
    #[error("action entry {index} is {value}, not a finite number")]
    NonFiniteAction {
        /// Position in the action.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A state given to [`Env::reset_to`] has the wrong size.
    #[error("state has qpos {got_qpos} / qvel {got_qvel} entries, {robot} has nq {nq} / nv {nv}")]
    StateShape {
        /// The robot.
        robot: Robot,
        /// qpos entries given.
        got_qpos: usize,
        /// qvel entries given.
        got_qvel: usize,
        /// The model's nq.
        nq: usize,
        /// The model's nv.
        nv: usize,
    },
    /// A saved [`EnvState`] does not belong to this robot or this MuJoCo build.
    #[error(
        "saved env state is for {saved_robot} with {got} physics values, this env is {robot} with {want}: resume with the run's own config"
    )]
    StateMismatch {
        /// This env's robot.
        robot: Robot,
        /// The state's robot.
        saved_robot: Robot,
        /// Physics values in the state.
        got: usize,
        /// Physics values this model needs.
        want: usize,
    },
    /// `[env_options]` does not fit the robot.
    #[error(transparent)]
    Options(#[from] rlhps_run::config::ConfigError),
    /// A user's model (`[env_options] xml_file`) is not the robot's layout.
    #[error(
        "env_options.xml_file {path} is not {robot}'s layout: it has nq {nq}, {nu} actuators and {obs} observations where {robot} needs nq {want_nq}, {want_nu} and {want_obs}: give a model of the same robot (same joints, actuators and bodies)"
    )]
    Layout {
        /// The file.
        path: PathBuf,
        /// The robot.
        robot: Robot,
        /// The model's nq.
        nq: usize,
        /// The model's actuators.
        nu: usize,
        /// Its observation size under the options.
        obs: usize,
        /// The robot's nq.
        want_nq: usize,
        /// The robot's actuators.
        want_nu: usize,
        /// The robot's observation size under the options.
        want_obs: usize,
    },
    /// Ant's `main_body` is not a body of the model.
    #[error(
        "env_options.main_body = {body} is not a body of {path} (it has {nbody} bodies, 0 the world): give a body's index or name, e.g. 1 or \"torso\""
    )]
    MainBody {
        /// The option.
        body: MainBody,
        /// The model file.
        path: PathBuf,
        /// Bodies in the model.
        nbody: usize,
    },
    /// The observation buffer has the wrong size.
    #[error("observation buffer has {got} entries, {robot} observes {want}")]
    ObsLength {
        /// The robot.
        robot: Robot,
        /// Entries given.
        got: usize,
        /// Entries wanted.
        want: usize,
    },
}

/// Gymnasium's per-step `info` reward terms. `reward = forward + ctrl + survive + contact`
/// (ctrl and contact are the negated costs, as in `info["reward_ctrl"]`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RewardTerms {
    /// `reward_forward` = forward_reward_weight * x_velocity.
    pub forward: f64,
    /// `reward_ctrl` = -ctrl_cost_weight * sum(action^2).
    pub ctrl: f64,
    /// `reward_survive` = healthy_reward while healthy (0 for HalfCheetah and Swimmer).
    pub survive: f64,
    /// `reward_contact` = -contact_cost (Ant only; 0 elsewhere).
    pub contact: f64,
}

/// What one [`Env::step`] returns besides the observation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The true reward of the task.
    pub reward: f64,
    /// Its terms.
    pub terms: RewardTerms,
    /// The robot became unhealthy.
    pub terminated: bool,
    /// The 1000-step time limit was reached.
    pub truncated: bool,
    /// Forward velocity `(x_after - x_before) / dt`.
    pub x_velocity: f64,
}

/// One robot's simulation, Gymnasium v5 `make(id, **kwargs)` equivalent (TimeLimit included).
pub struct Env {
    robot: Robot,
    spec: RobotSpec,
    /// Body whose `xpos[0]` is the forward position (Ant's `main_body`).
    main_body: usize,
    /// `mj_rnePostConstraint` after the step: its `cfrc_ext` feeds Ant's observation or cost.
    rne: bool,
    data: MjData<Arc<MjModel>>,
    init_qpos: Vec<f64>,
    init_qvel: Vec<f64>,
    nq: usize,
    nv: usize,
    nu: usize,
    nbody: usize,
    obs_dim: usize,
    dt: f64,
    action_low: Vec<f64>,
    action_high: Vec<f64>,
    elapsed_steps: usize,
    /// Forward position at the end of the last reset or step (`x_before` of the next step).
    last_x: f64,
    rng: ChaCha8Rng,
}

/// Everything needed to continue an episode exactly where it was (for checkpoints): MuJoCo's
/// full integration state (`mjSTATE_INTEGRATION`: time, qpos, qvel, act, ctrl, warm start...),
/// the step counter, the forward position the next step starts from, and the noise generator.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EnvState {
    /// The robot the state belongs to.
    pub robot: Robot,
    /// `mj_getState(mjSTATE_INTEGRATION)`.
    pub physics: Vec<f64>,
    /// Steps since the last reset.
    pub elapsed_steps: usize,
    /// Forward position the next step's velocity is measured from.
    pub last_x: f64,
    /// Reset-noise generator: seed.
    pub rng_seed: [u8; 32],
    /// Reset-noise generator: stream.
    pub rng_stream: u64,
    /// Reset-noise generator: word position.
    pub rng_word_pos: u128,
}

/// The folder holding the MJCF files: `RLHPS_MODELS_DIR`, else the build's `.deps/mujoco/models`.
pub fn models_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("RLHPS_MODELS_DIR") {
        return PathBuf::from(dir);
    }
    match BUILD_DEPS_DIR {
        Some(deps) => Path::new(deps).join("mujoco").join("models"),
        None => PathBuf::from(".deps/mujoco/models"),
    }
}

/// The MJCF file of `spec`: the user's own (`[env_options] xml_file`), else Gymnasium's from
/// [`models_dir`].
pub fn model_path(spec: &RobotSpec) -> PathBuf {
    match &spec.custom_xml {
        Some(p) => p.clone(),
        None => models_dir().join(spec.xml_file),
    }
}

/// Loads `robot`'s MJCF model from [`models_dir`].
pub fn load_model(robot: Robot) -> Result<MjModel, EnvError> {
    load_spec_model(&robot.spec())
}

/// Loads the MJCF model of `spec` ([`model_path`]).
pub fn load_spec_model(spec: &RobotSpec) -> Result<MjModel, EnvError> {
    let path = model_path(spec);
    if !path.is_file() {
        if spec.custom_xml.is_some() {
            return Err(EnvError::ModelLoad {
                path,
                message: "no such file (env_options.xml_file: give the path of an MJCF file of the robot)".into(),
            });
        }
        return Err(EnvError::ModelMissing { path });
    }
    crate::mujoco_log::route_warnings();
    MjModel::from_xml(&path).map_err(|e| EnvError::ModelLoad {
        path: path.clone(),
        message: e.to_string(),
    })
}

impl Env {
    /// A new environment for `robot`, its reset noise drawn from a generator seeded with `seed`.
    /// Call [`Env::reset`] before the first step, as with Gymnasium.
    pub fn new(robot: Robot, seed: u64) -> Result<Self, EnvError> {
        Self::with_model(robot, Arc::new(load_model(robot)?), seed)
    }

    /// `gymnasium.make("<Robot>-v5", **options)`: the robot with `[env_options]` over its
    /// defaults, a user's model checked for the robot's layout.
    pub fn with_options(robot: Robot, options: &EnvOptions, seed: u64) -> Result<Self, EnvError> {
        let spec = options.spec(robot)?;
        let model = Arc::new(load_spec_model(&spec)?);
        let env = Self::with_spec_model(robot, spec, model, seed)?;
        let (want_obs, want_nu, want_nq) = options.dims(robot);
        if (env.obs_dim, env.nu, env.nq) != (want_obs, want_nu, want_nq) {
            return Err(EnvError::Layout {
                path: model_path(&env.spec),
                robot,
                nq: env.nq,
                nu: env.nu,
                obs: env.obs_dim,
                want_nq,
                want_nu,
                want_obs,
            });
        }
        Ok(env)
    }

    /// Like [`Env::new`] on an already loaded model (several envs can share one).
    pub fn with_model(robot: Robot, model: Arc<MjModel>, seed: u64) -> Result<Self, EnvError> {
        Self::with_spec_model(robot, robot.spec(), model, seed)
    }

    /// The robot with the constants `spec` on an already loaded model (of `spec`'s file).
    pub fn with_spec_model(
        robot: Robot,
        spec: RobotSpec,
        model: Arc<MjModel>,
        seed: u64,
    ) -> Result<Self, EnvError> {
        let ffi = model.ffi();
        let (nq, nv, nu, nbody) = (
            ffi.nq as usize,
            ffi.nv as usize,
            ffi.nu as usize,
            ffi.nbody as usize,
        );
        let dt = ffi.opt.timestep * spec.frame_skip as f64;
        let init_qpos = model.qpos0().to_vec();
        let ctrlrange = model.actuator_ctrlrange();
        let action_low = ctrlrange.iter().map(|r| r[0]).collect();
        let action_high = ctrlrange.iter().map(|r| r[1]).collect();
        let obs_dim = nq - spec.obs_skip_qpos
            + nv
            + if spec.contact_forces_in_obs {
                (nbody - 1) * 6
            } else {
                0
            };
        let main_body = match &spec.main_body {
            MainBody::Index(i) => Some(*i as usize).filter(|&i| i < nbody),
            MainBody::Name(n) => {
                model.name_to_id(mujoco_rs::wrappers::mj_model::MjtObjBase::mjOBJ_BODY, n)
            }
        };
        let Some(main_body) = main_body.filter(|&b| b > 0) else {
            return Err(EnvError::MainBody {
                body: spec.main_body.clone(),
                path: model_path(&spec),
                nbody,
            });
        };
        // Gymnasium calls mj_rnePostConstraint after every step; its outputs (cacc, cfrc_int,
        // cfrc_ext) feed no later physics, and only Ant reads them (observation and contact
        // cost), so the others skip it and get the same floats.
        let rne = spec.health == Health::Ant;
        let data = MjData::new(model);
        Ok(Self {
            robot,
            main_body,
            rne,
            spec,
            data,
            init_qpos,
            init_qvel: vec![0.0; nv],
            nq,
            nv,
            nu,
            nbody,
            obs_dim,
            dt,
            action_low,
            action_high,
            elapsed_steps: 0,
            last_x: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
        })
    }

    /// The robot.
    pub fn robot(&self) -> Robot {
        self.robot
    }

    /// The v5 constants in force.
    pub fn spec(&self) -> &RobotSpec {
        &self.spec
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// Action length (number of actuators).
    pub fn act_dim(&self) -> usize {
        self.nu
    }

    /// Lower bounds of the action box (`actuator_ctrlrange[:, 0]`).
    pub fn action_low(&self) -> &[f64] {
        &self.action_low
    }

    /// Upper bounds of the action box.
    pub fn action_high(&self) -> &[f64] {
        &self.action_high
    }

    /// Seconds per environment step (`timestep * frame_skip`).
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Generalised positions now, for rendering clips.
    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    /// How many first qpos entries the observation (`qpos[skip..]`, qvel, Ant's forces) leaves out.
    pub fn obs_skip_qpos(&self) -> usize {
        self.spec.obs_skip_qpos
    }

    /// Generalised velocities now.
    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// The state reset noise is added to (`init_qpos` of Gymnasium: the model's `qpos0`).
    pub fn init_qpos(&self) -> &[f64] {
        &self.init_qpos
    }

    /// Steps taken since the last reset.
    pub fn elapsed_steps(&self) -> usize {
        self.elapsed_steps
    }

    /// Reseeds the reset-noise generator (Gymnasium's `reset(seed=...)`).
    pub fn seed(&mut self, seed: u64) {
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    /// Starts an episode from the initial state plus the robot's reset noise; writes the first
    /// observation into `obs`.
    pub fn reset(&mut self, obs: &mut [f64]) -> Result<(), EnvError> {
        let qpos: Vec<f64> = sample_noise(&mut self.rng, &self.init_qpos, self.spec.qpos_noise);
        let qvel: Vec<f64> = sample_noise(&mut self.rng, &self.init_qvel, self.spec.qvel_noise);
        self.reset_to(&qpos, &qvel, obs)
    }

    /// Starts an episode from the given state (Gymnasium's `reset` followed by `set_state`).
    pub fn reset_to(
        &mut self,
        qpos: &[f64],
        qvel: &[f64],
        obs: &mut [f64],
    ) -> Result<(), EnvError> {
        if qpos.len() != self.nq || qvel.len() != self.nv {
            return Err(EnvError::StateShape {
                robot: self.robot,
                got_qpos: qpos.len(),
                got_qvel: qvel.len(),
                nq: self.nq,
                nv: self.nv,
            });
        }
        self.check_obs_len(obs)?;
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
        self.elapsed_steps = 0;
        self.last_x = self.forward_position();
        self.write_obs(obs);
        Ok(())
    }

    /// The state to continue this episode from later ([`Env::restore`]).
    pub fn save_state(&self) -> EnvState {
        EnvState {
            robot: self.robot,
            physics: self.data.state(INTEGRATION_STATE).to_vec(),
            elapsed_steps: self.elapsed_steps,
            last_x: self.last_x,
            rng_seed: self.rng.get_seed(),
            rng_stream: self.rng.get_stream(),
            rng_word_pos: self.rng.get_word_pos(),
        }
    }

    /// Continues from a saved state: the next steps are the ones the saved env would have taken.
    /// Writes the current observation into `obs`.
    pub fn restore(&mut self, state: &EnvState, obs: &mut [f64]) -> Result<(), EnvError> {
        let want = self.data.model().state_size(INTEGRATION_STATE);
        if state.robot != self.robot || state.physics.len() != want {
            return Err(EnvError::StateMismatch {
                robot: self.robot,
                saved_robot: state.robot,
                got: state.physics.len(),
                want,
            });
        }
        self.check_obs_len(obs)?;
        self.data.reset();
        self.data
            .set_state(&state.physics, INTEGRATION_STATE)
            .map_err(|_| EnvError::StateMismatch {
                robot: self.robot,
                saved_robot: state.robot,
                got: state.physics.len(),
                want,
            })?;
        self.data.forward();
        if self.rne {
            self.data.rne_post_constraint();
        }
        self.elapsed_steps = state.elapsed_steps;
        self.last_x = state.last_x;
        let mut rng = ChaCha8Rng::from_seed(state.rng_seed);
        rng.set_stream(state.rng_stream);
        rng.set_word_pos(state.rng_word_pos);
        self.rng = rng;
        self.write_obs(obs);
        Ok(())
    }

    /// One environment step: `frame_skip` MuJoCo steps with `ctrl = action` (MuJoCo clamps it to
    /// the control range; the control cost is taken on the action as given, as in Gymnasium).
    pub fn step(&mut self, action: &[f64], obs: &mut [f64]) -> Result<Step, EnvError> {
        if action.len() != self.nu {
            return Err(EnvError::ActionLength {
                robot: self.robot,
                got: action.len(),
                want: self.nu,
            });
        }
        if let Some((index, &value)) = action.iter().enumerate().find(|(_, a)| !a.is_finite()) {
            return Err(EnvError::NonFiniteAction { index, value });
        }
        self.check_obs_len(obs)?;

        let x_before = self.last_x;
        self.data.ctrl_mut().copy_from_slice(action);
        for _ in 0..self.spec.frame_skip {
            self.data.step();
        }
        if self.rne {
            self.data.rne_post_constraint();
        }
        let x_after = self.forward_position();
        self.last_x = x_after;
        let x_velocity = (x_after - x_before) / self.dt;

        self.write_obs(obs);
        let healthy = self.is_healthy();
        let spec = &self.spec;
        let ctrl_cost = spec.ctrl_cost_weight * action.iter().map(|a| a * a).sum::<f64>();
        let contact_cost = if spec.health == Health::Ant {
            spec.contact_cost_weight * self.contact_force_sq_sum()
        } else {
            0.0
        };
        let terms = RewardTerms {
            forward: spec.forward_reward_weight * x_velocity,
            ctrl: -ctrl_cost,
            survive: if healthy { spec.healthy_reward } else { 0.0 },
            contact: -contact_cost,
        };
        // Gymnasium's `_get_rew`: `rewards - costs` with `rewards = forward + healthy` and
        // `costs = ctrl_cost + contact_cost`, grouped the same way so the floats agree.
        let reward = match spec.health {
            Health::Always => terms.forward - ctrl_cost,
            Health::Hopper | Health::Walker2d => (terms.forward + terms.survive) - ctrl_cost,
            Health::Ant => (terms.forward + terms.survive) - (ctrl_cost + contact_cost),
        };
        self.elapsed_steps += 1;
        Ok(Step {
            reward,
            terms,
            terminated: !healthy && spec.terminate_when_unhealthy,
            truncated: self.elapsed_steps >= spec.max_episode_steps,
            x_velocity,
        })
    }

    fn check_obs_len(&self, obs: &[f64]) -> Result<(), EnvError> {
        if obs.len() != self.obs_dim {
            return Err(EnvError::ObsLength {
                robot: self.robot,
                got: obs.len(),
                want: self.obs_dim,
            });
        }
        Ok(())
    }

    fn forward_position(&self) -> f64 {
        if self.spec.forward_from_body_xpos {
            // Ant-v5: `data.body(main_body).xpos[0]` (default 1, the torso).
            self.data.xpos()[self.main_body][0]
        } else {
            self.data.qpos()[0]
        }
    }

    fn write_obs(&self, obs: &mut [f64]) {
        let qpos = &self.data.qpos()[self.spec.obs_skip_qpos..];
        let qvel = self.data.qvel();
        let (pos_part, rest) = obs.split_at_mut(qpos.len());
        pos_part.copy_from_slice(qpos);
        let (vel_part, force_part) = rest.split_at_mut(qvel.len());
        if self.spec.clip_qvel_in_obs {
            for (o, v) in vel_part.iter_mut().zip(qvel) {
                *o = v.clamp(-10.0, 10.0);
            }
        } else {
            vel_part.copy_from_slice(qvel);
        }
        if self.spec.contact_forces_in_obs {
            let (lo, hi) = self.spec.contact_force_range;
            let forces = &self.data.cfrc_ext()[1..];
            for (o, f) in force_part.iter_mut().zip(forces.iter().flatten()) {
                *o = f.clamp(lo, hi);
            }
        }
    }

    fn contact_force_sq_sum(&self) -> f64 {
        // Ant-v5 `contact_forces = clip(cfrc_ext, *contact_force_range)` over all bodies, world
        // included.
        let (lo, hi) = self.spec.contact_force_range;
        let mut sum = 0.0;
        for f in self.data.cfrc_ext()[..self.nbody].iter().flatten() {
            let c = f.clamp(lo, hi);
            sum += c * c;
        }
        sum
    }

    fn is_healthy(&self) -> bool {
        let qpos = self.data.qpos();
        let qvel = self.data.qvel();
        let s = &self.spec;
        let (z_lo, z_hi) = s.healthy_z_range;
        let (a_lo, a_hi) = s.healthy_angle_range;
        match s.health {
            Health::Always => true,
            Health::Hopper => {
                let (s_lo, s_hi) = s.healthy_state_range;
                let state_ok = qpos[2..].iter().chain(qvel).all(|&x| s_lo < x && x < s_hi);
                let (z, angle) = (qpos[1], qpos[2]);
                state_ok && z_lo < z && z < z_hi && a_lo < angle && angle < a_hi
            }
            Health::Walker2d => {
                let (z, angle) = (qpos[1], qpos[2]);
                z_lo < z && z < z_hi && a_lo < angle && angle < a_hi
            }
            Health::Ant => {
                let finite = qpos.iter().chain(qvel).all(|x| x.is_finite());
                finite && z_lo <= qpos[2] && qpos[2] <= z_hi
            }
        }
    }
}

fn sample_noise(rng: &mut ChaCha8Rng, init: &[f64], noise: Noise) -> Vec<f64> {
    init.iter()
        .map(|&x| match noise {
            // numpy's uniform(-0, 0) is 0 (rand refuses the empty range).
            Noise::Uniform(0.0) => x + 0.0,
            Noise::Uniform(scale) => x + rng.random_range(-scale..scale),
            Noise::Normal(scale) => x + scale * rng.sample::<f64, _>(StandardNormal),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env(robot: Robot) -> Env {
        Env::new(robot, 7).expect("run deploy/rlhps setup first")
    }

    #[test]
    fn dimensions_match_gymnasium_v5() {
        let want = [
            (Robot::Hopper, 11, 3, 0.008),
            (Robot::Walker2d, 17, 6, 0.008),
            (Robot::HalfCheetah, 17, 6, 0.05),
            (Robot::Swimmer, 8, 2, 0.04),
            (Robot::Ant, 105, 8, 0.05),
        ];
        for (robot, obs, act, dt) in want {
            let e = env(robot);
            assert_eq!((e.obs_dim(), e.act_dim()), (obs, act), "{robot}");
            let sizes = ((obs, act, e.qpos().len()), e.qvel().len());
            assert_eq!((robot.dims(), robot.nv()), sizes, "{robot} table");
            assert!((e.dt() - dt).abs() < 1e-12, "{robot} dt {}", e.dt());
            assert!(e.action_low().iter().all(|&l| l == -1.0));
            assert!(e.action_high().iter().all(|&h| h == 1.0));
        }
    }

    #[test]
    fn bad_actions_are_errors_not_crashes() {
        let mut e = env(Robot::Hopper);
        let mut obs = vec![0.0; e.obs_dim()];
        e.reset(&mut obs).unwrap();
        let err = e.step(&[0.0, f64::NAN, 0.0], &mut obs).unwrap_err();
        assert!(
            matches!(err, EnvError::NonFiniteAction { index: 1, .. }),
            "{err}"
        );
        let err = e.step(&[0.0; 2], &mut obs).unwrap_err();
        assert!(
            matches!(
                err,
                EnvError::ActionLength {
                    got: 2,
                    want: 3,
                    ..
                }
            ),
            "{err}"
        );
        let err = e.step(&[f64::INFINITY; 3], &mut obs).unwrap_err();
        assert!(matches!(err, EnvError::NonFiniteAction { index: 0, .. }));
        // The env is untouched by the rejected calls and still steps.
        let s = e.step(&[0.1, -0.1, 0.0], &mut obs).unwrap();
        assert!(s.reward.is_finite());
        assert_eq!(e.elapsed_steps(), 1);
    }

    #[test]
    fn same_seed_same_episode() {
        let run = |seed| {
            let mut e = Env::new(Robot::Walker2d, seed).unwrap();
            let mut obs = vec![0.0; e.obs_dim()];
            e.reset(&mut obs).unwrap();
            let mut out = obs.clone();
            for t in 0..50 {
                let a: Vec<f64> = (0..e.act_dim())
                    .map(|i| ((t * 7 + i) as f64).sin())
                    .collect();
                let s = e.step(&a, &mut obs).unwrap();
                out.push(s.reward);
                out.extend_from_slice(&obs);
            }
            out
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
    }

    #[test]
    fn restored_state_continues_identically() {
        for robot in [Robot::Hopper, Robot::Ant] {
            let act = |t: usize, n: usize| -> Vec<f64> {
                (0..n).map(|i| ((t * 3 + i) as f64 * 0.7).sin()).collect()
            };
            let mut a = env(robot);
            let mut obs = vec![0.0; a.obs_dim()];
            a.reset(&mut obs).unwrap();
            for t in 0..15 {
                a.step(&act(t, a.act_dim()), &mut obs).unwrap();
            }
            let saved = a.save_state();
            let mut b = Env::new(robot, 99).unwrap();
            let mut obs_b = vec![0.0; b.obs_dim()];
            b.restore(&saved, &mut obs_b).unwrap();
            assert_eq!(obs, obs_b, "{robot} observation after restore");
            for t in 15..40 {
                let sa = a.step(&act(t, a.act_dim()), &mut obs).unwrap();
                let sb = b.step(&act(t, b.act_dim()), &mut obs_b).unwrap();
                assert_eq!((sa, &obs), (sb, &obs_b), "{robot} step {t}");
                if sa.terminated {
                    a.reset(&mut obs).unwrap();
                    b.reset(&mut obs_b).unwrap();
                    assert_eq!(obs, obs_b, "{robot} reset noise after restore");
                }
            }
        }
        let mut other = env(Robot::Walker2d);
        let mut obs = vec![0.0; other.obs_dim()];
        let err = other
            .restore(&env(Robot::Hopper).save_state(), &mut obs)
            .unwrap_err();
        assert!(matches!(err, EnvError::StateMismatch { .. }), "{err}");
    }

    #[test]
    fn time_limit_truncates_at_1000_steps() {
        let mut e = env(Robot::Swimmer);
        let mut obs = vec![0.0; e.obs_dim()];
        e.reset(&mut obs).unwrap();
        for t in 1..=1000 {
            let s = e.step(&[0.5, -0.5], &mut obs).unwrap();
            assert!(!s.terminated);
            assert_eq!(s.truncated, t == 1000, "step {t}");
        }
    }

    #[test]
    fn missing_model_names_the_fix() {
        let err = EnvError::ModelMissing {
            path: PathBuf::from("/nowhere/hopper.xml"),
        };
        assert!(err.to_string().contains("deploy/rlhps setup"));
    }
}

//! `shared::envs` against Gymnasium 1.4.0's v5 environments, run through the setup's virtualenv.
//!
//! Trajectories: the same initial qpos/qvel and the same random actions (a third of the episodes
//! with actions up to 1.5x outside the [-1, 1] box) for at least 2,000 steps per robot over
//! several episodes; terminated and truncated must agree at every step and observations,
//! rewards and reward terms to the differences measured ([`tolerance`]): the same floats for
//! Hopper, Walker2d, HalfCheetah and Swimmer, Ant's control cost and reward within a few ulps.
//! Reset noise: 2,000 resets on each side, compared per coordinate with a two-sample
//! Kolmogorov-Smirnov test and against the distribution's bounds and moments.
//!
//! Robot options (`[env_options]`, issue 19): the same checks on non-default constructor
//! arguments against `gymnasium.make("<Robot>-v5", **kwargs)`, a few settings per robot that
//! exercise every option at least once ([`option_cases`]), a user's own MJCF file included (a
//! copy of the robot's with other physics, written to a temporary folder).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::PathBuf;

use rlhps_shared::envs::{Env, EnvOptions, MainBody, Noise, Robot};
use rlhps_tests::oracle;
use serde_json::{Value, json};

/// The reward terms, in the order of `OurStep::terms`.
const TERMS: [&str; 4] = ["forward", "ctrl", "survive", "contact"];

/// How far a robot's floats may be from Gymnasium's.
struct Tolerance {
    /// Observations, in ulps of the larger magnitude.
    obs_ulps: f64,
    /// Each reward term ([`TERMS`]), in ulps of the larger magnitude.
    terms_ulps: [f64; 4],
    /// The reward, in units of `f64::EPSILON * sum |terms|` (the rounding of a sum of the
    /// terms; a cancelling sum has a small reward and large ulps): 0 means equal.
    reward_eps: f64,
}

/// The tolerances, at what was measured (`cargo test --release -p rlhps-tests --test
/// conformance -- --nocapture`, dev-2c, 2026-12-15, MuJoCo 3.17.0, Gymnasium 1.4.0, the
/// trajectories of `run_ours` at seed 11):
///
/// - Hopper, Walker2d, HalfCheetah, Swimmer: every observation, reward and term equal (0).
/// - Ant: observations, forward and survive terms equal; the control cost within 2 ulps (max
///   |diff| 8.9e-16, at -3.739), the contact cost within 2 ulps (max |diff| 1.7e-18); the reward
///   within 1.02 eps * sum |terms| (max |diff| 8.9e-16; 256 ulps of a cancelling reward of
///   7.5e-4). Allowed: twice each. The cause: Gymnasium's costs are `np.sum` of squares, which
///   numpy adds in its 8-way unrolled pairwise order, `shared::envs` in sequence (on 10,000
///   uniform 8-vectors, Ant's action size, the two orders give different doubles 41 % of the
///   time; numpy's order replayed gives none).
fn tolerance(robot: Robot) -> Tolerance {
    match robot {
        Robot::Ant => Tolerance {
            obs_ulps: 0.0,
            terms_ulps: [0.0, 4.0, 0.0, 4.0],
            reward_eps: 2.0,
        },
        _ => Tolerance {
            obs_ulps: 0.0,
            terms_ulps: [0.0; 4],
            reward_eps: 0.0,
        },
    }
}
const MIN_STEPS: usize = 2000;

struct OurStep {
    obs: Vec<f64>,
    reward: f64,
    terms: [f64; 4],
    terminated: bool,
    truncated: bool,
}

struct Episode {
    qpos: Vec<f64>,
    qvel: Vec<f64>,
    obs0: Vec<f64>,
    actions: Vec<Vec<f64>>,
    steps: Vec<OurStep>,
}

fn run_ours(robot: Robot, options: &EnvOptions, seed: u64) -> Vec<Episode> {
    let mut env = Env::with_options(robot, options, seed).expect("run deploy/rlhps setup");
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5eed);
    let mut episodes = Vec::new();
    let mut total = 0;
    while total < MIN_STEPS || episodes.len() < 3 {
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset(&mut obs).unwrap();
        // Some episodes gentle (long-lived), some far outside the bounds.
        let scale = [0.3, 1.0, 1.5][episodes.len() % 3];
        let mut ep = Episode {
            qpos: env.qpos().to_vec(),
            qvel: env.qvel().to_vec(),
            obs0: obs.clone(),
            actions: Vec::new(),
            steps: Vec::new(),
        };
        loop {
            let a: Vec<f64> = (0..env.act_dim())
                .map(|_| rng.random_range(-scale..scale))
                .collect();
            let s = env.step(&a, &mut obs).unwrap();
            ep.actions.push(a);
            ep.steps.push(OurStep {
                obs: obs.clone(),
                reward: s.reward,
                terms: [
                    s.terms.forward,
                    s.terms.ctrl,
                    s.terms.survive,
                    s.terms.contact,
                ],
                terminated: s.terminated,
                truncated: s.truncated,
            });
            if s.terminated || s.truncated {
                break;
            }
        }
        total += ep.steps.len();
        episodes.push(ep);
    }
    episodes
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .expect("array")
        .iter()
        .map(|x| x.as_f64().expect("number"))
        .collect()
}

/// Distance between `a` and `b` in units in the last place of the larger magnitude (0 when
/// they are equal, +0 and -0 included).
fn ulps(a: f64, b: f64) -> f64 {
    if a == b {
        return 0.0;
    }
    let m = a.abs().max(b.abs());
    (a - b).abs() / (f64::from_bits(m.to_bits() + 1) - m)
}

/// The largest differences seen, absolute and in ulps, and where.
#[derive(Default)]
struct Worst {
    abs: f64,
    abs_at: String,
    ulps: f64,
    ulps_at: String,
}

impl Worst {
    fn see(&mut self, ours: &[f64], theirs: &[f64], at: impl Fn() -> String) {
        assert_eq!(ours.len(), theirs.len(), "length differs at {}", at());
        for (k, (&a, &b)) in ours.iter().zip(theirs).enumerate() {
            let (d, u) = ((a - b).abs(), ulps(a, b));
            if d > self.abs {
                self.abs = d;
                self.abs_at = format!("{}[{k}] ({a:e} vs {b:e})", at());
            }
            if u > self.ulps {
                self.ulps = u;
                self.ulps_at = format!("{}[{k}] ({a:e} vs {b:e})", at());
            }
        }
    }
}

fn check_trajectories(robot: Robot) {
    check_trajectories_with(robot, &EnvOptions::default(), &robot.to_string());
}

/// A JSON number, or "inf" / "-inf" (the oracle turns them back into floats).
fn num(x: f64) -> Value {
    if x.is_infinite() {
        json!(if x > 0.0 { "inf" } else { "-inf" })
    } else {
        json!(x)
    }
}

/// The `gymnasium.make` keyword arguments of `o`.
fn kwargs(o: &EnvOptions) -> Value {
    let mut k = serde_json::Map::new();
    let range = |r: [f64; 2]| json!([num(r[0]), num(r[1])]);
    if let Some(p) = &o.xml_file {
        k.insert("xml_file".into(), json!(p.display().to_string()));
    }
    if let Some(v) = o.frame_skip {
        k.insert("frame_skip".into(), json!(v));
    }
    for (key, v) in [
        ("forward_reward_weight", o.forward_reward_weight),
        ("ctrl_cost_weight", o.ctrl_cost_weight),
        ("contact_cost_weight", o.contact_cost_weight),
        ("healthy_reward", o.healthy_reward),
        ("reset_noise_scale", o.reset_noise_scale),
    ] {
        if let Some(v) = v {
            k.insert(key.into(), num(v));
        }
    }
    for (key, v) in [
        ("healthy_state_range", o.healthy_state_range),
        ("healthy_z_range", o.healthy_z_range),
        ("healthy_angle_range", o.healthy_angle_range),
        ("contact_force_range", o.contact_force_range),
    ] {
        if let Some(v) = v {
            k.insert(key.into(), range(v));
        }
    }
    for (key, v) in [
        ("terminate_when_unhealthy", o.terminate_when_unhealthy),
        (
            "exclude_current_positions_from_observation",
            o.exclude_current_positions_from_observation,
        ),
        (
            "include_cfrc_ext_in_observation",
            o.include_cfrc_ext_in_observation,
        ),
    ] {
        if let Some(v) = v {
            k.insert(key.into(), json!(v));
        }
    }
    match &o.main_body {
        Some(MainBody::Index(i)) => {
            k.insert("main_body".into(), json!(i));
        }
        Some(MainBody::Name(n)) => {
            k.insert("main_body".into(), json!(n));
        }
        None => {}
    }
    Value::Object(k)
}

fn check_trajectories_with(robot: Robot, options: &EnvOptions, label: &str) {
    let ours = run_ours(robot, options, 11);
    let request = json!({
        "mode": "trajectories",
        "kwargs": kwargs(options),
        "env": robot.spec().gym_id,
        "episodes": ours.iter().map(|e| json!({"qpos": e.qpos, "qvel": e.qvel, "actions": e.actions})).collect::<Vec<_>>(),
    });
    let answer = oracle::ask(&request).expect("Gymnasium oracle");
    let theirs = answer["episodes"].as_array().expect("episodes");
    assert_eq!(theirs.len(), ours.len());
    let (mut obs_w, mut rew_w) = (Worst::default(), Worst::default());
    let mut terms_w: [Worst; 4] = Default::default();
    let mut rew_rel = 0.0f64;
    let (mut steps, mut truncations, mut terminations) = (0, 0, 0);
    for (i, (ep, g)) in ours.iter().zip(theirs).enumerate() {
        obs_w.see(&ep.obs0, &floats(&g["obs0"]), || {
            format!("episode {i} obs0")
        });
        let g_steps = g["steps"].as_array().expect("steps");
        assert_eq!(
            g_steps.len(),
            ep.steps.len(),
            "{label} episode {i}: Gymnasium ran {} steps, we ran {}",
            g_steps.len(),
            ep.steps.len()
        );
        for (t, (s, gs)) in ep.steps.iter().zip(g_steps).enumerate() {
            obs_w.see(&s.obs, &floats(&gs["obs"]), || {
                format!("episode {i} step {t} obs")
            });
            rew_w.see(&[s.reward], &[gs["reward"].as_f64().unwrap()], || {
                format!("episode {i} step {t} reward")
            });
            let g_terms = TERMS.map(|k| gs["terms"][k].as_f64().unwrap());
            let d_rew = (s.reward - gs["reward"].as_f64().unwrap()).abs();
            if d_rew > 0.0 {
                let scale: f64 = s.terms.iter().map(|x| x.abs()).sum();
                rew_rel = rew_rel.max(d_rew / (f64::EPSILON * scale));
            }
            for (k, w) in terms_w.iter_mut().enumerate() {
                w.see(&s.terms[k..=k], &g_terms[k..=k], || {
                    format!("episode {i} step {t} {}", TERMS[k])
                });
            }
            assert_eq!(
                s.terminated,
                gs["terminated"].as_bool().unwrap(),
                "{label} ep {i} step {t} terminated"
            );
            assert_eq!(
                s.truncated,
                gs["truncated"].as_bool().unwrap(),
                "{label} ep {i} step {t} truncated"
            );
        }
        steps += ep.steps.len();
        truncations += usize::from(ep.steps.last().is_some_and(|s| s.truncated));
        terminations += usize::from(ep.steps.last().is_some_and(|s| s.terminated));
    }
    let named = [("obs", &obs_w), ("reward", &rew_w)];
    for (name, worst) in named.into_iter().chain(TERMS.into_iter().zip(&terms_w)) {
        println!(
            "{label} {name}: max |diff| {:e} at {}; max {} ulps at {}",
            worst.abs, worst.abs_at, worst.ulps, worst.ulps_at
        );
    }
    println!("{label} reward: max |diff| / (eps * sum |terms|) = {rew_rel}");
    let tol = tolerance(robot);
    assert!(
        obs_w.ulps <= tol.obs_ulps,
        "{label} obs: {} ulps at {} (allowed {})",
        obs_w.ulps,
        obs_w.ulps_at,
        tol.obs_ulps
    );
    for (w, allowed) in terms_w.iter().zip(tol.terms_ulps) {
        assert!(
            w.ulps <= allowed,
            "{label}: {} ulps at {} (allowed {allowed})",
            w.ulps,
            w.ulps_at
        );
    }
    assert!(
        rew_rel <= tol.reward_eps,
        "{label} reward: {rew_rel} eps * sum |terms| (max |diff| {:e} at {}; allowed {})",
        rew_w.abs,
        rew_w.abs_at,
        tol.reward_eps
    );
    assert!(steps >= MIN_STEPS);
    println!(
        "{label}: {steps} steps, {} episodes ({terminations} terminated, {truncations} truncated)",
        ours.len()
    );
}

/// Two-sample Kolmogorov-Smirnov statistic.
fn ks_statistic(a: &mut [f64], b: &mut [f64]) -> f64 {
    a.sort_by(f64::total_cmp);
    b.sort_by(f64::total_cmp);
    let (n, m) = (a.len() as f64, b.len() as f64);
    let (mut i, mut j, mut d) = (0, 0, 0.0f64);
    while i < a.len() && j < b.len() {
        let x = a[i].min(b[j]);
        while i < a.len() && a[i] <= x {
            i += 1;
        }
        while j < b.len() && b[j] <= x {
            j += 1;
        }
        d = d.max((i as f64 / n - j as f64 / m).abs());
    }
    d
}

fn check_reset_noise(robot: Robot) {
    check_reset_noise_with(robot, &EnvOptions::default(), &robot.to_string());
}

fn check_reset_noise_with(robot: Robot, options: &EnvOptions, label: &str) {
    const N: usize = 2000;
    let spec = options.spec(robot).unwrap();
    let mut env = Env::with_options(robot, options, 5).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    let (mut ours_q, mut ours_v) = (Vec::new(), Vec::new());
    for _ in 0..N {
        env.reset(&mut obs).unwrap();
        ours_q.push(env.qpos().to_vec());
        ours_v.push(env.qvel().to_vec());
    }
    let answer = oracle::ask(&json!({"mode": "resets", "env": spec.gym_id, "kwargs": kwargs(options), "n": N, "seed": 5})).unwrap();
    let column = |rows: &Vec<Vec<f64>>, k: usize| rows.iter().map(|r| r[k]).collect::<Vec<_>>();
    let theirs = |key: &str| -> Vec<Vec<f64>> {
        answer[key].as_array().unwrap().iter().map(floats).collect()
    };
    let (g_q, g_v) = (theirs("qpos"), theirs("qvel"));
    // alpha = 1e-3 critical value of the two-sample KS statistic.
    let d_crit = (-(0.001f64 / 2.0).ln() / 2.0).sqrt() * (2.0 / N as f64).sqrt();
    let init_qvel = vec![0.0; env.qvel().len()];
    let sides = [
        ("qpos", &ours_q, &g_q, spec.qpos_noise, env.init_qpos()),
        ("qvel", &ours_v, &g_v, spec.qvel_noise, &init_qvel[..]),
    ];
    for (what, ours, gym, noise, init) in sides {
        for (k, &centre) in init.iter().enumerate() {
            let (mut a, mut b) = (column(ours, k), column(gym, k));
            if matches!(noise, Noise::Uniform(0.0) | Noise::Normal(0.0)) {
                // No noise: every reset is the initial state, on both sides.
                assert!(
                    a.iter().chain(&b).all(|&x| x == centre),
                    "{label} {what}[{k}]: reset_noise_scale 0 moved the state"
                );
                continue;
            }
            let mean = a.iter().sum::<f64>() / N as f64;
            let sd = (a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (N - 1) as f64).sqrt();
            let want_sd = match noise {
                Noise::Uniform(s) => {
                    assert!(
                        a.iter().all(|x| (x - centre).abs() <= s),
                        "{label} {what}[{k}] outside init +-{s}"
                    );
                    s / 3f64.sqrt()
                }
                Noise::Normal(s) => s,
            };
            assert!(
                (sd / want_sd - 1.0).abs() < 0.08,
                "{label} {what}[{k}]: sd {sd} vs {want_sd}"
            );
            assert!(
                (mean - centre).abs() < 5.0 * want_sd / (N as f64).sqrt(),
                "{label} {what}[{k}]: mean {mean} vs init {centre}"
            );
            let d = ks_statistic(&mut a, &mut b);
            assert!(
                d < d_crit,
                "{label} {what}[{k}]: KS D = {d:.4} >= {d_crit:.4}"
            );
        }
    }
    println!("{label}: reset noise matches Gymnasium (KS at alpha 1e-3, D_crit {d_crit:.4})");
}

#[test]
fn hopper_matches_gymnasium() {
    check_trajectories(Robot::Hopper);
}

#[test]
fn walker2d_matches_gymnasium() {
    check_trajectories(Robot::Walker2d);
}

#[test]
fn halfcheetah_matches_gymnasium() {
    check_trajectories(Robot::HalfCheetah);
}

#[test]
fn swimmer_matches_gymnasium() {
    check_trajectories(Robot::Swimmer);
}

#[test]
fn ant_matches_gymnasium() {
    check_trajectories(Robot::Ant);
}

#[test]
fn reset_noise_matches_gymnasium() {
    for robot in Robot::ALL {
        check_reset_noise(robot);
    }
}

/// A copy of `robot`'s MJCF file with `from` replaced by `to` (other physics, the same layout),
/// in a temporary folder.
fn own_model(robot: Robot, from: &str, to: &str) -> PathBuf {
    let spec = robot.spec();
    let text = std::fs::read_to_string(rlhps_shared::envs::model_path(&spec)).unwrap();
    assert!(text.contains(from), "{} has no {from}", spec.xml_file);
    let dir = std::env::temp_dir().join(format!("rlhps-conformance-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join(format!("own-{}", spec.xml_file));
    std::fs::write(&path, text.replace(from, to)).unwrap();
    path
}

/// Non-default settings per robot; together they give every option of every robot a
/// non-default value at least once (checked by `every_option_is_exercised`).
fn option_cases(robot: Robot) -> Vec<(&'static str, EnvOptions)> {
    let o = EnvOptions::default;
    match robot {
        Robot::Hopper => vec![
            (
                "hopper (no termination, all ranges, weights)",
                EnvOptions {
                    terminate_when_unhealthy: Some(false),
                    healthy_state_range: Some([-50.0, 50.0]),
                    healthy_z_range: Some([0.8, f64::INFINITY]),
                    healthy_angle_range: Some([-0.5, 0.5]),
                    forward_reward_weight: Some(-1.0),
                    ctrl_cost_weight: Some(0.01),
                    healthy_reward: Some(0.5),
                    reset_noise_scale: Some(0.02),
                    exclude_current_positions_from_observation: Some(false),
                    frame_skip: Some(2),
                    ..o()
                },
            ),
            (
                "hopper (own model: gravity 0 0 -12, narrow ranges, terminating)",
                EnvOptions {
                    xml_file: Some(own_model(
                        robot,
                        "<option integrator=\"RK4\" timestep=\"0.002\"/>",
                        "<option integrator=\"RK4\" timestep=\"0.002\" gravity=\"0 0 -12\"/>",
                    )),
                    healthy_z_range: Some([0.75, 2.0]),
                    healthy_angle_range: Some([-0.3, 0.1]),
                    healthy_state_range: Some([-20.0, 20.0]),
                    ..o()
                },
            ),
        ],
        Robot::Walker2d => vec![(
            "walker2d (own model: gravity 0 0 -6, wide ranges, no termination)",
            EnvOptions {
                xml_file: Some(own_model(
                    robot,
                    "<option integrator=\"RK4\" timestep=\"0.002\"/>",
                    "<option integrator=\"RK4\" timestep=\"0.002\" gravity=\"0 0 -6\"/>",
                )),
                healthy_z_range: Some([0.5, 2.5]),
                healthy_angle_range: Some([-2.0, 2.0]),
                terminate_when_unhealthy: Some(false),
                healthy_reward: Some(2.0),
                forward_reward_weight: Some(0.5),
                ctrl_cost_weight: Some(0.0),
                reset_noise_scale: Some(0.0),
                exclude_current_positions_from_observation: Some(false),
                frame_skip: Some(5),
                ..o()
            },
        )],
        Robot::HalfCheetah => vec![(
            "halfcheetah (own model: gravity 0 0 -7, backwards reward, noise 0.3, x observed, frame_skip 3)",
            EnvOptions {
                xml_file: Some(own_model(
                    robot,
                    "gravity=\"0 0 -9.81\"",
                    "gravity=\"0 0 -7\"",
                )),
                forward_reward_weight: Some(-1.0),
                ctrl_cost_weight: Some(0.05),
                reset_noise_scale: Some(0.3),
                exclude_current_positions_from_observation: Some(false),
                frame_skip: Some(3),
                ..o()
            },
        )],
        Robot::Swimmer => vec![(
            "swimmer (own model: viscosity 0.2, x and y observed)",
            EnvOptions {
                xml_file: Some(own_model(robot, "viscosity=\"0.1\"", "viscosity=\"0.2\"")),
                forward_reward_weight: Some(2.0),
                ctrl_cost_weight: Some(1e-3),
                reset_noise_scale: Some(0.2),
                exclude_current_positions_from_observation: Some(false),
                frame_skip: Some(2),
                ..o()
            },
        )],
        Robot::Ant => vec![
            (
                "ant (no contact forces in obs, main body 2, no termination)",
                EnvOptions {
                    include_cfrc_ext_in_observation: Some(false),
                    exclude_current_positions_from_observation: Some(false),
                    main_body: Some(MainBody::Index(2)),
                    terminate_when_unhealthy: Some(false),
                    healthy_z_range: Some([0.3, 1.2]),
                    healthy_reward: Some(0.5),
                    contact_cost_weight: Some(1e-3),
                    contact_force_range: Some([-0.5, 0.5]),
                    reset_noise_scale: Some(0.05),
                    frame_skip: Some(4),
                    ..o()
                },
            ),
            (
                "ant (own model: timestep 0.008, contact forces clipped to +-0.3, main body by name, weights)",
                EnvOptions {
                    xml_file: Some(own_model(
                        robot,
                        "<option integrator=\"RK4\" timestep=\"0.01\"/>",
                        "<option integrator=\"RK4\" timestep=\"0.008\"/>",
                    )),
                    contact_force_range: Some([-0.3, 0.3]),
                    main_body: Some(MainBody::Name("torso".into())),
                    forward_reward_weight: Some(2.0),
                    ctrl_cost_weight: Some(0.1),
                    healthy_z_range: Some([0.25, 0.9]),
                    ..o()
                },
            ),
        ],
    }
}

fn check_options(robot: Robot) {
    for (label, options) in option_cases(robot) {
        check_trajectories_with(robot, &options, label);
        if options.reset_noise_scale.is_some() {
            check_reset_noise_with(robot, &options, label);
        }
    }
}

#[test]
fn every_option_is_exercised() {
    for (name, robots) in rlhps_shared::env_options::OPTIONS {
        for &robot in robots {
            assert!(
                option_cases(robot)
                    .iter()
                    .any(|(_, o)| o.given().contains(&name)),
                "no conformance case gives {robot} a non-default {name}"
            );
        }
    }
}

#[test]
fn hopper_options_match_gymnasium() {
    check_options(Robot::Hopper);
}

#[test]
fn walker2d_options_match_gymnasium() {
    check_options(Robot::Walker2d);
}

#[test]
fn halfcheetah_options_match_gymnasium() {
    check_options(Robot::HalfCheetah);
}

#[test]
fn swimmer_options_match_gymnasium() {
    check_options(Robot::Swimmer);
}

#[test]
fn ant_options_match_gymnasium() {
    check_options(Robot::Ant);
}

//! `shared::envs` against Gymnasium 1.4.0's v5 environments, run through the setup's virtualenv.
//!
//! Trajectories: the same initial qpos/qvel and the same random actions (a third of the episodes
//! with actions up to 1.5x outside the [-1, 1] box) for at least 2,000 steps per robot over
//! several episodes; observations, rewards, reward terms, terminated and truncated must agree
//! within 1e-9. Reset noise: 2,000 resets on each side, compared per coordinate with a
//! two-sample Kolmogorov-Smirnov test and against the distribution's bounds and moments.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rlhps_shared::envs::{Env, Noise, Robot};
use rlhps_tests::oracle;
use serde_json::{Value, json};

const TOL: f64 = 1e-9;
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

fn run_ours(robot: Robot, seed: u64) -> Vec<Episode> {
    let mut env = Env::new(robot, seed).expect("run deploy/rlhps setup");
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

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length differs");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn check_trajectories(robot: Robot) {
    let ours = run_ours(robot, 11);
    let request = json!({
        "mode": "trajectories",
        "env": robot.spec().gym_id,
        "episodes": ours.iter().map(|e| json!({"qpos": e.qpos, "qvel": e.qvel, "actions": e.actions})).collect::<Vec<_>>(),
    });
    let answer = oracle::ask(&request).expect("Gymnasium oracle");
    let theirs = answer["episodes"].as_array().expect("episodes");
    assert_eq!(theirs.len(), ours.len());
    let (mut worst, mut steps, mut truncations, mut terminations) = (0.0f64, 0, 0, 0);
    for (i, (ep, g)) in ours.iter().zip(theirs).enumerate() {
        worst = worst.max(max_diff(&ep.obs0, &floats(&g["obs0"])));
        let g_steps = g["steps"].as_array().expect("steps");
        assert_eq!(
            g_steps.len(),
            ep.steps.len(),
            "{robot} episode {i}: Gymnasium ran {} steps, we ran {}",
            g_steps.len(),
            ep.steps.len()
        );
        for (t, (s, gs)) in ep.steps.iter().zip(g_steps).enumerate() {
            let d_obs = max_diff(&s.obs, &floats(&gs["obs"]));
            let d_rew = (s.reward - gs["reward"].as_f64().unwrap()).abs();
            let g_terms =
                ["forward", "ctrl", "survive", "contact"].map(|k| gs["terms"][k].as_f64().unwrap());
            let d_terms = max_diff(&s.terms, &g_terms);
            let d = d_obs.max(d_rew).max(d_terms);
            assert!(
                d <= TOL,
                "{robot} episode {i} step {t}: obs {d_obs:e}, reward {d_rew:e}, terms {d_terms:e}"
            );
            assert_eq!(
                s.terminated,
                gs["terminated"].as_bool().unwrap(),
                "{robot} ep {i} step {t} terminated"
            );
            assert_eq!(
                s.truncated,
                gs["truncated"].as_bool().unwrap(),
                "{robot} ep {i} step {t} truncated"
            );
            worst = worst.max(d);
        }
        steps += ep.steps.len();
        truncations += usize::from(ep.steps.last().is_some_and(|s| s.truncated));
        terminations += usize::from(ep.steps.last().is_some_and(|s| s.terminated));
    }
    assert!(steps >= MIN_STEPS);
    println!(
        "{robot}: {steps} steps, {} episodes ({terminations} terminated, {truncations} truncated), max |diff| {worst:e}",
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
    const N: usize = 2000;
    let spec = robot.spec();
    let mut env = Env::new(robot, 5).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    let (mut ours_q, mut ours_v) = (Vec::new(), Vec::new());
    for _ in 0..N {
        env.reset(&mut obs).unwrap();
        ours_q.push(env.qpos().to_vec());
        ours_v.push(env.qvel().to_vec());
    }
    let answer =
        oracle::ask(&json!({"mode": "resets", "env": spec.gym_id, "n": N, "seed": 5})).unwrap();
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
            let mean = a.iter().sum::<f64>() / N as f64;
            let sd = (a.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (N - 1) as f64).sqrt();
            let want_sd = match noise {
                Noise::Uniform(s) => {
                    assert!(
                        a.iter().all(|x| (x - centre).abs() <= s),
                        "{robot} {what}[{k}] outside init +-{s}"
                    );
                    s / 3f64.sqrt()
                }
                Noise::Normal(s) => s,
            };
            assert!(
                (sd / want_sd - 1.0).abs() < 0.08,
                "{robot} {what}[{k}]: sd {sd} vs {want_sd}"
            );
            assert!(
                (mean - centre).abs() < 5.0 * want_sd / (N as f64).sqrt(),
                "{robot} {what}[{k}]: mean {mean} vs init {centre}"
            );
            let d = ks_statistic(&mut a, &mut b);
            assert!(
                d < d_crit,
                "{robot} {what}[{k}]: KS D = {d:.4} >= {d_crit:.4}"
            );
        }
    }
    println!("{robot}: reset noise matches Gymnasium (KS at alpha 1e-3, D_crit {d_crit:.4})");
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

//! One PPO minibatch of both networks in plain Rust: the actor and critic forward, the two
//! losses ([`crate::loss`]'s terms), the backward through both MLPs, into one flat gradient per
//! parameter for [`crate::optim::Adam::step_flat`].
//!
//! The maths is the candle graph's (`ActorCritic::actor_mean` / `value`, `loss::policy_loss`,
//! `loss::value_loss`, autograd); the tests check losses and every gradient against it. What
//! changes is the cost: candle spends most of a minibatch on dispatch, allocation and graph
//! bookkeeping around a few hundred thousand multiply-adds; here every buffer is allocated once
//! ([`Workspace`]) and the products run in [`rlhps_shared::kernels`].
//!
//! Parameters are read from the optimiser's flat copy, in `ActorCritic::named_vars` order: the
//! actor's `fc1`, `fc2`, `out` (weight, bias each, PyTorch's `[out, in]`), the critic's, then
//! `logstd`.

use crate::loss::{PolicyTerms, RatioStats, ValueTerms};
use rlhps_shared::kernels::{self, Gemm};

/// Index of the first critic parameter and of `logstd` in the flat list.
const CRITIC: usize = 6;
const LOGSTD: usize = 12;

/// Sizes of one MLP (`inp -> hidden -> tanh -> hidden -> tanh -> out`).
#[derive(Clone, Copy, Debug)]
struct Shape {
    inp: usize,
    hidden: usize,
    out: usize,
}

/// The activations and scratch of one MLP for one minibatch.
#[derive(Default)]
struct NetBuffers {
    w1t: Vec<f32>,
    w2t: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
    y: Vec<f32>,
    d_h2: Vec<f32>,
    d_h1: Vec<f32>,
    d_w1t: Vec<f32>,
}

impl NetBuffers {
    /// Forward of `rows` inputs `x` (`rows x inp`) through the MLP whose six parameters are `p`;
    /// keeps what the backward needs and leaves the output in `self.y`.
    fn forward(&mut self, p: &[Vec<f32>], s: Shape, x: &[f32], rows: usize) {
        let Shape { inp, hidden, out } = s;
        self.w1t.resize(inp * hidden, 0.0);
        self.w2t.resize(hidden * hidden, 0.0);
        kernels::transpose(&p[0], hidden, inp, &mut self.w1t);
        kernels::transpose(&p[2], hidden, hidden, &mut self.w2t);
        self.h1.clear();
        for _ in 0..rows {
            self.h1.extend_from_slice(&p[1]);
        }
        Gemm::rows(rows, inp, hidden)
            .accumulate()
            .run(&mut self.h1, x, &self.w1t);
        kernels::tanh_in_place(&mut self.h1);
        self.h2.clear();
        for _ in 0..rows {
            self.h2.extend_from_slice(&p[3]);
        }
        Gemm::rows(rows, hidden, hidden)
            .accumulate()
            .run(&mut self.h2, &self.h1, &self.w2t);
        kernels::tanh_in_place(&mut self.h2);
        self.y.resize(rows * out, 0.0);
        kernels::rows_dot(&self.h2, hidden, &p[4], out, &p[5], &mut self.y);
    }

    /// Backward from `d_y` (`rows x out`, the loss's gradient in the output) into `g`, the six
    /// parameters' gradients (overwritten).
    fn backward(&mut self, p: &[Vec<f32>], s: Shape, x: &[f32], d_y: &[f32], g: &mut [Vec<f32>]) {
        let Shape { inp, hidden, out } = s;
        let rows = d_y.len() / out;
        // Head: dW3 = d_y^T h2, db3 = column sums, d_h2 = d_y W3.
        g[4].fill(0.0);
        self.d_h2.clear();
        self.d_h2.resize(rows * hidden, 0.0);
        for r in 0..rows {
            let h2 = &self.h2[r * hidden..(r + 1) * hidden];
            let dh2 = &mut self.d_h2[r * hidden..(r + 1) * hidden];
            for o in 0..out {
                let d = d_y[r * out + o];
                kernels::axpy(d, h2, &mut g[4][o * hidden..(o + 1) * hidden]);
                kernels::axpy(d, &p[4][o * hidden..(o + 1) * hidden], dh2);
            }
        }
        kernels::column_sums(d_y, out, &mut g[5]);
        // Second layer: through its tanh, dW2 = d_a2^T h1, db2, d_h1 = d_a2 W2.
        kernels::tanh_backward(&mut self.d_h2, &self.h2);
        Gemm::transposed(hidden, rows, hidden).run(&mut g[2], &self.d_h2, &self.h1);
        kernels::column_sums(&self.d_h2, hidden, &mut g[3]);
        self.d_h1.resize(rows * hidden, 0.0);
        Gemm::rows(rows, hidden, hidden).run(&mut self.d_h1, &self.d_h2, &p[2]);
        // First layer: dW1^T = x^T d_a1 (64 columns wide), then into PyTorch's layout.
        kernels::tanh_backward(&mut self.d_h1, &self.h1);
        self.d_w1t.resize(inp * hidden, 0.0);
        Gemm::transposed(inp, rows, hidden).run(&mut self.d_w1t, x, &self.d_h1);
        kernels::transpose(&self.d_w1t, inp, hidden, &mut g[0]);
        kernels::column_sums(&self.d_h1, hidden, &mut g[1]);
    }
}

/// Everything one minibatch step needs, allocated once and reused.
pub struct Workspace {
    actor: Shape,
    critic: Shape,
    actor_buf: NetBuffers,
    critic_buf: NetBuffers,
    d_mean: Vec<f32>,
    d_value: Vec<f32>,
    /// The gradients, one per parameter in `named_vars` order (what `Adam::step_flat` takes).
    pub grads: Vec<Vec<f32>>,
}

/// One minibatch: observations `[B * obs_dim]` and what the rollout recorded for them.
pub struct Minibatch<'a> {
    /// Normalised observations.
    pub obs: &'a [f32],
    /// Actions as sampled.
    pub actions: &'a [f32],
    /// Log-probabilities at sampling time.
    pub logprobs: &'a [f32],
    /// Advantages (normalised already when the config says so).
    pub advantages: &'a [f32],
    /// Returns (value targets).
    pub returns: &'a [f32],
    /// Values at rollout time.
    pub values: &'a [f32],
}

/// The coefficients of PPO's total loss `pg + vf_coef v - ent_coef H`.
#[derive(Clone, Copy, Debug)]
pub struct Coefficients {
    /// Clip of the ratio, and of the value change when `clip_vloss`.
    pub clip: f32,
    /// Whether the value loss is clipped.
    pub clip_vloss: bool,
    /// Weight of the value loss.
    pub vf_coef: f32,
    /// Weight of the entropy bonus.
    pub ent_coef: f32,
}

/// What one minibatch's forward saw.
#[derive(Debug, Clone, Copy)]
pub struct Losses {
    /// The clipped surrogate.
    pub policy: f32,
    /// The (clipped) value loss.
    pub value: f32,
    /// The ratio diagnostics.
    pub ratio: RatioStats,
}

impl Workspace {
    /// Buffers for an actor-critic with these sizes.
    pub fn new(obs_dim: usize, act_dim: usize, hidden: usize) -> Self {
        let actor = Shape {
            inp: obs_dim,
            hidden,
            out: act_dim,
        };
        let critic = Shape { out: 1, ..actor };
        let mut grads = Vec::new();
        for s in [actor, critic] {
            for len in [
                s.hidden * s.inp,
                s.hidden,
                s.hidden * s.hidden,
                s.hidden,
                s.out * s.hidden,
                s.out,
            ] {
                grads.push(vec![0.0; len]);
            }
        }
        grads.push(vec![0.0; act_dim]);
        Self {
            actor,
            critic,
            actor_buf: NetBuffers::default(),
            critic_buf: NetBuffers::default(),
            d_mean: Vec::new(),
            d_value: Vec::new(),
            grads,
        }
    }

    /// The losses of `mb` under the parameters `params` (`named_vars` order) and their gradients
    /// into [`Workspace::grads`].
    ///
    /// # Panics
    /// If the minibatch's parts or the parameters disagree with the sizes given to `new`.
    pub fn step(&mut self, params: &[Vec<f32>], mb: &Minibatch<'_>, c: Coefficients) -> Losses {
        let rows = mb.advantages.len();
        let (a, cs) = (self.actor, self.critic);
        assert!(
            params.len() == self.grads.len()
                && mb.obs.len() == rows * a.inp
                && mb.actions.len() == rows * a.out,
            "minibatch: sizes disagree"
        );
        let logstd = &params[LOGSTD];

        self.actor_buf.forward(&params[..CRITIC], a, mb.obs, rows);
        let pg = PolicyTerms {
            actions: mb.actions,
            old_logprob: mb.logprobs,
            adv: mb.advantages,
            act_dim: a.out,
            clip: c.clip,
        };
        let (policy, ratio) = pg.value(&self.actor_buf.y, logstd);
        self.d_mean.resize(rows * a.out, 0.0);
        let (actor_grads, rest) = self.grads.split_at_mut(CRITIC);
        let (critic_grads, logstd_grad) = rest.split_at_mut(LOGSTD - CRITIC);
        pg.gradient(
            &self.actor_buf.y,
            logstd,
            1.0,
            &mut self.d_mean,
            &mut logstd_grad[0],
        );
        if c.ent_coef != 0.0 {
            // H = sum(logstd) + const: d(-ent_coef H)/dlogstd = -ent_coef.
            for g in logstd_grad[0].iter_mut() {
                *g -= c.ent_coef;
            }
        }
        self.actor_buf
            .backward(&params[..CRITIC], a, mb.obs, &self.d_mean, actor_grads);

        self.critic_buf
            .forward(&params[CRITIC..LOGSTD], cs, mb.obs, rows);
        let vt = ValueTerms {
            returns: mb.returns,
            old_values: mb.values,
            clip: c.clip_vloss.then_some(c.clip),
        };
        let value = vt.value(&self.critic_buf.y);
        self.d_value.resize(rows, 0.0);
        vt.gradient(&self.critic_buf.y, c.vf_coef, &mut self.d_value);
        self.critic_buf.backward(
            &params[CRITIC..LOGSTD],
            cs,
            mb.obs,
            &self.d_value,
            critic_grads,
        );
        Losses {
            policy,
            value,
            ratio,
        }
    }

    /// The critic's values of `rows` observations (`rows x obs_dim`) under `params`.
    pub fn values(&mut self, params: &[Vec<f32>], obs: &[f32]) -> &[f32] {
        let rows = obs.len() / self.critic.inp;
        self.critic_buf
            .forward(&params[CRITIC..LOGSTD], self.critic, obs, rows);
        &self.critic_buf.y
    }
}

#[cfg(test)]
mod tests {
    use std::sync::{Arc, Mutex};

    use candle_core::{Device, Tensor};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;
    use crate::loss;
    use crate::policy::{ActorCritic, orthogonal};

    fn flat(ac: &ActorCritic) -> Vec<Vec<f32>> {
        ac.named_vars()
            .iter()
            .map(|(_, v)| v.flatten_all().unwrap().to_vec1().unwrap())
            .collect()
    }

    /// The losses and gradients of both implementations on one random minibatch.
    fn compare(obs_dim: usize, act_dim: usize, hidden: usize, rows: usize, c: Coefficients) {
        let mut rng = ChaCha8Rng::seed_from_u64(obs_dim as u64 * 31 + act_dim as u64);
        let ac = ActorCritic::new(obs_dim, act_dim, hidden, &mut rng).unwrap();
        let dev = Device::Cpu;
        // A head and a log-std that are not at their initial values, so every term matters.
        ac.actor[2]
            .weight
            .set(
                &Tensor::from_vec(
                    orthogonal(act_dim, hidden, 1.0, &mut rng),
                    (act_dim, hidden),
                    &dev,
                )
                .unwrap(),
            )
            .unwrap();
        let ls: Vec<f32> = (0..act_dim).map(|i| -0.4 + 0.15 * i as f32).collect();
        ac.logstd
            .set(&Tensor::from_slice(&ls, (1, act_dim), &dev).unwrap())
            .unwrap();
        let mut r = |n: usize, s: f32| -> Vec<f32> {
            (0..n)
                .map(|_| rng.random_range(-s..s))
                .collect::<Vec<f32>>()
        };
        let obs_v = r(rows * obs_dim, 2.0);
        let act_v = r(rows * act_dim, 1.5);
        let shift = r(rows, 0.6);
        let adv = r(rows, 1.0);
        let ret = r(rows, 1.0);
        let dv = r(rows, 0.5);
        let obs = Tensor::from_slice(&obs_v, (rows, obs_dim), &dev).unwrap();
        let actions = Tensor::from_slice(&act_v, (rows, act_dim), &dev).unwrap();
        let lp: Vec<f32> = ac.log_prob(&obs, &actions).unwrap().to_vec1().unwrap();
        let old_lp: Vec<f32> = lp.iter().zip(&shift).map(|(l, s)| l + s).collect();
        let v_now: Vec<f32> = ac.value(&obs).unwrap().to_vec1().unwrap();
        let old_v: Vec<f32> = v_now.iter().zip(&dv).map(|(v, d)| v + d).collect();

        // Today's candle graph, as `Trainer::update` built it.
        let stats = Arc::new(Mutex::new(RatioStats::default()));
        let mean = ac.actor_mean(&obs).unwrap();
        let pg = loss::policy_loss(
            &mean,
            ac.logstd.as_tensor(),
            &act_v,
            &old_lp,
            &adv,
            c.clip,
            &stats,
        )
        .unwrap();
        let vl = loss::value_loss(
            &ac.value(&obs).unwrap(),
            &ret,
            &old_v,
            c.clip_vloss.then_some(c.clip),
        )
        .unwrap();
        let mut total = (&pg + (&vl * f64::from(c.vf_coef)).unwrap()).unwrap();
        if c.ent_coef != 0.0 {
            let ent = ac.logstd.as_tensor().sum_all().unwrap();
            total = (total - (ent * f64::from(c.ent_coef)).unwrap()).unwrap();
        }
        let grads = total.backward().unwrap();

        let params = flat(&ac);
        let mut ws = Workspace::new(obs_dim, act_dim, hidden);
        let mb = Minibatch {
            obs: &obs_v,
            actions: &act_v,
            logprobs: &old_lp,
            advantages: &adv,
            returns: &ret,
            values: &old_v,
        };
        let got = ws.step(&params, &mb, c);
        let close = |a: f32, b: f32| (a - b).abs() <= 1e-6 + 1e-5 * b.abs();
        let want_pg: f32 = pg.to_scalar().unwrap();
        let want_v: f32 = vl.to_scalar().unwrap();
        assert!(close(got.policy, want_pg), "{} vs {want_pg}", got.policy);
        assert!(close(got.value, want_v), "{} vs {want_v}", got.value);
        let want_ratio = *stats.lock().unwrap();
        assert_eq!(got.ratio.clipped, want_ratio.clipped);
        assert!(
            got.ratio.clipped > 0 && got.ratio.clipped < rows,
            "some ratios clipped"
        );
        let mut worst = 0.0f32;
        for ((name, var), g) in ac.named_vars().iter().zip(&ws.grads) {
            let want: Vec<f32> = grads
                .get(var.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            assert_eq!(want.len(), g.len(), "{name}");
            for (x, y) in g.iter().zip(&want) {
                worst = worst.max((x - y).abs());
                assert!(close(*x, *y), "{name}: {x} vs {y}");
            }
        }
        eprintln!("{obs_dim}x{act_dim}x{hidden}, {rows} rows: max |plain - candle| = {worst:e}");

        let values = ws.values(&params, &obs_v).to_vec();
        for (a, b) in values.iter().zip(&v_now) {
            assert!(close(*a, *b), "value {a} vs {b}");
        }
    }

    const PAPER: Coefficients = Coefficients {
        clip: 0.2,
        clip_vloss: true,
        vf_coef: 0.5,
        ent_coef: 0.0,
    };

    #[test]
    fn losses_and_gradients_equal_the_candle_graph_for_each_robot_size() {
        // Hopper, Walker2d, HalfCheetah, Swimmer, Ant (obs, act) at the paper's minibatch of 64.
        for (obs, act) in [(11, 3), (17, 6), (17, 6), (8, 2), (105, 8)] {
            compare(obs, act, 64, 64, PAPER);
        }
    }

    #[test]
    fn other_widths_unclipped_value_and_an_entropy_bonus_agree_too() {
        let c = Coefficients {
            clip_vloss: false,
            ent_coef: 0.01,
            ..PAPER
        };
        compare(11, 3, 32, 50, c);
        compare(11, 3, 96, 64, c);
    }
}

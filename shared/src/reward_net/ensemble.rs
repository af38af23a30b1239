//! The ensemble's parameters, the flat round trip, and the forward pass both processes run.

use candle_core::{DType, Device, Tensor, Var};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::loss::Batch;
use super::spec::{check_finite, check_len, member_shapes};
use super::{RewardNetError, RewardNetSpec};

/// Negative slope of the LeakyReLU activations.
pub const LEAKY_SLOPE: f32 = 0.01;

/// The reward ensemble's parameters (candle `Var`s on the CPU).
///
/// Cloning is deliberately not offered: a shallow clone would share storage
/// with a trainer's variables. Copy through [`Self::to_flat`] /
/// [`Self::from_flat`] instead.
pub struct RewardEnsemble {
    /// The sizes.
    pub(super) spec: RewardNetSpec,
    /// Per member, the six tensors in flat order.
    pub(super) members: Vec<[Var; 6]>,
}

impl std::fmt::Debug for RewardEnsemble {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RewardEnsemble")
            .field("spec", &self.spec)
            .field("param_count", &self.spec.param_count())
            .finish_non_exhaustive()
    }
}

impl RewardEnsemble {
    /// A freshly initialised ensemble: every weight and bias uniform in
    /// `±1/sqrt(fan_in)` (PyTorch `nn.Linear`), drawn in flat order from
    /// `ChaCha8Rng::seed_from_u64(seed)`.
    pub fn new(spec: RewardNetSpec, seed: u64) -> Result<Self, RewardNetError> {
        spec.validate()?;
        let shapes = member_shapes(&spec)?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut flat = Vec::with_capacity(spec.param_count());
        for _ in 0..spec.members {
            for shape in &shapes {
                // fan_in >= 1 after validate, so the range is never empty.
                let bound = 1.0 / (shape.fan_in as f32).sqrt();
                let n = shape.numel().unwrap_or(0);
                flat.extend((0..n).map(|_| rng.random_range(-bound..bound)));
            }
        }
        Self::from_flat(spec, &flat)
    }

    /// Rebuilds an ensemble from [`Self::to_flat`]'s output (order in the
    /// module docs). Fails if `flat.len() != spec.param_count()` or a value is
    /// not finite.
    pub fn from_flat(spec: RewardNetSpec, flat: &[f32]) -> Result<Self, RewardNetError> {
        spec.validate()?;
        let expected = spec.param_count();
        if flat.len() != expected {
            return Err(RewardNetError::FlatLength {
                spec,
                expected,
                got: flat.len(),
            });
        }
        if let Some((index, &value)) = flat.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(RewardNetError::NonFiniteParam { index, value });
        }
        let shapes = member_shapes(&spec)?;
        let mut members = Vec::with_capacity(spec.members);
        let mut offset = 0;
        for _ in 0..spec.members {
            let mut vars = Vec::with_capacity(6);
            for shape in &shapes {
                let n = shape.numel().unwrap_or(0);
                let chunk = flat
                    .get(offset..offset + n)
                    .ok_or(RewardNetError::FlatLength {
                        spec: spec.clone(),
                        expected,
                        got: flat.len(),
                    })?;
                vars.push(Var::from_slice(chunk, shape.dims(), &Device::Cpu)?);
                offset += n;
            }
            let vars: [Var; 6] = vars.try_into().map_err(|_| RewardNetError::InvalidSpec {
                spec: spec.clone(),
                reason: "internal: a member must have six tensors",
            })?;
            members.push(vars);
        }
        Ok(Self { spec, members })
    }

    /// All parameters as one flat vector, in the order of the module docs;
    /// its length is `spec().param_count()`.
    ///
    /// Fallible only because candle's tensor read-back is; on the CPU with
    /// `f32` it does not fail.
    pub fn to_flat(&self) -> Result<Vec<f32>, RewardNetError> {
        let mut flat = Vec::with_capacity(self.spec.param_count());
        for member in &self.members {
            for var in member {
                flat.extend(var.as_tensor().flatten_all()?.to_vec1::<f32>()?);
            }
        }
        Ok(flat)
    }

    /// The sizes.
    pub fn spec(&self) -> &RewardNetSpec {
        &self.spec
    }

    /// Per-step reward, averaged over members, for `n_steps` steps.
    ///
    /// `obs` is `[n_steps, obs_dim]` and `act` is `[n_steps, act_dim]`, both
    /// row-major. One forward per member over all rows; the member mean is
    /// accumulated in member order, so the result is deterministic. Fails on
    /// wrong lengths, non-finite inputs, or a non-finite result.
    pub fn step_rewards(
        &self,
        obs: &[f32],
        act: &[f32],
        n_steps: usize,
    ) -> Result<Vec<f32>, RewardNetError> {
        let per_member = self.member_step_rewards(obs, act, n_steps)?;
        let mut mean = vec![0f32; n_steps];
        for rewards in &per_member {
            for (m, r) in mean.iter_mut().zip(rewards) {
                *m += r;
            }
        }
        let inv = 1.0 / self.members.len() as f32;
        for m in &mut mean {
            *m *= inv;
        }
        Ok(mean)
    }

    /// Per-step reward of every member: `result[m][t]` is member `m`'s reward
    /// for step `t`. Inputs and failures as in [`Self::step_rewards`].
    pub fn member_step_rewards(
        &self,
        obs: &[f32],
        act: &[f32],
        n_steps: usize,
    ) -> Result<Vec<Vec<f32>>, RewardNetError> {
        let spec = &self.spec;
        check_len("obs (n_steps * obs_dim)", obs.len(), n_steps, spec.obs_dim)?;
        check_len("act (n_steps * act_dim)", act.len(), n_steps, spec.act_dim)?;
        check_finite("obs", obs)?;
        check_finite("act", act)?;
        if n_steps == 0 {
            return Ok(vec![Vec::new(); self.members.len()]);
        }
        let mut net = PlainForward::default();
        self.members
            .iter()
            .map(|member| net.rewards(member, spec, obs, act, n_steps))
            .collect()
    }

    /// Member `member`'s six parameters; an index past the ensemble is an error.
    fn member(&self, member: usize) -> Result<&[Var; 6], RewardNetError> {
        self.members
            .get(member)
            .ok_or(RewardNetError::InvalidSetting {
                what: "member index",
                value: member as f64,
            })
    }

    /// Member `member`'s per-step rewards by the plain forward (no input checks: the callers
    /// hold validated clips).
    pub(super) fn one_member_step_rewards(
        &self,
        member: usize,
        obs: &[f32],
        act: &[f32],
        n_steps: usize,
    ) -> Result<Vec<f32>, RewardNetError> {
        let vars = self.member(member)?;
        PlainForward::default().rewards(vars, &self.spec, obs, act, n_steps)
    }

    /// [`Self::member_step_rewards`] through candle's graph (the forward the trainer
    /// differentiates), as every process evaluated it before the plain forward: kept for the
    /// benchmark (`rlhps-bench pipeline` times both) and the tests. No input checks beyond
    /// candle's shapes.
    pub fn member_step_rewards_graph(
        &self,
        obs: &[f32],
        act: &[f32],
        n_steps: usize,
    ) -> Result<Vec<Vec<f32>>, RewardNetError> {
        let spec = &self.spec;
        let mut x = Vec::with_capacity(n_steps * spec.input_dim());
        for t in 0..n_steps {
            spec.push_input(obs, act, t, &mut x);
        }
        let x = Tensor::from_vec(x, (n_steps, spec.input_dim()), &Device::Cpu)?;
        let neg = spec.activation.negative_slope();
        self.members
            .iter()
            .map(|m| {
                Ok(forward(&detached(m), &x, neg)?
                    .flatten_all()?
                    .to_vec1::<f32>()?)
            })
            .collect()
    }

    /// Per member, `[n_pairs, 2]` summed returns `[R_left, R_right]` of a batch;
    /// `track` keeps the autograd graph (training), otherwise parameters are
    /// detached.
    pub(super) fn member_returns(
        &self,
        member: usize,
        batch: &Batch,
        track: bool,
    ) -> Result<Tensor, RewardNetError> {
        let vars = self.member(member)?;
        let params = if track {
            vars.clone().map(|v| v.as_tensor().clone())
        } else {
            detached(vars)
        };
        let r = forward(&params, &batch.x, self.spec.activation.negative_slope())?;
        let r = r.reshape((2 * batch.n_pairs, batch.max_len))?;
        let r = match &batch.mask {
            Some(mask) => r.mul(mask)?,
            None => r,
        };
        Ok(r.sum(1)?.reshape((batch.n_pairs, 2))?)
    }
}

/// Rows a block of [`RewardEnsemble::member_step_rewards`]' plain forward holds.
const PLAIN_BLOCK: usize = 256;

/// One member's forward without autograd, in plain Rust ([`crate::kernels`]): the same function as
/// [`forward`] (the products' sums differ by float rounding only), without candle's per-op
/// dispatch and allocation, which cost the agent several times the arithmetic on a rollout.
#[derive(Default)]
struct PlainForward {
    /// The member's parameters: `fc1.weight` and `fc2.weight` transposed (`[in, hidden]`,
    /// `[hidden, hidden]`), the biases and the output row as they are.
    w1t: Vec<f32>,
    b1: Vec<f32>,
    w2t: Vec<f32>,
    b2: Vec<f32>,
    w3: Vec<f32>,
    b3: f32,
    /// A block's inputs (`[rows, in]`) and activations.
    x: Vec<f32>,
    h1: Vec<f32>,
    h2: Vec<f32>,
}

impl PlainForward {
    /// Takes member `vars`' parameters.
    fn load(&mut self, vars: &[Var; 6], spec: &RewardNetSpec) -> Result<(), RewardNetError> {
        let (hidden, input) = (spec.hidden, spec.input_dim());
        let flat = |i: usize| -> Result<Vec<f32>, RewardNetError> {
            Ok(vars[i].as_tensor().flatten_all()?.to_vec1::<f32>()?)
        };
        self.w1t.resize(input * hidden, 0.0);
        crate::kernels::transpose(&flat(0)?, hidden, input, &mut self.w1t);
        self.b1 = flat(1)?;
        self.w2t.resize(hidden * hidden, 0.0);
        crate::kernels::transpose(&flat(2)?, hidden, hidden, &mut self.w2t);
        self.b2 = flat(3)?;
        self.w3 = flat(4)?;
        self.b3 = flat(5)?.first().copied().unwrap_or(0.0);
        Ok(())
    }

    /// Member `vars`' reward of each of `n_steps` steps, in blocks of rows so that the
    /// activations stay in cache; a non-finite reward is an error.
    fn rewards(
        &mut self,
        vars: &[Var; 6],
        spec: &RewardNetSpec,
        obs: &[f32],
        act: &[f32],
        n_steps: usize,
    ) -> Result<Vec<f32>, RewardNetError> {
        self.load(vars, spec)?;
        let mut r = vec![0f32; n_steps];
        for start in (0..n_steps).step_by(PLAIN_BLOCK) {
            let rows = PLAIN_BLOCK.min(n_steps - start);
            self.x.clear();
            for t in start..start + rows {
                spec.push_input(obs, act, t, &mut self.x);
            }
            self.run(spec, rows, &mut r[start..start + rows]);
        }
        if let Some(&bad) = r.iter().find(|v| !v.is_finite()) {
            return Err(RewardNetError::NonFiniteResult {
                what: "step reward",
                value: f64::from(bad),
            });
        }
        Ok(r)
    }

    /// `r[t]` for the `rows` inputs in `self.x`.
    fn run(&mut self, spec: &RewardNetSpec, rows: usize, r: &mut [f32]) {
        let (hidden, input) = (spec.hidden, spec.input_dim());
        let neg = spec.activation.negative_slope();
        dense_leaky(
            &mut self.h1,
            &self.b1,
            &self.x,
            &self.w1t,
            (rows, input, hidden),
            neg,
        );
        dense_leaky(
            &mut self.h2,
            &self.b2,
            &self.h1,
            &self.w2t,
            (rows, hidden, hidden),
            neg,
        );
        for (t, y) in r.iter_mut().enumerate().take(rows) {
            *y = self.b3 + crate::kernels::dot(&self.h2[t * hidden..(t + 1) * hidden], &self.w3);
        }
    }
}

/// `out = LeakyReLU(x W^T + b)` with negative slope `neg` (1: no activation) for `rows` inputs
/// `x` (`[rows, k]`), `wt` = `W^T` (`[k, n]`).
pub(super) fn dense_leaky(
    out: &mut Vec<f32>,
    bias: &[f32],
    x: &[f32],
    wt: &[f32],
    (rows, k, n): (usize, usize, usize),
    neg: f32,
) {
    out.clear();
    for _ in 0..rows {
        out.extend_from_slice(bias);
    }
    crate::kernels::Gemm::rows(rows, k, n)
        .accumulate()
        .run(out, x, wt);
    if neg != 1.0 {
        for v in out.iter_mut() {
            if *v < 0.0 {
                *v *= neg;
            }
        }
    }
}

/// The six tensors of a member, detached from autograd.
fn detached(vars: &[Var; 6]) -> [Tensor; 6] {
    vars.clone().map(|v| v.as_detached_tensor())
}

/// One member's forward: `[rows, in] -> [rows, 1]`.
fn forward(p: &[Tensor; 6], x: &Tensor, neg: f32) -> candle_core::Result<Tensor> {
    let h = leaky_relu(&x.matmul(&p[0].t()?)?.broadcast_add(&p[1])?, neg)?;
    let h = leaky_relu(&h.matmul(&p[2].t()?)?.broadcast_add(&p[3])?, neg)?;
    h.matmul(&p[4].t()?)?.broadcast_add(&p[5])
}

/// `LeakyReLU(x) = x * s` with `s = 1` where `x >= 0` and `neg` (the negative slope,
/// [`LEAKY_SLOPE`] or 1 for the identity) elsewhere; `s` is computed from a detached `x`, so the
/// backward pass is a single multiply by `s`. NaN propagates.
fn leaky_relu(x: &Tensor, neg: f32) -> candle_core::Result<Tensor> {
    if neg == 1.0 {
        return Ok(x.clone());
    }
    let slope = f64::from(neg);
    let s = x
        .detach()
        .ge(0f32)?
        .to_dtype(DType::F32)?
        .affine(1.0 - slope, slope)?;
    x.mul(&s)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::RewardActivation;
    use crate::reward_net::test_util::{normal_vec, spec};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    /// Plain-Rust f64 forward of member `m` straight from the flat vector, in
    /// the documented order.
    fn reference_reward(s: &RewardNetSpec, flat: &[f32], m: usize, x: &[f32]) -> f64 {
        let (i, h) = (s.input_dim(), s.hidden);
        let mut p = &flat[m * s.member_param_count()..];
        let mut take = |n: usize| {
            let (a, b) = p.split_at(n);
            p = b;
            a.iter().map(|&v| f64::from(v)).collect::<Vec<f64>>()
        };
        let (w1, b1, w2, b2, w3, b3) =
            (take(h * i), take(h), take(h * h), take(h), take(h), take(1));
        let leaky = |v: f64| if v >= 0.0 { v } else { 0.01 * v };
        let h1: Vec<f64> = (0..h)
            .map(|o| leaky(b1[o] + (0..i).map(|k| w1[o * i + k] * f64::from(x[k])).sum::<f64>()))
            .collect();
        let h2: Vec<f64> = (0..h)
            .map(|o| leaky(b2[o] + (0..h).map(|k| w2[o * h + k] * h1[k]).sum::<f64>()))
            .collect();
        b3[0] + (0..h).map(|k| w3[k] * h2[k]).sum::<f64>()
    }

    #[test]
    fn param_count_and_layout_match_reference_forward() {
        let s = spec(3, 2, 5, 2);
        assert_eq!(s.member_param_count(), 5 * 5 + 5 + 25 + 5 + 5 + 1);
        assert_eq!(s.param_count(), 2 * 66);
        let net = RewardEnsemble::new(s.clone(), 7).unwrap();
        let flat = net.to_flat().unwrap();
        assert_eq!(flat.len(), s.param_count());
        // Init bounds: fc1 uses 1/sqrt(5), fc2 and out 1/sqrt(5) too (hidden = 5).
        assert!(flat.iter().all(|v| v.abs() <= 1.0 / 5f32.sqrt()));
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let n = 4;
        let obs = normal_vec(&mut rng, n * 3);
        let act = normal_vec(&mut rng, n * 2);
        let per = net.member_step_rewards(&obs, &act, n).unwrap();
        let mean = net.step_rewards(&obs, &act, n).unwrap();
        for t in 0..n {
            let x: Vec<f32> = obs[t * 3..t * 3 + 3]
                .iter()
                .chain(&act[t * 2..t * 2 + 2])
                .copied()
                .collect();
            let r0 = reference_reward(&s, &flat, 0, &x);
            let r1 = reference_reward(&s, &flat, 1, &x);
            assert!((f64::from(per[0][t]) - r0).abs() < 1e-5);
            assert!((f64::from(per[1][t]) - r1).abs() < 1e-5);
            assert!((f64::from(mean[t]) - (r0 + r1) / 2.0).abs() < 1e-5);
        }
    }

    #[test]
    fn with_action_squares_a_member_reads_obs_act_and_each_actions_square() {
        // The same flat parameters under a spec with squares on (obs, act) and under a spec
        // without, whose "observation" is (obs, act) and whose "action" is each action squared:
        // the same inputs in the same columns, so the same rewards, on both forwards.
        let (o, k, n) = (5, 3, 300);
        for activation in [RewardActivation::LeakyRelu, RewardActivation::Identity] {
            let squares = RewardNetSpec {
                activation,
                action_squares: true,
                ..spec(o, k, 16, 2)
            };
            let plain = RewardNetSpec {
                activation,
                ..spec(o + k, k, 16, 2)
            };
            assert_eq!(squares.input_dim(), o + 2 * k);
            assert_eq!(squares.param_count(), plain.param_count());
            let flat = RewardEnsemble::new(squares.clone(), 4)
                .unwrap()
                .to_flat()
                .unwrap();
            let a = RewardEnsemble::from_flat(squares, &flat).unwrap();
            let b = RewardEnsemble::from_flat(plain, &flat).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(8);
            let obs = normal_vec(&mut rng, n * o);
            let act = normal_vec(&mut rng, n * k);
            let (mut wide, mut sq) = (Vec::new(), Vec::new());
            for t in 0..n {
                wide.extend_from_slice(&obs[t * o..(t + 1) * o]);
                wide.extend_from_slice(&act[t * k..(t + 1) * k]);
                sq.extend(act[t * k..(t + 1) * k].iter().map(|v| v * v));
            }
            let ra = a.member_step_rewards(&obs, &act, n).unwrap();
            let rb = b.member_step_rewards(&wide, &sq, n).unwrap();
            let ga = a.member_step_rewards_graph(&obs, &act, n).unwrap();
            for m in 0..2 {
                for t in 0..n {
                    let (x, y, g) = (ra[m][t], rb[m][t], ga[m][t]);
                    assert!(
                        (x - y).abs() <= 1e-6 * (1.0 + y.abs()),
                        "{activation:?} {m} {t}: {x} {y}"
                    );
                    assert!(
                        (x - g).abs() <= 1e-5 * (1.0 + g.abs()),
                        "{activation:?} {m} {t}: {x} {g}"
                    );
                }
            }
            // Zeroing the action weights zeroes the squares' too: r(obs) alone.
            let mut zeroed = flat.clone();
            a.spec().zero_action_weights(&mut zeroed);
            let z = RewardEnsemble::from_flat(a.spec().clone(), &zeroed).unwrap();
            let other = normal_vec(&mut rng, n * k);
            assert_eq!(
                z.step_rewards(&obs, &act, n).unwrap(),
                z.step_rewards(&obs, &other, n).unwrap()
            );
        }
    }

    #[test]
    fn plain_step_rewards_equal_the_candle_graph_at_every_robot_size() {
        // The robots' (obs, act) sizes, the default width and two others, row counts around the
        // plain forward's block (256) and a rollout's 2048.
        for (obs_dim, act_dim, hidden, n) in [
            (11, 3, 64, 2048),
            (17, 6, 64, 257),
            (8, 2, 64, 1),
            (105, 8, 64, 300),
            (11, 3, 32, 255),
            (17, 6, 96, 513),
        ] {
            let s = spec(obs_dim, act_dim, hidden, 3);
            let net = RewardEnsemble::new(s.clone(), 9).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(obs_dim as u64);
            let obs = normal_vec(&mut rng, n * obs_dim);
            let act = normal_vec(&mut rng, n * act_dim);
            let plain = net.member_step_rewards(&obs, &act, n).unwrap();
            let graph = net.member_step_rewards_graph(&obs, &act, n).unwrap();
            for (m, graph) in graph.iter().enumerate() {
                assert_eq!(plain[m].len(), n);
                for (t, (p, g)) in plain[m].iter().zip(graph).enumerate() {
                    assert!(
                        (p - g).abs() <= 1e-5 + 1e-5 * g.abs(),
                        "{obs_dim}x{act_dim}, hidden {hidden}, member {m}, row {t}: plain {p} graph {g}"
                    );
                }
            }
        }
    }

    /// `activation = "identity"`: every member is an affine function of its input (on both the
    /// plain forward and candle's graph), r(a x + (1 - a) y) = a r(x) + (1 - a) r(y); the
    /// default LeakyReLU member is not.
    #[test]
    fn an_identity_activation_makes_every_member_affine_in_its_inputs() {
        let (obs_dim, act_dim, n) = (8, 2, 64);
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let x = normal_vec(&mut rng, n * (obs_dim + act_dim));
        let y = normal_vec(&mut rng, n * (obs_dim + act_dim));
        let a = 2.5f32;
        let mix: Vec<f32> = x
            .iter()
            .zip(&y)
            .map(|(x, y)| a * x + (1.0 - a) * y)
            .collect();
        let split = |v: &[f32]| -> (Vec<f32>, Vec<f32>) {
            let (mut o, mut u) = (Vec::new(), Vec::new());
            for row in v.chunks(obs_dim + act_dim) {
                o.extend_from_slice(&row[..obs_dim]);
                u.extend_from_slice(&row[obs_dim..]);
            }
            (o, u)
        };
        let worst_gap = |activation| {
            let s = RewardNetSpec {
                activation,
                ..spec(obs_dim, act_dim, 64, 2)
            };
            let net = RewardEnsemble::new(s, 5).unwrap();
            let mut worst = 0f32;
            for graph in [false, true] {
                let r = |v: &[f32]| {
                    let (o, u) = split(v);
                    if graph {
                        net.member_step_rewards_graph(&o, &u, n).unwrap()
                    } else {
                        net.member_step_rewards(&o, &u, n).unwrap()
                    }
                };
                let (rx, ry, rm) = (r(&x), r(&y), r(&mix));
                for m in 0..2 {
                    for t in 0..n {
                        let want = a * rx[m][t] + (1.0 - a) * ry[m][t];
                        worst = worst.max((rm[m][t] - want).abs() / (1e-3 + want.abs()));
                    }
                }
            }
            worst
        };
        let identity = worst_gap(RewardActivation::Identity);
        assert!(identity < 1e-3, "identity: off affine by {identity}");
        let leaky = worst_gap(RewardActivation::LeakyRelu);
        assert!(leaky > 0.05, "LeakyReLU should not be affine: {leaky}");
    }

    #[test]
    fn seeds_are_deterministic_and_distinct() {
        let s = spec(4, 2, 8, 3);
        let a = RewardEnsemble::new(s.clone(), 3)
            .unwrap()
            .to_flat()
            .unwrap();
        let b = RewardEnsemble::new(s.clone(), 3)
            .unwrap()
            .to_flat()
            .unwrap();
        let c = RewardEnsemble::new(s, 4).unwrap().to_flat().unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
    }

    #[test]
    fn flat_round_trip_gives_identical_rewards() {
        let s = spec(11, 3, 64, 3);
        let net = RewardEnsemble::new(s.clone(), 42).unwrap();
        let copy = RewardEnsemble::from_flat(s.clone(), &net.to_flat().unwrap()).unwrap();
        assert_eq!(copy.spec(), &s);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let obs = normal_vec(&mut rng, 100 * 11);
        let act = normal_vec(&mut rng, 100 * 3);
        let a = net.step_rewards(&obs, &act, 100).unwrap();
        let b = copy.step_rewards(&obs, &act, 100).unwrap();
        assert_eq!(a, b);
        assert_eq!(
            net.member_step_rewards(&obs, &act, 100).unwrap(),
            copy.member_step_rewards(&obs, &act, 100).unwrap()
        );
        assert!(net.step_rewards(&[], &[], 0).unwrap().is_empty());
    }

    #[test]
    fn zeroed_action_weights_make_every_member_blind_to_actions() {
        let s = RewardNetSpec {
            obs_dim: 3,
            act_dim: 2,
            hidden: 8,
            members: 2,
            activation: Default::default(),
            action_squares: false,
        };
        let mut flat = RewardEnsemble::new(s.clone(), 5)
            .unwrap()
            .to_flat()
            .unwrap();
        let before = flat.clone();
        s.zero_action_weights(&mut flat);
        let net = RewardEnsemble::from_flat(s.clone(), &flat).unwrap();
        let obs: Vec<f32> = (0..12).map(|i| (i as f32 * 0.7).sin()).collect();
        let act: Vec<f32> = (0..8).map(|i| (i as f32 * 1.3).cos() * 3.0).collect();
        let a = net.member_step_rewards(&obs, &act, 4).unwrap();
        let b = net.member_step_rewards(&obs, &[0.0; 8], 4).unwrap();
        assert_eq!(a, b);
        // Only the action columns changed: 2 members x 8 rows x 2 inputs.
        let changed = before.iter().zip(&flat).filter(|(x, y)| x != y).count();
        assert_eq!(changed, 2 * 8 * 2);
        let full = RewardEnsemble::from_flat(s, &before).unwrap();
        assert_ne!(full.member_step_rewards(&obs, &act, 4).unwrap(), a);
    }

    #[test]
    fn from_flat_rejects_wrong_length_and_non_finite() {
        let s = spec(2, 1, 4, 2);
        let n = s.param_count();
        let err = RewardEnsemble::from_flat(s.clone(), &vec![0.0; n - 1]).unwrap_err();
        assert!(
            matches!(err, RewardNetError::FlatLength { expected, got, .. } if expected == n && got == n - 1)
        );
        let msg = err.to_string();
        assert!(
            msg.contains(&n.to_string()) && msg.contains(&(n - 1).to_string()),
            "{msg}"
        );
        assert!(RewardEnsemble::from_flat(s.clone(), &vec![0.0; n + 1]).is_err());
        let mut bad = vec![0.0; n];
        bad[3] = f32::NAN;
        assert!(matches!(
            RewardEnsemble::from_flat(s, &bad),
            Err(RewardNetError::NonFiniteParam { index: 3, .. })
        ));
        assert!(matches!(
            RewardEnsemble::new(spec(2, 1, 0, 2), 0),
            Err(RewardNetError::InvalidSpec { .. })
        ));
        assert!(RewardEnsemble::new(spec(2, 1, 4, 0), 0).is_err());
        assert!(RewardEnsemble::new(spec(0, 0, 4, 1), 0).is_err());
        assert!(spec(usize::MAX, 1, 4, 1).validate().is_err());
        assert!(spec(1, 1, usize::MAX, 1).validate().is_err());
    }

    #[test]
    fn step_rewards_validate_inputs() {
        let net = RewardEnsemble::new(spec(3, 2, 4, 2), 0).unwrap();
        assert!(matches!(
            net.step_rewards(&[0.0; 8], &[0.0; 6], 3),
            Err(RewardNetError::Length {
                expected: 9,
                got: 8,
                ..
            })
        ));
        assert!(net.step_rewards(&[0.0; 9], &[0.0; 5], 3).is_err());
        let mut obs = [0.0; 9];
        obs[4] = f32::INFINITY;
        assert!(matches!(
            net.step_rewards(&obs, &[0.0; 6], 3),
            Err(RewardNetError::NonFiniteInput { index: 4, .. })
        ));
        let mut act = [0.0; 6];
        act[0] = f32::NAN;
        assert!(net.member_step_rewards(&[0.0; 9], &act, 3).is_err());
        assert!(net.step_rewards(&[0.0; 9], &[0.0; 6], usize::MAX).is_err());
    }
}

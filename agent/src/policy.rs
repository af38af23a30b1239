//! The actor-critic of CleanRL's `ppo_continuous_action.py`: separate actor and critic MLPs,
//! obs -> hidden -> tanh -> hidden -> tanh -> out, orthogonal init (gain sqrt 2, heads 0.01 for
//! the actor mean and 1 for the value), zero biases, and a state-independent log-std.
//!
//! Parameters are candle `Var`s named by path (`actor.fc1.weight`, ...; PyTorch's `[out, in]`
//! layout), saved and loaded through safetensors. [`ActorSnapshot`] is a plain-Rust copy of the
//! actor for the batch-1 forward of every rollout step, where candle's per-op overhead would cost
//! more than the arithmetic (measured in docs/RESULTS.md).

use candle_core::{DType, Device, Tensor, Var};
use rand::Rng;
use rand_distr::StandardNormal;

use rlhps_shared::fast_tanh;

/// One affine layer: `y = x W^T + b`.
#[derive(Clone)]
pub struct Layer {
    /// `[out, in]`.
    pub weight: Var,
    /// `[out]`.
    pub bias: Var,
}

impl Layer {
    fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        x.matmul(&self.weight.t()?)?.broadcast_add(&self.bias)
    }
}

/// The actor (Gaussian policy) and the critic.
#[derive(Clone)]
pub struct ActorCritic {
    /// Actor hidden layers and mean head.
    pub actor: [Layer; 3],
    /// Critic hidden layers and value head.
    pub critic: [Layer; 3],
    /// `[1, act_dim]`, state-independent log standard deviation.
    pub logstd: Var,
    /// Observation length.
    pub obs_dim: usize,
    /// Action length.
    pub act_dim: usize,
}

/// Orthogonal init as PyTorch's `nn.init.orthogonal_`: QR of a standard-normal matrix (here by
/// modified Gram-Schmidt, whose R has a positive diagonal, so no sign fix is needed), times `gain`.
pub fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut impl Rng) -> Vec<f32> {
    // Work on the tall orientation (m >= n), orthonormalise its n columns.
    let (m, n) = if rows >= cols {
        (rows, cols)
    } else {
        (cols, rows)
    };
    let mut a: Vec<Vec<f64>> = (0..n)
        .map(|_| {
            (0..m)
                .map(|_| rng.sample::<f64, _>(StandardNormal))
                .collect()
        })
        .collect();
    for j in 0..n {
        let (done, rest) = a.split_at_mut(j);
        let col = &mut rest[0];
        for prev in done.iter() {
            let dot: f64 = col.iter().zip(prev).map(|(x, y)| x * y).sum();
            for (x, y) in col.iter_mut().zip(prev) {
                *x -= dot * y;
            }
        }
        let norm = col.iter().map(|x| x * x).sum::<f64>().sqrt();
        for x in col.iter_mut() {
            *x /= norm;
        }
    }
    let mut out = vec![0.0f32; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            // Tall case: column j of Q is a[j]; element (r, c) = Q[r][c] = a[c][r].
            let q = if rows >= cols { a[c][r] } else { a[r][c] };
            out[r * cols + c] = (q * gain) as f32;
        }
    }
    out
}

fn layer(
    name_in: usize,
    name_out: usize,
    gain: f64,
    rng: &mut impl Rng,
) -> candle_core::Result<Layer> {
    let w = orthogonal(name_out, name_in, gain, rng);
    Ok(Layer {
        weight: Var::from_tensor(&Tensor::from_vec(w, (name_out, name_in), &Device::Cpu)?)?,
        bias: Var::zeros(name_out, DType::F32, &Device::Cpu)?,
    })
}

impl ActorCritic {
    /// A freshly initialised actor-critic.
    pub fn new(
        obs_dim: usize,
        act_dim: usize,
        hidden: usize,
        rng: &mut impl Rng,
    ) -> candle_core::Result<Self> {
        let sqrt2 = std::f64::consts::SQRT_2;
        // CleanRL builds the critic first, then the actor.
        let critic = [
            layer(obs_dim, hidden, sqrt2, rng)?,
            layer(hidden, hidden, sqrt2, rng)?,
            layer(hidden, 1, 1.0, rng)?,
        ];
        let actor = [
            layer(obs_dim, hidden, sqrt2, rng)?,
            layer(hidden, hidden, sqrt2, rng)?,
            layer(hidden, act_dim, 0.01, rng)?,
        ];
        Ok(Self {
            actor,
            critic,
            logstd: Var::zeros((1, act_dim), DType::F32, &Device::Cpu)?,
            obs_dim,
            act_dim,
        })
    }

    /// Sets every action dimension's log standard deviation to `value` (`agent.ppo.init_logstd`).
    pub fn set_logstd(&self, value: f32) -> candle_core::Result<()> {
        self.logstd
            .set(&Tensor::full(value, (1, self.act_dim), &Device::Cpu)?)
    }

    /// Every parameter with its safetensors name, in a fixed order.
    pub fn named_vars(&self) -> Vec<(String, &Var)> {
        let mut out = Vec::new();
        for (net, layers) in [("actor", &self.actor), ("critic", &self.critic)] {
            for (name, l) in ["fc1", "fc2", "out"].iter().zip(layers.iter()) {
                out.push((format!("{net}.{name}.weight"), &l.weight));
                out.push((format!("{net}.{name}.bias"), &l.bias));
            }
        }
        out.push(("actor.logstd".to_string(), &self.logstd));
        out
    }

    /// The actor's parameters (the policy loss touches only these).
    pub fn actor_vars(&self) -> Vec<&Var> {
        let mut v: Vec<&Var> = self
            .actor
            .iter()
            .flat_map(|l| [&l.weight, &l.bias])
            .collect();
        v.push(&self.logstd);
        v
    }

    /// The critic's parameters.
    pub fn critic_vars(&self) -> Vec<&Var> {
        self.critic
            .iter()
            .flat_map(|l| [&l.weight, &l.bias])
            .collect()
    }

    fn mlp(layers: &[Layer; 3], x: &Tensor) -> candle_core::Result<Tensor> {
        let h = fast_tanh::tanh(&layers[0].forward(x)?)?;
        let h = fast_tanh::tanh(&layers[1].forward(&h)?)?;
        layers[2].forward(&h)
    }

    /// Action means, `[batch, act_dim]`.
    pub fn actor_mean(&self, obs: &Tensor) -> candle_core::Result<Tensor> {
        Self::mlp(&self.actor, obs)
    }

    /// Values, `[batch]`.
    pub fn value(&self, obs: &Tensor) -> candle_core::Result<Tensor> {
        Self::mlp(&self.critic, obs)?.squeeze(1)
    }

    /// Log-probabilities of `actions` under the policy at `obs`, summed over action dims, `[batch]`.
    pub fn log_prob(&self, obs: &Tensor, actions: &Tensor) -> candle_core::Result<Tensor> {
        let mean = self.actor_mean(obs)?;
        let logstd = self.logstd.as_tensor();
        // log N(a; mu, sigma) = -(a - mu)^2 / (2 sigma^2) - log sigma - log sqrt(2 pi)
        let inv_var = (logstd * -2.0)?.exp()?;
        let z2 = actions.sub(&mean)?.sqr()?.broadcast_mul(&inv_var)?;
        let per_dim = (z2 * -0.5)?.broadcast_sub(logstd)?;
        let log_sqrt_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
        (per_dim.sum(1)? - log_sqrt_2pi * self.act_dim as f64)?.contiguous()
    }

    /// A plain-Rust copy of the actor for rollouts.
    pub fn snapshot(&self) -> candle_core::Result<ActorSnapshot> {
        let mut layers = Vec::new();
        for l in &self.actor {
            let (out, inp) = l.weight.dims2()?;
            layers.push((
                l.weight.flatten_all()?.to_vec1::<f32>()?,
                l.bias.to_vec1::<f32>()?,
                inp,
                out,
            ));
        }
        let logstd: Vec<f32> = self.logstd.flatten_all()?.to_vec1()?;
        Ok(ActorSnapshot {
            layers,
            std: logstd.iter().map(|l| l.exp()).collect(),
            logstd,
            buf: [Vec::new(), Vec::new()],
        })
    }
}

/// The actor as plain vectors: batch-1 forward and sampling for the rollout loop.
pub struct ActorSnapshot {
    layers: Vec<(Vec<f32>, Vec<f32>, usize, usize)>,
    logstd: Vec<f32>,
    std: Vec<f32>,
    buf: [Vec<f32>; 2],
}

impl ActorSnapshot {
    /// The action mean at `obs` into `mean`.
    pub fn mean(&mut self, obs: &[f32], mean: &mut [f32]) {
        let [a, b] = &mut self.buf;
        a.clear();
        a.extend_from_slice(obs);
        let last = self.layers.len() - 1;
        for (i, (w, bias, inp, out)) in self.layers.iter().enumerate() {
            debug_assert_eq!(a.len(), *inp);
            b.resize(*out, 0.0);
            rlhps_shared::kernels::matvec(w, a, bias, b);
            if i < last {
                for x in b.iter_mut() {
                    *x = fast_tanh::tanh_f32(*x);
                }
            }
            std::mem::swap(a, b);
        }
        mean.copy_from_slice(a);
    }

    /// Samples an action at `obs` (unclipped, as CleanRL stores it) and returns its log-probability.
    pub fn sample(&mut self, obs: &[f32], action: &mut [f32], rng: &mut impl Rng) -> f32 {
        self.mean(obs, action);
        let log_sqrt_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        let mut logp = 0.0;
        for ((a, &s), &ls) in action.iter_mut().zip(&self.std).zip(&self.logstd) {
            let eps: f32 = rng.sample(StandardNormal);
            *a += s * eps;
            logp += -0.5 * eps * eps - ls - log_sqrt_2pi;
        }
        logp
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn orthogonal_rows_or_columns_are_orthonormal() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        for (rows, cols) in [(64, 11), (3, 64), (64, 64)] {
            let w = orthogonal(rows, cols, 2.0, &mut rng);
            // The shorter side's vectors (columns of a tall matrix, rows of a wide one).
            let (m, n) = (rows.min(cols), rows.max(cols));
            let get = |j: usize, i: usize| {
                if rows >= cols {
                    w[i * cols + j]
                } else {
                    w[j * cols + i]
                }
            };
            for j in 0..m {
                for k in 0..m {
                    let dot: f32 = (0..n).map(|i| get(j, i) * get(k, i)).sum();
                    let want = if j == k { 4.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-4, "{rows}x{cols} ({j},{k}) {dot}");
                }
            }
        }
    }

    #[test]
    fn snapshot_matches_candle_forward_and_log_prob() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let ac = ActorCritic::new(11, 3, 64, &mut rng).unwrap();
        // Make the head non-trivial and the std non-unit.
        ac.actor[2]
            .weight
            .set(
                &Tensor::from_vec(orthogonal(3, 64, 1.0, &mut rng), (3, 64), &Device::Cpu).unwrap(),
            )
            .unwrap();
        ac.logstd
            .set(&Tensor::new(&[[-0.5f32, 0.1, 0.3]], &Device::Cpu).unwrap())
            .unwrap();
        let obs: Vec<f32> = (0..11).map(|i| (i as f32 * 0.37).sin() * 2.0).collect();
        let mut snap = ac.snapshot().unwrap();
        let mut mean = [0.0f32; 3];
        snap.mean(&obs, &mut mean);
        let t = Tensor::from_slice(&obs, (1, 11), &Device::Cpu).unwrap();
        let want: Vec<f32> = ac
            .actor_mean(&t)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        for (a, b) in mean.iter().zip(&want) {
            assert!((a - b).abs() < 1e-5, "{mean:?} vs {want:?}");
        }
        let mut action = [0.0f32; 3];
        let logp = snap.sample(&obs, &mut action, &mut rng);
        let a = Tensor::from_slice(&action, (1, 3), &Device::Cpu).unwrap();
        let lp: Vec<f32> = ac.log_prob(&t, &a).unwrap().to_vec1().unwrap();
        assert!((lp[0] - logp).abs() < 1e-4, "{} vs {logp}", lp[0]);
    }
}

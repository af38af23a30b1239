//! PPO's two losses as single candle ops with hand-written gradients.
//!
//! Written op by op, the Gaussian log-probability, ratio, clipped surrogate and clipped value loss
//! are ~30 tiny candle ops forward and ~60 backward per minibatch, each paying allocation and
//! dispatch overhead that dwarfs the arithmetic at minibatch 64. Here each loss is one op: the
//! forward and its gradient run as plain loops. `ppo::tests` checks both against the op-by-op
//! autograd versions.
//!
//! - [`policy_loss`]: `mean(max(-A r, -A clamp(r, 1-c, 1+c)))` with
//!   `r = exp(log N(a; mu, exp(logstd)) - old_logprob)`, differentiable in `mu` and `logstd`.
//! - [`value_loss`]: `0.5 mean(max((v-R)^2, (v_old + clamp(v - v_old, -c, c) - R)^2))`
//!   (or the unclipped `0.5 mean((v-R)^2)`), differentiable in `v`.

use std::sync::{Arc, Mutex};

use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor};

/// Ratio diagnostics of the last forward of a [`policy_loss`] (CleanRL's logged values).
#[derive(Debug, Clone, Copy, Default)]
pub struct RatioStats {
    /// `mean(-logratio)`.
    pub old_approx_kl: f64,
    /// `mean((ratio - 1) - logratio)`.
    pub approx_kl: f64,
    /// Samples whose ratio lay outside `[1 - c, 1 + c]`.
    pub clipped: usize,
}

fn slice<'a>(s: &'a CpuStorage, l: &Layout, what: &str) -> Result<&'a [f32]> {
    let data = match s {
        CpuStorage::F32(d) => d,
        _ => candle_core::bail!("{what} must be f32"),
    };
    match l.contiguous_offsets() {
        Some((a, b)) => Ok(&data[a..b]),
        None => candle_core::bail!("{what} must be contiguous"),
    }
}

const LOG_SQRT_2PI: f32 = 0.918_938_5;

/// The clipped surrogate of one minibatch over borrowed slices: what the candle op and the
/// plain-Rust update ([`crate::minibatch`]) both compute.
pub struct PolicyTerms<'a> {
    /// `[B * A]`, as sampled (unclipped).
    pub actions: &'a [f32],
    /// `[B]`, the log-probabilities at sampling time.
    pub old_logprob: &'a [f32],
    /// `[B]`, normalised advantages.
    pub adv: &'a [f32],
    /// Action length `A`.
    pub act_dim: usize,
    /// PPO's clip coefficient.
    pub clip: f32,
}

impl PolicyTerms<'_> {
    /// Per-sample `(logratio, ratio, unclipped term active)`.
    fn ratios<'s>(
        &'s self,
        mean: &'s [f32],
        logstd: &'s [f32],
    ) -> impl Iterator<Item = (f32, f32, bool)> + 's {
        let inv_var: Vec<f32> = logstd.iter().map(|l| (-2.0 * l).exp()).collect();
        let logstd_sum: f32 = logstd.iter().sum();
        let k = self.act_dim as f32;
        (0..self.adv.len()).map(move |i| {
            let row = i * self.act_dim..(i + 1) * self.act_dim;
            let z2: f32 = self.actions[row.clone()]
                .iter()
                .zip(&mean[row])
                .zip(&inv_var)
                .map(|((a, m), iv)| (a - m) * (a - m) * iv)
                .sum();
            let newlogprob = -0.5 * z2 - logstd_sum - k * LOG_SQRT_2PI;
            let logratio = newlogprob - self.old_logprob[i];
            let ratio = logratio.exp();
            let pg1 = -self.adv[i] * ratio;
            let pg2 = -self.adv[i] * ratio.clamp(1.0 - self.clip, 1.0 + self.clip);
            (logratio, ratio, pg1 >= pg2)
        })
    }

    /// The loss (mean over the minibatch) and its ratio diagnostics.
    pub fn value(&self, mean: &[f32], logstd: &[f32]) -> (f32, RatioStats) {
        let b = self.adv.len() as f64;
        let mut loss = 0.0f64;
        let mut stats = RatioStats::default();
        for (i, (logratio, ratio, _)) in self.ratios(mean, logstd).enumerate() {
            let pg1 = -self.adv[i] * ratio;
            let pg2 = -self.adv[i] * ratio.clamp(1.0 - self.clip, 1.0 + self.clip);
            loss += f64::from(pg1.max(pg2));
            stats.old_approx_kl -= f64::from(logratio);
            stats.approx_kl += f64::from(ratio - 1.0 - logratio);
            stats.clipped += usize::from((ratio - 1.0).abs() > self.clip);
        }
        stats.old_approx_kl /= b;
        stats.approx_kl /= b;
        ((loss / b) as f32, stats)
    }

    /// `g_out` times the loss's gradient in `mean` (`[B * A]`) and `logstd` (`[A]`), written
    /// over `d_mean` and `d_logstd`.
    pub fn gradient(
        &self,
        mean: &[f32],
        logstd: &[f32],
        g_out: f32,
        d_mean: &mut [f32],
        d_logstd: &mut [f32],
    ) {
        let b = self.adv.len() as f32;
        let inv_var: Vec<f32> = logstd.iter().map(|l| (-2.0 * l).exp()).collect();
        d_mean.fill(0.0);
        d_logstd.fill(0.0);
        for (i, (_, ratio, unclipped_active)) in self.ratios(mean, logstd).enumerate() {
            // dL/dr: -A/B where the unclipped term is active (inside the clip range the two
            // terms are equal and the clamp passes the gradient), 0 where the clamp binds.
            if !unclipped_active {
                continue;
            }
            let g = g_out * (-self.adv[i] / b) * ratio; // dL/dlogprob
            for k in 0..self.act_dim {
                let j = i * self.act_dim + k;
                let diff = self.actions[j] - mean[j];
                d_mean[j] += g * diff * inv_var[k];
                d_logstd[k] += g * (diff * diff * inv_var[k] - 1.0);
            }
        }
    }
}

struct PolicyLoss {
    actions: Vec<f32>,
    old_logprob: Vec<f32>,
    adv: Vec<f32>,
    act_dim: usize,
    clip: f32,
    stats: Arc<Mutex<RatioStats>>,
}

impl PolicyLoss {
    fn terms(&self) -> PolicyTerms<'_> {
        PolicyTerms {
            actions: &self.actions,
            old_logprob: &self.old_logprob,
            adv: &self.adv,
            act_dim: self.act_dim,
            clip: self.clip,
        }
    }
}

impl CustomOp2 for PolicyLoss {
    fn name(&self) -> &'static str {
        "ppo-policy-loss"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let (mean, logstd) = (slice(s1, l1, "mean")?, slice(s2, l2, "logstd")?);
        let (loss, stats) = self.terms().value(mean, logstd);
        if let Ok(mut s) = self.stats.lock() {
            *s = stats;
        }
        Ok((CpuStorage::F32(vec![loss]), Shape::from(())))
    }

    fn bwd(
        &self,
        mean: &Tensor,
        logstd: &Tensor,
        _res: &Tensor,
        grad_res: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let g_out = grad_res.to_scalar::<f32>()?;
        let mean_v: Vec<f32> = mean.flatten_all()?.to_vec1()?;
        let logstd_v: Vec<f32> = logstd.flatten_all()?.to_vec1()?;
        let mut d_mean = vec![0.0f32; mean_v.len()];
        let mut d_logstd = vec![0.0f32; logstd_v.len()];
        self.terms()
            .gradient(&mean_v, &logstd_v, g_out, &mut d_mean, &mut d_logstd);
        Ok((
            Some(Tensor::from_vec(d_mean, mean.shape(), mean.device())?),
            Some(Tensor::from_vec(d_logstd, logstd.shape(), logstd.device())?),
        ))
    }
}

/// The clipped surrogate loss of a minibatch (scalar), differentiable in `mean` `[B, A]` and
/// `logstd` `[1, A]`; the ratio diagnostics of the forward are written to `stats`.
#[allow(clippy::too_many_arguments)]
pub fn policy_loss(
    mean: &Tensor,
    logstd: &Tensor,
    actions: &[f32],
    old_logprob: &[f32],
    adv: &[f32],
    clip: f32,
    stats: &Arc<Mutex<RatioStats>>,
) -> Result<Tensor> {
    let (b, act_dim) = mean.dims2()?;
    if actions.len() != b * act_dim || old_logprob.len() != b || adv.len() != b {
        candle_core::bail!("policy_loss: minibatch parts disagree in size");
    }
    mean.apply_op2(
        logstd,
        PolicyLoss {
            actions: actions.to_vec(),
            old_logprob: old_logprob.to_vec(),
            adv: adv.to_vec(),
            act_dim,
            clip,
            stats: Arc::clone(stats),
        },
    )
}

/// The (clipped, when `clip` is `Some`) value loss of one minibatch over borrowed slices.
pub struct ValueTerms<'a> {
    /// `[B]`, the returns (targets).
    pub returns: &'a [f32],
    /// `[B]`, the values at rollout time.
    pub old_values: &'a [f32],
    /// The clip of the value change, or `None` for the plain squared error.
    pub clip: Option<f32>,
}

impl ValueTerms<'_> {
    /// Per-sample `(loss term, dterm/dv / 2)`.
    fn terms<'s>(&'s self, v: &'s [f32]) -> impl Iterator<Item = (f32, f32)> + 's {
        v.iter()
            .zip(self.returns)
            .zip(self.old_values)
            .map(move |((&v, &r), &old)| {
                let unclipped = (v - r) * (v - r);
                match self.clip {
                    None => (unclipped, v - r),
                    Some(c) => {
                        let delta = v - old;
                        let v_clipped = old + delta.clamp(-c, c);
                        let clipped = (v_clipped - r) * (v_clipped - r);
                        if unclipped >= clipped {
                            (unclipped, v - r)
                        } else {
                            // The clamp passes the gradient only strictly inside its range.
                            let inside = if delta.abs() < c { 1.0 } else { 0.0 };
                            (clipped, (v_clipped - r) * inside)
                        }
                    }
                }
            })
    }

    /// `0.5 mean(term)`.
    pub fn value(&self, v: &[f32]) -> f32 {
        let sum: f64 = self.terms(v).map(|(t, _)| f64::from(t)).sum();
        (0.5 * sum / v.len() as f64) as f32
    }

    /// `g_out` times the loss's gradient in `v`, written over `d_v`.
    pub fn gradient(&self, v: &[f32], g_out: f32, d_v: &mut [f32]) {
        let b = v.len() as f32;
        for (d, (_, g)) in d_v.iter_mut().zip(self.terms(v)) {
            *d = g_out * g / b;
        }
    }
}

struct ValueLoss {
    returns: Vec<f32>,
    old_values: Vec<f32>,
    clip: Option<f32>,
}

impl ValueLoss {
    fn terms(&self) -> ValueTerms<'_> {
        ValueTerms {
            returns: &self.returns,
            old_values: &self.old_values,
            clip: self.clip,
        }
    }
}

impl CustomOp1 for ValueLoss {
    fn name(&self) -> &'static str {
        "ppo-value-loss"
    }

    fn cpu_fwd(&self, s: &CpuStorage, l: &Layout) -> Result<(CpuStorage, Shape)> {
        let v = slice(s, l, "value")?;
        Ok((
            CpuStorage::F32(vec![self.terms().value(v)]),
            Shape::from(()),
        ))
    }

    fn bwd(&self, arg: &Tensor, _res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        let g_out = grad_res.to_scalar::<f32>()?;
        let v: Vec<f32> = arg.flatten_all()?.to_vec1()?;
        let mut grad = vec![0.0f32; v.len()];
        self.terms().gradient(&v, g_out, &mut grad);
        Ok(Some(Tensor::from_vec(grad, arg.shape(), arg.device())?))
    }
}

/// The (clipped, when `clip` is `Some`) value loss of a minibatch (scalar), differentiable in
/// `value` `[B]`.
pub fn value_loss(
    value: &Tensor,
    returns: &[f32],
    old_values: &[f32],
    clip: Option<f32>,
) -> Result<Tensor> {
    if value.elem_count() != returns.len() || returns.len() != old_values.len() {
        candle_core::bail!("value_loss: minibatch parts disagree in size");
    }
    value.apply_op1(ValueLoss {
        returns: returns.to_vec(),
        old_values: old_values.to_vec(),
        clip,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::policy::ActorCritic;
    use candle_core::{Device, Var};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The op-by-op losses, as CleanRL writes them, through candle's autograd.
    #[allow(clippy::too_many_arguments)]
    fn reference(
        ac: &ActorCritic,
        obs: &Tensor,
        actions: &Tensor,
        old_logprob: &Tensor,
        adv: &Tensor,
        returns: &Tensor,
        old_values: &Tensor,
        clip: f32,
    ) -> Result<(Tensor, Tensor)> {
        let newlogprob = ac.log_prob(obs, actions)?;
        let ratio = (&newlogprob - old_logprob)?.exp()?;
        let pg_loss1 = (adv.neg()? * &ratio)?;
        let pg_loss2 = (adv.neg()? * ratio.clamp(1.0 - clip, 1.0 + clip)?)?;
        let pg_loss = pg_loss1.maximum(&pg_loss2)?.mean_all()?;
        let newvalue = ac.value(obs)?;
        let v_loss_unclipped = (&newvalue - returns)?.sqr()?;
        let v_clipped = (old_values + (&newvalue - old_values)?.clamp(-clip, clip)?)?;
        let v_loss_clipped = (v_clipped - returns)?.sqr()?;
        let v_loss = (v_loss_unclipped.maximum(&v_loss_clipped)?.mean_all()? * 0.5)?;
        Ok((pg_loss, v_loss))
    }

    #[test]
    fn fused_losses_and_gradients_match_the_op_by_op_form() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (b, obs_dim, act_dim) = (64, 11, 3);
        let ac = ActorCritic::new(obs_dim, act_dim, 64, &mut rng).unwrap();
        ac.logstd
            .set(&Tensor::new(&[[-0.3f32, 0.2, 0.0]], &Device::Cpu).unwrap())
            .unwrap();
        let rand_vec = |n: usize, s: f32, rng: &mut ChaCha8Rng| -> Vec<f32> {
            (0..n).map(|_| rng.random_range(-s..s)).collect()
        };
        let obs_v = rand_vec(b * obs_dim, 2.0, &mut rng);
        let act_v = rand_vec(b * act_dim, 1.5, &mut rng);
        let dev = Device::Cpu;
        let obs = Tensor::from_slice(&obs_v, (b, obs_dim), &dev).unwrap();
        let actions = Tensor::from_slice(&act_v, (b, act_dim), &dev).unwrap();
        // Old log-probs off by up to +-0.6, so many ratios fall outside [0.8, 1.2] on both sides.
        let lp: Vec<f32> = ac.log_prob(&obs, &actions).unwrap().to_vec1().unwrap();
        let shift = rand_vec(b, 0.6, &mut rng);
        let old_lp: Vec<f32> = lp.iter().zip(&shift).map(|(l, s)| l + s).collect();
        let adv_v = rand_vec(b, 1.0, &mut rng);
        let v_now: Vec<f32> = ac.value(&obs).unwrap().to_vec1().unwrap();
        let ret_v = rand_vec(b, 1.0, &mut rng);
        let old_v: Vec<f32> = v_now
            .iter()
            .zip(rand_vec(b, 0.5, &mut rng))
            .map(|(v, d)| v + d)
            .collect();
        let t1 = |v: &[f32]| Tensor::from_slice(v, b, &dev).unwrap();
        let clip = 0.2;

        let (pg_ref, v_ref) = reference(
            &ac,
            &obs,
            &actions,
            &t1(&old_lp),
            &t1(&adv_v),
            &t1(&ret_v),
            &t1(&old_v),
            clip,
        )
        .unwrap();
        let loss_ref = (&pg_ref + (&v_ref * 0.5).unwrap()).unwrap();
        let g_ref = loss_ref.backward().unwrap();

        let stats = Arc::new(Mutex::new(RatioStats::default()));
        let mean = ac.actor_mean(&obs).unwrap();
        let pg = policy_loss(
            &mean,
            ac.logstd.as_tensor(),
            &act_v,
            &old_lp,
            &adv_v,
            clip,
            &stats,
        )
        .unwrap();
        let vl = value_loss(&ac.value(&obs).unwrap(), &ret_v, &old_v, Some(clip)).unwrap();
        let loss = (&pg + (&vl * 0.5).unwrap()).unwrap();
        let g = loss.backward().unwrap();

        let close = |a: f32, b: f32| (a - b).abs() <= 1e-5 + 1e-4 * b.abs();
        assert!(close(pg.to_scalar().unwrap(), pg_ref.to_scalar().unwrap()));
        assert!(close(vl.to_scalar().unwrap(), v_ref.to_scalar().unwrap()));
        let s = *stats.lock().unwrap();
        assert!(s.clipped > 10 && s.clipped < 60, "clipped {}", s.clipped);
        let vars: Vec<(String, &Var)> = ac.named_vars();
        for (name, var) in vars {
            let a: Vec<f32> = g
                .get(var.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            let r: Vec<f32> = g_ref
                .get(var.as_tensor())
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1()
                .unwrap();
            for (x, y) in a.iter().zip(&r) {
                assert!(close(*x, *y), "{name}: {x} vs {y}");
            }
        }

        // Unclipped value loss: 0.5 mean((v - R)^2) and gradient (v - R) / B.
        let v = Var::new(v_now.as_slice(), &dev).unwrap();
        let l = value_loss(v.as_tensor(), &ret_v, &old_v, None).unwrap();
        let want: f32 = v_now
            .iter()
            .zip(&ret_v)
            .map(|(a, r)| 0.5 * (a - r) * (a - r))
            .sum::<f32>()
            / b as f32;
        assert!(close(l.to_scalar().unwrap(), want));
        let gv: Vec<f32> = l
            .backward()
            .unwrap()
            .get(v.as_tensor())
            .unwrap()
            .to_vec1()
            .unwrap();
        for ((gx, a), r) in gv.iter().zip(&v_now).zip(&ret_v) {
            assert!(close(*gx, (a - r) / b as f32));
        }
    }
}

//! One PPO update: `update_epochs` passes over shuffled minibatches of the rollout, the clipped
//! surrogate and the clipped value loss, Adam on the flat parameters (the plain-Rust engine,
//! `crate::minibatch`), or the same maths as a candle graph (`UpdateEngine::Candle`, kept for
//! `bench ppo`'s side-by-side timing and the equality tests).

use super::*;

impl Trainer {
    pub(super) fn update(&mut self, lr: f64) -> anyhow::Result<UpdateStats> {
        let ppo = self.config.agent.ppo.clone();
        let (obs_dim, act_dim) = (self.env.obs_dim(), self.env.act_dim());
        let n = self.buffer.len();
        let mb_size = ppo.minibatch_size();
        let vars: Vec<Var> = self
            .policy
            .named_vars()
            .into_iter()
            .map(|(_, v)| v.clone())
            .collect();
        let var_refs: Vec<&Var> = vars.iter().collect();
        let mut b_inds: Vec<usize> = (0..n).collect();
        let mut stats = UpdateStats::default();
        let (mut clipped, mut counted) = (0usize, 0usize);
        let mut workspace = Workspace::new(obs_dim, act_dim, ppo.hidden);
        let coefficients = Coefficients {
            clip: ppo.clip_coef as f32,
            clip_vloss: ppo.clip_vloss,
            vf_coef: ppo.vf_coef as f32,
            ent_coef: ppo.ent_coef as f32,
        };
        let (mut mb_obs, mut mb_actions) = (
            Vec::with_capacity(mb_size * obs_dim),
            Vec::with_capacity(mb_size * act_dim),
        );
        let (mut mb_logprobs, mut mb_adv, mut mb_returns, mut mb_values) =
            (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        for _epoch in 0..ppo.update_epochs {
            b_inds.shuffle(&mut self.shuffle_rng);
            for mb_inds in b_inds.chunks(mb_size) {
                // TRY NOT TO MODIFY: gather the minibatch.
                mb_obs.clear();
                mb_actions.clear();
                mb_logprobs.clear();
                mb_adv.clear();
                mb_returns.clear();
                mb_values.clear();
                for &i in mb_inds {
                    mb_obs.extend_from_slice(&self.buffer.obs[i * obs_dim..(i + 1) * obs_dim]);
                    mb_actions
                        .extend_from_slice(&self.buffer.actions[i * act_dim..(i + 1) * act_dim]);
                    mb_logprobs.push(self.buffer.logprobs[i]);
                    mb_adv.push(self.buffer.advantages[i]);
                    mb_returns.push(self.buffer.returns[i]);
                    mb_values.push(self.buffer.values[i]);
                }
                if ppo.norm_adv {
                    // Per-minibatch normalisation with torch's unbiased std.
                    let m = mb_adv.len() as f32;
                    let mean = mb_adv.iter().sum::<f32>() / m;
                    let std =
                        (mb_adv.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / (m - 1.0)).sqrt();
                    for a in mb_adv.iter_mut() {
                        *a = (*a - mean) / (std + 1e-8);
                    }
                }
                let b = mb_inds.len();

                // ALGO LOGIC: the clipped surrogate and the (clipped) value loss, forward and
                // backward through both networks in plain Rust (`minibatch.rs`; equal to the
                // candle graph's losses and gradients in its tests), then Adam.
                let mb = Minibatch {
                    obs: &mb_obs,
                    actions: &mb_actions,
                    logprobs: &mb_logprobs,
                    advantages: &mb_adv,
                    returns: &mb_returns,
                    values: &mb_values,
                };
                let (losses, step) = match self.engine {
                    UpdateEngine::Plain => {
                        let losses = workspace.step(self.adam.params(), &mb, coefficients);
                        let step = self.adam.step_flat(&workspace.grads, lr, ppo.max_grad_norm);
                        (losses, step)
                    }
                    UpdateEngine::Candle => {
                        self.candle_minibatch(&mb, coefficients, lr, &var_refs)?
                    }
                };

                // Diagnostics, as CleanRL logs them.
                clipped += losses.ratio.clipped;
                counted += b;
                stats.old_approx_kl = losses.ratio.old_approx_kl;
                stats.approx_kl = losses.ratio.approx_kl;
                stats.policy_loss = f64::from(losses.policy);
                stats.value_loss = f64::from(losses.value);
                stats.grad_norm = step.grad_norm;
            }
        }
        self.adam.write_back(&var_refs)?;
        stats.entropy = self.entropy()?;
        stats.clipfrac = clipped as f64 / counted.max(1) as f64;
        stats.explained_variance = explained_variance(&self.buffer.values, &self.buffer.returns);
        Ok(stats)
    }

    /// One minibatch through candle's autograd, then [`Adam::step`] (which writes the `Var`s).
    fn candle_minibatch(
        &mut self,
        mb: &Minibatch<'_>,
        c: Coefficients,
        lr: f64,
        vars: &[&Var],
    ) -> anyhow::Result<(Losses, StepStats)> {
        use candle_core::{Device, Tensor};
        let (obs_dim, act_dim) = (self.env.obs_dim(), self.env.act_dim());
        let rows = mb.advantages.len();
        let obs = Tensor::from_slice(mb.obs, (rows, obs_dim), &Device::Cpu)?;
        let ratio = std::sync::Arc::new(std::sync::Mutex::new(RatioStats::default()));
        let mean = self.policy.actor_mean(&obs)?;
        let logstd = self.policy.logstd.as_tensor();
        let pg = loss::policy_loss(
            &mean,
            logstd,
            mb.actions,
            mb.logprobs,
            mb.advantages,
            c.clip,
            &ratio,
        )?;
        let v = loss::value_loss(
            &self.policy.value(&obs)?,
            mb.returns,
            mb.values,
            c.clip_vloss.then_some(c.clip),
        )?;
        let mut total = (&pg + (&v * f64::from(c.vf_coef))?)?;
        if c.ent_coef != 0.0 {
            let ent = (logstd.sum_all()? + entropy_const(act_dim))?;
            total = (total - (ent * f64::from(c.ent_coef))?)?;
        }
        let grads = total.backward()?;
        let step = self
            .adam
            .step(vars, &grads, lr, self.config.agent.ppo.max_grad_norm)?;
        let ratio = ratio.lock().map(|g| *g).unwrap_or_default();
        Ok((
            Losses {
                policy: pg.to_scalar()?,
                value: v.to_scalar()?,
                ratio,
            },
            step,
        ))
    }
}

//! PyTorch's `Adam` (no weight decay) with `clip_grad_norm_` over all parameters, stepped in
//! plain Rust on the flattened gradients: one pass per parameter instead of the dozen candle ops
//! per parameter an op-by-op optimiser would cost on tiny tensors.

use candle_core::{Tensor, Var, backprop::GradStore};

/// Adam state for a fixed list of parameters. It keeps a plain copy of the parameters (written
/// back to the `Var`s after every step), so call [`Adam::resync`] after changing them elsewhere.
pub struct Adam {
    /// The parameters as last written, flattened.
    params: Vec<Vec<f32>>,
    /// First-moment estimates, one per parameter, flattened.
    pub m: Vec<Vec<f32>>,
    /// Second-moment estimates.
    pub v: Vec<Vec<f32>>,
    /// Steps taken (for bias correction).
    pub t: u64,
    /// beta1, beta2 (0.9, 0.999 as PyTorch).
    pub betas: (f64, f64),
    /// Denominator epsilon (CleanRL: 1e-5).
    pub eps: f64,
}

/// What one optimiser step saw.
#[derive(Debug, Clone, Copy)]
pub struct StepStats {
    /// Global L2 norm of the gradient before clipping.
    pub grad_norm: f64,
}

impl Adam {
    /// Zero state for `vars`.
    pub fn new(vars: &[&Var], eps: f64) -> candle_core::Result<Self> {
        let zeros = || vars.iter().map(|v| vec![0.0f32; v.elem_count()]).collect();
        Ok(Self {
            params: Self::read(vars)?,
            m: zeros(),
            v: zeros(),
            t: 0,
            betas: (0.9, 0.999),
            eps,
        })
    }

    fn read(vars: &[&Var]) -> candle_core::Result<Vec<Vec<f32>>> {
        vars.iter()
            .map(|v| v.flatten_all()?.to_vec1::<f32>())
            .collect()
    }

    /// Re-reads the parameters (after a checkpoint was loaded into the `Var`s).
    pub fn resync(&mut self, vars: &[&Var]) -> candle_core::Result<()> {
        self.params = Self::read(vars)?;
        Ok(())
    }

    /// Clips the gradients of `vars` to a global norm of `max_norm` (as `clip_grad_norm_`, with
    /// its 1e-6) and takes one Adam step of size `lr`.
    pub fn step(
        &mut self,
        vars: &[&Var],
        grads: &GradStore,
        lr: f64,
        max_norm: f64,
    ) -> candle_core::Result<StepStats> {
        let mut flat: Vec<Vec<f32>> = Vec::with_capacity(vars.len());
        for v in vars {
            let g = match grads.get(v.as_tensor()) {
                Some(g) => g.flatten_all()?.to_vec1::<f32>()?,
                None => vec![0.0; v.elem_count()],
            };
            flat.push(g);
        }
        let grad_norm = flat
            .iter()
            .flat_map(|g| g.iter())
            .map(|&x| f64::from(x) * f64::from(x))
            .sum::<f64>()
            .sqrt();
        let clip = (max_norm / (grad_norm + 1e-6)).min(1.0) as f32;
        self.t += 1;
        let (b1, b2) = self.betas;
        let bc1 = 1.0 - b1.powi(self.t as i32);
        let bc2_sqrt = (1.0 - b2.powi(self.t as i32)).sqrt();
        let step_size = (lr / bc1) as f32;
        let (b1, b2, eps, bc2_sqrt) = (b1 as f32, b2 as f32, self.eps as f32, bc2_sqrt as f32);
        for (i, v) in vars.iter().enumerate() {
            let p = &mut self.params[i];
            let (m, s) = (&mut self.m[i], &mut self.v[i]);
            for (((p, g), m), s) in p
                .iter_mut()
                .zip(&flat[i])
                .zip(m.iter_mut())
                .zip(s.iter_mut())
            {
                let g = g * clip;
                *m = b1 * *m + (1.0 - b1) * g;
                *s = b2 * *s + (1.0 - b2) * g * g;
                *p -= step_size * *m / (s.sqrt() / bc2_sqrt + eps);
            }
            v.set(&Tensor::from_slice(p, v.shape(), v.device())?)?;
        }
        Ok(StepStats { grad_norm })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn matches_torch_adam_with_clipping() {
        // The same three steps written out by hand (PyTorch's Adam formulas, float64):
        //   g1 = clip(2p) with p = [1, -2] -> 0.5 * [1, -2] / sqrt(5)
        //   each step with a gradient of constant sign moves p by lr * m_hat / sqrt(v_hat),
        //   which is 1 at t = 1 and within 0.2 % of 1 at t = 2, 3 here, so p ~ [0.7, -1.7].
        // And the first step alone is exact: p - lr * sign(g) * |g| / (|g| + eps * ...).
        let p = Var::new(&[1.0f32, -2.0], &Device::Cpu).unwrap();
        let mut adam = Adam::new(&[&p], 1e-5).unwrap();
        for _ in 0..3 {
            let loss = p.as_tensor().sqr().unwrap().sum_all().unwrap();
            let grads = loss.backward().unwrap();
            let s = adam.step(&[&p], &grads, 0.1, 0.5).unwrap();
            assert!(s.grad_norm > 0.5);
        }
        let got: Vec<f32> = p.to_vec1().unwrap();
        assert!(
            (got[0] - 0.7).abs() < 2e-3 && (got[1] + 1.7).abs() < 2e-3,
            "{got:?}"
        );
        // One step from scratch: exactly lr * g / (|g| + eps) per coordinate.
        let q = Var::new(&[1.0f32, -2.0], &Device::Cpu).unwrap();
        let mut adam = Adam::new(&[&q], 1e-5).unwrap();
        let grads = q
            .as_tensor()
            .sqr()
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap();
        adam.step(&[&q], &grads, 0.1, 0.5).unwrap();
        let g = [0.5 / 5f64.sqrt(), -1.0 / 5f64.sqrt()];
        let got: Vec<f32> = q.to_vec1().unwrap();
        for (k, start) in [1.0, -2.0].iter().enumerate() {
            let want = start - 0.1 * g[k] / (g[k].abs() + 1e-5);
            assert!((f64::from(got[k]) - want).abs() < 1e-6, "{got:?}");
        }
    }
}

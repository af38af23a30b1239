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
    /// its 1e-6) and takes one Adam step of size `lr`; the `Var`s get the new values.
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
        let stats = self.step_flat(&flat, lr, max_norm);
        self.write_back(vars)?;
        Ok(stats)
    }

    /// The parameters as the optimiser holds them (flattened, in the order of `new`'s `vars`):
    /// what [`Adam::step_flat`] updates.
    pub fn params(&self) -> &[Vec<f32>] {
        &self.params
    }

    /// [`Adam::step`] on gradients given flat, one per parameter in `new`'s order, without
    /// touching the `Var`s (call [`Adam::write_back`] when they are needed).
    ///
    /// # Panics
    /// If `grads` does not have the parameters' shapes (a caller's bug).
    pub fn step_flat(&mut self, grads: &[Vec<f32>], lr: f64, max_norm: f64) -> StepStats {
        assert!(
            grads.len() == self.params.len()
                && grads
                    .iter()
                    .zip(&self.params)
                    .all(|(g, p)| g.len() == p.len()),
            "Adam::step_flat: gradients do not match the parameters"
        );
        let grad_norm = grads
            .iter()
            .map(|g| rlhps_shared::kernels::sum_squares(g))
            .sum::<f64>()
            .sqrt();
        let clip = (max_norm / (grad_norm + 1e-6)).min(1.0) as f32;
        self.t += 1;
        let (b1, b2) = self.betas;
        let bc1 = 1.0 - b1.powi(self.t as i32);
        let bc2_sqrt = (1.0 - b2.powi(self.t as i32)).sqrt();
        let c = rlhps_shared::kernels::AdamStep {
            clip,
            b1: b1 as f32,
            b2: b2 as f32,
            step_size: (lr / bc1) as f32,
            bc2_sqrt: bc2_sqrt as f32,
            eps: self.eps as f32,
        };
        for (i, g) in grads.iter().enumerate() {
            rlhps_shared::kernels::adam_update(
                &mut self.params[i],
                g,
                &mut self.m[i],
                &mut self.v[i],
                c,
            );
        }
        StepStats { grad_norm }
    }

    /// Writes the optimiser's parameters into `vars` (the same list, in the same order, as `new`).
    pub fn write_back(&self, vars: &[&Var]) -> candle_core::Result<()> {
        for (v, p) in vars.iter().zip(&self.params) {
            v.set(&Tensor::from_slice(p, v.shape(), v.device())?)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// Each step's global gradient norm and both parameters after it, in float64, printed by
    /// `tests/oracle/adam_reference.py` (Kingma & Ba's Algorithm 1 with PyTorch's eps placement,
    /// `eps` added to `sqrt(v_hat)`, and `clip_grad_norm_`'s clipping; numpy 2.4.6 in
    /// `.deps/venv`). Its inputs are the constants below: change both together.
    const TORCH_ADAM: [(f64, [f64; 3], [f64; 2]); 6] = [
        (
            1.7721808598447282,
            [0.4700354018115647, -1.47021116493253, 1.970105955367231],
            [0.22041937793461755, -0.7799292798309405],
        ),
        (
            0.7629097259833564,
            [0.46576810578154226, -1.4717209065387569, 1.9716213484255596],
            [0.1910699964399963, -0.774145316321467],
        ),
        (
            2.4238399287081647,
            [0.4550830494951388, -1.482547226253983, 1.9824808704040202],
            [0.20022315317200018, -0.7735844025275737],
        ),
        (
            0.5762215285808054,
            [0.4468633121803023, -1.4856949403659547, 1.9950771996740857],
            [0.18936775473964862, -0.7748819965474746],
        ),
        (
            0.9185586535436918,
            [0.4416858075342436, -1.490452220866271, 1.9941099822313466],
            [0.18923854406769658, -0.7739556121851766],
        ),
        (
            2.091650066335189,
            [0.43751850783268426, -1.5122753299499248, 1.9827998068123263],
            [0.17749863291323525, -0.7650382855753763],
        ),
    ];

    #[test]
    fn matches_torch_adam_reference_values() {
        // The script's inputs: per-step lr, betas (0.8, 0.95), eps 1e-3, max_norm 1.0, and
        // per-step gradients that change sign (loss = sum(a * ga) + sum(b * gb), so the
        // gradients are exactly these); steps 1, 3 and 6 are clipped.
        let lr = [0.03, 0.03, 0.02, 0.03, 0.01, 0.03];
        let grads: [([f32; 3], [f32; 2]); 6] = [
            ([1.5, -0.25, 0.5], [0.125, 0.75]),
            ([-0.5, 0.125, -0.25], [0.0625, -0.5]),
            ([2.0, 0.5, -1.0], [-0.75, 0.25]),
            ([-0.25, -0.125, 0.0], [0.5, 0.0625]),
            ([0.75, 0.25, 0.375], [-0.25, -0.125]),
            ([-1.25, 1.0, 0.75], [1.0, -0.5]),
        ];
        let dev = Device::Cpu;
        let a = Var::new(&[0.5f32, -1.5, 2.0], &dev).unwrap();
        let b = Var::new(&[0.25f32, -0.75], &dev).unwrap();
        let mut adam = Adam::new(&[&a, &b], 1e-3).unwrap();
        adam.betas = (0.8, 0.95);
        let mut worst = 0.0f64;
        for (t, ((ga, gb), (norm, want_a, want_b))) in grads.iter().zip(TORCH_ADAM).enumerate() {
            let ga = Tensor::new(ga, &dev).unwrap();
            let gb = Tensor::new(gb, &dev).unwrap();
            let loss = ((a.as_tensor() * ga).unwrap().sum_all().unwrap()
                + (b.as_tensor() * gb).unwrap().sum_all().unwrap())
            .unwrap();
            let g = loss.backward().unwrap();
            let s = adam.step(&[&a, &b], &g, lr[t], 1.0).unwrap();
            assert!((s.grad_norm - norm).abs() < 1e-12, "step {}: {s:?}", t + 1);
            let got_a: Vec<f32> = a.to_vec1().unwrap();
            let got_b: Vec<f32> = b.to_vec1().unwrap();
            for (got, want) in got_a.iter().zip(want_a).chain(got_b.iter().zip(want_b)) {
                let d = (f64::from(*got) - want).abs();
                worst = worst.max(d);
                // float32 arithmetic against float64: measured at most 6.9e-8 over the six
                // steps, allowed 5e-7 (about 7x); a wrong beta (0.95 -> 0.96), bias correction,
                // eps placement or clipping moves a parameter by >= 2e-4 (the script's inputs
                // run with each mistake).
                assert!(
                    d < 5e-7,
                    "step {}: {got_a:?} {got_b:?} want {want_a:?} {want_b:?}",
                    t + 1
                );
            }
        }
        eprintln!("max |rust - reference| = {worst:e}");
    }
}

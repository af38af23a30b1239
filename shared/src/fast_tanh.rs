//! Fast, vectorisable `tanh` for candle CPU tensors, with autograd support.
//!
//! # Why
//! candle 0.11's CPU `Tensor::tanh` calls scalar libm `tanhf` once per element
//! (11–16 ns/element measured), which dominates the cost of PPO updates on
//! the small tanh MLPs this project trains. [`tanh`] computes the same
//! function with a branch-free rational approximation that LLVM
//! auto-vectorises, and gives it a one-pass backward `g * (1 - y^2)`.
//!
//! # How
//! The f32 kernel is Eigen's `generic_fast_tanh_float` (the same coefficients are
//! used by XLA and ONNX Runtime's MLAS): clamp `x` to `[-7.905311, 7.905311]`
//! (where `tanh` rounds to `±1` in f32), then `tanh(x) ≈ x·P(x²) / Q(x²)` with
//! `P` of degree 6 and `Q` of degree 3 in `x²`, and `tanh(x) = x` for
//! `|x| < 4e-4`. NaN propagates, `±inf` gives `±1`, `-0.0` stays `-0.0`.
//! Measured maximum absolute error against f64 `tanh`, checked over every
//! finite f32: 4.1e-7 (at x ≈ ±5.83; 3.9e-7 on a 1e-5 grid over [-20, 20]);
//! `|result| <= 1` everywhere. The unit tests assert `<= 2e-6`.
//! F64 tensors fall back to `f64::tanh`. Only the CPU device is supported.
//!
//! # Speed (x86-64 baseline target, SSE2, `RAYON_NUM_THREADS=1`)
//! Measured on a 2-core Xeon (AVX-512 capable, but built for the default
//! x86-64 target, so the kernel runs as 4-lane SSE2):
//! - forward, 64×64 tensor: 11.2 → 0.96 ns/element (11.6×);
//! - forward, 2048×64 tensor: 15.4 → 0.86 ns/element (18×);
//! - 11→64→64→3 tanh MLP, 64-row minibatch, forward: 112 → 22 µs (5.1×);
//! - the same MLP, forward + backward: 198–216 → 98–102 µs (2.0–2.2×).
//!
//! # Limits
//! The backward pass is itself not differentiable (no second-order gradients).

use std::borrow::Cow;

use candle_core::backend::BackendStorage;
use candle_core::{CpuStorage, CustomOp1, CustomOp2, Layout, Result, Shape, Tensor, bail};

/// `|x|` beyond which the f32 result is `±1` (Eigen's clamp, 7.90531110763549805).
const CLAMP: f32 = 7.905_311;
/// `|x|` below which `tanh(x) = x` to f32 precision (error at most `x³/3 ≈ 2e-11`).
const TINY: f32 = 4e-4;

// Numerator coefficients (odd polynomial in x), from Eigen's
// `generic_fast_tanh_float`; written as the shortest literals of the same f32
// values (Eigen's decimals: 4.89352455891786e-03, 6.37261928875436e-04,
// 1.48572235717979e-05, 5.12229709037114e-08, -8.60467152213735e-11,
// 2.00018790482477e-13, -2.76076847742355e-16).
const ALPHA_1: f32 = 0.004_893_524_6;
const ALPHA_3: f32 = 0.000_637_261_95;
const ALPHA_5: f32 = 1.485_722_35e-5;
const ALPHA_7: f32 = 5.122_297_3e-8;
const ALPHA_9: f32 = -8.604_672e-11;
const ALPHA_11: f32 = 2.000_188e-13;
const ALPHA_13: f32 = -2.760_768_4e-16;

// Denominator coefficients (even polynomial in x); Eigen's decimals:
// 4.89352518554385e-03, 2.26843463243900e-03, 1.18534705686654e-04,
// 1.19825839466702e-06.
const BETA_0: f32 = 0.004_893_525;
const BETA_2: f32 = 0.002_268_434_7;
const BETA_4: f32 = 0.000_118_534_71;
const BETA_6: f32 = 1.198_258_4e-6;

/// Fast f32 `tanh` of one value: the scalar kernel behind [`tanh`].
///
/// Maximum absolute error against f64 `tanh` is 4.1e-7 over all finite f32
/// inputs; NaN gives NaN, `±inf` gives `±1`, and `|x| < 4e-4` returns `x`
/// unchanged. It contains no branches (only selects), so loops over slices that
/// call it auto-vectorise.
#[inline(always)]
pub fn tanh_f32(x: f32) -> f32 {
    // `clamp` keeps NaN as NaN, so NaN flows through to `p / q`.
    let xc = x.clamp(-CLAMP, CLAMP);
    let x2 = xc * xc;
    let mut p = ALPHA_13;
    p = p * x2 + ALPHA_11;
    p = p * x2 + ALPHA_9;
    p = p * x2 + ALPHA_7;
    p = p * x2 + ALPHA_5;
    p = p * x2 + ALPHA_3;
    p = p * x2 + ALPHA_1;
    let p = xc * p;
    let mut q = BETA_6;
    q = q * x2 + BETA_4;
    q = q * x2 + BETA_2;
    q = q * x2 + BETA_0;
    let r = p / q;
    if x.abs() < TINY { x } else { r }
}

/// Elementwise `tanh` on a CPU tensor, fast for f32 and differentiable.
///
/// F32 uses the vectorised [`tanh_f32`] kernel (max absolute error 4.1e-7);
/// F64 uses `f64::tanh`. Any layout (transposed, narrowed, broadcast) is
/// accepted; the result is contiguous. If `x` is tracked by autograd, the
/// backward pass computes `grad * (1 - y^2)` from the saved output `y` in one
/// pass (the backward itself is not differentiable).
///
/// # Errors
/// If `x` is not on the CPU device, or its dtype is neither f32 nor f64.
pub fn tanh(x: &Tensor) -> Result<Tensor> {
    if !x.device().is_cpu() {
        bail!(
            "fast_tanh::tanh only supports the CPU device, got {:?}; use Tensor::tanh there",
            x.device().location()
        );
    }
    x.apply_op1(FastTanh)
}

/// The forward op: `y = tanh(x)`.
struct FastTanh;

/// The backward op on `(y, g)`: `g * (1 - y^2)`.
struct FastTanhGrad;

/// The elements of `data` described by `layout`, in row-major order: borrowed
/// when the layout is contiguous, gathered otherwise.
fn contiguous<'a, T: Copy>(data: &'a [T], layout: &Layout) -> Cow<'a, [T]> {
    match layout.contiguous_offsets() {
        Some((start, end)) => Cow::Borrowed(&data[start..end]),
        None => Cow::Owned(gather_strided(data, layout)),
    }
}

/// Copies the elements of an arbitrarily strided `layout` (stride 0 included)
/// into a new row-major vector.
fn gather_strided<T: Copy>(data: &[T], layout: &Layout) -> Vec<T> {
    let dims = layout.dims();
    let strides = layout.stride();
    let n = layout.shape().elem_count();
    let mut out = Vec::with_capacity(n);
    let mut base = layout.start_offset();
    if n == 0 {
        return out;
    }
    let Some((&inner_dim, outer_dims)) = dims.split_last() else {
        // Rank 0: a single element.
        out.push(data[base]);
        return out;
    };
    let (&inner_stride, outer_strides) = match strides.split_last() {
        Some(split) => split,
        None => return out,
    };
    let mut index = vec![0usize; outer_dims.len()];
    loop {
        if inner_stride == 1 {
            out.extend_from_slice(&data[base..base + inner_dim]);
        } else {
            out.extend((0..inner_dim).map(|i| data[base + i * inner_stride]));
        }
        // Advance the outer multi-index, odometer style.
        let mut d = outer_dims.len();
        loop {
            if d == 0 {
                return out;
            }
            d -= 1;
            index[d] += 1;
            base += outer_strides[d];
            if index[d] < outer_dims[d] {
                break;
            }
            base -= outer_strides[d] * outer_dims[d];
            index[d] = 0;
        }
    }
}

/// The f32 forward kernel over a contiguous slice (auto-vectorised).
fn tanh_f32_slice(src: &[f32]) -> Vec<f32> {
    src.iter().map(|&x| tanh_f32(x)).collect()
}

impl CustomOp1 for FastTanh {
    fn name(&self) -> &'static str {
        "fast-tanh"
    }

    fn cpu_fwd(&self, storage: &CpuStorage, layout: &Layout) -> Result<(CpuStorage, Shape)> {
        let out = match storage {
            CpuStorage::F32(data) => CpuStorage::F32(tanh_f32_slice(&contiguous(data, layout))),
            CpuStorage::F64(data) => {
                CpuStorage::F64(contiguous(data, layout).iter().map(|x| x.tanh()).collect())
            }
            other => bail!(
                "fast_tanh::tanh supports f32 and f64 tensors, got {:?}",
                other.dtype()
            ),
        };
        Ok((out, layout.shape().clone()))
    }

    fn bwd(&self, _arg: &Tensor, res: &Tensor, grad_res: &Tensor) -> Result<Option<Tensor>> {
        Ok(Some(res.apply_op2_no_bwd(grad_res, &FastTanhGrad)?))
    }
}

impl CustomOp2 for FastTanhGrad {
    fn name(&self) -> &'static str {
        "fast-tanh-grad"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        if l1.shape() != l2.shape() {
            bail!(
                "fast_tanh backward: output shape {:?} and gradient shape {:?} differ",
                l1.shape(),
                l2.shape()
            );
        }
        let out = match (s1, s2) {
            (CpuStorage::F32(y), CpuStorage::F32(g)) => {
                let (y, g) = (contiguous(y, l1), contiguous(g, l2));
                CpuStorage::F32(
                    y.iter()
                        .zip(g.iter())
                        .map(|(&y, &g)| g * (1.0 - y * y))
                        .collect(),
                )
            }
            (CpuStorage::F64(y), CpuStorage::F64(g)) => {
                let (y, g) = (contiguous(y, l1), contiguous(g, l2));
                CpuStorage::F64(
                    y.iter()
                        .zip(g.iter())
                        .map(|(&y, &g)| g * (1.0 - y * y))
                        .collect(),
                )
            }
            (a, b) => bail!(
                "fast_tanh backward supports f32 and f64, got output {:?} and gradient {:?}",
                a.dtype(),
                b.dtype()
            ),
        };
        Ok((out, l1.shape().clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{DType, Device, Var};

    /// Max |fast - f64 tanh| over `n + 1` evenly spaced points in `[lo, hi]`.
    fn max_err_on_grid(lo: f64, hi: f64, n: usize) -> f64 {
        let mut worst = 0.0f64;
        for i in 0..=n {
            let x = (lo + (hi - lo) * i as f64 / n as f64) as f32;
            let y = tanh_f32(x);
            assert!(y.abs() <= 1.0, "|tanh({x})| = {y} > 1");
            worst = worst.max((f64::from(y) - f64::from(x).tanh()).abs());
        }
        worst
    }

    #[test]
    #[allow(clippy::excessive_precision)]
    fn coefficients_are_eigens() {
        let ours = [
            ALPHA_1, ALPHA_3, ALPHA_5, ALPHA_7, ALPHA_9, ALPHA_11, ALPHA_13, BETA_0, BETA_2,
            BETA_4, BETA_6, CLAMP,
        ];
        let eigen: [f32; 12] = [
            4.89352455891786e-03,
            6.37261928875436e-04,
            1.48572235717979e-05,
            5.12229709037114e-08,
            -8.60467152213735e-11,
            2.00018790482477e-13,
            -2.76076847742355e-16,
            4.89352518554385e-03,
            2.26843463243900e-03,
            1.18534705686654e-04,
            1.19825839466702e-06,
            7.90531110763549805,
        ];
        for (a, b) in ours.iter().zip(&eigen) {
            assert_eq!(a.to_bits(), b.to_bits(), "{a} vs {b}");
        }
    }

    #[test]
    fn accuracy_dense_grid() {
        let wide = max_err_on_grid(-20.0, 20.0, 4_000_000);
        // Denser where the error actually lives.
        let core = max_err_on_grid(-8.0, 8.0, 4_000_000);
        let err = wide.max(core);
        assert!(err <= 2e-6, "max abs error {err:e}");
    }

    #[test]
    fn accuracy_near_tiny_and_clamp_thresholds() {
        for centre in [TINY, CLAMP] {
            let mut x = centre;
            let mut y = centre;
            for _ in 0..10_000 {
                for v in [x, -x, y, -y] {
                    let err = (f64::from(tanh_f32(v)) - f64::from(v).tanh()).abs();
                    assert!(err <= 2e-6, "x = {v}: error {err:e}");
                }
                x = x.next_up();
                y = y.next_down();
            }
        }
    }

    #[test]
    fn special_values() {
        assert_eq!(tanh_f32(0.0).to_bits(), 0.0f32.to_bits());
        assert_eq!(tanh_f32(-0.0).to_bits(), (-0.0f32).to_bits());
        for tiny in [1e-30f32, f32::MIN_POSITIVE, 1e-45, 1e-10, 3.9e-4] {
            assert_eq!(tanh_f32(tiny), tiny);
            assert_eq!(tanh_f32(-tiny), -tiny);
        }
        for large in [8.0f32, 9.0, 20.0, 100.0, 1e10, f32::MAX, f32::INFINITY] {
            assert_eq!(tanh_f32(large), 1.0, "tanh({large})");
            assert_eq!(tanh_f32(-large), -1.0, "tanh(-{large})");
        }
        assert!(tanh_f32(f32::NAN).is_nan());
        assert!(tanh_f32(-f32::NAN).is_nan());
    }

    #[test]
    fn tensor_op_matches_scalar_kernel_and_handles_nan() -> Result<()> {
        let xs: Vec<f32> = vec![
            0.0,
            -0.0,
            1e-5,
            -0.3,
            0.5,
            1.2,
            -3.0,
            7.9,
            25.0,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        let t = Tensor::new(xs.as_slice(), &Device::Cpu)?;
        let ys = tanh(&t)?.to_vec1::<f32>()?;
        for (x, y) in xs.iter().zip(&ys) {
            let want = tanh_f32(*x);
            assert!(
                y.to_bits() == want.to_bits() || (y.is_nan() && want.is_nan()),
                "tanh({x}) = {y}, want {want}"
            );
        }
        Ok(())
    }

    #[test]
    fn f64_falls_back_to_std() -> Result<()> {
        let xs: Vec<f64> = (-50..=50).map(|i| f64::from(i) * 0.17).collect();
        let t = Tensor::new(xs.as_slice(), &Device::Cpu)?;
        let ys = tanh(&t)?.to_vec1::<f64>()?;
        for (x, y) in xs.iter().zip(&ys) {
            assert_eq!(*y, x.tanh());
        }
        Ok(())
    }

    #[test]
    fn unsupported_dtype_is_an_error() -> Result<()> {
        let t = Tensor::new(&[1u32, 2, 3], &Device::Cpu)?;
        let err = match tanh(&t) {
            Ok(_) => panic!("u32 input should be rejected"),
            Err(e) => e.to_string(),
        };
        assert!(err.contains("f32 and f64"), "{err}");
        Ok(())
    }

    #[test]
    fn non_contiguous_inputs() -> Result<()> {
        let dev = Device::Cpu;
        let base = Tensor::randn(0f32, 2.0, (6, 9), &dev)?;
        let cases = [
            base.t()?,                                          // transposed
            base.narrow(1, 2, 5)?,                              // offset + row stride
            base.t()?.narrow(0, 3, 4)?,                         // both
            base.narrow(0, 1, 1)?.broadcast_as((4, 1, 9))?,     // stride 0
            base.reshape((2, 3, 9))?.permute((2, 0, 1))?,       // rank 3
            base.narrow(0, 2, 1)?.narrow(1, 4, 1)?.squeeze(0)?, // narrowed to 1 elem
        ];
        for t in &cases {
            assert!(!t.is_contiguous() || t.layout().start_offset() != 0);
            let fast = tanh(t)?;
            let want = tanh(&t.contiguous()?)?;
            assert_eq!(fast.dims(), t.dims());
            assert_eq!(
                fast.flatten_all()?.to_vec1::<f32>()?,
                want.flatten_all()?.to_vec1::<f32>()?
            );
            let reference = t.tanh()?;
            let diff = (fast - reference)?.abs()?.flatten_all()?.max(0)?;
            assert!(diff.to_scalar::<f32>()? <= 2e-6);
        }
        // Rank 0.
        let s = Tensor::new(0.5f32, &dev)?;
        assert_eq!(tanh(&s)?.to_scalar::<f32>()?, tanh_f32(0.5));
        // Empty.
        let e = Tensor::zeros((0, 3), DType::F32, &dev)?;
        assert_eq!(tanh(&e)?.dims(), &[0, 3]);
        Ok(())
    }

    #[test]
    fn gradient_of_sum() -> Result<()> {
        let dev = Device::Cpu;
        let x = Var::from_tensor(&Tensor::randn(0f32, 2.0, (7, 13), &dev)?)?;
        // Transposed view as well, so the backward sees strided data.
        for xt in [x.as_tensor().clone(), x.as_tensor().t()?] {
            let grads = tanh(&xt)?.sum_all()?.backward()?;
            let g = match grads.get(x.as_tensor()) {
                Some(g) => g.flatten_all()?.to_vec1::<f32>()?,
                None => panic!("no gradient for x"),
            };
            let xs = x.as_tensor().flatten_all()?.to_vec1::<f32>()?;
            for (xi, gi) in xs.iter().zip(&g) {
                let want = 1.0 - f64::from(*xi).tanh().powi(2);
                assert!(
                    (f64::from(*gi) - want).abs() <= 1e-5,
                    "x = {xi}: grad {gi}, want {want}"
                );
            }
        }
        Ok(())
    }

    #[test]
    fn gradient_f64() -> Result<()> {
        let x = Var::from_tensor(&Tensor::randn(0f64, 2.0, (5, 4), &Device::Cpu)?)?;
        let grads = (tanh(x.as_tensor())? * 3.0)?.sum_all()?.backward()?;
        let g = match grads.get(x.as_tensor()) {
            Some(g) => g.flatten_all()?.to_vec1::<f64>()?,
            None => panic!("no gradient for x"),
        };
        let xs = x.as_tensor().flatten_all()?.to_vec1::<f64>()?;
        for (xi, gi) in xs.iter().zip(&g) {
            assert!((gi - 3.0 * (1.0 - xi.tanh().powi(2))).abs() <= 1e-12);
        }
        Ok(())
    }

    /// Parameters of an 11 -> 64 -> 64 -> 3 MLP.
    struct Mlp {
        params: Vec<Var>,
    }

    impl Mlp {
        fn new(dev: &Device) -> Result<Self> {
            let mut params = Vec::new();
            for (i, o) in [(11usize, 64usize), (64, 64), (64, 3)] {
                let scale = 1.5 / (i as f32).sqrt();
                params.push(Var::from_tensor(&Tensor::randn(0f32, scale, (i, o), dev)?)?);
                params.push(Var::from_tensor(&Tensor::randn(0f32, 0.3, o, dev)?)?);
            }
            Ok(Self { params })
        }

        fn forward(&self, x: &Tensor, act: fn(&Tensor) -> Result<Tensor>) -> Result<Tensor> {
            let p = &self.params;
            let h = act(&x
                .matmul(p[0].as_tensor())?
                .broadcast_add(p[1].as_tensor())?)?;
            let h = act(&h
                .matmul(p[2].as_tensor())?
                .broadcast_add(p[3].as_tensor())?)?;
            h.matmul(p[4].as_tensor())?.broadcast_add(p[5].as_tensor())
        }

        fn grads(&self, x: &Tensor, act: fn(&Tensor) -> Result<Tensor>) -> Result<Vec<Vec<f32>>> {
            let out = self.forward(x, act)?;
            let loss = (out.sqr()?.mean_all()? + out.sin()?.mean_all()?)?;
            let grads = loss.backward()?;
            self.params
                .iter()
                .map(|p| match grads.get(p.as_tensor()) {
                    Some(g) => g.flatten_all()?.to_vec1::<f32>(),
                    None => bail!("missing gradient"),
                })
                .collect()
        }
    }

    #[test]
    fn mlp_gradients_match_candle_tanh() -> Result<()> {
        let dev = Device::Cpu;
        let mlp = Mlp::new(&dev)?;
        let x = Tensor::randn(0f32, 1.5, (64, 11), &dev)?;
        let fast = mlp.grads(&x, tanh)?;
        let reference = mlp.grads(&x, |t| t.tanh())?;
        let mut worst = 0.0f32;
        for (a, b) in fast.iter().zip(&reference) {
            assert_eq!(a.len(), b.len());
            for (u, v) in a.iter().zip(b) {
                worst = worst.max((u - v).abs());
            }
        }
        assert!(worst <= 1e-5, "max gradient difference {worst:e}");
        Ok(())
    }
}

//! The dense kernels of the PPO update on the small tanh MLPs, in plain Rust: a matrix product
//! with a row-major right-hand side (`C (+)= A B`, any strides for `A`), a transpose, and the
//! elementwise loops around them.
//!
//! At minibatch 64 a 64-64 MLP is a few hundred thousand multiply-adds: candle's per-op dispatch,
//! allocation and graph bookkeeping cost several times the arithmetic there (`docs/RESULTS.md`,
//! the PPO profile). These kernels allocate nothing and are compiled three times, for AVX-512,
//! for AVX2 + FMA and for the x86-64 baseline, picked once at run time by CPU feature detection
//! (the binaries are built for the baseline target, so a plain loop would run as 4-lane SSE2).
//! The inner loops run over 64 output columns held in registers, with no horizontal reduction,
//! so LLVM vectorises them without reassociating any sum: a result is the same on every path up
//! to the fused multiply-add's single rounding.

/// Output columns one pass of the product keeps in registers (the MLPs' default width).
const TILE: usize = 64;

#[derive(Clone, Copy, PartialEq, Eq, Debug)]
enum Isa {
    Avx512,
    Avx2,
    Baseline,
}

fn isa() -> Isa {
    use std::sync::OnceLock;
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma") {
                return Isa::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                return Isa::Avx2;
            }
        }
        Isa::Baseline
    })
}

/// The instruction set the kernels run with on this CPU (for benchmarks' records).
pub fn isa_name() -> &'static str {
    match isa() {
        Isa::Avx512 => "avx512",
        Isa::Avx2 => "avx2+fma",
        Isa::Baseline => "x86-64 baseline",
    }
}

/// Shape of `C (+)= A B`: `C` is `m x n` row-major, `B` is `k x n` row-major, `A` is `m x k` with
/// element `(i, p)` at `a[i * a_rs + p * a_cs]`.
#[derive(Clone, Copy, Debug)]
pub struct Gemm {
    /// Rows of `A` and `C`.
    pub m: usize,
    /// Columns of `A`, rows of `B`.
    pub k: usize,
    /// Columns of `B` and `C`.
    pub n: usize,
    /// Row stride of `A`.
    pub a_rs: usize,
    /// Column stride of `A`.
    pub a_cs: usize,
    /// Add to `C` (true) or overwrite it.
    pub accumulate: bool,
}

impl Gemm {
    /// `A` row-major `m x k`.
    pub fn rows(m: usize, k: usize, n: usize) -> Self {
        Self {
            m,
            k,
            n,
            a_rs: k,
            a_cs: 1,
            accumulate: false,
        }
    }

    /// `A` is the transpose of a row-major `k x m` matrix.
    pub fn transposed(m: usize, k: usize, n: usize) -> Self {
        Self {
            m,
            k,
            n,
            a_rs: 1,
            a_cs: m,
            accumulate: false,
        }
    }

    /// Adds to `C` instead of overwriting it.
    pub fn accumulate(mut self) -> Self {
        self.accumulate = true;
        self
    }

    /// `C (+)= A B`.
    ///
    /// # Panics
    /// If a slice is shorter than its shape needs (a caller's bug, never input data).
    pub fn run(self, c: &mut [f32], a: &[f32], b: &[f32]) {
        let Gemm {
            m,
            k,
            n,
            a_rs,
            a_cs,
            ..
        } = self;
        assert!(
            c.len() >= m * n && b.len() >= k * n,
            "gemm: C or B too short"
        );
        if m > 0 && k > 0 {
            assert!(
                a.len() > (m - 1) * a_rs + (k - 1) * a_cs,
                "gemm: A too short"
            );
        }
        match isa() {
            // SAFETY: the features these functions are compiled for were detected on this CPU.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { gemm_avx512(self, c, a, b) },
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { gemm_avx2(self, c, a, b) },
            _ => gemm_body::<false, 1>(self, c, a, b),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn gemm_avx512(g: Gemm, c: &mut [f32], a: &[f32], b: &[f32]) {
    // 32 vector registers: four rows of 64 columns (16 accumulators) at a time, enough
    // independent chains to hide the FMA latency.
    gemm_body::<true, 4>(g, c, a, b);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn gemm_avx2(g: Gemm, c: &mut [f32], a: &[f32], b: &[f32]) {
    // 16 registers: one row of 64 columns is eight accumulators already.
    gemm_body::<true, 1>(g, c, a, b);
}

#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, acc: f32) -> f32 {
    if FMA { a.mul_add(b, acc) } else { acc + a * b }
}

/// `C (+)= A B`, `R` rows of `C` at a time over 64-column tiles, then the rows and columns left.
#[inline(always)]
fn gemm_body<const FMA: bool, const R: usize>(g: Gemm, c: &mut [f32], a: &[f32], b: &[f32]) {
    let Gemm {
        m,
        k,
        n,
        a_rs,
        a_cs,
        accumulate,
    } = g;
    let full = n / TILE * TILE;
    let blocked = m / R * R;
    let mut i = 0;
    while i < blocked {
        let mut j0 = 0;
        while j0 < full {
            let mut acc = [[0.0f32; TILE]; R];
            if accumulate {
                for (r, row) in acc.iter_mut().enumerate() {
                    row.copy_from_slice(&c[(i + r) * n + j0..(i + r) * n + j0 + TILE]);
                }
            }
            for p in 0..k {
                // The B row once into registers, shared by the R rows.
                let mut bv = [0.0f32; TILE];
                bv.copy_from_slice(&b[p * n + j0..p * n + j0 + TILE]);
                for (r, row) in acc.iter_mut().enumerate() {
                    let av = a[(i + r) * a_rs + p * a_cs];
                    for (x, &y) in row.iter_mut().zip(&bv) {
                        *x = madd::<FMA>(av, y, *x);
                    }
                }
            }
            for (r, row) in acc.iter().enumerate() {
                c[(i + r) * n + j0..(i + r) * n + j0 + TILE].copy_from_slice(row);
            }
            j0 += TILE;
        }
        i += R;
    }
    for i in blocked..m {
        let crow = &mut c[i * n..(i + 1) * n];
        let mut j0 = 0;
        while j0 < full {
            let mut acc = [0.0f32; TILE];
            if accumulate {
                acc.copy_from_slice(&crow[j0..j0 + TILE]);
            }
            for p in 0..k {
                let av = a[i * a_rs + p * a_cs];
                for (x, &y) in acc.iter_mut().zip(&b[p * n + j0..p * n + j0 + TILE]) {
                    *x = madd::<FMA>(av, y, *x);
                }
            }
            crow[j0..j0 + TILE].copy_from_slice(&acc);
            j0 += TILE;
        }
    }
    if full < n {
        for i in 0..m {
            let tail = &mut c[i * n + full..(i + 1) * n];
            if !accumulate {
                tail.fill(0.0);
            }
            for p in 0..k {
                let av = a[i * a_rs + p * a_cs];
                for (x, &y) in tail.iter_mut().zip(&b[p * n + full..(p + 1) * n]) {
                    *x = madd::<FMA>(av, y, *x);
                }
            }
        }
    }
}

/// `dst` (`cols x rows`) = the transpose of `src` (`rows x cols`), both row-major.
pub fn transpose(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    assert!(
        src.len() >= rows * cols && dst.len() >= rows * cols,
        "transpose: too short"
    );
    for r in 0..rows {
        for (cidx, &x) in src[r * cols..(r + 1) * cols].iter().enumerate() {
            dst[cidx * rows + r] = x;
        }
    }
}

/// `y[r] = bias + x[r] . w` for each row `r` of `x` (`rows x len`) and each row of `w`
/// (`outs x len`), written `y[r * outs + o]`: the small output heads. Sums run in eight lanes,
/// so they vectorise too.
pub fn rows_dot(x: &[f32], len: usize, w: &[f32], outs: usize, bias: &[f32], y: &mut [f32]) {
    let rows = x.len() / len.max(1);
    for r in 0..rows {
        let xr = &x[r * len..(r + 1) * len];
        for o in 0..outs {
            y[r * outs + o] = bias[o] + dot(xr, &w[o * len..(o + 1) * len]);
        }
    }
}

/// `y = bias + W x` for one input (`W` is `outs x len`, row-major): the rollout's batch-1
/// forward, on the best instruction set.
pub fn matvec(w: &[f32], x: &[f32], bias: &[f32], y: &mut [f32]) {
    assert!(
        w.len() >= x.len() * y.len() && bias.len() >= y.len(),
        "matvec: too short"
    );
    match isa() {
        // SAFETY: as in `Gemm::run`.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { matvec_avx512(w, x, bias, y) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { matvec_avx2(w, x, bias, y) },
        _ => matvec_body(w, x, bias, y),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn matvec_avx512(w: &[f32], x: &[f32], bias: &[f32], y: &mut [f32]) {
    matvec_body(w, x, bias, y);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn matvec_avx2(w: &[f32], x: &[f32], bias: &[f32], y: &mut [f32]) {
    matvec_body(w, x, bias, y);
}

#[inline(always)]
fn matvec_body(w: &[f32], x: &[f32], bias: &[f32], y: &mut [f32]) {
    let len = x.len();
    for (o, out) in y.iter_mut().enumerate() {
        *out = bias[o] + dot(&w[o * len..(o + 1) * len], x);
    }
}

/// Adam's constants for one step (PyTorch's formulas, see `optim`).
#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    /// Gradient scale of the norm clipping.
    pub clip: f32,
    /// beta1.
    pub b1: f32,
    /// beta2.
    pub b2: f32,
    /// `lr / (1 - beta1^t)`.
    pub step_size: f32,
    /// `sqrt(1 - beta2^t)`.
    pub bc2_sqrt: f32,
    /// Denominator epsilon.
    pub eps: f32,
}

/// One Adam step over a parameter's elements, on the best instruction set (the same arithmetic,
/// element by element, on every path: no sum is reordered and nothing is fused).
pub fn adam_update(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], c: AdamStep) {
    assert!(
        g.len() == p.len() && m.len() == p.len() && v.len() == p.len(),
        "adam: lengths"
    );
    match isa() {
        // SAFETY: as in `Gemm::run`.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { adam_avx512(p, g, m, v, c) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { adam_avx2(p, g, m, v, c) },
        _ => adam_body(p, g, m, v, c),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn adam_avx512(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], c: AdamStep) {
    adam_body(p, g, m, v, c);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn adam_avx2(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], c: AdamStep) {
    adam_body(p, g, m, v, c);
}

#[inline(always)]
fn adam_body(p: &mut [f32], g: &[f32], m: &mut [f32], v: &mut [f32], c: AdamStep) {
    for (((p, &g), m), s) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
        let g = g * c.clip;
        *m = c.b1 * *m + (1.0 - c.b1) * g;
        *s = c.b2 * *s + (1.0 - c.b2) * g * g;
        *p -= c.step_size * *m / (s.sqrt() / c.bc2_sqrt + c.eps);
    }
}

/// `sum x^2` in f64, in four lanes.
pub fn sum_squares(x: &[f32]) -> f64 {
    let mut lanes = [0.0f64; 4];
    let chunks = x.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..4 {
            lanes[l] += f64::from(c[l]) * f64::from(c[l]);
        }
    }
    lanes.iter().sum::<f64>()
        + rest
            .iter()
            .map(|&r| f64::from(r) * f64::from(r))
            .sum::<f64>()
}

/// `x . y` summed in eight lanes (then across them), deterministic for a given length.
#[inline(always)]
pub fn dot(x: &[f32], y: &[f32]) -> f32 {
    let mut lanes = [0.0f32; 8];
    let (xc, yc) = (x.chunks_exact(8), y.chunks_exact(8));
    let (xr, yr) = (xc.remainder(), yc.remainder());
    for (a, b) in xc.zip(yc) {
        for l in 0..8 {
            lanes[l] += a[l] * b[l];
        }
    }
    let mut s: f32 = lanes.iter().sum();
    for (a, b) in xr.iter().zip(yr) {
        s += a * b;
    }
    s
}

/// `y += a x`.
pub fn axpy(a: f32, x: &[f32], y: &mut [f32]) {
    for (y, &x) in y.iter_mut().zip(x) {
        *y += a * x;
    }
}

/// Column sums of `x` (`rows x cols`) into `out` (overwritten).
pub fn column_sums(x: &[f32], cols: usize, out: &mut [f32]) {
    out.fill(0.0);
    for row in x.chunks_exact(cols) {
        for (o, &v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
}

/// In place: `x = tanh(x)` with the project's fast tanh, on the best instruction set.
pub fn tanh_in_place(x: &mut [f32]) {
    match isa() {
        // SAFETY: as in `Gemm::run`.
        #[cfg(target_arch = "x86_64")]
        Isa::Avx512 => unsafe { tanh_avx512(x) },
        #[cfg(target_arch = "x86_64")]
        Isa::Avx2 => unsafe { tanh_avx2(x) },
        _ => tanh_body(x),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn tanh_avx512(x: &mut [f32]) {
    tanh_body(x);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn tanh_avx2(x: &mut [f32]) {
    tanh_body(x);
}

#[inline(always)]
fn tanh_body(x: &mut [f32]) {
    for v in x.iter_mut() {
        *v = crate::fast_tanh::tanh_f32(*v);
    }
}

/// In place: `d *= 1 - h^2` (the tanh's backward from its output `h`).
pub fn tanh_backward(d: &mut [f32], h: &[f32]) {
    for (d, &h) in d.iter_mut().zip(h) {
        *d *= 1.0 - h * h;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random(n: usize, rng: &mut impl Rng) -> Vec<f32> {
        (0..n).map(|_| rng.random_range(-1.0f32..1.0)).collect()
    }

    /// The product in f64, element by element.
    fn naive(g: Gemm, c0: &[f32], a: &[f32], b: &[f32]) -> Vec<f64> {
        let mut out = vec![0.0f64; g.m * g.n];
        for i in 0..g.m {
            for j in 0..g.n {
                let mut s = if g.accumulate {
                    f64::from(c0[i * g.n + j])
                } else {
                    0.0
                };
                for p in 0..g.k {
                    s += f64::from(a[i * g.a_rs + p * g.a_cs]) * f64::from(b[p * g.n + j]);
                }
                out[i * g.n + j] = s;
            }
        }
        out
    }

    #[test]
    fn gemm_matches_the_naive_product_for_every_stride_and_width() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        // Widths below, at and above the 64-column tile, with and without a tail.
        for &(m, k, n) in &[
            (64, 11, 64),
            (64, 64, 64),
            (11, 64, 64),
            (5, 7, 3),
            (3, 9, 130),
        ] {
            for transposed in [false, true] {
                for accumulate in [false, true] {
                    let mut g = if transposed {
                        Gemm::transposed(m, k, n)
                    } else {
                        Gemm::rows(m, k, n)
                    };
                    g.accumulate = accumulate;
                    let a = random(m * k, &mut rng);
                    let b = random(k * n, &mut rng);
                    let c0 = random(m * n, &mut rng);
                    let mut c = c0.clone();
                    g.run(&mut c, &a, &b);
                    let want = naive(g, &c0, &a, &b);
                    for (x, w) in c.iter().zip(&want) {
                        assert!(
                            (f64::from(*x) - w).abs() < 1e-5 * (1.0 + w.abs()),
                            "{m}x{k}x{n} t={transposed} acc={accumulate}: {x} vs {w}"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn transpose_dot_and_heads_agree_with_their_definitions() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        let x = random(3 * 5, &mut rng);
        let mut t = vec![0.0; 15];
        transpose(&x, 3, 5, &mut t);
        for r in 0..3 {
            for c in 0..5 {
                assert_eq!(t[c * 3 + r], x[r * 5 + c]);
            }
        }
        let (u, v) = (random(21, &mut rng), random(21, &mut rng));
        let want: f64 = u
            .iter()
            .zip(&v)
            .map(|(a, b)| f64::from(*a) * f64::from(*b))
            .sum();
        assert!((f64::from(dot(&u, &v)) - want).abs() < 1e-5);
        // Two rows of length 21 against three weight rows.
        let w = random(3 * 21, &mut rng);
        let bias = [0.5f32, -1.0, 2.0];
        let xs: Vec<f32> = u.iter().chain(&v).copied().collect();
        let mut y = vec![0.0; 6];
        rows_dot(&xs, 21, &w, 3, &bias, &mut y);
        for r in 0..2 {
            for o in 0..3 {
                let want = bias[o] + dot(&xs[r * 21..(r + 1) * 21], &w[o * 21..(o + 1) * 21]);
                assert_eq!(y[r * 3 + o], want);
            }
        }
    }

    #[test]
    fn tanh_in_place_is_the_shared_fast_tanh() {
        let mut x: Vec<f32> = (-50..50).map(|i| i as f32 * 0.173).collect();
        let want: Vec<f32> = x.iter().map(|&v| crate::fast_tanh::tanh_f32(v)).collect();
        tanh_in_place(&mut x);
        for (a, b) in x.iter().zip(&want) {
            // One rounding apart at most where the FMA path fuses the polynomial's steps.
            assert!((a - b).abs() <= 2e-7, "{a} vs {b}");
        }
    }
}

//! The CPU kernels under the fused layers: a row-major matmul on `gemm` and the elementwise
//! passes (bias + activation, LayerNorm, their backward passes, Adam), vectorised by compiling
//! each pass for AVX-512 and AVX2 and picking one at run time.
//!
//! Why not candle's own ops: on this workload candle spends most of a step in scalar `tanh`/
//! `powf` (GELU backward is ~16 ms per 1024x512 layer) and in LayerNorm composed of a dozen
//! tensor ops (`../shared/notes/rust-crates-and-speed.md` §2a). Here each layer's elementwise work is
//! one pass over rows that stay in L1, split over rayon's threads.

use rayon::prelude::*;

/// LayerNorm epsilon: flax's default, which HIQL/OGBench inherit.
pub const LAYER_NORM_EPS: f32 = 1e-6;

/// `sqrt(2 / pi)`, the GELU tanh-approximation constant.
const GELU_C: f32 = 0.797_884_6;
const GELU_A: f32 = 0.044_715;

/// Rows per parallel chunk: fewer and the thread hand-off costs more than the work.
const MIN_ROWS_PER_TASK: usize = 32;

/// Rows per partial sum of a reduction over rows. Fixed, not derived from the thread count,
/// so the partials are added in the same order on any number of threads and a seed gives
/// bit-identical training whatever `RAYON_NUM_THREADS` or `waymark bench --jobs` is.
const REDUCTION_ROWS_PER_TASK: usize = 64;

/// Runs `$body` compiled with the widest vector extension this CPU has. The body is inlined
/// into each `#[target_feature]` copy so LLVM vectorises the plain loops inside it.
macro_rules! dispatch_simd {
    ($body:expr) => {{
        #[cfg(target_arch = "x86_64")]
        {
            #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
            unsafe fn wide<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            #[target_feature(enable = "avx2,fma")]
            unsafe fn narrow<R>(f: impl FnOnce() -> R) -> R {
                f()
            }
            if std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512vl") {
                // SAFETY: the features were detected on this CPU.
                unsafe { wide(|| $body) }
            } else if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
                // SAFETY: as above.
                unsafe { narrow(|| $body) }
            } else {
                $body
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            $body
        }
    }};
}

/// Hidden-layer activation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    /// GELU with the tanh approximation (flax's `nn.gelu` default, used by HIQL/OGBench).
    Gelu,
    Relu,
}

/// Where a matrix operand comes from: `rows x cols` row-major as stored, read as is or transposed.
#[derive(Clone, Copy)]
pub struct Operand<'a> {
    pub data: &'a [f32],
    /// Read the stored matrix transposed.
    pub transposed: bool,
}

impl<'a> Operand<'a> {
    pub fn plain(data: &'a [f32]) -> Operand<'a> {
        Operand { data, transposed: false }
    }
    pub fn transposed(data: &'a [f32]) -> Operand<'a> {
        Operand { data, transposed: true }
    }
}

/// `dst (m x n) = [dst +] a (m x k) . b (k x n)`, all row-major; a transposed operand is stored
/// as its transpose (`k x m` for `a`, `n x k` for `b`).
pub fn matmul(dst: &mut [f32], a: Operand<'_>, b: Operand<'_>, m: usize, k: usize, n: usize, accumulate: bool) {
    assert_eq!(dst.len(), m * n, "matmul: destination size");
    assert_eq!(a.data.len(), m * k, "matmul: left operand size");
    assert_eq!(b.data.len(), k * n, "matmul: right operand size");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    // (column stride, row stride) of each operand as read.
    let (a_cs, a_rs) = if a.transposed { (m as isize, 1) } else { (1, k as isize) };
    let (b_cs, b_rs) = if b.transposed { (k as isize, 1) } else { (1, n as isize) };
    // Small products (acting on a handful of observations) are faster on one thread.
    let parallelism = if m * n * k >= 1 << 18 { gemm::Parallelism::Rayon(rayon::current_num_threads()) } else { gemm::Parallelism::None };
    // SAFETY: the sizes were checked above, so every index gemm forms from (m, n, k) and the
    // strides stays inside the three slices; `dst` does not alias the inputs (it is `&mut`).
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            accumulate,
            a.data.as_ptr(),
            a_cs,
            a_rs,
            b.data.as_ptr(),
            b_cs,
            b_rs,
            if accumulate { 1.0 } else { 0.0 },
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// `tanh` as a rational function (Eigen's float approximant), branch-free so it vectorises;
/// within 5e-7 of the exact value (tested).
#[inline(always)]
pub fn fast_tanh(x: f32) -> f32 {
    const CLAMP: f32 = 7.905_311;
    let x = x.clamp(-CLAMP, CLAMP);
    let x2 = x * x;
    let mut p = -2.760_768_5e-16_f32;
    p = p * x2 + 2.000_188e-13;
    p = p * x2 - 8.604_672e-11;
    p = p * x2 + 5.122_297e-8;
    p = p * x2 + 1.485_722_4e-5;
    p = p * x2 + 6.372_619_3e-4;
    p = p * x2 + 4.893_524_6e-3;
    p *= x;
    let mut q = 1.198_258_4e-6_f32;
    q = q * x2 + 1.185_347e-4;
    q = q * x2 + 2.268_434_7e-3;
    q = q * x2 + 4.893_525e-3;
    p / q
}

/// Splits `rows` rows of width `width` into parallel chunks.
fn chunk_rows(rows: usize) -> usize {
    let threads = rayon::current_num_threads().max(1);
    rows.div_ceil(threads).max(MIN_ROWS_PER_TASK)
}

/// What the forward pass of one hidden layer keeps for its backward pass.
pub struct HiddenSaved<'a> {
    /// Pre-activation `z = x W + b`, `rows x width`.
    pub z: &'a mut [f32],
    /// GELU only: `tanh` of the inner term, so backward needs no second `tanh`.
    pub tanh: &'a mut [f32],
    /// LayerNorm only: normalised activations, `rows x width`.
    pub xhat: &'a mut [f32],
    /// LayerNorm only: `1 / sqrt(var + eps)` per row.
    pub rstd: &'a mut [f32],
}

/// The parameters of a hidden layer's elementwise part.
#[derive(Clone, Copy)]
pub struct HiddenParams<'a> {
    pub bias: &'a [f32],
    pub activation: Activation,
    /// `(gamma, beta)` of the LayerNorm after the activation.
    pub layer_norm: Option<(&'a [f32], &'a [f32])>,
}

/// One hidden layer after its matmul: `z += b; h = act(z); out = LN(h)` (or `out = h`).
/// `z` holds `x W` on entry; `out` receives the layer output. `saved.tanh`, `saved.xhat` and
/// `saved.rstd` may be empty when the activation or LayerNorm does not need them.
pub fn hidden_forward(params: HiddenParams<'_>, width: usize, saved: HiddenSaved<'_>, out: &mut [f32]) {
    let rows = out.len() / width;
    let chunk = chunk_rows(rows);
    let chunks = rows.div_ceil(chunk);
    let tanh_chunks = chunks_or_empty(saved.tanh, chunk * width, chunks);
    let xhat_chunks = chunks_or_empty(saved.xhat, chunk * width, chunks);
    let rstd_chunks = chunks_or_empty(saved.rstd, chunk, chunks);
    saved
        .z
        .par_chunks_mut(chunk * width)
        .zip(out.par_chunks_mut(chunk * width))
        .zip(tanh_chunks)
        .zip(xhat_chunks.into_par_iter().zip(rstd_chunks))
        .for_each(|(((z, out), tanh), (xhat, rstd))| dispatch_simd!(hidden_forward_rows(params, width, z, tanh, xhat, rstd, out)));
}

/// `buffer` in chunks of `size`, or `count` empty slices for an unused (empty) buffer.
fn chunks_or_empty(buffer: &mut [f32], size: usize, count: usize) -> Vec<&mut [f32]> {
    if buffer.is_empty() { (0..count).map(|_| &mut [][..]).collect() } else { buffer.chunks_mut(size).collect() }
}

#[inline(always)]
fn hidden_forward_rows(params: HiddenParams<'_>, width: usize, z: &mut [f32], tanh: &mut [f32], xhat: &mut [f32], rstd: &mut [f32], out: &mut [f32]) {
    let rows = z.len() / width;
    for r in 0..rows {
        let zr = &mut z[r * width..(r + 1) * width];
        let or = &mut out[r * width..(r + 1) * width];
        match params.activation {
            Activation::Gelu => {
                let tr = &mut tanh[r * width..(r + 1) * width];
                for (((zv, tv), ov), bv) in zr.iter_mut().zip(tr.iter_mut()).zip(or.iter_mut()).zip(params.bias) {
                    let x = *zv + bv;
                    let t = fast_tanh(GELU_C * (x + GELU_A * x * x * x));
                    *zv = x;
                    *tv = t;
                    *ov = 0.5 * x * (1.0 + t);
                }
            }
            Activation::Relu => {
                for ((zv, ov), bv) in zr.iter_mut().zip(or.iter_mut()).zip(params.bias) {
                    let x = *zv + bv;
                    *zv = x;
                    *ov = x.max(0.0);
                }
            }
        }
        if let Some((gamma, beta)) = params.layer_norm {
            let xr = &mut xhat[r * width..(r + 1) * width];
            let mean = lane_sum(or, |v| v) / width as f32;
            let var = lane_sum(or, |v| (v - mean) * (v - mean)) / width as f32;
            let inv = 1.0 / (var + LAYER_NORM_EPS).sqrt();
            rstd[r] = inv;
            for (((ov, xv), g), b) in or.iter_mut().zip(xr.iter_mut()).zip(gamma).zip(beta) {
                let n = (*ov - mean) * inv;
                *xv = n;
                *ov = n * g + b;
            }
        }
    }
}

/// Independent accumulators of the row reductions: one AVX-512 register of f32. A plain
/// `.sum()` is one serial chain of dependent adds, which at width 64 made LayerNorm's two
/// reductions half of a small network's step.
const LANES: usize = 16;

/// `sum_i f(x_i)` in [`LANES`] accumulators, so it vectorises.
#[inline(always)]
fn lane_sum(x: &[f32], f: impl Fn(f32) -> f32) -> f32 {
    let mut acc = [0.0f32; LANES];
    let chunks = x.chunks_exact(LANES);
    let tail: f32 = chunks.remainder().iter().map(|&v| f(v)).sum();
    for chunk in chunks {
        for (a, &v) in acc.iter_mut().zip(chunk) {
            *a += f(v);
        }
    }
    acc.iter().sum::<f32>() + tail
}

/// `(sum_i g_i w_i, sum_i g_i w_i x_i)` in [`LANES`] accumulators (LayerNorm backward).
#[inline(always)]
fn lane_dot_sums(g: &[f32], w: &[f32], x: &[f32]) -> (f32, f32) {
    let (mut a, mut b) = ([0.0f32; LANES], [0.0f32; LANES]);
    let n = g.len() / LANES * LANES;
    for start in (0..n).step_by(LANES) {
        for l in 0..LANES {
            let d = g[start + l] * w[start + l];
            a[l] += d;
            b[l] += d * x[start + l];
        }
    }
    let (mut sa, mut sb) = (a.iter().sum::<f32>(), b.iter().sum::<f32>());
    for i in n..g.len() {
        let d = g[i] * w[i];
        sa += d;
        sb += d * x[i];
    }
    (sa, sb)
}

/// Column sums of the gradients of a hidden layer's own parameters.
pub struct HiddenGrads<'a> {
    pub bias: &'a mut [f32],
    pub gamma: &'a mut [f32],
    pub beta: &'a mut [f32],
}

/// Read-only view of what [`hidden_forward`] saved (see [`HiddenSaved`]), for a row range.
#[derive(Clone, Copy)]
pub struct HiddenCache<'a> {
    pub z: &'a [f32],
    pub tanh: &'a [f32],
    pub xhat: &'a [f32],
    pub rstd: &'a [f32],
}

/// Backward through one hidden layer's elementwise part. `grad` holds d(loss)/d(out) on entry
/// and d(loss)/dz on exit; parameter gradients are written (not added) to `grads`.
pub fn hidden_backward(params: HiddenParams<'_>, width: usize, cache: HiddenCache<'_>, grad: &mut [f32], grads: HiddenGrads<'_>) {
    let HiddenCache { z, tanh, xhat, rstd } = cache;
    let chunk = REDUCTION_ROWS_PER_TASK;
    let ln = params.layer_norm.is_some();
    // Per chunk: partial sums of (bias, gamma, beta) gradients, reduced below.
    let partials: Vec<Vec<f32>> = grad
        .par_chunks_mut(chunk * width)
        .enumerate()
        .map(|(c, g)| {
            let start = c * chunk;
            let n = g.len() / width;
            let span = start * width..(start + n) * width;
            let mut sums = vec![0.0f32; 3 * width];
            let t = if params.activation == Activation::Gelu { &tanh[span.clone()] } else { &[][..] };
            let (x, s) = if ln { (&xhat[span.clone()], &rstd[start..start + n]) } else { (&[][..], &[][..]) };
            let rows = HiddenCache { z: &z[span], tanh: t, xhat: x, rstd: s };
            dispatch_simd!(hidden_backward_rows(params, width, rows, g, &mut sums));
            sums
        })
        .collect();
    grads.bias.fill(0.0);
    grads.gamma.fill(0.0);
    grads.beta.fill(0.0);
    for sums in &partials {
        add_into(grads.bias, &sums[..width]);
        if ln {
            add_into(grads.gamma, &sums[width..2 * width]);
            add_into(grads.beta, &sums[2 * width..]);
        }
    }
}

fn add_into(dst: &mut [f32], src: &[f32]) {
    for (d, s) in dst.iter_mut().zip(src) {
        *d += s;
    }
}

#[inline(always)]
// Rows are indexed because `rstd` and `xhat` are empty without LayerNorm.
#[allow(clippy::needless_range_loop)]
fn hidden_backward_rows(params: HiddenParams<'_>, width: usize, cache: HiddenCache<'_>, grad: &mut [f32], sums: &mut [f32]) {
    let HiddenCache { z, tanh, xhat, rstd } = cache;
    let rows = grad.len() / width;
    let (db, rest) = sums.split_at_mut(width);
    let (dgamma, dbeta) = rest.split_at_mut(width);
    for r in 0..rows {
        let span = r * width..(r + 1) * width;
        let gr = &mut grad[span.clone()];
        if let Some((gamma, _)) = params.layer_norm {
            let xr = &xhat[span.clone()];
            // dxhat = dout * gamma; dh = rstd * (dxhat - mean(dxhat) - xhat * mean(dxhat * xhat))
            for (((g, x), dg), dbt) in gr.iter().zip(xr).zip(dgamma.iter_mut()).zip(dbeta.iter_mut()) {
                *dg += g * x;
                *dbt += g;
            }
            let (sum_dx, sum_dxx) = lane_dot_sums(gr, gamma, xr);
            let mean_dx = sum_dx / width as f32;
            let mean_dxx = sum_dxx / width as f32;
            let inv = rstd[r];
            for ((g, x), ga) in gr.iter_mut().zip(xr).zip(gamma) {
                *g = inv * (*g * ga - mean_dx - x * mean_dxx);
            }
        }
        let zr = &z[span.clone()];
        match params.activation {
            Activation::Gelu => {
                let tr = &tanh[span];
                for (((g, &x), &t), b) in gr.iter_mut().zip(zr).zip(tr).zip(db.iter_mut()) {
                    let inner = GELU_C * (1.0 + 3.0 * GELU_A * x * x);
                    let d = 0.5 * (1.0 + t) + 0.5 * x * (1.0 - t * t) * inner;
                    *g *= d;
                    *b += *g;
                }
            }
            Activation::Relu => {
                for ((g, &x), b) in gr.iter_mut().zip(zr).zip(db.iter_mut()) {
                    if x <= 0.0 {
                        *g = 0.0;
                    }
                    *b += *g;
                }
            }
        }
    }
}

/// `out[r] += bias` for every row (the output layer has no activation).
pub fn add_bias(out: &mut [f32], bias: &[f32]) {
    let width = bias.len();
    for row in out.chunks_mut(width) {
        add_into(row, bias);
    }
}

/// Column sums of a `rows x width` matrix, written to `dst`.
pub fn column_sums(src: &[f32], width: usize, dst: &mut [f32]) {
    dst.fill(0.0);
    for row in src.chunks(width) {
        add_into(dst, row);
    }
}

/// Adam's constants (Kingma and Ba; optax's and PyTorch's defaults for the betas and eps).
#[derive(Clone, Copy, Debug)]
pub struct AdamStep {
    pub lr: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    /// 1-based step count, for the bias corrections.
    pub step: u64,
}

/// One Adam update in place: `m`, `v` and `params` move; `grad` is read.
pub fn adam_update(s: AdamStep, params: &mut [f32], grad: &[f32], m: &mut [f32], v: &mut [f32]) {
    let c1 = 1.0 - s.beta1.powi(s.step.min(i32::MAX as u64) as i32);
    let c2 = 1.0 - s.beta2.powi(s.step.min(i32::MAX as u64) as i32);
    let step_size = s.lr / c1;
    let c2_sqrt = c2.sqrt();
    let chunk = 16 * 1024;
    params.par_chunks_mut(chunk).zip(grad.par_chunks(chunk)).zip(m.par_chunks_mut(chunk).zip(v.par_chunks_mut(chunk))).for_each(
        |((p, g), (m, v))| {
            dispatch_simd!(for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                *m = s.beta1 * *m + (1.0 - s.beta1) * g;
                *v = s.beta2 * *v + (1.0 - s.beta2) * g * g;
                // p -= lr * m_hat / (sqrt(v_hat) + eps), with the corrections folded in.
                *p -= step_size * *m / (v.sqrt() / c2_sqrt + s.eps);
            })
        },
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fast_tanh_matches_the_exact_function() {
        let mut worst = 0.0f64;
        for i in -20_000..=20_000 {
            let x = i as f32 * 1e-3;
            worst = worst.max((fast_tanh(x) as f64 - (x as f64).tanh()).abs());
        }
        assert!(worst < 5e-7, "max |fast_tanh - tanh| = {worst}");
        assert_eq!(fast_tanh(100.0), 1.0);
        assert_eq!(fast_tanh(-100.0), -1.0);
    }

    #[test]
    fn matmul_handles_every_transpose_combination() {
        // a = [[1, 2, 3], [4, 5, 6]] (2x3), b = [[1, 0], [0, 1], [1, 1]] (3x2)
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let a_t = [1.0, 4.0, 2.0, 5.0, 3.0, 6.0];
        let b = [1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
        let b_t = [1.0, 0.0, 1.0, 0.0, 1.0, 1.0];
        let expected = [4.0, 5.0, 10.0, 11.0];
        for (a_op, b_op) in [
            (Operand::plain(&a), Operand::plain(&b)),
            (Operand::transposed(&a_t), Operand::plain(&b)),
            (Operand::plain(&a), Operand::transposed(&b_t)),
            (Operand::transposed(&a_t), Operand::transposed(&b_t)),
        ] {
            let mut c = [100.0; 4];
            matmul(&mut c, a_op, b_op, 2, 3, 2, false);
            assert_eq!(c, expected);
            matmul(&mut c, a_op, b_op, 2, 3, 2, true);
            assert_eq!(c, expected.map(|v| 2.0 * v));
        }
    }

    #[test]
    fn backward_reductions_do_not_depend_on_the_thread_count() {
        // 1000 rows, not a multiple of any chunk; GELU + LayerNorm so every partial sum is used.
        let (rows, width) = (1000, 48);
        let mut rng = 12345u32;
        let mut next = move || {
            rng = rng.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (rng >> 8) as f32 / (1u32 << 24) as f32 - 0.5
        };
        let z0: Vec<f32> = (0..rows * width).map(|_| next()).collect();
        let upstream: Vec<f32> = (0..rows * width).map(|_| next()).collect();
        let x: Vec<f32> = (0..rows * width).map(|_| next()).collect();
        let (bias, gamma, beta) = (vec![0.1f32; width], vec![1.5f32; width], vec![-0.2f32; width]);
        let params = HiddenParams { bias: &bias, activation: Activation::Gelu, layer_norm: Some((&gamma, &beta)) };
        let on_threads = |threads: usize| {
            rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap().install(|| {
                let (mut z, mut tanh, mut xhat, mut rstd) = (z0.clone(), vec![0.0; rows * width], vec![0.0; rows * width], vec![0.0; rows]);
                let mut out = vec![0.0; rows * width];
                hidden_forward(params, width, HiddenSaved { z: &mut z, tanh: &mut tanh, xhat: &mut xhat, rstd: &mut rstd }, &mut out);
                let mut grad = upstream.clone();
                let (mut db, mut dg, mut dbeta) = (vec![0.0; width], vec![0.0; width], vec![0.0; width]);
                let cache = HiddenCache { z: &z, tanh: &tanh, xhat: &xhat, rstd: &rstd };
                hidden_backward(params, width, cache, &mut grad, HiddenGrads { bias: &mut db, gamma: &mut dg, beta: &mut dbeta });
                // The weight gradient: a reduction over the 1000 rows inside gemm.
                let mut dw = vec![0.0; width * width];
                matmul(&mut dw, Operand::transposed(&x), Operand::plain(&grad), width, rows, width, false);
                (out, grad, db, dg, dbeta, dw)
            })
        };
        assert_eq!(on_threads(1), on_threads(2));
        assert_eq!(on_threads(1), on_threads(3));
    }

    #[test]
    fn adam_first_step_moves_each_parameter_by_the_learning_rate() {
        // With bias correction, step 1 gives m_hat = g and v_hat = g^2, so the update is
        // lr * g / (|g| + eps) ~ lr * sign(g).
        let mut p = vec![1.0, 1.0, 1.0];
        let g = vec![0.5, -2.0, 0.0];
        let (mut m, mut v) = (vec![0.0; 3], vec![0.0; 3]);
        let s = AdamStep { lr: 0.1, beta1: 0.9, beta2: 0.999, eps: 1e-8, step: 1 };
        adam_update(s, &mut p, &g, &mut m, &mut v);
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] - 1.1).abs() < 1e-6 && p[2] == 1.0, "{p:?}");
    }
}

//! Fused candle ops for training the network: a dense layer (matmul, bias and optional tanh)
//! and the diagonal Gaussian's log-probability, each one op forward and one backward.
//!
//! Why: at the RAS shape (64 units, 256-row minibatches) one candle op is a few microseconds of
//! arithmetic, and candle's autograd adds, per op, a fresh result buffer, a zero-filled gradient
//! and an add into it; a layer built from `matmul`, a bias add and a tanh also computes the
//! gradient of the network's input, which is data. Composed that way, dispatch and copies cost
//! about twice the arithmetic (docs/scaling.md, "One thread").

use super::tanh_in_place;
use candle_core::{CpuStorage, CustomOp3, Layout, Result, Shape, Storage, Tensor, bail};

/// The values of a contiguous f32 CPU storage under `layout` (what a custom op reads).
pub fn f32_rows<'a>(storage: &'a CpuStorage, layout: &Layout, what: &str) -> Result<&'a [f32]> {
    let CpuStorage::F32(data) = storage else {
        bail!("{what} supports f32 only");
    };
    let Some((start, end)) = layout.contiguous_offsets() else {
        bail!("{what} needs a contiguous input");
    };
    Ok(&data[start..end])
}

/// `f` on a CPU tensor's f32 values in row-major order (copied only if not contiguous).
fn with_values<R>(t: &Tensor, what: &str, f: impl FnOnce(&[f32]) -> Result<R>) -> Result<R> {
    let t = if t.is_contiguous() { t.clone() } else { t.contiguous()? };
    let (storage, layout) = t.storage_and_layout();
    let Storage::Cpu(cpu) = &*storage else {
        bail!("{what} runs on the CPU only");
    };
    f(f32_rows(cpu, layout, what)?)
}

/// A matrix operand of [`matmul`]: its values and the element strides of a row and a column.
#[derive(Clone, Copy)]
struct Operand<'a> {
    data: &'a [f32],
    row_stride: usize,
    col_stride: usize,
}

impl<'a> Operand<'a> {
    /// A row-major matrix with `cols` columns.
    fn rows(data: &'a [f32], cols: usize) -> Self {
        Operand { data, row_stride: cols, col_stride: 1 }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    fn transposed(data: &'a [f32], cols: usize) -> Self {
        Operand { data, row_stride: 1, col_stride: cols }
    }

    fn covers(&self, rows: usize, cols: usize) -> bool {
        rows == 0 || cols == 0 || (rows - 1) * self.row_stride + (cols - 1) * self.col_stride < self.data.len()
    }
}

/// `lhs · rhs` for lhs [m, k] and rhs [k, n], as a row-major [m, n] matrix, on this thread
/// (single-threaded gemm sums in a fixed order, so results repeat bit for bit). The result is
/// written once, never zero-filled first: at these sizes the fill cost as much as a tenth of
/// the product.
fn matmul(m: usize, n: usize, k: usize, lhs: Operand, rhs: Operand) -> Vec<f32> {
    assert!(lhs.covers(m, k) && rhs.covers(k, n), "gemm operands out of bounds");
    if m == 0 || n == 0 || k == 0 {
        return vec![0.0; m * n];
    }
    let mut dst: Vec<f32> = Vec::with_capacity(m * n);
    let s = |x: usize| x as isize;
    // SAFETY: the assert above keeps every element gemm reads inside `lhs`/`rhs`; `dst` has
    // room for the m·n elements gemm writes, and with `read_dst = false` it reads none of
    // them, so every one of the m·n is written before `set_len` makes them readable.
    unsafe {
        ::gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            s(n),
            false,
            lhs.data.as_ptr(),
            s(lhs.col_stride),
            s(lhs.row_stride),
            rhs.data.as_ptr(),
            s(rhs.col_stride),
            s(rhs.row_stride),
            0.0,
            1.0,
            false,
            false,
            false,
            ::gemm::Parallelism::None,
        );
        dst.set_len(m * n);
    }
    dst
}

/// `x Wᵀ + b`, through [`super::fast_tanh`] when `tanh`, for x [B, in], W [out, in], b [out].
/// `input_grad: false` leaves x without a gradient: the first layer's input is data.
pub(crate) struct Dense {
    pub tanh: bool,
    pub input_grad: bool,
}

fn dims2(layout: &Layout, what: &str) -> Result<(usize, usize)> {
    match layout.shape().dims() {
        &[r, c] => Ok((r, c)),
        d => bail!("{what}: expected a matrix, got {d:?}"),
    }
}

impl CustomOp3 for Dense {
    fn name(&self) -> &'static str {
        if self.tanh { "dense-tanh" } else { "dense" }
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let what = self.name();
        let ((rows, inp), (out, w_in)) = (dims2(l1, what)?, dims2(l2, what)?);
        if w_in != inp || l3.shape().dims() != [out] {
            bail!("{what}: input {:?}, weight {:?} and bias {:?} disagree", l1.shape(), l2.shape(), l3.shape());
        }
        let (x, w, b) = (f32_rows(s1, l1, what)?, f32_rows(s2, l2, what)?, f32_rows(s3, l3, what)?);
        let mut y = matmul(rows, out, inp, Operand::rows(x, inp), Operand::transposed(w, inp));
        for row in y.chunks_exact_mut(out) {
            row.iter_mut().zip(b).for_each(|(v, b)| *v += b);
        }
        if self.tanh {
            tanh_in_place(&mut y);
        }
        Ok((CpuStorage::F32(y), Shape::from((rows, out))))
    }

    fn bwd(
        &self,
        x: &Tensor,
        w: &Tensor,
        _b: &Tensor,
        res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let what = self.name();
        let (rows, out) = res.dims2()?;
        let inp = x.dim(1)?;
        // The gradient before the activation: g · (1 − tanh²) for tanh layers.
        let g_pre: Vec<f32> = with_values(grad, what, |g| {
            if self.tanh {
                with_values(res, what, |y| Ok(g.iter().zip(y).map(|(g, y)| g * (1.0 - y * y)).collect()))
            } else {
                Ok(g.to_vec())
            }
        })?;
        let mut g_b = vec![0.0f32; out];
        for row in g_pre.chunks_exact(out) {
            g_b.iter_mut().zip(row).for_each(|(s, v)| *s += v);
        }
        let g_w = with_values(x, what, |x| {
            Ok(matmul(out, inp, rows, Operand::transposed(&g_pre, out), Operand::rows(x, inp)))
        })?;
        let g_x = if self.input_grad {
            let g_x = with_values(w, what, |w| {
                Ok(matmul(rows, inp, out, Operand::rows(&g_pre, out), Operand::rows(w, inp)))
            })?;
            Some(Tensor::from_vec(g_x, (rows, inp), x.device())?)
        } else {
            None
        };
        let dev = x.device();
        Ok((g_x, Some(Tensor::from_vec(g_w, (out, inp), dev)?), Some(Tensor::from_vec(g_b, out, dev)?)))
    }
}

/// Log-probabilities [B] of actions [B, k] under N(mean [B, k], exp(log_std [k])²); gradients
/// for the mean and `log_std`, none for the actions.
pub(crate) struct GaussianLogProb;

impl CustomOp3 for GaussianLogProb {
    fn name(&self) -> &'static str {
        "gaussian-log-prob"
    }

    fn cpu_fwd(
        &self,
        s1: &CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
        s3: &CpuStorage,
        l3: &Layout,
    ) -> Result<(CpuStorage, Shape)> {
        let what = self.name();
        let (rows, k) = dims2(l1, what)?;
        if l2.shape() != l1.shape() || l3.shape().dims() != [k] {
            bail!("{what}: mean {:?}, actions {:?} and log_std {:?} disagree", l1.shape(), l2.shape(), l3.shape());
        }
        let (mean, act, log_std) = (f32_rows(s1, l1, what)?, f32_rows(s2, l2, what)?, f32_rows(s3, l3, what)?);
        let inv_std: Vec<f32> = log_std.iter().map(|s| (-s).exp()).collect();
        let norm = -log_std.iter().sum::<f32>() - 0.5 * k as f32 * (2.0 * std::f32::consts::PI).ln();
        let mut out = Vec::with_capacity(rows);
        for (m, a) in mean.chunks_exact(k).zip(act.chunks_exact(k)) {
            let quad: f32 = m.iter().zip(a).zip(&inv_std).map(|((m, a), i)| ((a - m) * i).powi(2)).sum();
            out.push(-0.5 * quad + norm);
        }
        debug_assert_eq!(out.len(), rows);
        Ok((CpuStorage::F32(out), Shape::from(rows)))
    }

    fn bwd(
        &self,
        mean: &Tensor,
        act: &Tensor,
        log_std: &Tensor,
        _res: &Tensor,
        grad: &Tensor,
    ) -> Result<(Option<Tensor>, Option<Tensor>, Option<Tensor>)> {
        let what = self.name();
        let (rows, k) = mean.dims2()?;
        let g = with_values(grad, what, |g| Ok(g.to_vec()))?;
        let inv_var: Vec<f32> = with_values(log_std, what, |s| Ok(s.iter().map(|s| (-2.0 * s).exp()).collect()))?;
        let mut g_mean = vec![0.0f32; rows * k];
        let mut g_log_std = vec![0.0f32; k];
        with_values(mean, what, |m| {
            with_values(act, what, |a| {
                for r in 0..rows {
                    for j in 0..k {
                        let d = a[r * k + j] - m[r * k + j];
                        // ∂/∂mean = (a − m)/σ², ∂/∂log σ = z² − 1 with z = (a − m)/σ.
                        g_mean[r * k + j] = g[r] * d * inv_var[j];
                        g_log_std[j] += g[r] * (d * d * inv_var[j] - 1.0);
                    }
                }
                Ok(())
            })
        })?;
        let dev = mean.device();
        Ok((Some(Tensor::from_vec(g_mean, (rows, k), dev)?), None, Some(Tensor::from_vec(g_log_std, k, dev)?)))
    }
}

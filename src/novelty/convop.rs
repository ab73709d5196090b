//! Convolutions for training the autoencoders on the CPU, as candle custom ops.
//!
//! candle 0.11's CPU backend runs `conv_transpose2d` as a direct loop (one dot product per
//! output element and tap) while `conv2d` uses im2col + gemm. Training an autoencoder hits the
//! slow loop twice: in the decoder's forward pass and in every convolution's backward pass
//! (the gradient of a convolution's input is a transposed convolution). These ops give the same
//! results with the transposed convolution as one gemm + col2im per image:
//!
//! - [`conv2d`]: im2col + gemm forward; backward input gradient through the gemm transposed
//!   convolution, kernel gradient as im2col + gemm (candle's runs a direct convolution with the
//!   whole picture as the kernel).
//! - [`conv_transpose2d`]: gemm + col2im forward; backward through [`conv2d`] (input
//!   gradient) and the same im2col kernel gradient.
//!
//! Tests compare outputs and gradients with candle's own ops.

use candle_core::{CpuStorage, CustomOp2, Layout, Result, Shape, Tensor};
use rayon::prelude::*;

use super::gemm::matmul;

/// `x` (n, c_in, h, w) convolved with `w` (c_out, c_in, k, k), as candle's `conv2d` (dilation 1,
/// one group), computed as im2col + gemm forward and backward.
pub fn conv2d(x: &Tensor, w: &Tensor, padding: usize, stride: usize) -> Result<Tensor> {
    x.apply_op2(w, ConvOp { padding, stride })
}

/// `x` (n, c_in, h, w) through the transposed convolution with `w` (c_in, c_out, k, k), as
/// candle's `conv_transpose2d` (dilation 1), computed as gemm + col2im forward and backward.
pub fn conv_transpose2d(x: &Tensor, w: &Tensor, padding: usize, output_padding: usize, stride: usize) -> Result<Tensor> {
    x.apply_op2(w, ConvTOp { padding, output_padding, stride })
}

/// Geometry of one convolution: input (c, h, w), kernel k0×k1, stride, padding, and the grid of
/// output positions (oh, ow).
#[derive(Clone, Copy, Debug)]
pub(super) struct Geom {
    pub(super) c: usize,
    pub(super) h: usize,
    pub(super) w: usize,
    pub(super) k0: usize,
    pub(super) k1: usize,
    pub(super) stride: usize,
    pub(super) padding: usize,
    pub(super) oh: usize,
    pub(super) ow: usize,
}

/// im2col: row (ci, kh, kw), column (oy, ox) holds x[ci, oy·s + kh − p, ox·s + kw − p] (0 outside).
fn im2col(x: &[f32], g: Geom, cols: &mut [f32]) {
    let n = g.oh * g.ow;
    let (s, p) = (g.stride, g.padding);
    for ci in 0..g.c {
        let plane = &x[ci * g.h * g.w..(ci + 1) * g.h * g.w];
        for kh in 0..g.k0 {
            for kw in 0..g.k1 {
                let row = &mut cols[((ci * g.k0 + kh) * g.k1 + kw) * n..][..n];
                // Output columns whose input column ox·s + kw − p is inside.
                let ox0 = p.saturating_sub(kw).div_ceil(s).min(g.ow);
                let ox1 = (g.w + p).saturating_sub(kw).div_ceil(s).clamp(ox0, g.ow);
                for (oy, dst) in row.chunks_exact_mut(g.ow).enumerate() {
                    let iy = (oy * s + kh) as isize - p as isize;
                    if iy < 0 || iy >= g.h as isize {
                        dst.fill(0.0);
                        continue;
                    }
                    let src = &plane[iy as usize * g.w..(iy as usize + 1) * g.w];
                    dst[..ox0].fill(0.0);
                    dst[ox1..].fill(0.0);
                    let ix0 = ox0 * s + kw - p;
                    for (j, d) in dst[ox0..ox1].iter_mut().enumerate() {
                        *d = src[ix0 + j * s];
                    }
                }
            }
        }
    }
}

/// col2im, the adjoint of [`im2col`]: adds column (oy, ox) of row (ci, kh, kw) into
/// out[ci, oy·s + kh − p, ox·s + kw − p] where that is inside.
fn col2im(cols: &[f32], g: Geom, out: &mut [f32]) {
    let n = g.oh * g.ow;
    let (s, p) = (g.stride, g.padding);
    for ci in 0..g.c {
        let plane = &mut out[ci * g.h * g.w..(ci + 1) * g.h * g.w];
        for kh in 0..g.k0 {
            for kw in 0..g.k1 {
                let row = &cols[((ci * g.k0 + kh) * g.k1 + kw) * n..][..n];
                let ox0 = p.saturating_sub(kw).div_ceil(s).min(g.ow);
                let ox1 = (g.w + p).saturating_sub(kw).div_ceil(s).clamp(ox0, g.ow);
                if ox0 == ox1 {
                    continue;
                }
                for (oy, src) in row.chunks_exact(g.ow).enumerate() {
                    let iy = (oy * s + kh) as isize - p as isize;
                    if iy < 0 || iy >= g.h as isize {
                        continue;
                    }
                    let dst = &mut plane[iy as usize * g.w..(iy as usize + 1) * g.w];
                    let ix0 = ox0 * s + kw - p;
                    for (j, &v) in src[ox0..ox1].iter().enumerate() {
                        dst[ix0 + j * s] += v;
                    }
                }
            }
        }
    }
}

fn out_len(size: usize, k: usize, stride: usize, padding: usize) -> Result<usize> {
    (size + 2 * padding)
        .checked_sub(k)
        .map(|v| v / stride + 1)
        .ok_or_else(|| candle_core::Error::Msg(format!("convolution: kernel {k} larger than padded input {size}+2×{padding}")))
}

/// Forward convolution of contiguous data: x (n, c_in, h, w), w (c_out, c_in, k0, k1).
pub(super) fn conv_forward(
    x: &[f32],
    (n, c_in, h, w): (usize, usize, usize, usize),
    kern: &[f32],
    (c_out, k0, k1): (usize, usize, usize),
    stride: usize,
    padding: usize,
) -> Result<(Vec<f32>, Shape)> {
    let g = Geom { c: c_in, h, w, k0, k1, stride, padding, oh: out_len(h, k0, stride, padding)?, ow: out_len(w, k1, stride, padding)? };
    let (hw, ohw, kk) = (h * w, g.oh * g.ow, c_in * k0 * k1);
    let mut out = vec![0.0f32; n * c_out * ohw];
    out.par_chunks_mut(c_out * ohw).enumerate().for_each(|(b, dst)| {
        let mut cols = vec![0.0f32; kk * ohw];
        im2col(&x[b * c_in * hw..(b + 1) * c_in * hw], g, &mut cols);
        // out (c_out × ohw) = w (c_out × kk) · cols (kk × ohw)
        matmul(c_out, ohw, kk, dst, kern, 1, kk as isize, &cols, 1, ohw as isize);
    });
    Ok((out, Shape::from((n, c_out, g.oh, g.ow))))
}

/// Transposed convolution of contiguous data: x (n, c_in, h, w), w (c_in, c_out, k0, k1).
#[allow(clippy::too_many_arguments)]
pub(super) fn convt_forward(
    x: &[f32],
    (n, c_in, h, w): (usize, usize, usize, usize),
    kern: &[f32],
    (c_out, k0, k1): (usize, usize, usize),
    stride: usize,
    padding: usize,
    output_padding: usize,
) -> Result<(Vec<f32>, Shape)> {
    let size = |i: usize, k: usize| {
        ((i - 1) * stride + k + output_padding)
            .checked_sub(2 * padding)
            .ok_or_else(|| candle_core::Error::Msg("conv_transpose2d: padding too large".into()))
    };
    let (oh, ow) = (size(h, k0)?, size(w, k1)?);
    // The output is the input of the convolution this one transposes.
    let g = Geom { c: c_out, h: oh, w: ow, k0, k1, stride, padding, oh: h, ow: w };
    let (hw, ohw, r) = (h * w, oh * ow, c_out * k0 * k1);
    let mut out = vec![0.0f32; n * c_out * ohw];
    out.par_chunks_mut(c_out * ohw).enumerate().for_each(|(b, dst)| {
        // cols (r × hw) = wᵀ (r × c_in) · x (c_in × hw); w is (c_in × r) row-major.
        let mut cols = vec![0.0f32; r * hw];
        matmul(r, hw, c_in, &mut cols, kern, r as isize, 1, &x[b * c_in * hw..(b + 1) * c_in * hw], 1, hw as isize);
        col2im(&cols, g, dst);
    });
    Ok((out, Shape::from((n, c_out, oh, ow))))
}

/// Kernel gradient summed over the batch: Σ_b a_b (m × q) · im2col(src_b)ᵀ (q × r), where the
/// im2col of `src` runs over the positions of `a`. For a convolution a = the output gradient,
/// src = the input; for a transposed convolution a = the input, src = the output gradient.
pub(super) fn kernel_grad(a: &[f32], m: usize, src: &[f32], g: Geom, n: usize) -> Vec<f32> {
    let q = g.oh * g.ow;
    let r = g.c * g.k0 * g.k1;
    let src_len = g.c * g.h * g.w;
    let partial = |b: usize| {
        let mut cols = vec![0.0f32; r * q];
        im2col(&src[b * src_len..(b + 1) * src_len], g, &mut cols);
        let mut acc = vec![0.0f32; m * r];
        matmul(m, r, q, &mut acc, &a[b * m * q..(b + 1) * m * q], 1, q as isize, &cols, q as isize, 1);
        acc
    };
    (0..n).into_par_iter().map(partial).reduce(
        || vec![0.0f32; m * r],
        |mut x, y| {
            for (a, b) in x.iter_mut().zip(&y) {
                *a += b;
            }
            x
        },
    )
}

struct ConvOp {
    padding: usize,
    stride: usize,
}

impl CustomOp2 for ConvOp {
    fn name(&self) -> &'static str {
        "vip-conv2d"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(s1, l1)?;
        let w = contiguous_f32(s2, l2)?;
        let (n, c_in, h, wd) = l1.shape().dims4()?;
        let (c_out, wc_in, k0, k1) = l2.shape().dims4()?;
        if wc_in != c_in {
            candle_core::bail!("conv2d: input has {c_in} channels, kernel expects {wc_in}")
        }
        let (out, shape) = conv_forward(&x, (n, c_in, h, wd), &w, (c_out, k0, k1), self.stride, self.padding)?;
        Ok((CpuStorage::F32(out), shape))
    }

    fn bwd(&self, arg: &Tensor, kernel: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let (_, _, k0, _) = kernel.dims4()?;
        let grad_h = grad.dim(2)?;
        let out_size = (grad_h - 1) * self.stride + k0 - 2 * self.padding;
        let output_padding = arg.dim(2)? - out_size;
        let grad_arg = grad.apply_op2_no_bwd(kernel, &ConvTOp { padding: self.padding, output_padding, stride: self.stride })?;
        let grad_kernel =
            grad.apply_op2_no_bwd(arg, &KernelGrad { padding: self.padding, stride: self.stride, k: (k0, kernel.dim(3)?) })?;
        Ok((Some(grad_arg), Some(grad_kernel)))
    }
}

struct ConvTOp {
    padding: usize,
    output_padding: usize,
    stride: usize,
}

impl CustomOp2 for ConvTOp {
    fn name(&self) -> &'static str {
        "vip-conv-transpose2d"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let x = contiguous_f32(s1, l1)?;
        let w = contiguous_f32(s2, l2)?;
        let (n, c_in, h, wd) = l1.shape().dims4()?;
        let (wc_in, c_out, k0, k1) = l2.shape().dims4()?;
        if wc_in != c_in {
            candle_core::bail!("conv_transpose2d: input has {c_in} channels, kernel expects {wc_in}")
        }
        let (out, shape) = convt_forward(&x, (n, c_in, h, wd), &w, (c_out, k0, k1), self.stride, self.padding, self.output_padding)?;
        Ok((CpuStorage::F32(out), shape))
    }

    fn bwd(&self, arg: &Tensor, kernel: &Tensor, _res: &Tensor, grad: &Tensor) -> Result<(Option<Tensor>, Option<Tensor>)> {
        let grad_arg = grad.apply_op2_no_bwd(kernel, &ConvOp { padding: self.padding, stride: self.stride })?;
        let (_, _, k0, k1) = kernel.dims4()?;
        let grad_kernel = arg.apply_op2_no_bwd(grad, &KernelGrad { padding: self.padding, stride: self.stride, k: (k0, k1) })?;
        Ok((Some(grad_arg), Some(grad_kernel)))
    }
}

/// The kernel gradient as an op of (a, src): for a convolution (output gradient, input) giving
/// (c_out, c_in, k0, k1); for a transposed one (input, output gradient) giving (c_in, c_out, k0, k1).
struct KernelGrad {
    padding: usize,
    stride: usize,
    k: (usize, usize),
}

impl CustomOp2 for KernelGrad {
    fn name(&self) -> &'static str {
        "vip-conv-kernel-grad"
    }

    fn cpu_fwd(&self, s1: &CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<(CpuStorage, Shape)> {
        let a = contiguous_f32(s1, l1)?;
        let src = contiguous_f32(s2, l2)?;
        let (n, m, ah, aw) = l1.shape().dims4()?;
        let (_, c, h, w) = l2.shape().dims4()?;
        let (k0, k1) = self.k;
        let g = Geom { c, h, w, k0, k1, stride: self.stride, padding: self.padding, oh: ah, ow: aw };
        let out = kernel_grad(&a, m, &src, g, n);
        Ok((CpuStorage::F32(out), Shape::from((m, c, k0, k1))))
    }
}

/// The f32 data of a storage in its layout's (row-major) order.
fn contiguous_f32<'a>(s: &'a CpuStorage, l: &Layout) -> Result<std::borrow::Cow<'a, [f32]>> {
    let CpuStorage::F32(v) = s else { candle_core::bail!("convolution ops take f32 tensors") };
    let data = match l.contiguous_offsets() {
        Some((a, b)) => std::borrow::Cow::Borrowed(&v[a..b]),
        None => std::borrow::Cow::Owned(strided_gather(v, l)),
    };
    Ok(data)
}

/// The elements a strided layout addresses, in row-major order of its shape.
fn strided_gather(v: &[f32], l: &Layout) -> Vec<f32> {
    let dims = l.dims();
    let stride = l.stride();
    let n = l.shape().elem_count();
    let mut out = Vec::with_capacity(n);
    let mut idx = vec![0usize; dims.len()];
    for _ in 0..n {
        let off: usize = l.start_offset() + idx.iter().zip(stride).map(|(i, s)| i * s).sum::<usize>();
        out.push(v[off]);
        for d in (0..dims.len()).rev() {
            idx[d] += 1;
            if idx[d] < dims[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    fn close(a: &Tensor, b: &Tensor, tol: f32) {
        assert_eq!(a.dims(), b.dims());
        let a = a.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let b = b.flatten_all().unwrap().to_vec1::<f32>().unwrap();
        let scale = b.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-6);
        let worst = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0f32, f32::max);
        assert!(worst <= tol * scale, "largest difference {worst} (scale {scale})");
    }

    /// Forward and both gradients equal candle's ops, for the autoencoders' shapes (stride 2,
    /// padding 1, output padding 1; stride 1 for the output layer) and odd sizes.
    #[test]
    fn the_convolution_ops_match_candles_forward_and_backward() {
        let dev = Device::Cpu;
        for &(n, c_in, c_out, h, w, stride, padding) in
            &[(2usize, 3usize, 5usize, 12usize, 10usize, 2usize, 1usize), (1, 4, 3, 7, 9, 1, 1), (3, 2, 4, 8, 8, 2, 0)]
        {
            let x = Var::from_tensor(&Tensor::randn(0f32, 1.0, (n, c_in, h, w), &dev).unwrap()).unwrap();
            // conv2d
            let k = Var::from_tensor(&Tensor::randn(0f32, 1.0, (c_out, c_in, 3, 3), &dev).unwrap()).unwrap();
            let ours = conv2d(x.as_tensor(), k.as_tensor(), padding, stride).unwrap();
            let theirs = x.as_tensor().conv2d(k.as_tensor(), padding, stride, 1, 1).unwrap();
            close(&ours, &theirs, 1e-5);
            let probe = Tensor::randn(0f32, 1.0, theirs.dims(), &dev).unwrap();
            let g1 = (ours * &probe).unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = (theirs * &probe).unwrap().sum_all().unwrap().backward().unwrap();
            close(g1.get(x.as_tensor()).unwrap(), g2.get(x.as_tensor()).unwrap(), 1e-5);
            close(g1.get(k.as_tensor()).unwrap(), g2.get(k.as_tensor()).unwrap(), 1e-5);
            // conv_transpose2d
            let out_pad = if stride == 2 { 1 } else { 0 };
            let kt = Var::from_tensor(&Tensor::randn(0f32, 1.0, (c_in, c_out, 3, 3), &dev).unwrap()).unwrap();
            let ours = conv_transpose2d(x.as_tensor(), kt.as_tensor(), padding, out_pad, stride).unwrap();
            let theirs = x.as_tensor().conv_transpose2d(kt.as_tensor(), padding, out_pad, stride, 1).unwrap();
            close(&ours, &theirs, 1e-5);
            let probe = Tensor::randn(0f32, 1.0, theirs.dims(), &dev).unwrap();
            let g1 = (ours * &probe).unwrap().sum_all().unwrap().backward().unwrap();
            let g2 = (theirs * &probe).unwrap().sum_all().unwrap().backward().unwrap();
            close(g1.get(x.as_tensor()).unwrap(), g2.get(x.as_tensor()).unwrap(), 1e-5);
            close(g1.get(kt.as_tensor()).unwrap(), g2.get(kt.as_tensor()).unwrap(), 1e-5);
        }
    }

    /// A transposed (non-contiguous) input gives the same result as its contiguous copy.
    #[test]
    fn strided_inputs_are_read_in_their_layout() {
        let dev = Device::Cpu;
        let x = Tensor::randn(0f32, 1.0, (2, 3, 6, 5), &dev).unwrap().transpose(2, 3).unwrap();
        let k = Tensor::randn(0f32, 1.0, (3, 4, 3, 3), &dev).unwrap();
        let a = conv_transpose2d(&x, &k, 1, 1, 2).unwrap();
        let b = conv_transpose2d(&x.contiguous().unwrap(), &k, 1, 1, 2).unwrap();
        close(&a, &b, 1e-6);
    }
}

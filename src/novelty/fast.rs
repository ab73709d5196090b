//! A fast CPU forward pass for the autoencoders, giving the same outputs as the candle model
//! (a test checks it): stride-2 convolutions as im2col + gemm, transposed convolutions as gemm +
//! col2im (candle's CPU backend runs them as a direct loop, two thirds of its forward time),
//! the final 3-channel convolution directly, bias and ReLU fused into each layer's output pass,
//! and scratch buffers reused between frames. One frame runs on one thread; frames run in
//! parallel (rayon) in [`FastAe::forward_batch`].

use std::collections::HashMap;

use candle_core::Tensor;
use rayon::prelude::*;

use super::model::{AeConfig, Family};
use super::NoveltyError;

struct Conv {
    c_in: usize,
    c_out: usize,
    /// (c_out, c_in·9) row-major.
    w: Vec<f32>,
    b: Vec<f32>,
}

struct ConvT {
    c_in: usize,
    c_out: usize,
    /// (c_in, c_out·9) row-major, as candle stores (c_in, c_out, 3, 3).
    w: Vec<f32>,
    b: Vec<f32>,
}

struct Dense {
    n_in: usize,
    n_out: usize,
    /// (n_out, n_in) row-major.
    w: Vec<f32>,
    b: Vec<f32>,
}

/// The autoencoder's weights laid out for the fast path.
pub struct FastAe {
    pub config: AeConfig,
    enc: Vec<Conv>,
    dense: Option<(Dense, Dense)>,
    dec: Vec<ConvT>,
    out: Conv,
}

/// Buffers one thread reuses between frames.
#[derive(Default)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
    cols: Vec<f32>,
}

fn take(t: &HashMap<String, Tensor>, name: &str) -> Result<Vec<f32>, NoveltyError> {
    t.get(name)
        .ok_or_else(|| NoveltyError::Candle(format!("missing weight {name}")))?
        .flatten_all()
        .and_then(|x| x.to_vec1::<f32>())
        .map_err(|e| NoveltyError::Candle(e.to_string()))
}

impl FastAe {
    pub fn new(config: &AeConfig, tensors: &HashMap<String, Tensor>) -> Result<Self, NoveltyError> {
        let mut enc = Vec::new();
        for (i, (c_in, c_out)) in config.encoder_channels().into_iter().enumerate() {
            enc.push(Conv { c_in, c_out, w: take(tensors, &format!("enc.{i}.weight"))?, b: take(tensors, &format!("enc.{i}.bias"))? });
        }
        let dense = match config.family {
            Family::Dense => {
                let (c, h, w) = config.bottleneck();
                let flat = c * h * w;
                Some((
                    Dense { n_in: flat, n_out: config.latent, w: take(tensors, "latent.weight")?, b: take(tensors, "latent.bias")? },
                    Dense { n_in: config.latent, n_out: flat, w: take(tensors, "expand.weight")?, b: take(tensors, "expand.bias")? },
                ))
            }
            Family::Conv => None,
        };
        let mut dec = Vec::new();
        for (i, (c_in, c_out)) in config.decoder_channels().into_iter().enumerate() {
            dec.push(ConvT { c_in, c_out, w: take(tensors, &format!("dec.{i}.weight"))?, b: take(tensors, &format!("dec.{i}.bias"))? });
        }
        let out = Conv { c_in: config.filters[0], c_out: 3, w: take(tensors, "out.weight")?, b: take(tensors, "out.bias")? };
        for c in enc.iter().chain(std::iter::once(&out)) {
            if c.w.len() != c.c_out * c.c_in * 9 || c.b.len() != c.c_out {
                return Err(NoveltyError::Candle("convolution weights of the wrong size".into()));
            }
        }
        for c in &dec {
            if c.w.len() != c.c_out * c.c_in * 9 || c.b.len() != c.c_out {
                return Err(NoveltyError::Candle("transposed-convolution weights of the wrong size".into()));
            }
        }
        Ok(FastAe { config: config.clone(), enc, dense, dec, out })
    }

    /// Reconstruction of one planar RGB image in [0, 1] (3 × height × width).
    pub fn forward(&self, x: &[f32], s: &mut Scratch) -> Vec<f32> {
        let (mut h, mut w) = (self.config.height, self.config.width);
        assert_eq!(x.len(), 3 * h * w, "input size");
        s.a.clear();
        s.a.extend_from_slice(x);
        for conv in &self.enc {
            conv_s2(conv, &s.a, h, w, &mut s.b, &mut s.cols);
            std::mem::swap(&mut s.a, &mut s.b);
            h /= 2;
            w /= 2;
        }
        if let Some((down, up)) = &self.dense {
            let mut z = vec![0.0f32; down.n_out];
            dense(down, &s.a, &mut z, false);
            s.b.resize(up.n_out, 0.0);
            dense(up, &z, &mut s.b, true);
            std::mem::swap(&mut s.a, &mut s.b);
        }
        for conv in &self.dec {
            convt_s2(conv, &s.a, h, w, &mut s.b, &mut s.cols);
            std::mem::swap(&mut s.a, &mut s.b);
            h *= 2;
            w *= 2;
        }
        let mut out = vec![0.0f32; 3 * h * w];
        conv3x3_direct(&self.out, &s.a, h, w, &mut out);
        for v in &mut out {
            *v = 1.0 / (1.0 + (-*v).exp());
        }
        out
    }

    /// Reconstructions of many images, in order, frames in parallel.
    pub fn forward_batch(&self, xs: &[&[f32]]) -> Vec<Vec<f32>> {
        xs.par_iter().map_init(Scratch::default, |s, x| self.forward(x, s)).collect()
    }
}

/// dst (m × n, row-major) = lhs (m × k, strides) · rhs (k × n, row-major), single-threaded.
#[allow(clippy::too_many_arguments)]
fn matmul(m: usize, n: usize, k: usize, dst: &mut [f32], lhs: &[f32], lhs_cs: isize, lhs_rs: isize, rhs: &[f32]) {
    debug_assert!(dst.len() >= m * n && rhs.len() >= k * n);
    // SAFETY: the slices hold m×n, k×n and (by the strides the callers pass) m×k elements.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            n as isize,
            false,
            lhs.as_ptr(),
            lhs_cs,
            lhs_rs,
            rhs.as_ptr(),
            1,
            n as isize,
            0.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// 3×3 convolution, stride 2, padding 1, then bias and ReLU: (c_in, h, w) → (c_out, h/2, w/2).
fn conv_s2(c: &Conv, x: &[f32], h: usize, w: usize, out: &mut Vec<f32>, cols: &mut Vec<f32>) {
    let (ho, wo) = (h / 2, w / 2);
    let n = ho * wo;
    let k = c.c_in * 9;
    cols.clear();
    cols.resize(k * n, 0.0);
    for ci in 0..c.c_in {
        let plane = &x[ci * h * w..(ci + 1) * h * w];
        for kh in 0..3 {
            for kw in 0..3 {
                let row = &mut cols[((ci * 9) + kh * 3 + kw) * n..][..n];
                for oy in 0..ho {
                    let iy = (2 * oy + kh) as isize - 1;
                    if iy < 0 || iy >= h as isize {
                        continue;
                    }
                    let src = &plane[iy as usize * w..(iy as usize + 1) * w];
                    let dst = &mut row[oy * wo..(oy + 1) * wo];
                    for (ox, d) in dst.iter_mut().enumerate() {
                        let ix = (2 * ox + kw) as isize - 1;
                        if ix >= 0 && (ix as usize) < w {
                            *d = src[ix as usize];
                        }
                    }
                }
            }
        }
    }
    out.clear();
    out.resize(c.c_out * n, 0.0);
    matmul(c.c_out, n, k, out, &c.w, 1, k as isize, cols);
    bias_relu(out, &c.b, n);
}

/// 3×3 transposed convolution, stride 2, padding 1, output padding 1, then bias and ReLU:
/// (c_in, h, w) → (c_out, 2h, 2w).
fn convt_s2(c: &ConvT, x: &[f32], h: usize, w: usize, out: &mut Vec<f32>, cols: &mut Vec<f32>) {
    let n = h * w;
    let r = c.c_out * 9;
    cols.clear();
    cols.resize(r * n, 0.0);
    // cols (r × n) = wᵀ (r × c_in) · x (c_in × n); w is (c_in × r) row-major.
    matmul(r, n, c.c_in, cols, &c.w, r as isize, 1, x);
    let (ho, wo) = (2 * h, 2 * w);
    out.clear();
    out.resize(c.c_out * ho * wo, 0.0);
    for co in 0..c.c_out {
        let dst = &mut out[co * ho * wo..(co + 1) * ho * wo];
        for kh in 0..3 {
            for kw in 0..3 {
                let src = &cols[(co * 9 + kh * 3 + kw) * n..][..n];
                for iy in 0..h {
                    let oy = 2 * iy + kh;
                    if oy == 0 || oy > ho {
                        continue;
                    }
                    let drow = &mut dst[(oy - 1) * wo..oy * wo];
                    let srow = &src[iy * w..(iy + 1) * w];
                    for (ix, &v) in srow.iter().enumerate() {
                        let ox = 2 * ix + kw;
                        if ox >= 1 && ox <= wo {
                            drow[ox - 1] += v;
                        }
                    }
                }
            }
        }
    }
    bias_relu(out, &c.b, ho * wo);
}

fn bias_relu(x: &mut [f32], b: &[f32], plane: usize) {
    for (ch, chunk) in x.chunks_exact_mut(plane).enumerate() {
        let bias = b[ch];
        for v in chunk {
            *v = (*v + bias).max(0.0);
        }
    }
}

/// y = W x + b (optionally ReLU), W (n_out × n_in) row-major.
fn dense(d: &Dense, x: &[f32], y: &mut [f32], relu: bool) {
    for (o, out) in y.iter_mut().enumerate().take(d.n_out) {
        let v = dot(&d.w[o * d.n_in..(o + 1) * d.n_in], x) + d.b[o];
        *out = if relu { v.max(0.0) } else { v };
    }
}

/// Dot product with eight independent accumulators, so that the compiler vectorises it.
#[inline]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// 3×3 convolution, stride 1, padding 1, with bias (no activation), computed tap by tap: for
/// few output channels this beats im2col, whose column buffer would not fit in cache.
fn conv3x3_direct(c: &Conv, x: &[f32], h: usize, w: usize, out: &mut [f32]) {
    let plane = h * w;
    for co in 0..c.c_out {
        let dst = &mut out[co * plane..(co + 1) * plane];
        dst.iter_mut().for_each(|v| *v = c.b[co]);
        for ci in 0..c.c_in {
            let src = &x[ci * plane..(ci + 1) * plane];
            for kh in 0..3 {
                for kw in 0..3 {
                    let wt = c.w[((co * c.c_in + ci) * 3 + kh) * 3 + kw];
                    for y in 0..h {
                        let iy = y as isize + kh as isize - 1;
                        if iy < 0 || iy >= h as isize {
                            continue;
                        }
                        let srow = &src[iy as usize * w..(iy as usize + 1) * w];
                        let drow = &mut dst[y * w..(y + 1) * w];
                        // Shifted slices, zipped: bounds-check free and vectorised.
                        let (d, s) = match kw {
                            0 => (&mut drow[1..], &srow[..w - 1]),
                            1 => (&mut drow[..], &srow[..]),
                            _ => (&mut drow[..w - 1], &srow[1..]),
                        };
                        for (o, &v) in d.iter_mut().zip(s) {
                            *o += wt * v;
                        }
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::novelty::model::Autoencoder;
    use candle_core::{DType, Device};
    use candle_nn::{VarBuilder, VarMap};

    fn check(cfg: AeConfig) {
        let dev = Device::Cpu;
        let vm = VarMap::new();
        let ae = Autoencoder::new(cfg.clone(), VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        let tensors: HashMap<String, Tensor> = vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
        let fast = FastAe::new(&cfg, &tensors).unwrap();
        let x = Tensor::rand(0f32, 1f32, (2, 3, cfg.height, cfg.width), &dev).unwrap();
        let want = ae.forward(&x).unwrap().flatten_from(1).unwrap().to_vec2::<f32>().unwrap();
        let xs = x.flatten_from(1).unwrap().to_vec2::<f32>().unwrap();
        let refs: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
        let got = fast.forward_batch(&refs);
        for (g, w) in got.iter().zip(&want) {
            let max = g.iter().zip(w).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(max < 2e-5, "{}: max difference {max}", cfg.describe());
        }
    }

    #[test]
    fn fast_path_matches_candle_for_the_dense_autoencoder() {
        check(AeConfig { width: 64, height: 96, ..AeConfig::dae_model2() });
    }

    #[test]
    fn fast_path_matches_candle_for_the_convolutional_autoencoder() {
        check(AeConfig { width: 48, height: 32, ..AeConfig::cae_model1() });
    }
}

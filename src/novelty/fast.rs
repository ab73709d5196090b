//! A fast CPU forward pass for the autoencoders, giving the same outputs as the candle model
//! (a test checks it): stride-2 convolutions as im2col + gemm, transposed convolutions as gemm +
//! col2im (candle's CPU backend runs them as a direct loop, two thirds of its forward time),
//! the final 3-channel convolution directly, bias and ReLU fused into each layer's output pass,
//! and scratch buffers reused between frames. One frame runs on one thread; frames run in
//! parallel (rayon) in [`FastAe::forward_batch`].

use std::collections::HashMap;

use candle_core::Tensor;
use rayon::prelude::*;

use super::config::{AeConfig, Family};
pub use super::gemm::channel_stats;
use super::gemm::matmul;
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

/// Buffers one thread reuses between frames. They only grow: a layer writes every element of
/// the part it uses, so nothing is cleared between layers or frames.
#[derive(Default)]
pub struct Scratch {
    a: Vec<f32>,
    b: Vec<f32>,
    cols: Vec<f32>,
    zeros: Vec<f32>,
}

thread_local! {
    static SCRATCH: std::cell::RefCell<Scratch> = std::cell::RefCell::new(Scratch::default());
}

/// Runs `f` with this thread's scratch buffers (kept for the thread's life, so that a batch
/// does not allocate and clear megabytes of buffers again).
fn with_scratch<R>(f: impl FnOnce(&mut Scratch) -> R) -> R {
    SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut s) => f(&mut s),
        // Re-entered on this thread (a nested rayon job): use fresh buffers.
        Err(_) => f(&mut Scratch::default()),
    })
}

/// Bytes of tap columns a transposed convolution computes at a time (kept within L2).
const STRIP_BYTES: usize = 512 * 1024;

/// The first `n` elements of `v`, growing it when needed (contents unspecified).
fn grow(v: &mut Vec<f32>, n: usize) -> &mut [f32] {
    if v.len() < n {
        v.resize(n, 0.0);
    }
    &mut v[..n]
}

fn take(t: &HashMap<String, Tensor>, name: &str) -> Result<Vec<f32>, NoveltyError> {
    t.get(name)
        .ok_or_else(|| NoveltyError::Weights(format!("missing weight {name}")))?
        .flatten_all()
        .and_then(|x| x.to_vec1::<f32>())
        .map_err(NoveltyError::Candle)
}

/// Runs `$body` compiled for AVX2+FMA when the CPU has them (detected once per call, cheap),
/// else for the baseline target. The body's helpers are `#[inline(always)]`, so they are
/// compiled with the same features.
macro_rules! dispatch {
    ($name:ident, $self:ident, ($($arg:ident: $ty:ty),*) -> $ret:ty, $body:block) => {
        dispatch!($name, $self: FastAe, ($($arg: $ty),*) -> $ret, $body)
    };
    ($name:ident, $self:ident: $sty:ty, ($($arg:ident: $ty:ty),*) -> $ret:ty, $body:block) => {{
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2,fma")]
        unsafe fn $name($self: &$sty, $($arg: $ty),*) -> $ret $body
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has the features the function was compiled for.
            return unsafe { $name($self, $($arg),*) };
        }
        $body
    }};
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
                return Err(NoveltyError::Weights("convolution weights of the wrong size".into()));
            }
        }
        for c in &dec {
            if c.w.len() != c.c_out * c.c_in * 9 || c.b.len() != c.c_out {
                return Err(NoveltyError::Weights("transposed-convolution weights of the wrong size".into()));
            }
        }
        Ok(FastAe { config: config.clone(), enc, dense, dec, out })
    }

    /// Reconstruction of one planar RGB image in [0, 1] (3 × height × width).
    pub fn forward(&self, x: &[f32], s: &mut Scratch) -> Vec<f32> {
        if let Some(inp) = &self.config.inpaint {
            return self.inpaint_batch(inp, &[x]).remove(0);
        }
        let stats = self.stats(x);
        let mut code = self.encode(x, stats.as_ref(), s);
        if let Some((down, up)) = &self.dense {
            let z = dense_batch(down, &[code.as_slice()], false);
            code = dense_batch(up, &[z[0].as_slice()], true).pop().expect("one code");
        }
        self.decode(&code, stats.as_ref(), s)
    }

    /// Per-channel (mean, standard deviation) of a planar image when the model standardises its
    /// input ([`AeConfig::normalise`], the same statistics as the candle model's).
    fn stats(&self, x: &[f32]) -> Option<[(f32, f32); 3]> {
        self.config.normalise.then(|| channel_stats(x))
    }

    /// Reconstructions of many images, in order: encoders and decoders frame by frame in
    /// parallel, the dense bottleneck as one matrix product for the whole batch (per frame it
    /// would stream its weights from memory once per frame).
    pub fn forward_batch(&self, xs: &[&[f32]]) -> Vec<Vec<f32>> {
        if let Some(inp) = &self.config.inpaint {
            return self.inpaint_batch(inp, xs);
        }
        let stats: Vec<Option<[(f32, f32); 3]>> = xs.par_iter().map(|x| self.stats(x)).collect();
        let mut codes: Vec<Vec<f32>> = xs.par_iter().zip(&stats).map(|(x, st)| with_scratch(|s| self.encode(x, st.as_ref(), s))).collect();
        if let Some((down, up)) = &self.dense {
            let refs: Vec<&[f32]> = codes.iter().map(|c| c.as_slice()).collect();
            let z = dense_batch(down, &refs, false);
            let zr: Vec<&[f32]> = z.iter().map(|c| c.as_slice()).collect();
            codes = dense_batch(up, &zr, true);
        }
        codes.par_iter().zip(&stats).map(|(z, st)| with_scratch(|s| self.decode(z, st.as_ref(), s))).collect()
    }

    /// Model pixels of the picture reflected beyond each edge before the autoencoder redraws it
    /// for scoring ([`FastAe::reconstruct_batch`]): half the input's divisor (2^layers), the
    /// least that keeps the padded size divisible by it. 0 for a dense bottleneck (fixed size)
    /// and for inpainting (its blocks are laid out on the model's size).
    pub fn border(&self) -> usize {
        match (self.config.family, self.config.inpaint) {
            (Family::Conv, None) => (1usize << self.enc.len()) / 2,
            _ => 0,
        }
    }

    /// The reconstructions a review scores: each image reflected by [`FastAe::border`] pixels
    /// beyond its edges, redrawn at the padded size, and cut back to the model's size, so that
    /// the picture's edge is redrawn from picture on both sides as the middle is. Through zero
    /// padding alone the outermost rows and columns came back worse than the middle (about
    /// twice the difference on a fouled pipe), and objects were found along the picture's edge
    /// where there were none. The standardisation is the picture's own, not the padded one's.
    /// Training and its validation redraw at the model's size ([`FastAe::forward_batch`]), as
    /// the candle graph the weights are trained through does.
    pub fn reconstruct_batch(&self, xs: &[&[f32]]) -> Vec<Vec<f32>> {
        let p = self.border();
        if p == 0 {
            return self.forward_batch(xs);
        }
        let (h, w) = (self.config.height, self.config.width);
        let padded = (h + 2 * p, w + 2 * p);
        xs.par_iter()
            .map(|x| {
                let stats = self.stats(x);
                let big = reflect_pad(x, h, w, p);
                let y = with_scratch(|s| {
                    let code = self.encode_sized(&big, padded, stats.as_ref(), s);
                    self.decode_sized(&code, padded, stats.as_ref(), s)
                });
                crop_border(&y, h, w, p)
            })
            .collect()
    }

    /// Reconstructions by inpainting ([`super::inpaint`]): per frame one pass per part of the
    /// blocks, that part hidden, each pixel from the pass that hid it.
    fn inpaint_batch(&self, inp: &super::config::Inpaint, xs: &[&[f32]]) -> Vec<Vec<f32>> {
        use super::inpaint::{compose, fill_of, hide, parts_of, SCORING_SEED};
        let parts = parts_of(inp, self.config.height, self.config.width, SCORING_SEED);
        xs.par_iter()
            .map(|x| {
                let stats = self.stats(x);
                let fill = fill_of(&stats.unwrap_or_else(|| channel_stats(x)));
                let passes: Vec<Vec<f32>> = (0..inp.parts as u8)
                    .map(|p| {
                        let hidden = hide(x, &parts, p, fill);
                        with_scratch(|s| {
                            let code = self.encode(&hidden, stats.as_ref(), s);
                            self.decode(&code, stats.as_ref(), s)
                        })
                    })
                    .collect();
                compose(&passes, &parts)
            })
            .collect()
    }

    /// The maps of each of the encoder's stride-2 levels for one image, as (channels, height,
    /// width, planar values): local descriptors of the footage as the model sees it (a
    /// development probe's memory bank, `examples/bank_probe`).
    pub fn encoder_levels(&self, x: &[f32]) -> Vec<(usize, usize, usize, Vec<f32>)> {
        let (mut h, mut w) = (self.config.height, self.config.width);
        assert_eq!(x.len(), 3 * h * w, "input size");
        let mut a = x.to_vec();
        if let Some(st) = self.stats(x) {
            for (p, &(mean, sd)) in a.chunks_exact_mut(h * w).zip(&st) {
                p.iter_mut().for_each(|v| *v = (*v - mean) / sd);
            }
        }
        let mut levels: Vec<(usize, usize, usize, Vec<f32>)> = Vec::new();
        let mut cols = Vec::new();
        for conv in &self.enc {
            // Each level's input is the level before (the image, for the first).
            let input = levels.last().map_or(a.as_slice(), |l| l.3.as_slice());
            let mut b = vec![0.0f32; conv.c_out * (h / 2) * (w / 2)];
            conv_s2(conv, input, h, w, &mut b, &mut cols);
            h /= 2;
            w /= 2;
            levels.push((conv.c_out, h, w, b));
        }
        levels
    }

    /// The encoder's output (the last stride-2 convolution's map, planar).
    fn encode(&self, x: &[f32], stats: Option<&[(f32, f32); 3]>, s: &mut Scratch) -> Vec<f32> {
        self.encode_sized(x, (self.config.height, self.config.width), stats, s)
    }

    fn encode_sized(&self, x: &[f32], size: (usize, usize), stats: Option<&[(f32, f32); 3]>, s: &mut Scratch) -> Vec<f32> {
        let this = self;
        dispatch!(encode_avx2, this, (x: &[f32], size: (usize, usize), stats: Option<&[(f32, f32); 3]>, s: &mut Scratch) -> Vec<f32>, {
            let (mut h, mut w) = size;
            assert_eq!(x.len(), 3 * h * w, "input size");
            let mut len = x.len();
            let a = grow(&mut s.a, len);
            a.copy_from_slice(x);
            if let Some(st) = stats {
                for (p, &(mean, sd)) in a.chunks_exact_mut(h * w).zip(st) {
                    p.iter_mut().for_each(|v| *v = (*v - mean) / sd);
                }
            }
            for conv in &this.enc {
                let n_out = conv.c_out * (h / 2) * (w / 2);
                conv_s2(conv, &s.a[..len], h, w, grow(&mut s.b, n_out), &mut s.cols);
                std::mem::swap(&mut s.a, &mut s.b);
                len = n_out;
                h /= 2;
                w /= 2;
            }
            s.a[..len].to_vec()
        })
    }

    /// The decoder from a bottleneck map to the reconstruction (sigmoid output, or the linear
    /// output mapped back with the input's statistics when the model standardises).
    fn decode(&self, z: &[f32], stats: Option<&[(f32, f32); 3]>, s: &mut Scratch) -> Vec<f32> {
        self.decode_sized(z, (self.config.height, self.config.width), stats, s)
    }

    fn decode_sized(&self, z: &[f32], size: (usize, usize), stats: Option<&[(f32, f32); 3]>, s: &mut Scratch) -> Vec<f32> {
        let this = self;
        dispatch!(decode_avx2, this, (z: &[f32], size: (usize, usize), stats: Option<&[(f32, f32); 3]>, s: &mut Scratch) -> Vec<f32>, {
            let (mut c, mut h, mut w) = this.config.bottleneck_at(size.0, size.1);
            let mut len = z.len();
            debug_assert_eq!(len, c * h * w);
            grow(&mut s.a, len).copy_from_slice(z);
            for conv in &this.dec {
                let n_out = conv.c_out * 4 * h * w;
                convt_s2(conv, &s.a[..len], h, w, grow(&mut s.b, n_out), &mut s.cols, &mut s.zeros);
                std::mem::swap(&mut s.a, &mut s.b);
                len = n_out;
                c = conv.c_out;
                h *= 2;
                w *= 2;
            }
            debug_assert_eq!(c, this.out.c_in);
            let mut out = vec![0.0f32; 3 * h * w];
            conv3x3_out(&this.out, &s.a[..len], h, w, &mut out, &mut s.cols, stats);
            out
        })
    }
}

/// The picture coordinate (0..`n`) that position `i` of an axis padded by `p` on each side
/// shows: reflected about the edge pixel, which is not repeated (numpy's and PyTorch's
/// "reflect"; `p` < `n`).
pub fn reflected(i: usize, n: usize, p: usize) -> usize {
    let (k, last) = (i as isize - p as isize, n as isize - 1);
    (if k < 0 {
        -k
    } else if k > last {
        2 * last - k
    } else {
        k
    }) as usize
}

/// A planar 3-channel `h`×`w` image with `p` pixels reflected beyond each edge ([`reflected`]):
/// (h + 2p) × (w + 2p).
pub fn reflect_pad(x: &[f32], h: usize, w: usize, p: usize) -> Vec<f32> {
    assert!(p < h && p < w, "a reflection of {p} pixels needs a picture larger than that ({w}x{h})");
    let (ph, pw) = (h + 2 * p, w + 2 * p);
    let cols: Vec<usize> = (0..pw).map(|i| reflected(i, w, p)).collect();
    let mut out = Vec::with_capacity(3 * ph * pw);
    for plane in x.chunks_exact(h * w).take(3) {
        for y in 0..ph {
            let row = &plane[reflected(y, h, p) * w..][..w];
            out.extend(cols.iter().map(|&c| row[c]));
        }
    }
    out
}

/// The inverse of [`reflect_pad`]'s growth: the middle `h`×`w` of a planar 3-channel image
/// padded by `p` on each side.
pub fn crop_border(y: &[f32], h: usize, w: usize, p: usize) -> Vec<f32> {
    let (ph, pw) = (h + 2 * p, w + 2 * p);
    let mut out = Vec::with_capacity(3 * h * w);
    for plane in y.chunks_exact(ph * pw).take(3) {
        for row in plane.chunks_exact(pw).skip(p).take(h) {
            out.extend_from_slice(&row[p..p + w]);
        }
    }
    out
}

/// The critic's weights laid out for the fast path ([`super::learned_difference::Critic`]: a 3×3 layer at
/// full resolution, stride-2 levels down, transposed convolutions up with each level added
/// back, a 3×3 layer to one logit), giving the candle critic's probabilities (a test checks it).
pub struct FastCritic {
    first: Conv,
    down: Vec<Conv>,
    up: Vec<ConvT>,
    out: Conv,
}

impl FastCritic {
    /// From a model file's tensors, named `{prefix}.first.weight` and so on.
    pub fn new(filters: &[usize], tensors: &HashMap<String, Tensor>, prefix: &str) -> Result<Self, NoveltyError> {
        if filters.is_empty() {
            return Err(NoveltyError::Weights("a critic needs at least one layer".into()));
        }
        let named = |layer: &str, part: &str| take(tensors, &format!("{prefix}.{layer}.{part}"));
        let conv = |layer: &str, c_in: usize, c_out: usize| -> Result<Conv, NoveltyError> {
            let c = Conv { c_in, c_out, w: named(layer, "weight")?, b: named(layer, "bias")? };
            if c.w.len() != c_out * c_in * 9 || c.b.len() != c_out {
                return Err(NoveltyError::Weights(format!("critic layer {layer}: weights of the wrong size")));
            }
            Ok(c)
        };
        let first = conv("first", super::config::CRITIC_INPUT, filters[0])?;
        let out = conv("out", filters[0], 1)?;
        let mut down = Vec::new();
        let mut up = Vec::new();
        for i in 1..filters.len() {
            down.push(conv(&format!("down.{}", i - 1), filters[i - 1], filters[i])?);
            let layer = format!("up.{}", i - 1);
            let t = ConvT { c_in: filters[i], c_out: filters[i - 1], w: named(&layer, "weight")?, b: named(&layer, "bias")? };
            if t.w.len() != t.c_in * t.c_out * 9 || t.b.len() != t.c_out {
                return Err(NoveltyError::Weights(format!("critic layer {layer}: weights of the wrong size")));
            }
            up.push(t);
        }
        Ok(FastCritic { first, down, up, out })
    }

    /// Each pixel's anomaly probability (0–1) for many images from their critic inputs
    /// ([`super::learned_difference::critic_planes`], `width`×`height`), images in parallel.
    pub fn probabilities_batch(&self, inputs: &[Vec<f32>], width: usize, height: usize) -> Vec<Vec<f32>> {
        inputs.par_iter().map(|x| with_scratch(|s| self.probabilities(x, width, height, s))).collect()
    }

    /// The same for one image.
    pub fn probabilities(&self, input: &[f32], width: usize, height: usize, s: &mut Scratch) -> Vec<f32> {
        let this = self;
        dispatch!(critic_avx2, this: FastCritic, (input: &[f32], width: usize, height: usize, s: &mut Scratch) -> Vec<f32>, {
            let (mut h, mut w) = (height, width);
            assert_eq!(input.len(), super::config::CRITIC_INPUT * h * w, "critic input size");
            assert!(this.down.is_empty() || (h % (1 << this.down.len()) == 0 && w % (1 << this.down.len()) == 0), "the critic's levels halve the picture");
            let mut first = vec![0.0f32; this.first.c_out * h * w];
            conv_s1(&this.first, input, h, w, &mut first, &mut s.cols, &mut s.a, true);
            let mut levels = vec![first];
            for d in &this.down {
                let mut next = vec![0.0f32; d.c_out * (h / 2) * (w / 2)];
                conv_s2(d, levels.last().expect("a level"), h, w, &mut next, &mut s.cols);
                levels.push(next);
                h /= 2;
                w /= 2;
            }
            let mut cur = levels.pop().expect("a level");
            for (i, u) in this.up.iter().enumerate().rev() {
                let mut next = vec![0.0f32; u.c_out * 4 * h * w];
                convt_s2(u, &cur, h, w, &mut next, &mut s.cols, &mut s.zeros);
                for (v, &skip) in next.iter_mut().zip(&levels[i]) {
                    *v += skip;
                }
                cur = next;
                h *= 2;
                w *= 2;
            }
            let mut logits = vec![0.0f32; h * w];
            conv_s1(&this.out, &cur, h, w, &mut logits, &mut s.cols, &mut s.a, false);
            logits.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp()));
            logits
        })
    }
}

/// 3×3 convolution, stride 1, padding 1, then bias (and ReLU when `relu`): (c_in, h, w) →
/// (c_out, h, w), as im2col and gemm over strips of rows (the columns of a whole 224×224 frame
/// of 9 channels would be 16 MB).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn conv_s1(c: &Conv, x: &[f32], h: usize, w: usize, out: &mut [f32], cols: &mut Vec<f32>, tmp: &mut Vec<f32>, relu: bool) {
    let k = c.c_in * 9;
    let rows = (STRIP_BYTES / (4 * k * w)).clamp(1, h);
    let cols = grow(cols, k * rows * w);
    let tmp = grow(tmp, c.c_out * rows * w);
    let plane = h * w;
    let mut r0 = 0;
    while r0 < h {
        let r1 = (r0 + rows).min(h);
        let n = (r1 - r0) * w;
        for ci in 0..c.c_in {
            let src_plane = &x[ci * plane..(ci + 1) * plane];
            for kh in 0..3 {
                for kw in 0..3 {
                    let row = &mut cols[(ci * 9 + kh * 3 + kw) * n..][..n];
                    for (oy, dst) in row.chunks_exact_mut(w).enumerate() {
                        let iy = (r0 + oy + kh) as isize - 1;
                        if iy < 0 || iy >= h as isize {
                            dst.fill(0.0);
                            continue;
                        }
                        let src = &src_plane[iy as usize * w..][..w];
                        match kw {
                            0 => {
                                dst[0] = 0.0;
                                dst[1..].copy_from_slice(&src[..w - 1]);
                            }
                            1 => dst.copy_from_slice(src),
                            _ => {
                                dst[..w - 1].copy_from_slice(&src[1..]);
                                dst[w - 1] = 0.0;
                            }
                        }
                    }
                }
            }
        }
        matmul(c.c_out, n, k, tmp, &c.w, 1, k as isize, cols, 1, n as isize);
        for co in 0..c.c_out {
            let bias = c.b[co];
            let dst = &mut out[co * plane + r0 * w..][..n];
            for (d, &v) in dst.iter_mut().zip(&tmp[co * n..][..n]) {
                *d = if relu { (v + bias).max(0.0) } else { v + bias };
            }
        }
        r0 = r1;
    }
}

/// 3×3 convolution, stride 2, padding 1, then bias and ReLU: (c_in, h, w) → (c_out, h/2, w/2),
/// as im2col (every column element written: no clearing) and one gemm.
#[inline(always)]
fn conv_s2(c: &Conv, x: &[f32], h: usize, w: usize, out: &mut [f32], cols: &mut Vec<f32>) {
    debug_assert!(h.is_multiple_of(2) && w.is_multiple_of(2));
    let (ho, wo) = (h / 2, w / 2);
    let n = ho * wo;
    let k = c.c_in * 9;
    let cols = grow(cols, k * n);
    for ci in 0..c.c_in {
        let plane = &x[ci * h * w..(ci + 1) * h * w];
        for kh in 0..3 {
            for kw in 0..3 {
                let row = &mut cols[((ci * 9) + kh * 3 + kw) * n..][..n];
                for (oy, dst) in row.chunks_exact_mut(wo).enumerate() {
                    let iy = (2 * oy + kh) as isize - 1;
                    if iy < 0 || iy >= h as isize {
                        dst.fill(0.0);
                        continue;
                    }
                    let src = &plane[iy as usize * w..(iy as usize + 1) * w];
                    // Input column 2·ox + kw − 1, read from the pairs (2·ox, 2·ox + 1).
                    match kw {
                        0 => {
                            dst[0] = 0.0;
                            for (d, p) in dst[1..].iter_mut().zip(src.chunks_exact(2)) {
                                *d = p[1];
                            }
                        }
                        1 => {
                            for (d, p) in dst.iter_mut().zip(src.chunks_exact(2)) {
                                *d = p[0];
                            }
                        }
                        _ => {
                            for (d, p) in dst.iter_mut().zip(src.chunks_exact(2)) {
                                *d = p[1];
                            }
                        }
                    }
                }
            }
        }
    }
    matmul(c.c_out, n, k, out, &c.w, 1, k as isize, cols, 1, n as isize);
    bias_relu(out, &c.b, n);
}

/// 3×3 transposed convolution, stride 2, padding 1, output padding 1, then bias and ReLU:
/// (c_in, h, w) → (c_out, 2h, 2w). One gemm gives each tap's contribution at input resolution;
/// output pixel (2m + py, 2n + px) sums the taps of its phase (sub-pixel decomposition), so
/// the taps are added as contiguous rows instead of scattered into the output.
#[inline(always)]
fn convt_s2(c: &ConvT, x: &[f32], h: usize, w: usize, out: &mut [f32], cols: &mut Vec<f32>, zeros: &mut Vec<f32>) {
    let n = h * w;
    let r = c.c_out * 9;
    // Input rows per strip: output rows 2m and 2m + 1 need tap rows m and m + 1.
    let rows = (STRIP_BYTES / (4 * r * w)).saturating_sub(1).clamp(1, h);
    let cols = grow(cols, r * (rows + 1) * w);
    if zeros.len() < w {
        zeros.resize(w, 0.0);
    }
    let zeros = &zeros[..w];
    let wo = 2 * w;
    let mut m0 = 0;
    while m0 < h {
        let m1 = (m0 + rows).min(h);
        let sn = ((m1 + 1).min(h) - m0) * w;
        // cols (r × sn) = wᵀ (r × c_in) · x[:, rows m0..] (c_in × sn); w is (c_in × r) row-major.
        matmul(r, sn, c.c_in, cols, &c.w, r as isize, 1, &x[m0 * w..], 1, n as isize);
        let cols = &*cols;
        for co in 0..c.c_out {
            let bias = c.b[co];
            let tap = |kh: usize, kw: usize, m: usize| {
                if m >= h {
                    zeros
                } else {
                    &cols[(co * 9 + kh * 3 + kw) * sn + (m - m0) * w..][..w]
                }
            };
            let dst = &mut out[co * 4 * n..][..4 * n];
            for m in m0..m1 {
                let (even, odd) = dst[2 * m * wo..(2 * m + 2) * wo].split_at_mut(wo);
                // Output row 2m: tap row 1 at input row m; odd columns add tap column 0 at n + 1
                // (none for the last column).
                let (t11, t12, t10) = (tap(1, 1, m), tap(1, 2, m), tap(1, 0, m));
                let (head, last) = even.split_at_mut(wo - 2);
                for (((pair, &a), &b), &c1) in head.chunks_exact_mut(2).zip(t11).zip(t12).zip(&t10[1..]) {
                    pair[0] = (a + bias).max(0.0);
                    pair[1] = (b + c1 + bias).max(0.0);
                }
                last[0] = (t11[w - 1] + bias).max(0.0);
                last[1] = (t12[w - 1] + bias).max(0.0);
                // Output row 2m + 1: tap row 2 at input row m, tap row 0 at m + 1.
                let (t21, t22, t20) = (tap(2, 1, m), tap(2, 2, m), tap(2, 0, m));
                let (t01, t02, t00) = (tap(0, 1, m + 1), tap(0, 2, m + 1), tap(0, 0, m + 1));
                let (head, last) = odd.split_at_mut(wo - 2);
                for ((((((pair, &a), &b), &c1), &d), &e), &f) in
                    head.chunks_exact_mut(2).zip(t21).zip(t01).zip(t22).zip(&t20[1..]).zip(t02).zip(&t00[1..])
                {
                    pair[0] = (a + b + bias).max(0.0);
                    pair[1] = (c1 + d + e + f + bias).max(0.0);
                }
                last[0] = (t21[w - 1] + t01[w - 1] + bias).max(0.0);
                last[1] = (t22[w - 1] + t02[w - 1] + bias).max(0.0);
            }
        }
        m0 = m1;
    }
}

#[inline(always)]
fn bias_relu(x: &mut [f32], b: &[f32], plane: usize) {
    for (ch, chunk) in x.chunks_exact_mut(plane).enumerate() {
        let bias = b[ch];
        for v in chunk {
            *v = (*v + bias).max(0.0);
        }
    }
}

/// y = W x + b (optionally ReLU) for every x of a batch, as one gemm: Y (batch × n_out) =
/// X (batch × n_in) · Wᵀ, W (n_out × n_in) row-major.
fn dense_batch(d: &Dense, xs: &[&[f32]], relu: bool) -> Vec<Vec<f32>> {
    let bsz = xs.len();
    let mut x = Vec::with_capacity(bsz * d.n_in);
    for v in xs {
        assert_eq!(v.len(), d.n_in, "dense input size");
        x.extend_from_slice(v);
    }
    let mut y = vec![0.0f32; bsz * d.n_out];
    matmul(bsz, d.n_out, d.n_in, &mut y, &x, 1, d.n_in as isize, &d.w, d.n_in as isize, 1);
    y.chunks_exact(d.n_out).map(|row| row.iter().zip(&d.b).map(|(&v, &b)| if relu { (v + b).max(0.0) } else { v + b }).collect()).collect()
}

/// The output layer: 3×3 convolution, stride 1, padding 1, bias, then a sigmoid (or, with
/// `affine`, each channel's value × sd + mean), to three channels,
/// one output row at a time: the three input rows each channel needs are kept, zero-padded,
/// in a small buffer (in L1), and blocks of 16 output pixels × 3 channels accumulate in
/// registers over all taps before being stored once.
#[inline(always)]
fn conv3x3_out(c: &Conv, x: &[f32], h: usize, w: usize, out: &mut [f32], pad: &mut Vec<f32>, affine: Option<&[(f32, f32); 3]>) {
    const B: usize = 16;
    assert_eq!(c.c_out, 3, "the output layer has three channels");
    let plane = h * w;
    let wp = w + 2;
    let taps = c.c_in * 9;
    // Weights as [tap][channel].
    let mut wk = vec![0.0f32; taps * 3];
    for co in 0..3 {
        for t in 0..taps {
            wk[t * 3 + co] = c.w[co * taps + t];
        }
    }
    let pad = grow(pad, c.c_in * 3 * wp);
    #[cfg(target_arch = "x86_64")]
    let fma = std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma");
    for y in 0..h {
        // A block's accumulators, through the sigmoid or the affine map, into the three output
        // planes at row y.
        let store = |a0: &[f32; B], a1: &[f32; B], a2: &[f32; B], x0: usize, len: usize, out: &mut [f32]| {
            for (co, acc) in [a0, a1, a2].into_iter().enumerate() {
                let dst = out[co * plane + y * w + x0..][..len].iter_mut().zip(acc);
                match affine {
                    Some(st) => dst.for_each(|(o, &v)| *o = v * st[co].1 + st[co].0),
                    None => dst.for_each(|(o, &v)| *o = 1.0 / (1.0 + (-v).exp())),
                }
            }
        };
        // The buffer holds three padded rows of each channel as a ring: input row iy in slot
        // (iy + 1) mod 3. Each row after the first output row's three comes in once.
        let slots = [y % 3, (y + 1) % 3, (y + 2) % 3];
        for ci in 0..c.c_in {
            for kh in (if y == 0 { 0 } else { 2 })..3 {
                let dst = &mut pad[(ci * 3 + slots[kh]) * wp..][..wp];
                let iy = y as isize + kh as isize - 1;
                if iy < 0 || iy >= h as isize {
                    dst.fill(0.0);
                } else {
                    dst[0] = 0.0;
                    dst[1..=w].copy_from_slice(&x[ci * plane + iy as usize * w..][..w]);
                    dst[w + 1] = 0.0;
                }
            }
        }
        let pad = &*pad;
        let mut x0 = 0;
        while x0 < w {
            let len = B.min(w - x0);
            let (mut a0, mut a1, mut a2) = ([c.b[0]; B], [c.b[1]; B], [c.b[2]; B]);
            if len == B {
                #[cfg(target_arch = "x86_64")]
                if fma {
                    // SAFETY: the CPU has AVX2 and FMA (checked above); the block lies inside
                    // the padded rows (x0 + B + 2 <= wp) and the weights hold c_in·27 values.
                    unsafe { out_block_fma(pad, wp, slots, c.c_in, &wk, x0, &mut a0, &mut a1, &mut a2) };
                    store(&a0, &a1, &a2, x0, len, out);
                    x0 += len;
                    continue;
                }
                for ci in 0..c.c_in {
                    for kh in 0..3 {
                        let row = &pad[(ci * 3 + slots[kh]) * wp..][..wp];
                        for kw in 0..3 {
                            let s: &[f32; B] = row[x0 + kw..x0 + kw + B].try_into().expect("block");
                            let wv = &wk[((ci * 9) + kh * 3 + kw) * 3..][..3];
                            let (w0, w1, w2) = (wv[0], wv[1], wv[2]);
                            for i in 0..B {
                                a0[i] += w0 * s[i];
                                a1[i] += w1 * s[i];
                                a2[i] += w2 * s[i];
                            }
                        }
                    }
                }
            } else {
                for ci in 0..c.c_in {
                    for kh in 0..3 {
                        let row = &pad[(ci * 3 + slots[kh]) * wp..][..wp];
                        for kw in 0..3 {
                            let wv = &wk[((ci * 9) + kh * 3 + kw) * 3..][..3];
                            for i in 0..len {
                                let s = row[x0 + kw + i];
                                a0[i] += wv[0] * s;
                                a1[i] += wv[1] * s;
                                a2[i] += wv[2] * s;
                            }
                        }
                    }
                }
            }
            store(&a0, &a1, &a2, x0, len, out);
            x0 += len;
        }
    }
}

/// 16 output pixels × 3 channels of the output layer, accumulated in six AVX registers with
/// fused multiply-adds over every tap (`a0..a2` come in holding the biases).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
unsafe fn out_block_fma(
    pad: &[f32],
    wp: usize,
    slots: [usize; 3],
    c_in: usize,
    wk: &[f32],
    x0: usize,
    a0: &mut [f32; 16],
    a1: &mut [f32; 16],
    a2: &mut [f32; 16],
) {
    unsafe {
        use std::arch::x86_64::*;
        assert!((c_in * 3 - 1) * wp + x0 + 18 <= pad.len() && wk.len() >= c_in * 27 && slots.iter().all(|&s| s < 3));
        let mut r00 = _mm256_loadu_ps(a0.as_ptr());
        let mut r01 = _mm256_loadu_ps(a0.as_ptr().add(8));
        let mut r10 = _mm256_loadu_ps(a1.as_ptr());
        let mut r11 = _mm256_loadu_ps(a1.as_ptr().add(8));
        let mut r20 = _mm256_loadu_ps(a2.as_ptr());
        let mut r21 = _mm256_loadu_ps(a2.as_ptr().add(8));
        for ci in 0..c_in {
            for kh in 0..3 {
                let row = pad.as_ptr().add((ci * 3 + slots[kh]) * wp + x0);
                for kw in 0..3 {
                    let s0 = _mm256_loadu_ps(row.add(kw));
                    let s1 = _mm256_loadu_ps(row.add(kw + 8));
                    let wv = wk.as_ptr().add((ci * 9 + kh * 3 + kw) * 3);
                    let (w0, w1, w2) = (_mm256_set1_ps(*wv), _mm256_set1_ps(*wv.add(1)), _mm256_set1_ps(*wv.add(2)));
                    r00 = _mm256_fmadd_ps(w0, s0, r00);
                    r01 = _mm256_fmadd_ps(w0, s1, r01);
                    r10 = _mm256_fmadd_ps(w1, s0, r10);
                    r11 = _mm256_fmadd_ps(w1, s1, r11);
                    r20 = _mm256_fmadd_ps(w2, s0, r20);
                    r21 = _mm256_fmadd_ps(w2, s1, r21);
                }
            }
        }
        _mm256_storeu_ps(a0.as_mut_ptr(), r00);
        _mm256_storeu_ps(a0.as_mut_ptr().add(8), r01);
        _mm256_storeu_ps(a1.as_mut_ptr(), r10);
        _mm256_storeu_ps(a1.as_mut_ptr().add(8), r11);
        _mm256_storeu_ps(a2.as_mut_ptr(), r20);
        _mm256_storeu_ps(a2.as_mut_ptr().add(8), r21);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reflection repeats no edge pixel (numpy's "reflect"), and cutting the border back off
    /// gives the picture again.
    #[test]
    fn a_picture_reflected_beyond_its_edges_cuts_back_to_itself() {
        let (h, w, p) = (3, 4, 2);
        let x: Vec<f32> = (0..3 * h * w).map(|v| v as f32).collect();
        let big = reflect_pad(&x, h, w, p);
        let (ph, pw) = (h + 2 * p, w + 2 * p);
        assert_eq!(big.len(), 3 * ph * pw);
        // Row 0 of the padded first plane is the picture's row 2 (reflected about row 0), and its
        // columns run 2 1 | 0 1 2 3 | 2 1.
        let row0: Vec<f32> = big[..pw].to_vec();
        assert_eq!(row0, vec![10.0, 9.0, 8.0, 9.0, 10.0, 11.0, 10.0, 9.0]);
        let last_plane_last_row = &big[3 * ph * pw - pw..];
        assert_eq!(last_plane_last_row, &[2.0 * 12.0 + 2.0, 25.0, 24.0, 25.0, 26.0, 27.0, 26.0, 25.0][..]);
        assert_eq!(crop_border(&big, h, w, p), x);
    }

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
    fn fast_path_matches_candle_when_transposed_convolutions_run_in_strips() {
        // Wide enough that the last transposed convolution takes several row strips.
        let cfg = AeConfig { width: 256, height: 64, ..AeConfig::dae_model2() };
        assert!(STRIP_BYTES / (4 * 9 * cfg.filters[0] * cfg.width / 2) < cfg.height / 2);
        check(cfg);
    }

    #[test]
    fn fast_path_matches_candle_for_the_convolutional_autoencoder() {
        check(AeConfig { width: 48, height: 32, ..AeConfig::cae_model1() });
    }

    /// The probe's per-level maps are the encoder's: the last level is the bottleneck the
    /// decoder reconstructs from, each level halves the size, standardising models included.
    #[test]
    fn encoder_levels_end_at_the_encoders_output() {
        for cfg in [
            AeConfig { width: 48, height: 32, ..AeConfig::cae_model1() },
            AeConfig { width: 48, height: 32, normalise: true, ..AeConfig::cae_model1() },
        ] {
            let vm = VarMap::new();
            Autoencoder::new(cfg.clone(), VarBuilder::from_varmap(&vm, DType::F32, &Device::Cpu)).unwrap();
            let tensors: HashMap<String, Tensor> =
                vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
            let fast = FastAe::new(&cfg, &tensors).unwrap();
            let x: Vec<f32> = (0..3 * 48 * 32).map(|i| ((i * 37) % 101) as f32 / 100.0).collect();
            let levels = fast.encoder_levels(&x);
            assert_eq!(levels.len(), fast.enc.len());
            for (k, (c, h, w, data)) in levels.iter().enumerate() {
                assert_eq!((*h, *w), (32 >> (k + 1), 48 >> (k + 1)));
                assert_eq!(data.len(), c * h * w);
            }
            let code = with_scratch(|s| fast.encode(&x, fast.stats(&x).as_ref(), s));
            let last = &levels.last().unwrap().3;
            let max = last.iter().zip(&code).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(max < 1e-5, "max difference {max}");
        }
    }

    #[test]
    fn fast_path_matches_candle_for_models_that_standardise_each_frame() {
        check(AeConfig { width: 64, height: 96, normalise: true, ..AeConfig::dae_model2() });
        check(AeConfig { width: 48, height: 32, normalise: true, ..AeConfig::cae_model1() });
    }

    /// An inpainting model predicts each block from the rest of the frame: shuffling the pixels
    /// inside one block (which keeps the frame's channel statistics) leaves that block's
    /// reconstruction as it was, where a model that copies its input redraws the shuffle.
    #[test]
    fn an_inpainting_model_does_not_see_the_block_it_reconstructs() {
        use crate::novelty::config::Inpaint;
        // The shipped weights (a trained model that copies well; fully convolutional, so they
        // fit a small frame).
        let shipped = crate::novelty::model::load_model_bytes(
            include_bytes!("../../models/default.safetensors"),
            std::path::Path::new("models/default.safetensors"),
            &Device::Cpu,
        )
        .unwrap();
        let copy = AeConfig { width: 48, height: 32, ..shipped.config.clone() };
        let inpainting = AeConfig { inpaint: Some(Inpaint { block: 8, parts: 3 }), ..copy.clone() };
        inpainting.validate().unwrap();
        let tensors = shipped.tensors;
        let (w, plane) = (48, 48 * 32);
        let x: Vec<f32> = (0..3 * plane).map(|i| ((i * 37) % 101) as f32 / 100.0).collect();
        // The block of rows 8..16, columns 16..24: its pixels reversed, in every channel.
        let block: Vec<usize> = (8..16).flat_map(|y| (16..24).map(move |c| y * w + c)).collect();
        let mut shuffled = x.clone();
        for ch in 0..3 {
            for (a, b) in block.iter().zip(block.iter().rev()) {
                shuffled[ch * plane + a] = x[ch * plane + b];
            }
        }
        let change = |cfg: &AeConfig| {
            let fast = FastAe::new(cfg, &tensors).unwrap();
            let ys = fast.forward_batch(&[&x, &shuffled]);
            let single = with_scratch(|s| fast.forward(&x, s));
            assert_eq!(single, ys[0], "{}: one frame as in a batch", cfg.describe());
            (0..3).flat_map(|ch| block.iter().map(move |&i| ch * plane + i)).map(|i| (ys[0][i] - ys[1][i]).abs()).fold(0.0f32, f32::max)
        };
        assert!(change(&copy) > 1e-3, "the copying model redraws the shuffle: {}", change(&copy));
        assert!(change(&inpainting) < 1e-5, "the inpainting model's block: {}", change(&inpainting));
    }
}

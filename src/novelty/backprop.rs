//! One training step of the fully convolutional autoencoder with its gradients worked out by
//! hand, for the fit to the footage: the forward pass keeps each layer's output, the loss's
//! gradient comes from SSIM's and MSE's closed forms (SSIM's five blurs as 11-tap passes, not
//! banded matrix products), and each layer's gradients from the same im2col / gemm / col2im
//! routines the candle ops of [`super::convop`] use. Kept images run in parallel, one per
//! thread, and their gradients are added in the images' order, so the step does not depend on
//! the number of cores. The optimiser is candle's: the gradients go into a `GradStore` for the
//! variables of the `VarMap`, so the step is [`super::train`]'s image-by-image step computed
//! without a graph (a test compares both).

use std::collections::HashMap;

use candle_core::backprop::GradStore;
use candle_core::{Device, Tensor};
use candle_nn::{AdamW, Optimizer, VarMap};
use rayon::prelude::*;

use super::config::{AeConfig, Family};
use super::convop::{conv_forward, convt_forward, kernel_grad, Geom};
use super::gemm::channel_stats;
use super::loss::{band_taps, Loss, LossKind, C1, C2};
use super::{NoveltyError, TrainImage};

/// Whether [`step`] can train this model: the fully convolutional family (the dense one's
/// bottleneck is left to candle).
pub fn supports(config: &AeConfig) -> bool {
    config.family == Family::Conv
}

/// A layer's weights: (kernel, bias, in channels, out channels).
struct Layer {
    w: Vec<f32>,
    b: Vec<f32>,
    c_in: usize,
    c_out: usize,
}

struct Net {
    enc: Vec<Layer>,
    dec: Vec<Layer>,
    out: Layer,
    normalise: bool,
    inpaint: Option<super::config::Inpaint>,
}

fn read(vm: &VarMap, name: &str) -> Result<Vec<f32>, NoveltyError> {
    let data = vm.data().lock().expect("varmap");
    let v = data.get(name).ok_or_else(|| NoveltyError::Weights(format!("missing weight {name}")))?;
    Ok(v.as_tensor().flatten_all()?.to_vec1::<f32>()?)
}

impl Net {
    fn from_varmap(config: &AeConfig, vm: &VarMap) -> Result<Self, NoveltyError> {
        let layer = |name: String, c_in: usize, c_out: usize| -> Result<Layer, NoveltyError> {
            Ok(Layer { w: read(vm, &format!("{name}.weight"))?, b: read(vm, &format!("{name}.bias"))?, c_in, c_out })
        };
        let stack = |prefix: &str, channels: Vec<(usize, usize)>| -> Result<Vec<Layer>, NoveltyError> {
            channels.into_iter().enumerate().map(|(i, (a, b))| layer(format!("{prefix}.{i}"), a, b)).collect()
        };
        let enc = stack("enc", config.encoder_channels())?;
        let dec = stack("dec", config.decoder_channels())?;
        let out = layer("out".into(), config.filters[0], 3)?;
        Ok(Net { enc, dec, out, normalise: config.normalise, inpaint: config.inpaint })
    }
}

/// One image's forward pass with what the backward pass needs.
struct Pass {
    h: usize,
    w: usize,
    x: Vec<f32>,
    /// The encoder's input (the image, standardised when the model does).
    input: Vec<f32>,
    /// Each layer's output after its ReLU: encoder levels, then decoder levels.
    acts: Vec<Vec<f32>>,
    /// Per-channel (mean, sd) when the model standardises.
    stats: Option<[(f32, f32); 3]>,
    y: Vec<f32>,
    /// SSIM's local statistics of x and y, when the loss has an SSIM term (its value here and
    /// its gradient in the backward pass both come from them).
    ssim: Option<Ssim>,
    dssim: f64,
    mse: f64,
}

fn add_bias(v: &mut [f32], b: &[f32], relu: bool) {
    let plane = v.len() / b.len();
    for (p, &bias) in v.chunks_exact_mut(plane).zip(b) {
        if relu {
            p.iter_mut().for_each(|x| *x = (*x + bias).max(0.0));
        } else {
            p.iter_mut().for_each(|x| *x += bias);
        }
    }
}

fn forward(net: &Net, img: &TrainImage, kind: LossKind, mask: (u64, usize)) -> Pass {
    let (h, w) = (img.height, img.width);
    let x: Vec<f32> = img.to_unit().collect();
    let stats = net.normalise.then(|| channel_stats(&x));
    // An inpainting model learns to predict each hidden block from the rest of the picture:
    // the input has one part of a fresh split hidden, the loss is against the whole frame.
    let mut input = match &net.inpaint {
        Some(inp) => {
            let (seed, part) = super::inpaint::training_mask(inp, mask.0, mask.1);
            let fill = super::inpaint::fill_of(&stats.unwrap_or_else(|| channel_stats(&x)));
            super::inpaint::hide(&x, &super::inpaint::parts_of(inp, h, w, seed), part, fill)
        }
        None => x.clone(),
    };
    if let Some(st) = &stats {
        for (p, &(mean, sd)) in input.chunks_exact_mut(h * w).zip(st) {
            p.iter_mut().for_each(|v| *v = (*v - mean) / sd);
        }
    }
    let mut acts: Vec<Vec<f32>> = Vec::new();
    let (mut ch, mut cw) = (h, w);
    for l in &net.enc {
        let src = acts.last().unwrap_or(&input);
        let (mut o, _) = conv_forward(src, (1, l.c_in, ch, cw), &l.w, (l.c_out, 3, 3), 2, 1).expect("geometry checked by the model");
        add_bias(&mut o, &l.b, true);
        acts.push(o);
        ch /= 2;
        cw /= 2;
    }
    for l in &net.dec {
        let src = acts.last().expect("an encoder level");
        let (mut o, _) = convt_forward(src, (1, l.c_in, ch, cw), &l.w, (l.c_out, 3, 3), 2, 1, 1).expect("geometry checked by the model");
        add_bias(&mut o, &l.b, true);
        acts.push(o);
        ch *= 2;
        cw *= 2;
    }
    let src = acts.last().expect("a decoder level");
    let mut y = out_forward(&net.out, src, h, w);
    match &stats {
        Some(st) => {
            for (p, &(mean, sd)) in y.chunks_exact_mut(h * w).zip(st) {
                p.iter_mut().for_each(|v| *v = *v * sd + mean);
            }
        }
        None => y.iter_mut().for_each(|v| *v = 1.0 / (1.0 + (-*v).exp())),
    }
    let mse = x.iter().zip(&y).map(|(a, b)| ((a - b) as f64).powi(2)).sum::<f64>() / x.len() as f64;
    let ssim = (kind != LossKind::Mse).then(|| Ssim::new(&x, &y, h, w));
    let dssim = ssim.as_ref().map_or(0.0, |s| 1.0 - s.mean());
    Pass { h, w, x, input, acts, stats, y, ssim, dssim, mse }
}

/// For a 3×3 tap (kh, kw) at padding 1 on an h×w plane: each output row y whose input row
/// y + kh − 1 is inside, with the output columns [x0, x1) whose input columns x + kw − 1 are
/// inside, as (output offset, input offset, length).
fn tap_rows(h: usize, w: usize, kh: usize, kw: usize) -> impl Iterator<Item = (usize, usize, usize)> {
    let (x0, x1) = (if kw == 0 { 1 } else { 0 }, if kw == 2 { w - 1 } else { w });
    (0..h).filter_map(move |y| {
        let iy = (y + kh).checked_sub(1).filter(|&v| v < h)?;
        Some((y * w + x0, iy * w + x0 + kw - 1, x1 - x0))
    })
}

/// The output layer (3×3, stride 1, padding 1, to 3 channels) directly: for three output
/// channels an im2col of the full-resolution map would be most of the step's memory traffic.
fn out_forward(l: &Layer, a: &[f32], h: usize, w: usize) -> Vec<f32> {
    let plane = h * w;
    let mut y = vec![0.0f32; 3 * plane];
    for (co, out) in y.chunks_exact_mut(plane).enumerate() {
        out.fill(l.b[co]);
        for ci in 0..l.c_in {
            let src = &a[ci * plane..(ci + 1) * plane];
            for kh in 0..3 {
                for kw in 0..3 {
                    let wv = l.w[(co * l.c_in + ci) * 9 + kh * 3 + kw];
                    for (o, i, n) in tap_rows(h, w, kh, kw) {
                        out[o..o + n].iter_mut().zip(&src[i..i + n]).for_each(|(d, &s)| *d += wv * s);
                    }
                }
            }
        }
    }
    y
}

/// The output layer's kernel gradient and its input's gradient from the gradient of its output.
fn out_backward(l: &Layer, a: &[f32], dy: &[f32], h: usize, w: usize) -> (Vec<f32>, Vec<f32>) {
    let plane = h * w;
    let mut gw = vec![0.0f32; l.w.len()];
    let mut da = vec![0.0f32; l.c_in * plane];
    for ci in 0..l.c_in {
        let src = &a[ci * plane..(ci + 1) * plane];
        let dst = &mut da[ci * plane..(ci + 1) * plane];
        for co in 0..3 {
            let g = &dy[co * plane..(co + 1) * plane];
            for kh in 0..3 {
                for kw in 0..3 {
                    let k = (co * l.c_in + ci) * 9 + kh * 3 + kw;
                    let wv = l.w[k];
                    let mut acc = 0.0f32;
                    for (o, i, n) in tap_rows(h, w, kh, kw) {
                        acc += g[o..o + n].iter().zip(&src[i..i + n]).map(|(p, q)| p * q).sum::<f32>();
                        dst[i..i + n].iter_mut().zip(&g[o..o + n]).for_each(|(d, &v)| *d += wv * v);
                    }
                    gw[k] = acc;
                }
            }
        }
    }
    (gw, da)
}

/// The separable Gaussian blur [`super::loss`] computes as banded matrix products, per plane.
struct Blur {
    rows: Vec<(usize, Vec<f32>)>,
    cols: Vec<(usize, Vec<f32>)>,
    h: usize,
    w: usize,
}

impl Blur {
    fn new(h: usize, w: usize) -> Self {
        Blur { rows: band_taps(h), cols: band_taps(w), h, w }
    }

    /// G_h · P · G_wᵀ for each plane of `t`.
    fn apply(&self, t: &[f32]) -> Vec<f32> {
        let (h, w) = (self.h, self.w);
        let mut out = vec![0.0f32; t.len()];
        let mut tmp = vec![0.0f32; h * w];
        for (src, dst) in t.chunks_exact(h * w).zip(out.chunks_exact_mut(h * w)) {
            for (r, trow) in src.chunks_exact(w).zip(tmp.chunks_exact_mut(w)) {
                for (j, (lo, g)) in self.cols.iter().enumerate() {
                    trow[j] = r[*lo..*lo + g.len()].iter().zip(g).map(|(a, b)| a * b).sum();
                }
            }
            for (i, (lo, g)) in self.rows.iter().enumerate() {
                let d = &mut dst[i * w..(i + 1) * w];
                for (k, &gk) in g.iter().enumerate() {
                    let s = &tmp[(lo + k) * w..(lo + k + 1) * w];
                    d.iter_mut().zip(s).for_each(|(a, &b)| *a += gk * b);
                }
            }
        }
        out
    }

    /// The adjoint, G_hᵀ · U · G_w for each plane.
    fn adjoint(&self, u: &[f32]) -> Vec<f32> {
        let (h, w) = (self.h, self.w);
        let mut out = vec![0.0f32; u.len()];
        let mut tmp = vec![0.0f32; h * w];
        for (src, dst) in u.chunks_exact(h * w).zip(out.chunks_exact_mut(h * w)) {
            tmp.iter_mut().for_each(|v| *v = 0.0);
            for (i, (lo, g)) in self.rows.iter().enumerate() {
                let s = &src[i * w..(i + 1) * w];
                for (k, &gk) in g.iter().enumerate() {
                    let t = &mut tmp[(lo + k) * w..(lo + k + 1) * w];
                    t.iter_mut().zip(s).for_each(|(a, &b)| *a += gk * b);
                }
            }
            for (trow, drow) in tmp.chunks_exact(w).zip(dst.chunks_exact_mut(w)) {
                for (j, (lo, g)) in self.cols.iter().enumerate() {
                    let v = trow[j];
                    drow[*lo..*lo + g.len()].iter_mut().zip(g).for_each(|(a, &b)| *a += v * b);
                }
            }
        }
        out
    }
}

/// SSIM's local statistics of x and y (3 planes each).
struct Ssim {
    blur: Blur,
    mx: Vec<f32>,
    my: Vec<f32>,
    sx: Vec<f32>,
    sy: Vec<f32>,
    sxy: Vec<f32>,
}

impl Ssim {
    fn new(x: &[f32], y: &[f32], h: usize, w: usize) -> Self {
        let blur = Blur::new(h, w);
        let mx = blur.apply(x);
        let my = blur.apply(y);
        let sq = |a: &[f32], b: &[f32]| -> Vec<f32> { a.iter().zip(b).map(|(p, q)| p * q).collect() };
        let exx = blur.apply(&sq(x, x));
        let eyy = blur.apply(&sq(y, y));
        let exy = blur.apply(&sq(x, y));
        let n = x.len();
        let sx = (0..n).map(|i| exx[i] - mx[i] * mx[i]).collect();
        let sy = (0..n).map(|i| eyy[i] - my[i] * my[i]).collect();
        let sxy = (0..n).map(|i| exy[i] - mx[i] * my[i]).collect();
        Ssim { blur, mx, my, sx, sy, sxy }
    }

    fn terms(&self, i: usize) -> (f32, f32, f32, f32) {
        let (mx, my) = (self.mx[i], self.my[i]);
        let n1 = 2.0 * mx * my + C1 as f32;
        let n2 = 2.0 * self.sxy[i] + C2 as f32;
        let d1 = mx * mx + my * my + C1 as f32;
        let d2 = self.sx[i] + self.sy[i] + C2 as f32;
        (n1, n2, d1, d2)
    }

    fn mean(&self) -> f64 {
        (0..self.mx.len())
            .map(|i| {
                let (n1, n2, d1, d2) = self.terms(i);
                ((n1 * n2) / (d1 * d2)) as f64
            })
            .sum::<f64>()
            / self.mx.len() as f64
    }

    /// d(mean SSIM)/dy: with S = N1·N2 / (D1·D2) as a function of μy, E[y²] and E[xy],
    /// the gradient is Gᵀ(∂S/∂μy) + 2y·Gᵀ(∂S/∂E[y²]) + x·Gᵀ(∂S/∂E[xy]), over the element count.
    fn grad_y(&self, x: &[f32], y: &[f32]) -> Vec<f32> {
        let n = x.len();
        let mut a = vec![0.0f32; n];
        let mut b = vec![0.0f32; n];
        let mut c = vec![0.0f32; n];
        for i in 0..n {
            let (n1, n2, d1, d2) = self.terms(i);
            let (mx, my) = (self.mx[i], self.my[i]);
            let den = d1 * d2;
            let s = n1 * n2 / den;
            // ∂S/∂μy through N1 (2μx), N2 (−2μx, from σxy = E[xy] − μxμy), D1 (2μy), D2 (−2μy).
            a[i] = (2.0 * mx * n2 - 2.0 * mx * n1) / den - s * (2.0 * my / d1 - 2.0 * my / d2);
            b[i] = -s / d2;
            c[i] = 2.0 * n1 / den;
        }
        let (ga, gb, gc) = (self.blur.adjoint(&a), self.blur.adjoint(&b), self.blur.adjoint(&c));
        let inv = 1.0 / n as f32;
        (0..n).map(|i| (ga[i] + 2.0 * y[i] * gb[i] + x[i] * gc[i]) * inv).collect()
    }
}

/// The loss of a pass as [`Loss::per_sample`] weighs it, given the scales.
fn loss_of(kind: LossKind, p: &Pass, scales: (f64, f64)) -> f64 {
    match kind {
        LossKind::Mse => p.mse,
        LossKind::Ssim => p.dssim,
        LossKind::SsimMse => 0.5 * p.dssim / scales.0 + 0.5 * p.mse / scales.1,
    }
}

/// Gradients of `share` × the pass's loss, named as the `VarMap`'s variables.
fn backward(net: &Net, p: &Pass, kind: LossKind, scales: (f64, f64), share: f64) -> HashMap<String, Vec<f32>> {
    let (h, w) = (p.h, p.w);
    let n = p.x.len();
    let (ws, wm) = match kind {
        LossKind::Mse => (0.0, share),
        LossKind::Ssim => (share, 0.0),
        LossKind::SsimMse => (share * 0.5 / scales.0, share * 0.5 / scales.1),
    };
    // dL/dy.
    let mut dy: Vec<f32> = p.x.iter().zip(&p.y).map(|(a, b)| (wm * 2.0 / n as f64) as f32 * (b - a)).collect();
    if let Some(ssim) = p.ssim.as_ref().filter(|_| ws != 0.0) {
        let g = ssim.grad_y(&p.x, &p.y);
        dy.iter_mut().zip(&g).for_each(|(d, &v)| *d -= ws as f32 * v);
    }
    // Through the output mapping to the output layer's linear result.
    match &p.stats {
        Some(st) => {
            for (d, &(_, sd)) in dy.chunks_exact_mut(h * w).zip(st) {
                d.iter_mut().for_each(|v| *v *= sd);
            }
        }
        None => dy.iter_mut().zip(&p.y).for_each(|(d, &y)| *d *= y * (1.0 - y)),
    }
    let mut grads = HashMap::new();
    let bias_grad = |g: &[f32], c: usize| -> Vec<f32> { g.chunks_exact(g.len() / c).map(|p| p.iter().sum()).collect() };
    // Output layer: 3×3, stride 1, padding 1.
    let last = p.acts.last().expect("a decoder level");
    let (gw, mut da) = out_backward(&net.out, last, &dy, h, w);
    grads.insert("out.weight".to_string(), gw);
    grads.insert("out.bias".to_string(), bias_grad(&dy, 3));
    // Decoder, last to first: (c_in, ch, cw) → (c_out, 2ch, 2cw).
    let levels = net.enc.len();
    let (mut ch, mut cw) = (h, w);
    for (j, l) in net.dec.iter().enumerate().rev() {
        let out_act = &p.acts[levels + j];
        da.iter_mut().zip(out_act).for_each(|(d, &a)| {
            if a <= 0.0 {
                *d = 0.0
            }
        });
        let input = &p.acts[levels + j - 1];
        let (ih, iw) = (ch / 2, cw / 2);
        let g = Geom { c: l.c_out, h: ch, w: cw, k0: 3, k1: 3, stride: 2, padding: 1, oh: ih, ow: iw };
        grads.insert(format!("dec.{j}.weight"), kernel_grad(input, l.c_in, &da, g, 1));
        grads.insert(format!("dec.{j}.bias"), bias_grad(&da, l.c_out));
        let (next, _) = conv_forward(&da, (1, l.c_out, ch, cw), &l.w, (l.c_in, 3, 3), 2, 1).expect("geometry");
        da = next;
        ch = ih;
        cw = iw;
    }
    // Encoder, last to first: (c_in, 2ch, 2cw) → (c_out, ch, cw).
    for (i, l) in net.enc.iter().enumerate().rev() {
        let out_act = &p.acts[i];
        da.iter_mut().zip(out_act).for_each(|(d, &a)| {
            if a <= 0.0 {
                *d = 0.0
            }
        });
        let input = if i == 0 { &p.input } else { &p.acts[i - 1] };
        let (ih, iw) = (ch * 2, cw * 2);
        let g = Geom { c: l.c_in, h: ih, w: iw, k0: 3, k1: 3, stride: 2, padding: 1, oh: ch, ow: cw };
        grads.insert(format!("enc.{i}.weight"), kernel_grad(&da, l.c_out, input, g, 1));
        grads.insert(format!("enc.{i}.bias"), bias_grad(&da, l.c_out));
        if i > 0 {
            let (next, _) = convt_forward(&da, (1, l.c_out, ch, cw), &l.w, (l.c_in, 3, 3), 2, 1, 1).expect("geometry");
            da = next;
        }
        ch = ih;
        cw = iw;
    }
    grads
}

/// One optimiser step on a batch as [`super::train`]'s image-by-image step takes it: the
/// batch's losses from the current weights, the worst `trim` of the images left out, the kept
/// images' gradients (each weighing 1 / kept) summed and handed to `opt`. `step` is the step's
/// number in its training, counted from 1: an inpainting model hides other blocks at each step.
/// Returns the kept images' mean loss.
#[allow(clippy::too_many_arguments)]
pub fn step(
    config: &AeConfig,
    varmap: &VarMap,
    loss: &mut Loss,
    opt: &mut AdamW,
    imgs: &[&TrainImage],
    trim: f64,
    step: u64,
    device: &Device,
) -> Result<f64, NoveltyError> {
    let (mut grads, value) = gradients(config, varmap, loss, imgs, trim, step)?;
    let mut store = GradStore::default();
    let data = varmap.data().lock().expect("varmap");
    for (name, var) in data.iter() {
        if let Some(g) = grads.remove(name) {
            let t = Tensor::from_vec(g, var.as_tensor().shape(), device)?;
            store.insert(var.as_tensor(), t);
        }
    }
    drop(data);
    opt.step(&store)?;
    Ok(value)
}

/// The step's gradients by variable name, and the kept images' mean loss.
pub(super) fn gradients(
    config: &AeConfig,
    varmap: &VarMap,
    loss: &mut Loss,
    imgs: &[&TrainImage],
    trim: f64,
    step: u64,
) -> Result<(HashMap<String, Vec<f32>>, f64), NoveltyError> {
    if !supports(config) {
        return Err(NoveltyError::Data(format!("the hand-written step trains convolutional autoencoders, not a {}", config.describe())));
    }
    let net = Net::from_varmap(config, varmap)?;
    let passes: Vec<Pass> = imgs.par_iter().enumerate().map(|(i, img)| forward(&net, img, loss.kind, (step, i))).collect();
    let n = passes.len() as f64;
    let scales = match loss.kind {
        LossKind::SsimMse => {
            loss.fix_scales(passes.iter().map(|p| p.dssim).sum::<f64>() / n, passes.iter().map(|p| p.mse).sum::<f64>() / n)
        }
        _ => (1.0, 1.0),
    };
    let per: Vec<f32> = passes.iter().map(|p| loss_of(loss.kind, p, scales) as f32).collect();
    let keep = super::loss::kept_indices(&per, trim);
    let share = 1.0 / keep.len() as f64;
    let kind = loss.kind;
    let parts: Vec<HashMap<String, Vec<f32>>> = keep.par_iter().map(|&i| backward(&net, &passes[i], kind, scales, share)).collect();
    let mut total: HashMap<String, Vec<f32>> = HashMap::new();
    for part in parts {
        for (k, g) in part {
            match total.get_mut(&k) {
                Some(acc) => acc.iter_mut().zip(&g).for_each(|(a, b)| *a += b),
                None => {
                    total.insert(k, g);
                }
            }
        }
    }
    Ok((total, keep.iter().map(|&i| per[i] as f64 * share).sum()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The blur's adjoint is its transpose: ⟨B u, v⟩ = ⟨u, Bᵀ v⟩.
    #[test]
    fn the_blur_s_adjoint_is_its_transpose() {
        let b = Blur::new(13, 17);
        let u: Vec<f32> = (0..3 * 13 * 17).map(|i| ((i * 31) % 19) as f32 / 19.0).collect();
        let v: Vec<f32> = (0..3 * 13 * 17).map(|i| ((i * 17) % 23) as f32 / 23.0).collect();
        let lhs: f64 = b.apply(&u).iter().zip(&v).map(|(a, c)| (a * c) as f64).sum();
        let rhs: f64 = u.iter().zip(&b.adjoint(&v)).map(|(a, c)| (a * c) as f64).sum();
        assert!((lhs - rhs).abs() < 1e-4 * lhs.abs(), "{lhs} against {rhs}");
    }
}

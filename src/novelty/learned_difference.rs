//! A learned difference (DRAEM's discriminative half): a small convolutional network that reads
//! a frame beside its reconstruction and says, per pixel, how likely the pixel belongs to
//! something the autoencoder has not seen. The hand-made difference treats every
//! reconstruction error alike, and the seabed's fine texture (sand, the pipe's fouling), which
//! no small autoencoder reproduces, is as bright in it as a small animal. The critic is trained
//! on normal frames with random blobs pasted in (shapes, colours and textures drawn from none
//! of the synth's kinds), the autoencoder frozen: it learns which errors come with something
//! foreign and which are the footage's usual texture.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Conv2d, Conv2dConfig, ConvTranspose2d, ConvTranspose2dConfig, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use serde::Serialize;

use super::convop;
use super::fast::{channel_stats, FastAe};
use super::{NoveltyError, TrainImage};
use crate::progress::Progress;
use crate::rng::Rng;

pub use super::config::{CriticConfig, CRITIC_INPUT, CRITIC_PREFIX};

/// A U-shaped network: a 3×3 layer at full resolution, stride-2 3×3 levels down, transposed
/// convolutions up with each level's map added back, a 3×3 layer to one logit per pixel.
pub struct Critic {
    pub config: CriticConfig,
    first: Conv2d,
    down: Vec<Conv2d>,
    up: Vec<ConvTranspose2d>,
    out: Conv2d,
}

impl Critic {
    pub fn new(config: CriticConfig, vb: VarBuilder) -> candle_core::Result<Self> {
        let f = &config.filters;
        if f.is_empty() {
            candle_core::bail!("a critic needs at least one layer");
        }
        let same = Conv2dConfig { padding: 1, ..Default::default() };
        let down_cfg = Conv2dConfig { padding: 1, stride: 2, ..Default::default() };
        let up_cfg = ConvTranspose2dConfig { padding: 1, output_padding: 1, stride: 2, ..Default::default() };
        let first = candle_nn::conv2d(CRITIC_INPUT, f[0], 3, same, vb.pp("first"))?;
        let mut down = Vec::new();
        let mut up = Vec::new();
        for i in 1..f.len() {
            down.push(candle_nn::conv2d(f[i - 1], f[i], 3, down_cfg, vb.pp(format!("down.{}", i - 1)))?);
            up.push(candle_nn::conv_transpose2d(f[i], f[i - 1], 3, up_cfg, vb.pp(format!("up.{}", i - 1)))?);
        }
        let out = candle_nn::conv2d(f[0], 1, 3, same, vb.pp("out"))?;
        Ok(Critic { config, first, down, up, out })
    }

    /// Builds the critic from a model file's tensors, when it has one.
    pub fn from_tensors(config: &CriticConfig, tensors: &HashMap<String, Tensor>, device: &Device) -> candle_core::Result<Self> {
        let own: HashMap<String, Tensor> = tensors
            .iter()
            .filter_map(|(k, v)| k.strip_prefix(CRITIC_PREFIX).and_then(|r| r.strip_prefix('.')).map(|r| (r.to_string(), v.clone())))
            .collect();
        Critic::new(config.clone(), VarBuilder::from_tensors(own, DType::F32, device))
    }

    /// Logits (n, 1, h, w) of the critic's input (n, [`CRITIC_INPUT`], h, w).
    pub fn forward(&self, x: &Tensor) -> candle_core::Result<Tensor> {
        let mut h = conv(&self.first, x)?.relu()?;
        let mut levels = vec![h.clone()];
        for d in &self.down {
            h = conv(d, &h)?.relu()?;
            levels.push(h.clone());
        }
        for (i, u) in self.up.iter().enumerate().rev() {
            let k = u.config();
            let y = convop::conv_transpose2d(&h, u.weight(), k.padding, k.output_padding, k.stride)?;
            h = (with_bias(y, u.bias())?.relu()? + &levels[i])?;
        }
        conv(&self.out, &h)
    }

    /// The anomaly probability (0–1) of each pixel of each image (model size), from the images
    /// (planar, unit range) and their reconstructions.
    pub fn probabilities(
        &self,
        xs: &[&[f32]],
        ys: &[&[f32]],
        width: usize,
        height: usize,
        device: &Device,
    ) -> candle_core::Result<Vec<Vec<f32>>> {
        let input = critic_input(xs, ys, width, height, device)?;
        let p = candle_nn::ops::sigmoid(&self.forward(&input)?)?;
        p.flatten_from(1)?.to_vec2::<f32>()
    }
}

fn conv(c: &Conv2d, x: &Tensor) -> candle_core::Result<Tensor> {
    let y = convop::conv2d(x, c.weight(), c.config().padding, c.config().stride)?;
    with_bias(y, c.bias())
}

fn with_bias(y: Tensor, bias: Option<&Tensor>) -> candle_core::Result<Tensor> {
    match bias {
        Some(b) => y.broadcast_add(&b.reshape((1, b.dim(0)?, 1, 1))?),
        None => Ok(y),
    }
}

/// The critic's input for images and reconstructions (planar, unit range, `width`×`height`):
/// per image, (x − μ)/σ, (y − μ)/σ and their difference, μ and σ the frame's own per channel.
pub fn critic_input(xs: &[&[f32]], ys: &[&[f32]], width: usize, height: usize, device: &Device) -> candle_core::Result<Tensor> {
    let data: Vec<f32> = xs.iter().zip(ys).flat_map(|(x, y)| critic_planes(x, y, width * height)).collect();
    Tensor::from_vec(data, (xs.len(), CRITIC_INPUT, height, width), device)
}

/// One image's critic input ([`CRITIC_INPUT`] planes of `n` pixels) from the image and its
/// reconstruction (planar, unit range).
pub fn critic_planes(x: &[f32], y: &[f32], n: usize) -> Vec<f32> {
    let mut planes = [Vec::with_capacity(3 * n), Vec::with_capacity(3 * n), Vec::with_capacity(3 * n)];
    let stats = channel_stats(&x[..3 * n]);
    for (c, &(m, sd)) in stats.iter().enumerate() {
        let xc = &x[c * n..(c + 1) * n];
        let yc = &y[c * n..(c + 1) * n];
        let s = 1.0 / sd;
        planes[0].extend(xc.iter().map(|&v| (v - m) * s));
        planes[1].extend(yc.iter().map(|&v| (v - m) * s));
        planes[2].extend(xc.iter().zip(yc).map(|(&a, &b)| (a - b) * s));
    }
    planes.concat()
}

/// How to train a critic.
#[derive(Clone, Debug)]
pub struct CriticTrainConfig {
    pub lr: f64,
    pub batch: usize,
    pub budget: Duration,
    pub max_steps: Option<usize>,
    /// Share of training images left without blobs.
    pub clean_share: f64,
    /// Mirror and recolour the training frames ([`augment`]).
    pub augment: bool,
    /// Share of each image's pixels outside its blobs left out of the loss: those the critic
    /// marks most (a fit on footage under review, whose frames hold the few real objects).
    pub trim: f64,
    pub seed: u64,
}

impl Default for CriticTrainConfig {
    fn default() -> Self {
        CriticTrainConfig {
            lr: 5e-4,
            batch: 8,
            budget: Duration::from_secs(600),
            max_steps: None,
            clean_share: 0.2,
            augment: true,
            trim: 0.0,
            seed: 1,
        }
    }
}

/// What a critic's training did.
#[derive(Clone, Debug, Serialize)]
pub struct CriticReport {
    pub steps: usize,
    pub seconds: f64,
    /// Mean loss over each tenth of the steps.
    pub loss: Vec<f64>,
    /// On held-out images with blobs: pixel Dice of the critic's mask at 0.5.
    pub held_out_dice: f64,
}

/// Trains a critic of `config` behind the frozen autoencoder `ae` on normal `images`, each
/// step's images given random blobs. Returns the critic's tensors (named with
/// [`CRITIC_PREFIX`]) and a report.
pub fn train_critic(
    ae: &FastAe,
    config: &CriticConfig,
    images: &[TrainImage],
    init: Option<&HashMap<String, Tensor>>,
    tc: &CriticTrainConfig,
    device: &Device,
    progress: &Progress,
) -> Result<(HashMap<String, Tensor>, CriticReport), NoveltyError> {
    let c = NoveltyError::Candle;
    if images.len() < 8 {
        return Err(NoveltyError::Data(format!("{} training images; a critic needs at least 8", images.len())));
    }
    let (w, h) = (images[0].width, images[0].height);
    let started = Instant::now();
    let mut rng = Rng::new(tc.seed);
    let mut order: Vec<usize> = (0..images.len()).collect();
    rng.shuffle(&mut order);
    let n_val = (images.len() / 10).clamp(4, 64);
    let (val_idx, train_idx) = order.split_at(n_val);
    let varmap = VarMap::new();
    let critic = Critic::new(config.clone(), VarBuilder::from_varmap(&varmap, DType::F32, device)).map_err(c)?;
    crate::rng::seed_vars(&varmap, tc.seed).map_err(c)?;
    if let Some(init) = init {
        for (name, var) in varmap.data().lock().expect("varmap").iter() {
            if let Some(t) = init.get(&format!("{CRITIC_PREFIX}.{name}")) {
                var.set(t).map_err(c)?;
            }
        }
    }
    let params = ParamsAdamW { lr: tc.lr, beta1: 0.9, beta2: 0.999, eps: 1e-7, weight_decay: 0.0 };
    let mut opt = AdamW::new(varmap.all_vars(), params).map_err(c)?;
    let mut losses = Vec::new();
    let mut steps = 0;
    loop {
        if started.elapsed() >= tc.budget || tc.max_steps.is_some_and(|m| steps >= m) {
            break;
        }
        let batch: Vec<(TrainImage, Vec<f32>)> = (0..tc.batch)
            .map(|_| {
                let img = &images[train_idx[rng.below(train_idx.len())]];
                let img = if tc.augment { augment(img, &mut rng) } else { img.clone() };
                let donor = &images[train_idx[rng.below(train_idx.len())]];
                if rng.chance(tc.clean_share) {
                    (img, vec![0.0; w * h])
                } else {
                    paste_blobs(&img, donor, &mut rng)
                }
            })
            .collect();
        let l = critic_loss(ae, &critic, &batch, w, h, tc.trim, device).map_err(c)?;
        opt.backward_step(&l).map_err(c)?;
        losses.push(l.to_dtype(DType::F64).map_err(c)?.to_scalar::<f64>().map_err(c)?);
        steps += 1;
        progress.inc(1);
        if steps % 50 == 0 {
            let recent = &losses[losses.len() - 50..];
            progress.set_message(format!("step {steps} loss {:.4}", recent.iter().sum::<f64>() / 50.0));
        }
    }
    // Held-out check: the same kind of blobs on images the critic never trained on.
    let mut vrng = Rng::new(tc.seed ^ 0x9e37_79b9);
    let held: Vec<(TrainImage, Vec<f32>)> =
        val_idx.iter().enumerate().map(|(k, &i)| paste_blobs(&images[i], &images[val_idx[(k + 1) % val_idx.len()]], &mut vrng)).collect();
    let (mut inter, mut total) = (0.0f64, 0.0f64);
    for chunk in held.chunks(16) {
        let xs: Vec<Vec<f32>> = chunk.iter().map(|(i, _)| i.to_unit().collect()).collect();
        let xr: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
        let ys = ae.forward_batch(&xr);
        let yr: Vec<&[f32]> = ys.iter().map(|v| v.as_slice()).collect();
        let ps = critic.probabilities(&xr, &yr, w, h, device).map_err(c)?;
        for (p, (_, m)) in ps.iter().zip(chunk) {
            for (&pv, &mv) in p.iter().zip(m) {
                let on = pv >= 0.5;
                inter += (on && mv > 0.5) as u8 as f64;
                total += on as u8 as f64 + (mv > 0.5) as u8 as f64;
            }
        }
    }
    let tenth = (losses.len() / 10).max(1);
    let report = CriticReport {
        steps,
        seconds: started.elapsed().as_secs_f64(),
        loss: losses.chunks(tenth).map(|c| c.iter().sum::<f64>() / c.len() as f64).collect(),
        held_out_dice: if total > 0.0 { 2.0 * inter / total } else { 1.0 },
    };
    let tensors = varmap
        .data()
        .lock()
        .expect("varmap")
        .iter()
        .map(|(k, v)| (format!("{CRITIC_PREFIX}.{k}"), v.as_tensor().copy().expect("copy")))
        .collect();
    Ok((tensors, report))
}

/// Mean per-pixel binary cross-entropy plus a soft Dice term per image with blobs (blobs are a
/// few per cent of the pixels; the Dice term keeps small ones from being ignored). With `trim`
/// > 0, that share of each image's pixels outside its blobs with the highest cross-entropy
/// > (where the critic sees something it was not given) counts in neither term.
fn critic_loss(
    ae: &FastAe,
    critic: &Critic,
    batch: &[(TrainImage, Vec<f32>)],
    w: usize,
    h: usize,
    trim: f64,
    device: &Device,
) -> candle_core::Result<Tensor> {
    let xs: Vec<Vec<f32>> = batch.iter().map(|(i, _)| i.to_unit().collect()).collect();
    let xr: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
    let ys = ae.forward_batch(&xr);
    let yr: Vec<&[f32]> = ys.iter().map(|v| v.as_slice()).collect();
    let input = critic_input(&xr, &yr, w, h, device)?;
    let target: Vec<f32> = batch.iter().flat_map(|(_, m)| m.iter().copied()).collect();
    let t = Tensor::from_vec(target.clone(), (batch.len(), 1, h, w), device)?;
    let z = critic.forward(&input)?;
    // BCE with logits: max(z, 0) − z·t + log(1 + e^(−|z|)).
    let bce = ((z.relu()? - (&z * &t)?)? + ((z.abs()?.neg()?.exp()? + 1.0)?.log()?))?;
    let p = candle_nn::ops::sigmoid(&z)?.flatten_from(1)?;
    let t = t.flatten_from(1)?;
    let (bce, p) = if trim > 0.0 {
        let keep =
            Tensor::from_vec(trim_weights(&bce.flatten_all()?.to_vec1::<f32>()?, &target, w * h, trim), (batch.len(), w * h), device)?;
        let kept = keep.sum_all()?;
        ((bce.flatten_from(1)? * &keep)?.sum_all()?.div(&kept)?, (p * keep)?)
    } else {
        (bce.mean_all()?, p)
    };
    let inter = (&p * &t)?.sum(1)?;
    let denom = (p.sum(1)? + t.sum(1)?)?;
    let dice = ((inter * 2.0)? + 1.0)?.div(&(denom + 1.0)?)?;
    let soft_dice = (1.0 - dice)?.mean_all()?;
    bce + soft_dice
}

/// 1 for each pixel that counts in the loss, 0 for the `trim` share of each image's pixels
/// outside its blobs (target 0) with the highest loss.
fn trim_weights(loss: &[f32], target: &[f32], per_image: usize, trim: f64) -> Vec<f32> {
    let mut keep = vec![1.0f32; loss.len()];
    for (k, (l, t)) in loss.chunks(per_image).zip(target.chunks(per_image)).enumerate() {
        let mut outside: Vec<(f32, usize)> =
            l.iter().zip(t).enumerate().filter(|(_, (_, &t))| t < 0.5).map(|(i, (&l, _))| (l, i)).collect();
        let n = ((outside.len() as f64 * trim) as usize).min(outside.len());
        if n == 0 {
            continue;
        }
        outside.select_nth_unstable_by(n - 1, |a, b| b.0.total_cmp(&a.0));
        for &(_, i) in &outside[..n] {
            keep[k * per_image + i] = 0.0;
        }
    }
    keep
}

/// A normal frame as another site might show it: mirrored left–right and/or top–bottom (the
/// pipe elsewhere in the picture, the shadow on the other side), and most times another colour
/// cast and contrast (per-channel gains 0.8–1.25, contrast about the mean 0.7–1.3), so that the
/// critic does not learn the few training sites' colours of pipe, sand and fouling as normal.
pub fn augment(img: &TrainImage, rng: &mut Rng) -> TrainImage {
    let (w, h) = (img.width, img.height);
    let n = w * h;
    let (flip_x, flip_y) = (rng.chance(0.5), rng.chance(0.5));
    let recolour = rng.chance(0.7);
    let gain: [f32; 3] = std::array::from_fn(|_| if recolour { rng.range(0.8, 1.25) as f32 } else { 1.0 });
    let contrast = if recolour { rng.range(0.7, 1.3) as f32 } else { 1.0 };
    let mut out = img.clone();
    for c in 0..3 {
        let plane = &img.planar[c * n..(c + 1) * n];
        let mean = plane.iter().map(|&v| v as f32).sum::<f32>() / n as f32;
        for y in 0..h {
            let sy = if flip_y { h - 1 - y } else { y };
            for x in 0..w {
                let sx = if flip_x { w - 1 - x } else { x };
                let v = plane[sy * w + sx] as f32;
                let v = (mean + (v - mean) * contrast) * gain[c];
                out.planar[c * n + y * w + x] = v.round().clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

/// One to three random blobs pasted into `img` (model size): outlines from a few random
/// harmonics or thick curves, 2.5–40 pixels across, filled with a flat shaded colour, a
/// recoloured patch of `donor`, a two-colour pattern, or the frame itself darkened or
/// brightened, some washed toward the frame's mean colour as turbid water does. Returns the
/// image and the mask (1 where a blob covers at least half a pixel's colour).
pub fn paste_blobs(img: &TrainImage, donor: &TrainImage, rng: &mut Rng) -> (TrainImage, Vec<f32>) {
    let (w, h) = (img.width, img.height);
    let n = w * h;
    let mut out = img.clone();
    let mut mask = vec![0.0f32; n];
    let mean: [f32; 3] = std::array::from_fn(|c| img.planar[c * n..(c + 1) * n].iter().map(|&v| v as f32).sum::<f32>() / n as f32);
    let count = 1 + rng.below(3);
    for _ in 0..count {
        let alpha = blob_alpha(w, h, rng);
        let fill = rng.below(4);
        let base: [f32; 3] = std::array::from_fn(|_| rng.range(0.0, 255.0) as f32);
        let other: [f32; 3] = std::array::from_fn(|_| rng.range(0.0, 255.0) as f32);
        let gain: [f32; 3] = std::array::from_fn(|_| rng.range(0.5, 1.6) as f32);
        let (ox, oy) = (rng.below(w) as isize, rng.below(h) as isize);
        let scale = if rng.chance(0.5) { rng.range(0.35, 0.75) } else { rng.range(1.3, 1.9) } as f32;
        let (fx, fy, fp) = (rng.range(0.1, 0.8) as f32, rng.range(0.1, 0.8) as f32, rng.range(0.0, 6.3) as f32);
        let wash = if rng.chance(0.5) { rng.range(0.0, 0.6) as f32 } else { 0.0 };
        let opacity = rng.range(0.6, 1.0) as f32;
        for y in 0..h {
            for x in 0..w {
                let i = y * w + x;
                let a = alpha[i] * opacity;
                if a <= 0.0 {
                    continue;
                }
                let shade = 0.75 + 0.25 * (fx * x as f32 + fy * y as f32 * 0.7 + fp).sin();
                let mut col = [0.0f32; 3];
                for c in 0..3 {
                    let under = img.planar[c * n + i] as f32;
                    col[c] = match fill {
                        0 => base[c] * shade,
                        1 => {
                            let dx = (x as isize + ox).rem_euclid(w as isize) as usize;
                            let dy = (y as isize + oy).rem_euclid(h as isize) as usize;
                            donor.planar[c * n + dy * w + dx] as f32 * gain[c]
                        }
                        2 => {
                            if ((fx * 3.0 * x as f32).sin() * (fy * 3.0 * y as f32 + fp).sin()) > 0.0 {
                                base[c]
                            } else {
                                other[c]
                            }
                        }
                        _ => under * scale,
                    };
                    col[c] += (mean[c] - col[c]) * wash;
                    let v = under + (col[c] - under) * a;
                    out.planar[c * n + i] = v.round().clamp(0.0, 255.0) as u8;
                }
                if a >= 0.5 {
                    mask[i] = 1.0;
                }
            }
        }
    }
    (out, mask)
}

/// A blob's coverage (0–1) at each pixel: a closed outline r(θ) from a few harmonics, stretched
/// and turned, or a thick quadratic curve; one pixel of soft edge.
fn blob_alpha(w: usize, h: usize, rng: &mut Rng) -> Vec<f32> {
    let mut alpha = vec![0.0f32; w * h];
    let size = (2.5f64.ln() + rng.f64() * (40.0f64 / 2.5).ln()).exp() as f32;
    let (cx, cy) = (rng.range(0.0, w as f64) as f32, rng.range(0.0, h as f64) as f32);
    if rng.chance(0.2) {
        // A rope-like curve: a quadratic Bézier, 1.5–5 pixels thick, up to 4× the size long.
        let len = size * rng.range(1.5, 4.0) as f32;
        let th = rng.range(0.0, std::f64::consts::TAU) as f32;
        let (dx, dy) = (th.cos() * len / 2.0, th.sin() * len / 2.0);
        let bend = rng.range(-0.6, 0.6) as f32 * len;
        let p0 = (cx - dx, cy - dy);
        let p2 = (cx + dx, cy + dy);
        let p1 = (cx - th.sin() * bend, cy + th.cos() * bend);
        let half = rng.range(0.75, 2.5) as f32;
        let steps = (len * 2.0) as usize + 2;
        for s in 0..=steps {
            let t = s as f32 / steps as f32;
            let u = 1.0 - t;
            let px = u * u * p0.0 + 2.0 * u * t * p1.0 + t * t * p2.0;
            let py = u * u * p0.1 + 2.0 * u * t * p1.1 + t * t * p2.1;
            stamp_disc(&mut alpha, w, h, px, py, half);
        }
        return alpha;
    }
    let r = size / 2.0;
    let harmonics: Vec<(f32, f32)> = (2..6).map(|_| (rng.range(0.0, 0.25) as f32, rng.range(0.0, 6.3) as f32)).collect();
    let stretch = rng.range(1.0, 2.5) as f32;
    let turn = rng.range(0.0, std::f64::consts::PI) as f32;
    let (ct, st) = (turn.cos(), turn.sin());
    let reach = (r * stretch * 1.7 + 2.0) as isize;
    for y in (cy as isize - reach).max(0)..(cy as isize + reach).min(h as isize) {
        for x in (cx as isize - reach).max(0)..(cx as isize + reach).min(w as isize) {
            let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
            let (u, v) = ((dx * ct + dy * st) / stretch, -dx * st + dy * ct);
            let d = u.hypot(v);
            let th = v.atan2(u);
            let edge = r * (1.0 + harmonics.iter().enumerate().map(|(k, (a, p))| a * ((k as f32 + 2.0) * th + p).sin()).sum::<f32>());
            let cover = (edge - d + 0.5).clamp(0.0, 1.0);
            let i = y as usize * w + x as usize;
            alpha[i] = alpha[i].max(cover);
        }
    }
    alpha
}

fn stamp_disc(alpha: &mut [f32], w: usize, h: usize, cx: f32, cy: f32, r: f32) {
    let reach = (r + 2.0) as isize;
    for y in (cy as isize - reach).max(0)..(cy as isize + reach + 1).min(h as isize) {
        for x in (cx as isize - reach).max(0)..(cx as isize + reach + 1).min(w as isize) {
            let d = (x as f32 + 0.5 - cx).hypot(y as f32 + 0.5 - cy);
            let cover = (r - d + 0.5).clamp(0.0, 1.0);
            let i = y as usize * w + x as usize;
            alpha[i] = alpha[i].max(cover);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::novelty::model::{save_model, AeConfig, ModelFile};

    fn textured(w: usize, h: usize, seed: u64) -> TrainImage {
        let mut rng = Rng::new(seed);
        let planar = (0..3 * w * h).map(|i| (60.0 + 40.0 * ((i % w) as f64 * 0.7).sin() + rng.range(0.0, 20.0)) as u8).collect();
        TrainImage { width: w, height: h, planar, time_s: None }
    }

    #[test]
    fn trimming_leaves_out_only_the_worst_pixels_outside_the_blobs() {
        // Two images of 10 pixels; image 0 has a blob on pixels 0–1 (with the highest loss,
        // which must still count), image 1 none.
        let loss = [9.0, 8.0, 0.1, 5.0, 0.2, 0.3, 4.0, 0.1, 0.1, 0.1, /* image 1 */ 0.1, 0.1, 7.0, 0.1, 0.1, 0.1, 0.1, 0.1, 6.0, 0.1];
        let mut target = [0.0f32; 20];
        target[0] = 1.0;
        target[1] = 1.0;
        // 25 % of image 0's 8 outside pixels (2: the losses 5 and 4), of image 1's 10 (2: 7 and 6).
        let keep = trim_weights(&loss, &target, 10, 0.25);
        let dropped: Vec<usize> = (0..20).filter(|&i| keep[i] == 0.0).collect();
        assert_eq!(dropped, vec![3, 6, 12, 18]);
        assert!(trim_weights(&loss, &target, 10, 0.0).iter().all(|&k| k == 1.0));
        assert!(trim_weights(&loss, &target, 10, 0.05).iter().all(|&k| k == 1.0), "less than one pixel an image: none left out");
    }

    #[test]
    fn blobs_change_the_picture_only_around_their_mask_and_repeat_with_the_seed() {
        let (w, h) = (96, 80);
        let (img, donor) = (textured(w, h, 1), textured(w, h, 2));
        let mut marked = 0;
        for seed in 0..40 {
            let (out, mask) = paste_blobs(&img, &donor, &mut Rng::new(seed));
            assert_eq!((out.planar.clone(), mask.clone()), {
                let (o, m) = paste_blobs(&img, &donor, &mut Rng::new(seed));
                (o.planar, m)
            });
            marked += mask.iter().any(|&m| m > 0.0) as usize;
            // A changed pixel lies within two pixels of the mask (the soft edge).
            for y in 0..h {
                for x in 0..w {
                    let i = y * w + x;
                    let changed = (0..3).any(|c| out.planar[c * w * h + i] != img.planar[c * w * h + i]);
                    if changed {
                        let near = (y.saturating_sub(2)..(y + 3).min(h))
                            .any(|yy| (x.saturating_sub(2)..(x + 3).min(w)).any(|xx| mask[yy * w + xx] > 0.0));
                        assert!(near, "seed {seed}: pixel ({x}, {y}) changed away from the mask");
                    }
                }
            }
        }
        assert!(marked >= 36, "only {marked} of 40 draws marked any pixel");
    }

    /// A 32×32 standardising cAE with fresh weights: its config and tensors.
    fn tiny_autoencoder(dev: &Device) -> (AeConfig, HashMap<String, Tensor>) {
        let ae = AeConfig { width: 32, height: 32, normalise: true, ..AeConfig::cae_model1() };
        let vm = VarMap::new();
        crate::novelty::model::Autoencoder::new(ae.clone(), VarBuilder::from_varmap(&vm, DType::F32, dev)).unwrap();
        let tensors = vm.data().lock().unwrap().iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
        (ae, tensors)
    }

    #[test]
    fn a_model_file_keeps_its_critic() {
        let dev = Device::Cpu;
        let (ae, mut tensors) = tiny_autoencoder(&dev);
        let cc = CriticConfig { filters: vec![4, 6, 8] };
        let cvm = VarMap::new();
        let critic = Critic::new(cc.clone(), VarBuilder::from_varmap(&cvm, DType::F32, &dev)).unwrap();
        tensors.extend(cvm.data().lock().unwrap().iter().map(|(k, v)| (format!("{CRITIC_PREFIX}.{k}"), v.as_tensor().clone())));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        save_model(&path, &ModelFile { config: ae, detector: None, critic: Some(cc), tensors }, false).unwrap();
        let det = crate::novelty::infer::Detector::load(&path).unwrap();
        assert!(det.critic.is_some(), "the critic loads with the model");
        let loaded = Critic::from_tensors(det.file.critic.as_ref().unwrap(), &det.file.tensors, &dev).unwrap();
        let img = textured(32, 32, 3);
        let x: Vec<f32> = img.to_unit().collect();
        let y: Vec<f32> = x.iter().map(|v| v * 0.9 + 0.05).collect();
        let want = critic.probabilities(&[&x], &[&y], 32, 32, &dev).unwrap();
        assert_eq!(loaded.probabilities(&[&x], &[&y], 32, 32, &dev).unwrap(), want);
        // The detector's difference map is that probability × 100.
        let map = det.difference_maps(&[&img]).unwrap().remove(0);
        assert_eq!((map.width, map.height), (32, 32));
        assert!(map.data.iter().all(|v| (0.0..=100.0).contains(v)));
        let rec = det.fast.forward_batch(&[&x]).remove(0);
        let of_rec = critic.probabilities(&[&x], &[&rec], 32, 32, &dev).unwrap().remove(0);
        assert!(map.data.iter().zip(&of_rec).all(|(m, p)| (m - 100.0 * p).abs() < 1e-3), "the fast path's map is the candle critic's");
        // A self-fit puts new autoencoder weights in place: the critic stays (it used to be
        // dropped with the rest of the file when the fitted detector was rebuilt).
        let mut det = det;
        let ae_only: HashMap<String, Tensor> =
            det.file.tensors.iter().filter(|(k, _)| !k.starts_with(CRITIC_PREFIX)).map(|(k, v)| (k.clone(), (v * 0.5).unwrap())).collect();
        det.replace_autoencoder(ae_only).unwrap();
        assert!(det.critic.is_some());
        let kept = Critic::from_tensors(det.file.critic.as_ref().unwrap(), &det.file.tensors, &dev).unwrap();
        assert_eq!(kept.probabilities(&[&x], &[&y], 32, 32, &dev).unwrap(), want);
        assert!(det.file.tensors.keys().any(|k| k.starts_with(CRITIC_PREFIX)));
        assert_ne!(det.difference_maps(&[&img]).unwrap().remove(0).data, map.data, "the new autoencoder is used");
        // A critic of more levels than the model's size can halve is refused when the file
        // loads (its fast path would have panicked on the first frame).
        let deep = CriticConfig { filters: vec![4; 7] };
        let dvm = VarMap::new();
        Critic::new(deep.clone(), VarBuilder::from_varmap(&dvm, DType::F32, &dev)).unwrap();
        let mut tensors: HashMap<String, Tensor> =
            det.file.tensors.iter().filter(|(k, _)| !k.starts_with(CRITIC_PREFIX)).map(|(k, v)| (k.clone(), v.clone())).collect();
        tensors.extend(dvm.data().lock().unwrap().iter().map(|(k, v)| (format!("{CRITIC_PREFIX}.{k}"), v.as_tensor().clone())));
        let bad = dir.path().join("deep.safetensors");
        save_model(&bad, &ModelFile { config: det.file.config.clone(), detector: None, critic: Some(deep), tensors }, false).unwrap();
        let err = crate::novelty::infer::Detector::load(&bad).err().expect("refused").to_string();
        assert!(err.contains("deep.safetensors") && err.contains("do not fit"), "{err}");
    }

    #[test]
    fn the_fast_critic_gives_the_candle_critic_s_probabilities() {
        let dev = Device::Cpu;
        // Three levels (the picture halves three times), wide enough that the full-resolution
        // layers take several row strips.
        let (w, h) = (208, 48);
        let cc = CriticConfig { filters: vec![12, 16, 20, 24] };
        let vm = VarMap::new();
        let critic = Critic::new(cc.clone(), VarBuilder::from_varmap(&vm, DType::F32, &dev)).unwrap();
        crate::rng::seed_vars(&vm, 5).unwrap();
        let tensors: HashMap<String, Tensor> =
            vm.data().lock().unwrap().iter().map(|(k, v)| (format!("{CRITIC_PREFIX}.{k}"), v.as_tensor().clone())).collect();
        let fast = crate::novelty::fast::FastCritic::new(&cc.filters, &tensors, CRITIC_PREFIX).unwrap();
        let mut rng = Rng::new(9);
        let xs: Vec<Vec<f32>> = (0..3).map(|_| (0..3 * w * h).map(|_| rng.f64() as f32).collect()).collect();
        let ys: Vec<Vec<f32>> =
            xs.iter().map(|x| x.iter().map(|&v| (v + 0.2 * (rng.f64() as f32 - 0.5)).clamp(0.0, 1.0)).collect()).collect();
        let xr: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
        let yr: Vec<&[f32]> = ys.iter().map(|v| v.as_slice()).collect();
        let reference = critic.probabilities(&xr, &yr, w, h, &dev).unwrap();
        let inputs: Vec<Vec<f32>> = xs.iter().zip(&ys).map(|(x, y)| critic_planes(x, y, w * h)).collect();
        let got = fast.probabilities_batch(&inputs, w, h);
        let mut worst = 0.0f32;
        for (a, b) in reference.iter().zip(&got) {
            assert_eq!(a.len(), b.len());
            for (p, q) in a.iter().zip(b) {
                worst = worst.max((p - q).abs());
            }
        }
        // Probabilities spread over the range (the comparison is not of constants).
        let spread = reference[0].iter().fold((1.0f32, 0.0f32), |(lo, hi), &p| (lo.min(p), hi.max(p)));
        assert!(spread.1 - spread.0 > 0.05, "{spread:?}");
        assert!(worst < 1e-5, "largest difference {worst}");
        // Levels that do not halve the picture evenly are refused before any scoring.
        assert!(cc.check_size(w, h).is_ok());
        assert!(CriticConfig { filters: vec![4; 6] }.check_size(w, h).unwrap_err().contains("divisible by 32"));
        assert!(CriticConfig { filters: vec![4; 80] }.check_size(w, h).is_err());
        // A file missing a layer is an error, not a panic.
        let mut short = tensors.clone();
        short.remove(&format!("{CRITIC_PREFIX}.up.1.weight"));
        assert!(crate::novelty::fast::FastCritic::new(&cc.filters, &short, CRITIC_PREFIX).is_err());
    }

    #[test]
    fn training_lowers_the_critic_s_loss_from_seeded_weights() {
        let dev = Device::Cpu;
        let (ae, tensors) = tiny_autoencoder(&dev);
        let fast = FastAe::new(&ae, &tensors).unwrap();
        let images: Vec<TrainImage> = (0..16).map(|s| textured(32, 32, s)).collect();
        let tc =
            CriticTrainConfig { lr: 3e-3, batch: 8, budget: Duration::from_secs(120), max_steps: Some(60), ..CriticTrainConfig::default() };
        let run =
            || train_critic(&fast, &CriticConfig { filters: vec![6, 8, 8] }, &images, None, &tc, &dev, &Progress::hidden()).unwrap().1;
        let report = run();
        assert_eq!(report.steps, 60);
        let (first, last) = (report.loss[0], *report.loss.last().unwrap());
        assert!(last < 0.92 * first, "loss {first:.3} -> {last:.3}");
        // The initial weights come from the seed (with candle's unseeded initialisation the
        // first tenth's loss ranged 1.44-1.55 here and the drop from 13 to over 20 %). Later
        // steps still differ in the last digits from run to run (not traced).
        let again = run();
        assert!((again.loss[0] - first).abs() < 0.01, "first tenth {first:.4} then {:.4}", again.loss[0]);
    }
}

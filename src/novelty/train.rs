//! Training an autoencoder on normal footage: Adam, mini-batches, a held-out split, early
//! stopping, and an optional trimmed loss (drop the worst-reconstructed fraction of each batch)
//! that makes fitting on unlabelled footage robust to the few frames with objects.

use std::time::{Duration, Instant};

use candle_core::{DType, Device, Tensor};
use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarBuilder, VarMap};
use serde::Serialize;

use super::fast::FastAe;
use super::loss::{best_first, kept_indices, trimmed_count, Loss, LossKind};
use super::model::{AeConfig, Autoencoder, ModelFile};
use super::{NoveltyError, TrainImage};
use crate::progress::Progress;
use crate::rng::Rng;

/// How to train.
#[derive(Clone, Debug)]
pub struct TrainConfig {
    pub loss: LossKind,
    pub lr: f64,
    pub batch: usize,
    pub max_epochs: usize,
    /// Early stopping: stop after `patience` epochs without a validation improvement of at
    /// least `min_delta`.
    pub patience: usize,
    pub min_delta: f64,
    /// Fraction of images held out for validation.
    pub val_fraction: f64,
    /// Fraction of each batch (the worst reconstructed) left out of the gradient.
    pub trim: f64,
    /// Stop after this much wall time, whatever the epoch.
    pub budget: Option<Duration>,
    /// Stop after this many optimiser steps.
    pub max_steps: Option<usize>,
    pub seed: u64,
}

impl Default for TrainConfig {
    /// The thesis's settings (Table 4.3): Adam, lr 1e-4, batch 4, up to 200 epochs, early
    /// stopping min_delta 1e-4 patience 20; a 20 % validation split.
    fn default() -> Self {
        TrainConfig {
            loss: LossKind::SsimMse,
            lr: 1e-4,
            batch: 4,
            max_epochs: 200,
            patience: 20,
            min_delta: 1e-4,
            val_fraction: 0.2,
            trim: 0.0,
            budget: None,
            max_steps: None,
            seed: 1,
        }
    }
}

/// What training did.
#[derive(Clone, Debug, Serialize)]
pub struct TrainReport {
    pub model: String,
    pub loss: String,
    pub train_images: usize,
    pub val_images: usize,
    pub epochs: usize,
    pub steps: usize,
    pub best_epoch: usize,
    pub best_val_loss: f64,
    pub train_loss: Vec<f64>,
    pub val_loss: Vec<f64>,
    pub stopped_by: String,
    pub seconds: f64,
    /// The SSIM+MSE normalisation scales (1 − SSIM, MSE) fixed on the first batch.
    pub loss_scales: Option<(f64, f64)>,
}

/// Stacks images into an NCHW f32 batch in [0, 1].
pub fn batch_tensor(images: &[&TrainImage], device: &Device) -> candle_core::Result<Tensor> {
    let (w, h) = (images[0].width, images[0].height);
    let mut data = Vec::with_capacity(images.len() * 3 * w * h);
    for img in images {
        data.extend(img.to_unit());
    }
    Tensor::from_vec(data, (images.len(), 3, h, w), device)
}

fn trimmed_mean(per_sample: &Tensor, trim: f64) -> candle_core::Result<Tensor> {
    let n = per_sample.dim(0)?;
    if trimmed_count(n, trim) == n {
        return per_sample.mean_all();
    }
    let values = per_sample.to_dtype(DType::F32)?.to_vec1::<f32>()?;
    let idx: Vec<u32> = best_first(&values, trim).into_iter().map(|i| i as u32).collect();
    let len = idx.len();
    let keep = Tensor::from_vec(idx, len, per_sample.device())?;
    per_sample.index_select(&keep, 0)?.mean_all()
}

/// One optimiser step on a batch through candle's graph (the dense models; the convolutional
/// ones take [`super::backprop::step`], the same step without a graph), one image at a time:
/// the images the trimmed loss keeps are
/// found from the current weights without a graph (the fast path, as validation does), then
/// each kept image's share of the loss is taken forward and back alone and the gradients are
/// summed. The same step as the whole batch's trimmed mean at once (up to the order of float
/// sums), with a quarter of the graph alive at a time: a batch of four at 224×224 held 320 MB
/// of activations and gradients, most of a review's peak memory. Returns the batch's loss.
#[allow(clippy::too_many_arguments)]
fn sample_by_sample_step(
    model: &Autoencoder,
    varmap: &VarMap,
    config: &AeConfig,
    loss: &mut Loss,
    opt: &mut AdamW,
    imgs: &[&TrainImage],
    trim: f64,
    device: &Device,
) -> Result<f64, NoveltyError> {
    let c = NoveltyError::Candle;
    let keep: Vec<usize> = if trimmed_count(imgs.len(), trim) < imgs.len() {
        let tensors: std::collections::HashMap<String, Tensor> =
            varmap.data().lock().expect("varmap").iter().map(|(k, v)| (k.clone(), v.as_tensor().detach())).collect();
        let fast = FastAe::new(config, &tensors)?;
        let xs: Vec<Vec<f32>> = imgs.iter().map(|i| i.to_unit().collect()).collect();
        let refs: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
        let x = batch_tensor(imgs, device).map_err(c)?;
        let y = Tensor::from_vec(fast.forward_batch(&refs).concat(), x.shape(), device).map_err(c)?;
        let per = loss.per_sample(&x, &y).map_err(c)?.to_dtype(DType::F32).map_err(c)?.to_vec1::<f32>().map_err(c)?;
        kept_indices(&per, trim)
    } else {
        (0..imgs.len()).collect()
    };
    let share = 1.0 / keep.len() as f64;
    let vars = varmap.all_vars();
    let mut total: Option<candle_core::backprop::GradStore> = None;
    let mut sum = 0.0;
    for &i in &keep {
        let x = batch_tensor(&imgs[i..=i], device).map_err(c)?;
        let y = model.forward(&x).map_err(c)?;
        let l = loss.per_sample(&x, &y).map_err(c)?.mean_all().map_err(c)?.affine(share, 0.0).map_err(c)?;
        sum += l.to_dtype(DType::F64).map_err(c)?.to_scalar::<f64>().map_err(c)?;
        let grads = l.backward().map_err(c)?;
        match total.as_mut() {
            None => total = Some(grads),
            Some(t) => {
                for v in &vars {
                    if let Some(g) = grads.get(v.as_tensor()) {
                        let acc = match t.get(v.as_tensor()) {
                            Some(prev) => (prev + g).map_err(c)?,
                            None => g.clone(),
                        };
                        t.insert(v.as_tensor(), acc);
                    }
                }
            }
        }
    }
    if let Some(t) = total {
        opt.step(&t).map_err(c)?;
    }
    Ok(sum)
}

/// Trains `config` on `images` (all of the model's input size), starting from `init` when
/// given. Returns the best weights (lowest validation loss) and a report.
pub fn train(
    config: &AeConfig,
    images: &[TrainImage],
    init: Option<&ModelFile>,
    tc: &TrainConfig,
    device: &Device,
    progress: &Progress,
) -> Result<(std::collections::HashMap<String, Tensor>, TrainReport), NoveltyError> {
    let c = NoveltyError::Candle;
    if images.len() < 2 {
        return Err(NoveltyError::Data(format!("{} training images; at least 2 are needed", images.len())));
    }
    if let Some(bad) = images.iter().find(|i| i.width != config.width || i.height != config.height) {
        return Err(NoveltyError::Data(format!("image {}x{}, model input {}x{}", bad.width, bad.height, config.width, config.height)));
    }
    if let Some(init) = init {
        if !config.takes_weights_of(&init.config) {
            return Err(NoveltyError::Data(format!("initial weights are a {}, not a {}", init.config.describe(), config.describe())));
        }
    }
    let started = Instant::now();
    let mut rng = Rng::new(tc.seed);
    let mut order: Vec<usize> = (0..images.len()).collect();
    rng.shuffle(&mut order);
    let n_val = ((images.len() as f64 * tc.val_fraction).round() as usize).clamp(1, images.len() - 1);
    let (val_idx, train_idx) = order.split_at(n_val);
    let mut train_idx = train_idx.to_vec();

    let mut varmap = VarMap::new();
    let vb = VarBuilder::from_varmap(&varmap, DType::F32, device);
    let model = Autoencoder::new(config.clone(), vb).map_err(c)?;
    if let Some(init) = init {
        for (name, var) in varmap.data().lock().expect("varmap").iter() {
            if let Some(t) = init.tensors.get(name) {
                var.set(t).map_err(c)?;
            }
        }
    }
    let _ = &mut varmap;
    let params = ParamsAdamW { lr: tc.lr, beta1: 0.9, beta2: 0.999, eps: 1e-7, weight_decay: 0.0 };
    let mut opt = AdamW::new(varmap.all_vars(), params).map_err(c)?;
    let mut loss = Loss::new(tc.loss, device).map_err(c)?;

    let batches_per_epoch = train_idx.len().div_ceil(tc.batch);
    progress.set_length((batches_per_epoch * tc.max_epochs) as u64);
    let mut report = TrainReport {
        model: config.describe(),
        loss: tc.loss.name().into(),
        train_images: train_idx.len(),
        val_images: val_idx.len(),
        epochs: 0,
        steps: 0,
        best_epoch: 0,
        best_val_loss: f64::INFINITY,
        train_loss: Vec::new(),
        val_loss: Vec::new(),
        stopped_by: "max epochs".into(),
        seconds: 0.0,
        loss_scales: None,
    };
    let snapshot = |vm: &VarMap| -> std::collections::HashMap<String, Tensor> {
        vm.data().lock().expect("varmap").iter().map(|(k, v)| (k.clone(), v.as_tensor().copy().expect("copy"))).collect()
    };
    let mut best = snapshot(&varmap);
    let mut since_best = 0;
    'epochs: for epoch in 0..tc.max_epochs {
        rng.shuffle(&mut train_idx);
        let mut sum = 0.0;
        let mut count = 0;
        for chunk in train_idx.chunks(tc.batch) {
            let imgs: Vec<&TrainImage> = chunk.iter().map(|&i| &images[i]).collect();
            sum += if super::backprop::supports(config) {
                super::backprop::step(config, &varmap, &mut loss, &mut opt, &imgs, tc.trim, report.steps as u64 + 1, device)?
            } else {
                sample_by_sample_step(&model, &varmap, config, &mut loss, &mut opt, &imgs, tc.trim, device)?
            };
            count += 1;
            report.steps += 1;
            progress.inc(1);
            let over_budget = tc.budget.is_some_and(|b| started.elapsed() >= b);
            let over_steps = tc.max_steps.is_some_and(|m| report.steps >= m);
            if over_budget || over_steps {
                report.stopped_by = if over_budget { "time budget".into() } else { "step limit".into() };
                report.train_loss.push(sum / count as f64);
                report.epochs = epoch + 1;
                let v = validate(&varmap, config, &mut loss, images, val_idx, tc, device)?;
                report.val_loss.push(v);
                if v < report.best_val_loss {
                    report.best_val_loss = v;
                    report.best_epoch = epoch + 1;
                    best = snapshot(&varmap);
                }
                break 'epochs;
            }
        }
        report.train_loss.push(sum / count.max(1) as f64);
        let v = validate(&varmap, config, &mut loss, images, val_idx, tc, device)?;
        report.val_loss.push(v);
        report.epochs = epoch + 1;
        progress.set_message(format!("epoch {} val {v:.5}", epoch + 1));
        if v < report.best_val_loss - tc.min_delta {
            report.best_val_loss = v;
            report.best_epoch = epoch + 1;
            best = snapshot(&varmap);
            since_best = 0;
        } else {
            if v < report.best_val_loss {
                report.best_val_loss = v;
                report.best_epoch = epoch + 1;
                best = snapshot(&varmap);
            }
            since_best += 1;
            if since_best >= tc.patience {
                report.stopped_by = "early stopping".into();
                break;
            }
        }
    }
    report.seconds = started.elapsed().as_secs_f64();
    report.loss_scales = loss.scales();
    Ok((best, report))
}

/// Validation loss, reconstructions from the fast path (the same outputs as the candle model,
/// several times faster: validation would otherwise take a good part of a short fit's budget).
fn validate(
    vm: &VarMap,
    config: &AeConfig,
    loss: &mut Loss,
    images: &[TrainImage],
    idx: &[usize],
    tc: &TrainConfig,
    device: &Device,
) -> Result<f64, NoveltyError> {
    let c = NoveltyError::Candle;
    let tensors: std::collections::HashMap<String, Tensor> =
        vm.data().lock().expect("varmap").iter().map(|(k, v)| (k.clone(), v.as_tensor().clone())).collect();
    let fast = FastAe::new(config, &tensors)?;
    let mut sum = 0.0;
    let mut n = 0;
    for chunk in idx.chunks(tc.batch.max(16)) {
        let imgs: Vec<&TrainImage> = chunk.iter().map(|&i| &images[i]).collect();
        let x = batch_tensor(&imgs, device).map_err(c)?;
        let xs: Vec<Vec<f32>> = imgs.iter().map(|i| i.to_unit().collect()).collect();
        let refs: Vec<&[f32]> = xs.iter().map(|v| v.as_slice()).collect();
        let ys: Vec<f32> = fast.forward_batch(&refs).concat();
        let y = Tensor::from_vec(ys, x.shape(), device).map_err(c)?;
        let per = loss.per_sample(&x, &y).map_err(c)?;
        let l = trimmed_mean(&per, tc.trim).map_err(c)?;
        sum += l.to_dtype(DType::F64).map_err(c)?.to_scalar::<f64>().map_err(c)? * chunk.len() as f64;
        n += chunk.len();
    }
    Ok(sum / n.max(1) as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn images(n: u32, size: usize) -> Vec<TrainImage> {
        (0..n)
            .map(|k| {
                let planar = (0..3 * size * size)
                    .map(|i| ((((i as u32) * (7 + k) + (i as u32 / 37) * 13) % 97) as u8).wrapping_add(if k == 3 { 120 } else { 40 }))
                    .collect();
                TrainImage { width: size, height: size, planar, time_s: None }
            })
            .collect()
    }

    /// The hand-worked step's loss and gradients (`ours`: by variable name, and the loss) are
    /// candle's autograd's (`l` and its `theirs`), every variable having one.
    fn assert_autograd_s(
        varmap: &VarMap,
        l: &Tensor,
        theirs: &candle_core::backprop::GradStore,
        (ours, value): (&std::collections::HashMap<String, Vec<f32>>, f64),
        what: &str,
    ) {
        let want = l.to_scalar::<f32>().unwrap() as f64;
        assert!((value - want).abs() < 1e-4 * want.abs().max(1.0), "{what}: loss {value} against {want}");
        let data = varmap.data().lock().unwrap();
        assert_eq!(ours.len(), data.len(), "{what}: every variable has a gradient");
        for (name, var) in data.iter() {
            let t: Vec<f32> = theirs.get(var.as_tensor()).unwrap().flatten_all().unwrap().to_vec1().unwrap();
            let scale = t.iter().fold(0f32, |m, v| m.max(v.abs())).max(1e-8);
            let worst = ours[name].iter().zip(&t).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
            assert!(worst <= 2e-3 * scale, "{what}, {name}: largest difference {worst} of {scale}");
        }
    }

    /// The gradients worked out by hand are candle's autograd's for the same trimmed batch loss,
    /// for each loss, with and without per-frame standardisation, and the same images are left out.
    #[test]
    fn hand_gradients_are_candle_s_for_every_loss_and_output() {
        let device = Device::Cpu;
        let imgs = images(4, 32);
        let refs: Vec<&TrainImage> = imgs.iter().collect();
        for normalise in [true, false] {
            for kind in [LossKind::SsimMse, LossKind::Ssim, LossKind::Mse] {
                let config = AeConfig { width: 32, height: 32, normalise, ..AeConfig::cae_model1() };
                let varmap = VarMap::new();
                let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
                let model = Autoencoder::new(config.clone(), vb).unwrap();
                crate::rng::seed_vars(&varmap, 5).unwrap();
                let mut theirs_loss = Loss::new(kind, &device).unwrap();
                let x = batch_tensor(&refs, &device).unwrap();
                let l = trimmed_mean(&theirs_loss.per_sample(&x, &model.forward(&x).unwrap()).unwrap(), 0.25).unwrap();
                let theirs = l.backward().unwrap();
                let mut ours_loss = Loss::new(kind, &device).unwrap();
                let (ours, value) = crate::novelty::backprop::gradients(&config, &varmap, &mut ours_loss, &refs, 0.25, 1).unwrap();
                assert_autograd_s(&varmap, &l, &theirs, (&ours, value), &format!("{kind:?} normalise {normalise}"));
            }
        }
    }

    /// An inpainting model's step: the input has one part of a fresh split of blocks hidden,
    /// the loss is against the whole frame; the hand-worked gradients are candle's autograd's for
    /// that (without standardisation, whose statistics candle's model would take of the hidden
    /// input, where the fast path and the step take the whole frame's).
    #[test]
    fn an_inpainting_step_learns_each_hidden_block_from_the_whole_frame() {
        use crate::novelty::inpaint::{fill_of, hide, parts_of, training_mask};
        let device = Device::Cpu;
        let imgs = images(4, 32);
        let refs: Vec<&TrainImage> = imgs.iter().collect();
        let inp = crate::novelty::config::Inpaint { block: 8, parts: 3 };
        let config = AeConfig { width: 32, height: 32, inpaint: Some(inp), ..AeConfig::cae_model1() };
        let varmap = VarMap::new();
        let model = Autoencoder::new(config.clone(), VarBuilder::from_varmap(&varmap, DType::F32, &device)).unwrap();
        crate::rng::seed_vars(&varmap, 5).unwrap();
        let step = 7;
        let hidden: Vec<f32> = refs
            .iter()
            .enumerate()
            .flat_map(|(i, img)| {
                let x: Vec<f32> = img.to_unit().collect();
                let (seed, part) = training_mask(&inp, step, i);
                hide(&x, &parts_of(&inp, 32, 32, seed), part, fill_of(&crate::novelty::gemm::channel_stats(&x)))
            })
            .collect();
        let x = batch_tensor(&refs, &device).unwrap();
        let xh = Tensor::from_vec(hidden, x.shape(), &device).unwrap();
        assert!((&x - &xh).unwrap().abs().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() > 1.0, "something is hidden");
        let mut theirs_loss = Loss::new(LossKind::SsimMse, &device).unwrap();
        let l = trimmed_mean(&theirs_loss.per_sample(&x, &model.forward(&xh).unwrap()).unwrap(), 0.25).unwrap();
        let theirs = l.backward().unwrap();
        let mut ours_loss = Loss::new(LossKind::SsimMse, &device).unwrap();
        let (ours, value) = crate::novelty::backprop::gradients(&config, &varmap, &mut ours_loss, &refs, 0.25, step).unwrap();
        assert_autograd_s(&varmap, &l, &theirs, (&ours, value), "inpainting");
    }

    /// Training image by image takes the same step as the whole batch's trimmed mean at once
    /// (up to float rounding), leaving out the same worst image; it only holds less at a time.
    #[test]
    fn a_step_image_by_image_is_the_batch_s_trimmed_step() {
        let config = AeConfig { width: 32, height: 32, normalise: true, ..AeConfig::cae_model1() };
        let device = Device::Cpu;
        let images: Vec<TrainImage> = (0..4u32)
            .map(|k| {
                let planar =
                    (0..3 * 32 * 32u32).map(|i| (((i * (7 + k)) % 97) as u8).wrapping_add(if k == 3 { 120 } else { 40 })).collect();
                TrainImage { width: 32, height: 32, planar, time_s: None }
            })
            .collect();
        let refs: Vec<&TrainImage> = images.iter().collect();
        let start = |seed: u64| {
            let varmap = VarMap::new();
            let vb = VarBuilder::from_varmap(&varmap, DType::F32, &device);
            let model = Autoencoder::new(config.clone(), vb).unwrap();
            crate::rng::seed_vars(&varmap, seed).unwrap();
            let params = ParamsAdamW { lr: 1e-3, beta1: 0.9, beta2: 0.999, eps: 1e-7, weight_decay: 0.0 };
            let opt = AdamW::new(varmap.all_vars(), params).unwrap();
            (varmap, model, opt)
        };
        let mut loss = Loss::new(LossKind::SsimMse, &device).unwrap();
        let (vm_a, model_a, mut opt_a) = start(3);
        let x = batch_tensor(&refs, &device).unwrap();
        let l = trimmed_mean(&loss.per_sample(&x, &model_a.forward(&x).unwrap()).unwrap(), 0.25).unwrap();
        opt_a.backward_step(&l).unwrap();
        let (vm_b, model_b, mut opt_b) = start(3);
        let lb = sample_by_sample_step(&model_b, &vm_b, &config, &mut loss, &mut opt_b, &refs, 0.25, &device).unwrap();
        assert!((lb - l.to_scalar::<f32>().unwrap() as f64).abs() < 1e-5, "{lb} against {l}");
        let (a, b) = (vm_a.data().lock().unwrap(), vm_b.data().lock().unwrap());
        for (name, va) in a.iter() {
            let d = (va.as_tensor() - b[name].as_tensor()).unwrap().abs().unwrap().max_all().unwrap().to_scalar::<f32>().unwrap();
            assert!(d < 1e-5, "{name}: {d}");
        }
    }
}

//! Reconstruction losses, computed in candle so that they train: MSE, SSIM (11×11 Gaussian
//! window, σ = 1.5) and SSIM+MSE with both terms normalised.
//!
//! The Gaussian window is separable, so SSIM's five blurs are computed as two matrix products
//! with banded matrices, G_h · X · G_wᵀ, rows renormalised at the borders. On CPU this is ~20×
//! faster to train than the depthwise 11×11 convolution (whose backward pass candle runs as a
//! direct transposed convolution: 4.8 of 5.6 s per batch-4 step at 224×224, measured), and it
//! equals that convolution away from the borders (a test checks it).

use candle_core::{DType, Device, Result, Tensor, D};
use serde::{Deserialize, Serialize};

/// Which loss to train with.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum LossKind {
    Mse,
    Ssim,
    /// SSIM and MSE, each divided by its value on the first batch.
    #[value(name = "ssim+mse", alias = "ssim-mse", alias = "mse+ssim")]
    SsimMse,
}

impl LossKind {
    pub fn parse(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().as_str() {
            "mse" => Ok(LossKind::Mse),
            "ssim" => Ok(LossKind::Ssim),
            "ssim+mse" | "ssim-mse" | "mse+ssim" => Ok(LossKind::SsimMse),
            other => Err(format!("unknown loss '{other}' (mse, ssim, ssim+mse)")),
        }
    }

    pub fn name(&self) -> &'static str {
        match self {
            LossKind::Mse => "mse",
            LossKind::Ssim => "ssim",
            LossKind::SsimMse => "ssim+mse",
        }
    }
}

const WINDOW: usize = 11;
const SIGMA: f64 = 1.5;
pub const C1: f64 = 0.01 * 0.01;
pub const C2: f64 = 0.03 * 0.03;

/// The depthwise Gaussian window, shape (channels, 1, 11, 11).
pub fn gaussian_window(channels: usize, device: &Device) -> Result<Tensor> {
    let half = (WINDOW / 2) as f64;
    let g: Vec<f64> = (0..WINDOW).map(|i| (-((i as f64 - half).powi(2)) / (2.0 * SIGMA * SIGMA)).exp()).collect();
    let sum: f64 = g.iter().sum();
    let mut w = Vec::with_capacity(channels * WINDOW * WINDOW);
    for _ in 0..channels {
        for a in &g {
            for b in &g {
                w.push((a * b / (sum * sum)) as f32);
            }
        }
    }
    Tensor::from_vec(w, (channels, 1, WINDOW, WINDOW), device)
}

/// For each of `n` positions, the first position and the weights of the 1-D Gaussian centred
/// on it, renormalised where it is cut by the border: the rows of [`gaussian_band`].
pub fn band_taps(n: usize) -> Vec<(usize, Vec<f32>)> {
    let half = (WINDOW / 2) as isize;
    let g: Vec<f64> = (0..WINDOW).map(|i| (-(((i as isize - half) as f64).powi(2)) / (2.0 * SIGMA * SIGMA)).exp()).collect();
    (0..n as isize)
        .map(|i| {
            let lo = (i - half).max(0);
            let hi = (i + half).min(n as isize - 1);
            let sum: f64 = (lo..=hi).map(|j| g[(j - i + half) as usize]).sum();
            (lo as usize, (lo..=hi).map(|j| (g[(j - i + half) as usize] / sum) as f32).collect())
        })
        .collect()
}

/// A banded n×n matrix whose row i holds the 1-D Gaussian centred on i (renormalised where it
/// is cut by the border).
pub fn gaussian_band(n: usize, device: &Device) -> Result<Tensor> {
    let mut m = vec![0f32; n * n];
    for (i, (lo, w)) in band_taps(n).into_iter().enumerate() {
        m[i * n + lo..i * n + lo + w.len()].copy_from_slice(&w);
    }
    Tensor::from_vec(m, (n, n), device)
}

/// Separable Gaussian blur of an NCHW tensor: G_h · X · G_wᵀ per channel.
fn blur(t: &Tensor, gh: &Tensor, gw_t: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = t.dims4()?;
    let flat = t.reshape((b * c, h, w))?;
    let rows = flat.broadcast_matmul(gw_t)?;
    gh.broadcast_matmul(&rows)?.reshape((b, c, h, w))
}

/// Per-sample SSIM (mean of the SSIM map over pixels and channels), shape (batch,).
pub fn ssim_per_sample(x: &Tensor, y: &Tensor, bands: &(Tensor, Tensor)) -> Result<Tensor> {
    let (gh, gw_t) = bands;
    let blur = |t: &Tensor| blur(t, gh, gw_t);
    let mx = blur(x)?;
    let my = blur(y)?;
    let mx2 = mx.sqr()?;
    let my2 = my.sqr()?;
    let mxy = (&mx * &my)?;
    let sx = (blur(&x.sqr()?)? - &mx2)?;
    let sy = (blur(&y.sqr()?)? - &my2)?;
    let sxy = (blur(&(x * y)?)? - &mxy)?;
    let num = ((mxy.affine(2.0, C1)?) * (sxy.affine(2.0, C2)?))?;
    let den = (((mx2 + my2)?.affine(1.0, C1)?) * ((sx + sy)?.affine(1.0, C2)?))?;
    (num / den)?.flatten_from(1)?.mean(D::Minus1)
}

/// Per-sample mean squared error, shape (batch,).
pub fn mse_per_sample(x: &Tensor, y: &Tensor) -> Result<Tensor> {
    (x - y)?.sqr()?.flatten_from(1)?.mean(D::Minus1)
}

/// A loss with its normalisation: for SSIM+MSE each term is divided by its value on the first
/// batch it sees, so that both weigh the same whatever their natural scales (MSE ≈ 1e-3,
/// 1 − SSIM ≈ 1e-1 on footage).
#[derive(Clone, Debug)]
pub struct Loss {
    pub kind: LossKind,
    device: Device,
    /// (G_h, G_wᵀ) for the last input size.
    bands: Option<((usize, usize), (Tensor, Tensor))>,
    scale: Option<(f64, f64)>,
}

impl Loss {
    pub fn new(kind: LossKind, device: &Device) -> Result<Self> {
        Ok(Loss { kind, device: device.clone(), bands: None, scale: None })
    }

    fn bands_for(&mut self, x: &Tensor) -> Result<(Tensor, Tensor)> {
        let (_, _, h, w) = x.dims4()?;
        match &self.bands {
            Some((size, b)) if *size == (h, w) => Ok(b.clone()),
            _ => {
                let b = (gaussian_band(h, &self.device)?, gaussian_band(w, &self.device)?.t()?.contiguous()?);
                self.bands = Some(((h, w), b.clone()));
                Ok(b)
            }
        }
    }

    /// The normalisation scales (1 − SSIM, MSE) in use, once fixed.
    pub fn scales(&self) -> Option<(f64, f64)> {
        self.scale
    }

    /// Fixes the normalisation scales (1 − SSIM, MSE) from a first batch's means, unless they
    /// are fixed already (as [`Loss::per_sample`] does on the first batch it sees). Returns the
    /// scales in use.
    pub fn fix_scales(&mut self, dssim_mean: f64, mse_mean: f64) -> (f64, f64) {
        *self.scale.get_or_insert((dssim_mean.max(1e-6), mse_mean.max(1e-8)))
    }

    pub fn with_scales(mut self, scales: (f64, f64)) -> Self {
        self.scale = Some(scales);
        self
    }

    /// Per-sample loss, shape (batch,), differentiable.
    pub fn per_sample(&mut self, input: &Tensor, recon: &Tensor) -> Result<Tensor> {
        match self.kind {
            LossKind::Mse => mse_per_sample(input, recon),
            LossKind::Ssim => {
                let bands = self.bands_for(input)?;
                ssim_per_sample(input, recon, &bands)?.affine(-1.0, 1.0)
            }
            LossKind::SsimMse => {
                let bands = self.bands_for(input)?;
                let dssim = ssim_per_sample(input, recon, &bands)?.affine(-1.0, 1.0)?;
                let mse = mse_per_sample(input, recon)?;
                let (s_ssim, s_mse) = match self.scale {
                    Some(s) => s,
                    None => {
                        let s = (
                            dssim.mean_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()?.max(1e-6),
                            mse.mean_all()?.to_dtype(DType::F64)?.to_scalar::<f64>()?.max(1e-8),
                        );
                        self.scale = Some(s);
                        s
                    }
                };
                dssim.affine(0.5 / s_ssim, 0.0)? + mse.affine(0.5 / s_mse, 0.0)?
            }
        }
    }
}

/// How many of `n` samples the trimmed loss keeps.
pub(super) fn trimmed_count(n: usize, trim: f64) -> usize {
    let drop = ((n as f64) * trim).floor() as usize;
    if drop == 0 || drop >= n {
        n
    } else {
        n - drop
    }
}

/// The samples a trimmed loss keeps, best first: all but the worst `trim` of them.
pub(super) fn best_first(per_sample: &[f32], trim: f64) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..per_sample.len()).collect();
    idx.sort_by(|&a, &b| per_sample[a].total_cmp(&per_sample[b]));
    idx.truncate(trimmed_count(per_sample.len(), trim));
    idx
}

/// The same samples in their own order.
pub(super) fn kept_indices(per_sample: &[f32], trim: f64) -> Vec<usize> {
    let mut idx = best_first(per_sample, trim);
    idx.sort_unstable();
    idx
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bands(h: usize, w: usize) -> (Tensor, Tensor) {
        let dev = Device::Cpu;
        (gaussian_band(h, &dev).unwrap(), gaussian_band(w, &dev).unwrap().t().unwrap().contiguous().unwrap())
    }

    /// Reference: the depthwise 11×11 convolution (padding 0) the separable form replaces.
    #[test]
    fn separable_blur_equals_the_depthwise_convolution_inside_the_border() {
        let dev = Device::Cpu;
        let window = gaussian_window(3, &dev).unwrap();
        let sum: f32 = window.get(0).unwrap().sum_all().unwrap().to_scalar().unwrap();
        assert!((sum - 1.0).abs() < 1e-5);
        let x = Tensor::rand(0f32, 1f32, (2, 3, 30, 26), &dev).unwrap();
        let conv = x.conv2d(&window, 0, 1, 1, 3).unwrap(); // (2, 3, 20, 16)
        let (gh, gw) = bands(30, 26);
        let sep = blur(&x, &gh, &gw).unwrap().narrow(2, 5, 20).unwrap().narrow(3, 5, 16).unwrap();
        let diff: f32 = (conv - sep).unwrap().abs().unwrap().max_all().unwrap().to_scalar().unwrap();
        assert!(diff < 1e-5, "{diff}");
    }

    #[test]
    fn ssim_of_an_image_with_itself_is_one_and_drops_with_noise() {
        let dev = Device::Cpu;
        let w = bands(32, 32);
        let x = Tensor::rand(0f32, 1f32, (2, 3, 32, 32), &dev).unwrap();
        let s = ssim_per_sample(&x, &x, &w).unwrap().to_vec1::<f32>().unwrap();
        assert!(s.iter().all(|v| (v - 1.0).abs() < 1e-4), "{s:?}");
        // Structure lost: a flat image against the same image with noise.
        let flat = Tensor::full(0.5f32, (2, 3, 32, 32), &dev).unwrap();
        let noise = Tensor::rand(-0.2f32, 0.2f32, (2, 3, 32, 32), &dev).unwrap();
        let y = (&flat + noise).unwrap();
        let s2 = ssim_per_sample(&flat, &y, &w).unwrap().to_vec1::<f32>().unwrap();
        assert!(s2.iter().all(|v| *v < 0.1), "{s2:?}");
    }

    /// Reference value: SSIM of a constant 0.5 image against 0.6 (means differ, no variance):
    /// (2·0.5·0.6 + C1) / (0.5² + 0.6² + C1) = 0.60010 / 0.61010.
    #[test]
    fn ssim_matches_the_closed_form_for_flat_images() {
        let dev = Device::Cpu;
        let w = bands(16, 16);
        let x = Tensor::full(0.5f32, (1, 3, 16, 16), &dev).unwrap();
        let y = Tensor::full(0.6f32, (1, 3, 16, 16), &dev).unwrap();
        let s = ssim_per_sample(&x, &y, &w).unwrap().to_vec1::<f32>().unwrap()[0];
        let want = (2.0 * 0.5 * 0.6 + C1) / (0.25 + 0.36 + C1);
        assert!((s as f64 - want).abs() < 1e-4, "{s} vs {want}");
    }

    #[test]
    fn combined_loss_weighs_both_terms_equally_on_the_first_batch() {
        let dev = Device::Cpu;
        let x = Tensor::rand(0f32, 1f32, (4, 3, 24, 24), &dev).unwrap();
        let y = (&x * 0.9).unwrap();
        let mut l = Loss::new(LossKind::SsimMse, &dev).unwrap();
        let v: f32 = l.per_sample(&x, &y).unwrap().mean_all().unwrap().to_scalar().unwrap();
        assert!((v - 1.0).abs() < 1e-3, "normalised terms sum to 1 on the first batch: {v}");
        assert!(l.scales().is_some());
    }
}

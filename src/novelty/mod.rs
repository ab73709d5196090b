//! Novelty detection: an autoencoder learns what normal seabed and pipeline look like; what it
//! cannot reconstruct is novel, and the difference image gives a mask and boxes.

pub mod backprop;
pub mod bank;
pub mod config;
pub mod convop;
pub mod effnet;
pub mod fast;
pub mod gemm;
pub mod infer;
pub mod inpaint;
pub mod learned_difference;
pub mod loss;
pub mod mask;
pub mod model;
pub mod particles;
pub mod picture;
pub mod place_colour;
pub mod rarity;
pub mod selffit;
pub mod surround;
pub mod threshold;
pub mod train;

use std::path::PathBuf;

use crate::ingest::Frame;

/// Errors of the novelty stage.
#[derive(Debug, thiserror::Error)]
pub enum NoveltyError {
    #[error("{path}: {reason}")]
    Model { path: PathBuf, reason: String },
    /// candle failed (its error kept; shown once, in this message).
    #[error("neural network: {0}")]
    Candle(candle_core::Error),
    /// A model's weights are not what its architecture needs.
    #[error("model weights: {0}")]
    Weights(String),
    #[error("training data: {0}")]
    Data(String),
}

impl From<candle_core::Error> for NoveltyError {
    fn from(e: candle_core::Error) -> Self {
        NoveltyError::Candle(e)
    }
}

/// An image at the model's input size, planar RGB bytes (R plane, G plane, B plane).
#[derive(Clone, Debug)]
pub struct TrainImage {
    pub width: usize,
    pub height: usize,
    pub planar: Vec<u8>,
    /// When in its footage the image was seen (seconds), for a video's frames; None for stills
    /// and made-up images.
    pub time_s: Option<f64>,
}

impl TrainImage {
    /// A `w`×`h` picture seen at `time_s`, each pixel's RGB from `px(x, y)` (for tests).
    #[cfg(test)]
    pub(crate) fn painted(w: usize, h: usize, time_s: f64, px: impl Fn(usize, usize) -> [f32; 3]) -> Self {
        let mut planar = vec![0u8; 3 * w * h];
        for y in 0..h {
            for x in 0..w {
                for (c, v) in px(x, y).iter().enumerate() {
                    planar[c * w * h + y * w + x] = *v as u8;
                }
            }
        }
        TrainImage { width: w, height: h, planar, time_s: Some(time_s) }
    }

    /// The pixels as the model sees them: planar f32 in [0, 1].
    pub fn to_unit(&self) -> impl Iterator<Item = f32> + '_ {
        self.planar.iter().map(|&v| v as f32 * (1.0 / 255.0))
    }

    /// Converts a frame, resizing to `width`×`height` when its size differs. The filter is a
    /// tent whose width follows the scale (on a downscale it spans the source pixels each output
    /// pixel covers), as swscale's bilinear filter is: training frames come scaled by swscale,
    /// and a point-sampled resize would alias sand and specks into errors the model never saw.
    pub fn from_frame(frame: &Frame, width: usize, height: usize) -> Self {
        let (fw, fh) = (frame.width as usize, frame.height as usize);
        let mut planar = vec![0u8; 3 * width * height];
        let plane = width * height;
        if fw == width && fh == height {
            for i in 0..plane {
                for c in 0..3 {
                    planar[c * plane + i] = frame.rgb[i * 3 + c];
                }
            }
            return TrainImage { width, height, planar, time_s: Some(frame.time_s) };
        }
        let xs = tent_weights(fw, width);
        let ys = tent_weights(fh, height);
        // Horizontal pass into f32 rows (source rows × output width × 3), then vertical, whole
        // rows at a time (each tap's row added in tap order: the same sums as pixel by pixel).
        // A source row is taken as floats once, with room after its end, so that each tap
        // reads its pixel as four lanes (the fourth, the next pixel's red, is left unused).
        // Every output pixel gets the same number of taps, the ones past its own weighted zero
        // (adding 0 changes no sum: weights and pixels are not negative), so four output pixels
        // can go along together, their sums' chains of additions overlapping.
        let taps = xs.iter().map(|(_, w)| w.len()).max().unwrap_or(1);
        let mut weights = vec![0.0f32; width * taps];
        for ((_, w), dst) in xs.iter().zip(weights.chunks_exact_mut(taps)) {
            dst[..w.len()].copy_from_slice(w);
        }
        let starts: Vec<usize> = xs.iter().map(|(start, _)| 3 * start).collect();
        // (tmp has one float more: each output pixel is stored as its four lanes, the fourth
        // overwritten by the next pixel's red, the last row's by nothing.)
        let mut tmp = vec![0.0f32; fh * width * 3 + 1];
        let mut row = vec![0.0f32; (fw + taps) * 3 + 1];
        let lanes = |row: &[f32], at: usize| -> [f32; 4] { row[at..at + 4].try_into().expect("four lanes") };
        for (y, src) in frame.rgb.chunks_exact(fw * 3).enumerate() {
            for (r, &p) in row.iter_mut().zip(src) {
                *r = p as f32;
            }
            let dst = &mut tmp[y * width * 3..(y + 1) * width * 3 + 1];
            let blocks = weights.chunks_exact(4 * taps).zip(starts.chunks_exact(4));
            for (b, (w, at)) in blocks.enumerate() {
                let mut acc = [[0.0f32; 4]; 4];
                for k in 0..taps {
                    for (j, a) in acc.iter_mut().enumerate() {
                        let (wt, p) = (w[j * taps + k], lanes(&row, at[j] + 3 * k));
                        for (a, v) in a.iter_mut().zip(p) {
                            *a += wt * v;
                        }
                    }
                }
                for (j, a) in acc.iter().enumerate() {
                    dst[(4 * b + j) * 3..(4 * b + j) * 3 + 4].copy_from_slice(a);
                }
            }
            // The last outputs (fewer than four) one at a time.
            for x in width / 4 * 4..width {
                let mut acc = [0.0f32; 4];
                for k in 0..taps {
                    let (wt, p) = (weights[x * taps + k], lanes(&row, starts[x] + 3 * k));
                    for (a, v) in acc.iter_mut().zip(p) {
                        *a += wt * v;
                    }
                }
                dst[x * 3..x * 3 + 4].copy_from_slice(&acc);
            }
        }
        let mut acc = vec![0.0f32; width * 3];
        for (y, (start, w)) in ys.iter().enumerate() {
            acc.iter_mut().for_each(|a| *a = 0.0);
            for (k, &wt) in w.iter().enumerate() {
                let row = &tmp[(start + k) * width * 3..(start + k + 1) * width * 3];
                for (a, &p) in acc.iter_mut().zip(row) {
                    *a += wt * p;
                }
            }
            for (x, px) in acc.chunks_exact(3).enumerate() {
                for c in 0..3 {
                    planar[c * plane + y * width + x] = (px[c] + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
        TrainImage { width, height, planar, time_s: Some(frame.time_s) }
    }
}

/// For each of `dst` output samples along an axis of `src` input samples: the first input
/// sample and the normalised weights of a tent filter centred on the output sample, half-width
/// one output pixel in input units (at least one input pixel).
fn tent_weights(src: usize, dst: usize) -> Vec<(usize, Vec<f32>)> {
    let scale = src as f64 / dst as f64;
    let radius = scale.max(1.0);
    (0..dst)
        .map(|i| {
            let centre = (i as f64 + 0.5) * scale - 0.5;
            let lo = (((centre - radius).floor() as isize + 1).max(0) as usize).min(src - 1);
            let hi = (((centre + radius).ceil() as isize - 1).max(0) as usize).min(src - 1);
            let mut w: Vec<f32> = (lo..=hi.max(lo)).map(|j| (1.0 - ((j as f64 - centre).abs() / radius)).max(0.0) as f32).collect();
            let sum: f32 = w.iter().sum();
            if sum > 0.0 {
                w.iter_mut().for_each(|v| *v /= sum);
            } else {
                w = vec![1.0];
            }
            (lo, w)
        })
        .collect()
}

/// Frames of `inputs` at the model's input size, sampled by `sampling`: the training set of a
/// detector. Damage in an input is tolerated (its good frames are used); an unreadable input is
/// an error naming it.
pub fn collect_images(
    inputs: &[PathBuf],
    width: usize,
    height: usize,
    sampling: crate::ingest::Sampling,
    progress: &crate::progress::Progress,
) -> Result<Vec<TrainImage>, crate::ingest::IngestError> {
    let opts = crate::ingest::IngestOptions { sampling, size: Some((width as u32, height as u32)), ..Default::default() };
    let mut out = Vec::new();
    for path in inputs {
        let mut src = crate::ingest::open(path, &opts)?;
        while let Some(f) = src.next_frame()? {
            out.push(TrainImage::from_frame(&f, width, height));
            progress.inc(1);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The resize as first written, pixel by pixel: the row-at-a-time version must give the
    /// same bytes.
    fn resize_pixel_by_pixel(frame: &Frame, width: usize, height: usize) -> Vec<u8> {
        let (fw, fh) = (frame.width as usize, frame.height as usize);
        let plane = width * height;
        let mut planar = vec![0u8; 3 * plane];
        let (xs, ys) = (tent_weights(fw, width), tent_weights(fh, height));
        let mut tmp = vec![0.0f32; fh * width * 3];
        for y in 0..fh {
            for (x, (start, w)) in xs.iter().enumerate() {
                for c in 0..3 {
                    let mut acc = 0.0f32;
                    for (k, &wt) in w.iter().enumerate() {
                        acc += wt * frame.rgb[(y * fw + start + k) * 3 + c] as f32;
                    }
                    tmp[(y * width + x) * 3 + c] = acc;
                }
            }
        }
        for (y, (start, w)) in ys.iter().enumerate() {
            for x in 0..width {
                for c in 0..3 {
                    let mut acc = 0.0f32;
                    for (k, &wt) in w.iter().enumerate() {
                        acc += wt * tmp[((start + k) * width + x) * 3 + c];
                    }
                    planar[c * plane + y * width + x] = (acc + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
        planar
    }

    #[test]
    fn the_resize_gives_the_same_bytes_as_pixel_by_pixel() {
        let mut rng = crate::rng::Rng::new(7);
        for &(fw, fh, w, h) in &[(640usize, 480usize, 224usize, 224usize), (97, 61, 40, 33), (30, 20, 64, 48), (50, 50, 50, 17)] {
            let rgb: Vec<u8> = (0..fw * fh * 3).map(|_| (rng.f64() * 256.0) as u8).collect();
            let frame = Frame { index: 0, time_s: 0.0, width: fw as u32, height: fh as u32, rgb };
            assert_eq!(TrainImage::from_frame(&frame, w, h).planar, resize_pixel_by_pixel(&frame, w, h), "{fw}x{fh} -> {w}x{h}");
        }
    }
}

//! Novelty detection: an autoencoder learns what normal seabed and pipeline look like; what it
//! cannot reconstruct is novel, and the difference image gives a mask and boxes.

pub mod convop;
pub mod eval;
pub mod fast;
pub mod infer;
pub mod loss;
pub mod mask;
pub mod model;
pub mod selffit;
pub mod threshold;
pub mod train;

use std::path::PathBuf;

use crate::ingest::Frame;

/// Errors of the novelty stage.
#[derive(Debug, thiserror::Error)]
pub enum NoveltyError {
    #[error("{path}: {reason}")]
    Model { path: PathBuf, reason: String },
    #[error("neural network: {0}")]
    Candle(String),
    #[error("training data: {0}")]
    Data(String),
}

/// An image at the model's input size, planar RGB bytes (R plane, G plane, B plane).
#[derive(Clone, Debug)]
pub struct TrainImage {
    pub width: usize,
    pub height: usize,
    pub planar: Vec<u8>,
}

impl TrainImage {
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
            return TrainImage { width, height, planar };
        }
        let xs = tent_weights(fw, width);
        let ys = tent_weights(fh, height);
        // Horizontal pass into f32 rows (source rows × output width × 3), then vertical.
        let mut tmp = vec![0.0f32; fh * width * 3];
        for y in 0..fh {
            let src = &frame.rgb[y * fw * 3..(y + 1) * fw * 3];
            let dst = &mut tmp[y * width * 3..(y + 1) * width * 3];
            for (x, (start, w)) in xs.iter().enumerate() {
                let mut acc = [0.0f32; 3];
                for (k, &wt) in w.iter().enumerate() {
                    let p = &src[(start + k) * 3..(start + k) * 3 + 3];
                    for c in 0..3 {
                        acc[c] += wt * p[c] as f32;
                    }
                }
                dst[x * 3..x * 3 + 3].copy_from_slice(&acc);
            }
        }
        for (y, (start, w)) in ys.iter().enumerate() {
            for x in 0..width {
                let mut acc = [0.0f32; 3];
                for (k, &wt) in w.iter().enumerate() {
                    let p = &tmp[((start + k) * width + x) * 3..][..3];
                    for c in 0..3 {
                        acc[c] += wt * p[c];
                    }
                }
                for c in 0..3 {
                    planar[c * plane + y * width + x] = (acc[c] + 0.5).clamp(0.0, 255.0) as u8;
                }
            }
        }
        TrainImage { width, height, planar }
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

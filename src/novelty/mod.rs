//! Novelty detection: an autoencoder learns what normal seabed and pipeline look like; what it
//! cannot reconstruct is novel, and the difference image gives a mask and boxes.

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

    /// Converts a frame, resizing (bilinear) to `width`×`height` when its size differs.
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
        } else {
            let (sx, sy) = (fw as f32 / width as f32, fh as f32 / height as f32);
            for y in 0..height {
                let fy = ((y as f32 + 0.5) * sy - 0.5).clamp(0.0, (fh - 1) as f32);
                let (y0, ty) = (fy as usize, fy - (fy as usize) as f32);
                let y1 = (y0 + 1).min(fh - 1);
                for x in 0..width {
                    let fx = ((x as f32 + 0.5) * sx - 0.5).clamp(0.0, (fw - 1) as f32);
                    let (x0, tx) = (fx as usize, fx - (fx as usize) as f32);
                    let x1 = (x0 + 1).min(fw - 1);
                    for c in 0..3 {
                        let p = |xx: usize, yy: usize| frame.rgb[(yy * fw + xx) * 3 + c] as f32;
                        let top = p(x0, y0) + (p(x1, y0) - p(x0, y0)) * tx;
                        let bottom = p(x0, y1) + (p(x1, y1) - p(x0, y1)) * tx;
                        planar[c * plane + y * width + x] = (top + (bottom - top) * ty + 0.5) as u8;
                    }
                }
            }
        }
        TrainImage { width, height, planar }
    }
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

//! The default way to get a detector: fit it on the footage under review. Anomalies are rare in
//! inspection video, so frames spread over the whole video are nearly all normal; starting from
//! the shipped weights, a short fine-tune with a trimmed loss (the worst-reconstructed quarter
//! of each batch left out, which is where objects are) adapts the model to this site's seabed,
//! water and lights. The threshold then comes from the footage's own errors
//! ([`super::threshold`]). The budget is a fraction of the estimated scoring time.

use std::time::{Duration, Instant};

use serde::Serialize;

use super::infer::Detector;
use super::loss::LossKind;
use super::threshold::unsupervised_threshold;
use super::train::{train, TrainConfig};
use super::{NoveltyError, TrainImage};
use crate::ingest::Frame;
use crate::progress::Progress;

/// Share of the estimated review time the fit may take.
pub const BUDGET_FRACTION: f64 = 0.12;
/// The fit always gets at least this long (short clips), and at most the maximum.
pub const MIN_BUDGET_S: f64 = 8.0;
pub const MAX_BUDGET_S: f64 = 600.0;

/// What the fit did (printed and kept in the report).
#[derive(Clone, Debug, Serialize)]
pub struct FitReport {
    pub frames: usize,
    pub steps: usize,
    pub epochs: usize,
    /// The whole fit: reading its frames, training, baseline and threshold.
    pub seconds: f64,
    /// Of which training (and its validation).
    pub train_seconds: f64,
    pub budget_s: f64,
    /// Analysed frames expected, and the scoring time estimated for them.
    pub frames_to_score: u64,
    pub estimated_scoring_s: f64,
    pub val_loss: f64,
    pub threshold: f32,
    pub normal_error: f32,
}

/// The fit's time budget for an input: the whole of it, from reading the frames to fit on to
/// the threshold, is held to [`BUDGET_FRACTION`] of the time scoring is expected to take.
#[derive(Clone, Debug)]
pub struct FitBudget {
    pub total_s: f64,
    pub frames_to_score: u64,
    pub estimated_scoring_s: f64,
    /// Seconds the detector takes per frame on this machine (measured).
    pub per_frame_s: f64,
    /// When the fit's work began (reading its frames counts).
    pub started: Instant,
}

impl FitBudget {
    /// Measures how fast `det` scores here (a batch of blank frames) and sets the budget for
    /// `frames_to_score` analysed frames.
    pub fn measure(det: &Detector, frames_to_score: u64) -> Result<Self, NoveltyError> {
        let started = Instant::now();
        let cfg = det.config();
        let blank = TrainImage { width: cfg.width, height: cfg.height, planar: vec![96; 3 * cfg.width * cfg.height] };
        let batch: Vec<&TrainImage> = std::iter::repeat_n(&blank, 16).collect();
        let _ = det.difference_maps(&batch)?; // warm up buffers and threads
        let t = Instant::now();
        let _ = det.difference_maps(&batch)?;
        let per_frame_s = t.elapsed().as_secs_f64() / batch.len() as f64;
        let estimated_scoring_s = per_frame_s * frames_to_score as f64;
        let total_s = (BUDGET_FRACTION * estimated_scoring_s).clamp(MIN_BUDGET_S, MAX_BUDGET_S);
        Ok(FitBudget { total_s, frames_to_score, estimated_scoring_s, per_frame_s, started })
    }

    /// Frames worth reading for the fit: one every two seconds of footage, between 64 and 400,
    /// and no more than the budget can use (reading one by seeking costs a few hundredths of a
    /// second; a training step of 4 frames about a second here).
    pub fn frames_to_read(&self, duration_s: f64) -> usize {
        ((duration_s / 2.0) as usize).clamp(64, 400).min(((self.total_s * 8.0) as usize).max(64))
    }
}

/// Fits `det` to `frames` (spread over the footage) and sets its threshold, within `budget`.
pub fn fit_to_footage(det: &mut Detector, frames: &[Frame], budget: &FitBudget, progress: &Progress) -> Result<FitReport, NoveltyError> {
    let cfg = det.config().clone();
    let images: Vec<TrainImage> = frames.iter().map(|f| TrainImage::from_frame(f, cfg.width, cfg.height)).collect();
    if images.len() < 8 {
        return Err(NoveltyError::Data(format!("{} frames to fit on; at least 8 are needed", images.len())));
    }
    let refs: Vec<&TrainImage> = images.iter().collect();
    // Training gets what is left once reading the frames (spent) and the work after training
    // (validation, baseline and threshold: about three passes over the fit frames) are paid
    // for; never less than a quarter of the budget.
    let after = 3.0 * budget.per_frame_s * images.len() as f64;
    let train_s = (budget.total_s - budget.started.elapsed().as_secs_f64() - after).max(0.25 * budget.total_s);
    let tc = TrainConfig {
        loss: LossKind::SsimMse,
        trim: 0.25,
        budget: Some(Duration::from_secs_f64(train_s)),
        max_epochs: 1000,
        patience: 8,
        ..TrainConfig::default()
    };
    let started = Instant::now();
    let (tensors, report) = train(&cfg, &images, Some(&det.file), &tc, &det.device, progress)?;
    det.replace_autoencoder(tensors)?;
    det.learn_rarity(&refs);
    let diffs = det.difference_maps(&refs)?;
    det.learn_baseline_from(&diffs);
    let (threshold, normal) = threshold_from_diffs(det, &diffs);
    Ok(FitReport {
        frames: images.len(),
        steps: report.steps,
        epochs: report.epochs,
        seconds: budget.started.elapsed().as_secs_f64(),
        train_seconds: started.elapsed().as_secs_f64(),
        budget_s: budget.total_s,
        frames_to_score: budget.frames_to_score,
        estimated_scoring_s: budget.estimated_scoring_s,
        val_loss: report.best_val_loss,
        threshold,
        normal_error: normal,
    })
}

/// Learns the baseline and sets `det`'s threshold by the percentile rule from these frames of the
/// footage (spread over it; one pass of the model over them), marking the rule "percentile":
/// what the fit ends with, and what a review with a model file whose rule is "percentile" does
/// for each input (no fit). Returns the threshold and the footage's usual error.
pub fn learn_baseline_and_threshold(det: &mut Detector, frames: &[Frame]) -> Result<(f32, f32), NoveltyError> {
    let (w, h) = (det.config().width, det.config().height);
    use rayon::prelude::*;
    let images: Vec<TrainImage> = frames.par_iter().map(|f| TrainImage::from_frame(f, w, h)).collect();
    learn_baseline_and_threshold_images(det, &images)
}

/// [`learn_baseline_and_threshold`] from the frames already at the model's input size.
pub fn learn_baseline_and_threshold_images(det: &mut Detector, images: &[TrainImage]) -> Result<(f32, f32), NoveltyError> {
    if images.is_empty() {
        return Err(NoveltyError::Data("no frames to set the threshold from".into()));
    }
    let refs: Vec<&TrainImage> = images.iter().collect();
    det.learn_rarity(&refs);
    let diffs = det.difference_maps(&refs)?;
    det.learn_baseline_from(&diffs);
    Ok(threshold_from_diffs(det, &diffs))
}

fn threshold_from_diffs(det: &mut Detector, diffs: &[super::mask::Map]) -> (f32, f32) {
    // (overlay pixels zeroed, so they do not set the threshold)
    use rayon::prelude::*;
    let d: &Detector = det;
    let maps: Vec<super::mask::Map> = diffs.par_iter().map(|m| d.anomaly_map(m).without(d.exclude.as_ref())).collect();
    let (threshold, normal) = unsupervised_threshold(&maps);
    if det.critic.is_some() {
        // A critic's map is a probability: its threshold stays the model's own.
        return (det.settings.mask.threshold, normal);
    }
    det.settings.mask.threshold = threshold;
    det.settings.threshold_rule = super::infer::ThresholdOrigin::Percentile;
    (threshold, normal)
}

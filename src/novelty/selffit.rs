//! The default way to get a detector: fit it on the footage under review. Anomalies are rare in
//! inspection video, so frames spread over the whole video are nearly all normal; starting from
//! the shipped weights, a short fine-tune with a trimmed loss (the worst-reconstructed quarter
//! of each batch left out, which is where objects are) adapts the model to this site's seabed,
//! water and lights. The threshold then comes from the footage's own errors
//! ([`super::threshold`]). How much the fit trains is chosen from the footage — the frames the
//! review will analyse — never from the clock, so the same input gives the same detector, and
//! the same report, however busy the machine is.

use std::time::Instant;

use serde::Serialize;

use super::infer::{Detector, Fusion, NormalModel};
use super::loss::LossKind;
use super::train::{train, TrainConfig};
use super::{NoveltyError, TrainImage};
use crate::ingest::Frame;
use crate::progress::Progress;

/// Training steps of a fit: one per this many frames the review will analyse, between
/// [`MIN_FIT_STEPS`] and [`MAX_FIT_STEPS`].
pub const ANALYSED_FRAMES_PER_STEP: u64 = 250;
/// The fewest frames a fit trains on: a shorter input is reviewed with the weights as they are.
pub const MIN_FIT_FRAMES: usize = 8;
/// The fewest steps a fit takes (a short clip), and the most (a long survey).
pub const MIN_FIT_STEPS: usize = 12;
pub const MAX_FIT_STEPS: usize = 400;

/// What the fit did (printed and kept in the report).
#[derive(Clone, Debug, Serialize)]
pub struct FitReport {
    pub frames: usize,
    /// Steps trained, of the plan's (early stopping may end it sooner).
    pub steps: usize,
    pub planned_steps: usize,
    pub epochs: usize,
    /// The whole fit: reading its frames, training, baseline and threshold (reported, never
    /// used to decide anything).
    pub seconds: f64,
    /// Of which training (and its validation).
    pub train_seconds: f64,
    /// Analysed frames expected, which the plan comes from.
    pub frames_to_score: u64,
    pub val_loss: f64,
    pub threshold: f32,
    pub normal_error: f32,
}

/// How much a fit reads and trains for an input, from the input alone.
#[derive(Clone, Debug)]
pub struct FitPlan {
    pub frames_to_score: u64,
    pub steps: usize,
    /// When the fit's work began (reading its frames counts): for the report's timing only.
    pub started: Instant,
}

impl FitPlan {
    /// The plan for an input whose review will analyse `frames_to_score` frames.
    pub fn for_footage(frames_to_score: u64) -> Self {
        let steps = (frames_to_score / ANALYSED_FRAMES_PER_STEP).clamp(MIN_FIT_STEPS as u64, MAX_FIT_STEPS as u64) as usize;
        FitPlan { frames_to_score, steps, started: Instant::now() }
    }

    /// Frames worth reading for the fit: one every two seconds of footage, between 64 and 400,
    /// and no more than its steps can use (a step trains on a batch of 4; reading a frame by
    /// seeking costs a few hundredths of a second).
    pub fn frames_to_read(&self, duration_s: f64) -> usize {
        ((duration_s / 2.0) as usize).clamp(64, 400).min((4 * self.steps).max(64))
    }
}

/// Fits `det` to `frames` (spread over the footage) as `plan` says, and sets its threshold.
pub fn fit_to_footage(det: &mut Detector, frames: &[Frame], plan: &FitPlan, progress: &Progress) -> Result<FitReport, NoveltyError> {
    let cfg = det.config().clone();
    let images: Vec<TrainImage> = frames.iter().map(|f| TrainImage::from_frame(f, cfg.width, cfg.height)).collect();
    fit_to_footage_images(det, &images, plan, progress)
}

/// [`fit_to_footage`] from the frames already at the model's input size.
pub fn fit_to_footage_images(
    det: &mut Detector,
    images: &[TrainImage],
    plan: &FitPlan,
    progress: &Progress,
) -> Result<FitReport, NoveltyError> {
    let cfg = det.config().clone();
    if images.len() < MIN_FIT_FRAMES {
        return Err(NoveltyError::Data(format!("{} frames to fit on; at least {MIN_FIT_FRAMES} are needed", images.len())));
    }
    let refs: Vec<&TrainImage> = images.iter().collect();
    let tc = TrainConfig {
        loss: LossKind::SsimMse,
        trim: 0.25,
        max_steps: Some(plan.steps),
        max_epochs: 1000,
        patience: 8,
        ..TrainConfig::default()
    };
    let started = Instant::now();
    // A memory bank needs no training: it is learnt from the frames as they are.
    let (steps, epochs, val_loss) = match det.normal {
        NormalModel::Autoencoder | NormalModel::Bank { fusion: Fusion::Mean | Fusion::Max | Fusion::Union, .. } => {
            let (tensors, report) = train(&cfg, images, Some(&det.file), &tc, &det.device, progress)?;
            det.replace_autoencoder(tensors)?;
            (report.steps, report.epochs, report.best_val_loss)
        }
        NormalModel::Bank { fusion: Fusion::BankAlone, .. } => (0, 0, f64::NAN),
    };
    det.learn_colours(&refs);
    let diffs = match det.learn_bank(&refs)? {
        Some(d) => d,
        None => det.difference_maps(&refs)?,
    };
    det.learn_baseline_from(&diffs);
    let (threshold, normal) = threshold_from_diffs(det, &diffs);
    Ok(FitReport {
        frames: images.len(),
        steps,
        planned_steps: plan.steps,
        epochs,
        seconds: plan.started.elapsed().as_secs_f64(),
        train_seconds: started.elapsed().as_secs_f64(),
        frames_to_score: plan.frames_to_score,
        val_loss,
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
    det.learn_colours(&refs);
    let diffs = match det.learn_bank(&refs)? {
        Some(d) => d,
        None => det.difference_maps(&refs)?,
    };
    det.learn_baseline_from(&diffs);
    Ok(threshold_from_diffs(det, &diffs))
}

fn threshold_from_diffs(det: &mut Detector, diffs: &[super::mask::Map]) -> (f32, f32) {
    // The union's threshold is its parts' (learnt with the bank), not one learnt on its maps.
    let (threshold, normal) = match det.union_threshold() {
        Some(levels) => levels,
        None => det.learn_held_levels(diffs),
    };
    if det.critic.is_some() {
        // (the model's own threshold)
        return (threshold, normal);
    }
    let threshold = threshold * det.threshold_scale;
    det.settings.mask.threshold = threshold;
    det.settings.threshold_rule = super::infer::ThresholdOrigin::Percentile;
    (threshold, normal)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The union keeps a pixel exactly where the mean with the bank or the autoencoder alone,
    /// each learnt on the footage as it would be alone, is above its own threshold; its
    /// threshold is the mean's (a threshold learnt again on the union's larger maps was higher
    /// than either's and kept less than the autoencoder alone).
    #[test]
    fn the_union_keeps_what_either_map_keeps_at_its_own_threshold() {
        let shipped = Detector::shipped().unwrap();
        let (w, h) = (shipped.config().width, shipped.config().height);
        // A textured seabed drifting by, a red disc in two frames and a pale patch in two others.
        let images: Vec<TrainImage> = (0..12)
            .map(|t| {
                TrainImage::painted(w, h, 2.0 * t as f64, |x, y| {
                    let v = 90.0 + 30.0 * (((x + 7 * t) as f32 * 0.3).sin() * (y as f32 * 0.2).cos());
                    let disc = matches!(t, 1 | 10) && (x as f32 - 152.0).powi(2) + (y as f32 - 128.0).powi(2) < 400.0;
                    let patch = matches!(t, 4 | 7) && (40..70).contains(&x) && (60..90).contains(&y);
                    if disc {
                        [200.0, 40.0, 30.0]
                    } else if patch {
                        [v * 0.6 + 40.0, v * 0.9 + 40.0, v * 0.8 + 40.0]
                    } else {
                        [v * 0.6, v * 0.9, v * 0.8]
                    }
                })
            })
            .collect();
        let refs: Vec<&TrainImage> = images.iter().collect();
        let learnt = |normal: Option<Fusion>| {
            let mut det = Detector::shipped().unwrap();
            if let Some(f) = normal {
                det.normal = NormalModel::shipped_bank(f).unwrap();
            }
            let (threshold, _) = learn_baseline_and_threshold_images(&mut det, &images).unwrap();
            let kept: Vec<Vec<bool>> =
                det.difference_maps(&refs).unwrap().iter().map(|d| det.anomaly_map(d).above(threshold, None).data).collect();
            (threshold, kept)
        };
        let (ae_threshold, ae) = learnt(None);
        let (mean_threshold, mean) = learnt(Some(Fusion::Mean));
        let (union_threshold, union) = learnt(Some(Fusion::Union));
        assert_eq!(union_threshold, mean_threshold, "the union is thresholded at the mean's threshold");
        assert_ne!(ae_threshold, mean_threshold, "the two maps' thresholds differ (else the test shows nothing)");
        let (mut either, mut differ, mut only_ae) = (0, 0, 0);
        for ((u, m), a) in union.iter().zip(&mean).zip(&ae) {
            for ((&u, &m), &a) in u.iter().zip(m).zip(a) {
                either += usize::from(m || a);
                differ += usize::from(u != (m || a));
                only_ae += usize::from(a && !m);
            }
        }
        assert!(only_ae > 0, "the autoencoder keeps pixels the mean does not (else the test shows nothing)");
        // (Exact but for a value on the threshold, rounded once more by the scaling.)
        assert!(differ * 1000 <= either, "{differ} of {either} pixels kept by either differ from the union");
    }

    /// Footage the model redraws badly everywhere (here a coarse bright texture it never saw)
    /// gets the percentile rule's threshold held at THRESHOLD_CAP_REFERENCES times the model's
    /// reference usual error, not the rule's margin above its own large errors; footage whose
    /// rule stays below that keeps it, and so do a model without a reference, a threshold
    /// learnt from fewer frames than a fit needs and a memory bank's. Until the cap
    /// (2026-12-24) J-EDI sequences such as bio0000 got the rule's ceiling, 200, above the
    /// animals that stood out plainly in the map: 6 of 181 boxes found.
    #[test]
    fn a_threshold_far_above_the_models_reference_is_held_at_a_few_times_it() {
        use crate::novelty::infer::THRESHOLD_CAP_REFERENCES;
        let images = coarse_bright_texture(10);
        let threshold_with = |reference: Option<f32>| {
            let mut det = Detector::shipped().unwrap();
            det.settings.reference_normal_error = reference;
            learn_baseline_and_threshold_images(&mut det, &images).unwrap()
        };
        let (own, normal) = threshold_with(None);
        assert!(own > 20.0, "the texture's own threshold is high (else the test shows nothing): {own}");
        let low = own / (2.0 * THRESHOLD_CAP_REFERENCES);
        let (capped, normal_capped) = threshold_with(Some(low));
        assert!((capped - THRESHOLD_CAP_REFERENCES * low).abs() < 1e-3, "{capped} against {}", THRESHOLD_CAP_REFERENCES * low);
        assert_eq!(normal_capped, normal, "the usual error the health figures report is the footage's own");
        assert_eq!(threshold_with(Some(own)).0, own, "a rule below the cap keeps its threshold");
        let mut det = Detector::shipped().unwrap();
        det.settings.reference_normal_error = Some(low);
        assert_eq!(crate::novelty::infer::THRESHOLD_CAP_MIN_FRAMES, MIN_FIT_FRAMES, "the cap waits for as many frames as a fit");
        let few = learn_baseline_and_threshold_images(&mut det, &images[..MIN_FIT_FRAMES - 1]).unwrap().0;
        assert!(few > THRESHOLD_CAP_REFERENCES * low, "too few frames to learn the footage from keep the rule's own: {few}");
        // The texture's maps, which the autoencoder's threshold is held on, keep the rule's own
        // threshold as a memory bank's maps.
        let refs: Vec<&TrainImage> = images.iter().collect();
        let maps = det.difference_maps(&refs).unwrap();
        det.baseline_map = None;
        let held = det.learn_held_levels(&maps);
        assert!(
            held.0 < det.percentile_levels(&maps, None).0,
            "the autoencoder's threshold on these maps is held (else the next shows nothing)"
        );
        det.normal = NormalModel::shipped_bank(Fusion::Union).unwrap();
        assert_eq!(det.learn_held_levels(&maps), det.percentile_levels(&maps, None), "a memory bank's threshold is its own");
    }

    /// A coarse bright texture the shipped model never saw, drifting over `n` frames: footage
    /// it redraws badly everywhere.
    fn coarse_bright_texture(n: usize) -> Vec<TrainImage> {
        let shipped = Detector::shipped().unwrap();
        let (w, h) = (shipped.config().width, shipped.config().height);
        (0..n)
            .map(|t| {
                TrainImage::painted(w, h, t as f64, |x, y| {
                    let bright = ((x / 3 + y / 3 + t) * 2_654_435_761usize).is_multiple_of(3);
                    if bright {
                        [250.0, 240.0, 200.0]
                    } else {
                        [20.0, 60.0, 50.0]
                    }
                })
            })
            .collect()
    }

    /// The union (`--with-bank`) keeps what the autoencoder alone keeps at its capped threshold:
    /// its autoencoder part is held at the same cap, while the mean with the bank keeps its own
    /// threshold (the bank's distances have no reference to hold them to). Before, the union's
    /// autoencoder part kept the rule's own threshold, and on J-EDI footage the model redraws
    /// badly `--with-bank` found fewer boxes than the default.
    #[test]
    fn the_unions_autoencoder_part_is_held_at_the_cap_as_the_autoencoder_alone() {
        use crate::novelty::infer::THRESHOLD_CAP_REFERENCES;
        let images = coarse_bright_texture(10);
        let refs: Vec<&TrainImage> = images.iter().collect();
        let own = learn_baseline_and_threshold_images(&mut Detector::shipped().unwrap(), &images).unwrap().0;
        let low = own / (2.0 * THRESHOLD_CAP_REFERENCES);
        let kept_with = |normal: Option<Fusion>, reference: Option<f32>| {
            let mut det = Detector::shipped().unwrap();
            if let Some(f) = normal {
                det.normal = NormalModel::shipped_bank(f).unwrap();
            }
            det.settings.reference_normal_error = reference;
            let (threshold, _) = learn_baseline_and_threshold_images(&mut det, &images).unwrap();
            let kept: Vec<Vec<bool>> =
                det.difference_maps(&refs).unwrap().iter().map(|d| det.anomaly_map(d).above(threshold, None).data).collect();
            (threshold, kept)
        };
        let count = |kept: &[Vec<bool>]| kept.iter().flatten().filter(|k| **k).count();
        let (ae_threshold, ae) = kept_with(None, Some(low));
        assert!((ae_threshold - THRESHOLD_CAP_REFERENCES * low).abs() < 1e-3, "the autoencoder alone is held at the cap");
        let (union_own_threshold, union_own) = kept_with(Some(Fusion::Union), None);
        let (union_threshold, union) = kept_with(Some(Fusion::Union), Some(low));
        assert_eq!(union_threshold, union_own_threshold, "the union's threshold is the mean's, which no reference holds");
        let missed = |of: &[Vec<bool>]| ae.iter().flatten().zip(of.iter().flatten()).filter(|(a, u)| **a && !**u).count();
        assert!(
            missed(&union_own) * 10 > count(&ae),
            "uncapped, the union misses much of what the capped autoencoder keeps (else the test shows nothing)"
        );
        // (Exact but for a value on the threshold, rounded once more by the scaling.)
        assert!(
            missed(&union) * 1000 <= count(&ae),
            "{} of the {} pixels the capped autoencoder keeps are lost by the union",
            missed(&union),
            count(&ae)
        );
        assert!(count(&union) >= count(&ae));
    }

    /// On footage unlike the training with the overlay's text lines learnt, the union
    /// (`--with-bank`) keeps an object the camera holds in view as the autoencoder alone keeps it:
    /// its autoencoder part keeps the baseline only on the text lines' rows, as the autoencoder
    /// alone does. Until 2026-12-25 the union's part was learnt by its own copy of the
    /// autoencoder's steps, with the whole baseline, which took the object away.
    #[test]
    fn the_unions_autoencoder_part_keeps_the_baseline_only_on_text_lines_as_the_autoencoder_alone() {
        use crate::novelty::mask::Mask;
        let shipped = Detector::shipped().unwrap();
        let (w, h) = (shipped.config().width, shipped.config().height);
        // The texture the model redraws badly, with a red disc at one place in every frame.
        let inside = |x: usize, y: usize, r2: f32| (x as f32 - 150.0).powi(2) + (y as f32 - 120.0).powi(2) < r2;
        let mut images = coarse_bright_texture(10);
        for img in &mut images {
            for i in (0..w * h).filter(|i| inside(i % w, i / w, 400.0)) {
                for (c, v) in [220, 30, 30].into_iter().enumerate() {
                    img.planar[c * w * h + i] = v;
                }
            }
        }
        let refs: Vec<&TrainImage> = images.iter().collect();
        let mut lines = Mask::new(w, h);
        lines.data[4 * w + 20..4 * w + 200].iter_mut().for_each(|v| *v = true);
        // The disc but its rim, which the smoothing spreads.
        let disc: Vec<usize> = (0..w * h).filter(|i| inside(i % w, i / w, 200.0)).collect();
        let own = learn_baseline_and_threshold_images(&mut Detector::shipped().unwrap(), &images).unwrap().0;
        // The share of the disc kept, learnt with or without the text lines, alone or in the union.
        let disc_kept = |normal: Option<Fusion>, with_lines: bool| {
            let mut det = Detector::shipped().unwrap();
            if let Some(f) = normal {
                det.normal = NormalModel::shipped_bank(f).unwrap();
            }
            det.settings.reference_normal_error = Some(own / (2.0 * crate::novelty::infer::THRESHOLD_CAP_REFERENCES));
            det.overlay_lines = with_lines.then(|| lines.clone());
            let (threshold, _) = learn_baseline_and_threshold_images(&mut det, &images).unwrap();
            let kept = det
                .difference_maps(&refs)
                .unwrap()
                .iter()
                .map(|d| det.anomaly_map(d))
                .map(|a| disc.iter().filter(|&&i| a.data[i] > threshold).count())
                .sum::<usize>();
            kept as f64 / (disc.len() * images.len()) as f64
        };
        assert!(disc_kept(None, false) < 0.2, "the whole baseline takes the disc away (else the test shows nothing)");
        assert!(disc_kept(Some(Fusion::Union), false) < 0.2, "in the union too");
        let alone = disc_kept(None, true);
        assert!(alone > 0.8, "with the text lines the autoencoder alone keeps the disc: {alone}");
        let union = disc_kept(Some(Fusion::Union), true);
        assert!(union >= alone, "the union keeps it as the autoencoder alone: {union} against {alone}");
    }

    /// The plan depends on the footage alone: a short clip gets the fewest steps, a long survey
    /// more, capped; the frames read follow the steps.
    #[test]
    fn the_fit_plan_comes_from_the_footage_alone() {
        let clip = FitPlan::for_footage(100);
        assert_eq!(clip.steps, MIN_FIT_STEPS);
        assert_eq!(clip.frames_to_read(20.0), 64);
        let hour = FitPlan::for_footage(18_000);
        assert_eq!(hour.steps, 72);
        assert_eq!(hour.frames_to_read(3600.0), 288);
        let days = FitPlan::for_footage(864_000);
        assert_eq!(days.steps, MAX_FIT_STEPS);
        assert_eq!(days.frames_to_read(172_800.0), 400);
        assert_eq!(FitPlan::for_footage(18_000).steps, hour.steps, "the same footage, the same plan");
    }
}
